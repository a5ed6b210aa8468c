//! Where each ray is sampled: K + 1 stratified points inside the scene box, optionally
//! NeuS's hierarchical up-sampling (or fine points drawn from the prior's rendering
//! weights), and the first SDF crossing of each ray (no gradient) for the terms that act
//! on the surface.

use super::{Trainer, RAY_CHUNK, UPSAMPLE_S};
use crate::field::FieldWs;
use crate::neus;
use rayon::prelude::*;
use render::ray_box;

impl Trainer<'_> {
    /// Section ends of each ray: K + 1 stratified points inside the box, then (when
    /// `fine_samples` > 0) NeuS's hierarchical up-sampling: the current SDF at those points
    /// (forward only) gives section weights with a fixed inverse deviation
    /// [`UPSAMPLE_S`], and `fine_samples` more points are drawn from them by inverse CDF
    /// (stratified with the ray's jitter) and merged in order.
    pub(crate) fn ray_points(&self, origins: &[f32], dirs: &[f32], jitter: &[f32]) -> (Vec<u32>, Vec<f32>) {
        let (ends, ts) = self.coarse_points(origins, dirs, jitter);
        let nf = self.config.fine_samples;
        if nf == 0 {
            return (ends, ts);
        }
        let n = origins.len() / 3;
        let w = self.field.sdf_mlp.effective_weights();
        let od = 1 + self.field.config.geo_features;
        let field = &self.field;
        // With `fine_sampler = "prior"` the fine points follow the prior's rendering weights
        // along the coarse sections instead of the SDF's (fixed-s) ones.
        let prior_alpha: Option<Vec<f32>> = match (self.config.fine_sampler, self.prior) {
            (crate::config::FineSampler::Prior, Some(prior)) => {
                let mut mids = Vec::with_capacity(ts.len() * 3);
                for r in 0..n {
                    for e in ends[r] as usize..(ends[r + 1] as usize).saturating_sub(1) {
                        let t = 0.5 * (ts[e] + ts[e + 1]);
                        for a in 0..3 {
                            mids.push(origins[3 * r + a] + t * dirs[3 * r + a]);
                        }
                    }
                }
                let sigma = prior.density(&mids);
                let ds = prior.field.config.distance_scale;
                let mut alpha = Vec::with_capacity(ts.len());
                let mut k = 0;
                for r in 0..n {
                    // One entry per point (the last of each ray unused) to index like `ts`.
                    for e in ends[r] as usize..ends[r + 1] as usize {
                        if e + 1 < ends[r + 1] as usize {
                            alpha.push(1.0 - (-sigma[k] * ds * (ts[e + 1] - ts[e])).exp());
                            k += 1;
                        } else {
                            alpha.push(0.0);
                        }
                    }
                }
                Some(alpha)
            }
            _ => None,
        };
        let chunks: Vec<(usize, usize)> = (0..n).step_by(RAY_CHUNK).map(|a| (a, (a + RAY_CHUNK).min(n))).collect();
        let parts: Vec<(Vec<u32>, Vec<f32>)> = chunks
            .par_iter()
            .map_init(FieldWs::default, |ws, &(ra, rb)| {
                let (ea, eb) = (ends[ra] as usize, ends[rb] as usize);
                let mut pos = Vec::with_capacity((eb - ea) * 3);
                for r in ra..rb {
                    for e in ends[r] as usize..ends[r + 1] as usize {
                        for a in 0..3 {
                            pos.push(origins[3 * r + a] + ts[e] * dirs[3 * r + a]);
                        }
                    }
                }
                let mut counts = Vec::with_capacity(rb - ra);
                let mut out_t = Vec::with_capacity((eb - ea) + (rb - ra) * nf);
                let sdf: Vec<f32> = if pos.is_empty() || prior_alpha.is_some() {
                    vec![]
                } else {
                    let o = field.sdf_forward(&w, &pos, ws);
                    (0..eb - ea).map(|i| o[i * od]).collect()
                };
                for r in ra..rb {
                    let (a, b) = (ends[r] as usize, ends[r + 1] as usize);
                    if b - a < 2 {
                        counts.push((b - a) as u32);
                        out_t.extend_from_slice(&ts[a..b]);
                        continue;
                    }
                    let mut cdf = Vec::with_capacity(b - a);
                    let mut trans = 1.0f32;
                    let mut acc = 0.0f32;
                    cdf.push(0.0);
                    for k in 0..b - a - 1 {
                        let al = match &prior_alpha {
                            Some(pa) => pa[a + k],
                            None => neus::alpha(sdf[a - ea + k], sdf[a - ea + k + 1], UPSAMPLE_S),
                        };
                        acc += trans * al + 1e-5;
                        trans *= 1.0 - al;
                        cdf.push(acc);
                    }
                    let total = acc.max(1e-12);
                    let mut fine = Vec::with_capacity(nf);
                    let mut j = 0;
                    for k in 0..nf {
                        let u = (k as f32 + jitter[r]) / nf as f32 * total;
                        while j + 1 < cdf.len() - 1 && cdf[j + 1] < u {
                            j += 1;
                        }
                        let span = (cdf[j + 1] - cdf[j]).max(1e-12);
                        let frac = ((u - cdf[j]) / span).clamp(0.0, 1.0);
                        fine.push(ts[a + j] + frac * (ts[a + j + 1] - ts[a + j]));
                    }
                    // Merge two sorted lists.
                    let coarse = &ts[a..b];
                    let (mut i, mut k) = (0, 0);
                    while i < coarse.len() || k < fine.len() {
                        if k == fine.len() || (i < coarse.len() && coarse[i] <= fine[k]) {
                            out_t.push(coarse[i]);
                            i += 1;
                        } else {
                            out_t.push(fine[k]);
                            k += 1;
                        }
                    }
                    counts.push((coarse.len() + fine.len()) as u32);
                }
                (counts, out_t)
            })
            .collect();
        let mut new_ends = vec![0u32];
        let mut new_ts = Vec::with_capacity(ts.len() + n * nf);
        for (counts, t) in parts {
            for c in counts {
                new_ends.push(new_ends.last().copied().unwrap_or(0) + c);
            }
            new_ts.extend(t);
        }
        (new_ends, new_ts)
    }

    /// K + 1 stratified section ends per ray hitting the box (one jitter per ray).
    pub(crate) fn coarse_points(&self, origins: &[f32], dirs: &[f32], jitter: &[f32]) -> (Vec<u32>, Vec<f32>) {
        let k = self.config.sections;
        let mut ends = vec![0u32];
        let mut ts = Vec::new();
        for r in 0..origins.len() / 3 {
            let o = [origins[3 * r], origins[3 * r + 1], origins[3 * r + 2]];
            let d = [dirs[3 * r], dirs[3 * r + 1], dirs[3 * r + 2]];
            if let Some((t0, t1)) = ray_box(o, d, &self.bbox) {
                let t0 = t0.max(0.0);
                if t1 > t0 {
                    let len = (t1 - t0) / (k as f32 + 1.0);
                    for i in 0..=k {
                        ts.push(t0 + (i as f32 + jitter[r]) * len);
                    }
                }
            }
            ends.push(ts.len() as u32);
        }
        (ends, ts)
    }

    /// Distance to the first surface crossing of each ray (no gradient): the SDF at the
    /// coarse section ends, then four regula-falsi steps, each one batched evaluation.
    pub(crate) fn crossings(&self, o: &[f32], d: &[f32]) -> Vec<Option<f32>> {
        let n = o.len() / 3;
        let (ends, ts) = self.coarse_points(o, d, &vec![0.5; n]);
        let mut pos = Vec::with_capacity(ts.len() * 3);
        for r in 0..n {
            for &t in &ts[ends[r] as usize..ends[r + 1] as usize] {
                pos.extend((0..3).map(|a| o[3 * r + a] + t * d[3 * r + a]));
            }
        }
        let mut vals = vec![0.0f32; ts.len()];
        self.field.sdf(&pos, &mut vals);
        let per_ray: Vec<(&[f32], &[f32])> = (0..n)
            .map(|r| {
                let (a, b) = (ends[r] as usize, ends[r + 1] as usize);
                (&ts[a..b], &vals[a..b])
            })
            .collect();
        crate::multiview::first_crossings(
            &per_ray,
            |q| {
                let p: Vec<f32> =
                    q.iter().flat_map(|&(r, t)| (0..3).map(move |a| o[3 * r + a] + t * d[3 * r + a])).collect();
                let mut v = vec![0.0f32; q.len()];
                self.field.sdf(&p, &mut v);
                v
            },
            4,
            1e-4,
        )
    }
}

#[cfg(test)]
mod tests {
    use crate::config::FineSampler;
    use crate::losses::testing::room;
    use crate::{SurfaceConfig, Trainer};

    /// `fine_sampler = "prior"`: the fine points are an inverse-CDF sample of the prior's
    /// rendering weights over the coarse sections, so each section receives its share of
    /// them to within one point.
    #[test]
    fn prior_guided_fine_points_follow_the_prior_weights() {
        let scene = room(6, 32, 24);
        let mut pc = prior::config::PriorConfig::preset(prior::config::Preset::Indoor);
        pc.iterations = 150;
        pc.batch_rays = 512;
        pc.density_components = 4;
        pc.appearance_components = 8;
        pc.max_samples_per_ray = 128;
        pc.depth_weight = 2.0;
        let mut pt = prior::train::Trainer::new(&scene, pc, 3).unwrap();
        while pt.step < 150 {
            pt.train_step().unwrap();
        }
        let prior = pt.prior();
        let mut cfg = SurfaceConfig::preset(crate::Preset::Indoor);
        cfg.sections = 16;
        cfg.fine_samples = 32;
        cfg.fine_sampler = FineSampler::Prior;
        let t = Trainer::new(&scene, cfg, Some(&prior), 1).unwrap();
        let rays = t.sampler.frame_rays(0).unwrap();
        let n = 60;
        let (o, d) = (&rays.origins[..n * 3], &rays.directions[..n * 3]);
        let jitter = vec![0.37f32; n];
        let (ce, ct) = t.coarse_points(o, d, &jitter);
        let (fe, ft) = t.ray_points(o, d, &jitter);
        let ds = prior.field.config.distance_scale;
        let mut peaked = 0;
        for r in 0..n {
            let coarse = &ct[ce[r] as usize..ce[r + 1] as usize];
            let all = &ft[fe[r] as usize..fe[r + 1] as usize];
            assert_eq!(all.len(), coarse.len() + 32);
            assert!(all.windows(2).all(|w| w[0] <= w[1]), "ray {r}: points sorted");
            let mids: Vec<f32> = coarse
                .windows(2)
                .flat_map(|w| {
                    let tm = 0.5 * (w[0] + w[1]);
                    [0, 1, 2].map(|a| o[3 * r + a] + tm * d[3 * r + a])
                })
                .collect();
            let sigma = prior.density(&mids);
            let (mut trans, mut weights) = (1.0f32, Vec::new());
            for (k, w) in coarse.windows(2).enumerate() {
                let a = 1.0 - (-sigma[k] * ds * (w[1] - w[0])).exp();
                weights.push(trans * a + 1e-5);
                trans *= 1.0 - a;
            }
            let total: f32 = weights.iter().sum();
            for (k, w) in coarse.windows(2).enumerate() {
                let inside = all.iter().filter(|&&x| x > w[0] && x < w[1]).count() as f32;
                let expected = 32.0 * weights[k] / total;
                assert!((inside - expected).abs() <= 1.01, "ray {r} section {k}: {inside} points, expected {expected}");
            }
            peaked += (weights.iter().cloned().fold(0.0, f32::max) > 0.3 * total) as usize;
        }
        println!("{peaked} of {n} rays with a section holding > 30 % of the prior's weight");
        assert!(peaked > n / 4, "the test needs a prior with surfaces: {peaked} of {n} rays peaked");
    }
}
