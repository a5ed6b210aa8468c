//! `scannet`: the protocol of MonoSDF's ScanNet evaluation (`scannet_eval/evaluate.py`,
//! from Manhattan-SDF and NeuralRecon).
//!
//! 1. Take each mesh's vertices as its point set (no surface sampling, no culling);
//! 2. voxel down-sample both with 2 cm voxels (Open3D's `voxel_down_sample`: the centroid
//!    of each voxel's points, [`crate::voxel`]);
//! 3. accuracy and completeness as mean nearest-neighbour distances, precision/recall with
//!    `< 5 cm`, in metres.
//!
//! Not reproduced: MonoSDF first renders depth maps of the predicted mesh from the
//! cameras and fuses them into a TSDF to drop unobserved surface; here the meshes are
//! compared as they are. Point normals (for the normal consistency, which MonoSDF does
//! not report) are the mesh's vertex normals, or area-weighted face normals, averaged per
//! voxel; a point's label is the largest label of the faces around its voxel's first
//! vertex (so a vertex shared by a wall and an object counts as object).

use super::Prepared;
use crate::error::MeshName;
use crate::metrics::{CompareSpec, PointSet};
use crate::voxel::voxel_down_sample;
use crate::EvalError;
use geom::TriMesh;
use serde::{Deserialize, Serialize};

/// Parameters of `scannet`; lengths in the meshes' units (metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ScannetParams {
    /// Voxel size of the down-sampling (2 cm).
    pub voxel: f64,
    /// Precision/recall threshold, counted with `<` (5 cm).
    pub threshold: f64,
    /// The finer threshold reported next to it (2 cm).
    pub fine_threshold: f64,
}

impl Default for ScannetParams {
    fn default() -> Self {
        ScannetParams { voxel: 0.02, threshold: 0.05, fine_threshold: 0.02 }
    }
}

impl ScannetParams {
    pub(crate) fn check(&self) -> Result<(), EvalError> {
        super::check_positive(&[
            ("voxel", self.voxel),
            ("threshold", self.threshold),
            ("fine_threshold", self.fine_threshold),
        ])
    }

    pub(crate) fn spec(&self) -> CompareSpec {
        CompareSpec {
            threshold: self.threshold,
            inclusive: false,
            fine_threshold: Some(self.fine_threshold),
            cap: None,
            report_scale: 1.0,
            unit: "m".into(),
        }
    }
}

/// Unit vertex normals: the mesh's own when it has valid ones, else the area-weighted
/// sum of the adjacent faces' normals.
pub fn vertex_normals(mesh: &TriMesh) -> Vec<[f32; 3]> {
    if let Some(n) = &mesh.normals {
        if n.len() == mesh.vertices.len() && n.iter().all(|v| v.iter().all(|c| c.is_finite())) {
            return n.clone();
        }
    }
    let mut acc = vec![glam::DVec3::ZERO; mesh.vertices.len()];
    for (f, face) in mesh.faces.iter().enumerate() {
        // |a × b| is twice the area, so the sum is area-weighted.
        let n = mesh.face_normal_scaled(f);
        if n.is_finite() {
            for &i in face {
                acc[i as usize] += n;
            }
        }
    }
    acc.iter()
        .map(|n| {
            let u = n.try_normalize().unwrap_or(glam::DVec3::ZERO);
            [u.x as f32, u.y as f32, u.z as f32]
        })
        .collect()
}

pub(crate) fn prepare(mesh: &TriMesh, name: &MeshName, params: &ScannetParams) -> Result<Prepared, EvalError> {
    let normals = vertex_normals(mesh);
    let d = voxel_down_sample(&mesh.vertices, Some(&normals), params.voxel)?;
    if d.points.is_empty() {
        return Err(name.empty("it has no vertices", "check the mesh"));
    }
    let labels = mesh.face_labels.as_ref().map(|fl| {
        let mut vl = vec![0u8; mesh.vertices.len()];
        for (face, &l) in mesh.faces.iter().zip(fl) {
            for &i in face {
                vl[i as usize] = vl[i as usize].max(l);
            }
        }
        d.representative.iter().map(|&r| vl[r as usize]).collect()
    });
    let set = PointSet { points: d.points, normals: d.normals.unwrap_or_default(), labels };
    Ok(Prepared {
        set,
        faces: mesh.faces.len(),
        culling: format!("none (mesh vertices, {} voxel centroids)", params.voxel),
        culled: false,
    })
}
