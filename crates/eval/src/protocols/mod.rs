//! The evaluation protocols, each reproducing the script its numbers are compared with:
//!
//! | name | source | culling | points | threshold | units |
//! |---|---|---|---|---|---|
//! | `neural-rgbd` | GO-Surf / Neural RGB-D | subdivide to 1.5 cm, scene bounds ± 2 cm, frustum + occlusion (2 cm), both meshes | 1 per cm² of each mesh | ≤ 5 cm (and 2 cm) | m |
//! | `replica` | NICE-SLAM / MonoSDF | frustum only, both meshes | 200 000 per mesh | < 5 cm (and 2 cm) | cm |
//! | `scannet` | MonoSDF (from Manhattan-SDF) | none | mesh vertices, 2 cm voxel centroids | < 5 cm (and 2 cm) | m |
//! | `dtu-like` | DTU's evaluation, for objects | none | dense samples, voxel 0.2 % of the GT diagonal | < 0.5 % of the diagonal; distances ≥ 3 % left out of the means | scene units |
//!
//! Each protocol's parameters are a struct with documented defaults (the source's
//! settings); [`Protocol::from_str`](std::str::FromStr) gives the defaults by name.

pub mod dtu;
pub mod neural_rgbd;
pub mod replica;
pub mod scannet;

pub use dtu::DtuLikeParams;
pub use neural_rgbd::NeuralRgbdParams;
pub use replica::ReplicaParams;
pub use scannet::ScannetParams;

use crate::cull::View;
use crate::error::{MeshName, Role};
use crate::metrics::{compare, Metrics, PointSet};
use crate::sample::SurfaceSamples;
use crate::EvalError;
use geom::{Aabb, TriMesh};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// An evaluation protocol and its parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "protocol", rename_all = "kebab-case")]
pub enum Protocol {
    NeuralRgbd(NeuralRgbdParams),
    Replica(ReplicaParams),
    Scannet(ScannetParams),
    DtuLike(DtuLikeParams),
}

impl Protocol {
    /// The names [`std::str::FromStr`] accepts.
    pub const NAMES: [&'static str; 4] = ["neural-rgbd", "replica", "scannet", "dtu-like"];

    pub fn name(&self) -> &'static str {
        match self {
            Protocol::NeuralRgbd(_) => "neural-rgbd",
            Protocol::Replica(_) => "replica",
            Protocol::Scannet(_) => "scannet",
            Protocol::DtuLike(_) => "dtu-like",
        }
    }
}

impl std::fmt::Display for Protocol {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Protocol {
    type Err = EvalError;

    /// A protocol with its source's settings, by name: one of [`Protocol::NAMES`]
    /// (case-insensitive, `_` for `-` accepted; `go-surf` and `dtu` are aliases).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().replace('_', "-").as_str() {
            "neural-rgbd" | "neuralrgbd" | "gosurf" | "go-surf" => {
                Ok(Protocol::NeuralRgbd(NeuralRgbdParams::default()))
            }
            "replica" => Ok(Protocol::Replica(ReplicaParams::default())),
            "scannet" => Ok(Protocol::Scannet(ScannetParams::default())),
            "dtu-like" | "dtu" => Ok(Protocol::DtuLike(DtuLikeParams::default())),
            _ => Err(EvalError::UnknownProtocol(s.to_string())),
        }
    }
}

/// Evaluates a predicted mesh against the ground truth under `protocol`.
///
/// Both meshes are in the dataset's world frame (metres for rooms: the room protocols'
/// constants are in metres); `views` are the scene's cameras in the same frame (used by
/// the protocols that cull), `bounds` the scene's region of interest (used by
/// `neural-rgbd`), `seed` drives the surface sampling (the ground truth is sampled with a
/// seed derived from it).
pub fn evaluate(
    pred: &TriMesh,
    gt: &TriMesh,
    views: &[View],
    bounds: Option<Aabb>,
    protocol: &Protocol,
    seed: u64,
) -> Result<Metrics, EvalError> {
    let names = (MeshName::new(Role::Prediction, None), MeshName::new(Role::GroundTruth, None));
    evaluate_named(pred, &names.0, gt, &names.1, views, bounds, protocol, seed)
}

/// [`evaluate`] on mesh files (`.ply` or `.obj`); errors name the file they are about.
pub fn evaluate_files(
    pred: &Path,
    gt: &Path,
    views: &[View],
    bounds: Option<Aabb>,
    protocol: &Protocol,
    seed: u64,
) -> Result<Metrics, EvalError> {
    let pred_mesh = geom::read_mesh(pred)?;
    let gt_mesh = geom::read_mesh(gt)?;
    let names = (MeshName::new(Role::Prediction, Some(pred)), MeshName::new(Role::GroundTruth, Some(gt)));
    evaluate_named(&pred_mesh, &names.0, &gt_mesh, &names.1, views, bounds, protocol, seed)
}

/// One mesh made ready for the comparison.
pub(crate) struct Prepared {
    pub set: PointSet,
    /// Faces that entered the comparison.
    pub faces: usize,
    /// What was done to the mesh, for [`Metrics::culling`].
    pub culling: String,
    pub culled: bool,
}

fn evaluate_named(
    pred: &TriMesh,
    pred_name: &MeshName,
    gt: &TriMesh,
    gt_name: &MeshName,
    views: &[View],
    bounds: Option<Aabb>,
    protocol: &Protocol,
    seed: u64,
) -> Result<Metrics, EvalError> {
    check_mesh(pred, pred_name)?;
    check_mesh(gt, gt_name)?;
    check_views(views)?;
    if let Some(b) = &bounds {
        if b.is_empty() || !b.min.is_finite() || !b.max.is_finite() {
            return Err(EvalError::InvalidParameter {
                name: "bounds",
                msg: format!("the scene bounds {b:?} are empty or not finite"),
            });
        }
    }
    let gt_seed = seed.rotate_left(32) ^ 0x9E37_79B9_7F4A_7C15;
    let (p, g, spec) = match protocol {
        Protocol::NeuralRgbd(params) => {
            params.check()?;
            let p = neural_rgbd::prepare(pred, pred_name, views, bounds, params, seed, true)?;
            let g = neural_rgbd::prepare(gt, gt_name, views, bounds, params, gt_seed, params.cull_ground_truth)?;
            (p, g, params.spec())
        }
        Protocol::Replica(params) => {
            params.check()?;
            let p = replica::prepare(pred, pred_name, views, params, seed, true)?;
            let g = replica::prepare(gt, gt_name, views, params, gt_seed, params.cull_ground_truth)?;
            (p, g, params.spec())
        }
        Protocol::Scannet(params) => {
            params.check()?;
            let p = scannet::prepare(pred, pred_name, params)?;
            let g = scannet::prepare(gt, gt_name, params)?;
            (p, g, params.spec())
        }
        Protocol::DtuLike(params) => {
            params.check()?;
            let diagonal = gt.bounds().diagonal();
            if diagonal.is_nan() || diagonal <= 0.0 {
                return Err(gt_name.empty("its bounding box has no extent", "check the ground-truth mesh"));
            }
            let p = dtu::prepare(pred, pred_name, params, diagonal, seed)?;
            let g = dtu::prepare(gt, gt_name, params, diagonal, gt_seed)?;
            (p, g, params.spec(diagonal))
        }
    };
    let mut m = compare(&p.set, &g.set, &spec);
    m.protocol = protocol.name().to_string();
    m.faces_pred = p.faces;
    m.faces_gt = g.faces;
    m.culling = format!("prediction: {}; ground truth: {}", p.culling, g.culling);
    m.gt_culled = g.culled;
    m.seed = seed;
    Ok(m)
}

/// Checks that every named parameter is positive and finite.
pub(crate) fn check_positive(params: &[(&'static str, f64)]) -> Result<(), EvalError> {
    for &(name, v) in params {
        if !(v > 0.0 && v.is_finite()) {
            return Err(EvalError::InvalidParameter { name, msg: format!("must be positive and finite, got {v}") });
        }
    }
    Ok(())
}

fn check_mesh(mesh: &TriMesh, name: &MeshName) -> Result<(), EvalError> {
    mesh.validate().map_err(|msg| name.invalid(msg))?;
    if mesh.faces.is_empty() {
        return Err(name.empty("the mesh has no faces", "check that the file holds a triangle mesh"));
    }
    Ok(())
}

fn check_views(views: &[View]) -> Result<(), EvalError> {
    for (index, v) in views.iter().enumerate() {
        v.intrinsics.validate().map_err(|msg| EvalError::InvalidView { index, msg })?;
        let r = v.pose.rotation.to_cols_array();
        if !r.iter().all(|x| x.is_finite()) || !v.pose.translation.is_finite() {
            return Err(EvalError::InvalidView { index, msg: "the pose is not finite".into() });
        }
    }
    Ok(())
}

/// Surface samples as a point set, with the face labels carried to the points.
pub(crate) fn samples_to_set(mesh: &TriMesh, s: SurfaceSamples) -> PointSet {
    let labels = mesh.face_labels.as_ref().map(|l| s.faces.iter().map(|&f| l[f as usize]).collect());
    PointSet { points: s.points, normals: s.normals, labels }
}

/// The error for a mesh that culling emptied.
pub(crate) fn culled_away(name: &MeshName, views: usize, protocol: &str) -> EvalError {
    name.empty(
        format!("protocol {protocol} culled every face: none is seen by any of the {views} views"),
        "check that the mesh and the cameras are in the same world frame and units",
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use geom::{Intrinsics, Pose};

    #[test]
    fn names_parse_and_configs_round_trip() {
        for name in Protocol::NAMES {
            let p: Protocol = name.parse().unwrap();
            assert_eq!(p.name(), name);
            assert_eq!(p.to_string(), name);
        }
        assert_eq!("Neural_RGBD".parse::<Protocol>().unwrap().name(), "neural-rgbd");
        // A config names the protocol and overrides only what it lists.
        let p: Protocol = serde_json::from_str(r#"{"protocol": "neural-rgbd", "min_views": 4}"#).unwrap();
        assert_eq!(p, Protocol::NeuralRgbd(NeuralRgbdParams { min_views: 4, ..Default::default() }));
        let json = serde_json::to_string(&Protocol::Replica(ReplicaParams::default())).unwrap();
        assert!(json.contains(r#""protocol":"replica""#) && json.contains(r#""samples":200000"#), "{json}");
        assert_eq!(serde_json::from_str::<Protocol>(&json).unwrap(), Protocol::Replica(ReplicaParams::default()));
    }

    #[test]
    fn view_selection_follows_go_surf() {
        let v = View::new(Intrinsics::pinhole(1.0, 1.0, 1.0, 1.0, 2, 2), Pose::IDENTITY);
        // GO-Surf: step = N // 300, frames with i % step == 0.
        assert_eq!(neural_rgbd::select_views(&vec![v; 599], Some(300)).len(), 599);
        assert_eq!(neural_rgbd::select_views(&vec![v; 600], Some(300)).len(), 300);
        assert_eq!(neural_rgbd::select_views(&vec![v; 1000], Some(300)).len(), 334);
        assert_eq!(neural_rgbd::select_views(&vec![v; 1000], None).len(), 1000);
    }

    #[test]
    fn bad_parameters_are_refused() {
        let mesh = TriMesh {
            vertices: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            faces: vec![[0, 1, 2]],
            ..Default::default()
        };
        let p = Protocol::Scannet(ScannetParams { voxel: -1.0, ..Default::default() });
        assert!(matches!(
            evaluate(&mesh, &mesh, &[], None, &p, 0),
            Err(EvalError::InvalidParameter { name: "voxel", .. })
        ));
        let p = Protocol::NeuralRgbd(NeuralRgbdParams { max_views: Some(0), ..Default::default() });
        assert!(matches!(evaluate(&mesh, &mesh, &[], None, &p, 0), Err(EvalError::InvalidParameter { .. })));
    }
}
