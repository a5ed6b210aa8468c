//! L_σ (paper Eq. 4): L1 between the SDF's NeuS section opacities and the frozen prior's
//! alphas over the same sections, only where the prior is convincing (the authors' public
//! code): weight 1 where the prior's alpha at its own march step is above
//! `sigma_occupied_alpha` (confidently occupied), 0.5 where it is below `sigma_empty_alpha`
//! (confidently empty) and the plane sweep has not found a surface there, 0 in between;
//! normalised by the number of supervised sections. Thresholds are taken at the prior's
//! own step so they do not depend on the sampling.
//!
//! The prior's density is queried once per step for every section, and its colour where it
//! is occupied for L_c ([`super::prior_color`]): [`targets`] gives both.

use prior::Prior;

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
    let mut alpha = Vec::with_capacity(n);
    let mut w = Vec::with_capacity(n);
    let mut occupied = Vec::new();
    for (j, &e) in s.first.iter().enumerate() {
        let delta = ts[e + 1] - ts[e];
        alpha.push(1.0 - (-sigma[j] * ds * delta).exp());
        let a_ref = 1.0 - (-sigma[j] * ds * prior.step).exp();
        w.push(if a_ref > th.occupied {
            occupied.push(j);
            1.0
        } else if a_ref < th.empty && !th.released.contains(&mids[j * 3..j * 3 + 3]) {
            0.5
        } else {
            0.0
        });
    }
    let color = super::prior_color::targets(prior, s, &mids, &occupied, lam_c);
    if lam_s <= 0.0 {
        w.iter_mut().for_each(|v| *v = 0.0);
    }
    PriorTargets { alpha, weight: w, color }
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
}
