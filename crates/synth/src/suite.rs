//! The scene suite: the built-in room and procedural rooms that between them cover every
//! lighting kind, camera path and camera imperfection, each written RGB-only in two
//! layouts with its ground truth beside, so that what is measured on it stands for the
//! captures users bring.
//!
//! Member 0 is the built-in room ([`crate::room`]); member i ≥ 1 is a procedural room
//! ([`crate::procedural`]) with lighting `Lighting::ALL[(i − 1) mod 4]` and camera path
//! `CameraPath::ALL[(i − 1 + ⌊(i − 1)/4⌋) mod 4]` (eight members see every lighting and
//! every path), per-frame exposure and white-balance changes when i mod 3 = 2 and pose
//! error when i mod 3 = 0 (i > 0), and 640×480 images (at most [`LARGE_VIEWS`] of them)
//! when i mod 4 = 3. Everything is a pure function of the suite's seed.
//!
//! A member's folder:
//! * `monosdf/`: MonoSDF's `cameras.npz` with the scene's own normalisation (`scale_mat`:
//!   the room's box with a 10 % margin, the paper's setting) and the images;
//! * `transforms/`: `transforms.json` with poses and intrinsics and nothing else (no box,
//!   depth or points: what a user's capture brings);
//! * `gt/mesh_gt.ply` (face labels: wall, floor, ceiling, object) and `gt/depth/NNNN.png`
//!   (16-bit z-depth, `scene.json`'s `depth_world_per_unit` metres per unit), for
//!   evaluation alone;
//! * `scene.json`: what the member is.
//!
//! Both layouts record the same poses: with pose error, the error is in both.

use crate::procedural::{CameraPath, Lighting, RoomSpec};
use crate::rng::mix;
use crate::{depth_world_per_unit, ObjectMesh, SynthConfig, SynthError, SynthScene};
use data::{Background, Format, Frame, Scene, SceneKind, Split};
use geom::{Aabb, Convention, Normalization};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// One member of the suite.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Member {
    /// Folder name: index, lighting, path and imperfections, e.g. `03-mixed-walk-pose`.
    pub name: String,
    pub scene: MemberScene,
}

/// What a member is made from.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum MemberScene {
    /// The built-in room.
    BuiltIn(SynthConfig),
    Procedural(RoomSpec),
}

/// Pose error of the members that have it (degrees, metres): what SfM typically leaves.
pub const POSE_NOISE: (f64, f64) = (0.5, 0.01);
/// Exposure (stops) and white-balance changes of the members that have them.
pub const APPEARANCE_NOISE: (f64, f64) = (0.2, 0.03);

/// The most views of a 640×480 member.
pub const LARGE_VIEWS: usize = 120;

/// The first `n` members of the suite of `seed`.
pub fn members(n: usize, seed: u64) -> Vec<Member> {
    (0..n)
        .map(|i| {
            if i == 0 {
                let cfg = SynthConfig { seed, ..SynthConfig::room() };
                return Member { name: "00-room".into(), scene: MemberScene::BuiltIn(cfg) };
            }
            let j = i - 1;
            let lighting = Lighting::ALL[j % 4];
            let path = CameraPath::ALL[(j + j / 4) % 4];
            let mut spec = RoomSpec::random(mix(seed ^ mix(i as u64)), lighting, path);
            let mut name = format!("{i:02}-{}-{}", lighting.name(), path.name());
            if i % 4 == 3 {
                (spec.width, spec.height, spec.views) = (640, 480, spec.views.min(LARGE_VIEWS));
                name.push_str("-640");
            }
            if i % 3 == 2 {
                (spec.exposure_stops, spec.white_balance) = APPEARANCE_NOISE;
                name.push_str("-exposure");
            } else if i % 3 == 0 {
                (spec.pose_noise_deg, spec.pose_noise_m) = POSE_NOISE;
                name.push_str("-pose");
            }
            Member { name, scene: MemberScene::Procedural(spec) }
        })
        .collect()
}

/// Sizes that replace every member's own (small suites for tests and quick looks).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Sizes {
    pub views: Option<usize>,
    pub width: Option<u32>,
    pub height: Option<u32>,
}

impl Member {
    /// The member with `sizes` in place of its own.
    pub fn resized(mut self, sizes: Sizes) -> Self {
        let (views, width, height) = match &mut self.scene {
            MemberScene::BuiltIn(c) => (&mut c.views, &mut c.width, &mut c.height),
            MemberScene::Procedural(s) => (&mut s.views, &mut s.width, &mut s.height),
        };
        *views = sizes.views.unwrap_or(*views);
        *width = sizes.width.unwrap_or(*width);
        *height = sizes.height.unwrap_or(*height);
        self
    }

    /// (views, width, height).
    pub fn size(&self) -> (usize, u32, u32) {
        match &self.scene {
            MemberScene::BuiltIn(c) => (c.views, c.width, c.height),
            MemberScene::Procedural(s) => (s.views, s.width, s.height),
        }
    }

    /// Peak bytes of generating and writing the member; `None` beyond `u64`.
    pub fn memory_bytes(&self) -> Option<u64> {
        let (v, w, h) = self.size();
        geom::memory::checked_product(&[v as u64, w as u64, h as u64, crate::BYTES_PER_PIXEL])
    }

    /// Renders the member (`meshes`: the sculptures procedural rooms may place).
    pub fn generate(&self, meshes: &[ObjectMesh]) -> SynthScene {
        match &self.scene {
            MemberScene::BuiltIn(c) => crate::generate(c),
            MemberScene::Procedural(s) => crate::generate_procedural(s, meshes),
        }
    }
}

/// Where a written member's parts are.
#[derive(Debug, Clone, Serialize)]
pub struct MemberPaths {
    pub dir: PathBuf,
    /// The declared-normalisation layout (MonoSDF `cameras.npz`).
    pub monosdf: PathBuf,
    /// The poses-only layout (`transforms.json`).
    pub transforms: PathBuf,
    pub mesh_gt: PathBuf,
}

impl MemberPaths {
    pub fn of(dir: &Path) -> Self {
        MemberPaths {
            dir: dir.to_path_buf(),
            monosdf: dir.join("monosdf"),
            transforms: dir.join("transforms"),
            mesh_gt: dir.join("gt").join("mesh_gt.ply"),
        }
    }

    /// True when the folder holds a finished member (its `scene.json` is written last).
    pub fn is_complete(&self) -> bool {
        self.dir.join("scene.json").is_file() && self.mesh_gt.is_file()
    }
}

#[derive(Serialize)]
struct MemberInfo<'a> {
    name: &'a str,
    member: &'a MemberScene,
    views: usize,
    width: u32,
    height: u32,
    fov_x_deg: f64,
    world_frame: &'static str,
    bounds: Aabb,
    normalization: Normalization,
    layouts: [&'static str; 2],
    mesh_gt: &'static str,
    depth_world_per_unit: f64,
    label_face_counts: [usize; 4],
    heldout: &'a [usize],
}

/// The scene as a capture brings it: images and recorded poses, no depth, normals or masks.
fn rgb_only(scene: &SynthScene) -> Scene {
    let mut s = Scene::empty(Format::IdrNpz, PathBuf::from("suite"), Convention::OpenCv);
    for (i, pose) in scene.recorded_poses.iter().enumerate() {
        let name = format!("{i:04}");
        s.frames.push(Frame {
            image_path: PathBuf::from(format!("rgb/{name}.png")),
            intrinsics: scene.intrinsics,
            pose: *pose,
            split: Split::Train,
            depth: None,
            normal_path: None,
            mask_path: None,
            name,
        });
    }
    let n = s.frames.len();
    s.heldout = (0..n).step_by(8).collect();
    s.bounds = scene.bounds;
    s.normalization = Normalization::fit_box(&scene.bounds, 0.1);
    s.kind = SceneKind::Indoor;
    s.background = Background::White;
    s.images = scene.images.clone();
    s.depths = vec![None; n];
    s.normals = vec![None; n];
    s.masks = vec![None; n];
    s
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SynthError + '_ {
    move |cause| SynthError::Io { path: path.to_path_buf(), cause }
}

/// Writes a rendered member into `dir` (see the module's documentation); `scene.json` is
/// written last, so a folder with it is complete.
pub fn write(member: &Member, scene: &SynthScene, dir: &Path) -> Result<MemberPaths, SynthError> {
    let paths = MemberPaths::of(dir);
    let gt_depth = dir.join("gt").join("depth");
    geom::create_dir_all(&gt_depth).map_err(io(&gt_depth))?;
    geom::ply::write(&paths.mesh_gt, &scene.mesh)?;
    let wpu = depth_world_per_unit(&scene.depths);
    let (w, h) = (scene.intrinsics.width, scene.intrinsics.height);
    for (i, d) in scene.depths.iter().enumerate() {
        let p = gt_depth.join(format!("{i:04}.png"));
        geom::write_atomic(&p, &data::image::depth_to_png(w, h, &crate::depth_units(d, wpu))).map_err(io(&p))?;
    }
    let ds = rgb_only(scene);
    data::formats::idr_npz::write(&ds, &paths.monosdf)?;
    data::formats::transforms_json::write(&ds, &paths.transforms)?;
    let info = MemberInfo {
        name: &member.name,
        member: &member.scene,
        views: scene.poses.len(),
        width: w,
        height: h,
        fov_x_deg: scene.fov_x_deg,
        world_frame: "metres, z up, floor at z = 0; poses camera-to-world, OpenCV camera axes",
        bounds: scene.bounds,
        normalization: ds.normalization,
        layouts: [
            "monosdf/: cameras.npz with the scene's normalisation (scale_mat) and the images",
            "transforms/: transforms.json with poses and intrinsics only",
        ],
        mesh_gt:
            "gt/mesh_gt.ply: binary PLY, world frame, face property 'label' (0 wall, 1 floor, 2 ceiling, 3 object)",
        depth_world_per_unit: wpu,
        label_face_counts: scene.label_counts(),
        heldout: &ds.heldout,
    };
    let p = dir.join("scene.json");
    let json = serde_json::to_vec_pretty(&info).map_err(|e| SynthError::Json { path: p.clone(), cause: e })?;
    geom::write_atomic(&p, &json).map_err(io(&p))?;
    Ok(paths)
}
