//! The one scene type every loader produces.
//!
//! A [`Scene`] is first *described* (frames, cameras, poses and the paths of every image
//! and cue, read from the format's metadata) and then, optionally, *decoded* (pixels read
//! in parallel into compact 8-bit / 16-bit buffers). Poses are camera-to-world in the
//! dataset's world frame, OpenCV camera axes; the [`Normalization`] maps that world frame
//! into the normalised frame used for training, and back.

use crate::image::{DepthMap, Image8, Mask, NormalMap};
use geom::{Aabb, Convention, Intrinsics, Normalization, Pose};
use glam::DVec3;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The input formats the loaders understand.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Format {
    /// NeRF-synthetic / instant-ngp `transforms*.json`.
    TransformsJson,
    /// IDR / NeuS / MonoSDF `cameras.npz` with `*_rgb.png` and optional cue files.
    IdrNpz,
    /// Neural RGB-D: `images/`, `depth/`, `poses.txt`, `focal.txt`.
    NeuralRgbd,
    /// COLMAP sparse model (`cameras`, `images`, `points3D`, text or binary).
    Colmap,
    /// 7-Scenes style RGB-D frames (`frame-N.color.*`, `frame-N.depth.png`, `frame-N.pose.txt`).
    RgbdFrames,
    /// ScanNet's exported layout: `color/`, `depth/`, `pose/`, `intrinsic/`.
    Scannet,
    /// Replica as NICE-SLAM ships it: `results/frameNNNNNN.jpg`, `results/depthNNNNNN.png`, `traj.txt`.
    Replica,
    /// Record3D's export: `metadata` (JSON) and `rgbd/N.jpg`.
    Record3d,
    /// Polycam's raw export: `keyframes/` with `images/`, `cameras/` (and their `corrected_` versions).
    Polycam,
}

impl Format {
    pub fn name(&self) -> &'static str {
        match self {
            Format::TransformsJson => "transforms-json",
            Format::IdrNpz => "idr-npz",
            Format::NeuralRgbd => "neural-rgbd",
            Format::Colmap => "colmap",
            Format::RgbdFrames => "rgbd-frames",
            Format::Scannet => "scannet",
            Format::Replica => "replica",
            Format::Record3d => "record3d",
            Format::Polycam => "polycam",
        }
    }
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Which split the dataset itself assigns a frame to (before our held-out rule).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Val,
    Test,
}

/// How depth values are stored on disk.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum DepthEncoding {
    /// 16-bit PNG; `world_per_unit` world units per stored integer, 0 = invalid
    /// (7-Scenes and Neural RGB-D: millimetres, so 0.001 for a world in metres).
    Png16 { world_per_unit: f64 },
    /// `.npy` float array of shape (H, W) or (1, H, W), values times `world_per_unit`
    /// give world units; non-positive or non-finite values are invalid.
    Npy { world_per_unit: f64 },
}

/// Whether depth values are metric (RGB-D sensors, renders) or only relative
/// (monocular estimates, correct up to scale and shift).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthKind {
    Metric,
    Relative,
}

/// A depth file of one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthSource {
    pub path: PathBuf,
    pub encoding: DepthEncoding,
    pub kind: DepthKind,
}

/// One posed image and the paths of its cues.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// A short identifier (file stem or index).
    pub name: String,
    pub image_path: PathBuf,
    /// Camera intrinsics at the resolution the frame is used at (after downscaling).
    pub intrinsics: Intrinsics,
    /// Camera-to-world, OpenCV axes, dataset world frame.
    pub pose: Pose,
    pub split: Split,
    pub depth: Option<DepthSource>,
    /// Camera-space normals (OpenCV axes): `.npy` (3, H, W) in [0, 1] as MonoSDF stores them.
    pub normal_path: Option<PathBuf>,
    /// Foreground mask: `.npy` (H, W), or an image whose non-zero pixels are foreground.
    pub mask_path: Option<PathBuf>,
}

impl Frame {
    /// A training frame with neither normals nor a mask (most formats carry neither).
    pub fn train(
        name: String,
        image_path: PathBuf,
        intrinsics: Intrinsics,
        pose: Pose,
        depth: Option<DepthSource>,
    ) -> Self {
        Frame { name, image_path, intrinsics, pose, split: Split::Train, depth, normal_path: None, mask_path: None }
    }
}

/// What the scene is, as far as the cameras tell: seen from inside (a room) or from
/// outside (an object). Presets and initialisation follow it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SceneKind {
    Indoor,
    Object,
}

/// Colour used where an RGBA image is transparent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Background {
    White,
    Black,
}

/// Options for loading a scene.
#[derive(Debug, Clone)]
pub struct LoadOptions {
    /// Integer downscale factor for images, cues and intrinsics (1 = full resolution).
    pub downscale: u32,
    /// Decode pixels (images and cues); `false` reads metadata only.
    pub decode: bool,
    /// Every `holdout_every`-th frame (indices 0, N, 2N, …) is held out for evaluation,
    /// unless the dataset ships its own test split. 0 disables the hold-out.
    pub holdout_every: usize,
    /// Background for RGBA images.
    pub background: Background,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions { downscale: 1, decode: true, holdout_every: 8, background: Background::White }
    }
}

/// A loaded scene: frames in the dataset's world frame, their pixels when decoded, and the
/// normalisation into the training frame.
#[derive(Debug, Clone)]
pub struct Scene {
    pub format: Format,
    /// The file or folder the scene was loaded from.
    pub source: PathBuf,
    /// The convention the poses were stored in (they are OpenCV in memory).
    pub source_convention: Convention,
    pub frames: Vec<Frame>,
    /// Indices into `frames` of the held-out (evaluation) views.
    pub heldout: Vec<usize>,
    /// Sparse 3D points in the world frame (COLMAP `points3D`), possibly empty.
    pub points: Vec<DVec3>,
    /// instant-ngp's `aabb_scale`, when the dataset gives one.
    pub aabb_scale: Option<f64>,
    /// The region the dataset itself declares to hold the scene, in the world frame (for
    /// instant-ngp files: the `aabb_scale` cube mapped back through `scale` and `offset`).
    /// Used for the bounds when no depth says better.
    pub declared_bounds: Option<Aabb>,
    /// Region of interest in the world frame.
    pub bounds: Aabb,
    /// World ↔ normalised training frame.
    pub normalization: Normalization,
    /// Where the normalisation came from ("cameras.npz scale_mat_0", "camera positions and depth", …).
    pub normalization_source: String,
    pub kind: SceneKind,
    /// How the kind was decided, in words.
    pub kind_source: String,
    /// The colour transparent pixels of RGBA images were composited on.
    pub background: Background,
    /// Whether any decoded image had an alpha channel (composited on [`Scene::background`]).
    /// Without one, the images show whatever lies behind the scene, so a renderer should
    /// learn that background rather than assume `background`.
    pub images_have_alpha: bool,
    /// Decoded images, one per frame (empty when not decoded).
    pub images: Vec<Image8>,
    /// Decoded depth maps (empty when not decoded; `None` where a frame has none).
    pub depths: Vec<Option<DepthMap>>,
    pub normals: Vec<Option<NormalMap>>,
    pub masks: Vec<Option<Mask>>,
    /// Things worth telling the user (odd cameras, duplicates, mixed sizes…).
    pub warnings: Vec<String>,
}

impl Scene {
    /// A short identity of what a training run sees of this scene: the frame count, the
    /// first camera's (downscaled) size, the held-out count and a hash of every frame's
    /// camera, pose and split. A checkpoint stores it so a resume on other data or at
    /// another downscale is refused instead of training a mixture.
    pub fn fingerprint(&self) -> String {
        // FNV-1a over the bits of every camera's numbers (the fisheye's where there is one),
        // pose and split.
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        let mut eat = |v: u64| {
            for b in v.to_le_bytes() {
                h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
            }
        };
        for f in &self.frames {
            let k = &f.intrinsics;
            let d = &k.distortion;
            for v in [k.fx, k.fy, k.cx, k.cy, d.k1, d.k2, d.p1, d.p2, d.k3] {
                eat(v.to_bits());
            }
            if let Some(f) = &k.fisheye {
                for v in [f.k1, f.k2, f.k3, f.k4] {
                    eat(v.to_bits());
                }
            }
            eat(((k.width as u64) << 32) | k.height as u64);
            for v in f.pose.rotation.to_cols_array().into_iter().chain(f.pose.translation.to_array()) {
                eat(v.to_bits());
            }
        }
        for &i in &self.heldout {
            eat(i as u64);
        }
        let (w, h0) = self.frames.first().map_or((0, 0), |f| (f.intrinsics.width, f.intrinsics.height));
        format!("{} frames of {w}×{h0}, {} held out, cameras {h:016x}", self.frames.len(), self.heldout.len())
    }

    /// A short identity of the capture alone: the frame count and a hash of every frame's
    /// pose, the same at any downscale and held-out split. A frozen prior stores it, so it
    /// is refused for another capture.
    pub fn capture_id(&self) -> String {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for f in &self.frames {
            for v in f.pose.rotation.to_cols_array().into_iter().chain(f.pose.translation.to_array()) {
                for b in v.to_bits().to_le_bytes() {
                    h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
                }
            }
        }
        format!("{} cameras {h:016x}", self.frames.len())
    }

    /// `None` when a checkpoint's stored fingerprint (`None` for checkpoints older than
    /// fingerprints) matches this scene's [`Scene::fingerprint`], else both, in words, for
    /// the refusal to name.
    pub fn fingerprint_mismatch(&self, stored: Option<&str>) -> Option<String> {
        let this = self.fingerprint();
        stored.filter(|s| *s != this).map(|s| format!("{s}; this one: {this}"))
    }

    /// An empty scene of `format`, to be filled by a loader.
    pub fn empty(format: Format, source: PathBuf, source_convention: Convention) -> Self {
        Scene {
            format,
            source,
            source_convention,
            frames: Vec::new(),
            heldout: Vec::new(),
            points: Vec::new(),
            aabb_scale: None,
            declared_bounds: None,
            bounds: Aabb::EMPTY,
            normalization: Normalization::IDENTITY,
            normalization_source: String::new(),
            kind: SceneKind::Object,
            kind_source: String::new(),
            background: Background::White,
            images_have_alpha: false,
            images: Vec::new(),
            depths: Vec::new(),
            normals: Vec::new(),
            masks: Vec::new(),
            warnings: Vec::new(),
        }
    }

    pub fn is_decoded(&self) -> bool {
        !self.images.is_empty() || self.frames.is_empty()
    }

    pub fn has_depth(&self) -> bool {
        self.frames.iter().any(|f| f.depth.is_some())
    }

    pub fn has_normals(&self) -> bool {
        self.frames.iter().any(|f| f.normal_path.is_some())
    }

    pub fn has_masks(&self) -> bool {
        self.frames.iter().any(|f| f.mask_path.is_some()) || self.masks.iter().any(|m| m.is_some())
    }

    /// Indices of the training frames (everything not held out).
    pub fn train_indices(&self) -> Vec<usize> {
        (0..self.frames.len()).filter(|i| !self.heldout.contains(i)).collect()
    }

    /// Camera centres in the world frame.
    pub fn camera_centers(&self) -> Vec<DVec3> {
        self.frames.iter().map(|f| f.pose.center()).collect()
    }

    /// Whether more than half of the cameras lie inside `bounds` (a scene seen from inside).
    pub fn most_cameras_inside(&self, bounds: &Aabb) -> bool {
        let inside = self.frames.iter().filter(|f| bounds.contains(f.pose.center())).count();
        inside * 2 > self.frames.len()
    }
}
