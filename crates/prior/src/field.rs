//! The prior's radiance field (TensoRF VM, paper §3.1; DESIGN §2.1).
//!
//! * Density: a VM tensor with `density_components` channels per mode; the sum of its
//!   `3·C` features plus `density_shift` goes through softplus: σ = softplus(f + shift).
//!   Alpha over a step δ (normalised units) is α = 1 − exp(−σ · δ · distance_scale); the
//!   constant is TensoRF's 25 and is used for every alpha of the project.
//! * Colour: a VM tensor with `appearance_components` channels per mode, a basis matrix
//!   (3·C → `app_features`), and an MLP on [features, view direction, sin/cos of both
//!   with 2 frequencies] → 128 → 128 → 3, ReLU, sigmoid (TensoRF's `MLP_Fea`).
//!
//! Positions are in the scene's normalised frame; the field covers the box `bbox` and maps
//! it to the unit cube of the encodings. Directions are unit vectors.
//!
//! Training evaluates chunks of samples: [`RadianceField::forward`] keeps what
//! [`RadianceField::backward`] needs in a [`FieldWorkspace`]; the backward returns the
//! gradients of the small parameters (basis, MLP) and the per-sample gradients of the VM
//! features, which [`RadianceField::backward_tables`] scatters into the tables for a whole
//! batch at once (parallel over the tensors' modes, no per-thread table copies).

use engine::encodings::{Encoding, Frequency, TensorfVm};
use engine::linalg::{matmul, Parallelism, View};
use engine::mlp::{Activation, Mlp, MlpConfig, Workspace};
use geom::Aabb;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FieldConfig {
    /// Grid vertices per axis (x, y, z) of both tensors.
    pub resolution: [usize; 3],
    /// Channels per mode of the density tensor (TensoRF: 16).
    pub density_components: usize,
    /// Channels per mode of the appearance tensor (TensoRF: 48).
    pub appearance_components: usize,
    /// Appearance features after the basis matrix (TensoRF: 27).
    pub app_features: usize,
    /// Frequencies of the sin/cos encoding of the view direction (TensoRF: 2).
    pub view_frequencies: usize,
    /// Frequencies of the sin/cos encoding of the appearance features (TensoRF: 2).
    pub feature_frequencies: usize,
    /// Hidden width of the colour MLP (two hidden layers; TensoRF: 128).
    pub mlp_hidden: usize,
    /// Added to the density feature before softplus (TensoRF: −10).
    pub density_shift: f32,
    /// Multiplies step lengths in alpha (TensoRF: 25).
    pub distance_scale: f32,
    /// Tensor components are initialised uniformly in ±init_scale (TensoRF: 0.1).
    pub init_scale: f32,
    /// Degree of the learned environment behind the box ([`render::Environment`]); `None`:
    /// rays that leave the box see the scene's fixed background colour.
    #[serde(default)]
    pub environment_degree: Option<usize>,
}

impl Default for FieldConfig {
    fn default() -> Self {
        FieldConfig {
            resolution: [128, 128, 128],
            density_components: 16,
            appearance_components: 48,
            app_features: 27,
            view_frequencies: 2,
            feature_frequencies: 2,
            mlp_hidden: 128,
            density_shift: -10.0,
            distance_scale: 25.0,
            init_scale: 0.1,
            environment_degree: None,
        }
    }
}

/// Sample positions and view directions of a batch (normalised frame, row-major n × 3).
#[derive(Debug, Clone, Copy)]
pub struct Samples<'a> {
    pub positions: &'a [f32],
    pub directions: &'a [f32],
}

impl Samples<'_> {
    pub fn len(&self) -> usize {
        self.positions.len() / 3
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }
}

/// The radiance field's parameters.
#[derive(Debug, Clone)]
pub struct RadianceField {
    pub config: FieldConfig,
    /// The region the tensors cover, normalised frame.
    pub bbox: Aabb,
    pub density: TensorfVm,
    pub appearance: TensorfVm,
    /// `app_features × 3·appearance_components`, row-major.
    pub basis: Vec<f32>,
    pub mlp: Mlp,
    /// The learned background, when [`FieldConfig::environment_degree`] asks for one.
    pub environment: Option<render::Environment>,
}

/// Gradients of every parameter group, laid out like the parameters (MLP: effective-weight
/// layout, see [`Mlp::param_gradient`]).
#[derive(Debug, Clone, Default)]
pub struct FieldGrads {
    pub density: Vec<f32>,
    pub appearance: Vec<f32>,
    pub basis: Vec<f32>,
    pub mlp: Vec<f32>,
    pub environment: Vec<f32>,
}

/// Scratch memory of one chunk, kept from the forward to the backward pass.
#[derive(Debug, Default, Clone)]
pub struct FieldWorkspace {
    n: usize,
    /// Samples of the last colour pass.
    nc: usize,
    unit: Vec<f32>,
    density_raw: Vec<f32>,
    sigma: Vec<f32>,
    app: Vec<f32>,
    feat: Vec<f32>,
    mlp_in: Vec<f32>,
    rgb: Vec<f32>,
    mlp_ws: Workspace,
    d_mlp_in: Vec<f32>,
    d_feat: Vec<f32>,
}

impl FieldWorkspace {
    /// Densities σ of the last forward pass.
    pub fn sigma(&self) -> &[f32] {
        &self.sigma[..self.n]
    }

    /// Colours of the last colour pass (n × 3).
    pub fn rgb(&self) -> &[f32] {
        &self.rgb[..self.nc * 3]
    }

    /// Positions of the last forward pass mapped to the unit cube (n × 3).
    pub fn unit_positions(&self) -> &[f32] {
        &self.unit[..self.n * 3]
    }
}

#[inline(always)]
fn softplus(x: f32) -> f32 {
    engine::simd::softplus(x, 1.0)
}

#[inline(always)]
fn sigmoid(x: f32) -> f32 {
    engine::simd::sigmoid(x)
}

impl RadianceField {
    pub fn new(config: FieldConfig, bbox: Aabb, seed: u64) -> Self {
        let density = TensorfVm::new(config.resolution, config.density_components, config.init_scale, seed);
        let appearance = TensorfVm::new(config.resolution, config.appearance_components, config.init_scale, seed + 1);
        let mut rng = engine::encodings::Rng::new(seed + 2);
        let app_in = 3 * config.appearance_components;
        // The basis is a bias-free linear layer: PyTorch's default uniform ±1/√in.
        let a = 1.0 / (app_in as f32).sqrt();
        let basis = (0..config.app_features * app_in).map(|_| rng.range(-a, a)).collect();
        let mlp_input = Self::mlp_input_dim(&config);
        let mlp = Mlp::new(
            MlpConfig {
                input: mlp_input,
                output: 3,
                hidden: config.mlp_hidden,
                hidden_layers: 2,
                activation: Activation::Relu,
                // The sigmoid is applied outside the MLP (see `forward`), so its output
                // layer stays linear.
                output_activation: Activation::None,
                skips: vec![],
                weight_norm: false,
            },
            seed + 3,
        );
        let environment = config.environment_degree.map(|d| render::Environment::uniform(d, [0.5; 3]));
        RadianceField { config, bbox, density, appearance, basis, mlp, environment }
    }

    /// Adds the field's parameters to a checkpoint as tensors `density`, `appearance`,
    /// `basis` (app_features × 3·C_c), `mlp` and, when learned, `environment` (basis
    /// functions × 3); [`RadianceField::read_tensors`] reads them.
    pub fn write_tensors(&self, t: &mut engine::checkpoint::Tensors) {
        t.insert("density", vec![self.density.params.len()], self.density.params.clone());
        t.insert("appearance", vec![self.appearance.params.len()], self.appearance.params.clone());
        t.insert("basis", vec![self.config.app_features, 3 * self.config.appearance_components], self.basis.clone());
        t.insert("mlp", vec![self.mlp.params.len()], self.mlp.params.clone());
        if let Some(e) = &self.environment {
            t.insert("environment", vec![e.coeffs.len() / 3, 3], e.coeffs.clone());
        }
    }

    /// Reads the parameters written by [`RadianceField::write_tensors`] into a field of the
    /// same configuration; a missing tensor or a size mismatch is an error naming `path`.
    pub fn read_tensors(
        &mut self,
        t: &engine::checkpoint::Tensors,
        path: &std::path::Path,
    ) -> Result<(), engine::checkpoint::CheckpointError> {
        for (name, dst) in [
            ("density", &mut self.density.params),
            ("appearance", &mut self.appearance.params),
            ("basis", &mut self.basis),
            ("mlp", &mut self.mlp.params),
        ] {
            let n = dst.len();
            dst.copy_from_slice(t.values(name, n, path)?);
        }
        if let Some(e) = &mut self.environment {
            let n = e.coeffs.len();
            e.coeffs.copy_from_slice(t.values("environment", n, path)?);
        }
        Ok(())
    }

    /// Width of the colour MLP's input: features, direction and their encodings.
    pub fn mlp_input_dim(c: &FieldConfig) -> usize {
        c.app_features * (1 + 2 * c.feature_frequencies) + 3 * (1 + 2 * c.view_frequencies)
    }

    /// Zeroed gradient buffers of the right sizes.
    pub fn zero_grads(&self) -> FieldGrads {
        FieldGrads {
            density: vec![0.0; self.density.params.len()],
            appearance: vec![0.0; self.appearance.params.len()],
            basis: vec![0.0; self.basis.len()],
            mlp: vec![0.0; self.mlp.grad_len()],
            environment: vec![0.0; render::Environment::param_count(self.environment.as_ref())],
        }
    }

    /// Maps normalised-frame positions into the unit cube of the tensors.
    pub fn to_unit(&self, p: &[f32], out: &mut [f32]) {
        let lo = self.bbox.min.as_vec3();
        let ext = self.bbox.extent().as_vec3();
        for (q, o) in p.chunks_exact(3).zip(out.chunks_exact_mut(3)) {
            o[0] = (q[0] - lo.x) / ext.x;
            o[1] = (q[1] - lo.y) / ext.y;
            o[2] = (q[2] - lo.z) / ext.z;
        }
    }

    /// Whether a normalised-frame position lies inside the field's box.
    pub fn contains(&self, p: [f32; 3]) -> bool {
        self.bbox.contains(glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
    }

    /// Densities σ at `positions` (normalised frame), `out.len() == n`. Outside the box σ = 0.
    pub fn density_at(&self, positions: &[f32], out: &mut [f32]) {
        let n = positions.len() / 3;
        let mut unit = vec![0.0; n * 3];
        self.to_unit(positions, &mut unit);
        let dc = 3 * self.config.density_components;
        let mut f = vec![0.0; n * dc];
        self.density.forward(&unit, &mut f);
        for (i, o) in out.iter_mut().enumerate().take(n) {
            let u = &unit[i * 3..i * 3 + 3];
            let inside = u.iter().all(|v| (0.0..=1.0).contains(v));
            *o = if inside {
                softplus(f[i * dc..(i + 1) * dc].iter().sum::<f32>() + self.config.density_shift)
            } else {
                0.0
            };
        }
    }

    /// α = 1 − exp(−σ · step · distance_scale) at `positions`, for a step in normalised units.
    pub fn alpha_at(&self, positions: &[f32], step: f32, out: &mut [f32]) {
        self.density_at(positions, out);
        let k = step * self.config.distance_scale;
        out.iter_mut().for_each(|s| *s = 1.0 - (-*s * k).exp());
    }

    /// Forward pass of a chunk: densities and view-dependent colours, keeping what the
    /// backward pass needs. `mlp_weights` are `self.mlp.effective_weights()` (once per batch).
    pub fn forward(&self, mlp_weights: &[f32], s: Samples, ws: &mut FieldWorkspace) {
        self.forward_density(s.positions, ws);
        let unit = std::mem::take(&mut ws.unit);
        self.forward_color_unit(mlp_weights, &unit, s.directions, ws);
        ws.unit = unit;
    }

    /// Densities only (the cheap part): σ for every sample, kept in the workspace.
    pub fn forward_density(&self, positions: &[f32], ws: &mut FieldWorkspace) {
        let n = positions.len() / 3;
        let c = &self.config;
        let dc = 3 * c.density_components;
        ws.n = n;
        ws.unit.resize(n * 3, 0.0);
        self.to_unit(positions, &mut ws.unit);
        ws.density_raw.resize(n * dc, 0.0);
        self.density.forward(&ws.unit, &mut ws.density_raw);
        ws.sigma.resize(n, 0.0);
        for i in 0..n {
            let u = &ws.unit[i * 3..i * 3 + 3];
            let inside = u.iter().all(|v| (0.0..=1.0).contains(v));
            let f: f32 = ws.density_raw[i * dc..(i + 1) * dc].iter().sum();
            ws.sigma[i] = if inside { softplus(f + c.density_shift) } else { 0.0 };
        }
    }

    /// Colours only, for samples given in the tensors' unit coordinates (TensoRF evaluates
    /// appearance only where the rendering weight is significant); kept in the workspace's
    /// colour part, which is separate from the density part.
    pub fn forward_color_unit(&self, mlp_weights: &[f32], unit: &[f32], directions: &[f32], ws: &mut FieldWorkspace) {
        let n = unit.len() / 3;
        let c = &self.config;
        let (ac, af) = (3 * c.appearance_components, c.app_features);
        ws.nc = n;
        ws.app.resize(n * ac, 0.0);
        self.appearance.forward(unit, &mut ws.app);
        // feat (n × af) = app (n × ac) · basisᵀ
        ws.feat.resize(n * af, 0.0);
        matmul(
            n,
            af,
            ac,
            &mut ws.feat,
            View::rows(af),
            false,
            &ws.app,
            View::rows(ac),
            &self.basis,
            View::transposed(ac),
            Parallelism::None,
        );
        let md = Self::mlp_input_dim(c);
        ws.mlp_in.resize(n * md, 0.0);
        let fe = Frequency { input_dim: af, frequencies: c.feature_frequencies, include_input: true };
        let de = Frequency { input_dim: 3, frequencies: c.view_frequencies, include_input: true };
        let (fo, dout) = (fe.output_dim(), de.output_dim());
        for i in 0..n {
            let row = &mut ws.mlp_in[i * md..(i + 1) * md];
            fe.forward(&ws.feat[i * af..(i + 1) * af], &mut row[..fo]);
            de.forward(&directions[i * 3..i * 3 + 3], &mut row[fo..fo + dout]);
        }
        let out = self.mlp.forward(mlp_weights, &ws.mlp_in, n, &mut ws.mlp_ws);
        ws.rgb.resize(n * 3, 0.0);
        for (r, o) in ws.rgb.iter_mut().zip(out) {
            *r = sigmoid(*o);
        }
    }

    /// Backward pass after [`RadianceField::forward`] on the same workspace, given ∂L/∂σ
    /// (n) and ∂L/∂rgb (n × 3). Adds the basis and MLP gradients into `grads` and writes
    /// the per-sample gradients of the density features (n × 3·C_σ) and appearance
    /// features (n × 3·C_c) for [`RadianceField::backward_tables`].
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        mlp_weights: &[f32],
        d_sigma: &[f32],
        d_rgb: &[f32],
        ws: &mut FieldWorkspace,
        grads: &mut FieldGrads,
        d_density_feat: &mut [f32],
        d_app_feat: &mut [f32],
    ) {
        self.backward_density(d_sigma, ws, d_density_feat);
        self.backward_color(mlp_weights, d_rgb, ws, grads, d_app_feat);
    }

    /// ∂L/∂σ → per-sample density-feature gradients (n × 3·C_σ).
    pub fn backward_density(&self, d_sigma: &[f32], ws: &FieldWorkspace, d_density_feat: &mut [f32]) {
        let c = &self.config;
        let dc = 3 * c.density_components;
        // σ = softplus(Σf + shift) ⇒ ∂σ/∂f_k = sigmoid(Σf + shift) for every feature k.
        for i in 0..ws.n {
            let inside = ws.unit[i * 3..i * 3 + 3].iter().all(|v| (0.0..=1.0).contains(v));
            let f: f32 = ws.density_raw[i * dc..(i + 1) * dc].iter().sum();
            let g = if inside { d_sigma[i] * sigmoid(f + c.density_shift) } else { 0.0 };
            d_density_feat[i * dc..(i + 1) * dc].fill(g);
        }
    }

    /// ∂L/∂rgb of the samples of the last colour pass → basis and MLP gradients and the
    /// per-sample appearance-feature gradients (n × 3·C_c).
    pub fn backward_color(
        &self,
        mlp_weights: &[f32],
        d_rgb: &[f32],
        ws: &mut FieldWorkspace,
        grads: &mut FieldGrads,
        d_app_feat: &mut [f32],
    ) {
        let n = ws.nc;
        let c = &self.config;
        let (ac, af) = (3 * c.appearance_components, c.app_features);
        // rgb = sigmoid(o) ⇒ ∂rgb/∂o = rgb (1 − rgb)
        let mut d_out = vec![0.0f32; n * 3];
        for j in 0..n * 3 {
            d_out[j] = d_rgb[j] * ws.rgb[j] * (1.0 - ws.rgb[j]);
        }
        let md = Self::mlp_input_dim(c);
        ws.d_mlp_in.resize(n * md, 0.0);
        self.mlp.backward(mlp_weights, &ws.mlp_in, &d_out, &mut ws.mlp_ws, &mut grads.mlp, Some(&mut ws.d_mlp_in));
        let fe = Frequency { input_dim: af, frequencies: c.feature_frequencies, include_input: true };
        let fo = fe.output_dim();
        ws.d_feat.resize(n * af, 0.0);
        for i in 0..n {
            let mut none = [];
            fe.backward(
                &ws.feat[i * af..(i + 1) * af],
                &ws.d_mlp_in[i * md..i * md + fo],
                &mut none,
                Some(&mut ws.d_feat[i * af..(i + 1) * af]),
            );
        }
        // feat = app · basisᵀ ⇒ ∂basis (af × ac) += d_featᵀ · app, ∂app (n × ac) = d_feat · basis
        matmul(
            af,
            ac,
            n,
            &mut grads.basis,
            View::rows(ac),
            true,
            &ws.d_feat,
            View::transposed(af),
            &ws.app,
            View::rows(ac),
            Parallelism::None,
        );
        matmul(
            n,
            ac,
            af,
            d_app_feat,
            View::rows(ac),
            false,
            &ws.d_feat,
            View::rows(af),
            &self.basis,
            View::rows(ac),
            Parallelism::None,
        );
    }

    /// Scatters per-sample density- and appearance-feature gradients into the tensors'
    /// gradients; the two sets of samples may differ (appearance only where it was evaluated).
    pub fn backward_tables_split(
        &self,
        unit_density: &[f32],
        d_density_feat: &[f32],
        unit_app: &[f32],
        d_app_feat: &[f32],
        grads: &mut FieldGrads,
    ) {
        TensorfVm::backward_modes_many(&mut [
            (&self.density, unit_density, d_density_feat, &mut grads.density),
            (&self.appearance, unit_app, d_app_feat, &mut grads.appearance),
        ]);
    }

    /// Scatters per-sample feature gradients of a whole batch into the tensors' gradients
    /// (parallel over all modes of both tensors).
    pub fn backward_tables(
        &self,
        unit_positions: &[f32],
        d_density_feat: &[f32],
        d_app_feat: &[f32],
        grads: &mut FieldGrads,
    ) {
        TensorfVm::backward_modes_many(&mut [
            (&self.density, unit_positions, d_density_feat, &mut grads.density),
            (&self.appearance, unit_positions, d_app_feat, &mut grads.appearance),
        ]);
    }
}
