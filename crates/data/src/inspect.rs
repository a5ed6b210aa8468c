//! A summary of a loaded scene, for people (`Display`) and machines (`serde`).

use crate::scene::{Scene, Split};
use geom::{Aabb, Intrinsics, Normalization};
use serde::Serialize;

/// What `nerfprior inspect` prints.
#[derive(Debug, Clone, Serialize)]
pub struct Inspection {
    pub format: String,
    pub source: String,
    /// Number of frames.
    pub frames: usize,
    pub train_frames: usize,
    pub heldout_frames: usize,
    /// Image size of the first frame (see `warnings` when sizes differ).
    pub width: u32,
    pub height: u32,
    /// Intrinsics of the first frame.
    pub intrinsics: Intrinsics,
    /// True when every frame shares the first frame's intrinsics.
    pub shared_intrinsics: bool,
    /// How the poses were stored (they are OpenCV in memory).
    pub convention: String,
    pub kind: String,
    /// How the kind was decided.
    pub kind_source: String,
    /// Region of interest, world frame.
    pub bounds: Aabb,
    pub normalization: Normalization,
    pub normalization_source: String,
    pub has_depth: bool,
    /// "metric", "relative" or null.
    pub depth_kind: Option<String>,
    pub has_normals: bool,
    pub has_masks: bool,
    pub sparse_points: usize,
    pub aabb_scale: Option<f64>,
    /// Frames per split as stored by the dataset: [train, val, test].
    pub dataset_splits: [usize; 3],
    pub warnings: Vec<String>,
}

impl Inspection {
    pub fn of(scene: &Scene) -> Self {
        let first =
            scene.frames.first().map(|f| f.intrinsics).unwrap_or_else(|| Intrinsics::pinhole(1.0, 1.0, 0.0, 0.0, 0, 0));
        let count = |s: Split| scene.frames.iter().filter(|f| f.split == s).count();
        Inspection {
            format: scene.format.name().to_string(),
            source: scene.source.display().to_string(),
            frames: scene.frames.len(),
            train_frames: scene.frames.len() - scene.heldout.len(),
            heldout_frames: scene.heldout.len(),
            width: first.width,
            height: first.height,
            intrinsics: first,
            shared_intrinsics: scene.frames.iter().all(|f| f.intrinsics == first),
            convention: format!("{:?}", scene.source_convention).to_lowercase(),
            kind: format!("{:?}", scene.kind).to_lowercase(),
            kind_source: scene.kind_source.clone(),
            bounds: scene.bounds,
            normalization: scene.normalization,
            normalization_source: scene.normalization_source.clone(),
            has_depth: scene.has_depth(),
            depth_kind: scene
                .frames
                .iter()
                .find_map(|f| f.depth.as_ref())
                .map(|d| format!("{:?}", d.kind).to_lowercase()),
            has_normals: scene.has_normals(),
            has_masks: scene.has_masks(),
            sparse_points: scene.points.len(),
            aabb_scale: scene.aabb_scale,
            dataset_splits: [count(Split::Train), count(Split::Val), count(Split::Test)],
            warnings: scene.warnings.clone(),
        }
    }
}

fn v3(v: glam::DVec3) -> String {
    format!("({:.4}, {:.4}, {:.4})", v.x, v.y, v.z)
}

impl std::fmt::Display for Inspection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let k = &self.intrinsics;
        let yes = |b: bool| if b { "yes" } else { "no" };
        writeln!(f, "source         {}", self.source)?;
        writeln!(f, "format         {}", self.format)?;
        writeln!(f, "kind           {} ({})", self.kind, self.kind_source)?;
        writeln!(
            f,
            "frames         {} ({} train, {} held out; dataset splits train/val/test {}/{}/{})",
            self.frames,
            self.train_frames,
            self.heldout_frames,
            self.dataset_splits[0],
            self.dataset_splits[1],
            self.dataset_splits[2]
        )?;
        writeln!(f, "resolution     {}×{}", self.width, self.height)?;
        writeln!(
            f,
            "intrinsics     fx {:.3}  fy {:.3}  cx {:.3}  cy {:.3}{}",
            k.fx,
            k.fy,
            k.cx,
            k.cy,
            if self.shared_intrinsics { " (all frames)" } else { " (first frame; frames differ)" }
        )?;
        if let Some(fe) = &k.fisheye {
            writeln!(
                f,
                "fisheye        k1 {:.6}  k2 {:.6}  k3 {:.6}  k4 {:.6} (OpenCV fisheye)",
                fe.k1, fe.k2, fe.k3, fe.k4
            )?;
        }
        let d = &k.distortion;
        if !d.is_none() {
            writeln!(
                f,
                "distortion     k1 {:.6}  k2 {:.6}  p1 {:.6}  p2 {:.6}  k3 {:.6}",
                d.k1, d.k2, d.p1, d.p2, d.k3
            )?;
        }
        writeln!(f, "convention     poses stored as {} (converted to OpenCV on load)", self.convention)?;
        writeln!(
            f,
            "bounds (world) min {}  max {}  size {}",
            v3(self.bounds.min),
            v3(self.bounds.max),
            v3(self.bounds.extent())
        )?;
        writeln!(
            f,
            "normalisation  x_norm = {:.6} · (x_world − {})   [{}]",
            self.normalization.scale,
            v3(self.normalization.center),
            self.normalization_source
        )?;
        writeln!(
            f,
            "cues           depth: {}  normals: {}  masks: {}  sparse points: {}",
            self.depth_kind.as_deref().unwrap_or("no"),
            yes(self.has_normals),
            yes(self.has_masks),
            self.sparse_points
        )?;
        if let Some(s) = self.aabb_scale {
            writeln!(f, "aabb_scale     {s}")?;
        }
        if self.warnings.is_empty() {
            writeln!(f, "warnings       none")?;
        } else {
            for w in &self.warnings {
                writeln!(f, "warning        {w}")?;
            }
        }
        Ok(())
    }
}
