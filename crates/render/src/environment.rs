//! A learned background: the colour a ray sees where nothing in the box stops it, as a
//! function of its direction only (a distant environment).
//!
//! Images without an alpha channel show whatever lies behind the scene — a sky, the far
//! walls of a capture room. Composited on a fixed colour, that light must be painted by the
//! field itself: a grid radiance field fills its box with a faint haze tinted like the sky
//! (which keeps its occupancy mask from skipping anything), an SDF lays a sheet at the
//! edge of its box. An environment lets those rays leave the box empty.
//!
//! The model: per colour channel, real spherical harmonics up to [`Environment::degree`]
//! (at most 3, 16 coefficients) of the unit direction, scaled so the constant one is 1,
//! through a sigmoid: `b(d) = sigmoid(Σ_k c_k Y_k(d) / Y_0)`. Smooth by construction (a few
//! parameters, no texels to overfit single rays); the constant coefficient alone is the
//! logit of a learned uniform colour.

/// What rays that leave the box unstopped see (a configuration key of both stages).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackgroundModel {
    /// For images without an alpha channel: random in the prior's training on an indoor
    /// scene, learned for a scene seen from outside (not indoor, most cameras outside its
    /// box); else the colour the images were composited on.
    Auto,
    /// The colour RGBA images were composited on (white unless the loader was told black).
    /// The surface stage's default: on an object scene a learned background makes the prior
    /// more accurate (the prior's default is `Auto`), but a surface that learns its own as
    /// well loses the ground and the object, while one keeping this colour does not
    /// (docs/experiments/2026-12-17-learned-background.md).
    #[default]
    Fixed,
    /// An [`Environment`] trained with the field.
    Learned,
    /// The prior only: a random colour per training ray, drawn afresh at every step from
    /// the prior's `random_background_from` on (the fixed colour before it, and when rendering).
    /// A ray that leaves the box unstopped cannot match its photograph, so the field stops
    /// every ray inside the box: for a room whose plain, light walls the fixed white
    /// background explains by leaving them out. `Auto`'s choice indoors
    /// ([`BackgroundModel::random_for`]).
    Random,
}

impl BackgroundModel {
    /// Whether to learn the background on `scene`. `Auto` does not for indoor scenes:
    /// from cameras inside a room every ray ends on a wall, and a learned background only
    /// competes with the field, which then leaves its rays mostly transparent and renders
    /// the held-out views worse (docs/experiments/2026-12-17-learned-background.md). Nor
    /// where most cameras are inside the box (an object capture whose box holds the
    /// background the sparse points show, and the cameras): what they see is in the box,
    /// and a prior that left it to a background the surface does not learn would leave the
    /// surface to paint it as sheets in front of the cameras.
    pub fn learned_for(self, scene: &data::Scene) -> bool {
        match self {
            BackgroundModel::Auto => {
                !scene.images_have_alpha
                    && scene.kind != data::SceneKind::Indoor
                    && !scene.most_cameras_inside(&scene.bounds)
            }
            BackgroundModel::Fixed | BackgroundModel::Random => false,
            BackgroundModel::Learned => true,
        }
    }

    /// Whether the prior's training rays on `scene` see a random colour. `Auto` does on an
    /// indoor scene whose images have no alpha channel: from inside a room every ray ends
    /// on a surface in the box, and against the fixed white a room's plain, light walls are
    /// explained by leaving them open (docs/experiments/2026-12-25-random-background-after-warm-up.md).
    pub fn random_for(self, scene: &data::Scene) -> bool {
        match self {
            BackgroundModel::Random => true,
            BackgroundModel::Auto => scene.kind == data::SceneKind::Indoor && !scene.images_have_alpha,
            BackgroundModel::Fixed | BackgroundModel::Learned => false,
        }
    }
}

/// Adam learning rate of the coefficients (before the stage's decay). They are logits:
/// going from white (clamped to 0.98) to a pale sky moves the constant one by ~2.5, and
/// Adam moves each parameter by at most its rate per step.
pub const LEARNING_RATE: f32 = 0.1;

/// Default degree of a learned environment.
pub const DEFAULT_DEGREE: usize = 3;

/// Real spherical harmonics constants (the usual orthonormal normalisation).
const C0: f32 = 0.282_094_8;
const C1: f32 = 0.488_602_5;
const C2: [f32; 5] = [1.092_548_4, -1.092_548_4, 0.315_391_57, -1.092_548_4, 0.546_274_2];
const C3: [f32; 7] = [-0.590_043_6, 2.890_611_4, -0.457_045_8, 0.373_176_33, -0.457_045_8, 1.445_305_7, -0.590_043_6];

/// Highest supported degree.
pub const MAX_DEGREE: usize = 3;

/// Number of basis functions up to `degree`.
pub fn basis_len(degree: usize) -> usize {
    (degree + 1) * (degree + 1)
}

/// The real spherical-harmonic basis of the unit direction `d` up to `degree` (≤ 3), into
/// `out` (length [`basis_len`]).
pub fn sh_basis(degree: usize, d: [f32; 3], out: &mut [f32]) {
    let [x, y, z] = d;
    out[0] = C0;
    if degree >= 1 {
        out[1] = -C1 * y;
        out[2] = C1 * z;
        out[3] = -C1 * x;
    }
    if degree >= 2 {
        let (xx, yy, zz) = (x * x, y * y, z * z);
        out[4] = C2[0] * x * y;
        out[5] = C2[1] * y * z;
        out[6] = C2[2] * (2.0 * zz - xx - yy);
        out[7] = C2[3] * x * z;
        out[8] = C2[4] * (xx - yy);
        if degree >= 3 {
            out[9] = C3[0] * y * (3.0 * xx - yy);
            out[10] = C3[1] * x * y * z;
            out[11] = C3[2] * y * (4.0 * zz - xx - yy);
            out[12] = C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy);
            out[13] = C3[4] * x * (4.0 * zz - xx - yy);
            out[14] = C3[5] * z * (xx - yy);
            out[15] = C3[6] * x * (xx - 3.0 * yy);
        }
    }
}

fn unit(d: &[f32]) -> [f32; 3] {
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-12);
    [d[0] / n, d[1] / n, d[2] / n]
}

fn sigmoid(v: f32) -> f32 {
    1.0 / (1.0 + (-v).exp())
}

/// A learned environment colour (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct Environment {
    pub degree: usize,
    /// Coefficients, basis-major: `coeffs[3 * k + channel]`.
    pub coeffs: Vec<f32>,
}

impl Environment {
    /// A uniform environment of colour `init` (each channel clamped to [0.02, 0.98] so the
    /// sigmoid is not saturated); `degree` is clamped to [`MAX_DEGREE`].
    pub fn uniform(degree: usize, init: [f32; 3]) -> Self {
        let degree = degree.min(MAX_DEGREE);
        let mut coeffs = vec![0.0; 3 * basis_len(degree)];
        for (k, c) in init.iter().enumerate() {
            let p = c.clamp(0.02, 0.98);
            coeffs[k] = (p / (1.0 - p)).ln();
        }
        Environment { degree, coeffs }
    }

    /// An environment of `degree` with the given coefficients, or `None` when their number
    /// does not match.
    pub fn from_coeffs(degree: usize, coeffs: Vec<f32>) -> Option<Self> {
        (degree <= MAX_DEGREE && coeffs.len() == 3 * basis_len(degree)).then_some(Environment { degree, coeffs })
    }

    /// The number of coefficients of an optional environment (0 without one): the length
    /// of its gradient and of its optimiser group.
    pub fn param_count(env: Option<&Environment>) -> usize {
        env.map_or(0, |e| e.coeffs.len())
    }

    /// The basis at direction `d` (any length but zero), scaled so its constant is 1.
    fn basis(&self, d: &[f32], out: &mut [f32]) {
        sh_basis(self.degree, unit(d), out);
        for v in out.iter_mut() {
            *v /= C0;
        }
    }

    /// Colours (n × 3) for the directions (n × 3, any length but zero).
    pub fn eval(&self, directions: &[f32]) -> Vec<f32> {
        let nb = basis_len(self.degree);
        let mut basis = vec![0.0f32; nb];
        let mut out = Vec::with_capacity(directions.len());
        for d in directions.chunks_exact(3) {
            self.basis(d, &mut basis);
            for ch in 0..3 {
                let v: f32 = (0..nb).map(|k| self.coeffs[3 * k + ch] * basis[k]).sum();
                out.push(sigmoid(v));
            }
        }
        out
    }

    /// Adds ∂L/∂coeffs to `grad` (length `coeffs.len()`), given the colours the forward
    /// returned and ∂L/∂colour (both n × 3).
    pub fn backward(&self, directions: &[f32], colors: &[f32], d_color: &[f32], grad: &mut [f32]) {
        let nb = basis_len(self.degree);
        let mut basis = vec![0.0f32; nb];
        for ((d, c), g) in directions.chunks_exact(3).zip(colors.chunks_exact(3)).zip(d_color.chunks_exact(3)) {
            if g.iter().all(|v| *v == 0.0) {
                continue;
            }
            self.basis(d, &mut basis);
            for ch in 0..3 {
                let dv = g[ch] * c[ch] * (1.0 - c[ch]);
                for k in 0..nb {
                    grad[3 * k + ch] += dv * basis[k];
                }
            }
        }
    }
}

/// The colour of rays with opacity `opacity` (n) composited on `background` (n × 3) instead
/// of the constant `base` they were rendered with: colour += (1 − O)·(b(d) − base).
pub fn composite(color: &mut [f32], opacity: &[f32], background: &[f32], base: [f32; 3]) {
    for (r, o) in opacity.iter().enumerate() {
        for k in 0..3 {
            color[r * 3 + k] += (1.0 - o) * (background[r * 3 + k] - base[k]);
        }
    }
}

/// The backward of [`composite`]: (∂L/∂opacity, ∂L/∂background) from ∂L/∂colour.
pub fn composite_backward(
    d_color: &[f32],
    opacity: &[f32],
    background: &[f32],
    base: [f32; 3],
) -> (Vec<f32>, Vec<f32>) {
    let mut d_op = Vec::with_capacity(opacity.len());
    let mut d_bg = Vec::with_capacity(background.len());
    for (r, o) in opacity.iter().enumerate() {
        let mut s = 0.0;
        for k in 0..3 {
            s -= d_color[r * 3 + k] * (background[r * 3 + k] - base[k]);
            d_bg.push((1.0 - o) * d_color[r * 3 + k]);
        }
        d_op.push(s);
    }
    (d_op, d_bg)
}
