//! `dtu-like`: DTU's evaluation (the MATLAB scripts and their Python port
//! `DTUeval-python/eval.py`) carried over to objects in any units.
//!
//! DTU, in millimetres: the predicted mesh is sampled densely and thinned to one point
//! per 0.2 mm; accuracy is the mean distance from those points to the ground-truth scan,
//! completeness the mean distance back; distances of 20 mm or more are *left out* of both
//! means as outliers (`dist[dist < max_dist].mean()`), and the overall score is their mean.
//! Scenes here come in any units, so lengths are fractions of the ground truth's
//! bounding-box diagonal `D`:
//! * down-sampling: voxel centroids ([`crate::voxel`]) with voxels of 0.2 % of `D`,
//!   after sampling `4 · area / voxel²` points (at most 4 M) on each mesh. This is
//!   coarser than DTU's 0.2 mm on a DTU-sized object and uses voxels instead of DTU's
//!   radius thinning; both give a roughly uniform density;
//! * the outlier cap: 3 % of `D`. DTU's objects span several hundred millimetres, so
//!   its 20 mm cap is a few per cent of their size;
//! * precision, recall and F-score at 0.5 % of `D` (DTU reports none; this is for
//!   comparison across scenes only, not a DTU number).
//!
//! Not reproduced: DTU's observation mask (predicted points outside the volume the
//! cameras saw are dropped) and ground plane (ground-truth points below the table are
//! dropped); neither is known for a general object scene. Distances are in scene units.

use super::{samples_to_set, Prepared};
use crate::error::MeshName;
use crate::metrics::{CompareSpec, PointSet};
use crate::sample::sample_surface;
use crate::voxel::voxel_down_sample;
use crate::EvalError;
use geom::TriMesh;
use serde::{Deserialize, Serialize};

/// Parameters of `dtu-like`, as fractions of the ground truth's bounding-box diagonal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DtuLikeParams {
    /// Voxel of the down-sampling (0.2 % of the diagonal).
    pub voxel_fraction: f64,
    /// Distances at or above this are left out of the means (3 % of the diagonal).
    pub cap_fraction: f64,
    /// Precision/recall threshold, counted with `<` (0.5 % of the diagonal).
    pub threshold_fraction: f64,
    /// Samples drawn per voxel-sized patch of surface before down-sampling.
    pub samples_per_voxel_area: f64,
    /// At most this many samples per mesh.
    pub max_samples: usize,
}

impl Default for DtuLikeParams {
    fn default() -> Self {
        DtuLikeParams {
            voxel_fraction: 0.002,
            cap_fraction: 0.03,
            threshold_fraction: 0.005,
            samples_per_voxel_area: 4.0,
            max_samples: 4_000_000,
        }
    }
}

impl DtuLikeParams {
    pub(crate) fn check(&self) -> Result<(), EvalError> {
        super::check_positive(&[
            ("voxel_fraction", self.voxel_fraction),
            ("cap_fraction", self.cap_fraction),
            ("threshold_fraction", self.threshold_fraction),
            ("samples_per_voxel_area", self.samples_per_voxel_area),
        ])?;
        if self.max_samples == 0 {
            return Err(EvalError::InvalidParameter { name: "max_samples", msg: "must be at least 1".into() });
        }
        Ok(())
    }

    pub(crate) fn spec(&self, diagonal: f64) -> CompareSpec {
        CompareSpec {
            threshold: self.threshold_fraction * diagonal,
            inclusive: false,
            fine_threshold: None,
            cap: Some(self.cap_fraction * diagonal),
            report_scale: 1.0,
            unit: "scene units".into(),
        }
    }
}

pub(crate) fn prepare(
    mesh: &TriMesh,
    name: &MeshName,
    params: &DtuLikeParams,
    diagonal: f64,
    seed: u64,
) -> Result<Prepared, EvalError> {
    let voxel = params.voxel_fraction * diagonal;
    let want = (params.samples_per_voxel_area * mesh.area() / (voxel * voxel)).ceil();
    let n = if want.is_finite() { (want as usize).clamp(1, params.max_samples) } else { params.max_samples };
    let s = sample_surface(mesh, n, seed);
    if s.is_empty() {
        return Err(name.empty("its faces have no area", "check the mesh"));
    }
    let sampled = samples_to_set(mesh, s);
    let d = voxel_down_sample(&sampled.points, Some(&sampled.normals), voxel)?;
    let labels = sampled.labels.as_ref().map(|l| d.representative.iter().map(|&r| l[r as usize]).collect());
    let set = PointSet { points: d.points, normals: d.normals.unwrap_or_default(), labels };
    Ok(Prepared {
        set,
        faces: mesh.faces.len(),
        culling: format!("none ({n} samples thinned to voxels of {voxel:.4e})"),
        culled: false,
    })
}
