//! L_c (paper Eq. 4): L1 between the SDF branch's colour at each section and the frozen
//! prior's colour there, where the prior is confidently occupied (L_σ's weight-1
//! sections); mean over those sections' values. (The authors' public code never enabled
//! this term; the paper has it.)

use super::prior_density::{PriorTargets, Sections};
use prior::Prior;

/// The prior's colour at the `occupied` sections (their midpoints `mids`, n × 3, seen
/// along their rays); none while λ2 is 0.
pub fn targets(prior: &Prior, s: &Sections, mids: &[f32], occupied: &[usize], lam_c: f32) -> Vec<Option<[f32; 3]>> {
    let mut rgb = vec![None; s.first.len()];
    if lam_c > 0.0 && !occupied.is_empty() {
        let p: Vec<f32> = occupied.iter().flat_map(|&j| mids[j * 3..j * 3 + 3].to_vec()).collect();
        let d: Vec<f32> = occupied
            .iter()
            .flat_map(|&j| {
                let r = s.ray_of_point[s.first[j]];
                s.dirs[r * 3..r * 3 + 3].to_vec()
            })
            .collect();
        let c = prior.color(&p, &d);
        for (k, &j) in occupied.iter().enumerate() {
            rgb[j] = Some([c[k * 3], c[k * 3 + 1], c[k * 3 + 2]]);
        }
    }
    rgb
}

/// L_c on one chunk's sections (`offset..` of the step's): adds to ∂L/∂rgb and returns the
/// L1 sum; `lam` is λ2 and `n_occ` the step's occupied sections.
pub fn apply(t: &PriorTargets, offset: usize, rgb: &[f32], d_rgb: &mut [f32], lam: f32, n_occ: f32) -> f64 {
    let mut sum = 0.0f64;
    for j in 0..rgb.len() / 3 {
        if let Some(c) = t.color[offset + j] {
            for a in 0..3 {
                let e = rgb[j * 3 + a] - c[a];
                sum += e.abs() as f64;
                d_rgb[j * 3 + a] += lam * e.signum() / (3.0 * n_occ);
            }
        }
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The L1's gradient against central differences, on an occupied and an unsupervised
    /// section.
    #[test]
    fn prior_color_gradient_matches_central_differences() {
        let t = PriorTargets { alpha: vec![0.0; 2], weight: vec![1.0, 0.0], color: vec![Some([0.2, 0.5, 0.8]), None] };
        let rgb = [0.3f32, 0.45, 0.6, 0.1, 0.2, 0.3];
        let (lam, n_occ) = (0.1, 1.0);
        let loss = |c: &[f32]| apply(&t, 0, c, &mut [0.0; 6], lam, n_occ) as f32 * lam / (3.0 * n_occ);
        let mut g = [0.0f32; 6];
        apply(&t, 0, &rgb, &mut g, lam, n_occ);
        for i in 0..6 {
            let (mut p, mut m) = (rgb, rgb);
            p[i] += 1e-3;
            m[i] -= 1e-3;
            let fd = (loss(&p) - loss(&m)) / 2e-3;
            assert!((fd - g[i]).abs() < 1e-4, "value {i}: {fd} vs {}", g[i]);
        }
        assert!(g[3..].iter().all(|v| *v == 0.0));
    }
}
