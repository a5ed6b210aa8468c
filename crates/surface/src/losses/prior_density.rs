//! L_σ (paper Eq. 4): L1 between the SDF's NeuS section opacities and the frozen prior's
//! alphas over the same sections, only where the prior is convincing (the authors' public
//! code): weight 1 where the prior's alpha at its own march step is above
//! `sigma_occupied_alpha` (confidently occupied), 0.5 where it is below `sigma_empty_alpha`
//! (confidently empty), seen (the prior's transmittance from the camera to the section is
//! at least [`SEEN_TRANSMITTANCE`]) and the plane sweep has not found a surface there, 0
//! in between; normalised by the number of supervised sections. Thresholds are taken at
//! the prior's own step so they do not depend on the sampling.
//!
//! Space behind a surface is never seen: the prior's photometric training leaves it to its
//! L1 regulariser, which empties it, and the occupancy mask then culls it. Supervised as
//! empty, it asked the SDF to leave the solid just behind every floor and wall (a NeuS
//! section inside a solid is opaque), which made them thin shells with a second,
//! unobserved surface below or behind them.
//!
//! The prior's density is queried once per step for every section, and its colour where it
//! is occupied for L_c ([`super::prior_color`]): [`targets`] gives both.

use prior::Prior;

/// A section counts as seen by the prior, and its emptiness as known, while the prior's
/// transmittance from the ray's origin to the section is at least this.
pub const SEEN_TRANSMITTANCE: f32 = 0.5;

/// The prior's targets of a step, one entry per section.
pub struct PriorTargets {
    /// The prior's alpha over the section's length.
    pub alpha: Vec<f32>,
    /// L_σ's weight (0, 0.5 or 1).
    pub weight: Vec<f32>,
    /// The prior's colour where it is confidently occupied (L_c's targets).
    pub color: Vec<Option<[f32; 3]>>,
}

impl PriorTargets {
    /// How many sections L_σ supervises, and how many L_c (at least 1 each, as divisors).
    pub fn counts(&self) -> (f32, f32) {
        let sup = self.weight.iter().filter(|w| **w > 0.0).count().max(1) as f32;
        let occ = self.color.iter().filter(|c| c.is_some()).count().max(1) as f32;
        (sup, occ)
    }
}

/// Where the step's sections are: the points `pos` (n × 3) at ray parameters `ts`, the
/// index of each section's first point, the ray of each point and the rays' directions.
pub struct Sections<'a> {
    pub pos: &'a [f32],
    pub ts: &'a [f32],
    pub first: &'a [usize],
    pub ray_of_point: &'a [usize],
    pub dirs: &'a [f32],
}

/// L_σ's thresholds and where the sweep lets go of the prior's empty space.
pub struct Thresholds<'a> {
    pub occupied: f32,
    pub empty: f32,
    pub released: &'a crate::sweep::Cells,
}

/// The prior's targets at every section; none without a prior or with both weights 0.
pub fn targets(prior: Option<&Prior>, s: &Sections, th: &Thresholds, lam_s: f32, lam_c: f32) -> PriorTargets {
    let n = s.first.len();
    let Some(prior) = prior.filter(|_| lam_s > 0.0 || lam_c > 0.0) else {
        return PriorTargets { alpha: vec![0.0; n], weight: vec![0.0; n], color: vec![None; n] };
    };
    let (pos, ts) = (s.pos, s.ts);
    let mids: Vec<f32> =
        s.first.iter().flat_map(|&e| (0..3).map(move |a| 0.5 * (pos[e * 3 + a] + pos[(e + 1) * 3 + a]))).collect();
    let sigma = prior.density(&mids);
    let ds = prior.field.config.distance_scale;
    let alpha: Vec<f32> =
        s.first.iter().enumerate().map(|(j, &e)| 1.0 - (-sigma[j] * ds * (ts[e + 1] - ts[e])).exp()).collect();
    let a_ref: Vec<f32> = sigma.iter().map(|sg| 1.0 - (-sg * ds * prior.step).exp()).collect();
    let rays: Vec<usize> = s.first.iter().map(|&e| s.ray_of_point[e]).collect();
    let released = |j: usize| th.released.contains(&mids[j * 3..j * 3 + 3]);
    let mut w = section_weights(&rays, &alpha, &a_ref, released, th);
    let occupied: Vec<usize> = (0..n).filter(|&j| a_ref[j] > th.occupied).collect();
    let color = super::prior_color::targets(prior, s, &mids, &occupied, lam_c);
    if lam_s <= 0.0 {
        w.iter_mut().for_each(|v| *v = 0.0);
    }
    PriorTargets { alpha, weight: w, color }
}

/// L_σ's weight of each section (in ray order, `rays[j]` the ray of section j) from the
/// prior's alpha over it (`alpha`) and at the prior's own step (`a_ref`): 1 where occupied,
/// 0.5 where empty, seen and not `released(j)` by the sweep (asked only of those), else 0.
pub fn section_weights(
    rays: &[usize],
    alpha: &[f32],
    a_ref: &[f32],
    released: impl Fn(usize) -> bool,
    th: &Thresholds,
) -> Vec<f32> {
    let mut transmittance = 1.0f32;
    (0..rays.len())
        .map(|j| {
            if j == 0 || rays[j] != rays[j - 1] {
                transmittance = 1.0;
            }
            let seen = transmittance >= SEEN_TRANSMITTANCE;
            transmittance *= 1.0 - alpha[j];
            if a_ref[j] > th.occupied {
                1.0
            } else if a_ref[j] < th.empty && seen && !released(j) {
                0.5
            } else {
                0.0
            }
        })
        .collect()
}

/// L_σ on one chunk's sections (`offset..` of the step's): adds to ∂L/∂alpha and returns
/// the weighted L1 sum; `lam` is λ1 and `n_sup` the step's supervised sections.
pub fn apply(t: &PriorTargets, offset: usize, alpha: &[f32], d_alpha: &mut [f32], lam: f32, n_sup: f32) -> f64 {
    let mut sum = 0.0f64;
    for j in 0..alpha.len() {
        let w = t.weight[offset + j];
        if w > 0.0 {
            let e = alpha[j] - t.alpha[offset + j];
            sum += (w * e.abs()) as f64;
            d_alpha[j] += lam * w * e.signum() / n_sup;
        }
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The weighted L1's gradient against central differences, with an occupied, an
    /// empty and an unsupervised section.
    #[test]
    fn prior_density_gradient_matches_central_differences() {
        let t =
            PriorTargets { alpha: vec![0.9, 0.0, 0.3, 0.6], weight: vec![1.0, 0.5, 0.0, 1.0], color: vec![None; 4] };
        let alpha = [0.7f32, 0.2, 0.1, 0.65];
        let (lam, n_sup) = (0.3, 3.0);
        let loss = |a: &[f32]| apply(&t, 0, a, &mut [0.0; 4], lam, n_sup) as f32 * lam / n_sup;
        let mut g = [0.0f32; 4];
        apply(&t, 0, &alpha, &mut g, lam, n_sup);
        for i in 0..4 {
            let (mut p, mut m) = (alpha, alpha);
            p[i] += 1e-3;
            m[i] -= 1e-3;
            let fd = (loss(&p) - loss(&m)) / 2e-3;
            assert!((fd - g[i]).abs() < 1e-4, "section {i}: {fd} vs {}", g[i]);
        }
        assert_eq!(g[2], 0.0);
    }

    /// Empty space counts only where the prior sees it: on a ray through an opaque section,
    /// the empty sections behind it are not supervised; the next ray starts seen again;
    /// released and in-between sections never count.
    #[test]
    fn empty_space_behind_the_prior_surface_is_not_supervised() {
        let cells = crate::sweep::Cells::default();
        let th = Thresholds { occupied: 0.98, empty: 0.01, released: &cells };
        let rays = [0, 0, 0, 0, 1, 1, 1];
        let alpha = [0.0, 0.3, 0.99, 0.0, 0.0, 0.0, 0.5];
        let a_ref = [0.0, 0.3, 0.99, 0.0, 0.0, 0.0, 0.5];
        let released = [false, false, false, false, false, true, false];
        let w = section_weights(&rays, &alpha, &a_ref, |j| released[j], &th);
        assert_eq!(w, vec![0.5, 0.0, 1.0, 0.0, 0.5, 0.0, 0.0]);
        // Half the light gone before it: still seen at exactly the threshold.
        let w = section_weights(&[0, 0], &[0.5, 0.0], &[0.5, 0.0], |_| false, &th);
        assert_eq!(w, vec![0.0, 0.5]);
    }
}
