//! Manhattan alignment of plain surfaces (after Manhattan-SDF, CVPR 2022): the walls,
//! floor and ceiling of a room face along three orthogonal axes, and on the plain parts of
//! the photographs nothing else says which way the surface faces, so the prior's mottled
//! density there becomes lumps. At one point on the surface per opaque ray whose pixel is
//! plain, the SDF's normal n = ∇f/|∇f| (central differences at the finest active cell, as
//! the eikonal term) is pulled onto the axis aₖ of the room's frame it is nearest: the loss
//! is 1 − |n·aₖ|. Only where n already lies within [`GATE_DEG`] of an axis: a plain
//! surface that faces some other way (a slanted ceiling, a rounded sofa back) is left alone
//! rather than bent.
//!
//! The frame is read from the prior ([`frame_from_prior`]): the dominant direction of the
//! prior's surface normals where the training rays stop, then the dominant one orthogonal
//! to it. A scene without such structure has no frame, and the term stays off.

use super::{PointGrads, PointTerm, SdfAt};
use glam::Vec3;
use rayon::prelude::*;

/// A normal farther than this from every axis (degrees) is not pulled.
pub const GATE_DEG: f32 = 25.0;

/// A room's three orthogonal axes (unit vectors, normalised frame).
pub type Frame = [Vec3; 3];

/// Mean 1 − maxₖ |n·aₖ| over `points` whose normal lies within `GATE_DEG` of an axis of
/// `frame`, weighted by `weight`.
pub struct Manhattan<'a> {
    pub points: &'a [f32],
    pub frame: &'a Frame,
    pub weight: f32,
}

/// The axis of `frame` that `g` lies nearest, the cosine |n·aₖ| of its angle to it, and |g|.
fn nearest_axis(frame: &Frame, g: Vec3) -> (usize, f32, f32) {
    let l = g.length().max(1e-12);
    let k = (0..3).max_by(|&a, &b| g.dot(frame[a]).abs().total_cmp(&g.dot(frame[b]).abs())).unwrap_or(0);
    (k, g.dot(frame[k]).abs() / l, l)
}

impl PointTerm for Manhattan<'_> {
    fn evaluate(&self, sdf: &SdfAt) -> PointGrads {
        if self.points.is_empty() || self.weight == 0.0 {
            return PointGrads::none(sdf);
        }
        let n = self.points.len() / 3;
        let gate = GATE_DEG.to_radians().cos();
        let scale = self.weight / n as f32;
        let probes = crate::field::central_difference_probes(self.points, sdf.h);
        // ∂(1 − |g·a|/|g|)/∂g = −sgn(g·a)(a − n (n·a))/|g|.
        let pass = sdf.probe_pass(&probes, |_, g, _| {
            let g = Vec3::from(g);
            let (k, c, l) = nearest_axis(self.frame, g);
            if c < gate {
                return ([0.0; 3], 0.0);
            }
            let a = self.frame[k];
            let na = g.dot(a) / l;
            ((-scale * na.signum() * (a - g / l * na) / l).to_array(), 0.0)
        });
        let loss: f64 = pass
            .gradients
            .chunks(3)
            .map(|g| nearest_axis(self.frame, Vec3::from_slice(g)).1)
            .filter(|&c| c >= gate)
            .map(|c| (1.0 - c) as f64)
            .sum();
        PointGrads {
            loss: (loss / n as f64) as f32,
            positions: probes,
            d_feat: pass.d_feat,
            g_mlp: pass.g_mlp,
            count: n,
        }
    }
}

/// Training frames and pixels per frame (a grid) the frame is read from.
const FRAME_VIEWS: usize = 32;
const FRAME_GRID: [u32; 2] = [24, 18];
/// Normals within this angle (degrees) of a direction count for it.
const FRAME_WINDOW_DEG: f32 = 10.0;
/// Candidate directions tried for each axis (drawn evenly from the normals).
const FRAME_CANDIDATES: usize = 512;
/// The step of the prior's central differences, in its march steps (about four cells of
/// its grid): its surfaces are a few cells thick and mottled, and finer differences scatter
/// the normals of a plain wall over tens of degrees.
const FRAME_PROBE_STEPS: f32 = 8.0;
/// The least share of the normals each of the first two axes must gather.
const FRAME_MIN_SHARE: f32 = 0.05;

/// The room's frame read from `prior`: where each of a grid of rays of up to
/// [`FRAME_VIEWS`] training frames stops (the prior's opacity reaching ½, marched at its
/// own step inside `bbox`), the prior's normal −∇σ/|∇σ| by central differences
/// ([`FRAME_PROBE_STEPS`]); the first
/// axis is the direction the most normals lie within [`FRAME_WINDOW_DEG`] of (either
/// sign), refined to their mean; the second the same among directions orthogonal to it;
/// the third their cross product. `None` when either of the first two gathers less than
/// [`FRAME_MIN_SHARE`] of the normals (no planar structure to align with).
pub fn frame_from_prior(prior: &prior::Prior, sampler: &render::RaySampler, bbox: &render::Aabb32) -> Option<Frame> {
    let train = sampler.train_frames();
    let views: Vec<usize> =
        (0..train.len().min(FRAME_VIEWS)).map(|i| train[i * train.len() / FRAME_VIEWS.min(train.len())]).collect();
    let step = prior.step;
    let scale = prior.field.config.distance_scale;
    let normals: Vec<Vec3> = views
        .par_iter()
        .flat_map_iter(|&f| {
            let k = &sampler.scene().frames[f].intrinsics;
            let pixels: Vec<[u32; 2]> = (0..FRAME_GRID[1])
                .flat_map(|r| (0..FRAME_GRID[0]).map(move |c| [c, r]))
                .map(|[c, r]| {
                    [(2 * c + 1) * k.width / (2 * FRAME_GRID[0]), (2 * r + 1) * k.height / (2 * FRAME_GRID[1])]
                })
                .collect();
            let Ok(rays) = sampler.rays_at(f, &pixels) else { return Vec::new() };
            let mut out = Vec::new();
            for r in 0..rays.len() {
                let (o, d) = (Vec3::from(rays.origin(r)), Vec3::from(rays.direction(r)));
                let Some((t0, t1)) = render::ray_box(o.to_array(), d.to_array(), bbox) else { continue };
                let n = (((t1 - t0) / step).ceil() as usize).min(1 << 14);
                let pos: Vec<f32> = (0..n).flat_map(|i| (o + (t0 + (i as f32 + 0.5) * step) * d).to_array()).collect();
                let sigma = prior.density(&pos);
                let mut trans = 1.0f32;
                let Some(i) = sigma.iter().position(|s| {
                    trans *= (-s * step * scale).exp();
                    trans < 0.5
                }) else {
                    continue;
                };
                let p = o + (t0 + (i as f32 + 0.5) * step) * d;
                let h = FRAME_PROBE_STEPS * step;
                let probes: Vec<f32> = crate::field::central_difference_probes(&p.to_array(), h);
                let s = prior.density(&probes);
                let g = Vec3::new(s[0] - s[1], s[2] - s[3], s[4] - s[5]);
                if g.length() > 1e-6 {
                    out.push(-g.normalize());
                }
            }
            out
        })
        .collect();
    dominant_frame(&normals)
}

/// The frame of unit `normals` (see [`frame_from_prior`]).
fn dominant_frame(normals: &[Vec3]) -> Option<Frame> {
    let cos_w = FRAME_WINDOW_DEG.to_radians().cos();
    let need = (FRAME_MIN_SHARE * normals.len() as f32).ceil().max(1.0) as usize;
    let every = (normals.len() / FRAME_CANDIDATES).max(1);
    // The mean (sign-aligned to `c`) of the normals within the window of `c`, and their count.
    let gather = |c: Vec3| {
        let (mut sum, mut count) = (Vec3::ZERO, 0);
        for n in normals {
            let d = n.dot(c);
            if d.abs() >= cos_w {
                sum += d.signum() * *n;
                count += 1;
            }
        }
        (sum.normalize_or_zero(), count)
    };
    let best = |cands: &mut dyn Iterator<Item = Vec3>| {
        cands.map(|c| (c, gather(c).1)).max_by_key(|&(_, n)| n).filter(|&(_, n)| n >= need).map(|(c, _)| c)
    };
    let a1 = gather(best(&mut normals.iter().step_by(every).copied())?).0;
    let sin_w = FRAME_WINDOW_DEG.to_radians().sin();
    let ortho = |n: &Vec3| (n.dot(a1).abs() < sin_w).then(|| (*n - n.dot(a1) * a1).normalize_or_zero());
    let c2 = best(&mut normals.iter().step_by(every).filter_map(ortho))?;
    let m2 = gather(c2).0;
    let a2 = (m2 - m2.dot(a1) * a1).normalize_or_zero();
    (a2 != Vec3::ZERO).then(|| [a1, a2, a1.cross(a2)])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::losses::testing::{check_point_term, randomise_grid, tiny_room, trainer};

    /// The term's backward against finite differences in the hash-grid parameters and the
    /// SDF MLP's weights; and it is zero on an axis-aligned plane, positive on a tilted one
    /// within the gate, and zero beyond the gate.
    #[test]
    fn manhattan_backward_matches_finite_differences_and_the_gate_holds() {
        let scene = tiny_room();
        let mut t = trainer(&scene, |_| {});
        let mut rng = render::Rng::new(4);
        randomise_grid(&mut t, &mut rng);
        let pts: Vec<f32> = (0..48).map(|_| 1.6 * rng.uniform() - 0.8).collect();
        let h = 0.04;
        // A frame turned 20° about z and 5° about x.
        let turn = glam::Mat3::from_rotation_x(5f32.to_radians()) * glam::Mat3::from_rotation_z(20f32.to_radians());
        let frame = [turn * Vec3::X, turn * Vec3::Y, turn * Vec3::Z];
        check_point_term("manhattan", &t, h, |sdf| {
            let g = Manhattan { points: &pts, frame: &frame, weight: 0.7 }.evaluate(sdf);
            (0.7 * g.loss, g)
        });
        let sdf = SdfAt { field: &t.field, w: &t.field.sdf_mlp.effective_weights(), h };
        let g = Manhattan { points: &pts, frame: &frame, weight: 1.0 }.evaluate(&sdf);
        assert!(g.loss > 0.0 && g.count == 16, "a random field's normals are off the axes: {}", g.loss);

        let axes = [Vec3::X, Vec3::Y, Vec3::Z];
        assert_eq!(nearest_axis(&axes, Vec3::new(0.0, 0.0, -2.0)), (2, 1.0, 2.0));
        let tilt = |deg: f32| nearest_axis(&axes, Vec3::new(deg.to_radians().sin(), 0.0, deg.to_radians().cos()));
        let (k, c, _) = tilt(10.0);
        assert!(k == 2 && (c - 10f32.to_radians().cos()).abs() < 1e-6);
        assert!(tilt(40.0).1 < GATE_DEG.to_radians().cos(), "40° from every axis is beyond the gate");
    }

    /// The frame of a turned room's noisy normals is its own, and scattered normals give none.
    #[test]
    fn the_frame_is_the_rooms_and_noise_has_none() {
        let mut rng = render::Rng::new(8);
        let turn = glam::Mat3::from_rotation_y(0.1) * glam::Mat3::from_rotation_z(0.6);
        let mut normals = Vec::new();
        let jitter = |rng: &mut render::Rng| Vec3::new(rng.uniform() - 0.5, rng.uniform() - 0.5, rng.uniform() - 0.5);
        for i in 0..3000 {
            // Floor and ceiling (a third), four walls, and a fifth of scattered normals.
            let axis = [Vec3::Z, Vec3::X, Vec3::Y, -Vec3::X, -Vec3::Z][i % 5];
            let n = if i % 7 == 0 { jitter(&mut rng) } else { axis + 0.08 * jitter(&mut rng) };
            normals.push((turn * n).normalize());
        }
        let f = dominant_frame(&normals).expect("a room has a frame");
        for truth in [Vec3::X, Vec3::Y, Vec3::Z].map(|a| turn * a) {
            let best = f.iter().map(|a| a.dot(truth).abs()).fold(0.0f32, f32::max);
            assert!(best > 2f32.to_radians().cos(), "{truth} not in {f:?}");
        }
        assert!(f[0].dot(f[1]).abs() < 1e-5 && (f[2].length() - 1.0).abs() < 1e-5);
        let scattered: Vec<Vec3> = (0..3000).map(|_| jitter(&mut rng).normalize()).collect();
        assert!(dominant_frame(&scattered).is_none());
    }

    /// In training, the term acts at points of the plain rays alone: with a frame, a room's
    /// plain walls give it points and a loss; without one it is off.
    #[test]
    fn training_measures_it_on_plain_rays_with_a_frame_only() {
        let scene = crate::losses::testing::eight_view_room();
        let mut t = trainer(&scene, |c| c.batch_rays = 256);
        assert!(t.manhattan_frame.is_none(), "no prior, no frame");
        assert!((0..3).all(|_| t.train_step().unwrap().manhattan == 0.0));
        t.manhattan_frame = Some([Vec3::X, Vec3::Y, Vec3::Z]);
        let logs: Vec<f32> = (0..3).map(|_| t.train_step().unwrap().manhattan).collect();
        assert!(logs.iter().all(|l| *l > 0.0 && l.is_finite()), "{logs:?}");
    }
}
