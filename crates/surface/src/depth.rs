//! Depth consistency (paper §3.3, Eq. 7–8): within a small patch of neighbouring pixels on
//! a textureless, confidently flat part of the scene, the rendered depths must describe
//! one plane.
//!
//! Four forms of the per-ray quantity q_i compared across the patch (n the surface normal
//! at the patch centre's crossing, d_i the unit ray directions, D̂_i the rendered depths
//! along the rays):
//! * [`Variant::Plane`]: q_i = D̂_i·|d_i·n|, the distance of the ray's surface
//!   point from the plane through the camera centre orthogonal to n. It is the same for
//!   every ray exactly when the points lie on one plane with normal n, whatever the plane's
//!   tilt: zero on any plane, positive on a bump.
//! * [`Variant::Median`]: the same q_i, compared with their median instead of their mean:
//!   the L1 distance of the patch's points from the plane with normal n that fits them best
//!   in L1. A bump is pulled back onto the plane the rest of the patch describes. About the
//!   mean, each of the eight flat rays of a patch with one bump is pulled 1/9 of the way
//!   towards the bump, as far in all as the bump is pulled back, so a wall with persistent
//!   lumps creeps towards them.
//! * [`Variant::Crossing`] (default): as `Median`, with the first SDF crossing t*_i of each ray in
//!   place of its rendered depth D̂_i = Σ w t, differentiated through the crossing
//!   (∂t*/∂θ = −∂f/∂θ / f′, as the multi-view photometric term): only the zero level moves.
//!   The rendered depth can also be lowered by density in front of the surface, and the
//!   term on it pulls the walls towards the cameras, the more the stronger it is. On the
//!   small room (`full`, 1000 steps): F @ 5 cm 0.776 against 0.768 with `Plane`, walls
//!   +0.69 against +1.44 cm in front; at λ4 = 2, 0.786 against 0.679 (BENCHMARKS.md).
//! * [`Variant::Cosine`]: q_i = (D̂_i − D̄)·cos⟨n, d_i⟩, Eq. 7 as printed. Distances along
//!   diverging rays differ across a patch even on a plane, the more so the more the plane
//!   is tilted, so it is not zero there and pulls tilted planes towards fronto-parallel
//!   ones; kept for comparison.
//!
//! The loss of a patch is the mean of |q_i − q̄| (Cosine: of |q_i|, q already centred), and
//! each patch counts only when both confidence signs are 1: the colour spread of the patch
//! in the image below t1 (sgn_c) and the variance of the prior's density around the
//! crossing on its tangent plane below t2 (sgn_σ).

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    Plane,
    Median,
    Crossing,
    Cosine,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepthConfig {
    pub enabled: bool,
    /// Fraction of the run from which it applies (paper: 0.75).
    pub from: f64,
    /// λ4 (paper: 0.5).
    pub weight: f32,
    /// Patches per step, their side in rays and the pixel stride between rays.
    pub patches: usize,
    pub size: u32,
    pub stride: u32,
    /// sgn_c: the patch's colour standard deviation (mean over R, G, B, in [0, 1]) must be
    /// below t1 (0.04 ≈ the 10/255 of the authors' draft).
    pub t1: f32,
    /// sgn_σ: the prior density's variance over `probes` points on a circle of
    /// `probe_radius` (normalised units) in the tangent plane must be below t2.
    pub t2: f32,
    pub probe_radius: f32,
    pub probes: usize,
    pub variant: Variant,
}

impl Default for DepthConfig {
    fn default() -> Self {
        DepthConfig {
            enabled: false,
            from: 0.75,
            weight: 0.5,
            patches: 32,
            size: 3,
            stride: 4,
            t1: 0.04,
            t2: 0.1,
            probe_radius: 0.02,
            probes: 8,
            variant: Variant::Crossing,
        }
    }
}

/// Loss of one patch and its gradient with respect to each rendered depth, given the
/// depths and |cos⟨n, d_i⟩| (held constant: the normal is not differentiated). Eq. 7 sums
/// ‖·‖₂ of a scalar per ray, i.e. absolute values: the loss is the mean over the patch of
/// |q_i − q̄| (a squared form was tried first and its gradients, ∝ the deviation, vanished
/// at the centimetre deviations that matter).
pub fn patch_loss(variant: Variant, depths: &[f32], cos: &[f32]) -> (f32, Vec<f32>) {
    let n = depths.len();
    if n < 2 {
        return (0.0, vec![0.0; n]);
    }
    let nf = n as f32;
    // e_i = q_i − q̄ with q_i = D_i·c_i (Plane), or e_i = (D_i − D̄)·c_i (Cosine).
    let e: Vec<f32> = match variant {
        Variant::Plane => {
            let q: Vec<f32> = depths.iter().zip(cos).map(|(d, c)| d * c).collect();
            let mean = q.iter().sum::<f32>() / nf;
            q.iter().map(|x| x - mean).collect()
        }
        Variant::Median | Variant::Crossing => {
            let q: Vec<f32> = depths.iter().zip(cos).map(|(d, c)| d * c).collect();
            let mut sorted = q.clone();
            sorted.sort_by(f32::total_cmp);
            let median = if n % 2 == 1 { sorted[n / 2] } else { 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]) };
            q.iter().map(|x| x - median).collect()
        }
        Variant::Cosine => {
            let mean = depths.iter().sum::<f32>() / nf;
            depths.iter().zip(cos).map(|(d, c)| (d - mean) * c).collect()
        }
    };
    let loss = e.iter().map(|x| x.abs()).sum::<f32>() / nf;
    let sg: Vec<f32> = e.iter().map(|x| x.signum()).collect();
    let grad = match variant {
        // ∂/∂D_j = c_j/n · (sgn e_j − (1/n) Σ_i sgn e_i).
        Variant::Plane => {
            let m = sg.iter().sum::<f32>() / nf;
            sg.iter().zip(cos).map(|(s, c)| c / nf * (s - m)).collect()
        }
        // The median minimises Σ|q_i − m| over m, so its own movement changes the loss by
        // nothing (as many q_i above as below): ∂/∂D_j = c_j/n · sgn e_j.
        // Rays within 1e-6 of the median count as on the plane (the median ray itself, and
        // rounding-level ties).
        Variant::Median | Variant::Crossing => {
            e.iter().zip(cos).map(|(x, c)| if x.abs() <= 1e-6 { 0.0 } else { c / nf * x.signum() }).collect()
        }
        // ∂/∂D_j = 1/n · (sgn e_j · c_j − (1/n) Σ_i sgn e_i · c_i).
        Variant::Cosine => {
            let m = sg.iter().zip(cos).map(|(s, c)| s * c).sum::<f32>() / nf;
            sg.iter().zip(cos).map(|(s, c)| (s * c - m) / nf).collect()
        }
    };
    (loss, grad)
}

/// sgn_c of a patch from its target colours (n × 3): the mean over channels of the
/// per-channel standard deviation, below `t1`.
pub fn flat_color(colors: &[f32], t1: f32) -> bool {
    let n = colors.len() / 3;
    if n == 0 {
        return false;
    }
    let mut sd = 0.0f32;
    for ch in 0..3 {
        let mean = (0..n).map(|i| colors[i * 3 + ch]).sum::<f32>() / n as f32;
        let var = (0..n).map(|i| (colors[i * 3 + ch] - mean).powi(2)).sum::<f32>() / n as f32;
        sd += var.sqrt();
    }
    sd / 3.0 < t1
}

#[cfg(test)]
mod tests {
    use super::*;
    use engine::gradcheck::{check, Tolerance};

    /// Depths along 3×3 rays from the origin to the plane n·x = h.
    fn plane_depths(n: [f32; 3], h: f32, bump: f32) -> (Vec<f32>, Vec<f32>) {
        let nn = glam::Vec3::from_array(n).normalize();
        let mut d = Vec::new();
        let mut c = Vec::new();
        for r in 0..3 {
            for k in 0..3 {
                let dir = glam::Vec3::new((k as f32 - 1.0) * 0.05, (r as f32 - 1.0) * 0.05, 1.0).normalize();
                let cos = dir.dot(nn).abs();
                let extra = if r == 1 && k == 1 { bump } else { 0.0 };
                d.push(h / cos + extra);
                c.push(cos);
            }
        }
        (d, c)
    }

    #[test]
    fn zero_on_any_plane_positive_on_a_bump() {
        for n in [[0.0, 0.0, 1.0], [0.3, -0.2, 1.0], [0.8, 0.1, 0.6]] {
            let (d, c) = plane_depths(n, 2.0, 0.0);
            for v in [Variant::Plane, Variant::Median] {
                let (l, _) = patch_loss(v, &d, &c);
                assert!(l < 1e-6, "{v:?}, plane {n:?}: {l}");
            }
            let (d, c) = plane_depths(n, 2.0, 0.05);
            assert!(patch_loss(Variant::Plane, &d, &c).0 > 1e-3, "bump on {n:?}");
            // About the median only the bump is pulled; about the mean the flat rays are
            // pulled towards it too.
            let (l, g) = patch_loss(Variant::Median, &d, &c);
            assert!(l > 1e-3, "bump on {n:?}");
            assert!(g[4] > 0.0 && g.iter().enumerate().all(|(i, v)| i == 4 || *v == 0.0), "{g:?}");
            let (_, g) = patch_loss(Variant::Plane, &d, &c);
            assert!(g[4] > 0.0 && g[0] < 0.0, "{g:?}");
            assert!(patch_loss(Variant::Cosine, &d, &c).0 > 1e-3);
        }
        // Eq. 7 as printed is not zero on a plane, and grows with the plane's tilt.
        let (d, c) = plane_depths([0.0, 0.0, 1.0], 2.0, 0.0);
        let front = patch_loss(Variant::Cosine, &d, &c).0;
        let (d, c) = plane_depths([0.8, 0.1, 0.6], 2.0, 0.0);
        let tilted = patch_loss(Variant::Cosine, &d, &c).0;
        assert!(front > 0.0 && tilted > 10.0 * front, "fronto-parallel {front}, tilted {tilted}");
    }

    #[test]
    fn gradients_match_central_differences() {
        let (mut d, c) = plane_depths([0.3, -0.2, 1.0], 2.0, 0.07);
        // Off the plane by a little each, so that no two rays tie (|e| has a kink at a tie).
        for (i, v) in d.iter_mut().enumerate() {
            *v += 2e-3 * (1.7 * i as f32).sin();
        }
        for v in [Variant::Plane, Variant::Median, Variant::Cosine] {
            let eval = |_p: &[f32], x: &[f32]| vec![patch_loss(v, x, &c).0];
            let analytic =
                |_p: &[f32], x: &[f32], r: &[f32]| (vec![], patch_loss(v, x, &c).1.iter().map(|g| g * r[0]).collect());
            check(&format!("{v:?}"), &[], &d, eval, analytic, Tolerance::default()).unwrap();
        }
    }

    #[test]
    fn colour_confidence() {
        let flat: Vec<f32> = (0..9).flat_map(|i| [0.5 + 0.002 * i as f32, 0.4, 0.3]).collect();
        assert!(flat_color(&flat, 0.04));
        let edge: Vec<f32> = (0..9).flat_map(|i| if i < 4 { [0.9, 0.9, 0.9] } else { [0.1, 0.1, 0.1] }).collect();
        assert!(!flat_color(&edge, 0.04));
    }
}
