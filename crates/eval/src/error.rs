//! What can go wrong in an evaluation; every message names the mesh (and its file, when
//! it came from one) and says what to do.

use geom::MeshIoError;

/// Errors of the evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A mesh file could not be read (the error names the file).
    #[error(transparent)]
    Mesh(#[from] MeshIoError),
    /// A mesh is malformed (an index out of range, a non-finite vertex…).
    #[error("{mesh}: {msg}")]
    InvalidMesh { mesh: String, msg: String },
    /// Nothing of the prediction is left to evaluate.
    #[error("{mesh}: nothing left to evaluate ({why}); {fix}")]
    EmptyPrediction { mesh: String, why: String, fix: String },
    /// Nothing of the ground truth is left to evaluate.
    #[error("{mesh}: nothing left to evaluate ({why}); {fix}")]
    EmptyGroundTruth { mesh: String, why: String, fix: String },
    /// The protocol culls by the cameras but none were given.
    #[error("protocol {protocol} culls the meshes by the cameras, but no views were given; pass the scene's cameras")]
    NoViews { protocol: &'static str },
    /// A camera is unusable.
    #[error("view {index}: {msg}")]
    InvalidView { index: usize, msg: String },
    /// A parameter is out of range.
    #[error("parameter {name}: {msg}")]
    InvalidParameter { name: &'static str, msg: String },
    /// The protocol name is not one we know.
    #[error("unknown evaluation protocol {0:?} (expected one of: neural-rgbd, replica, scannet, dtu-like)")]
    UnknownProtocol(String),
    /// The work would need more memory than is reasonable.
    #[error("{what}; {fix}")]
    TooLarge { what: String, fix: String },
}

/// Which of the two meshes an error is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Role {
    Prediction,
    GroundTruth,
}

/// How a mesh is named in messages: its role and, when known, its file.
#[derive(Debug, Clone)]
pub(crate) struct MeshName {
    pub role: Role,
    pub text: String,
}

impl MeshName {
    pub fn new(role: Role, path: Option<&std::path::Path>) -> Self {
        let what = match role {
            Role::Prediction => "the predicted mesh",
            Role::GroundTruth => "the ground-truth mesh",
        };
        let text = match path {
            Some(p) => format!("{what} {}", p.display()),
            None => what.to_string(),
        };
        MeshName { role, text }
    }

    /// The "nothing left" error for this mesh.
    pub fn empty(&self, why: impl Into<String>, fix: impl Into<String>) -> EvalError {
        let (mesh, why, fix) = (self.text.clone(), why.into(), fix.into());
        match self.role {
            Role::Prediction => EvalError::EmptyPrediction { mesh, why, fix },
            Role::GroundTruth => EvalError::EmptyGroundTruth { mesh, why, fix },
        }
    }

    pub fn invalid(&self, msg: impl Into<String>) -> EvalError {
        EvalError::InvalidMesh { mesh: self.text.clone(), msg: msg.into() }
    }
}
