//! Sweep points: surface points found by the plane sweep through the training photographs
//! (`prior::stereo`, the sweep the indoor prior carves with, here with its library
//! defaults: least score 0.7, rivals beyond 0.1), held on the SDF's zero level. It is the
//! explicit SDF supervision at sparse points of Geo-NeuS (NeurIPS 2022), there with
//! structure-from-motion points. Here the points come from the photographs and the
//! cameras alone.
//!
//! Why: where the prior paints an object onto the wall behind it (plain faces, which
//! neither its colour loss nor the photographs' colour in the surface stage resolve), the
//! sweep still answers at the object's textured edges and corners, at the right depth.
//! Holding the SDF's zero level there puts those edges in place, and the eikonal term and
//! the photographs fill in between. L_σ, though, holds the space the prior calls empty
//! empty, the object's volume included; `override_cell` releases it where a point lies.
//!
//! The loss at each drawn point p is `max(0, |f(p)| − margin)`, a mean over the points
//! drawn per step, weighted by `weight`. The dead band leaves the fine placement to the
//! photographs, since the sweep's depths carry an error of about a centimetre. The L1 keeps
//! the pull of a wrong answer bounded: on the default room 5–21 % of a frame's answers lie
//! more than 0.03 from the truth, most of them in front of a plain wall seen at a grazing
//! angle.

use data::Scene;
use render::RaySampler;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SweepPointsConfig {
    /// Weight of the term (0: off, and no sweep is run).
    pub weight: f32,
    /// Pixels swept per training frame, on a regular grid.
    pub pixels_per_frame: usize,
    /// Points drawn per step.
    pub batch: usize,
    /// Dead band of |f| (normalised units).
    pub margin: f32,
    /// The sweep's least convincing score (NCC) and its rival window (normalised units;
    /// the prior's defaults, 0.7 and twice its 0.05 margin; its indoor preset carves with
    /// 0.8 and 0.15).
    pub min_ncc: f32,
    pub window: f32,
    /// A point is kept only when the sweep from its frame's first source view, at the
    /// pixel it projects to, answers within this distance of it (normalised units; 0: no
    /// check, the default). A single sweep answers a plain wall seen at a grazing angle in
    /// front of it; seen from the other view the same wall is less foreshortened. On the
    /// small test room it raises the share of right answers from 70 % to 90 %, but it keeps
    /// less than half of them, and on the default room it loses the furniture's edges
    /// (objects F 0.506 → 0.433 at weight 1, BENCHMARKS.md).
    pub cross_check: f32,
    /// A point is kept only when the cell of side `support_cell` (normalised units) it lies
    /// in holds answers from at least this many frames (1: every answer kept, the
    /// default). A true surface is answered from every frame that sees it; a wrong answer
    /// lands in free space, where the other frames' wrong answers rarely fall in the same
    /// cell.
    pub min_frames: usize,
    pub support_cell: f32,
    /// Whether `override_cell` releases L_σ only around the points `min_frames` keeps
    /// (true, the default) or around every answer (false: the filter then decides only
    /// which points are held on the zero level).
    pub support_override: bool,
    /// Where the prior calls a sample empty but a sweep point lies in the sample's cell of
    /// this size (normalised units; 0: off), L_σ leaves the sample unsupervised: the sweep
    /// has seen a surface there that the prior missed, and L_σ would hold it empty. On the
    /// default room this is what lets the boxes in: objects F 0.506 → 0.684 (BENCHMARKS.md).
    pub override_cell: f32,
    /// Fraction of the run from which it applies.
    pub from: f64,
}

impl Default for SweepPointsConfig {
    fn default() -> Self {
        SweepPointsConfig {
            weight: 0.0,
            pixels_per_frame: 4096,
            batch: 512,
            margin: 0.004,
            min_ncc: 0.7,
            window: 0.1,
            cross_check: 0.0,
            min_frames: 1,
            support_cell: 0.02,
            support_override: true,
            override_cell: 0.03,
            from: 0.0,
        }
    }
}

impl SweepPointsConfig {
    pub fn validate(&self) -> Result<(), String> {
        let ok = self.weight >= 0.0
            && self.pixels_per_frame >= 1
            && self.batch >= 1
            && self.margin >= 0.0
            && self.window > 0.0
            && self.cross_check >= 0.0
            && self.min_frames >= 1
            && self.support_cell > 0.0
            && self.override_cell >= 0.0
            && (0.0..=1.0).contains(&self.from);
        ok.then_some(()).ok_or_else(|| {
            "sweep_points: weight, margin, cross_check and override_cell ≥ 0, pixels_per_frame, batch and min_frames ≥ 1, \
             window and support_cell > 0, from a fraction of the run (0–1)"
                .into()
        })
    }
}

/// The points (normalised frame, n × 3) where the sweep answers, over a regular grid of
/// about `pixels_per_frame` pixels of every training frame, inside `bbox`, and (with
/// `cross_check` > 0) where the sweep from the frame's first source view agrees, and
/// (with `min_frames` > 1) where enough frames answer in the point's cell.
///
/// Returns the points to hold and the points whose cells `override_cell` releases (the
/// same unless `support_override` is false).
pub fn sweep_points(
    scene: &Scene,
    sampler: &RaySampler,
    cfg: &SweepPointsConfig,
    bbox: &render::Aabb32,
) -> Result<(Vec<f32>, Vec<f32>), render::RenderError> {
    let all = sweep_hits(scene, sampler, cfg, bbox)?;
    let flat = |h: &[Hit]| h.iter().flat_map(|h| h.point).collect::<Vec<f32>>();
    let held = flat(&supported(&all, cfg.support_cell, cfg.min_frames));
    let released = if cfg.support_override { held.clone() } else { flat(&all) };
    Ok((held, released))
}

/// One answer of the sweep: the frame and pixel swept, the ray parameter and the point
/// (the first three are for the tests' comparison with the truth).
#[derive(Debug, Clone, Copy)]
#[cfg_attr(not(test), allow(dead_code))]
struct Hit {
    frame: usize,
    pixel: [u32; 2],
    t: f32,
    point: [f32; 3],
}

fn sweep_hits(
    scene: &Scene,
    sampler: &RaySampler,
    cfg: &SweepPointsConfig,
    bbox: &render::Aabb32,
) -> Result<Vec<Hit>, render::RenderError> {
    use rayon::prelude::*;
    let stereo = prior::stereo::Stereo::new(scene, cfg.min_ncc, cfg.window);
    let per_frame: Vec<Result<Vec<Hit>, render::RenderError>> = sampler
        .train_frames()
        .par_iter()
        .map(|&f| {
            let k = &scene.frames[f].intrinsics;
            let stride = ((k.width as f64 * k.height as f64 / cfg.pixels_per_frame as f64).sqrt().max(1.0)) as u32;
            let pixels: Vec<[u32; 2]> = (stride / 2..k.height)
                .step_by(stride as usize)
                .flat_map(|row| (stride / 2..k.width).step_by(stride as usize).map(move |col| [col, row]))
                .collect();
            let rays = sampler.rays_at(f, &pixels)?;
            let mut pts = Vec::new();
            for r in 0..rays.len() {
                let (o, d) = (rays.origin(r), rays.direction(r));
                let Some((t, p)) = sweep_point(&stereo, bbox, f, rays.pixels[r], o, d) else { continue };
                if cfg.cross_check > 0.0 && !confirmed(scene, sampler, &stereo, bbox, f, p, cfg.cross_check)? {
                    continue;
                }
                pts.push(Hit { frame: f, pixel: rays.pixels[r], t, point: p });
            }
            Ok(pts)
        })
        .collect();
    Ok(per_frame.into_iter().collect::<Result<Vec<_>, _>>()?.concat())
}

/// The hits whose cell of side `cell` holds hits from at least `min_frames` frames.
fn supported(hits: &[Hit], cell: f32, min_frames: usize) -> Vec<Hit> {
    if min_frames <= 1 {
        return hits.to_vec();
    }
    let key = |p: &[f32; 3]| p.map(|v| (v / cell).floor() as i32);
    let mut frames: std::collections::HashMap<[i32; 3], Vec<usize>> = Default::default();
    for h in hits {
        let f = frames.entry(key(&h.point)).or_default();
        if !f.contains(&h.frame) {
            f.push(h.frame);
        }
    }
    hits.iter().filter(|h| frames[&key(&h.point)].len() >= min_frames).copied().collect()
}

/// The ray parameter and point the sweep finds along the ray `o + t·d` of pixel `px` of frame `f`.
fn sweep_point(
    stereo: &prior::stereo::Stereo,
    bbox: &render::Aabb32,
    f: usize,
    px: [u32; 2],
    o: [f32; 3],
    d: [f32; 3],
) -> Option<(f32, [f32; 3])> {
    let (_, t_far) = render::ray_box(o, d, bbox)?;
    let t = stereo.depth(f, px, o, d, t_far)?;
    Some((t, [0, 1, 2].map(|a| o[a] + t * d[a])))
}

/// Whether the sweep from frame `f`'s first source view, at the pixel that point `p`
/// (normalised frame) projects to, answers within `tolerance` of `p`.
fn confirmed(
    scene: &Scene,
    sampler: &RaySampler,
    stereo: &prior::stereo::Stereo,
    bbox: &render::Aabb32,
    f: usize,
    p: [f32; 3],
    tolerance: f32,
) -> Result<bool, render::RenderError> {
    let Some(&j) = stereo.sources(f).first() else { return Ok(false) };
    let frame = &scene.frames[j];
    let world = scene.normalization.to_world(glam::DVec3::from(p.map(f64::from)));
    let Some((px, _)) = crate::multiview::project(&frame.intrinsics, &frame.pose, world) else { return Ok(false) };
    let ray = sampler.rays_at(j, &[[px.x.floor() as u32, px.y.floor() as u32]])?;
    let Some((_, q)) = sweep_point(stereo, bbox, j, ray.pixels[0], ray.origin(0), ray.direction(0)) else {
        return Ok(false);
    };
    let dist = (0..3).map(|a| (p[a] - q[a]) * (p[a] - q[a])).sum::<f32>().sqrt();
    Ok(dist <= tolerance)
}

/// The cells of side `cell` (normalised units) holding at least one of `points` (n × 3).
#[derive(Debug, Clone, Default)]
pub struct Cells {
    cell: f32,
    occupied: std::collections::HashSet<[i32; 3]>,
}

impl Cells {
    pub fn new(points: &[f32], cell: f32) -> Self {
        let mut c = Cells { cell, occupied: Default::default() };
        if cell > 0.0 {
            c.occupied = points.chunks_exact(3).map(|p| c.key(p)).collect();
        }
        c
    }

    fn key(&self, p: &[f32]) -> [i32; 3] {
        [0, 1, 2].map(|a| (p[a] / self.cell).floor() as i32)
    }

    /// Whether point `p`'s cell holds a point (false when the cell size is 0).
    pub fn contains(&self, p: &[f32]) -> bool {
        self.cell > 0.0 && self.occupied.contains(&self.key(p))
    }
}

/// The loss `max(0, |f| − margin)` of each SDF value and its derivative ∂/∂f.
pub fn banded_l1(f: f32, margin: f32) -> (f32, f32) {
    let e = f.abs() - margin;
    if e > 0.0 {
        (e, f.signum())
    } else {
        (0.0, 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn banded_l1_is_zero_inside_the_band_and_matches_finite_differences_outside() {
        assert_eq!(banded_l1(0.003, 0.004), (0.0, 0.0));
        assert_eq!(banded_l1(-0.003, 0.004), (0.0, 0.0));
        for f in [0.02f32, -0.05, 0.3, -0.011] {
            let (l, d) = banded_l1(f, 0.004);
            assert!((l - (f.abs() - 0.004)).abs() < 1e-7);
            let h = 1e-3;
            let fd = (banded_l1(f + h, 0.004).0 - banded_l1(f - h, 0.004).0) / (2.0 * h);
            assert!((fd - d).abs() < 1e-3, "f {f}: analytic {d}, central difference {fd}");
        }
    }

    /// On a small built-in room, against its metric depth: most answers lie within 0.03
    /// of the truth, and the cross-check and the frames' support each keep a larger share
    /// of right ones (measured: 70 % of 5,156 without, 90 % of 953 with the cross-check,
    /// 86 % of 1,631 and 93 % of 391 in cells answered from ≥ 2 and ≥ 3 frames).
    #[test]
    fn sweep_points_lie_on_the_true_surfaces_and_the_cross_check_removes_wrong_ones() {
        let mut sc = synth::SynthConfig::room();
        sc.views = 24;
        sc.width = 128;
        sc.height = 96;
        let scene = synth::generate(&sc).to_scene();
        let sampler = RaySampler::new(&scene).unwrap();
        let bbox = render::Aabb32::from_aabb(&scene.normalization.box_to_normalized(&scene.bounds));
        let sweep = |cross_check: f32| {
            let cfg = SweepPointsConfig { pixels_per_frame: 1500, cross_check, ..Default::default() };
            sweep_hits(&scene, &sampler, &cfg, &bbox).unwrap()
        };
        let share_right = |hits: &[Hit]| {
            let right = hits
                .iter()
                .filter(|h| {
                    let ray = sampler.rays_at(h.frame, &[h.pixel]).unwrap();
                    let truth = sampler.metric_depth_targets(&ray, 1)[0].unwrap();
                    (h.t - truth).abs() <= 0.03
                })
                .count();
            (hits.len(), right as f64 / hits.len().max(1) as f64)
        };
        let (all, checked) = (sweep(0.0), sweep(0.02));
        let support = SweepPointsConfig::default().support_cell;
        let (n_all, right_all) = share_right(&all);
        let (n_checked, right_checked) = share_right(&checked);
        println!("no check: {n_all} points, {right_all:.3} right; checked: {n_checked}, {right_checked:.3}");
        let (n_2, right_2) = share_right(&supported(&all, support, 2));
        let (n_3, right_3) = share_right(&supported(&all, support, 3));
        println!("cells answered from ≥ 2 frames: {n_2} points, {right_2:.3} right; ≥ 3: {n_3}, {right_3:.3}");
        assert!(n_all > n_2 && n_2 > n_3 && n_3 > 200, "{n_all} {n_2} {n_3}");
        assert!(right_2 > 0.8 && right_3 > right_2, "{right_2} {right_3}");
        assert!(n_all > 1000 && n_checked > 500 && n_checked < n_all);
        assert!(right_all > 0.6, "{right_all}");
        assert!(right_checked > 0.85, "{right_checked}");
        assert!(right_checked > right_all, "{right_checked} vs {right_all}");
    }

    #[test]
    fn support_keeps_cells_answered_from_enough_frames() {
        let hit = |frame: usize, point: [f32; 3]| Hit { frame, pixel: [0, 0], t: 0.0, point };
        // Cell (0, 0, 0) of side 0.1: frames 1, 1, 2; cell (5, 0, 0): frame 3 alone; cell
        // (0, 5, 0): frame 4 twice.
        let hits = vec![
            hit(1, [0.01, 0.01, 0.01]),
            hit(1, [0.05, 0.02, 0.03]),
            hit(2, [0.09, 0.09, 0.09]),
            hit(3, [0.51, 0.0, 0.0]),
            hit(4, [0.0, 0.52, 0.0]),
            hit(4, [0.0, 0.55, 0.0]),
        ];
        let frames = |h: Vec<Hit>| h.iter().map(|h| h.frame).collect::<Vec<_>>();
        assert_eq!(frames(supported(&hits, 0.1, 1)), [1, 1, 2, 3, 4, 4]);
        assert_eq!(frames(supported(&hits, 0.1, 2)), [1, 1, 2], "one frame twice is not support");
        assert!(supported(&hits, 0.1, 3).is_empty());
    }

    #[test]
    fn cells_hold_their_points_only() {
        let c = Cells::new(&[0.01, 0.01, 0.01, -0.05, 0.2, 0.3], 0.04);
        assert!(c.contains(&[0.03, 0.0, 0.039]));
        assert!(!c.contains(&[0.041, 0.0, 0.0]));
        assert!(!c.contains(&[-0.01, 0.01, 0.01]));
        assert!(c.contains(&[-0.07, 0.21, 0.31]));
        assert!(!Cells::new(&[0.01, 0.01, 0.01], 0.0).contains(&[0.01, 0.01, 0.01]));
    }

    #[test]
    fn validate_rejects_bad_values() {
        assert!(SweepPointsConfig::default().validate().is_ok());
        for bad in [
            SweepPointsConfig { weight: -1.0, ..Default::default() },
            SweepPointsConfig { batch: 0, ..Default::default() },
            SweepPointsConfig { from: 1.5, ..Default::default() },
            SweepPointsConfig { window: 0.0, ..Default::default() },
            SweepPointsConfig { min_frames: 0, ..Default::default() },
            SweepPointsConfig { support_cell: 0.0, ..Default::default() },
        ] {
            assert!(bad.validate().is_err());
        }
    }
}
