//! Built-in synthetic scenes with exact ground truth, rendered by a small CPU ray tracer,
//! so every format, stage and metric can be tested on known answers with no data at all.
//!
//! Two scenes:
//! * [`SceneKindSynth::Room`]: a furnished 5 m × 4 m × 2.6 m room seen from inside by a
//!   hand-held-like loop of cameras (textureless east wall and ceiling, faint plaster on
//!   the other walls, wooden floor with a rug, occluding furniture, glossy highlights);
//! * [`SceneKindSynth::Object`]: a composite object on a tiled ground, cameras on an upper
//!   spherical cap; [`generate_object`] puts any mesh (an [`ObjectMesh`]: OBJ or PLY,
//!   solid-textured) in the composite's place, so real shapes get exact ground truth too.
//!
//! World frame of both: metres, z up, floor/ground at z = 0. Poses are camera-to-world,
//! OpenCV axes. Each view has an RGB image, z-depth (metres, 0 where nothing is hit),
//! camera-space normals (OpenCV axes, facing the camera) and a mask; the ground-truth mesh
//! carries a part label per face ([`geom::label`]). Everything is a pure function of the
//! [`SynthConfig`] (seed included), whatever the number of threads.
//!
//! ```
//! let cfg = synth::SynthConfig { views: 2, width: 32, height: 24, ..synth::SynthConfig::room() };
//! let scene = synth::generate(&cfg);
//! assert_eq!(scene.images.len(), 2);
//! let loaded = scene.to_scene();
//! assert_eq!(loaded.frames.len(), 2);
//! ```

pub mod object;
pub use object::{ObjectMesh, UpAxis};
pub mod procedural;
pub use procedural::{CameraPath, Lighting, RoomSpec};
mod render;
pub mod rng;
pub mod room;
mod shapes;
pub mod suite;
pub mod texture;

use data::image::{DepthMap, Image8, Mask, NormalMap};
use data::{Background, DepthEncoding, DepthKind, DepthSource, Format, Frame, Scene, SceneKind, Split};
use geom::{label, Aabb, Convention, Intrinsics, MeshIoError, Normalization, Pose, TriMesh};
use glam::{DMat3, DVec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Which built-in scene to make.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SceneKindSynth {
    /// A furnished room seen from inside.
    Room,
    /// An object on a ground plane seen from around and above.
    Object,
}

impl SceneKindSynth {
    pub fn name(&self) -> &'static str {
        match self {
            SceneKindSynth::Room => "room",
            SceneKindSynth::Object => "object",
        }
    }
}

/// What to generate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthConfig {
    /// The scene.
    pub kind: SceneKindSynth,
    /// Number of views (camera poses).
    pub views: usize,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Seed of the textures, the camera jitter and the small furniture placement.
    pub seed: u64,
    /// The object scene only: the range of the cameras' elevation angle above the
    /// horizontal through the object's mid-height, in degrees (more sky shows from lower
    /// cameras).
    #[serde(default = "default_elevation")]
    pub elevation_deg: (f64, f64),
}

fn default_elevation() -> (f64, f64) {
    object::ELEVATION_DEG
}

impl SynthConfig {
    /// The room at its default size: 80 views of 320×240.
    pub fn room() -> Self {
        SynthConfig {
            kind: SceneKindSynth::Room,
            views: 80,
            width: 320,
            height: 240,
            seed: 0,
            elevation_deg: object::ELEVATION_DEG,
        }
    }

    /// The object at its default size: 60 views of 320×240.
    pub fn object() -> Self {
        SynthConfig {
            kind: SceneKindSynth::Object,
            views: 60,
            width: 320,
            height: 240,
            seed: 0,
            elevation_deg: object::ELEVATION_DEG,
        }
    }

    /// The default configuration of a scene kind.
    pub fn for_kind(kind: SceneKindSynth) -> Self {
        match kind {
            SceneKindSynth::Room => Self::room(),
            SceneKindSynth::Object => Self::object(),
        }
    }
}

/// Peak bytes per pixel of each view while a scene is generated and written: the render
/// (RGB 3, depth 4, normal 12, face id 4), the mask (1) and the decoded scene's copies
/// (RGB 3, 16-bit depth 2, encoded normal 3, mask 1), with room for the encoders.
pub const BYTES_PER_PIXEL: u64 = 40;

impl SynthConfig {
    /// Peak bytes of generating and writing this scene; `None` beyond `u64`.
    pub fn memory_bytes(&self) -> Option<u64> {
        geom::memory::checked_product(&[self.views as u64, self.width as u64, self.height as u64, BYTES_PER_PIXEL])
    }
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self::room()
    }
}

/// A generated scene: the ground-truth mesh, the cameras and every rendered view.
#[derive(Debug, Clone)]
pub struct SynthScene {
    pub config: SynthConfig,
    /// Ground-truth mesh in the world frame, with per-face labels and per-vertex shading
    /// normals.
    pub mesh: TriMesh,
    /// Region of interest in the world frame: the room's box, or the object's box with a
    /// 10 cm margin.
    pub bounds: Aabb,
    /// Shared by every view (pinhole, no distortion).
    pub intrinsics: Intrinsics,
    /// Horizontal field of view in degrees.
    pub fov_x_deg: f64,
    /// Camera-to-world, OpenCV axes: where the views were rendered from.
    pub poses: Vec<Pose>,
    /// The poses as a capture records them: `poses` with the spec's pose error (the same
    /// as `poses` without one). The RGB-only export writes these.
    pub recorded_poses: Vec<Pose>,
    pub images: Vec<Image8>,
    /// z-depth in metres, row-major, 0 where the pixel-centre ray hits nothing.
    pub depths: Vec<Vec<f32>>,
    /// Camera-space unit normals (OpenCV axes) of the surface hit, facing the camera;
    /// zero where nothing is hit.
    pub normals: Vec<Vec<[f32; 3]>>,
    /// 1 where the pixel sees the foreground: every hit in the room, object faces (not
    /// the ground) in the object scene.
    pub masks: Vec<Vec<u8>>,
    /// Index of the mesh face seen by each pixel-centre ray, `u32::MAX` for none (exact
    /// visibility, e.g. for checking a visibility test).
    pub face_ids: Vec<Vec<u32>>,
    /// The mesh photographed in place of the composite object, if any.
    pub object: Option<ObjectInfo>,
}

/// Where a scene's object mesh came from and how it was placed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectInfo {
    pub source: PathBuf,
    pub up: UpAxis,
    /// Largest extent after scaling (metres).
    pub size: f64,
}

/// A scene's geometry and cameras before rendering.
pub(crate) struct Layout {
    pub world: render::World,
    pub bounds: Aabb,
    /// Boxes cameras must stay out of (read by the camera-placement tests).
    #[cfg_attr(not(test), allow(dead_code))]
    pub obstacles: Vec<shapes::Cuboid>,
    /// Spheres cameras must stay out of (centre, radius).
    #[cfg_attr(not(test), allow(dead_code))]
    pub spheres: Vec<(DVec3, f64)>,
    pub poses: Vec<Pose>,
    /// The poses a capture records, when they differ from the true ones (pose error).
    pub recorded: Option<Vec<Pose>>,
    /// Per-view exposure and white-balance gains, when the views differ.
    pub gains: Option<Vec<texture::Rgb>>,
    pub intrinsics: Intrinsics,
    pub fov_x_deg: f64,
}

/// A camera at `eye` with heading `yaw` (radians from +x towards +y) and `pitch` (up
/// positive), no roll: OpenCV axes, x right, y down, z forward.
pub(crate) fn camera_pose(eye: DVec3, yaw: f64, pitch: f64) -> Pose {
    let forward = DVec3::new(pitch.cos() * yaw.cos(), pitch.cos() * yaw.sin(), pitch.sin());
    let right = forward.cross(DVec3::Z).normalize();
    let down = forward.cross(right);
    Pose::new(DMat3::from_cols(right, down, forward), eye)
}

fn layout(cfg: &SynthConfig, object: Option<&ObjectMesh>) -> Layout {
    let (w, h) = (cfg.width.max(1), cfg.height.max(1));
    match cfg.kind {
        SceneKindSynth::Room => room::build(cfg.views, w, h, cfg.seed),
        SceneKindSynth::Object => object::build(cfg.views, w, h, cfg.seed, cfg.elevation_deg, object),
    }
}

/// Builds and renders a scene (in parallel over views and rows).
pub fn generate(cfg: &SynthConfig) -> SynthScene {
    render_layout(cfg, layout(cfg, None), None)
}

/// The object scene with `object` in place of the composite object (`cfg.kind` is taken
/// to be [`SceneKindSynth::Object`]; views, size and seed as given).
pub fn generate_object(cfg: &SynthConfig, object: &ObjectMesh) -> SynthScene {
    let cfg = SynthConfig { kind: SceneKindSynth::Object, ..cfg.clone() };
    let info = ObjectInfo { source: object.source.clone(), up: object.up, size: object.size };
    render_layout(&cfg, layout(&cfg, Some(object)), Some(info))
}

/// A procedural room ([`procedural`]); `meshes` are the sculptures it may place (none: it
/// places other furniture instead).
pub fn generate_procedural(spec: &RoomSpec, meshes: &[ObjectMesh]) -> SynthScene {
    let cfg = SynthConfig {
        kind: SceneKindSynth::Room,
        views: spec.views,
        width: spec.width,
        height: spec.height,
        seed: spec.seed,
        elevation_deg: object::ELEVATION_DEG,
    };
    render_layout(&cfg, procedural::build(spec, meshes), None)
}

fn render_layout(cfg: &SynthConfig, lay: Layout, object: Option<ObjectInfo>) -> SynthScene {
    let k = lay.intrinsics;
    let gain = |i: usize| lay.gains.as_ref().map_or([1.0; 3], |g| g[i]);
    let renders: Vec<render::ViewRender> =
        lay.poses.par_iter().enumerate().map(|(i, p)| lay.world.render(&k, p, gain(i))).collect();
    let labels = lay.world.mesh.face_labels.clone().unwrap_or_default();
    let foreground = |f: u32| match cfg.kind {
        SceneKindSynth::Room => f != u32::MAX,
        SceneKindSynth::Object => labels.get(f as usize) == Some(&label::OBJECT),
    };
    let mut scene = SynthScene {
        config: cfg.clone(),
        mesh: TriMesh::default(),
        bounds: lay.bounds,
        intrinsics: k,
        fov_x_deg: lay.fov_x_deg,
        poses: lay.poses.clone(),
        recorded_poses: lay.recorded.clone().unwrap_or_else(|| lay.poses.clone()),
        images: Vec::with_capacity(renders.len()),
        depths: Vec::with_capacity(renders.len()),
        normals: Vec::with_capacity(renders.len()),
        masks: Vec::with_capacity(renders.len()),
        face_ids: Vec::with_capacity(renders.len()),
        object,
    };
    for r in renders {
        scene.masks.push(r.face.iter().map(|&f| foreground(f) as u8).collect());
        scene.images.push(r.image);
        scene.depths.push(r.depth);
        scene.normals.push(r.normal);
        scene.face_ids.push(r.face);
    }
    scene.mesh = lay.world.mesh;
    scene
}

/// World units per stored integer of the 16-bit depth PNGs: 0.1 mm while the deepest
/// pixel fits (6.55 m, every built-in scene at its default size), coarser otherwise.
pub fn depth_world_per_unit(depths: &[Vec<f32>]) -> f64 {
    let max = depths.iter().flatten().fold(0.0f32, |m, &d| if d.is_finite() { m.max(d) } else { m }) as f64;
    [1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2, 1e-1, 1.0].into_iter().find(|s| max / s <= 65535.0).unwrap_or(1.0)
}

/// A depth map in 16-bit units of `wpu` world units (0 where nothing is hit).
pub(crate) fn depth_units(depth: &[f32], wpu: f64) -> Vec<u16> {
    depth
        .iter()
        .map(|&v| if v.is_finite() && v > 0.0 { ((v as f64 / wpu).round() as u32).clamp(1, 65535) as u16 } else { 0 })
        .collect()
}

impl SynthScene {
    /// Face counts per label (index = label value).
    pub fn label_counts(&self) -> [usize; 4] {
        let mut c = [0; 4];
        for &l in self.mesh.face_labels.as_deref().unwrap_or(&[]) {
            if (l as usize) < c.len() {
                c[l as usize] += 1;
            }
        }
        c
    }

    /// The scene as a decoded [`data::Scene`], as if loaded from the `transforms.json`
    /// folder [`write`] produces: frames `0000`, `0001`, … with relative paths
    /// `rgb/NNNN.png`, `depth/NNNN.png` (16-bit, metric), `normal/NNNN.npy`,
    /// `mask/NNNN.png`; every eighth frame (0, 8, …) held out; normalisation fitted to the
    /// bounds with a 10 % margin.
    pub fn to_scene(&self) -> Scene {
        let kind = self.config.kind;
        let mut s = Scene::empty(
            Format::TransformsJson,
            PathBuf::from(format!("synthetic-{}", kind.name())),
            Convention::OpenCv,
        );
        let (w, h) = (self.intrinsics.width, self.intrinsics.height);
        let wpu = depth_world_per_unit(&self.depths);
        for (i, pose) in self.poses.iter().enumerate() {
            let name = format!("{i:04}");
            s.frames.push(Frame {
                image_path: PathBuf::from(format!("rgb/{name}.png")),
                intrinsics: self.intrinsics,
                pose: *pose,
                split: Split::Train,
                depth: Some(DepthSource {
                    path: PathBuf::from(format!("depth/{name}.png")),
                    encoding: DepthEncoding::Png16 { world_per_unit: wpu },
                    kind: DepthKind::Metric,
                }),
                normal_path: Some(PathBuf::from(format!("normal/{name}.npy"))),
                mask_path: Some(PathBuf::from(format!("mask/{name}.png"))),
                name,
            });
        }
        s.heldout = (0..self.poses.len()).step_by(8).collect();
        s.bounds = self.bounds;
        s.normalization = Normalization::fit_box(&self.bounds, 0.1);
        s.normalization_source = "synthetic scene bounds".to_string();
        s.kind = match kind {
            SceneKindSynth::Room => SceneKind::Indoor,
            SceneKindSynth::Object => SceneKind::Object,
        };
        s.background = Background::White;
        s.images = self.images.clone();
        s.depths = self
            .depths
            .iter()
            .map(|d| {
                let data = depth_units(d, wpu);
                Some(DepthMap { width: w, height: h, data, world_per_unit: wpu, kind: DepthKind::Metric })
            })
            .collect();
        s.normals = self
            .normals
            .iter()
            .map(|n| Some(NormalMap { width: w, height: h, data: n.iter().map(|&v| NormalMap::encode(v)).collect() }))
            .collect();
        s.masks = self.masks.iter().map(|m| Some(Mask { width: w, height: h, data: m.clone() })).collect();
        s
    }
}

/// What went wrong writing a synthetic scene.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("{}: {cause}", path.display())]
    Io { path: PathBuf, cause: std::io::Error },
    #[error(transparent)]
    Mesh(#[from] MeshIoError),
    #[error(transparent)]
    Data(#[from] data::DataError),
    #[error("{}: cannot encode the scene description: {cause}", path.display())]
    Json { path: PathBuf, cause: serde_json::Error },
    #[error("{}: cannot use this mesh as the object: {reason}", path.display())]
    InvalidMesh { path: PathBuf, reason: String },
}

/// What [`write`] produced.
#[derive(Debug, Clone, Serialize)]
pub struct SynthSummary {
    pub dir: PathBuf,
    /// The ground-truth mesh (binary PLY with face labels).
    pub mesh_path: PathBuf,
    /// The scene description (`scene.json`).
    pub info_path: PathBuf,
    /// The `transforms.json` of the scene folder.
    pub transforms_path: PathBuf,
    /// The MonoSDF-format copy.
    pub monosdf_dir: PathBuf,
    pub views: usize,
    pub width: u32,
    pub height: u32,
    pub vertices: usize,
    pub faces: usize,
    /// Faces per label: wall, floor, ceiling, object.
    pub label_counts: [usize; 4],
}

impl std::fmt::Display for SynthSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [w, fl, c, o] = self.label_counts;
        writeln!(f, "scene          {}", self.dir.display())?;
        writeln!(f, "views          {} at {}×{}", self.views, self.width, self.height)?;
        writeln!(
            f,
            "ground truth   {} ({} vertices, {} faces: {w} wall, {fl} floor, {c} ceiling, {o} object)",
            self.mesh_path.display(),
            self.vertices,
            self.faces
        )?;
        writeln!(f, "transforms     {}", self.transforms_path.display())?;
        writeln!(f, "monosdf        {}", self.monosdf_dir.display())?;
        write!(f, "description    {}", self.info_path.display())
    }
}

#[derive(Serialize)]
struct SceneInfo<'a> {
    kind: SceneKindSynth,
    seed: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    object: Option<&'a ObjectInfo>,
    views: usize,
    width: u32,
    height: u32,
    fov_x_deg: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    camera_elevation_deg: Option<(f64, f64)>,
    world_frame: &'static str,
    bounds: Aabb,
    normalization: Normalization,
    mesh: &'static str,
    labels: std::collections::BTreeMap<u8, &'static str>,
    label_face_counts: std::collections::BTreeMap<&'static str, usize>,
    vertices: usize,
    faces: usize,
    depth: &'static str,
    depth_world_per_unit: f64,
    normals: &'static str,
    masks: &'static str,
    heldout: &'a [usize],
}

/// Writes a scene folder: `mesh_gt.ply` (binary PLY with face labels), `scene.json` (what
/// the scene is), the `transforms.json` format (with `rgb/`, `depth/` …) and, under
/// `monosdf/`, the MonoSDF format.
pub fn write(scene: &SynthScene, dir: &Path) -> Result<SynthSummary, SynthError> {
    geom::create_dir_all(dir).map_err(|e| SynthError::Io { path: dir.to_path_buf(), cause: e })?;
    let mesh_path = dir.join("mesh_gt.ply");
    geom::ply::write(&mesh_path, &scene.mesh)?;

    let ds = scene.to_scene();
    let counts = scene.label_counts();
    let names = ["wall", "floor", "ceiling", "object"];
    let info = SceneInfo {
        kind: scene.config.kind,
        seed: scene.config.seed,
        object: scene.object.as_ref(),
        views: scene.poses.len(),
        width: scene.intrinsics.width,
        height: scene.intrinsics.height,
        fov_x_deg: scene.fov_x_deg,
        camera_elevation_deg: (scene.config.kind == SceneKindSynth::Object).then_some(scene.config.elevation_deg),
        world_frame: "metres, z up, floor/ground at z = 0; poses camera-to-world, OpenCV camera axes (x right, y down, z forward)",
        bounds: scene.bounds,
        normalization: ds.normalization,
        mesh: "mesh_gt.ply: binary little-endian PLY, world frame, face property 'label'",
        labels: [(label::WALL, "wall"), (label::FLOOR, "floor"), (label::CEILING, "ceiling"), (label::OBJECT, "object")].into_iter().collect(),
        label_face_counts: names.iter().copied().zip(counts).collect(),
        vertices: scene.mesh.vertices.len(),
        faces: scene.mesh.faces.len(),
        depth: "z-depth (along the optical axis) in metres, 16-bit PNG times depth_world_per_unit, 0 = nothing hit",
        depth_world_per_unit: depth_world_per_unit(&scene.depths),
        normals: "camera space, OpenCV axes, unit, facing the camera",
        masks: match scene.config.kind {
            SceneKindSynth::Room => "every pixel (the room is closed)",
            SceneKindSynth::Object => "pixels that see the object (not the ground)",
        },
        heldout: &ds.heldout,
    };
    let info_path = dir.join("scene.json");
    let json = serde_json::to_vec_pretty(&info).map_err(|e| SynthError::Json { path: info_path.clone(), cause: e })?;
    geom::write_atomic(&info_path, &json).map_err(|e| SynthError::Io { path: info_path.clone(), cause: e })?;

    data::formats::transforms_json::write(&ds, dir)?;
    let monosdf_dir = dir.join("monosdf");
    data::formats::idr_npz::write(&ds, &monosdf_dir)?;
    Ok(SynthSummary {
        dir: dir.to_path_buf(),
        mesh_path,
        info_path,
        transforms_path: dir.join("transforms.json"),
        monosdf_dir,
        views: scene.poses.len(),
        width: scene.intrinsics.width,
        height: scene.intrinsics.height,
        vertices: scene.mesh.vertices.len(),
        faces: scene.mesh.faces.len(),
        label_counts: counts,
    })
}

#[cfg(test)]
mod suite_tests;
#[cfg(test)]
mod tests;
