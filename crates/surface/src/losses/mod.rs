//! The surface stage's loss terms (paper Eq. 11 and the additions documented in each file),
//! one file per term.
//!
//! Two kinds of term:
//! * **terms on rendered rays** act inside the per-chunk rendering pass: they read what a
//!   chunk of rays rendered (colour, depth, weights) and add to its gradients. The colour
//!   L1 ([`color`]), the prior's density and colour at every section (L_σ and L_c,
//!   [`prior_density`], [`prior_color`]), sensor depth ([`sensor_depth`]), the rendered
//!   forms of depth consistency ([`depth_consistency`]) and `+mono` ([`mono`]). Those that
//!   only ask for a rendered depth implement [`RayTerm`].
//! * **terms on SDF values at points** of their own (not the rays' samples): the eikonal
//!   and curvature terms ([`eikonal`]), Manhattan alignment on plain surfaces
//!   ([`manhattan`]), free space at the cameras ([`camera_free_space`]),
//!   the plane sweep's points ([`sweep_points`]) and depth consistency on the SDF's crossings
//!   ([`depth_consistency::CrossingDepth`]). They implement [`PointTerm`]: each evaluates
//!   the SDF through [`SdfAt`] and returns its loss with a [`PointGrads`], which
//!   [`PointSum`] gathers for one scatter into the hash grid.

pub mod camera_free_space;
pub mod color;
pub mod depth_consistency;
pub mod eikonal;
pub mod manhattan;
pub mod mono;
pub mod prior_color;
pub mod prior_density;
pub mod sensor_depth;
pub mod sweep_points;

#[cfg(test)]
pub(crate) mod testing;

use crate::field::{FieldWs, SdfField};
use rayon::prelude::*;

/// Points (× 6 central-difference probes) per parallel task.
const PROBE_CHUNK: usize = 128;

/// Step of the central differences along a ray at a crossing (normalised units).
pub const CROSSING_EPS: f32 = 1e-3;
/// Crossings whose ray meets the surface more obliquely than f′ = ∇f·d > −this are left
/// out (the crossing's position t* is ill-conditioned there).
pub const MIN_SLOPE: f32 = 0.1;

/// The SDF as the point terms see it: the field with the SDF MLP's effective weights `w`
/// (the parameters a term's MLP gradient is taken in) and the central-difference step `h`.
pub struct SdfAt<'a> {
    pub field: &'a SdfField,
    pub w: &'a [f32],
    pub h: f32,
}

/// What a term on SDF values returns: its unweighted loss, the positions it evaluated the
/// SDF at, their feature gradients and the SDF MLP's gradient (both of the weighted loss),
/// and how many points counted.
pub struct PointGrads {
    pub loss: f32,
    pub positions: Vec<f32>,
    pub d_feat: Vec<f32>,
    pub g_mlp: Vec<f32>,
    pub count: usize,
}

impl PointGrads {
    /// A term with nothing to act on.
    pub fn none(sdf: &SdfAt) -> Self {
        PointGrads {
            loss: 0.0,
            positions: Vec::new(),
            d_feat: Vec::new(),
            g_mlp: vec![0.0; sdf.field.sdf_mlp.grad_len()],
            count: 0,
        }
    }
}

/// A loss on the SDF's values (or their central differences) at points of its own.
pub trait PointTerm {
    fn evaluate(&self, sdf: &SdfAt) -> PointGrads;
}

/// The point terms' gradients gathered in the order they were added.
pub struct PointSum {
    pub positions: Vec<f32>,
    pub d_feat: Vec<f32>,
    pub g_mlp: Vec<f32>,
}

impl PointSum {
    pub fn new(sdf: &SdfAt) -> Self {
        PointSum { positions: Vec::new(), d_feat: Vec::new(), g_mlp: vec![0.0; sdf.field.sdf_mlp.grad_len()] }
    }

    /// Adds a term's gradients; returns its loss and count.
    pub fn add(&mut self, g: PointGrads) -> (f32, usize) {
        self.positions.extend(g.positions);
        self.d_feat.extend(g.d_feat);
        engine::parallel::add_assign(&mut self.g_mlp, &g.g_mlp);
        (g.loss, g.count)
    }

    /// Evaluates `term` and adds its gradients; returns its loss and count.
    pub fn evaluate(&mut self, sdf: &SdfAt, term: &impl PointTerm) -> (f32, usize) {
        self.add(term.evaluate(sdf))
    }
}

impl SdfAt<'_> {
    /// The SDF at `pts` (n × 3).
    pub fn values(&self, pts: &[f32]) -> Vec<f32> {
        let mut f = vec![0.0f32; pts.len() / 3];
        self.field.sdf_with_weights(self.w, pts, &mut f);
        f
    }

    /// Backward of a loss on the SDF values at `pts`, `d_f(i)` giving ∂L/∂f of point i:
    /// the points' feature gradients and the SDF MLP's gradient.
    pub fn value_backward(&self, pts: &[f32], d_f: impl Fn(usize) -> f32 + Sync) -> (Vec<f32>, Vec<f32>) {
        let (field, w) = (self.field, self.w);
        let (od, fd_dim) = (1 + field.config.geo_features, field.encoder.output_dim());
        let parts: Vec<(Vec<f32>, Vec<f32>)> = pts
            .par_chunks(PROBE_CHUNK * 3)
            .enumerate()
            .map_init(FieldWs::default, |ws, (c, p)| {
                let m = p.len() / 3;
                field.sdf_forward(w, p, ws);
                let mut d_out = vec![0.0f32; m * od];
                for i in 0..m {
                    d_out[i * od] = d_f(c * PROBE_CHUNK + i);
                }
                let mut gm = vec![0.0f32; field.sdf_mlp.grad_len()];
                let mut d_feat = vec![0.0f32; m * fd_dim];
                field.sdf_backward(w, &d_out, ws, &mut gm, &mut d_feat);
                (d_feat, gm)
            })
            .collect();
        let mut g = vec![0.0f32; field.sdf_mlp.grad_len()];
        let mut d_feat = Vec::with_capacity(pts.len() / 3 * fd_dim);
        for (d, gm) in parts {
            d_feat.extend(d);
            engine::parallel::add_assign(&mut g, &gm);
        }
        (d_feat, g)
    }

    /// Central-difference SDF gradients at the points whose six probes are `probes`
    /// ([`crate::field::central_difference_probes`] with step `h`).
    pub fn fd_gradients(&self, probes: &[f32]) -> Vec<f32> {
        let (field, w, h) = (self.field, self.w, self.h);
        let od = 1 + field.config.geo_features;
        probes
            .par_chunks(PROBE_CHUNK * 18)
            .map_init(FieldWs::default, |ws, pr| {
                let out = field.sdf_forward(w, pr, ws);
                (0..pr.len() / 18)
                    .flat_map(|i| {
                        [0, 1, 2].map(|a| (out[(i * 6 + 2 * a) * od] - out[(i * 6 + 2 * a + 1) * od]) / (2.0 * h))
                    })
                    .collect::<Vec<f32>>()
            })
            .flatten()
            .collect()
    }

    /// One pass over the points whose six probes are `probes`: their central-difference
    /// gradients g and probe sums S = Σ± f(x ± h eₐ), and the backward of a loss on them,
    /// `d_g(i, g, S)` giving (∂L/∂g, ∂L/∂S) of point i. Returns the gradients (3 per
    /// point), the sums, the probes' feature gradients (in probe order) and the SDF MLP's
    /// gradient.
    pub fn probe_pass(
        &self,
        probes: &[f32],
        d_g: impl Fn(usize, [f32; 3], f32) -> ([f32; 3], f32) + Sync,
    ) -> ProbePass {
        let (field, w, h) = (self.field, self.w, self.h);
        let fd_dim = field.encoder.output_dim();
        let od = 1 + field.config.geo_features;
        let parts: Vec<ProbePass> = probes
            .par_chunks(PROBE_CHUNK * 18)
            .enumerate()
            .map_init(FieldWs::default, |ws, (c, pr)| {
                let m = pr.len() / 18;
                let out = field.sdf_forward(w, pr, ws).to_vec();
                let mut part = ProbePass {
                    gradients: Vec::with_capacity(m * 3),
                    sums: Vec::with_capacity(m),
                    d_feat: vec![0.0f32; m * 6 * fd_dim],
                    g_mlp: vec![0.0f32; field.sdf_mlp.grad_len()],
                };
                let mut d_out = vec![0.0f32; m * 6 * od];
                for i in 0..m {
                    let g = [0, 1, 2].map(|a| (out[(i * 6 + 2 * a) * od] - out[(i * 6 + 2 * a + 1) * od]) / (2.0 * h));
                    let sum: f32 = (0..6).map(|k| out[(i * 6 + k) * od]).sum();
                    part.gradients.extend_from_slice(&g);
                    part.sums.push(sum);
                    let (dg, ds) = d_g(c * PROBE_CHUNK + i, g, sum);
                    for a in 0..3 {
                        d_out[(i * 6 + 2 * a) * od] = dg[a] / (2.0 * h) + ds;
                        d_out[(i * 6 + 2 * a + 1) * od] = -dg[a] / (2.0 * h) + ds;
                    }
                }
                field.sdf_backward(w, &d_out, ws, &mut part.g_mlp, &mut part.d_feat);
                part
            })
            .collect();
        let mut all = ProbePass {
            gradients: Vec::with_capacity(probes.len() / 6),
            sums: Vec::with_capacity(probes.len() / 18),
            d_feat: Vec::with_capacity(probes.len() / 3 * fd_dim),
            g_mlp: vec![0.0f32; field.sdf_mlp.grad_len()],
        };
        for p in parts {
            all.gradients.extend(p.gradients);
            all.sums.extend(p.sums);
            all.d_feat.extend(p.d_feat);
            engine::parallel::add_assign(&mut all.g_mlp, &p.g_mlp);
        }
        all
    }

    /// Crossings `t` of the rays `origins + t·dirs` (n × 3 each), refined in place by two
    /// Newton steps on the SDF, and f′ = ∇f·d at each (central differences of step
    /// [`CROSSING_EPS`]). A ray meeting the surface more obliquely than f′ <
    /// −[`MIN_SLOPE`] is left where it was.
    pub fn refine_crossings(&self, origins: &[f32], dirs: &[f32], t: &mut [f32]) -> Vec<f32> {
        const EPS: f32 = CROSSING_EPS;
        let n = t.len();
        let mut slope = vec![0.0f32; n];
        for _ in 0..2 {
            let probes: Vec<f32> = (0..n)
                .flat_map(|i| {
                    let ti = t[i];
                    [ti - EPS, ti, ti + EPS]
                        .into_iter()
                        .flat_map(move |tt| (0..3).map(move |a| origins[3 * i + a] + tt * dirs[3 * i + a]))
                })
                .collect();
            let f = self.values(&probes);
            for i in 0..n {
                slope[i] = (f[3 * i + 2] - f[3 * i]) / (2.0 * EPS);
                if slope[i] < -MIN_SLOPE {
                    t[i] -= f[3 * i + 1] / slope[i];
                }
            }
        }
        slope
    }
}

/// The result of [`SdfAt::probe_pass`].
pub struct ProbePass {
    /// Central-difference gradients, 3 per point.
    pub gradients: Vec<f32>,
    /// Σ± f(x ± h eₐ) per point.
    pub sums: Vec<f32>,
    /// The probes' feature gradients, in probe order.
    pub d_feat: Vec<f32>,
    pub g_mlp: Vec<f32>,
}

/// What a chunk of rays rendered, for the terms on rendered rays: the chunk's rays
/// `start..start + depth.len()` of the step's batch and their rendered depths Σ w t
/// (normalised units along the ray).
pub struct RenderedRays<'a> {
    pub start: usize,
    pub depth: &'a [f32],
}

/// A loss on the rendered depths of a chunk of rays: adds ∂L/∂depth (of the weighted
/// loss) to `d_depth` and returns the chunk's unweighted loss sum.
pub trait RayTerm: Sync {
    fn apply(&self, rays: &RenderedRays, d_depth: &mut [f32]) -> f64;
}
