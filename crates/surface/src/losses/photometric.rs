//! The multi-view photometric term (an addition to the paper's §3.2): at each crossing p*
//! that the visibility check found seen from a source view, the source image's blurred
//! grey level at p*'s projection against the reference pixel's (Charbonnier penalty,
//! [`crate::multiview::photometric`]). Each crossing is first refined by two Newton steps
//! on the current SDF, and the penalty is differentiated through p*'s position along the
//! reference ray: ∂t*/∂θ = −(∂f/∂θ) / f′, so only the zero level moves.

use super::{PointGrads, PointTerm, SdfAt, CROSSING_EPS};
use crate::multiview::photometric::{charbonnier, GreyImage, Pair, MIN_SLOPE};

pub struct Photometric<'a> {
    pub pairs: &'a [Pair],
    /// Blurred grey levels of the scene's frames (`None` for frames not trained on).
    pub grey: &'a [Option<GreyImage>],
    pub scene: &'a data::Scene,
    pub weight: f32,
}

impl PointTerm for Photometric<'_> {
    /// The mean penalty over the crossings that count, and how many did.
    fn evaluate(&self, sdf: &SdfAt) -> PointGrads {
        const EPS: f32 = CROSSING_EPS;
        let pairs = self.pairs;
        if pairs.is_empty() {
            return PointGrads::none(sdf);
        }
        let n = pairs.len();
        let point = |p: &Pair, t: f32| [0, 1, 2].map(|a| p.origin[a] + t * p.dir[a]);
        let mut t: Vec<f32> = pairs.iter().map(|p| p.t).collect();
        let origins: Vec<f32> = pairs.iter().flat_map(|p| p.origin).collect();
        let dirs: Vec<f32> = pairs.iter().flat_map(|p| p.dir).collect();
        let slope = sdf.refine_crossings(&origins, &dirs, &mut t);
        let scene = self.scene;
        let grey_at = |i: usize, ti: f32| -> Option<f32> {
            let p = point(&pairs[i], ti);
            let pw = scene.normalization.to_world(glam::DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            let fs = &scene.frames[pairs[i].source];
            let (px, _) = crate::multiview::project(&fs.intrinsics, &fs.pose, pw)?;
            self.grey[pairs[i].source].as_ref()?.sample(px)
        };
        // (pair, penalty, ∂penalty/∂t)
        let kept: Vec<(usize, f32, f32)> = (0..n)
            .filter(|&i| slope[i] < -MIN_SLOPE)
            .filter_map(|i| {
                let (g, gm, gp) = (grey_at(i, t[i])?, grey_at(i, t[i] - EPS)?, grey_at(i, t[i] + EPS)?);
                let (l, dl) = charbonnier(g - pairs[i].reference);
                Some((i, l, dl * (gp - gm) / (2.0 * EPS)))
            })
            .collect();
        if kept.is_empty() {
            return PointGrads::none(sdf);
        }
        let m = kept.len() as f32;
        let loss = kept.iter().map(|k| k.1 as f64).sum::<f64>() / m as f64;
        let pts: Vec<f32> = kept.iter().flat_map(|k| point(&pairs[k.0], t[k.0])).collect();
        let weight = self.weight;
        let (d_feat, g_mlp) = sdf.value_backward(&pts, |j| {
            let (i, _, dl_dt) = kept[j];
            -weight * dl_dt / slope[i] / m
        });
        PointGrads { loss: loss as f32, positions: pts, d_feat, g_mlp, count: kept.len() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::losses::testing::{check_point_term, eight_view_room, randomise_grid, trainer};

    /// The term against finite differences in the hash-grid parameters and the SDF MLP's
    /// weights. Its crossings are re-found at every evaluation (Newton steps from the
    /// given ones), so this checks the implicit derivative −ρ′·g′/f′ of the crossing's
    /// position as well as the point-value backward.
    #[test]
    fn photometric_backward_matches_finite_differences() {
        let scene = eight_view_room();
        let mut t = trainer(&scene, |c| {
            c.multiview.enabled = true;
            c.multiview.photometric = 0.8;
            c.multiview.photometric_blur = 1.5;
        });
        let mut rng = render::Rng::new(13);
        randomise_grid(&mut t, &mut rng);
        let f0 = t.sampler.train_frames().iter().copied().find(|&f| !t.sources.of_frame[f].is_empty()).unwrap();
        let k = scene.frames[f0].intrinsics;
        let pixels: Vec<[u32; 2]> = (0..k.height).flat_map(|r| (0..k.width).map(move |c| [c, r])).collect();
        let rays = t.sampler.rays_at(f0, &pixels).unwrap();
        let hits = t.crossings(&rays.origins, &rays.directions);
        let grey = t.grey[f0].as_ref().expect("the term is on: the frames' grey levels exist");
        let pairs: Vec<Pair> = hits
            .iter()
            .enumerate()
            .flat_map(|(r, h)| t.sources.of_frame[f0].iter().map(move |&s| (r, h, s)))
            .filter_map(|(r, h, source)| {
                let [c, row] = rays.pixels[r];
                Some(Pair {
                    origin: rays.origin(r),
                    dir: rays.direction(r),
                    t: (*h)?,
                    source,
                    reference: grey.sample(glam::DVec2::new(c as f64 + 0.5, row as f64 + 0.5))?,
                })
            })
            .collect();
        let term = Photometric { pairs: &pairs, grey: &t.grey, scene: &scene, weight: 0.8 };
        let w = t.field.sdf_mlp.effective_weights();
        let g = term.evaluate(&SdfAt { field: &t.field, w: &w, h: 0.01 });
        println!("{} pairs, {} kept, loss {}", pairs.len(), g.count, g.loss);
        assert!(g.count >= 10 && g.loss > 0.0, "{} pairs kept, loss {}", g.count, g.loss);
        check_point_term("photometric", &t, 0.01, |sdf| {
            let g = term.evaluate(sdf);
            (term.weight * g.loss, g)
        });
    }
}
