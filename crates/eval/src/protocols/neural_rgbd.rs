//! `neural-rgbd`: the protocol of Neural RGB-D's synthetic rooms as GO-Surf evaluates them
//! (`tools/frustum_culling.py::cull_mesh`, then `tools/mesh_metrics.py::compute_metrics`).
//!
//! For each mesh (the prediction, and the ground truth unless told otherwise: GO-Surf
//! compares against `gt_mesh_culled.ply`, culled the same way):
//! 1. subdivide until every edge is at most 1.5 cm ([`crate::subdivide`]);
//! 2. keep the faces with a corner inside the scene bounds grown by 2 cm (when bounds are
//!    given; GO-Surf has one culling box per scene);
//! 3. count, for every corner, the views in which it is observed: it projects inside the
//!    image (`0 ≤ u ≤ W − 1`, `0 ≤ v ≤ H − 1`, `z > 0`), is at most 10 m deep (the far
//!    plane of the depth render), and is not behind the mesh's own depth by more than
//!    2 cm. The depth is that of the mesh *before* subdivision and bounds culling, as in
//!    GO-Surf, seen from both sides; we cast the ray from the camera to the corner with
//!    geom's BVH instead of rendering (see [`crate::cull`] for why that is the same test);
//! 4. keep the faces with a corner observed in at least `min_views` views. GO-Surf keeps
//!    `count > 3` (`min_views = 4`); the NeRFPrior authors' culling keeps any observed
//!    corner (`min_views = 1`, the default). GO-Surf uses every ⌊N/300⌋-th of N frames
//!    (`max_views`). GO-Surf can also drop faces without valid sensor depth
//!    (`--remove_missing_depth`, off by default): that needs depth maps and is not done;
//! 5. sample ⌊area · 10⁴⌋ points (one per cm² in metres) on each culled mesh with their
//!    face normals, and compare with a threshold of 5 cm counted with `≤`.

use super::{culled_away, samples_to_set, Prepared};
use crate::cull::{self, FrustumRule, Occlusion, View};
use crate::error::MeshName;
use crate::metrics::CompareSpec;
use crate::sample::sample_surface;
use crate::subdivide::subdivide_to_size;
use crate::EvalError;
use geom::{Aabb, Bvh, TriMesh};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Parameters of `neural-rgbd`; lengths in the meshes' units (metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NeuralRgbdParams {
    /// A face is kept when one of its corners is observed in at least this many views
    /// (1: the NeRFPrior authors' culling; 4: GO-Surf's `obs > 3`; 0 keeps every face).
    pub min_views: u32,
    /// Use at most about this many views, every ⌊N/max⌋-th as GO-Surf (`len // 300`);
    /// `None` uses every view.
    pub max_views: Option<usize>,
    /// Longest edge after subdivision (GO-Surf: 1.5 cm).
    pub max_edge: f64,
    /// Margin around the scene bounds (GO-Surf: 2 cm).
    pub bounds_margin: f64,
    /// How far behind the visible surface, in camera z, a corner still counts as observed
    /// (GO-Surf: 2 cm).
    pub occlusion_tolerance: f64,
    /// Far plane of the visibility test (GO-Surf renders depth up to 10 m).
    pub far: f64,
    /// Surface samples per unit area (GO-Surf: `area · 1e4`, one per cm²).
    pub samples_per_area: f64,
    /// Precision/recall threshold, counted with `≤` (GO-Surf: 5 cm).
    pub threshold: f64,
    /// The finer threshold reported next to it (2 cm).
    pub fine_threshold: f64,
    /// Cull the ground truth by the same cameras (GO-Surf's ground truth is pre-culled).
    pub cull_ground_truth: bool,
    /// Refuse subdivisions beyond this many faces (a mesh far larger than the scene).
    pub max_faces: usize,
}

impl Default for NeuralRgbdParams {
    fn default() -> Self {
        NeuralRgbdParams {
            min_views: 1,
            max_views: Some(300),
            max_edge: 0.015,
            bounds_margin: 0.02,
            occlusion_tolerance: 0.02,
            far: 10.0,
            samples_per_area: 1e4,
            threshold: 0.05,
            fine_threshold: 0.02,
            cull_ground_truth: true,
            max_faces: 60_000_000,
        }
    }
}

impl NeuralRgbdParams {
    pub(crate) fn check(&self) -> Result<(), EvalError> {
        let positive = [
            ("max_edge", self.max_edge),
            ("far", self.far),
            ("samples_per_area", self.samples_per_area),
            ("threshold", self.threshold),
            ("fine_threshold", self.fine_threshold),
        ];
        super::check_positive(&positive)?;
        for (name, v) in [("bounds_margin", self.bounds_margin), ("occlusion_tolerance", self.occlusion_tolerance)] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(EvalError::InvalidParameter {
                    name,
                    msg: format!("must be non-negative and finite, got {v}"),
                });
            }
        }
        if self.max_views == Some(0) {
            return Err(EvalError::InvalidParameter {
                name: "max_views",
                msg: "must be at least 1 (or none for every view)".into(),
            });
        }
        Ok(())
    }

    pub(crate) fn spec(&self) -> CompareSpec {
        CompareSpec {
            threshold: self.threshold,
            inclusive: true,
            fine_threshold: Some(self.fine_threshold),
            cap: None,
            report_scale: 1.0,
            unit: "m".into(),
        }
    }
}

/// The views GO-Surf would use: every ⌊N/max⌋-th (all of them when N < 2·max).
pub fn select_views(views: &[View], max_views: Option<usize>) -> Vec<View> {
    match max_views {
        Some(m) if m > 0 && views.len() >= 2 * m => views.iter().step_by(views.len() / m).copied().collect(),
        _ => views.to_vec(),
    }
}

/// Culls `mesh` as GO-Surf does (steps 1–4 above) and returns the kept faces as a mesh
/// with its labels, and a description of what was done.
pub fn cull(
    mesh: &TriMesh,
    views: &[View],
    bounds: Option<Aabb>,
    params: &NeuralRgbdParams,
) -> Result<(TriMesh, String), EvalError> {
    let views = select_views(views, params.max_views);
    // The surface that hides points: the whole input mesh, as GO-Surf renders it.
    let bvh = Bvh::build(mesh);
    // Faces whose box misses the padded bounds can have no corner inside them after any
    // subdivision, so dropping them first changes nothing and spares the subdivision.
    let start = match &bounds {
        Some(b) => cull::keep_faces(mesh, &cull::faces_overlapping_bounds(mesh, b, params.bounds_margin)),
        None => mesh.clone(),
    };
    let fine = subdivide_to_size(&start, params.max_edge, params.max_faces)?;
    let in_bounds = match &bounds {
        Some(b) => cull::faces_touching_bounds(&fine, b, params.bounds_margin),
        None => vec![true; fine.faces.len()],
    };
    // Only corners of faces still in play need the visibility count.
    let mut needed = vec![false; fine.vertices.len()];
    for (f, keep) in fine.faces.iter().zip(&in_bounds) {
        if *keep {
            for &i in f {
                needed[i as usize] = true;
            }
        }
    }
    let idx: Vec<u32> = (0..fine.vertices.len() as u32).filter(|&i| needed[i as usize]).collect();
    let pts: Vec<[f32; 3]> = idx.par_iter().map(|&i| fine.vertices[i as usize]).collect();
    let occlusion = Occlusion { bvh: &bvh, tolerance: params.occlusion_tolerance, far: params.far };
    let seen = cull::count_observations(&pts, &views, FrustumRule::GoSurf, Some(occlusion), params.min_views);
    let mut counts = vec![0u32; fine.vertices.len()];
    for (&i, c) in idx.iter().zip(seen) {
        counts[i as usize] = c;
    }
    let observed = cull::faces_with_observed_corner(&fine, &counts, params.min_views);
    let keep: Vec<bool> = in_bounds.iter().zip(&observed).map(|(a, b)| *a && *b).collect();
    let culled = cull::keep_faces(&fine, &keep);
    let bounds_text = match bounds {
        Some(_) => format!("faces with a corner inside the scene bounds ± {} kept, ", params.bounds_margin),
        None => "no scene bounds given, ".to_string(),
    };
    let text = format!(
        "subdivided to edges ≤ {} ({} faces), {bounds_text}faces with a corner observed (in the frustum, ≤ {} behind the mesh's depth, ≤ {} deep) in ≥ {} of {} views kept: {} faces",
        params.max_edge,
        fine.faces.len(),
        params.occlusion_tolerance,
        params.far,
        params.min_views,
        views.len(),
        culled.faces.len()
    );
    Ok((culled, text))
}

pub(crate) fn prepare(
    mesh: &TriMesh,
    name: &MeshName,
    views: &[View],
    bounds: Option<Aabb>,
    params: &NeuralRgbdParams,
    seed: u64,
    do_cull: bool,
) -> Result<Prepared, EvalError> {
    let (mesh, culling, culled) = if do_cull {
        if views.is_empty() {
            return Err(EvalError::NoViews { protocol: "neural-rgbd" });
        }
        let (m, text) = cull(mesh, views, bounds, params)?;
        if m.faces.is_empty() {
            return Err(culled_away(name, views.len(), "neural-rgbd"));
        }
        (m, text, true)
    } else {
        (mesh.clone(), "not culled".to_string(), false)
    };
    let n = (mesh.area() * params.samples_per_area).floor();
    if n.is_nan() || n < 1.0 {
        return Err(name.empty(
            format!(
                "its area after culling is {:.3e}, less than one sample at {} per unit area",
                mesh.area(),
                params.samples_per_area
            ),
            "check the mesh's units (the protocol expects metres)",
        ));
    }
    if n > 1e9 {
        return Err(EvalError::TooLarge {
            what: format!("{n:.0} surface samples for an area of {:.1}", mesh.area()),
            fix: "check the mesh's units (the protocol expects metres) or pass the scene's bounds".into(),
        });
    }
    let s = sample_surface(&mesh, n as usize, seed);
    let faces = mesh.faces.len();
    Ok(Prepared { set: samples_to_set(&mesh, s), faces, culling, culled })
}
