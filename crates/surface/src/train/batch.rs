//! One step's batch: the rays every term renders, in named ranges, and the per-step inputs
//! of the terms that act on them.

use super::{TrainError, Trainer};
use crate::losses::depth_consistency::CrossingPatches;
use crate::losses::mono::MonoTargets;
use render::{RayBatch, Rng};
use std::ops::Range;

/// The rays of a step, one range after the other: the sampled training rays
/// (`0..multiview.start`), the multi-view constraint's source rays, the depth-consistency
/// patches (each whole inside one chunk) and the `+mono` groups (one group per chunk).
pub(crate) struct StepBatch {
    pub rays: RayBatch,
    pub multiview: Range<usize>,
    pub patches: Range<usize>,
    pub mono: Range<usize>,
    /// Projections the multi-view visibility check looked at.
    pub multiview_candidates: usize,
    /// Per depth patch, |cos⟨n, d_i⟩| of its rays when it counts; the `crossing` form's
    /// patches.
    pub patch_cos: Vec<Option<Vec<f32>>>,
    pub crossing_patches: CrossingPatches,
    pub mono_targets: MonoTargets,
    /// `+depth`: the measured depth of each sampled ray's pixel, as a ray parameter.
    pub sensor_targets: Vec<Option<f32>>,
    /// Per ray: the stratified sampling's jitter and the eikonal point's position along
    /// it; per ray three coordinates of a random point of the box (the eikonal term's).
    pub jitter: Vec<f32>,
    pub eikonal_pick: Vec<f32>,
    pub eikonal_box: Vec<f32>,
    /// The sweep points drawn.
    pub sweep_pick: Vec<usize>,
}

impl StepBatch {
    /// The patches' side squared: rays per patch.
    pub fn patch_rays(trainer: &Trainer) -> usize {
        (trainer.config.depth.size * trainer.config.depth.size) as usize
    }
}

impl Trainer<'_> {
    /// Draws the step's batch with `rng`, in the order the terms draw their randomness.
    pub(crate) fn draw_batch(&self, rng: &mut Rng) -> Result<StepBatch, TrainError> {
        let cfg = &self.config;
        let progress = self.progress();
        let mut rays = self.sampler.sample(cfg.batch_rays, rng);
        let sampled = 0..rays.len();
        let mut multiview_candidates = 0;
        if cfg.multiview.enabled && progress >= cfg.multiview.from {
            let (extra, cand) = self.multiview_rays(&rays);
            multiview_candidates = cand;
            rays.append(&extra);
        }
        let multiview = sampled.end..rays.len();
        let (mut patch_cos, mut crossing_patches) = (Vec::new(), CrossingPatches::default());
        if cfg.depth.enabled && progress >= cfg.depth.from {
            let pb = self.sampler.sample_patches(cfg.depth.patches, cfg.depth.size, cfg.depth.stride, rng)?;
            patch_cos = self.depth_patches(&pb);
            crossing_patches = self.crossing_patches(&pb, &patch_cos);
            rays.append(&pb);
        }
        let patches = multiview.end..rays.len();
        if cfg.mono.enabled && progress >= cfg.mono.from {
            rays.append(&self.mono_rays(rng)?);
        }
        let mono = patches.end..rays.len();
        let mono_targets = self.mono_targets(&rays, mono.start);
        let sensor_targets = if cfg.sensor_depth.enabled && progress >= cfg.sensor_depth.from {
            self.sampler.metric_depth_targets(&rays, sampled.end)
        } else {
            Vec::new()
        };
        let n = rays.len();
        let jitter: Vec<f32> = (0..n).map(|_| rng.uniform()).collect();
        let eikonal_pick: Vec<f32> = (0..n).map(|_| rng.uniform()).collect();
        let eikonal_box: Vec<f32> = (0..n * 3).map(|_| rng.uniform()).collect();
        let sp = &cfg.sweep_points;
        let n_sweep = self.sweep_points.len() / 3;
        let sweep_pick: Vec<usize> = if sp.weight > 0.0 && n_sweep > 0 && progress >= sp.from {
            (0..sp.batch).map(|_| (rng.next_u64() % n_sweep as u64) as usize).collect()
        } else {
            Vec::new()
        };
        Ok(StepBatch {
            rays,
            multiview,
            patches,
            mono,
            multiview_candidates,
            patch_cos,
            crossing_patches,
            mono_targets,
            sensor_targets,
            jitter,
            eikonal_pick,
            eikonal_box,
            sweep_pick,
        })
    }

    /// The multi-view constraint's extra rays for this batch (paper §3.2): for the first
    /// `multiview.rays` reference rays, the first SDF crossing p* (coarse samples, then four
    /// regula-falsi steps), its projection into each of the reference frame's K source
    /// views, the visibility check, and for each visible pair a ray from the source camera
    /// through p* with the source pixel's (bilinear) colour as target. Also returns how
    /// many projections were checked.
    fn multiview_rays(&self, rays: &RayBatch) -> (RayBatch, usize) {
        use crate::config::VisibilityMethod;
        use crate::multiview::{bilinear, by_opacity, color_difference, project, Check};
        let mv = &self.config.multiview;
        let n = mv.rays.min(rays.len());
        let mut out = RayBatch::with_capacity(n * mv.k);
        if n == 0 {
            return (out, 0);
        }
        let (o, d) = (&rays.origins[..3 * n], &rays.directions[..3 * n]);
        let hits = self.crossings(o, d);
        let scene = self.scene();
        let norm = &scene.normalization;
        // (reference ray, source frame, pixel position, source centre and p* in the normalised frame, t)
        let mut cand = Vec::new();
        for (r, hit) in hits.iter().enumerate() {
            let Some(t) = *hit else { continue };
            let p = [0, 1, 2].map(|a| o[3 * r + a] + t * d[3 * r + a]);
            let pw = norm.to_world(glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            for &s in &self.sources.of_frame[rays.frames[r] as usize] {
                let fs = &scene.frames[s];
                let Some((px, _)) = project(&fs.intrinsics, &fs.pose, pw) else { continue };
                let on = norm.to_normalized(fs.pose.center()).as_vec3().to_array();
                cand.push((r, s, px, on, p, t));
            }
        }
        let src: Vec<[f32; 3]> = cand.iter().map(|c| bilinear(&scene.images[c.1], c.2)).collect();
        let method = if self.prior.is_none() { VisibilityMethod::Projection } else { mv.visibility };
        let check = Check { delta: mv.delta, samples: crate::multiview::SAMPLES, t0: mv.t0 };
        let pairs = || -> Vec<([f32; 3], [f32; 3])> { cand.iter().map(|c| (c.3, c.4)).collect() };
        let visible: Vec<bool> = match (method, self.prior) {
            (VisibilityMethod::Prior | VisibilityMethod::PriorNormalized, Some(prior)) => check
                .prior_colors(prior, &pairs())
                .into_iter()
                .zip(&src)
                .map(|((c, acc), sc)| {
                    let c = if method == VisibilityMethod::PriorNormalized { by_opacity(c, acc) } else { c };
                    color_difference(c, *sc) < mv.t0
                })
                .collect(),
            (VisibilityMethod::PriorTransmittance, Some(prior)) => {
                check.prior_transmittance(prior, &pairs()).into_iter().map(|t| t >= 0.5).collect()
            }
            _ => cand.iter().zip(&src).map(|(c, sc)| color_difference(rays.color(c.0), *sc) < mv.t0).collect(),
        };
        for ((c, sc), vis) in cand.iter().zip(&src).zip(&visible) {
            if !vis {
                continue;
            }
            let dv = glam::Vec3::from_array(c.4) - glam::Vec3::from_array(c.3);
            let dir = dv.normalize_or_zero();
            if dir == glam::Vec3::ZERO {
                continue;
            }
            let fwd = scene.frames[c.1].pose.forward().as_vec3();
            let pixel = [c.2.x as u32, c.2.y as u32];
            out.push(c.3, dir.to_array(), *sc, dir.dot(fwd), c.1 as u32, pixel);
        }
        (out, cand.len())
    }
}
