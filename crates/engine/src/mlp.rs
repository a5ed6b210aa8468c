//! Fully connected networks with a fused forward/backward over chunks of points.
//!
//! A chunk's activations stay in cache between the forward and the backward pass; callers
//! run chunks in parallel, each thread with its own [`Workspace`] and gradient buffer
//! (see [`crate::parallel`]). Dense layers go through [`crate::linalg::matmul`].
//!
//! Supported: any widths, activations ReLU / softplus(β) / sigmoid / none, skip
//! connections that concatenate the network input (NeuS: `[h, x] / √2` at layer 4), the
//! geometric initialisation of SAL/IDR (sphere, or inverted sphere for rooms) and weight
//! normalisation (W = g·v/‖v‖ per output unit).

use crate::encodings::Rng;
use crate::linalg::{matmul, View};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Activation {
    None,
    Relu,
    /// softplus(βz) / β (NeuS: β = 100).
    Softplus {
        beta: f32,
    },
    Sigmoid,
}

impl Activation {
    #[inline(always)]
    pub fn apply(self, z: f32) -> f32 {
        match self {
            Activation::None => z,
            Activation::Relu => z.max(0.0),
            Activation::Softplus { beta } => crate::simd::softplus(z, beta),
            Activation::Sigmoid => crate::simd::sigmoid(z),
        }
    }

    /// Derivative expressed through the activation's output y (so only outputs are kept).
    #[inline(always)]
    pub fn derivative_from_output(self, y: f32) -> f32 {
        match self {
            Activation::None => 1.0,
            Activation::Relu => (y > 0.0) as u32 as f32,
            // y = ln(1 + e^{βz})/β  ⇒  σ(βz) = 1 − e^{−βy}
            Activation::Softplus { beta } => 1.0 - crate::simd::exp(-beta * y),
            Activation::Sigmoid => y * (1.0 - y),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MlpConfig {
    pub input: usize,
    pub output: usize,
    pub hidden: usize,
    /// Number of hidden layers (the network has `hidden_layers + 1` linear layers).
    pub hidden_layers: usize,
    pub activation: Activation,
    pub output_activation: Activation,
    /// Linear layers whose input is `[h, x] / √2` (h: previous activations, x: network input).
    pub skips: Vec<usize>,
    pub weight_norm: bool,
}

impl MlpConfig {
    /// The NeuS SDF network: 8×256 softplus(100), skip at layer 4, weight-normalised,
    /// output 1 SDF value + `features` geometry features.
    pub fn neus_sdf(input: usize, features: usize) -> Self {
        MlpConfig {
            input,
            output: 1 + features,
            hidden: 256,
            hidden_layers: 8,
            activation: Activation::Softplus { beta: 100.0 },
            output_activation: Activation::None,
            skips: vec![4],
            weight_norm: true,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct LayerLayout {
    input: usize,
    output: usize,
    /// Offsets in the parameter vector.
    w: usize,
    g: Option<usize>,
    b: usize,
    /// Offsets in the effective-weight (and gradient) vector.
    ew: usize,
    eb: usize,
}

/// A multi-layer perceptron. Parameters are one flat vector (per layer: weights `out×in`
/// row-major, then the weight-norm gains if enabled, then biases).
#[derive(Debug, Clone)]
pub struct Mlp {
    pub config: MlpConfig,
    layers: Vec<LayerLayout>,
    pub params: Vec<f32>,
    effective_len: usize,
}

/// Per-thread scratch memory for one chunk.
#[derive(Debug, Default, Clone)]
pub struct Workspace {
    /// `acts[i]`: output of layer i − 1 (acts[0] unused: the input is borrowed).
    acts: Vec<Vec<f32>>,
    /// Concatenated inputs of skip layers.
    cat: Vec<Vec<f32>>,
    delta: Vec<f32>,
    dx: Vec<f32>,
    n: usize,
}

const SQRT_HALF: f32 = std::f32::consts::FRAC_1_SQRT_2;

impl Mlp {
    pub fn new(config: MlpConfig, seed: u64) -> Self {
        let l = config.hidden_layers + 1;
        let mut layers = Vec::with_capacity(l);
        let (mut p, mut e) = (0, 0);
        for i in 0..l {
            let input = if i == 0 { config.input } else { config.hidden };
            let output = if i + 1 == l {
                config.output
            } else if config.skips.contains(&(i + 1)) {
                config.hidden.checked_sub(config.input).filter(|d| *d > 0).expect("skip layers need hidden > input")
            } else {
                config.hidden
            };
            let w = p;
            p += input * output;
            let g = config.weight_norm.then(|| {
                let g = p;
                p += output;
                g
            });
            let b = p;
            p += output;
            layers.push(LayerLayout { input, output, w, g, b, ew: e, eb: e + input * output });
            e += input * output + output;
        }
        let mut mlp = Mlp { config, layers, params: vec![0.0; p], effective_len: e };
        mlp.default_init(seed);
        mlp
    }

    pub fn num_layers(&self) -> usize {
        self.layers.len()
    }

    /// (input, output) widths of each linear layer.
    pub fn layer_dims(&self) -> Vec<(usize, usize)> {
        self.layers.iter().map(|l| (l.input, l.output)).collect()
    }

    /// Multiply-adds of one forward pass per point.
    pub fn flops_per_point_forward(&self) -> usize {
        2 * self.layers.iter().map(|l| l.input * l.output).sum::<usize>()
    }

    /// Length of effective weights and of the gradient buffer of [`Mlp::backward`].
    pub fn grad_len(&self) -> usize {
        self.effective_len
    }

    fn set_gain_to_norm(&mut self) {
        for l in &self.layers {
            if let Some(g) = l.g {
                for o in 0..l.output {
                    let row = &self.params[l.w + o * l.input..l.w + (o + 1) * l.input];
                    let norm = row.iter().map(|v| v * v).sum::<f32>().sqrt();
                    self.params[g + o] = norm;
                }
            }
        }
    }

    /// PyTorch's default: weights and biases uniform in ±1/√in.
    pub fn default_init(&mut self, seed: u64) {
        let mut rng = Rng::new(seed);
        for l in self.layers.clone() {
            let a = 1.0 / (l.input as f32).sqrt();
            for v in &mut self.params[l.w..l.w + l.input * l.output] {
                *v = rng.range(-a, a);
            }
            for v in &mut self.params[l.b..l.b + l.output] {
                *v = rng.range(-a, a);
            }
        }
        self.set_gain_to_norm();
    }

    /// Geometric initialisation (SAL / IDR): the network starts as the SDF of a sphere of
    /// `radius`, `‖x‖ − r`, or for rooms (cameras inside) the inverted sphere `r − ‖x‖`.
    /// Only the first `raw_dims` inputs (the raw coordinates) get random first-layer
    /// weights; encoded inputs start at zero weight, also where a skip layer concatenates them.
    pub fn geometric_init(&mut self, radius: f32, inverted: bool, raw_dims: usize, seed: u64) {
        let mut rng = Rng::new(seed);
        let n = self.layers.len();
        let input = self.config.input;
        for (i, l) in self.layers.clone().into_iter().enumerate() {
            let w = &mut self.params[l.w..l.w + l.input * l.output];
            if i + 1 == n {
                let mean = (std::f32::consts::PI / l.input as f32).sqrt();
                for v in w.iter_mut() {
                    *v = (mean + 1e-4 * rng.normal()) * if inverted { -1.0 } else { 1.0 };
                }
                for v in &mut self.params[l.b..l.b + l.output] {
                    *v = if inverted { radius } else { -radius };
                }
            } else {
                let std = 2f32.sqrt() / (l.output as f32).sqrt();
                for o in 0..l.output {
                    for k in 0..l.input {
                        // Encoded (non-raw) inputs of the first layer and of skip layers start at zero.
                        let encoded = (i == 0 && k >= raw_dims)
                            || (self.config.skips.contains(&i) && k >= l.input - input + raw_dims);
                        w[o * l.input + k] = if encoded { 0.0 } else { std * rng.normal() };
                    }
                }
                for v in &mut self.params[l.b..l.b + l.output] {
                    *v = 0.0;
                }
            }
        }
        self.set_gain_to_norm();
    }

    /// Effective weights and biases (weight normalisation applied), once per batch.
    pub fn effective_weights(&self) -> Vec<f32> {
        let mut e = vec![0.0; self.effective_len];
        for l in &self.layers {
            let n = l.input * l.output;
            e[l.ew..l.ew + n].copy_from_slice(&self.params[l.w..l.w + n]);
            if let Some(g) = l.g {
                for o in 0..l.output {
                    let row = &mut e[l.ew + o * l.input..l.ew + (o + 1) * l.input];
                    let norm = row.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-12);
                    let s = self.params[g + o] / norm;
                    row.iter_mut().for_each(|v| *v *= s);
                }
            }
            e[l.eb..l.eb + l.output].copy_from_slice(&self.params[l.b..l.b + l.output]);
        }
        e
    }

    /// Maps a gradient with respect to the effective weights to one with respect to the
    /// parameters: ∂L/∂g = ∂L/∂W · v̂, ∂L/∂v = (g/‖v‖)(∂L/∂W − (∂L/∂W · v̂) v̂).
    pub fn param_gradient(&self, d_eff: &[f32]) -> Vec<f32> {
        let mut d = vec![0.0; self.params.len()];
        for l in &self.layers {
            let n = l.input * l.output;
            match l.g {
                None => d[l.w..l.w + n].copy_from_slice(&d_eff[l.ew..l.ew + n]),
                Some(g) => {
                    for o in 0..l.output {
                        let v = &self.params[l.w + o * l.input..l.w + (o + 1) * l.input];
                        let dw = &d_eff[l.ew + o * l.input..l.ew + (o + 1) * l.input];
                        let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-12);
                        let proj: f32 = v.iter().zip(dw).map(|(a, b)| a * b).sum::<f32>() / norm;
                        d[g + o] = proj;
                        let s = self.params[g + o] / norm;
                        for k in 0..l.input {
                            d[l.w + o * l.input + k] = s * (dw[k] - proj * v[k] / norm);
                        }
                    }
                }
            }
            d[l.b..l.b + l.output].copy_from_slice(&d_eff[l.eb..l.eb + l.output]);
        }
        d
    }

    fn activation_of(&self, i: usize) -> Activation {
        if i + 1 == self.layers.len() {
            self.config.output_activation
        } else {
            self.config.activation
        }
    }

    /// Forward pass of `n` points (`x`: n × input) keeping what the backward pass needs.
    /// Returns the outputs (n × output).
    pub fn forward<'w>(&self, weights: &[f32], x: &[f32], n: usize, ws: &'w mut Workspace) -> &'w [f32] {
        let nl = self.layers.len();
        if ws.acts.len() != nl + 1 {
            ws.acts = vec![Vec::new(); nl + 1];
            ws.cat = vec![Vec::new(); nl];
        }
        ws.n = n;
        let input = self.config.input;
        for (i, l) in self.layers.iter().enumerate() {
            let (before, after) = ws.acts.split_at_mut(i + 1);
            let out = &mut after[0];
            out.resize(n * l.output, 0.0);
            let xin: &[f32] = if i == 0 {
                &x[..n * input]
            } else if self.config.skips.contains(&i) {
                let h = &before[i];
                let hd = l.input - input;
                let cat = &mut ws.cat[i];
                cat.resize(n * l.input, 0.0);
                for r in 0..n {
                    for k in 0..hd {
                        cat[r * l.input + k] = h[r * hd + k] * SQRT_HALF;
                    }
                    for k in 0..input {
                        cat[r * l.input + hd + k] = x[r * input + k] * SQRT_HALF;
                    }
                }
                cat
            } else {
                &before[i]
            };
            let b = &weights[l.eb..l.eb + l.output];
            for r in 0..n {
                out[r * l.output..(r + 1) * l.output].copy_from_slice(b);
            }
            matmul(
                n,
                l.output,
                l.input,
                out,
                View::rows(l.output),
                true,
                xin,
                View::rows(l.input),
                &weights[l.ew..l.ew + l.input * l.output],
                View::transposed(l.input),
                gemm::Parallelism::None,
            );
            crate::simd::apply(self.activation_of(i), out);
        }
        &ws.acts[nl][..n * self.config.output]
    }

    /// Backward pass after [`Mlp::forward`] on the same workspace: adds ∂L/∂(effective
    /// weights) into `grad` (length [`Mlp::grad_len`]) and writes ∂L/∂x into `d_x` if given.
    pub fn backward(
        &self,
        weights: &[f32],
        x: &[f32],
        d_out: &[f32],
        ws: &mut Workspace,
        grad: &mut [f32],
        mut d_x: Option<&mut [f32]>,
    ) {
        let n = ws.n;
        let nl = self.layers.len();
        let input = self.config.input;
        if let Some(dx) = d_x.as_deref_mut() {
            dx[..n * input].fill(0.0);
        }
        let last = &self.layers[nl - 1];
        let act = self.activation_of(nl - 1);
        ws.delta.resize(n * last.output, 0.0);
        ws.delta.copy_from_slice(&d_out[..n * last.output]);
        crate::simd::backward(act, &ws.acts[nl][..n * last.output], &mut ws.delta);
        for i in (0..nl).rev() {
            let l = self.layers[i];
            let xin: &[f32] = if i == 0 {
                &x[..n * input]
            } else if self.config.skips.contains(&i) {
                &ws.cat[i]
            } else {
                &ws.acts[i]
            };
            // ∂L/∂W (out×in) += δᵀ (out×n) · X (n×in)
            matmul(
                l.output,
                l.input,
                n,
                &mut grad[l.ew..l.ew + l.input * l.output],
                View::rows(l.input),
                true,
                &ws.delta,
                View::transposed(l.output),
                xin,
                View::rows(l.input),
                gemm::Parallelism::None,
            );
            let gb = &mut grad[l.eb..l.eb + l.output];
            for r in 0..n {
                for (o, g) in gb.iter_mut().enumerate() {
                    *g += ws.delta[r * l.output + o];
                }
            }
            if i == 0 && d_x.is_none() {
                break;
            }
            // ∂L/∂X (n×in) = δ (n×out) · W (out×in)
            ws.dx.resize(n * l.input, 0.0);
            matmul(
                n,
                l.input,
                l.output,
                &mut ws.dx,
                View::rows(l.input),
                false,
                &ws.delta,
                View::rows(l.output),
                &weights[l.ew..l.ew + l.input * l.output],
                View::rows(l.input),
                gemm::Parallelism::None,
            );
            if i == 0 {
                if let Some(dx) = d_x.as_deref_mut() {
                    for (a, b) in dx[..n * input].iter_mut().zip(&ws.dx) {
                        *a += *b;
                    }
                }
                break;
            }
            let hd = if self.config.skips.contains(&i) { l.input - input } else { l.input };
            if hd != l.input {
                if let Some(dx) = d_x.as_deref_mut() {
                    for r in 0..n {
                        for k in 0..input {
                            dx[r * input + k] += ws.dx[r * l.input + hd + k] * SQRT_HALF;
                        }
                    }
                }
            }
            let scale = if hd != l.input { SQRT_HALF } else { 1.0 };
            let act = self.activation_of(i - 1);
            ws.delta.resize(n * hd, 0.0);
            for r in 0..n {
                for k in 0..hd {
                    ws.delta[r * hd + k] = ws.dx[r * l.input + k] * scale;
                }
            }
            crate::simd::backward(act, &ws.acts[i][..n * hd], &mut ws.delta);
        }
    }

    /// Inference: outputs for `n` points.
    pub fn infer(&self, weights: &[f32], x: &[f32], n: usize, ws: &mut Workspace, out: &mut [f32]) {
        let o = self.config.output;
        out[..n * o].copy_from_slice(self.forward(weights, x, n, ws));
    }
}
