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
//! the pull of a wrong answer bounded: some of a frame's answers lie well off the truth,
//! most of them in front of a plain wall seen at a grazing angle.

use data::Scene;
use render::RaySampler;
use serde::{Deserialize, Serialize};

/// Pixels swept per training frame, on a regular grid.
pub const PIXELS_PER_FRAME: usize = 4096;
/// The sweep's rival window (normalised units): twice the prior's default 0.05 margin.
pub const WINDOW: f32 = 0.1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SweepPointsConfig {
    /// Weight of the term (0: off, and no sweep is run).
    pub weight: f32,
    /// Points drawn per step.
    pub batch: usize,
    /// Dead band of |f| (normalised units).
    pub margin: f32,
    /// The sweep's least convincing score (NCC; the prior's default 0.7, its indoor preset
    /// carves with 0.8).
    pub min_ncc: f32,
    /// Where the prior calls a sample empty but a sweep point lies in the sample's cell of
    /// this size (normalised units; 0: off), L_σ leaves the sample unsupervised: the sweep
    /// has seen a surface there that the prior missed, and L_σ would hold it empty. This is
    /// what lets in objects the prior calls empty space
    /// (docs/experiments/2026-12-21-sweep-points.md).
    pub override_cell: f32,
    /// Fraction of the run from which it applies.
    pub from: f64,
}

impl Default for SweepPointsConfig {
    fn default() -> Self {
        SweepPointsConfig { weight: 0.0, batch: 512, margin: 0.004, min_ncc: 0.7, override_cell: 0.03, from: 0.0 }
    }
}

impl SweepPointsConfig {
    pub fn validate(&self) -> Result<(), String> {
        let ok = self.weight >= 0.0
            && self.batch >= 1
            && self.margin >= 0.0
            && (-1.0..=1.0).contains(&self.min_ncc)
            && self.override_cell >= 0.0
            && (0.0..=1.0).contains(&self.from);
        ok.then_some(()).ok_or_else(|| {
            "sweep_points: weight, margin and override_cell ≥ 0, batch ≥ 1, min_ncc a correlation (−1–1), from a \
             fraction of the run (0–1)"
                .into()
        })
    }
}

/// The points (normalised frame, n × 3) where the sweep answers, over a regular grid of
/// about [`PIXELS_PER_FRAME`] pixels of every training frame, inside `bbox`.
pub fn sweep_points(
    scene: &Scene,
    sampler: &RaySampler,
    cfg: &SweepPointsConfig,
    bbox: &render::Aabb32,
) -> Result<Vec<f32>, render::RenderError> {
    Ok(sweep_hits(scene, sampler, cfg, bbox, PIXELS_PER_FRAME)?.iter().flat_map(|h| h.point).collect())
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
    pixels_per_frame: usize,
) -> Result<Vec<Hit>, render::RenderError> {
    use rayon::prelude::*;
    let stereo = prior::stereo::Stereo::new(scene, cfg.min_ncc, WINDOW);
    let per_frame: Vec<Result<Vec<Hit>, render::RenderError>> = sampler
        .train_frames()
        .par_iter()
        .map(|&f| {
            let k = &scene.frames[f].intrinsics;
            let stride = ((k.width as f64 * k.height as f64 / pixels_per_frame as f64).sqrt().max(1.0)) as u32;
            let pixels: Vec<[u32; 2]> = (stride / 2..k.height)
                .step_by(stride as usize)
                .flat_map(|row| (stride / 2..k.width).step_by(stride as usize).map(move |col| [col, row]))
                .collect();
            let rays = sampler.rays_at(f, &pixels)?;
            let mut pts = Vec::new();
            for r in 0..rays.len() {
                let (o, d) = (rays.origin(r), rays.direction(r));
                let Some((t, p)) = sweep_point(&stereo, bbox, f, rays.pixels[r], o, d) else { continue };
                pts.push(Hit { frame: f, pixel: rays.pixels[r], t, point: p });
            }
            Ok(pts)
        })
        .collect();
    Ok(per_frame.into_iter().collect::<Result<Vec<_>, _>>()?.concat())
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

    /// On a small built-in room, against its metric depth: most answers (more than 60 % of
    /// over 1,000) lie within 0.03 of the truth.
    #[test]
    fn sweep_points_lie_on_the_true_surfaces() {
        let mut sc = synth::SynthConfig::room();
        sc.views = 24;
        sc.width = 128;
        sc.height = 96;
        let scene = synth::generate(&sc).to_scene();
        let sampler = RaySampler::new(&scene).unwrap();
        let bbox = render::Aabb32::from_aabb(&scene.normalization.box_to_normalized(&scene.bounds));
        let hits = sweep_hits(&scene, &sampler, &SweepPointsConfig::default(), &bbox, 1500).unwrap();
        let right = hits
            .iter()
            .filter(|h| {
                let ray = sampler.rays_at(h.frame, &[h.pixel]).unwrap();
                let truth = sampler.metric_depth_targets(&ray, 1)[0].unwrap();
                (h.t - truth).abs() <= 0.03
            })
            .count();
        let share = right as f64 / hits.len().max(1) as f64;
        println!("{} points, {share:.3} right", hits.len());
        assert!(hits.len() > 1000 && share > 0.6, "{} points, {share} right", hits.len());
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
            SweepPointsConfig { min_ncc: 2.0, ..Default::default() },
            SweepPointsConfig { override_cell: -0.1, ..Default::default() },
        ] {
            assert!(bad.validate().is_err());
        }
    }
}
