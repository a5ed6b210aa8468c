//! The CPU neural-field engine: input encodings ([`encodings`]), fused MLPs ([`mlp`]),
//! dense products ([`linalg`]), Adam with schedules ([`adam`]), parallel chunk loops with
//! per-thread gradients ([`parallel`]), huge-page tables ([`alloc`]) and the central
//! finite-difference harness every backward pass is checked with ([`gradcheck`]).
//!
//! Why hand-fused kernels and not a tensor framework: on this machine class a general
//! framework measured 8–10× slower than plain `gemm` calls for these small MLPs; the hot
//! path is memory-bound, so chunks are kept in cache from forward to backward.

pub mod adam;
pub mod alloc;
pub mod bench;
pub mod checkpoint;
pub mod encodings;
pub mod gradcheck;
pub mod linalg;
pub mod mlp;
pub mod parallel;
pub mod simd;

pub use adam::{Adam, AdamConfig, Schedule};
pub use encodings::{DenseGrid, Encoding, Frequency, HashGrid, HashGridConfig, TensorfVm};
pub use mlp::{Activation, Mlp, MlpConfig, Workspace};
