//! NeuS discrete opacity (paper Eq. 3, NeuS Eq. 13) from SDF values at the ends of each
//! ray section, with its backward pass.
//!
//! A ray is sampled at points t_0 < t_1 < … < t_K; section k runs from t_k to t_{k+1}, and
//! with Φ_s(x) = sigmoid(s·x) its opacity is
//!
//!   α_k = max(0, (Φ_s(f_k) − Φ_s(f_{k+1}) + ε) / (Φ_s(f_k) + ε)),   ε = 1e-5,
//!
//! the form NeuS itself uses to up-sample; it needs no normals, only the SDF at the
//! section ends. Where the SDF increases along the ray (leaving a surface) α = 0.
//! The inverse deviation s is learned through the same expression.

/// ε of NeuS's ratio (keeps the division finite where Φ_s(f_k) → 0).
pub const EPS: f32 = 1e-5;

/// Opacities of the sections of every ray: `sdf` holds K+1 values per ray at the section
/// ends (ray `r` owns `ends[r]..ends[r+1]` of them), the output K per ray.
pub fn alphas(ends: &[u32], sdf: &[f32], s: f32) -> Vec<f32> {
    let mut out = Vec::with_capacity(sdf.len());
    for r in 0..ends.len() - 1 {
        let (a, b) = (ends[r] as usize, ends[r + 1] as usize);
        for k in a..b.saturating_sub(1) {
            out.push(alpha(sdf[k], sdf[k + 1], s));
        }
    }
    out
}

#[inline]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

#[inline]
pub fn alpha(f0: f32, f1: f32, s: f32) -> f32 {
    let (p, q) = (sigmoid(s * f0), sigmoid(s * f1));
    ((p - q + EPS) / (p + EPS)).max(0.0)
}

/// Gradients of one section's opacity: (∂α/∂f0, ∂α/∂f1, ∂α/∂s).
#[inline]
pub fn alpha_grad(f0: f32, f1: f32, s: f32) -> (f32, f32, f32) {
    let (p, q) = (sigmoid(s * f0), sigmoid(s * f1));
    if (p - q + EPS) / (p + EPS) <= 0.0 {
        return (0.0, 0.0, 0.0);
    }
    // α = 1 − (q + ε)/(p + ε)
    let da_dp = (q + EPS) / ((p + EPS) * (p + EPS));
    let da_dq = -1.0 / (p + EPS);
    let (dp, dq) = (p * (1.0 - p), q * (1.0 - q));
    (da_dp * dp * s, da_dq * dq * s, da_dp * dp * f0 + da_dq * dq * f1)
}

/// Back-propagates ∂L/∂α (one per section) to ∂L/∂f at the section ends (added into
/// `d_sdf`) and returns ∂L/∂s.
pub fn alphas_backward(ends: &[u32], sdf: &[f32], s: f32, d_alpha: &[f32], d_sdf: &mut [f32]) -> f32 {
    let mut ds = 0.0f64;
    let mut j = 0;
    for r in 0..ends.len() - 1 {
        let (a, b) = (ends[r] as usize, ends[r + 1] as usize);
        for k in a..b.saturating_sub(1) {
            let (g0, g1, gs) = alpha_grad(sdf[k], sdf[k + 1], s);
            d_sdf[k] += d_alpha[j] * g0;
            d_sdf[k + 1] += d_alpha[j] * g1;
            ds += (d_alpha[j] * gs) as f64;
            j += 1;
        }
    }
    ds as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use engine::encodings::Rng;
    use engine::gradcheck::{check, Tolerance};

    #[test]
    fn a_crossing_is_opaque_and_leaving_is_transparent() {
        // Entering a surface (SDF + → −) with a sharp s: α → 1; leaving it: α = 0.
        assert!(alpha(0.01, -0.01, 2000.0) > 0.99);
        assert_eq!(alpha(-0.01, 0.01, 2000.0), 0.0);
        // Far from the surface: α ≈ 0.
        assert!(alpha(0.5, 0.49, 200.0) < 1e-3);
        // The rendered opacity of a ray through a plane at t = 0.5 is ~1 and its weight
        // peaks at the section containing the crossing.
        let t: Vec<f32> = (0..=64).map(|i| i as f32 / 64.0).collect();
        let sdf: Vec<f32> = t.iter().map(|t| 0.5 - t).collect();
        let a = alphas(&[0, 65], &sdf, 400.0);
        let mut trans = 1.0;
        let mut best = (0, 0.0);
        for (k, &ak) in a.iter().enumerate() {
            let w = trans * ak;
            if w > best.1 {
                best = (k, w);
            }
            trans *= 1.0 - ak;
        }
        assert!(trans < 1e-3, "transmittance behind the plane {trans}");
        assert!((31..=32).contains(&best.0), "weight peaks at section {}", best.0);
    }

    #[test]
    fn backward_matches_finite_differences() {
        let mut rng = Rng::new(3);
        let ends = [0u32, 9, 9, 20];
        // Values around a crossing so every branch is exercised.
        let sdf: Vec<f32> = (0..20).map(|i| 0.3 - 0.04 * (i % 10) as f32 + 0.02 * rng.normal()).collect();
        let s = 30.0f32;
        let mut params = sdf.clone();
        params.push(s);
        check(
            "neus alpha",
            &params,
            &[],
            |p, _| alphas(&ends, &p[..20], p[20]),
            |p, _, r| {
                let mut d = vec![0.0; 20];
                let ds = alphas_backward(&ends, &p[..20], p[20], r, &mut d);
                d.push(ds);
                (d, vec![])
            },
            Tolerance { h: 1e-3, max_params: 21, ..Default::default() },
        )
        .unwrap();
    }
}
