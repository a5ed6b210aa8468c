//! `+mono` (the paper's Table 1 variant, after MonoSDF): monocular depth and normal cues as
//! surface supervision. The cues are any per-frame depth (relative, as monocular networks
//! give it, or metric) and camera-space normals, e.g. MonoSDF's `*_depth.npy` and
//! `*_normal.npy` files.
//!
//! * Depth is only known up to scale and shift, and both differ from image to image, so
//!   rays come in groups from one image and each group gets its own closed-form least
//!   squares fit (w, q) = argmin Σ (w·d_i + q − ẑ_i)² of the cue d onto the rendered
//!   z-depths ẑ; the loss is the mean squared residual. The fit is a minimiser, so (envelope
//!   theorem) the gradient of the loss with respect to ẑ is the partial one at the fitted
//!   (w, q): 2(ẑ_i − w·d_i − q)/n. No gradient flows through w and q, and none is needed.
//! * The rendered normal N = Σ w_i n_i (n_i the unit SDF gradient at each section, by
//!   central differences), normalised and rotated into the camera frame, is compared with
//!   the cue by |n̂ − n|₁ + (1 − n̂·n), MonoSDF's L1 and angular terms.

use super::{RayTerm, RenderedRays};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MonoConfig {
    pub enabled: bool,
    /// Fraction of the run from which it applies.
    pub from: f64,
    /// Weight of the scale-and-shift invariant depth loss (MonoSDF: 0.1); 0 turns it off.
    pub depth_weight: f32,
    /// Weight of the normal loss (MonoSDF: 0.05); 0 turns it off.
    pub normal_weight: f32,
    /// Images per step, and rays drawn from each (the depth fit needs several per image).
    pub groups: usize,
    pub rays_per_group: usize,
}

impl Default for MonoConfig {
    fn default() -> Self {
        MonoConfig { enabled: false, from: 0.0, depth_weight: 0.1, normal_weight: 0.05, groups: 4, rays_per_group: 32 }
    }
}

impl MonoConfig {
    pub fn validate(&self) -> Result<(), String> {
        let ok = (0.0..=1.0).contains(&self.from)
            && self.depth_weight.is_finite()
            && self.depth_weight >= 0.0
            && self.normal_weight.is_finite()
            && self.normal_weight >= 0.0;
        if !ok {
            return Err("mono: from is a fraction of the run (0–1) and the weights must be finite and ≥ 0".into());
        }
        if self.enabled && (self.groups == 0 || self.rays_per_group < 3) {
            return Err("mono: groups must be ≥ 1 and rays_per_group ≥ 3 (the depth fit has two unknowns)".into());
        }
        Ok(())
    }
}

/// The least-squares scale and shift (w, q) with w·cue + q ≈ pred; `None` when fewer than
/// two values are given or the cue does not vary (the fit is then not determined).
pub fn scale_shift(pred: &[f32], cue: &[f32]) -> Option<(f32, f32)> {
    let n = pred.len().min(cue.len());
    if n < 2 {
        return None;
    }
    let (mut sd, mut sp, mut sdd, mut sdp) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for i in 0..n {
        let (d, p) = (cue[i] as f64, pred[i] as f64);
        sd += d;
        sp += p;
        sdd += d * d;
        sdp += d * p;
    }
    let nf = n as f64;
    let det = nf * sdd - sd * sd;
    if det <= 1e-12 * nf * nf * (sdd / nf).max(1e-30) {
        return None;
    }
    let w = (nf * sdp - sd * sp) / det;
    let q = (sp - w * sd) / nf;
    Some((w as f32, q as f32))
}

/// Scale-and-shift invariant depth loss of one group, mean squared residual after the
/// fit, and its gradient with respect to each rendered depth. Zero (and no gradient) when
/// the fit is not determined.
pub fn ssi_depth_loss(pred: &[f32], cue: &[f32]) -> (f32, Vec<f32>) {
    let n = pred.len();
    let Some((w, q)) = scale_shift(pred, cue) else {
        return (0.0, vec![0.0; n]);
    };
    let mut loss = 0.0f64;
    let grad = (0..n)
        .map(|i| {
            let e = pred[i] - (w * cue[i] + q);
            loss += (e * e) as f64;
            2.0 * e / n as f32
        })
        .collect();
    ((loss / n as f64) as f32, grad)
}

/// Normal loss |n̂ − n|₁ + (1 − n̂·n) of a rendered (unnormalised) normal against a unit
/// cue normal, both in the same frame, and its gradient with respect to the rendered one.
/// Zero where the rendered normal vanishes (nothing rendered).
pub fn normal_loss(rendered: [f32; 3], cue: [f32; 3]) -> (f32, [f32; 3]) {
    let len = (rendered[0] * rendered[0] + rendered[1] * rendered[1] + rendered[2] * rendered[2]).sqrt();
    if len < 1e-8 {
        return (0.0, [0.0; 3]);
    }
    let u = rendered.map(|v| v / len);
    let cos = u[0] * cue[0] + u[1] * cue[1] + u[2] * cue[2];
    let loss = (0..3).map(|a| (u[a] - cue[a]).abs()).sum::<f32>() + 1.0 - cos;
    // ∂L/∂û, then through û = N/|N|: ∂L/∂N = (g − (g·û) û)/|N|.
    let g: [f32; 3] = std::array::from_fn(|a| (u[a] - cue[a]).signum() - cue[a]);
    let gu = g[0] * u[0] + g[1] * u[1] + g[2] * u[2];
    (loss, std::array::from_fn(|a| (g[a] - gu * u[a]) / len))
}

/// The normal loss of one ray from its sections' rendering weights w_j and SDF gradients
/// g_j (world frame, 3 per section): N = Σ w_j g_j/|g_j|, rotated into the camera frame by
/// `c2w`ᵀ and compared with the cue ([`normal_loss`]). Returns the loss and its gradients
/// with respect to the weights and the gradients.
pub fn ray_normal_loss(weights: &[f32], grads: &[f32], c2w: glam::Mat3, cue: [f32; 3]) -> (f32, Vec<f32>, Vec<f32>) {
    let unit = |j: usize| {
        let g = glam::Vec3::from_slice(&grads[j * 3..j * 3 + 3]);
        let len = g.length().max(1e-12);
        (g / len, len)
    };
    let nw: glam::Vec3 = (0..weights.len()).map(|j| weights[j] * unit(j).0).sum();
    let (loss, dc) = normal_loss((c2w.transpose() * nw).into(), cue);
    let dn = c2w * glam::Vec3::from(dc);
    let mut d_w = Vec::with_capacity(weights.len());
    let mut d_g = Vec::with_capacity(grads.len());
    for (j, &w) in weights.iter().enumerate() {
        let (u, len) = unit(j);
        d_w.push(u.dot(dn));
        // ∂/∂n_j = w_j ∂L/∂N, then through n = g/|g|: (I − n nᵀ)/|g|.
        d_g.extend_from_slice(&(w * (dn - u.dot(dn) * u) / len).to_array());
    }
    (loss, d_w, d_g)
}

/// The `+mono` cues of a step's groups.
#[derive(Default)]
pub struct MonoTargets {
    pub depth: Vec<Option<f32>>,
    pub normal: Vec<Option<[f32; 3]>>,
    /// Groups with at least three depths (the fit's minimum), rays with a normal.
    pub depth_groups: usize,
    pub normal_rays: usize,
}

/// The scale-and-shift invariant depth loss as a term on rendered rays: the batch's rays
/// from `first` on come in groups (one chunk each) with `cues` (one per ray from `first`);
/// rendered depths are turned into z-depths by `z_scales`; `weight` is the loss weight
/// over the groups with a fit.
pub struct MonoDepth<'a> {
    pub first: usize,
    pub cues: &'a [Option<f32>],
    pub z_scales: &'a [f32],
    pub weight: f32,
}

impl RayTerm for MonoDepth<'_> {
    fn apply(&self, rays: &RenderedRays, d_depth: &mut [f32]) -> f64 {
        let (ra, rb) = (rays.start, rays.start + rays.depth.len());
        if ra < self.first {
            return 0.0;
        }
        let z: Vec<f32> = (ra..rb).map(|k| rays.depth[k - ra] * self.z_scales[k]).collect();
        let with_depth: Vec<usize> = (0..rb - ra).filter(|&i| self.cues[ra + i - self.first].is_some()).collect();
        if with_depth.len() < 3 {
            return 0.0;
        }
        let pred: Vec<f32> = with_depth.iter().map(|&i| z[i]).collect();
        let cue: Vec<f32> = with_depth.iter().filter_map(|&i| self.cues[ra + i - self.first]).collect();
        let (l, g) = ssi_depth_loss(&pred, &cue);
        for (&i, gi) in with_depth.iter().zip(g) {
            d_depth[i] += self.weight * gi * self.z_scales[ra + i];
        }
        l as f64
    }
}

/// The normal loss on one chunk of the `+mono` rays.
pub struct ChunkNormals<'a> {
    /// The batch's first `+mono` ray.
    pub first: usize,
    pub cues: &'a [Option<[f32; 3]>],
    /// Each ray's first section in the step, and the first `+mono` section.
    pub sec_off: &'a [usize],
    pub first_section: usize,
    /// Central-difference SDF gradients at every `+mono` section (3 each).
    pub gradients: &'a [f32],
    /// The camera-to-world rotation of each ray's frame.
    pub rotation: &'a (dyn Fn(usize) -> glam::Mat3 + Sync),
    pub weight: f32,
}

impl ChunkNormals<'_> {
    /// Given the rendering weights (one per section) of the chunk of `+mono` rays `rays`,
    /// returns the loss sum, ∂L/∂weights and, for each section that carried weight, ∂L/∂g
    /// (its index among the `+mono` sections, then the three values).
    pub fn apply(&self, rays: std::ops::Range<usize>, weights: &[f32]) -> (f64, Vec<f32>, Vec<(usize, [f32; 3])>) {
        let (ra, rb) = (rays.start, rays.end);
        let sa = self.sec_off[ra];
        let mut d_w = vec![0.0f32; self.sec_off[rb] - sa];
        let mut d_g = Vec::new();
        let mut sum = 0.0f64;
        for k in ra..rb {
            let Some(cue) = self.cues[k - self.first] else { continue };
            let secs = self.sec_off[k] - sa..self.sec_off[k + 1] - sa;
            let g0 = sa + secs.start - self.first_section;
            let (l, dw, dg) = ray_normal_loss(
                &weights[secs.clone()],
                &self.gradients[g0 * 3..(g0 + secs.len()) * 3],
                (self.rotation)(k),
                cue,
            );
            sum += l as f64;
            for (j, (w, g)) in secs.zip(dw.iter().zip(dg.chunks(3))) {
                d_w[j] = self.weight * w;
                if weights[j] > 0.0 {
                    d_g.push((sa + j - self.first_section, [g[0], g[1], g[2]].map(|v| self.weight * v)));
                }
            }
        }
        (sum, d_w, d_g)
    }
}

impl crate::train::Trainer<'_> {
    /// `+mono`: `groups` images drawn from the frames with cues, `rays_per_group` random
    /// pixels of each, one group after the other.
    pub(crate) fn mono_rays(&self, rng: &mut render::Rng) -> Result<render::RayBatch, crate::TrainError> {
        let mc = &self.config.mono;
        let mut batch = render::RayBatch::with_capacity(mc.groups * mc.rays_per_group);
        for _ in 0..mc.groups {
            let f = self.mono_frames[(rng.next_u64() % self.mono_frames.len() as u64) as usize];
            let k = &self.scene().frames[f].intrinsics;
            let pixels: Vec<[u32; 2]> = (0..mc.rays_per_group)
                .map(|_| {
                    let c = ((rng.uniform() * k.width as f32) as u32).min(k.width - 1);
                    let r = ((rng.uniform() * k.height as f32) as u32).min(k.height - 1);
                    [c, r]
                })
                .collect();
            batch.append(&self.sampler.rays_at(f, &pixels)?);
        }
        Ok(batch)
    }

    /// The cues of rays `n0..` (the `+mono` groups): depth (any kind; only its affine
    /// relation to the rendered depth is used) and camera-space unit normals.
    pub(crate) fn mono_targets(&self, rays: &render::RayBatch, n0: usize) -> MonoTargets {
        let scene = self.scene();
        let gs = self.config.mono.rays_per_group.max(1);
        let mut t = MonoTargets::default();
        for k in n0..rays.len() {
            let f = rays.frames[k] as usize;
            let [col, row] = rays.pixels[k];
            t.depth.push(scene.depths.get(f).and_then(|d| d.as_ref()).and_then(|d| d.get(col, row)).map(|v| v as f32));
            let n = scene.normals.get(f).and_then(|n| n.as_ref()).map(|n| glam::Vec3::from(n.get(col, row)));
            t.normal.push(n.and_then(|n| n.try_normalize()).map(|n| n.into()));
        }
        t.normal_rays = t.normal.iter().filter(|n| n.is_some()).count();
        t.depth_groups = t.depth.chunks(gs).filter(|g| g.iter().filter(|d| d.is_some()).count() >= 3).count();
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_normal_loss_gradients_match_finite_differences() {
        let weights = [0.1f32, 0.5, 0.3];
        let grads = [0.2f32, 0.9, -0.3, -0.1, 1.1, 0.2, 0.4, 0.8, 0.1];
        let c2w = glam::Mat3::from_rotation_y(0.4) * glam::Mat3::from_rotation_x(-0.3);
        let cue = [0.1f32, -0.7, 0.7];
        let (l, dw, dg) = ray_normal_loss(&weights, &grads, c2w, cue);
        assert!(l > 0.1, "{l}");
        let h = 1e-3f32;
        let f = |w: &[f32], g: &[f32]| ray_normal_loss(w, g, c2w, cue).0;
        for j in 0..3 {
            let (mut a, mut b) = (weights, weights);
            a[j] += h;
            b[j] -= h;
            let fd = (f(&a, &grads) - f(&b, &grads)) / (2.0 * h);
            assert!((fd - dw[j]).abs() < 2e-3, "weight {j}: analytic {} fd {fd}", dw[j]);
        }
        for i in 0..9 {
            let (mut a, mut b) = (grads, grads);
            a[i] += h;
            b[i] -= h;
            let fd = (f(&weights, &a) - f(&weights, &b)) / (2.0 * h);
            assert!((fd - dg[i]).abs() < 2e-3, "gradient value {i}: analytic {} fd {fd}", dg[i]);
        }
        // A rendered normal that is the cue seen through the rotation costs nothing.
        let n = c2w * glam::Vec3::from(cue).normalize();
        let (l, _, _) = ray_normal_loss(&[1.0], &(2.0 * n).to_array(), c2w, glam::Vec3::from(cue).normalize().into());
        assert!(l.abs() < 1e-5, "{l}");
    }

    #[test]
    fn the_fit_recovers_an_affine_map() {
        let cue = [0.1f32, 0.5, 0.9, 0.3, 0.7];
        let pred: Vec<f32> = cue.iter().map(|d| 2.5 * d - 0.4).collect();
        let (w, q) = scale_shift(&pred, &cue).unwrap();
        assert!((w - 2.5).abs() < 1e-5 && (q + 0.4).abs() < 1e-5, "{w} {q}");
        let (l, g) = ssi_depth_loss(&pred, &cue);
        assert!(l < 1e-10 && g.iter().all(|v| v.abs() < 1e-5), "{l} {g:?}");
        assert!(scale_shift(&[1.0, 2.0], &[0.5, 0.5]).is_none(), "a constant cue determines no scale");
        assert!(scale_shift(&[1.0], &[0.5]).is_none());
    }

    #[test]
    fn depth_loss_gradient_matches_finite_differences() {
        let cue = [0.2f32, 0.4, 0.9, 0.6, 0.1, 0.75];
        let pred = [1.1f32, 1.3, 2.4, 1.5, 0.9, 1.6];
        let (l, g) = ssi_depth_loss(&pred, &cue);
        assert!(l > 1e-4, "a non-affine prediction has a positive loss: {l}");
        let h = 1e-3f32;
        for i in 0..pred.len() {
            let mut p = pred;
            p[i] += h;
            let lp = ssi_depth_loss(&p, &cue).0;
            p[i] -= 2.0 * h;
            let lm = ssi_depth_loss(&p, &cue).0;
            let fd = (lp - lm) / (2.0 * h);
            assert!((fd - g[i]).abs() < 1e-3 * (1.0 + g[i].abs()), "ray {i}: analytic {} fd {fd}", g[i]);
        }
    }

    #[test]
    fn normal_loss_is_zero_when_aligned_and_its_gradient_matches_finite_differences() {
        let cue = [0.0f32, 0.6, -0.8];
        let (l, _) = normal_loss([0.0, 1.2, -1.6], cue);
        assert!(l.abs() < 1e-6, "aligned normals of any length: {l}");
        assert!(normal_loss([0.0, -0.6, 0.8], cue).0 > 2.0, "opposite normals");
        let n = [0.3f32, 0.5, -0.4];
        let (_, g) = normal_loss(n, cue);
        let h = 1e-3f32;
        for a in 0..3 {
            let mut p = n;
            p[a] += h;
            let lp = normal_loss(p, cue).0;
            p[a] -= 2.0 * h;
            let lm = normal_loss(p, cue).0;
            let fd = (lp - lm) / (2.0 * h);
            assert!((fd - g[a]).abs() < 2e-3, "axis {a}: analytic {} fd {fd}", g[a]);
        }
    }
}
