//! Free space at the cameras: the hinge max(0, m − f(c)) at every training camera centre c
//! (mean). A camera whose SDF is negative sits inside the solid; the surface around it is
//! then one its rays leave, which NeuS renders transparent, so no image term ever removes
//! it and the mesh keeps a sheet over the camera.

use super::{PointGrads, PointTerm, SdfAt};
use crate::field::FieldWs;

pub struct CameraFreeSpace<'a> {
    /// Camera centres, normalised frame (n × 3).
    pub cameras: &'a [f32],
    pub weight: f32,
    /// The margin m (normalised units).
    pub margin: f32,
}

impl PointTerm for CameraFreeSpace<'_> {
    fn evaluate(&self, sdf: &SdfAt) -> PointGrads {
        let pts = self.cameras;
        let n = pts.len() / 3;
        if self.weight <= 0.0 || n == 0 {
            return PointGrads::none(sdf);
        }
        let field = sdf.field;
        let od = 1 + field.config.geo_features;
        let mut g = vec![0.0f32; field.sdf_mlp.grad_len()];
        let mut d_feat = vec![0.0f32; n * field.encoder.output_dim()];
        let mut ws = FieldWs::default();
        let out = field.sdf_forward(sdf.w, pts, &mut ws).to_vec();
        let mut loss = 0.0f64;
        let mut d_out = vec![0.0f32; n * od];
        for i in 0..n {
            let e = self.margin - out[i * od];
            if e > 0.0 {
                loss += e as f64;
                d_out[i * od] = -self.weight / n as f32;
            }
        }
        field.sdf_backward(sdf.w, &d_out, &mut ws, &mut g, &mut d_feat);
        PointGrads { loss: (loss / n as f64) as f32, positions: pts.to_vec(), d_feat, g_mlp: g, count: n }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::losses::testing::{check_point_term, randomise_grid, tiny_room, trainer};

    /// The hinge against finite differences, at points some of which lie inside the solid
    /// of the (randomised) initial sphere and some in its free space.
    #[test]
    fn camera_free_space_backward_matches_finite_differences() {
        let scene = tiny_room();
        let mut t = trainer(&scene, |_| {});
        let mut rng = render::Rng::new(21);
        randomise_grid(&mut t, &mut rng);
        let cameras: Vec<f32> = (0..30).map(|_| 2.4 * rng.uniform() - 1.2).collect();
        let term = CameraFreeSpace { cameras: &cameras, weight: 0.6, margin: 0.3 };
        check_point_term("camera free space", &t, 0.01, |sdf| {
            let g = term.evaluate(sdf);
            (term.weight * g.loss, g)
        });
    }
}
