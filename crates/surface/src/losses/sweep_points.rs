//! The plane sweep's surface points ([`crate::sweep`]) held on the zero level: the mean of
//! max(0, |f| − margin) at a random draw of them each step.

use super::{PointGrads, PointTerm, SdfAt};

pub struct SweepPoints<'a> {
    /// All the sweep's points (normalised frame, n × 3).
    pub points: &'a [f32],
    /// The indices drawn this step.
    pub pick: &'a [usize],
    pub weight: f32,
    pub margin: f32,
}

impl PointTerm for SweepPoints<'_> {
    fn evaluate(&self, sdf: &SdfAt) -> PointGrads {
        if self.pick.is_empty() {
            return PointGrads::none(sdf);
        }
        let pts: Vec<f32> = self.pick.iter().flat_map(|&i| self.points[i * 3..i * 3 + 3].to_vec()).collect();
        let f = sdf.values(&pts);
        let n = self.pick.len() as f32;
        let terms: Vec<(f32, f32)> = f.iter().map(|&v| crate::sweep::banded_l1(v, self.margin)).collect();
        let loss = terms.iter().map(|t| t.0 as f64).sum::<f64>() / n as f64;
        let (d_feat, g_mlp) = sdf.value_backward(&pts, |i| self.weight * terms[i].1 / n);
        PointGrads { loss: loss as f32, positions: pts, d_feat, g_mlp, count: self.pick.len() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::losses::testing::{check_point_term, randomise_grid, tiny_room, trainer};

    /// The banded L1 on the SDF values against finite differences, with points inside
    /// and outside the dead band.
    #[test]
    fn sweep_point_backward_matches_finite_differences() {
        let scene = tiny_room();
        let mut t = trainer(&scene, |_| {});
        let mut rng = render::Rng::new(11);
        randomise_grid(&mut t, &mut rng);
        // Points of our own: a few at the initial sphere's surface (|f| small), most off it.
        let points: Vec<f32> = (0..30).map(|_| 1.6 * rng.uniform() - 0.8).collect();
        let term = SweepPoints { points: &points, pick: &[0, 3, 3, 7, 9, 1, 5], weight: 0.7, margin: 0.02 };
        let h = 0.01;
        let w = t.field.sdf_mlp.effective_weights();
        let loss = term.evaluate(&SdfAt { field: &t.field, w: &w, h }).loss;
        assert!(loss > 0.0, "random points lie off the zero level: {loss}");
        check_point_term("sweep points", &t, h, |sdf| {
            let g = term.evaluate(sdf);
            (term.weight * g.loss, g)
        });
    }
}
