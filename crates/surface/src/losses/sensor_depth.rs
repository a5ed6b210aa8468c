//! `+depth` (the paper's Table 1): metric depth supervision from the dataset's own depth
//! maps. L1 between each sampled ray's rendered depth Σ wᵢ tᵢ (normalised units along the
//! ray, not divided by the opacity, so it also asks for an opaque surface there) and the
//! measured depth, mean over the rays whose pixel has a valid metric depth.

use super::{RayTerm, RenderedRays};

pub struct SensorDepth<'a> {
    /// The measured depth of each of the batch's first rays, as a ray parameter.
    pub targets: &'a [Option<f32>],
    /// The weight over the rays with a depth.
    pub weight: f32,
}

impl RayTerm for SensorDepth<'_> {
    fn apply(&self, rays: &RenderedRays, d_depth: &mut [f32]) -> f64 {
        let (ra, rb) = (rays.start, rays.start + rays.depth.len());
        let mut sum = 0.0f64;
        for k in ra..rb.min(self.targets.len()) {
            if let Some(t) = self.targets[k] {
                let e = rays.depth[k - ra] - t;
                sum += e.abs() as f64;
                d_depth[k - ra] += self.weight * e.signum();
            }
        }
        sum
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The L1 against central differences, on a chunk that starts inside the batch and
    /// runs past the rays with targets.
    #[test]
    fn sensor_depth_gradient_matches_central_differences() {
        let targets = [Some(1.0f32), None, Some(0.5), Some(2.0), None];
        let term = SensorDepth { targets: &targets, weight: 0.25 };
        let depth = [0.7f32, 0.9, 2.6, 1.1, 3.0, 1.0];
        let loss = |d: &[f32]| term.apply(&RenderedRays { start: 1, depth: d }, &mut [0.0; 6]) as f32 * 0.25;
        let mut g = [0.0f32; 6];
        term.apply(&RenderedRays { start: 1, depth: &depth }, &mut g);
        for i in 0..6 {
            let (mut p, mut m) = (depth, depth);
            p[i] += 1e-3;
            m[i] -= 1e-3;
            let fd = (loss(&p) - loss(&m)) / 2e-3;
            assert!((fd - g[i]).abs() < 1e-3, "ray {i}: {fd} vs {}", g[i]);
        }
        assert_eq!(g[0], 0.0, "the batch's ray 1 has no depth");
        assert!(g[2] != 0.0 && g[4] == 0.0 && g[5] == 0.0);
    }
}
