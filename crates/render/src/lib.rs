//! Rays, samplers and volume rendering: the layer between the engine's fields and the
//! prior and surface stages.
//!
//! * [`rays`]: [`RayBatch`] (structure of arrays, normalised frame) and [`RaySampler`],
//!   which draws random training rays, patches, or a whole frame's rays from a decoded
//!   [`data::Scene`]; [`ray_box`] clips rays to a box.
//! * [`samplers`]: stratified fixed-step sampling inside a box ([`StepSampler`]), flattened
//!   into [`Samples`] with per-ray offsets, and empty-space skipping with an
//!   [`OccupancyGrid`] built from any field.
//! * [`volume`]: NeRF volume rendering from densities or alphas, with the analytic
//!   backward pass (its derivation is in the module's documentation).
//! * [`environment`]: a learned background colour by ray direction ([`Environment`]), for
//!   images that show what lies behind the scene.
//! * [`losses`]: MSE and L1 with gradients, PSNR and SSIM.
//!
//! Data flow of one training step:
//!
//! ```
//! use render::{volume, Aabb32, RenderGrads, RenderOptions, Rng, StepSampler};
//! // One ray along +x through the box [-1, 1]³, a field of constant density and colour.
//! let (origins, directions) = ([-2.0f32, 0.0, 0.0], [1.0f32, 0.0, 0.0]);
//! let sampler = StepSampler::new(Aabb32::cube(1.0), 0.05, 128, true).unwrap();
//! let s = sampler.sample(&origins, &directions, 0.0, 100.0, &mut Rng::new(7));
//! let sigma = vec![1.0f32; s.len()];
//! let colors = vec![0.5f32; 3 * s.len()];
//! let opts = RenderOptions::default().with_background([1.0; 3]);
//! let out = volume::render_density(&s.offsets, &s.t, &s.deltas, &sigma, &colors, &opts);
//! let loss = render::losses::mse(&out.color, &[0.2, 0.2, 0.2]);
//! let grads = RenderGrads { color: Some(&loss.grad), ..Default::default() };
//! let g = volume::render_density_backward(&s.offsets, &s.t, &s.deltas, &sigma, &colors, &opts, &grads);
//! assert_eq!(g.opacity.len(), s.len());
//! ```

pub mod environment;
pub mod error;
pub mod heldout;
pub mod losses;
pub mod rays;
pub mod samplers;
pub mod volume;

pub use engine::encodings::Rng;
pub use environment::{BackgroundModel, Environment};
pub use error::RenderError;
pub use rays::{ray_box, Aabb32, RayBatch, RaySampler};
pub use samplers::{grid_step, OccupancyGrid, RayRange, Samples, StepSampler};
pub use volume::{RenderGrads, RenderOptions, RenderOutput, SampleGrads};
