//! The eikonal term (paper Eq. 10) and the curvature term (Neuralangelo, CVPR 2023), both
//! on central differences of the SDF with the grid's finest active cell as step, so that
//! no second derivatives are needed: the loss's gradient flows through the six probes.
//!
//! * Eikonal: mean (|∇f| − 1)² at one random sample per ray and one random point of the
//!   box per ray.
//! * Curvature: mean |Δf|, the Laplacian from the same six probes and the point itself,
//!   Δf = (Σ± f(x ± h eₐ) − 6 f(x)) / h², at one point per opaque ray drawn from its
//!   rendering weights, i.e. on the surface (a room's distance field bends sharply on its
//!   medial axis, far from any wall, and penalising that resists the walls moving out).

use super::{PointGrads, PointTerm, SdfAt};

/// (|∇f| − 1)² at `points`, weighted by `weight`.
pub struct Eikonal<'a> {
    pub points: &'a [f32],
    pub weight: f32,
}

/// |Δf| at `points`, weighted by `weight`.
pub struct Curvature<'a> {
    pub points: &'a [f32],
    pub weight: f32,
}

impl PointTerm for Eikonal<'_> {
    fn evaluate(&self, sdf: &SdfAt) -> PointGrads {
        let (eikonal, _, g) = eikonal_and_curvature(sdf, self.points, self.weight, 0.0);
        PointGrads { loss: eikonal, ..g }
    }
}

impl PointTerm for Curvature<'_> {
    fn evaluate(&self, sdf: &SdfAt) -> PointGrads {
        if self.points.is_empty() {
            return PointGrads::none(sdf);
        }
        let (_, curvature, g) = eikonal_and_curvature(sdf, self.points, 0.0, self.weight);
        PointGrads { loss: curvature, ..g }
    }
}

/// Eikonal loss mean (|∇f| − 1)² over `pts` and (when its weight `lc` > 0) the curvature
/// loss mean |Δf|, with the backward of `lam`·eikonal + `lc`·curvature. The positions are
/// the probes, then the points when the curvature is on.
pub fn eikonal_and_curvature(sdf: &SdfAt, pts: &[f32], lam: f32, lc: f32) -> (f32, f32, PointGrads) {
    let h = sdf.h;
    let n = pts.len() / 3;
    let probes = crate::field::central_difference_probes(pts, h);
    let centre = if lc > 0.0 { sdf.values(pts) } else { Vec::new() };
    let laplacian = |i: usize, sum: f32| (sum - 6.0 * centre[i]) / (h * h);
    let d_lap = |lap: f32| lc * lap.signum() / (n as f32 * h * h);
    let len = |g: [f32; 3]| (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt().max(1e-12);
    let pass = sdf.probe_pass(&probes, |i, g, sum| {
        let l = len(g);
        let dg = g.map(|v| lam * 2.0 * (l - 1.0) / l / n as f32 * v);
        (dg, if lc > 0.0 { d_lap(laplacian(i, sum)) } else { 0.0 })
    });
    let loss: f64 = pass.gradients.chunks(3).map(|g| ((len([g[0], g[1], g[2]]) - 1.0) as f64).powi(2)).sum();
    let (mut positions, mut d_feat, mut g) = (probes, pass.d_feat, pass.g_mlp);
    let mut curv = 0.0f64;
    if lc > 0.0 {
        let laps: Vec<f32> = (0..n).map(|i| laplacian(i, pass.sums[i])).collect();
        curv = laps.iter().map(|l| l.abs() as f64).sum();
        let (feat, gm) = sdf.value_backward(pts, |i| -6.0 * d_lap(laps[i]));
        positions.extend_from_slice(pts);
        d_feat.extend(feat);
        engine::parallel::add_assign(&mut g, &gm);
    }
    let nf = n.max(1) as f64;
    let grads = PointGrads { loss: 0.0, positions, d_feat, g_mlp: g, count: n };
    ((loss / nf) as f32, (curv / nf) as f32, grads)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::losses::testing::{check_point_term, randomise_grid, tiny_room, trainer};

    /// The eikonal and curvature terms against finite differences in the hash-grid
    /// parameters and the SDF MLP's weights, each alone and both; and the Laplacian of the
    /// central differences is exact on a quadratic.
    #[test]
    fn eikonal_and_curvature_backward_match_finite_differences() {
        let scene = tiny_room();
        let mut t = trainer(&scene, |_| {});
        let mut rng = render::Rng::new(9);
        randomise_grid(&mut t, &mut rng);
        let pts: Vec<f32> = (0..24).map(|_| 1.6 * rng.uniform() - 0.8).collect();
        let h = 0.04;
        for (le, lc) in [(0.3, 0.0), (0.0, 0.01), (0.3, 0.01)] {
            let name = format!("eikonal {le} + curvature {lc}");
            check_point_term(&name, &t, h, |sdf| {
                let (eik, curv, g) = eikonal_and_curvature(sdf, &pts, le, lc);
                (le * eik + lc * curv, g)
            });
        }
        let sdf = SdfAt { field: &t.field, w: &t.field.sdf_mlp.effective_weights(), h };
        let (_, curv, _) = eikonal_and_curvature(&sdf, &pts, 0.0, 0.01);
        assert!(curv > 0.0, "a random field is curved: {curv}");

        // On f = x² + 2y² − z² + xy (Δf = 4) the central-difference Laplacian is exact.
        let q = |p: [f32; 3]| p[0] * p[0] + 2.0 * p[1] * p[1] - p[2] * p[2] + p[0] * p[1];
        let x = [0.3f32, -0.2, 0.1];
        let probes = crate::field::central_difference_probes(&x, 0.05);
        let sum: f32 = probes.chunks(3).map(|p| q([p[0], p[1], p[2]])).sum();
        assert!(((sum - 6.0 * q(x)) / (0.05 * 0.05) - 4.0).abs() < 1e-2);
    }
}
