//! The rendering pass over one chunk of a step's rays: densities at every sample,
//! appearance where the rendering weight is significant, volume rendering, the colour loss
//! and the terms on the rendering ([`crate::terms`]), and the backward pass down to
//! per-sample feature gradients.

use super::{Trainer, WEIGHT_THRESHOLD};
use crate::field::{FieldGrads, FieldWorkspace};
use render::environment::{self, Environment};
use render::volume::{render_density, render_density_backward};
use render::{RayBatch, RenderGrads};

/// What one chunk of rays produced.
pub(super) struct ChunkGrads {
    pub(super) sse: f64,
    /// Summed |Σ w t − t_measured| of the chunk's rays with a depth.
    pub(super) depth_l1: f64,
    /// Free-space loss of the chunk (weighted, mean over the batch's rays).
    pub(super) free: f64,
    pub(super) out: Option<render::RenderOutput>,
    pub(super) grads: Option<FieldGrads>,
    pub(super) unit_app: Vec<f32>,
    pub(super) d_app: Vec<f32>,
}

/// The terms a training chunk adds to the colour loss, with their weights already divided
/// by the number of rays they are averaged over.
pub(super) struct ChunkTerms<'s> {
    /// Per-sample gradient of the density features, filled by the chunk.
    pub(super) d_dens: &'s mut [f32],
    pub(super) depth: f32,
    /// Measured depth of rays `ra..rb` as ray parameters (empty: none).
    pub(super) depth_targets: &'s [Option<f32>],
    /// Weight of the free space ahead of the surfaces.
    pub(super) free_space: f32,
    /// Per ray of `ra..rb`, where its carving stops (the plane sweep's depth less the
    /// margin; NaN: not carved; empty: no carving).
    pub(super) free_space_cuts: &'s [f32],
    /// Per sample of the chunk, whether the carving spares it (empty: none is spared).
    pub(super) protected: Vec<bool>,
}

/// What the terms on a chunk's rendering give: the free-space loss and the summed depth
/// L1, with the gradients with respect to the weights and the depths.
struct RayTermGrads {
    free: f64,
    pub(super) depth_l1: f64,
    d_w: Vec<f32>,
    d_depth: Vec<f32>,
}

impl Trainer<'_> {
    /// Forward (and, when `d_dens` is given, backward) of rays `ra..rb`. Densities are
    /// evaluated at every sample, appearance only where the rendering weight exceeds
    /// [`WEIGHT_THRESHOLD`] (TensoRF's `rayMarch_weight_thres`): the colour MLP is most of
    /// the cost and the other samples contribute nothing visible. `loss(color, d_color)`
    /// fills the colour gradient and returns the summed squared error. With `backward` the
    /// gradients of the colour loss and of the [`ChunkTerms`] are computed too.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn chunk(
        &self,
        w: &[f32],
        rays: &RayBatch,
        s: &render::Samples,
        ra: usize,
        rb: usize,
        ws: &mut FieldWorkspace,
        loss: impl Fn(&[f32], &mut [f32]) -> f64,
        backward: Option<ChunkTerms<'_>>,
    ) -> ChunkGrads {
        let opts = self.render_options();
        let ds = self.field.config.distance_scale;
        let (sa, sb) = (s.offsets[ra] as usize, s.offsets[rb] as usize);
        let local: Vec<u32> = s.offsets[ra..=rb].iter().map(|o| o - sa as u32).collect();
        let (t, deltas) = (&s.t[sa..sb], &s.deltas[sa..sb]);
        self.field.forward_density(&s.positions[sa * 3..sb * 3], ws);
        let sigma: Vec<f32> = ws.sigma().iter().map(|v| v * ds).collect();
        let m = sb - sa;
        let mut colors = vec![0.0f32; m * 3];
        let weights = render_density(&local, t, deltas, &sigma, &colors, &opts).weights;
        let selected: Vec<usize> = (0..m).filter(|&j| weights[j] > WEIGHT_THRESHOLD).collect();
        let mut unit_sel = Vec::with_capacity(selected.len() * 3);
        let mut dirs_sel = Vec::with_capacity(selected.len() * 3);
        let mut ray_of = Vec::with_capacity(m);
        for r in ra..rb {
            for _ in s.offsets[r]..s.offsets[r + 1] {
                ray_of.push(r);
            }
        }
        for &j in &selected {
            unit_sel.extend_from_slice(&ws.unit_positions()[j * 3..j * 3 + 3]);
            dirs_sel.extend_from_slice(&rays.directions[ray_of[j] * 3..ray_of[j] * 3 + 3]);
        }
        // The colour pass keeps its own buffers in the workspace, beside the density part.
        self.field.forward_color_unit(w, &unit_sel, &dirs_sel, ws);
        for (k, &j) in selected.iter().enumerate() {
            colors[j * 3..j * 3 + 3].copy_from_slice(&ws.rgb()[k * 3..k * 3 + 3]);
        }
        let mut out = render_density(&local, t, deltas, &sigma, &colors, &opts);
        // The learned background, in training and rendering alike; a random one in training.
        let bg: Vec<f32> = match self.field.environment.is_some() {
            true => self.backgrounds(rays, ra, rb),
            false if self.random_background_now() && backward.is_some() => self.random_backgrounds(ra, rb),
            false => Vec::new(),
        };
        if !bg.is_empty() {
            environment::composite(&mut out.color, &out.opacity, &bg, opts.background);
        }
        let mut dcol = vec![0.0f32; (rb - ra) * 3];
        let sse = loss(&out.color, &mut dcol);
        let Some(terms) = backward else {
            return ChunkGrads {
                sse,
                depth_l1: 0.0,
                free: 0.0,
                out: Some(out),
                grads: None,
                unit_app: vec![],
                d_app: vec![],
            };
        };
        let RayTermGrads { free, depth_l1, d_w, d_depth } = self.ray_terms(&local, t, &out, &terms);
        let (d_op, d_bg) = match bg.is_empty() {
            true => (Vec::new(), Vec::new()),
            false => environment::composite_backward(&dcol, &out.opacity, &bg, opts.background),
        };
        let rg = RenderGrads {
            color: Some(&dcol),
            weights: (terms.free_space > 0.0).then_some(&d_w[..]),
            opacity: (!bg.is_empty()).then_some(&d_op[..]),
            depth: (terms.depth > 0.0).then_some(&d_depth[..]),
        };
        let mut sg = render_density_backward(&local, t, deltas, &sigma, &colors, &opts, &rg);
        let d0 = self.config.near_gradient_distance;
        if d0 > 0.0 {
            // Gradient scaling by the squared distance to the camera: the volume just in
            // front of a camera is crossed by all its rays and would otherwise learn fastest.
            for j in 0..m {
                let f = (t[j] * t[j] / (d0 * d0)).min(1.0);
                sg.opacity[j] *= f;
                for k in 0..3 {
                    sg.color[j * 3 + k] *= f;
                }
            }
        }
        let d_sigma: Vec<f32> = sg.opacity.iter().map(|v| v * ds).collect();
        self.field.backward_density(&d_sigma, ws, terms.d_dens);
        let mut d_rgb_sel = Vec::with_capacity(selected.len() * 3);
        for &j in &selected {
            d_rgb_sel.extend_from_slice(&sg.color[j * 3..j * 3 + 3]);
        }
        let ac = 3 * self.field.config.appearance_components;
        let mut d_app = vec![0.0f32; selected.len() * ac];
        let mut g = FieldGrads {
            density: vec![],
            appearance: vec![],
            basis: vec![0.0; self.field.basis.len()],
            mlp: vec![0.0; self.field.mlp.grad_len()],
            environment: vec![0.0; Environment::param_count(self.field.environment.as_ref())],
        };
        if let Some(e) = &self.field.environment {
            e.backward(&rays.directions[ra * 3..rb * 3], &bg, &d_bg, &mut g.environment);
        }
        self.field.backward_color(w, &d_rgb_sel, ws, &mut g, &mut d_app);
        ChunkGrads { sse, depth_l1, free, out: None, grads: Some(g), unit_app: unit_sel, d_app }
    }

    /// The terms on a chunk's rendering beside the colour loss (`local` the chunk's ray
    /// offsets into its samples at `t`): free space ahead of the surfaces and depth
    /// supervision, with their gradients with respect to the rendering weights and depths.
    fn ray_terms(&self, local: &[u32], t: &[f32], out: &render::RenderOutput, terms: &ChunkTerms) -> RayTermGrads {
        let mut d_w = vec![0.0f32; t.len()];
        let free = match terms.free_space > 0.0 && !terms.free_space_cuts.is_empty() {
            true => crate::terms::free_space_before(
                local,
                t,
                &out.weights,
                terms.free_space_cuts,
                &terms.protected,
                terms.free_space,
                &mut d_w,
            ),
            false => 0.0,
        };
        // Depth supervision: L1 between Σ w t and the measured depth (ray parameter).
        let (depth_l1, d_depth) = crate::terms::depth_l1(&out.depth, terms.depth_targets, 1.0);
        let d_depth: Vec<f32> = d_depth.iter().map(|g| g * terms.depth).collect();
        RayTermGrads { free, depth_l1, d_w, d_depth }
    }
}
