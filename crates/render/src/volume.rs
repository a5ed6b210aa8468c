//! NeRF volume rendering of per-sample opacities and colours along rays, with its
//! analytic backward pass.
//!
//! # Forward
//! For the samples `i = 0, 1, …` of one ray (in order of increasing `t`):
//!
//! * α_i = 1 − exp(−σ_i δ_i) from densities ([`render_density`]), or given directly
//!   ([`render_alpha`]: the prior's `alpha(x, step)`, NeuS's discrete alpha);
//! * T_i = Π_{j<i} (1 − α_j), w_i = T_i α_i;
//! * colour C = Σ w_i c_i + (1 − O)·b, depth D = Σ w_i t_i, opacity O = Σ w_i,
//!   with `b` the background colour.
//!
//! A distance scale (TensoRF multiplies δ by 25) is the caller's: pass σ·scale or δ·scale.
//! Rendering stops at the first sample whose T_i is below [`RenderOptions::termination`];
//! that sample and all later ones get w = 0 and zero gradients, and the backward pass
//! stops at the same sample, so it differentiates exactly the function the forward computed.
//!
//! # Backward
//! Every output is linear in the weights, so with upstream gradients g_C (3), g_D, g_O and
//! per-sample g_w,i (for quantities rendered with the weights elsewhere, e.g. normals),
//!
//!   L = Σ_i w_i u_i + const,  u_i = g_C·c_i + g_D t_i + (g_O − g_C·b) + g_w,i,
//!
//! where the background enters through (1 − O)·b = b − Σ w_i b. The colour gradient is
//! ∂L/∂c_i = w_i g_C. For the opacities, w_k depends on α_i through
//! ∂w_i/∂α_i = T_i and, for k > i, ∂w_k/∂α_i = −w_k / (1 − α_i) (T_k holds the factor
//! 1 − α_i). Hence
//!
//!   ∂L/∂α_i = T_i u_i − Σ_{k>i} w_k u_k / (1 − α_i) = T_i (u_i − R_i),
//!   R_i = Σ_{k>i} [Π_{i<j<k} (1 − α_j)] α_k u_k,
//!
//! because w_k / (1 − α_i) = T_i Π_{i<j<k}(1 − α_j) α_k. R_i is what the ray would render
//! from `u` starting just behind sample i; it obeys the suffix recurrence
//! R_{K−1} = 0, R_{i−1} = α_i u_i + (1 − α_i) R_i, so one backward sweep per ray gives every
//! gradient in O(samples) with no division by 1 − α_i (safe for α_i = 1). For densities,
//! ∂α_i/∂σ_i = δ_i (1 − α_i), so
//!
//!   ∂L/∂σ_i = δ_i (1 − α_i) T_i (u_i − R_i) = δ_i [T_{i+1} u_i − Σ_{k>i} w_k u_k],
//!
//! the familiar suffix-sum form (for u = 1 and no termination it reduces to
//! ∂O/∂σ_i = δ_i T_N = δ_i (1 − O)).
//!
//! Large batches are processed in parallel over chunks of rays.

use rayon::prelude::*;
use std::ops::Range;

/// Rays per task.
const CHUNK_RAYS: usize = 128;
/// Below this many samples one thread is faster than spreading the work.
const PARALLEL_MIN_SAMPLES: usize = 1 << 15;

/// Background colour and early termination.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// Colour seen where a ray's opacity is below one.
    pub background: [f32; 3],
    /// Stop a ray at the first sample whose transmittance is below this (0 renders every
    /// sample).
    pub termination: f32,
}

impl Default for RenderOptions {
    /// Black background, termination at T < 1e-4 as TensoRF and instant-ngp do.
    fn default() -> Self {
        RenderOptions { background: [0.0; 3], termination: 1e-4 }
    }
}

impl RenderOptions {
    pub fn with_background(mut self, background: [f32; 3]) -> Self {
        self.background = background;
        self
    }

    /// The background colour a scene's images were composited on.
    pub fn background_of(b: data::Background) -> [f32; 3] {
        match b {
            data::Background::White => [1.0; 3],
            data::Background::Black => [0.0; 3],
        }
    }
}

/// Per-ray results of a render, and the per-sample weights.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RenderOutput {
    /// n × 3, background included.
    pub color: Vec<f32>,
    /// Σ w_i t_i (ray parameter, not normalised by opacity; see [`normalized_depth`]).
    pub depth: Vec<f32>,
    /// Σ w_i.
    pub opacity: Vec<f32>,
    /// w_i per sample, zero for terminated samples.
    pub weights: Vec<f32>,
}

/// Upstream gradients of a render; `None` means zero.
#[derive(Debug, Clone, Copy, Default)]
pub struct RenderGrads<'a> {
    /// ∂L/∂colour, n × 3.
    pub color: Option<&'a [f32]>,
    /// ∂L/∂depth, n.
    pub depth: Option<&'a [f32]>,
    /// ∂L/∂opacity, n.
    pub opacity: Option<&'a [f32]>,
    /// ∂L/∂w_i, one per sample, for quantities rendered with the weights elsewhere.
    pub weights: Option<&'a [f32]>,
}

/// Per-sample gradients of a render.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SampleGrads {
    /// ∂L/∂σ_i for [`render_density_backward`], ∂L/∂α_i for [`render_alpha_backward`].
    pub opacity: Vec<f32>,
    /// ∂L/∂c_i, m × 3.
    pub color: Vec<f32>,
}

/// Where the samples' opacities come from.
#[derive(Clone, Copy)]
enum Opacity<'a> {
    Density { sigma: &'a [f32], deltas: &'a [f32] },
    Alpha(&'a [f32]),
}

impl Opacity<'_> {
    /// α_i, and for densities the factor ∂α_i/∂σ_i = δ_i (1 − α_i) (1 for alphas).
    #[inline(always)]
    fn alpha(&self, i: usize) -> (f32, f32) {
        match *self {
            Opacity::Density { sigma, deltas } => {
                let x = sigma[i] * deltas[i];
                // −expm1 keeps small alphas accurate, where 1 − exp would cancel.
                let a = -(-x).exp_m1();
                (a, deltas[i] * (1.0 - a))
            }
            Opacity::Alpha(alpha) => (alpha[i], 1.0),
        }
    }
}

/// Renders rays from densities `sigma` (m), colours `colors` (m × 3), sample parameters
/// `t` and interval lengths `deltas` (m), with ray `i` owning `offsets[i]..offsets[i+1]`.
pub fn render_density(
    offsets: &[u32],
    t: &[f32],
    deltas: &[f32],
    sigma: &[f32],
    colors: &[f32],
    opts: &RenderOptions,
) -> RenderOutput {
    assert!(sigma.len() == t.len() && deltas.len() == t.len(), "sigma, t and deltas must have one entry per sample");
    forward(offsets, t, Opacity::Density { sigma, deltas }, colors, opts)
}

/// Renders rays from per-sample alphas (in [0, 1]); otherwise as [`render_density`].
pub fn render_alpha(offsets: &[u32], t: &[f32], alpha: &[f32], colors: &[f32], opts: &RenderOptions) -> RenderOutput {
    assert_eq!(alpha.len(), t.len(), "alpha and t must have one entry per sample");
    forward(offsets, t, Opacity::Alpha(alpha), colors, opts)
}

/// ∂L/∂σ_i and ∂L/∂c_i of [`render_density`] for the same inputs.
pub fn render_density_backward(
    offsets: &[u32],
    t: &[f32],
    deltas: &[f32],
    sigma: &[f32],
    colors: &[f32],
    opts: &RenderOptions,
    grads: &RenderGrads<'_>,
) -> SampleGrads {
    assert!(sigma.len() == t.len() && deltas.len() == t.len(), "sigma, t and deltas must have one entry per sample");
    backward(offsets, t, Opacity::Density { sigma, deltas }, colors, opts, grads)
}

/// ∂L/∂α_i and ∂L/∂c_i of [`render_alpha`] for the same inputs.
pub fn render_alpha_backward(
    offsets: &[u32],
    t: &[f32],
    alpha: &[f32],
    colors: &[f32],
    opts: &RenderOptions,
    grads: &RenderGrads<'_>,
) -> SampleGrads {
    assert_eq!(alpha.len(), t.len(), "alpha and t must have one entry per sample");
    backward(offsets, t, Opacity::Alpha(alpha), colors, opts, grads)
}

/// Σ w_i v_i per ray for per-sample values `values` (m × dim), e.g. normals or features
/// rendered with the weights of a [`RenderOutput`]: n × dim.
pub fn accumulate(offsets: &[u32], weights: &[f32], values: &[f32], dim: usize) -> Vec<f32> {
    assert_eq!(values.len(), weights.len() * dim, "values must be m × dim");
    let n = offsets.len().saturating_sub(1);
    let mut out = vec![0.0f32; n * dim];
    for (r, o) in out.chunks_exact_mut(dim.max(1)).enumerate().take(n) {
        for i in offsets[r] as usize..offsets[r + 1] as usize {
            for k in 0..dim {
                o[k] += weights[i] * values[i * dim + k];
            }
        }
    }
    out
}

/// Gradients of [`accumulate`]: (∂L/∂w_i, to pass as [`RenderGrads::weights`], and
/// ∂L/∂v_i = w_i g_r) from the per-ray gradient `grad` (n × dim).
pub fn accumulate_backward(
    offsets: &[u32],
    weights: &[f32],
    values: &[f32],
    dim: usize,
    grad: &[f32],
) -> (Vec<f32>, Vec<f32>) {
    let n = offsets.len().saturating_sub(1);
    assert_eq!(grad.len(), n * dim, "grad must be n × dim");
    let mut d_w = vec![0.0f32; weights.len()];
    let mut d_v = vec![0.0f32; values.len()];
    for r in 0..n {
        let g = &grad[r * dim..(r + 1) * dim];
        for i in offsets[r] as usize..offsets[r + 1] as usize {
            let mut s = 0.0;
            for k in 0..dim {
                s += g[k] * values[i * dim + k];
                d_v[i * dim + k] = weights[i] * g[k];
            }
            d_w[i] = s;
        }
    }
    (d_w, d_v)
}

/// Expected ray parameter given the ray hit something: D / max(O, eps).
pub fn normalized_depth(depth: &[f32], opacity: &[f32], eps: f32) -> Vec<f32> {
    depth.iter().zip(opacity).map(|(d, o)| d / o.max(eps)).collect()
}

/// Gradients (∂L/∂D, ∂L/∂O) of [`normalized_depth`] from ∂L/∂(D/O): g/O and −g·D/O²
/// (zero for O where the `eps` floor is active).
pub fn normalized_depth_backward(depth: &[f32], opacity: &[f32], eps: f32, grad: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let mut d_depth = Vec::with_capacity(depth.len());
    let mut d_opacity = Vec::with_capacity(depth.len());
    for ((d, o), g) in depth.iter().zip(opacity).zip(grad) {
        if *o > eps {
            d_depth.push(g / o);
            d_opacity.push(-g * d / (o * o));
        } else {
            d_depth.push(g / eps);
            d_opacity.push(0.0);
        }
    }
    (d_depth, d_opacity)
}

/// Chunks of rays for parallel work, and whether to run them in parallel.
fn plan(offsets: &[u32]) -> (Vec<Range<usize>>, bool) {
    let n = offsets.len().saturating_sub(1);
    let chunks = (0..n.div_ceil(CHUNK_RAYS)).map(|c| c * CHUNK_RAYS..((c + 1) * CHUNK_RAYS).min(n)).collect();
    let m = offsets.last().copied().unwrap_or(0) as usize;
    (chunks, m >= PARALLEL_MIN_SAMPLES)
}

/// Splits `buf` into consecutive pieces at the given end positions (each × `stride`).
fn split_at_ends(mut buf: &mut [f32], ends: impl Iterator<Item = usize>, stride: usize) -> Vec<&mut [f32]> {
    let mut out = Vec::new();
    let mut pos = 0;
    for e in ends {
        let (head, tail) = buf.split_at_mut((e - pos) * stride);
        out.push(head);
        buf = tail;
        pos = e;
    }
    out
}

fn check_layout(offsets: &[u32], m: usize, colors: &[f32]) {
    assert!(!offsets.is_empty() && offsets[0] == 0, "offsets must start at 0 and have n_rays + 1 entries");
    assert_eq!(offsets[offsets.len() - 1] as usize, m, "the last offset must be the number of samples");
    assert!(offsets.windows(2).all(|w| w[0] <= w[1]), "offsets must not decrease");
    assert_eq!(colors.len(), 3 * m, "colors must be m × 3");
}

fn forward(offsets: &[u32], t: &[f32], op: Opacity<'_>, colors: &[f32], opts: &RenderOptions) -> RenderOutput {
    let m = t.len();
    check_layout(offsets, m, colors);
    let n = offsets.len() - 1;
    let mut out =
        RenderOutput { color: vec![0.0; 3 * n], depth: vec![0.0; n], opacity: vec![0.0; n], weights: vec![0.0; m] };
    let (chunks, parallel) = plan(offsets);
    let ray_ends = || chunks.iter().map(|c| c.end);
    let sample_ends = || chunks.iter().map(|c| offsets[c.end] as usize);
    let jobs: Vec<_> = chunks
        .iter()
        .cloned()
        .zip(split_at_ends(&mut out.color, ray_ends(), 3))
        .zip(split_at_ends(&mut out.depth, ray_ends(), 1))
        .zip(split_at_ends(&mut out.opacity, ray_ends(), 1))
        .zip(split_at_ends(&mut out.weights, sample_ends(), 1))
        .map(|((((r, c), d), o), w)| (r, c, d, o, w))
        .collect();
    let run =
        |(rays, color, depth, opacity, weights): (Range<usize>, &mut [f32], &mut [f32], &mut [f32], &mut [f32])| {
            let (r0, s0) = (rays.start, offsets[rays.start] as usize);
            for r in rays {
                let mut trans = 1.0f32;
                let (mut c, mut d, mut o) = ([0.0f32; 3], 0.0f32, 0.0f32);
                for i in offsets[r] as usize..offsets[r + 1] as usize {
                    if trans < opts.termination {
                        break;
                    }
                    let (a, _) = op.alpha(i);
                    let w = trans * a;
                    weights[i - s0] = w;
                    for k in 0..3 {
                        c[k] += w * colors[3 * i + k];
                    }
                    d += w * t[i];
                    o += w;
                    trans *= 1.0 - a;
                }
                let lr = r - r0;
                for k in 0..3 {
                    color[3 * lr + k] = c[k] + (1.0 - o) * opts.background[k];
                }
                depth[lr] = d;
                opacity[lr] = o;
            }
        };
    if parallel {
        jobs.into_par_iter().for_each(run);
    } else {
        jobs.into_iter().for_each(run);
    }
    out
}

fn backward(
    offsets: &[u32],
    t: &[f32],
    op: Opacity<'_>,
    colors: &[f32],
    opts: &RenderOptions,
    grads: &RenderGrads<'_>,
) -> SampleGrads {
    let m = t.len();
    check_layout(offsets, m, colors);
    let n = offsets.len() - 1;
    let len_ok = |g: Option<&[f32]>, len: usize| g.is_none_or(|g| g.len() == len);
    assert!(
        len_ok(grads.color, 3 * n) && len_ok(grads.depth, n) && len_ok(grads.opacity, n) && len_ok(grads.weights, m),
        "upstream gradients must be n × 3 (colour), n (depth, opacity) and m (weights)"
    );
    let mut out = SampleGrads { opacity: vec![0.0; m], color: vec![0.0; 3 * m] };
    let (chunks, parallel) = plan(offsets);
    let sample_ends = || chunks.iter().map(|c| offsets[c.end] as usize);
    let jobs: Vec<_> = chunks
        .iter()
        .cloned()
        .zip(split_at_ends(&mut out.opacity, sample_ends(), 1))
        .zip(split_at_ends(&mut out.color, sample_ends(), 3))
        .map(|((r, a), c)| (r, a, c))
        .collect();
    let b = opts.background;
    let run = |(rays, d_op, d_col): (Range<usize>, &mut [f32], &mut [f32])| {
        let s0 = offsets[rays.start] as usize;
        // Per-ray scratch: T_i, α_i and ∂α_i/∂σ_i of the rendered samples.
        let mut scratch: Vec<(f32, f32, f32)> = Vec::new();
        for r in rays {
            let gc = grads.color.map_or([0.0; 3], |g| [g[3 * r], g[3 * r + 1], g[3 * r + 2]]);
            let gd = grads.depth.map_or(0.0, |g| g[r]);
            let go = grads.opacity.map_or(0.0, |g| g[r]) - (gc[0] * b[0] + gc[1] * b[1] + gc[2] * b[2]);
            let start = offsets[r] as usize;
            scratch.clear();
            let mut trans = 1.0f32;
            for i in start..offsets[r + 1] as usize {
                if trans < opts.termination {
                    break;
                }
                let (a, da) = op.alpha(i);
                scratch.push((trans, a, da));
                trans *= 1.0 - a;
            }
            let mut behind = 0.0f32;
            for (k, &(trans, a, da)) in scratch.iter().enumerate().rev() {
                let i = start + k;
                let c = &colors[3 * i..3 * i + 3];
                let mut u = gc[0] * c[0] + gc[1] * c[1] + gc[2] * c[2] + gd * t[i] + go;
                if let Some(gw) = grads.weights {
                    u += gw[i];
                }
                d_op[i - s0] = trans * (u - behind) * da;
                let w = trans * a;
                for q in 0..3 {
                    d_col[3 * (i - s0) + q] = w * gc[q];
                }
                behind = a * u + (1.0 - a) * behind;
            }
        }
    };
    if parallel {
        jobs.into_par_iter().for_each(run);
    } else {
        jobs.into_iter().for_each(run);
    }
    out
}
