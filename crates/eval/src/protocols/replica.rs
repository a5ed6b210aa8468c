//! `replica`: the protocol of NICE-SLAM's `eval_recon.py` on Replica, as MonoSDF uses it.
//!
//! 1. Cull each mesh (the prediction, and the ground truth: NICE-SLAM ships ground truth
//!    culled the same way) by the cameras: a face is removed when all three corners lie
//!    outside every camera's frustum (`0 < u < W`, `0 < v < H`, `z ≥ 0`, no occlusion
//!    test, no subdivision), as NICE-SLAM's `cull_mesh.py`;
//! 2. sample 200 000 points on each mesh (`trimesh.sample.sample_surface`) with their face
//!    normals;
//! 3. accuracy and completeness as mean nearest-neighbour distances, reported in cm, and
//!    precision/recall with `< 5 cm` (NICE-SLAM's "completion ratio" is our recall),
//!    reported in %. The normal consistency, F-score and the 2 cm figures come from the
//!    same samples (MonoSDF reports the F-score; NICE-SLAM does not).
//!
//! The meshes must be in metres: the 5 cm threshold and the conversion to cm assume it.

use super::{culled_away, samples_to_set, Prepared};
use crate::cull::{self, FrustumRule, View};
use crate::error::MeshName;
use crate::metrics::CompareSpec;
use crate::sample::sample_surface;
use crate::EvalError;
use geom::TriMesh;
use serde::{Deserialize, Serialize};

/// Parameters of `replica`; lengths in the meshes' units (metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ReplicaParams {
    /// Points sampled on each mesh (NICE-SLAM: 200 000).
    pub samples: usize,
    /// Precision/recall threshold, counted with `<` (5 cm).
    pub threshold: f64,
    /// The finer threshold reported next to it (2 cm).
    pub fine_threshold: f64,
    /// Cull the ground truth by the same cameras.
    pub cull_ground_truth: bool,
}

impl Default for ReplicaParams {
    fn default() -> Self {
        ReplicaParams { samples: 200_000, threshold: 0.05, fine_threshold: 0.02, cull_ground_truth: true }
    }
}

impl ReplicaParams {
    pub(crate) fn check(&self) -> Result<(), EvalError> {
        if self.samples == 0 {
            return Err(EvalError::InvalidParameter { name: "samples", msg: "must be at least 1".into() });
        }
        super::check_positive(&[("threshold", self.threshold), ("fine_threshold", self.fine_threshold)])?;
        Ok(())
    }

    pub(crate) fn spec(&self) -> CompareSpec {
        CompareSpec {
            threshold: self.threshold,
            inclusive: false,
            fine_threshold: Some(self.fine_threshold),
            cap: None,
            report_scale: 100.0,
            unit: "cm".into(),
        }
    }
}

/// Removes the faces whose corners all lie outside every view's frustum.
pub fn cull(mesh: &TriMesh, views: &[View]) -> (TriMesh, String) {
    let counts = cull::count_observations(&mesh.vertices, views, FrustumRule::NiceSlam, None, 1);
    let keep = cull::faces_with_observed_corner(mesh, &counts, 1);
    let culled = cull::keep_faces(mesh, &keep);
    let text = format!(
        "faces with every corner outside all {} camera frusta removed (no occlusion test): {} of {} faces kept",
        views.len(),
        culled.faces.len(),
        mesh.faces.len()
    );
    (culled, text)
}

pub(crate) fn prepare(
    mesh: &TriMesh,
    name: &MeshName,
    views: &[View],
    params: &ReplicaParams,
    seed: u64,
    do_cull: bool,
) -> Result<Prepared, EvalError> {
    let (mesh, culling, culled) = if do_cull {
        if views.is_empty() {
            return Err(EvalError::NoViews { protocol: "replica" });
        }
        let (m, text) = cull(mesh, views);
        if m.faces.is_empty() {
            return Err(culled_away(name, views.len(), "replica"));
        }
        (m, text, true)
    } else {
        (mesh.clone(), "not culled".to_string(), false)
    };
    let s = sample_surface(&mesh, params.samples, seed);
    if s.is_empty() {
        return Err(name.empty("its faces have no area", "check the mesh"));
    }
    let faces = mesh.faces.len();
    Ok(Prepared { set: samples_to_set(&mesh, s), faces, culling, culled })
}
