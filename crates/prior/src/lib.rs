//! The NeRF prior of NeRFPrior (paper §3.1): a grid radiance field in the TensoRF style,
//! fitted to the photos in minutes, then frozen and queried by the surface stage for
//! density, alpha and colour.
//!
//! * [`field`]: the radiance field itself — VM-decomposed density and appearance tensors,
//!   an appearance basis and a small view-dependent colour MLP — with batched forward and
//!   analytic backward passes;
//! * [`frozen`]: the trained field in one file and the surface stage's queries (density,
//!   alpha, colour, local volume rendering of ray segments, density variance);
//! * [`survey`]: what the trained prior says of the scene along the training rays (how
//!   many it stops, how sharply), for choosing the surface stage's start.

pub mod config;
pub mod field;
pub mod frozen;
pub mod regularizers;
pub mod run;
pub use data::stereo;
pub mod survey;
pub mod terms;
pub mod train;

pub use field::{FieldConfig, FieldGrads, RadianceField, Samples};
pub use frozen::{Prior, Segment};
