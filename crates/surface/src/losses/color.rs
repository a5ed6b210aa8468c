//! L_rgb (paper Eq. 11): L1 between each ray's rendered colour and its pixel, mean over
//! the batch's values.

/// Running sums of a step's colour error.
#[derive(Debug, Default, Clone, Copy)]
pub struct ColorSums {
    /// Σ |e| and Σ e² over the values.
    pub l1: f64,
    pub sse: f64,
}

/// The L1 term of `rendered` against `target` (both n × 3): adds to the sums and returns
/// ∂L/∂rendered, with `inv` the mean's factor over the batch.
pub fn l1(rendered: &[f32], target: &[f32], inv: f32, sums: &mut ColorSums) -> Vec<f32> {
    rendered
        .iter()
        .zip(target)
        .map(|(r, c)| {
            let e = r - c;
            sums.l1 += e.abs() as f64;
            sums.sse += (e * e) as f64;
            inv * e.signum()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The L1's gradient is its sign times the mean's factor; central differences agree
    /// away from the kink.
    #[test]
    fn l1_gradient_matches_central_differences() {
        let target = [0.2f32, 0.5, 0.9, 0.1, 0.4, 0.6];
        let rendered = [0.25f32, 0.45, 0.7, 0.3, 0.41, 0.1];
        let inv = 1.0 / 6.0;
        let mut s = ColorSums::default();
        let g = l1(&rendered, &target, inv, &mut s);
        let loss = |r: &[f32]| r.iter().zip(&target).map(|(a, b)| (a - b).abs()).sum::<f32>() * inv;
        for i in 0..6 {
            let (mut p, mut m) = (rendered, rendered);
            p[i] += 1e-3;
            m[i] -= 1e-3;
            let fd = (loss(&p) - loss(&m)) / 2e-3;
            assert!((fd - g[i]).abs() < 1e-3, "value {i}: {fd} vs {}", g[i]);
        }
        assert!((s.l1 as f32 * inv - loss(&rendered)).abs() < 1e-6);
    }
}
