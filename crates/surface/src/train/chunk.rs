//! The rendering pass over one chunk of a step's rays: the SDF and its features at the
//! samples, NeuS section opacities, colour at each section's first point, volume
//! rendering, the terms on rendered rays, and the backward pass down to per-sample
//! hash-feature gradients and the MLPs' gradients.

use crate::field::{FieldWs, SdfField};
use crate::losses::mono::ChunkNormals;
use crate::losses::prior_density::PriorTargets;
use crate::losses::{color, prior_color, prior_density, RayTerm, RenderedRays};
use crate::neus;
use render::environment::{self, Environment};
use render::volume::{render_alpha, render_alpha_backward};
use render::{RayBatch, RenderGrads, RenderOptions};

/// Where a step's samples are: per ray `ends[r]..ends[r + 1]` of the points `pos` (n × 3)
/// at parameters `ts`; the ray of each point; each section's first point and each ray's
/// first section.
pub(crate) struct Samples {
    pub ends: Vec<u32>,
    pub ts: Vec<f32>,
    pub pos: Vec<f32>,
    pub ray_of_point: Vec<usize>,
    pub sec_first: Vec<usize>,
    pub sec_off: Vec<usize>,
}

impl Samples {
    pub fn new(rays: &RayBatch, ends: Vec<u32>, ts: Vec<f32>) -> Self {
        let n = rays.len();
        let ray_of_point: Vec<usize> =
            (0..n).flat_map(|r| std::iter::repeat_n(r, (ends[r + 1] - ends[r]) as usize)).collect();
        let (ro, rd) = (&rays.origins, &rays.directions);
        let pos: Vec<f32> = ts
            .iter()
            .zip(&ray_of_point)
            .flat_map(|(&t, &r)| (0..3).map(move |a| ro[3 * r + a] + t * rd[3 * r + a]))
            .collect();
        let sections = |r: usize| ((ends[r + 1] - ends[r]) as usize).saturating_sub(1);
        let mut sec_first = Vec::with_capacity((0..n).map(sections).sum());
        for r in 0..n {
            for e in ends[r] as usize..(ends[r + 1] as usize).saturating_sub(1) {
                sec_first.push(e);
            }
        }
        let mut sec_off = vec![0usize];
        for r in 0..n {
            sec_off.push(sec_off[r] + sections(r));
        }
        Samples { ends, ts, pos, ray_of_point, sec_first, sec_off }
    }
}

/// What every chunk of a step shares.
pub(crate) struct ChunkInputs<'a> {
    pub field: &'a SdfField,
    pub rays: &'a RayBatch,
    pub samples: &'a Samples,
    pub w_sdf: &'a [f32],
    pub w_col: &'a [f32],
    pub s: f32,
    pub opts: RenderOptions,
    /// The curvature term's weight (its points are drawn from the rendering weights) and
    /// each ray's draw.
    pub lam_curvature: f32,
    pub pick: &'a [f32],
    /// Per ray of the batch, whether its pixel is plain, when the Manhattan term is on
    /// (empty when it is off): its points are drawn as the curvature term's, on those rays.
    pub plain: &'a [bool],
    /// The prior's targets with λ1, λ2 and their divisors.
    pub prior: &'a PriorTargets,
    pub lam_sigma: f32,
    pub lam_color: f32,
    pub n_sup: f32,
    pub n_occ: f32,
    /// The terms on rendered depths: sensor depth and the `+mono` depth, in that order,
    /// each where it is on.
    pub depth_terms: [Option<&'a dyn RayTerm>; 2],
    /// `+mono` normals, from the batch's first `+mono` ray on.
    pub normals: Option<ChunkNormals<'a>>,
}

/// Per-chunk results.
#[derive(Default)]
pub(crate) struct Chunk {
    pub color: color::ColorSums,
    pub sigma: f64,
    pub prior_color: f64,
    /// Loss sums of the depth terms, in [`ChunkInputs::depth_terms`]'s order.
    pub depth_terms: [f64; 2],
    pub mono_normal: f64,
    /// ∂L/∂g of the central-difference SDF gradient at each `+mono` section in the chunk.
    pub mono_d_g: Vec<(usize, [f32; 3])>,
    /// One point per opaque ray drawn from its rendering weights (the curvature term's
    /// points, when it is on).
    pub surface_points: Vec<f32>,
    /// The same on the plain rays (the Manhattan term's points, when it is on).
    pub plain_points: Vec<f32>,
    pub d_feat: Vec<f32>,
    pub g_sdf: Vec<f32>,
    pub g_col: Vec<f32>,
    pub d_log_s: f64,
    /// Gradient of the learned background's coefficients.
    pub g_env: Vec<f32>,
}

impl ChunkInputs<'_> {
    /// Forward and backward over rays `ra..rb`.
    pub fn run(&self, ws: &mut FieldWs, ra: usize, rb: usize) -> Chunk {
        let (field, rays, sm) = (self.field, self.rays, self.samples);
        let (ends, ts, pos) = (&sm.ends, &sm.ts, &sm.pos);
        let (ea, eb) = (ends[ra] as usize, ends[rb] as usize);
        let (sa, sb) = (sm.sec_off[ra], sm.sec_off[rb]);
        let g_dim = field.config.geo_features;
        let mut ch = Chunk {
            g_sdf: vec![0.0; field.sdf_mlp.grad_len()],
            g_col: vec![0.0; field.color_mlp.grad_len()],
            g_env: vec![0.0; Environment::param_count(field.environment.as_ref())],
            d_feat: vec![0.0; (eb - ea) * field.encoder.output_dim()],
            ..Default::default()
        };
        let inv = 1.0 / (3 * rays.len()) as f32;
        let ray_dirs = &rays.directions[ra * 3..rb * 3];
        if eb == ea {
            // Rays that miss the box see only the background.
            if let Some(e) = &field.environment {
                let bg = e.eval(ray_dirs);
                let d = color::l1(&bg, &rays.colors[ra * 3..rb * 3], inv, &mut ch.color);
                e.backward(ray_dirs, &bg, &d, &mut ch.g_env);
            }
            return ch;
        }
        let out = field.sdf_forward(self.w_sdf, &pos[ea * 3..eb * 3], ws).to_vec();
        let od = 1 + g_dim;
        let sdf: Vec<f32> = (0..eb - ea).map(|i| out[i * od]).collect();
        let local_ends: Vec<u32> = ends[ra..=rb].iter().map(|e| e - ea as u32).collect();
        let alpha = neus::alphas(&local_ends, &sdf, self.s);
        // Colour inputs: each section's first point.
        let firsts: Vec<usize> = sm.sec_first[sa..sb].iter().map(|e| e - ea).collect();
        let geo: Vec<f32> = firsts.iter().flat_map(|&i| out[i * od + 1..(i + 1) * od].iter().copied()).collect();
        let dirs: Vec<f32> = firsts
            .iter()
            .flat_map(|&i| {
                let r = sm.ray_of_point[ea + i];
                rays.directions[r * 3..r * 3 + 3].iter().copied()
            })
            .collect();
        let p_col: Vec<f32> =
            firsts.iter().flat_map(|&i| pos[(ea + i) * 3..(ea + i) * 3 + 3].iter().copied()).collect();
        let rgb = field.color_forward(self.w_col, &geo, &dirs, &p_col, ws).to_vec();
        let t_mid: Vec<f32> = firsts.iter().map(|&i| 0.5 * (ts[ea + i] + ts[ea + i + 1])).collect();
        let sec_local: Vec<u32> = sm.sec_off[ra..=rb].iter().map(|o| (o - sa) as u32).collect();
        let opts = &self.opts;
        let mut r_out = render_alpha(&sec_local, &t_mid, &alpha, &rgb, opts);
        let bg = field.environment.as_ref().map(|e| e.eval(ray_dirs));
        if let Some(bg) = &bg {
            environment::composite(&mut r_out.color, &r_out.opacity, bg, opts.background);
        }
        if self.lam_curvature > 0.0 {
            let all = |_: usize| true;
            self.surface_points(ra, rb, &sec_local, &t_mid, &r_out.weights, all, &mut ch.surface_points);
        }
        if !self.plain.is_empty() {
            let plain = |k: usize| self.plain[k];
            self.surface_points(ra, rb, &sec_local, &t_mid, &r_out.weights, plain, &mut ch.plain_points);
        }
        let dcol = color::l1(&r_out.color, &rays.colors[ra * 3..rb * 3], inv, &mut ch.color);
        let mut ddepth = vec![0.0f32; rb - ra];
        let rendered = RenderedRays { start: ra, depth: &r_out.depth };
        for (term, sum) in self.depth_terms.iter().zip(&mut ch.depth_terms) {
            if let Some(term) = term {
                *sum += term.apply(&rendered, &mut ddepth);
            }
        }
        let mut d_w = Vec::new();
        if let Some(normals) = self.normals.as_ref().filter(|n| ra >= n.first) {
            let (sum, dw, dg) = normals.apply(ra..rb, &r_out.weights);
            ch.mono_normal += sum;
            d_w = dw;
            ch.mono_d_g = dg;
        }
        let d_op = match (&field.environment, &bg) {
            (Some(e), Some(bg)) => {
                let (d_op, d_bg) = environment::composite_backward(&dcol, &r_out.opacity, bg, opts.background);
                e.backward(ray_dirs, bg, &d_bg, &mut ch.g_env);
                Some(d_op)
            }
            _ => None,
        };
        let rg = RenderGrads {
            color: Some(&dcol),
            depth: Some(&ddepth),
            weights: (!d_w.is_empty()).then_some(&d_w[..]),
            opacity: d_op.as_deref(),
        };
        let sg = render_alpha_backward(&sec_local, &t_mid, &alpha, &rgb, opts, &rg);
        let (mut d_alpha, mut d_rgb) = (sg.opacity, sg.color);
        ch.sigma = prior_density::apply(self.prior, sa, &alpha, &mut d_alpha, self.lam_sigma, self.n_sup);
        ch.prior_color = prior_color::apply(self.prior, sa, &rgb, &mut d_rgb, self.lam_color, self.n_occ);
        let mut d_sdf = vec![0.0f32; eb - ea];
        let ds = neus::alphas_backward(&local_ends, &sdf, self.s, &d_alpha, &mut d_sdf);
        ch.d_log_s = (ds * self.s) as f64;
        let mut d_geo = vec![0.0f32; (sb - sa) * g_dim];
        field.color_backward(self.w_col, &d_rgb, ws, &mut ch.g_col, &mut d_geo);
        let mut d_out = vec![0.0f32; (eb - ea) * od];
        for i in 0..eb - ea {
            d_out[i * od] = d_sdf[i];
        }
        for (j, &i) in firsts.iter().enumerate() {
            for g in 0..g_dim {
                d_out[i * od + 1 + g] += d_geo[j * g_dim + g];
            }
        }
        // The colour pass used its own workspace, so the SDF pass's is still intact.
        field.sdf_backward(self.w_sdf, &d_out, ws, &mut ch.g_sdf, &mut ch.d_feat);
        ch
    }

    /// Points on the surface: per ray `k` that `keep`s and renders opaque (opacity ≥ ½),
    /// one section midpoint drawn from its rendering weights with the ray's `pick`.
    #[allow(clippy::too_many_arguments)]
    fn surface_points(
        &self,
        ra: usize,
        rb: usize,
        sec_local: &[u32],
        t_mid: &[f32],
        weights: &[f32],
        keep: impl Fn(usize) -> bool,
        out: &mut Vec<f32>,
    ) {
        let (ro, rd) = (&self.rays.origins, &self.rays.directions);
        for k in (ra..rb).filter(|&k| keep(k)) {
            let wk = &weights[sec_local[k - ra] as usize..sec_local[k - ra + 1] as usize];
            let op: f32 = wk.iter().sum();
            if op < 0.5 {
                continue;
            }
            let (mut u, mut j) = (self.pick[k] * op, 0);
            while j + 1 < wk.len() && u > wk[j] {
                u -= wk[j];
                j += 1;
            }
            let tm = t_mid[sec_local[k - ra] as usize + j];
            out.extend((0..3).map(|a| ro[3 * k + a] + tm * rd[3 * k + a]));
        }
    }
}
