//! Input encodings: each maps `input_dim` numbers per point to `output_dim` features, with an
//! analytic backward pass for its parameters and for its inputs.
//!
//! Batches are row-major: `x` holds `n × input_dim` values, `out` holds `n × output_dim`.
//! Grid encodings take positions in the unit cube [0, 1]³ (clamped); fields map their
//! normalised frame into it.

pub mod dense_grid;
pub mod frequency;
pub mod hash_grid;
pub mod tensorf_vm;

pub use dense_grid::DenseGrid;
pub use frequency::Frequency;
pub use hash_grid::{HashGrid, HashGridConfig};
pub use tensorf_vm::TensorfVm;

/// A differentiable encoding of points.
pub trait Encoding: Send + Sync {
    fn input_dim(&self) -> usize;
    fn output_dim(&self) -> usize;
    fn num_params(&self) -> usize {
        self.params().len()
    }
    fn params(&self) -> &[f32];
    fn params_mut(&mut self) -> &mut [f32];
    /// Encodes `x.len() / input_dim` points into `out`.
    fn forward(&self, x: &[f32], out: &mut [f32]);
    /// Given `d_out` (∂L/∂out for the same points), adds ∂L/∂params into `d_params`
    /// (length `num_params`) and, when `d_x` is given, writes ∂L/∂x into it.
    fn backward(&self, x: &[f32], d_out: &[f32], d_params: &mut [f32], d_x: Option<&mut [f32]>);
}

/// Trilinear weights of the 8 corners of a cell and their derivatives with respect to the
/// fractional position `w` (corner bit k of index c selects `w[k]` or `1 − w[k]`).
#[inline(always)]
pub(crate) fn trilinear(w: [f32; 3]) -> ([f32; 8], [[f32; 3]; 8]) {
    let mut weights = [0.0; 8];
    let mut grads = [[0.0; 3]; 8];
    for c in 0..8 {
        let s = [(c & 1) as f32, ((c >> 1) & 1) as f32, ((c >> 2) & 1) as f32];
        let f = [
            s[0] * w[0] + (1.0 - s[0]) * (1.0 - w[0]),
            s[1] * w[1] + (1.0 - s[1]) * (1.0 - w[1]),
            s[2] * w[2] + (1.0 - s[2]) * (1.0 - w[2]),
        ];
        let d = [2.0 * s[0] - 1.0, 2.0 * s[1] - 1.0, 2.0 * s[2] - 1.0];
        weights[c] = f[0] * f[1] * f[2];
        grads[c] = [d[0] * f[1] * f[2], f[0] * d[1] * f[2], f[0] * f[1] * d[2]];
    }
    (weights, grads)
}

/// Position of `x ∈ [0, 1]` on a grid with `res` cells: the cell index (in `0..res`) and
/// the fraction within it. Points outside are clamped to the boundary, and the derivative
/// of the fraction with respect to x is then zero (reported by the flag).
#[inline(always)]
pub(crate) fn grid_coord(x: f32, res: u32) -> (u32, f32, bool) {
    let p = x * res as f32;
    if !(p > 0.0) {
        return (0, 0.0, false);
    }
    if p >= res as f32 {
        return (res - 1, 1.0, false);
    }
    let i = (p as u32).min(res - 1);
    (i, p - i as f32, true)
}

/// The workspace's random number generator, for parameter initialisation and sampling.
pub use geom::rng::Rng;
