//! What a trained prior says about the scene's shape, asked along the training cameras'
//! rays: how many of them it stops inside its box (a scene that fills every view — a room,
//! an object on a ground, a capture with a wall behind it — against an object seen in front
//! of a background), where it stops them (at the box's far side, where the box cuts a
//! ground or walls, against an object held inside it), and how sharply (a surface against
//! a haze spread along the ray). The pipeline uses them to choose how the surface stage
//! starts and how far it trusts the prior's geometry.

use crate::frozen::{Prior, Segment};
use engine::encodings::Rng;
use glam::DVec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How one ray's accumulated opacity 1 − T(t) grows, marched at the prior's step from where
/// the ray enters the prior's box to where it leaves: its total, and the parameters where it
/// first reaches 0.1, 0.5 and 0.9 (`None` where it never does).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpacityProfile {
    pub opacity: f32,
    pub t10: Option<f32>,
    pub t50: Option<f32>,
    pub t90: Option<f32>,
}

impl OpacityProfile {
    /// Distance over which the opacity rises from 0.1 to 0.9: a few steps for an opaque
    /// surface, much of the ray for a haze. `None` for a ray that never reaches 0.9.
    pub fn rise(&self) -> Option<f32> {
        Some(self.t90? - self.t10?)
    }
}

impl Prior {
    /// The opacity profile of each segment (normalised frame), density only.
    pub fn opacity_profiles(&self, segments: &[Segment]) -> Vec<OpacityProfile> {
        let scale = self.field.config.distance_scale;
        segments
            .par_iter()
            .map(|s| {
                let mut out = OpacityProfile { opacity: 0.0, t10: None, t50: None, t90: None };
                let (sigma, dt) = self.densities_along(s);
                let mut optical = 0.0f32;
                for (i, sg) in sigma.iter().enumerate() {
                    optical += sg.max(0.0) * dt * scale;
                    let o = 1.0 - (-optical).exp();
                    let t = s.t0 + (i as f32 + 1.0) * dt;
                    for (level, slot) in [(0.1, &mut out.t10), (0.5, &mut out.t50), (0.9, &mut out.t90)] {
                        if slot.is_none() && o >= level {
                            *slot = Some(t);
                        }
                    }
                }
                out.opacity = 1.0 - (-optical).exp();
                out
            })
            .collect()
    }
}

/// Whether `segment`'s opacity, reaching ½ at `t50`, does so near the face of `bbox` the
/// segment leaves through: within [`Survey::FACE_DISTANCE`] of the diagonal of that face's
/// plane (at most a quarter of the box's extent across it, for a flat box). Only the exit
/// face counts: an object filling a box fitted to it stops rays at the faces they enter
/// by; a ground or a wall the box cuts stops them at the far side.
fn stops_at_exit_face(bbox: &geom::Aabb, segment: &Segment, t50: f32) -> bool {
    let o = glam::Vec3::from(segment.origin).as_dvec3();
    let d = glam::Vec3::from(segment.direction).as_dvec3();
    let (exit, stop) = (o + segment.t1 as f64 * d, o + t50 as f64 * d);
    // The exit face: the plane the exit point lies nearest, on the side the ray heads to.
    let (mut axis, mut gap, mut plane) = (0, f64::INFINITY, 0.0);
    for a in 0..3 {
        let p = if d[a] >= 0.0 { bbox.max[a] } else { bbox.min[a] };
        if (exit[a] - p).abs() < gap {
            (axis, gap, plane) = (a, (exit[a] - p).abs(), p);
        }
    }
    let near = (Survey::FACE_DISTANCE * bbox.diagonal()).min(0.25 * bbox.extent()[axis]);
    (stop[axis] - plane).abs() < near
}

/// The prior's answer over a sample of training rays.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Survey {
    /// Rays asked (through random pixels of the training views).
    pub rays: usize,
    /// Fraction of them the prior stops (accumulated opacity ≥ ½ inside its box).
    pub coverage: f64,
    /// Fraction of them whose opacity reaches 0.9 inside the box.
    pub opaque: f64,
    /// Median distance, as a fraction of the prior box's diagonal, over which the opacity of
    /// a ray that reaches 0.9 rises from 0.1 to 0.9; `None` unless enough rays reach 0.9
    /// for it to speak for the scene ([`Survey::MIN_OPAQUE_RAYS`], and a quarter of the
    /// stopped ones).
    pub rise: Option<f64>,
    /// Fraction of the stopped rays whose opacity reaches ½ within
    /// [`Survey::FACE_DISTANCE`] of the box face they leave through: the scene's geometry
    /// runs on to the box's far side (a ground or walls the box cuts through), against an
    /// object held inside it. Does not depend on how much background the prior leaves
    /// unstopped.
    #[serde(default)]
    pub at_faces: f64,
}

impl Survey {
    /// Rays stopped at least this often: nothing of a background shows, so the scene
    /// surrounds or underlies the cameras.
    pub const FILLS_VIEW: f64 = 0.9;
    /// Stopped rays at the box's faces at least this often ([`Survey::at_faces`]): the
    /// scene runs on past the box (a ground, walls), whatever shows of a background.
    pub const AT_FACES: f64 = 0.5;
    /// A median rise below this is a surface; above it, a haze. Priors trained with depth,
    /// priors of textured scenes and of a real capture rise well below it, the photometric
    /// priors of plain rooms well above (docs/experiments/2026-12-16-prior-survey.md).
    pub const SHARP: f64 = 0.10;
    /// Rays reaching opacity 0.9 needed before their rise is reported.
    pub const MIN_OPAQUE_RAYS: usize = 32;
    /// Stopped rays needed before where they stop is taken to speak for the scene.
    pub const MIN_STOPPED_RAYS: usize = 32;
    /// Distance from the box's exit face, as a fraction of its diagonal, under which a
    /// stopped ray counts as stopped at the box's edge ([`Survey::at_faces`]).
    pub const FACE_DISTANCE: f64 = 0.02;

    /// Rays stopped at least this often: a closed scene (a room), every ray ending on an
    /// opaque surface.
    pub const CLOSED: f64 = 0.99;

    /// True when the prior stops essentially every training ray inside its box, as in a
    /// room seen from inside; a capture with open views falls short of it.
    pub fn closed(&self) -> bool {
        self.coverage >= Self::CLOSED
    }

    /// True when the prior stops nearly every training ray inside its box.
    pub fn fills_view(&self) -> bool {
        self.coverage >= Self::FILLS_VIEW
    }

    /// True when most of the rays the prior stops (and enough of them to say so) stop at
    /// the box's faces: the box cuts through the scene's geometry, which a sphere held
    /// inside it cannot reach.
    pub fn runs_to_faces(&self) -> bool {
        let stopped = (self.coverage * self.rays as f64).round();
        stopped >= Self::MIN_STOPPED_RAYS as f64 && self.at_faces >= Self::AT_FACES
    }

    /// True when the scene surrounds or underlies the cameras rather than standing before
    /// a background: it fills the view ([`Survey::fills_view`]) or runs to the box's faces
    /// ([`Survey::runs_to_faces`]). The second holds where a learned background lets the
    /// rays through a sky leave the box, so fewer are stopped.
    pub fn scene_around_cameras(&self) -> bool {
        self.fills_view() || self.runs_to_faces()
    }

    /// True when the rays the prior stops, it stops within a short distance.
    pub fn sharp(&self) -> bool {
        self.rise.is_some_and(|r| r.is_finite() && r < Self::SHARP)
    }
}

impl std::fmt::Display for Survey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} training rays: {:.1} % stopped inside the box ({:.1} % of them at the face they leave it by), ",
            self.rays,
            100.0 * self.coverage,
            100.0 * self.at_faces
        )?;
        match self.rise {
            Some(r) => write!(f, "opacity rising 0.1 → 0.9 over {:.1} % of its diagonal (median)", 100.0 * r),
            None => write!(f, "too few reaching opacity 0.9 ({:.1} %) to measure how sharply", 100.0 * self.opaque),
        }
    }
}

/// Bytes [`survey`] holds per ray at its peak: the ray's segment, its opacity profile and
/// its rise.
pub const BYTES_PER_RAY: u64 =
    (std::mem::size_of::<Segment>() + std::mem::size_of::<OpacityProfile>() + std::mem::size_of::<f32>()) as u64;

/// Peak bytes of a survey along `rays` rays; `None` beyond `u64`.
pub fn bytes_for_rays(rays: usize) -> Option<u64> {
    (rays as u64).checked_mul(BYTES_PER_RAY)
}

/// Asks `prior` along `rays` random training rays of `scene` (the held-out views excluded),
/// mapped into the prior's frame by the normalisation stored with it (so the answer does
/// not depend on how the scene was loaded). `None` when the scene has no training view.
pub fn survey(prior: &Prior, scene: &data::Scene, rays: usize, seed: u64) -> Option<Survey> {
    let views: Vec<(geom::Intrinsics, geom::Pose)> = (0..scene.frames.len())
        .filter(|i| !scene.heldout.contains(i))
        .map(|i| (scene.frames[i].intrinsics, scene.frames[i].pose))
        .collect();
    survey_views(prior, &views, rays, seed)
}

/// Asks `prior` along `rays` rays through random pixels of `views` (world frame, mapped into
/// the prior's frame by its stored normalisation). A ray that misses the prior's box counts
/// as not stopped. `None` without views or rays.
pub fn survey_views(prior: &Prior, views: &[(geom::Intrinsics, geom::Pose)], rays: usize, seed: u64) -> Option<Survey> {
    if views.is_empty() || rays == 0 {
        return None;
    }
    let bbox = prior.field.bbox;
    let mut rng = Rng::new(seed ^ 0x5u64);
    let mut segments = Vec::with_capacity(rays);
    for _ in 0..rays {
        let (k, pose) = &views[(rng.next_u64() % views.len() as u64) as usize];
        let px = glam::DVec2::new(rng.uniform() as f64 * k.width as f64, rng.uniform() as f64 * k.height as f64);
        let ray = geom::pixel_ray(k, pose, px);
        // A similarity without rotation: directions keep their meaning, lengths scale.
        let o = prior.normalization.to_normalized(ray.origin);
        let d: DVec3 = ray.direction;
        if let Some((t0, t1)) = bbox.intersect_ray(o, d).filter(|(t0, t1)| t1 > t0) {
            segments.push(Segment {
                origin: o.as_vec3().to_array(),
                direction: d.as_vec3().to_array(),
                t0: t0 as f32,
                t1: t1 as f32,
            });
        }
    }
    let profiles = prior.opacity_profiles(&segments);
    let stopped = profiles.iter().filter(|p| p.opacity >= 0.5).count();
    let at_faces = segments
        .iter()
        .zip(&profiles)
        .filter(|(s, p)| p.t50.is_some_and(|t50| stops_at_exit_face(&bbox, s, t50)))
        .count();
    let mut rises: Vec<f32> = profiles.iter().filter_map(OpacityProfile::rise).collect();
    rises.sort_by(f32::total_cmp);
    let n = rises.len();
    let rise =
        (n >= Survey::MIN_OPAQUE_RAYS.max(stopped / 4)).then(|| rises[n / 2] as f64 / bbox.diagonal().max(1e-12));
    Some(Survey {
        rays,
        coverage: stopped as f64 / rays as f64,
        opaque: n as f64 / rays as f64,
        rise,
        at_faces: at_faces as f64 / stopped.max(1) as f64,
    })
}
