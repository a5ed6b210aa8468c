//! Surface reconstruction metrics: a predicted mesh against the ground truth, under the
//! protocols that published numbers come from (see [`protocols`] and the crate's
//! README for each protocol's details and sources).
//!
//! Building blocks, each usable alone:
//! * [`sample`]: area-weighted random points on a mesh, with face normals and indices;
//! * [`subdivide`]: split edges until none is longer than a limit (labels kept);
//! * [`voxel`]: one point per voxel, the centroid (as Open3D's `voxel_down_sample`);
//! * [`kdtree`]: nearest neighbours between large point sets, in parallel;
//! * [`cull`]: which vertices cameras observe (frustum, occlusion with geom's BVH);
//! * [`metrics`]: accuracy, completeness, Chamfer, normal consistency, precision, recall,
//!   F-score, on everything and on the objects alone.
//!
//! Meshes are compared in the dataset's world frame (metres for rooms).
//!
//! ```
//! use eval::{evaluate, Protocol, View};
//! use geom::{Intrinsics, Pose, TriMesh};
//! use glam::DVec3;
//! // A 1 m square at z = 0 and a copy 1 cm above it, seen by a camera looking down.
//! let square = |z: f32| TriMesh {
//!     vertices: vec![[0.0, 0.0, z], [1.0, 0.0, z], [1.0, 1.0, z], [0.0, 1.0, z]],
//!     faces: vec![[0, 1, 2], [0, 2, 3]],
//!     ..Default::default()
//! };
//! let pose = Pose::look_at(DVec3::new(0.5, 0.5, 2.0), DVec3::new(0.5, 0.5, 0.0), DVec3::Y).unwrap();
//! let view = View::new(Intrinsics::pinhole(300.0, 300.0, 160.0, 160.0, 320, 320), pose);
//! let protocol: Protocol = "neural-rgbd".parse().unwrap();
//! let m = evaluate(&square(0.01), &square(0.0), &[view], None, &protocol, 0).unwrap();
//! assert!(m.fscore > 0.99 && (m.accuracy - 0.01).abs() < 0.003);
//! println!("{m}");
//! ```

pub mod cull;
mod error;
pub mod kdtree;
pub mod metrics;
pub mod protocols;
pub mod sample;
pub mod subdivide;
pub mod view;
pub mod voxel;

pub use cull::View;
pub use error::EvalError;
pub use kdtree::KdTree;
pub use metrics::{Metrics, PointSet};
pub use protocols::{
    evaluate, evaluate_files, DtuLikeParams, NeuralRgbdParams, Protocol, ReplicaParams, ScannetParams,
};
