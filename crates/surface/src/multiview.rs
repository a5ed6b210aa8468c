//! Multi-view consistency (paper §3.2, Eq. 5–6): where a reference ray first crosses the
//! surface, which nearby views see that point, and the rays from those views that join
//! the batch.
//!
//! * [`first_crossing`]: the first sign change of the SDF samples along a ray (free space
//!   positive, in rooms and around objects alike), refined by the Illinois variant of
//!   regula falsi (secant steps that keep the root bracketed).
//! * [`SourceViews`]: K nearby source views per frame, by camera distance and angle.
//! * [`Check`]: visibility of a point from a source view. The paper's check renders the
//!   frozen prior locally, in `[d* − Δ, d* + Δ]` along the source ray, and compares that
//!   colour with the source pixel's (the prior's colour is view-dependent, so it predicts
//!   what the source camera sees there, and an occluder shows up as a different colour);
//!   the two reference checks compare the reference pixel's colour with the source
//!   pixel's (as MVS does), or a patch's normalised cross-correlation (as Geo-NeuS does).
//!   [`Check::prior_transmittance`] asks the prior's geometry instead: how much of p* the
//!   prior's density between the source camera and p* − Δ lets through.
//! * [`evaluate_visibility`]: precision, recall and accuracy of "visible" for these
//!   checks against the truth from a scene's depth maps (the paper's Fig. 5).
//!
//! Colours are compared by the mean absolute difference over R, G, B in [0, 1].

use data::Scene;
use engine::encodings::Rng;
use geom::{Intrinsics, Pose};
use glam::{DVec2, DVec3};
use rayon::prelude::*;
use serde::Serialize;

/// Samples M of the prior's local rendering in the visibility check (paper: 64).
pub const SAMPLES: usize = 64;

/// The first crossing from positive to non-positive values along a ray, given the SDF
/// `vals` at increasing distances `ts`, refined with `f` (the SDF at a distance) until
/// the bracket is shorter than `tol` or `iters` evaluations are spent. `None` when the
/// samples never change sign.
pub fn first_crossing<F: Fn(f32) -> f32>(ts: &[f32], vals: &[f32], f: F, iters: usize, tol: f32) -> Option<f32> {
    first_crossings(&[(ts, vals)], |q| q.iter().map(|&(_, t)| f(t)).collect(), iters, tol)[0]
}

/// [`first_crossing`] for many rays at once: `f` gets (ray, distance) queries and returns
/// the SDF at each, so one refinement step is one batched evaluation.
pub fn first_crossings<F: Fn(&[(usize, f32)]) -> Vec<f32>>(
    rays: &[(&[f32], &[f32])],
    f: F,
    iters: usize,
    tol: f32,
) -> Vec<Option<f32>> {
    // Bracket [a, b] with f(a) > 0 ≥ f(b), and which end moved last (Illinois).
    struct Br {
        a: f32,
        b: f32,
        fa: f32,
        fb: f32,
        side: i8,
        done: Option<f32>,
    }
    let mut br: Vec<Option<Br>> = rays
        .iter()
        .map(|(ts, vals)| {
            let i = (0..ts.len().min(vals.len()).saturating_sub(1)).find(|&i| vals[i] > 0.0 && vals[i + 1] <= 0.0)?;
            let done = (vals[i + 1] == 0.0).then_some(ts[i + 1]);
            Some(Br { a: ts[i], b: ts[i + 1], fa: vals[i], fb: vals[i + 1], side: 0, done })
        })
        .collect();
    let secant = |b: &Br| {
        let t = (b.a * b.fb - b.b * b.fa) / (b.fb - b.fa);
        if t.is_finite() && t > b.a.min(b.b) && t < b.a.max(b.b) {
            t
        } else {
            0.5 * (b.a + b.b)
        }
    };
    for _ in 0..iters {
        let open: Vec<(usize, f32)> = br
            .iter()
            .enumerate()
            .filter_map(|(r, b)| {
                b.as_ref().filter(|b| b.done.is_none() && (b.b - b.a).abs() > tol).map(|b| (r, secant(b)))
            })
            .collect();
        if open.is_empty() {
            break;
        }
        let vals = f(&open);
        for (&(r, t), &ft) in open.iter().zip(&vals) {
            let b = br[r].as_mut().expect("open brackets exist");
            if ft == 0.0 {
                b.done = Some(t);
            } else if ft > 0.0 {
                b.a = t;
                b.fa = ft;
                if b.side == 1 {
                    b.fb *= 0.5;
                }
                b.side = 1;
            } else {
                b.b = t;
                b.fb = ft;
                if b.side == -1 {
                    b.fa *= 0.5;
                }
                b.side = -1;
            }
        }
    }
    br.into_iter().map(|b| b.map(|b| b.done.unwrap_or_else(|| secant(&b)))).collect()
}

/// K source views per frame: training frames looking the same way (forward axes within
/// `max_angle`) ranked by centre distance plus angle (each normalised: distance by the
/// median neighbour distance, angle by `max_angle`), nearest first.
#[derive(Debug, Clone)]
pub struct SourceViews {
    pub of_frame: Vec<Vec<usize>>,
}

impl SourceViews {
    pub fn new(poses: &[Pose], train: &[usize], k: usize, max_angle_deg: f64) -> Self {
        let max_angle = max_angle_deg.to_radians();
        let mut dists: Vec<f64> = Vec::new();
        for (a, &i) in train.iter().enumerate() {
            for &j in &train[a + 1..] {
                dists.push((poses[i].center() - poses[j].center()).length());
            }
        }
        dists.sort_by(f64::total_cmp);
        let scale = dists.get(dists.len() / 4).copied().unwrap_or(1.0).max(1e-9);
        let of_frame = (0..poses.len())
            .map(|i| {
                let mut cand: Vec<(f64, usize)> = geom::pose::views_facing_alike(poses, train, i, max_angle)
                    .into_iter()
                    .map(|(j, d, ang)| (d / scale + ang / max_angle, j))
                    .collect();
                cand.sort_by(|a, b| a.0.total_cmp(&b.0));
                cand.into_iter().take(k).map(|c| c.1).collect()
            })
            .collect();
        SourceViews { of_frame }
    }
}

/// Pixel position (continuous, top-left corner origin) and z-depth of a world point in a
/// camera; `None` behind it or outside the image.
pub fn project(k: &Intrinsics, pose: &Pose, p_world: DVec3) -> Option<(DVec2, f64)> {
    let pc = pose.world_to_camera(p_world);
    let px = k.project(pc)?;
    k.contains(px).then_some((px, pc.z))
}

/// Bilinear colour at a continuous pixel position (pixel centres at +0.5).
pub fn bilinear(img: &data::image::Image8, p: DVec2) -> [f32; 3] {
    let x = (p.x - 0.5).clamp(0.0, (img.width - 1) as f64);
    let y = (p.y - 0.5).clamp(0.0, (img.height - 1) as f64);
    let (x0, y0) = (x.floor() as u32, y.floor() as u32);
    let (x1, y1) = ((x0 + 1).min(img.width - 1), (y0 + 1).min(img.height - 1));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let (a, b, c, d) = (img.get(x0, y0), img.get(x1, y0), img.get(x0, y1), img.get(x1, y1));
    [0, 1, 2].map(|ch| (a[ch] * (1.0 - fx) + b[ch] * fx) * (1.0 - fy) + (c[ch] * (1.0 - fx) + d[ch] * fx) * fy)
}

/// A local rendering's colour divided by its opacity (the "÷ opacity" check): the colour of
/// what the interval holds, however little of it there is.
pub fn by_opacity(color: [f32; 3], opacity: f32) -> [f32; 3] {
    color.map(|x| x / opacity.max(1e-4))
}

pub fn color_difference(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).abs() + (a[1] - b[1]).abs() + (a[2] - b[2]).abs()) / 3.0
}

/// The paper's visibility check parameters (Eq. 5–6), distances in the normalised frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct Check {
    /// Half-length Δ of the rendered interval around the point.
    pub delta: f32,
    /// Samples M in the interval (δ = 2Δ/M).
    pub samples: usize,
    /// Colour threshold t0.
    pub t0: f32,
}

impl Default for Check {
    fn default() -> Self {
        Check { delta: 0.1, samples: 64, t0: 0.02 }
    }
}

impl Check {
    /// The prior's local rendering towards each point from each source camera centre (both
    /// normalised frame): `(origin, point)` pairs in, colours out.
    pub fn prior_colors(&self, prior: &prior::Prior, pairs: &[([f32; 3], [f32; 3])]) -> Vec<([f32; 3], f32)> {
        let segs = segments_toward(pairs, |len| ((len - self.delta).max(0.0), len + self.delta));
        prior.render_segments(&segs, self.samples)
    }

    /// The prior's transmittance from each source camera centre to Δ before the point
    /// (normalised frame, `(origin, point)` pairs): near 1 when the prior holds nothing
    /// between the camera and the point, near 0 when something occludes it.
    pub fn prior_transmittance(&self, prior: &prior::Prior, pairs: &[([f32; 3], [f32; 3])]) -> Vec<f32> {
        let segs = segments_toward(pairs, |len| (0.0, (len - self.delta).max(0.0)));
        prior.transmittance_segments(&segs)
    }
}

/// The segment of the ray from each origin through its point, its extent `(t0, t1)` given
/// by `span` from the distance between the two.
fn segments_toward(pairs: &[([f32; 3], [f32; 3])], span: impl Fn(f32) -> (f32, f32)) -> Vec<prior::frozen::Segment> {
    pairs
        .iter()
        .map(|(o, p)| {
            let d = glam::Vec3::from_array(*p) - glam::Vec3::from_array(*o);
            let len = d.length().max(1e-9);
            let (t0, t1) = span(len);
            prior::frozen::Segment { origin: *o, direction: (d / len).to_array(), t0, t1 }
        })
        .collect()
}

/// Normalised cross-correlation of grey `size`×`size` patches centred on two pixel
/// positions (fronto-parallel: no warping); `None` when a patch leaves its image or is
/// flat (standard deviation below 1/255).
pub fn patch_ncc(a: &data::image::Image8, pa: DVec2, b: &data::image::Image8, pb: DVec2, size: u32) -> Option<f32> {
    let h = (size / 2) as i64;
    let grab = |img: &data::image::Image8, p: DVec2| -> Option<Vec<f32>> {
        let (cx, cy) = (p.x.floor() as i64, p.y.floor() as i64);
        if cx - h < 0 || cy - h < 0 || cx + h >= img.width as i64 || cy + h >= img.height as i64 {
            return None;
        }
        let mut v = Vec::with_capacity((size * size) as usize);
        for y in cy - h..=cy + h {
            for x in cx - h..=cx + h {
                let c = img.get(x as u32, y as u32);
                v.push((c[0] + c[1] + c[2]) / 3.0);
            }
        }
        Some(v)
    };
    let (u, v) = (grab(a, pa)?, grab(b, pb)?);
    let n = u.len() as f32;
    let (mu, mv) = (u.iter().sum::<f32>() / n, v.iter().sum::<f32>() / n);
    let (mut suv, mut suu, mut svv) = (0.0f32, 0.0f32, 0.0f32);
    for (x, y) in u.iter().zip(&v) {
        suv += (x - mu) * (y - mv);
        suu += (x - mu) * (x - mu);
        svv += (y - mv) * (y - mv);
    }
    let floor = n * (1.0 / 255.0f32).powi(2);
    (suu > floor && svv > floor).then(|| suv / (suu * svv).sqrt())
}

/// Precision, recall and accuracy of one check's "visible" against the truth.
#[derive(Debug, Clone, Serialize)]
pub struct Scores {
    pub method: String,
    pub threshold: f32,
    pub precision: f64,
    pub recall: f64,
    pub accuracy: f64,
}

fn scores(method: &str, threshold: f32, truth: &[bool], said: &[bool]) -> Scores {
    let tp = truth.iter().zip(said).filter(|(t, s)| **t && **s).count() as f64;
    let fp = truth.iter().zip(said).filter(|(t, s)| !**t && **s).count() as f64;
    let fneg = truth.iter().zip(said).filter(|(t, s)| **t && !**s).count() as f64;
    let right = truth.iter().zip(said).filter(|(t, s)| t == s).count() as f64;
    Scores {
        method: method.into(),
        threshold,
        precision: if tp + fp > 0.0 { tp / (tp + fp) } else { 0.0 },
        recall: if tp + fneg > 0.0 { tp / (tp + fneg) } else { 0.0 },
        accuracy: right / truth.len().max(1) as f64,
    }
}

/// The visibility table: each check at the paper's threshold and at the threshold that
/// maximises its accuracy on these pairs (so no check is judged by a badly set constant).
#[derive(Debug, Clone, Serialize)]
pub struct VisibilityReport {
    /// (reference point, source view) pairs checked.
    pub pairs: usize,
    /// Fraction of the pairs truly visible.
    pub visible_fraction: f64,
    /// Depth tolerance of the truth (world units): visible when the source's depth at the
    /// projection is at least the point's depth minus this.
    pub tolerance: f64,
    pub rows: Vec<Scores>,
}

impl std::fmt::Display for VisibilityReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "{} pairs, {:.1} % truly visible (depth tolerance {:.3})",
            self.pairs,
            100.0 * self.visible_fraction,
            self.tolerance
        )?;
        writeln!(f, "| check | threshold | precision | recall | accuracy |")?;
        writeln!(f, "|---|---|---|---|---|")?;
        for r in &self.rows {
            writeln!(
                f,
                "| {} | {:.3} | {:.3} | {:.3} | {:.3} |",
                r.method, r.threshold, r.precision, r.recall, r.accuracy
            )?;
        }
        Ok(())
    }
}

/// Which source views [`evaluate_visibility`] checks a reference point from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sources {
    /// The K views training uses ([`SourceViews`]): near and looking the same way, so
    /// occlusion is rare.
    Nearest,
    /// K random training views: wider baselines, occlusion common.
    Random,
}

/// Measures the three visibility checks on a decoded scene with metric depth: `points`
/// random reference pixels with depth in the training frames, back-projected (the true
/// surface point, so only the check is judged), each checked from its K source views.
pub fn evaluate_visibility(
    scene: &Scene,
    prior: &prior::Prior,
    check: &Check,
    k: usize,
    spread: Sources,
    points: usize,
    seed: u64,
) -> Result<VisibilityReport, String> {
    if scene.images.len() != scene.frames.len() || scene.depths.len() != scene.frames.len() {
        return Err("the scene must be loaded with its images and depth maps".into());
    }
    let train = scene.train_indices();
    if !train.iter().any(|&i| scene.depths[i].as_ref().is_some_and(|d| d.kind == data::scene::DepthKind::Metric)) {
        return Err("the visibility table needs metric depth maps (the truth comes from them)".into());
    }
    let poses: Vec<Pose> = scene.frames.iter().map(|f| f.pose).collect();
    let sources = SourceViews::new(&poses, &train, k, 60.0);
    // 2 cm in a metric room; proportionally more in a large scene.
    let tolerance = 0.02f64.max(0.003 * scene.bounds.extent().length());
    let norm = &scene.normalization;
    let mut rng = Rng::new(seed);
    // (ref frame, ref pixel pos, source frame, source pixel pos, point world, truth)
    struct Pair {
        r: usize,
        pr: DVec2,
        s: usize,
        ps: DVec2,
        p: DVec3,
        truth: bool,
    }
    let mut pairs = Vec::new();
    let mut tries = 0;
    let k = k.max(1);
    while pairs.len() < points * k && tries < points * 50 {
        tries += 1;
        let r = train[(rng.next_u64() % train.len() as u64) as usize];
        let Some(dm) = scene.depths[r].as_ref() else { continue };
        let kr = &scene.frames[r].intrinsics;
        let (col, row) = ((rng.next_u64() % kr.width as u64) as u32, (rng.next_u64() % kr.height as u64) as u32);
        let Some(z) = dm.get(col, row) else { continue };
        let p = scene.frames[r].pose.camera_to_world(kr.pixel_center_to_camera(col, row) * z);
        let pr = DVec2::new(col as f64 + 0.5, row as f64 + 0.5);
        let chosen: Vec<usize> = match spread {
            Sources::Nearest => sources.of_frame[r].clone(),
            Sources::Random => {
                (0..k).map(|_| train[(rng.next_u64() % train.len() as u64) as usize]).filter(|&s| s != r).collect()
            }
        };
        for s in chosen {
            let fs = &scene.frames[s];
            let Some((ps, zs)) = project(&fs.intrinsics, &fs.pose, p) else { continue };
            let Some(ds) = scene.depths[s].as_ref() else { continue };
            let Some(d_src) = ds.get(ps.x as u32, ps.y as u32) else { continue };
            pairs.push(Pair { r, pr, s, ps, p, truth: d_src >= zs - tolerance });
        }
    }
    if pairs.is_empty() {
        return Err("no reference point projects into a source view with depth".into());
    }
    let truth: Vec<bool> = pairs.iter().map(|q| q.truth).collect();
    let to_n = |p: DVec3| norm.to_normalized(p).as_vec3().to_array();
    let seg: Vec<([f32; 3], [f32; 3])> =
        pairs.iter().map(|q| (to_n(scene.frames[q.s].pose.center()), to_n(q.p))).collect();
    let rendered = check.prior_colors(prior, &seg);
    let trans = check.prior_transmittance(prior, &seg);
    let rendered_norm: Vec<[f32; 3]> = rendered.iter().map(|&(c, a)| by_opacity(c, a)).collect();
    let rendered: Vec<[f32; 3]> = rendered.iter().map(|r| r.0).collect();
    let src_col: Vec<[f32; 3]> = pairs.par_iter().map(|q| bilinear(&scene.images[q.s], q.ps)).collect();
    let ref_col: Vec<[f32; 3]> = pairs.par_iter().map(|q| bilinear(&scene.images[q.r], q.pr)).collect();
    let d_prior: Vec<f32> = rendered.iter().zip(&src_col).map(|(a, b)| color_difference(*a, *b)).collect();
    let d_norm: Vec<f32> = rendered_norm.iter().zip(&src_col).map(|(a, b)| color_difference(*a, *b)).collect();
    let d_proj: Vec<f32> = ref_col.iter().zip(&src_col).map(|(a, b)| color_difference(*a, *b)).collect();
    let ncc: Vec<Option<f32>> =
        pairs.par_iter().map(|q| patch_ncc(&scene.images[q.r], q.pr, &scene.images[q.s], q.ps, 7)).collect();
    // Flat patches carry no evidence either way; they count as "visible".
    let ncc_v: Vec<f32> = ncc.iter().map(|v| v.unwrap_or(1.0)).collect();
    let below = |d: &[f32], t: f32| d.iter().map(|x| *x < t).collect::<Vec<bool>>();
    let above = |d: &[f32], t: f32| d.iter().map(|x| *x > t).collect::<Vec<bool>>();
    let best = |d: &[f32], lower_is_visible: bool, grid: &[f32]| -> f32 {
        grid.iter()
            .copied()
            .max_by(|&a, &b| {
                let s = |t| {
                    let said = if lower_is_visible { below(d, t) } else { above(d, t) };
                    scores("", t, &truth, &said).accuracy
                };
                s(a).total_cmp(&s(b))
            })
            .unwrap_or(check.t0)
    };
    let colour_grid: Vec<f32> = (1..=60).map(|i| i as f32 * 0.005).collect();
    let ncc_grid: Vec<f32> = (-18..=19).map(|i| i as f32 * 0.05).collect();
    let (bp, bq, bj, bn) = (
        best(&d_prior, true, &colour_grid),
        best(&d_norm, true, &colour_grid),
        best(&d_proj, true, &colour_grid),
        best(&ncc_v, false, &ncc_grid),
    );
    let unit_grid: Vec<f32> = (1..=39).map(|i| i as f32 * 0.025).collect();
    let bt = best(&trans, false, &unit_grid);
    let both = |a: Vec<bool>, b: Vec<bool>| a.into_iter().zip(b).map(|(x, y)| x && y).collect::<Vec<bool>>();
    let rows = vec![
        scores("prior-rendered (Eq. 5 as written)", check.t0, &truth, &below(&d_prior, check.t0)),
        scores("prior-rendered, ÷ opacity", check.t0, &truth, &below(&d_norm, check.t0)),
        scores("projection colour", check.t0, &truth, &below(&d_proj, check.t0)),
        scores("patch NCC 7×7", 0.5, &truth, &above(&ncc_v, 0.5)),
        scores("prior transmittance to p* − Δ ≥ ½", 0.5, &truth, &above(&trans, 0.5)),
        scores(
            "prior transmittance ≥ ½ and prior-rendered ÷ opacity",
            check.t0,
            &truth,
            &both(above(&trans, 0.5), below(&d_norm, check.t0)),
        ),
        scores("prior-rendered, best threshold", bp, &truth, &below(&d_prior, bp)),
        scores("prior-rendered ÷ opacity, best threshold", bq, &truth, &below(&d_norm, bq)),
        scores("projection colour, best threshold", bj, &truth, &below(&d_proj, bj)),
        scores("patch NCC, best threshold", bn, &truth, &above(&ncc_v, bn)),
        scores("prior transmittance, best threshold", bt, &truth, &above(&trans, bt)),
    ];
    Ok(VisibilityReport {
        pairs: pairs.len(),
        visible_fraction: truth.iter().filter(|t| **t).count() as f64 / truth.len() as f64,
        tolerance,
        rows,
    })
}
