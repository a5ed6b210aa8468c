//! The SDF fields. `grid` (the fast default): a multi-resolution hash grid and a small
//! MLP give the signed distance f(x) and a geometry feature; a colour MLP maps (feature,
//! view direction, position) to RGB. Positions are in the scene's normalised frame; the
//! hash grid sees them mapped to the unit cube of the field's box. `neus-mlp` (the
//! paper's network): positions and their 6-frequency sin/cos encoding into an 8×256
//! softplus(β = 100) MLP with a skip at layer 4, weight normalisation and geometric
//! initialisation, 256 geometry features, and a 4×256 colour MLP on (feature, view
//! direction, position). NeuS's colour network also takes the SDF's normal; here it does
//! not (its gradient would need second derivatives of the SDF), which the grid field
//! does without too.
//!
//! Chunks of points go through [`SdfField::sdf_forward`] / [`SdfField::sdf_backward`] and
//! [`SdfField::color_forward`] / [`SdfField::color_backward`] with a per-thread
//! [`FieldWs`]; the hash grid's parameter gradient is not formed per chunk but from the
//! per-point feature gradients of the whole batch at once
//! ([`SdfField::grid_backward`], parallel over levels), so no thread holds a copy of the
//! tables.

use engine::checkpoint::{CheckpointError, Tensors};
use engine::{Activation, Encoding, Frequency, HashGrid, HashGridConfig, Mlp, MlpConfig, Workspace};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Which SDF network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FieldKind {
    /// Hash grid + one-hidden-layer MLP (fast).
    #[default]
    Grid,
    /// The paper's 8×256 MLP on a frequency encoding.
    NeusMlp,
}

impl std::str::FromStr for FieldKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "grid" => Ok(FieldKind::Grid),
            "neus-mlp" => Ok(FieldKind::NeusMlp),
            _ => Err(format!("unknown field '{s}' (expected grid or neus-mlp)")),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FieldConfig {
    #[serde(default)]
    pub kind: FieldKind,
    /// Frequencies of the `neus-mlp` position encoding.
    #[serde(default = "default_frequencies")]
    pub frequencies: usize,
    pub grid: HashGridConfig,
    /// Hidden width of the SDF MLP (one hidden layer, softplus β = 100).
    pub sdf_hidden: usize,
    /// Geometry features passed from the SDF MLP to the colour MLP.
    pub geo_features: usize,
    /// Hidden width of the colour MLP (two hidden layers, ReLU, sigmoid output).
    pub color_hidden: usize,
    /// Radius of the initial sphere (normalised units).
    pub init_radius: f32,
    /// Inverted sphere (positive inside: cameras inside a room) or a plain one (objects).
    pub inverted: bool,
    /// Initial inverse deviation s (NeuS: e^{10·0.3} = 20).
    pub init_s: f32,
    /// Degree of the learned environment behind the box ([`render::Environment`]); `None`:
    /// rays that leave the box see the scene's fixed background colour.
    #[serde(default)]
    pub environment_degree: Option<usize>,
}

fn default_frequencies() -> usize {
    6
}

impl FieldConfig {
    /// The paper's network: 256 geometry features, colour MLP 4×256 (the SDF MLP's shape
    /// is fixed: [`MlpConfig::neus_sdf`]).
    pub fn neus_mlp() -> Self {
        FieldConfig { kind: FieldKind::NeusMlp, geo_features: 256, color_hidden: 256, ..FieldConfig::default() }
    }

    pub fn for_kind(kind: FieldKind) -> Self {
        match kind {
            FieldKind::Grid => FieldConfig::default(),
            FieldKind::NeusMlp => FieldConfig::neus_mlp(),
        }
    }
}

impl Default for FieldConfig {
    fn default() -> Self {
        FieldConfig {
            kind: FieldKind::Grid,
            frequencies: 6,
            grid: HashGridConfig::default(),
            sdf_hidden: 64,
            geo_features: 15,
            color_hidden: 64,
            init_radius: 0.5,
            inverted: false,
            init_s: 20.0,
            environment_degree: None,
        }
    }
}

/// Per-thread scratch memory.
#[derive(Default)]
pub struct FieldWs {
    unit: Vec<f32>,
    feat: Vec<f32>,
    sdf_in: Vec<f32>,
    sdf_ws: Workspace,
    col_in: Vec<f32>,
    col_ws: Workspace,
    d_in: Vec<f32>,
}

/// The position encoding in front of the SDF MLP.
#[derive(Debug, Clone)]
pub enum Encoder {
    /// Trainable hash grid over the field's box (seen in its unit cube).
    Grid(HashGrid),
    /// sin/cos of the normalised position at octave frequencies (no parameters).
    Frequency(Frequency),
}

impl Encoder {
    pub fn output_dim(&self) -> usize {
        match self {
            Encoder::Grid(g) => g.output_dim(),
            Encoder::Frequency(f) => f.output_dim(),
        }
    }

    /// Trainable parameters (none for the frequency encoding).
    pub fn params(&self) -> &[f32] {
        match self {
            Encoder::Grid(g) => &g.params,
            Encoder::Frequency(_) => &[],
        }
    }

    pub fn params_mut(&mut self) -> &mut [f32] {
        match self {
            Encoder::Grid(g) => &mut g.params,
            Encoder::Frequency(_) => &mut [],
        }
    }

    pub fn as_grid(&self) -> Option<&HashGrid> {
        match self {
            Encoder::Grid(g) => Some(g),
            Encoder::Frequency(_) => None,
        }
    }

    pub fn as_grid_mut(&mut self) -> Option<&mut HashGrid> {
        match self {
            Encoder::Grid(g) => Some(g),
            Encoder::Frequency(_) => None,
        }
    }
}

#[derive(Debug, Clone)]
pub struct SdfField {
    pub config: FieldConfig,
    /// Box of the field in the normalised frame.
    pub min: [f32; 3],
    pub max: [f32; 3],
    pub encoder: Encoder,
    pub sdf_mlp: Mlp,
    pub color_mlp: Mlp,
    /// ln s (the inverse deviation is learned in log space).
    pub log_s: f32,
    /// The learned background, when [`FieldConfig::environment_degree`] asks for one.
    pub environment: Option<render::Environment>,
}

/// Gradients of the small parameter groups for one chunk (the hash grid's come from
/// [`SdfField::grid_backward`]).
pub struct SmallGrads {
    pub sdf_mlp: Vec<f32>,
    pub color_mlp: Vec<f32>,
    pub log_s: f64,
}

impl SdfField {
    pub fn new(config: FieldConfig, min: [f32; 3], max: [f32; 3], seed: u64) -> Self {
        let encoder = match config.kind {
            FieldKind::Grid => Encoder::Grid(HashGrid::new(config.grid, seed)),
            FieldKind::NeusMlp => {
                let mut f = Frequency::new(3, config.frequencies);
                // The raw position is the MLP's first three inputs already.
                f.include_input = false;
                Encoder::Frequency(f)
            }
        };
        let feat = encoder.output_dim();
        let (sdf_cfg, col_layers) = match config.kind {
            FieldKind::Grid => (
                MlpConfig {
                    input: 3 + feat,
                    output: 1 + config.geo_features,
                    hidden: config.sdf_hidden,
                    hidden_layers: 1,
                    activation: Activation::Softplus { beta: 100.0 },
                    output_activation: Activation::None,
                    skips: vec![],
                    weight_norm: false,
                },
                2,
            ),
            FieldKind::NeusMlp => (MlpConfig::neus_sdf(3 + feat, config.geo_features), 4),
        };
        let mut sdf_mlp = Mlp::new(sdf_cfg, seed ^ 1);
        sdf_mlp.geometric_init(config.init_radius, config.inverted, 3, seed ^ 2);
        let col_cfg = MlpConfig {
            input: config.geo_features + 6,
            output: 3,
            hidden: config.color_hidden,
            hidden_layers: col_layers,
            activation: Activation::Relu,
            output_activation: Activation::Sigmoid,
            skips: vec![],
            weight_norm: config.kind == FieldKind::NeusMlp,
        };
        let color_mlp = Mlp::new(col_cfg, seed ^ 3);
        let environment = config.environment_degree.map(|d| render::Environment::uniform(d, [0.5; 3]));
        SdfField { log_s: config.init_s.ln(), config, min, max, encoder, sdf_mlp, color_mlp, environment }
    }

    pub fn s(&self) -> f32 {
        self.log_s.exp()
    }

    pub fn small_grads(&self) -> SmallGrads {
        SmallGrads {
            sdf_mlp: vec![0.0; self.sdf_mlp.grad_len()],
            color_mlp: vec![0.0; self.color_mlp.grad_len()],
            log_s: 0.0,
        }
    }

    /// Hash-grid coordinates (unit cube of the box, clamped) of normalised positions.
    pub fn to_unit(&self, p: &[f32], out: &mut Vec<f32>) {
        out.resize(p.len(), 0.0);
        for (q, o) in p.chunks_exact(3).zip(out.chunks_exact_mut(3)) {
            for a in 0..3 {
                o[a] = ((q[a] - self.min[a]) / (self.max[a] - self.min[a])).clamp(0.0, 1.0);
            }
        }
    }

    /// SDF and geometry features of `n` points (n × 3, normalised frame): n × (1 + G), SDF
    /// first. Keeps what [`SdfField::sdf_backward`] needs in `ws`.
    pub fn sdf_forward<'w>(&self, w: &[f32], p: &[f32], ws: &'w mut FieldWs) -> &'w [f32] {
        let n = p.len() / 3;
        let fd = self.encoder.output_dim();
        ws.feat.resize(n * fd, 0.0);
        match &self.encoder {
            Encoder::Grid(g) => {
                self.to_unit(p, &mut ws.unit);
                g.forward(&ws.unit, &mut ws.feat)
            }
            Encoder::Frequency(f) => f.forward(p, &mut ws.feat),
        }
        let d = 3 + fd;
        ws.sdf_in.resize(n * d, 0.0);
        for i in 0..n {
            ws.sdf_in[i * d..i * d + 3].copy_from_slice(&p[i * 3..i * 3 + 3]);
            ws.sdf_in[i * d + 3..(i + 1) * d].copy_from_slice(&ws.feat[i * fd..(i + 1) * fd]);
        }
        self.sdf_mlp.forward(w, &ws.sdf_in, n, &mut ws.sdf_ws)
    }

    /// Backward of the last [`SdfField::sdf_forward`] on `ws`: adds the MLP's gradient into
    /// `g` and writes ∂L/∂(hash features) (n × levels·features) into `d_feat`.
    pub fn sdf_backward(&self, w: &[f32], d_out: &[f32], ws: &mut FieldWs, g: &mut [f32], d_feat: &mut [f32]) {
        let d = 3 + self.encoder.output_dim();
        let n = ws.sdf_in.len() / d;
        ws.d_in.resize(n * d, 0.0);
        self.sdf_mlp.backward(w, &ws.sdf_in, d_out, &mut ws.sdf_ws, g, Some(&mut ws.d_in));
        let fd = d - 3;
        for i in 0..n {
            d_feat[i * fd..(i + 1) * fd].copy_from_slice(&ws.d_in[i * d + 3..(i + 1) * d]);
        }
    }

    /// Colours (n × 3) from geometry features (n × G), unit view directions and positions.
    pub fn color_forward<'w>(&self, w: &[f32], geo: &[f32], dirs: &[f32], p: &[f32], ws: &'w mut FieldWs) -> &'w [f32] {
        let g = self.config.geo_features;
        let n = dirs.len() / 3;
        let d = g + 6;
        ws.col_in.resize(n * d, 0.0);
        for i in 0..n {
            let row = &mut ws.col_in[i * d..(i + 1) * d];
            row[..g].copy_from_slice(&geo[i * g..(i + 1) * g]);
            row[g..g + 3].copy_from_slice(&dirs[i * 3..i * 3 + 3]);
            row[g + 3..].copy_from_slice(&p[i * 3..i * 3 + 3]);
        }
        self.color_mlp.forward(w, &ws.col_in, n, &mut ws.col_ws)
    }

    /// Backward of the last [`SdfField::color_forward`]: adds the MLP's gradient into `g`
    /// and writes ∂L/∂geo (n × G) into `d_geo`.
    pub fn color_backward(&self, w: &[f32], d_rgb: &[f32], ws: &mut FieldWs, g: &mut [f32], d_geo: &mut [f32]) {
        let gf = self.config.geo_features;
        let d = gf + 6;
        let n = ws.col_in.len() / d;
        ws.d_in.resize(n * d, 0.0);
        self.color_mlp.backward(w, &ws.col_in, d_rgb, &mut ws.col_ws, g, Some(&mut ws.d_in));
        for i in 0..n {
            d_geo[i * gf..(i + 1) * gf].copy_from_slice(&ws.d_in[i * d..i * d + gf]);
        }
    }

    /// The encoder's parameter gradient from per-point feature gradients of a whole batch
    /// (nothing for the frequency encoding).
    pub fn grid_backward(&self, positions: &[f32], d_feat: &[f32], d_params: &mut [f32]) {
        if let Encoder::Grid(g) = &self.encoder {
            let mut unit = Vec::new();
            self.to_unit(positions, &mut unit);
            g.backward_levels(&unit, d_feat, d_params);
        }
    }

    /// SDF only, for any number of points (parallel; for meshing and probes).
    pub fn sdf(&self, p: &[f32], out: &mut [f32]) {
        self.sdf_with_weights(&self.sdf_mlp.effective_weights(), p, out);
    }

    /// [`SdfField::sdf`] with the SDF MLP's effective weights `w` given (as training
    /// computes them once per step).
    pub fn sdf_with_weights(&self, w: &[f32], p: &[f32], out: &mut [f32]) {
        use rayon::prelude::*;
        let od = 1 + self.config.geo_features;
        out.par_chunks_mut(4096).zip(p.par_chunks(4096 * 3)).for_each_init(FieldWs::default, |ws, (o, q)| {
            let r = self.sdf_forward(w, q, ws);
            for (k, v) in o.iter_mut().enumerate() {
                *v = r[k * od];
            }
        });
    }

    /// Unit normals (∇f / |∇f| by central differences of step `h`) and colours seen along
    /// −normal, for mesh vertices (parallel).
    pub fn normals_and_colors(&self, p: &[f32], h: f32) -> (Vec<f32>, Vec<f32>) {
        use rayon::prelude::*;
        let n = p.len() / 3;
        let probes = central_difference_probes(p, h);
        let mut f = vec![0.0f32; n * 6];
        self.sdf(&probes, &mut f);
        let mut normals = vec![0.0f32; n * 3];
        for i in 0..n {
            let g = [0, 1, 2].map(|a| f[i * 6 + a * 2] - f[i * 6 + a * 2 + 1]);
            let len = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt().max(1e-12);
            normals[i * 3..i * 3 + 3].copy_from_slice(&g.map(|v| v / len));
        }
        let ws_sdf = self.sdf_mlp.effective_weights();
        let ws_col = self.color_mlp.effective_weights();
        let od = 1 + self.config.geo_features;
        let gf = self.config.geo_features;
        let mut colors = vec![0.0f32; n * 3];
        colors.par_chunks_mut(4096 * 3).enumerate().for_each_init(FieldWs::default, |ws, (c, out)| {
            let a = c * 4096;
            let b = (a + 4096).min(n);
            let q = &p[a * 3..b * 3];
            let r = self.sdf_forward(&ws_sdf, q, ws).to_vec();
            let geo: Vec<f32> = (0..b - a).flat_map(|k| r[k * od + 1..k * od + 1 + gf].to_vec()).collect();
            let dirs: Vec<f32> = normals[a * 3..b * 3].iter().map(|v| -v).collect();
            out.copy_from_slice(self.color_forward(&ws_col, &geo, &dirs, q, ws));
        });
        (normals, colors)
    }

    pub fn write_tensors(&self, t: &mut Tensors) {
        if let Encoder::Grid(g) = &self.encoder {
            t.insert("grid", vec![g.params.len()], g.params.clone());
        }
        t.insert("sdf_mlp", vec![self.sdf_mlp.params.len()], self.sdf_mlp.params.clone());
        t.insert("color_mlp", vec![self.color_mlp.params.len()], self.color_mlp.params.clone());
        t.insert("log_s", vec![1], vec![self.log_s]);
        t.insert("box", vec![6], [self.min, self.max].concat());
        if let Some(e) = &self.environment {
            t.insert("environment", vec![e.coeffs.len() / 3, 3], e.coeffs.clone());
        }
    }

    pub fn read_tensors(&mut self, t: &Tensors, path: &Path) -> Result<(), CheckpointError> {
        if let Encoder::Grid(g) = &mut self.encoder {
            let n = g.params.len();
            g.params.copy_from_slice(t.values("grid", n, path)?);
        }
        for (name, dst) in [("sdf_mlp", &mut self.sdf_mlp.params), ("color_mlp", &mut self.color_mlp.params)] {
            let n = dst.len();
            dst.copy_from_slice(t.values(name, n, path)?);
        }
        self.log_s = t.values("log_s", 1, path)?[0];
        let b = t.values("box", 6, path)?;
        self.min = [b[0], b[1], b[2]];
        self.max = [b[3], b[4], b[5]];
        if let Some(e) = &mut self.environment {
            let n = e.coeffs.len();
            e.coeffs.copy_from_slice(t.values("environment", n, path)?);
        }
        Ok(())
    }
}

/// The six central-difference probes of each point (n × 3): x + h·e_a, then x − h·e_a,
/// for a = 0, 1, 2, so the gradient along `a` is (f[6i + 2a] − f[6i + 2a + 1]) / 2h.
pub fn central_difference_probes(p: &[f32], h: f32) -> Vec<f32> {
    let n = p.len() / 3;
    let mut probes = vec![0.0f32; n * 18];
    for i in 0..n {
        for a in 0..3 {
            for (s, sign) in [(0usize, 1.0f32), (1, -1.0)] {
                let b = i * 18 + (a * 2 + s) * 3;
                probes[b..b + 3].copy_from_slice(&p[i * 3..i * 3 + 3]);
                probes[b + a] += sign * h;
            }
        }
    }
    probes
}

#[cfg(test)]
mod tests {
    use super::*;
    use engine::gradcheck::{check, Tolerance};

    fn small() -> SdfField {
        let cfg = FieldConfig {
            grid: HashGridConfig { levels: 4, features: 2, log2_table_size: 10, base_res: 4, max_res: 32 },
            sdf_hidden: 16,
            geo_features: 3,
            color_hidden: 16,
            ..Default::default()
        };
        let mut f = SdfField::new(cfg, [-1.0; 3], [1.0; 3], 5);
        let mut rng = engine::encodings::Rng::new(9);
        for v in f.encoder.params_mut().iter_mut() {
            *v = rng.range(-0.3, 0.3);
        }
        f
    }

    #[test]
    fn geometric_init_is_a_sphere() {
        let f = SdfField::new(FieldConfig { init_radius: 0.5, ..Default::default() }, [-1.0; 3], [1.0; 3], 1);
        let mut out = [0.0f32; 2];
        f.sdf(&[0.0, 0.0, 0.0, 0.9, 0.0, 0.0], &mut out);
        // One hidden layer of softplus(100) units approximates ‖x‖ − r up to a small offset
        // (softplus(0) = ln 2 / β per unit): inside negative, outside positive, slope ≈ 1.
        assert!(out[0] < -0.3 && out[1] > 0.3 && (out[1] - out[0] - 0.9).abs() < 0.1, "{out:?}");
        let inv = SdfField::new(FieldConfig { inverted: true, ..Default::default() }, [-1.0; 3], [1.0; 3], 1);
        inv.sdf(&[0.0, 0.0, 0.0, 0.9, 0.0, 0.0], &mut out);
        assert!(out[0] > 0.4 && out[1] < -0.3, "{out:?}");
    }

    /// The deep network's geometric initialisation is a sphere only approximately: the
    /// softplus(β = 100) offset (ln 2/β per unit) adds up over eight layers, so the zero
    /// level sits inside the requested radius. Checked: negative at the centre, positive
    /// outside, about the same zero radius in every direction (the random first layer makes it
    /// a lumpy sphere), slope near 1, and the inverted
    /// form has the opposite signs.
    #[test]
    fn neus_mlp_geometric_init_is_a_sphere() {
        let cfg = FieldConfig { init_radius: 0.5, ..FieldConfig::neus_mlp() };
        let f = SdfField::new(cfg.clone(), [-1.0; 3], [1.0; 3], 1);
        assert!(f.encoder.params().is_empty() && f.sdf_mlp.config.hidden_layers == 8);
        let radius_along = |field: &SdfField, d: [f32; 3]| {
            let pts: Vec<f32> = (0..=100).flat_map(|i| d.map(|v| v * i as f32 / 100.0)).collect();
            let mut out = vec![0.0f32; 101];
            field.sdf(&pts, &mut out);
            let i = out.windows(2).position(|w| (w[0] < 0.0) != (w[1] < 0.0)).expect("one zero crossing");
            (i as f32 / 100.0, out)
        };
        let s = 1.0 / 3f32.sqrt();
        let (r0, out) = radius_along(&f, [1.0, 0.0, 0.0]);
        assert!(out[0] < 0.0 && out[100] > 0.0 && (0.2..0.6).contains(&r0), "{r0} {out:?}");
        let slope = (out[100] - out[60]) / 0.4;
        assert!((0.7..1.3).contains(&slope), "slope {slope}");
        for d in [[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [s, s, -s]] {
            let (r, _) = radius_along(&f, d);
            assert!((r - r0).abs() < 0.15, "radius {r} along {d:?} vs {r0}");
        }
        let inv = SdfField::new(FieldConfig { inverted: true, ..cfg }, [-1.0; 3], [1.0; 3], 1);
        let (_, out) = radius_along(&inv, [1.0, 0.0, 0.0]);
        assert!(out[0] > 0.0 && out[100] < 0.0, "{out:?}");
    }

    /// The SDF and colour chain (hash grid → SDF MLP → colour MLP) against finite
    /// differences, in the hash-grid parameters and in both MLPs.
    #[test]
    fn sdf_and_color_backward_match_finite_differences() {
        fd_check(small());
    }

    /// The same for the paper's network (frequency encoding → 8×256 MLP with a skip and
    /// weight normalisation → 4×256 colour MLP), with random weights so no layer is idle.
    #[test]
    fn neus_mlp_backward_matches_finite_differences() {
        let mut f = SdfField::new(FieldConfig::neus_mlp(), [-1.0; 3], [1.0; 3], 2);
        let mut rng = engine::encodings::Rng::new(11);
        for v in f.sdf_mlp.params.iter_mut() {
            *v += rng.range(-0.02, 0.02);
        }
        fd_check(f);
    }

    fn fd_check(f: SdfField) {
        let n = 7;
        let mut rng = engine::encodings::Rng::new(4);
        let p: Vec<f32> = (0..n * 3).map(|_| rng.range(-0.9, 0.9)).collect();
        let dirs: Vec<f32> = (0..n).flat_map(|_| [0.6f32, 0.0, 0.8]).collect();
        let g = f.config.geo_features;
        let run = |field: &SdfField| {
            let mut ws = FieldWs::default();
            let ws_s = field.sdf_mlp.effective_weights();
            let ws_c = field.color_mlp.effective_weights();
            let out = field.sdf_forward(&ws_s, &p, &mut ws).to_vec();
            let geo: Vec<f32> = (0..n).flat_map(|k| out[k * (1 + g) + 1..(k + 1) * (1 + g)].to_vec()).collect();
            let rgb = field.color_forward(&ws_c, &geo, &dirs, &p, &mut ws).to_vec();
            let mut o: Vec<f32> = (0..n).map(|k| out[k * (1 + g)]).collect();
            o.extend(rgb);
            o
        };
        let (ng, ns) = (f.encoder.params().len(), f.sdf_mlp.params.len());
        let mut params = f.encoder.params().to_vec();
        params.extend(&f.sdf_mlp.params);
        params.extend(&f.color_mlp.params);
        let with = |pr: &[f32]| {
            let mut q = f.clone();
            q.encoder.params_mut().copy_from_slice(&pr[..ng]);
            q.sdf_mlp.params.copy_from_slice(&pr[ng..ng + ns]);
            q.color_mlp.params.copy_from_slice(&pr[ng + ns..]);
            q
        };
        check(
            "sdf field",
            &params,
            &[],
            |pr, _| run(&with(pr)),
            |pr, _, r| {
                let q = with(pr);
                let mut ws = FieldWs::default();
                let ws_s = q.sdf_mlp.effective_weights();
                let ws_c = q.color_mlp.effective_weights();
                let out = q.sdf_forward(&ws_s, &p, &mut ws).to_vec();
                let geo: Vec<f32> = (0..n).flat_map(|k| out[k * (1 + g) + 1..(k + 1) * (1 + g)].to_vec()).collect();
                q.color_forward(&ws_c, &geo, &dirs, &p, &mut ws);
                let mut gr = q.small_grads();
                let mut d_geo = vec![0.0; n * g];
                q.color_backward(&ws_c, &r[n..], &mut ws, &mut gr.color_mlp, &mut d_geo);
                let mut d_out = vec![0.0; n * (1 + g)];
                for k in 0..n {
                    d_out[k * (1 + g)] = r[k];
                    d_out[k * (1 + g) + 1..(k + 1) * (1 + g)].copy_from_slice(&d_geo[k * g..(k + 1) * g]);
                }
                let fd = q.encoder.output_dim();
                let mut d_feat = vec![0.0; n * fd];
                q.sdf_backward(&ws_s, &d_out, &mut ws, &mut gr.sdf_mlp, &mut d_feat);
                let mut d_grid = vec![0.0; ng];
                q.grid_backward(&p, &d_feat, &mut d_grid);
                d_grid.extend(q.sdf_mlp.param_gradient(&gr.sdf_mlp));
                d_grid.extend(q.color_mlp.param_gradient(&gr.color_mlp));
                (d_grid, vec![])
            },
            Tolerance { max_params: 120, ..Default::default() },
        )
        .unwrap();
    }
}
