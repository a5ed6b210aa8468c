//! Depth from the photographs alone, by a plane sweep along one pixel's ray: where does
//! the pixel's patch reappear in the neighbouring training views? It gives the prior's
//! free-space term a cut that does not come from the field's own rendering weights, and
//! the loader the scene's bounds when a dataset declares neither depth nor points nor a
//! box ([`points_from_photographs`]).
//!
//! For a pixel of frame `f`, depths `t` are swept over the ray's span inside the box. At
//! each, the point is projected into the frame's source views and a grey-level patch
//! around the projection is compared with the pixel's patch by normalised
//! cross-correlation (NCC; fronto-parallel patches sampled bilinearly). A depth scores the
//! mean of the best two views' NCC, so one view in which the point is occluded does not
//! spoil it. The answer is the best-scoring depth, kept only when it is convincing: a
//! score of at least `min_ncc`, and no depth farther than `window` from it scoring within
//! [`UNIQUENESS`] of it, refined between the swept depths by the parabola through the
//! best score and its neighbours. A flat or repetitive patch, or views too close together
//! to triangulate it (a video's neighbouring frames), gives a broad or ambiguous score
//! curve and no answer.

use crate::Scene;
use geom::{Intrinsics, Normalization, Pose};

/// Half the side of the compared patches (7 × 7 pixels).
pub const PATCH_RADIUS: i64 = 3;
/// Source views per frame.
pub const SOURCE_VIEWS: usize = 4;
/// Candidate neighbours the source views are spread over (nearest first).
const CANDIDATES: usize = 16;
/// Source views look within this angle (degrees) of the frame's viewing direction.
const MAX_ANGLE_DEG: f64 = 45.0;
/// Depth samples of the sweep.
pub const SWEEP_SAMPLES: usize = 128;
/// How far below the best score every depth outside the window must stay (the default).
pub const UNIQUENESS: f32 = 0.15;
/// A patch whose grey levels' root summed squared deviation is below this is flat.
const FLAT: f32 = 1e-3;
/// The sweep starts this far from the camera (normalised units).
const NEAR: f32 = 0.02;

/// What the sweep needs of the scene: grey levels and cameras of the training frames.
pub struct Stereo {
    grey: Vec<Vec<f32>>,
    size: Vec<(i64, i64)>,
    cameras: Vec<(Intrinsics, Pose)>,
    sources: Vec<Vec<usize>>,
    normalization: Normalization,
    /// The least convincing score.
    pub min_ncc: f32,
    /// Depths farther than this from the best (normalised units) are its rivals.
    pub window: f32,
    /// How far below the best score every rival must stay.
    pub uniqueness: f32,
}

impl Stereo {
    /// Grey levels and source views of `scene`'s training frames (`scene` decoded).
    pub fn new(scene: &Scene, min_ncc: f32, window: f32) -> Self {
        let train = scene.train_indices();
        let n = scene.frames.len();
        let (mut grey, mut size) = (vec![Vec::new(); n], vec![(0, 0); n]);
        for &i in &train {
            let img = &scene.images[i];
            grey[i] = img.grey_levels();
            size[i] = (img.width as i64, img.height as i64);
        }
        let cameras = scene.frames.iter().map(|f| (f.intrinsics, f.pose)).collect();
        let poses: Vec<Pose> = scene.frames.iter().map(|f| f.pose).collect();
        Stereo {
            grey,
            size,
            cameras,
            sources: source_views(&poses, &train),
            normalization: scene.normalization,
            min_ncc,
            window,
            uniqueness: UNIQUENESS,
        }
    }

    /// Source views of frame `f` (training frames, `f` excluded).
    pub fn sources(&self, f: usize) -> &[usize] {
        &self.sources[f]
    }

    /// The depth (ray parameter, normalised units) of pixel `(col, row)` of frame `f`
    /// along its ray `origin + t·dir` (normalised frame, `dir` unit length), swept over
    /// `t ∈ [NEAR, t_far]`; `None` when the sweep is not convincing.
    pub fn depth(&self, f: usize, [col, row]: [u32; 2], origin: [f32; 3], dir: [f32; 3], t_far: f32) -> Option<f32> {
        let reference = self.patch_at(f, col as i64, row as i64)?;
        let src = &self.sources[f];
        if src.len() < 2 || t_far <= NEAR {
            return None;
        }
        let (o, d) = (glam::DVec3::from(origin.map(f64::from)), glam::DVec3::from(dir.map(f64::from)));
        let step = (t_far - NEAR) / (SWEEP_SAMPLES - 1) as f32;
        let mut scores = [f32::NEG_INFINITY; SWEEP_SAMPLES];
        let mut ncc = Vec::with_capacity(src.len());
        for (k, score) in scores.iter_mut().enumerate() {
            let t = NEAR + step * k as f32;
            *score = self.score(&reference, src, self.normalization.to_world(o + d * t as f64), &mut ncc);
        }
        let (best, &s_best) = scores.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?;
        if !(s_best >= self.min_ncc) {
            return None;
        }
        let t_best = NEAR + step * best as f32;
        let rival = scores
            .iter()
            .enumerate()
            .filter(|(k, _)| (NEAR + step * *k as f32 - t_best).abs() > self.window)
            .any(|(_, &s)| s > s_best - self.uniqueness);
        if rival {
            return None;
        }
        Some(t_best + peak_offset(&scores, best) * step)
    }

    /// The score of point `p` for the reference patch: the mean of the best two NCCs with
    /// the source views `src` it projects into (`ncc` is scratch space); −∞ when fewer
    /// than two see it.
    fn score(&self, reference: &[f32], src: &[usize], p: glam::DVec3, ncc: &mut Vec<f32>) -> f32 {
        ncc.clear();
        for &j in src {
            let (intr, pose) = &self.cameras[j];
            let Some(px) = intr.project(pose.world_to_camera(p)) else { continue };
            if let Some(c) = self.correlate(reference, j, px.x, px.y) {
                ncc.push(c);
            }
        }
        if ncc.len() < 2 {
            return f32::NEG_INFINITY;
        }
        ncc.sort_by(|a, b| b.total_cmp(a));
        0.5 * (ncc[0] + ncc[1])
    }

    /// The zero-mean, unit-norm grey patch of frame `f` centred on pixel (x, y); `None`
    /// when it crosses the border or is flat.
    fn patch_at(&self, f: usize, x: i64, y: i64) -> Option<Vec<f32>> {
        let (w, h) = self.size[f];
        let r = PATCH_RADIUS;
        if x < r || y < r || x + r >= w || y + r >= h {
            return None;
        }
        let g = &self.grey[f];
        let mut p: Vec<f32> =
            (-r..=r).flat_map(|dy| (-r..=r).map(move |dx| g[((y + dy) * w + x + dx) as usize])).collect();
        normalise(&mut p).then_some(p)
    }

    /// NCC of `reference` (normalised) with frame `j`'s patch centred on the continuous
    /// pixel position (x, y) (top-left corner origin), sampled bilinearly.
    fn correlate(&self, reference: &[f32], j: usize, x: f64, y: f64) -> Option<f32> {
        let (w, h) = self.size[j];
        let r = PATCH_RADIUS as f64;
        // Pixel centres at integers; the test is written so that a NaN position fails it.
        let (x, y) = (x - 0.5, y - 0.5);
        if !(x >= r && y >= r && x + r + 1.0 < w as f64 && y + r + 1.0 < h as f64) {
            return None;
        }
        let (x0, y0) = (x.floor() as i64, y.floor() as i64);
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let g = &self.grey[j];
        let r = PATCH_RADIUS;
        // One pass: the reference is zero-mean, so Σ ref·(s − s̄) = Σ ref·s.
        let (mut sum, mut sum2, mut dot) = (0.0f32, 0.0f32, 0.0f32);
        let mut k = 0;
        for yy in y0 - r..=y0 + r {
            let (top, bottom) = ((yy * w) as usize, ((yy + 1) * w) as usize);
            for xx in (x0 - r) as usize..=(x0 + r) as usize {
                let upper = g[top + xx] + fx * (g[top + xx + 1] - g[top + xx]);
                let lower = g[bottom + xx] + fx * (g[bottom + xx + 1] - g[bottom + xx]);
                let v = upper + fy * (lower - upper);
                sum += v;
                sum2 += v * v;
                dot += reference[k] * v;
                k += 1;
            }
        }
        let n = reference.len() as f32;
        let var = sum2 - sum * sum / n;
        (var > FLAT * FLAT).then(|| dot / var.sqrt())
    }
}

/// Where between the sweep's samples the peak at `best` lies, in samples (−½ to ½): the
/// vertex of the parabola through the best score and its neighbours (without it the
/// answers come in whole steps, and a surface pulled to them is terraced); 0 at an end or
/// where the neighbours do not bend down.
fn peak_offset(scores: &[f32], best: usize) -> f32 {
    let s_best = scores[best];
    match (best.checked_sub(1).map(|k| scores[k]), scores.get(best + 1)) {
        (Some(a), Some(&c)) if a.is_finite() && c.is_finite() => {
            let curvature = a - 2.0 * s_best + c;
            if curvature < 0.0 {
                (0.5 * (a - c) / curvature).clamp(-0.5, 0.5)
            } else {
                0.0
            }
        }
        _ => 0.0,
    }
}

/// Subtracts the mean and scales to unit norm; false when the patch is (nearly) flat.
fn normalise(p: &mut [f32]) -> bool {
    let mean = p.iter().sum::<f32>() / p.len() as f32;
    let norm = p.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>().sqrt();
    if norm < FLAT {
        return false;
    }
    for v in p.iter_mut() {
        *v = (*v - mean) / norm;
    }
    true
}

/// Per frame, [`SOURCE_VIEWS`] training frames spread over its [`CANDIDATES`] nearest
/// (by camera centre) that look within [`MAX_ANGLE_DEG`] of its direction: some close
/// (overlap), some farther (parallax).
pub fn source_views(poses: &[Pose], train: &[usize]) -> Vec<Vec<usize>> {
    let max_angle = MAX_ANGLE_DEG.to_radians();
    (0..poses.len())
        .map(|i| {
            let mut cand: Vec<(f64, usize)> = geom::pose::views_facing_alike(poses, train, i, max_angle)
                .into_iter()
                .map(|(j, d, _)| (d, j))
                .collect();
            cand.sort_by(|a, b| a.0.total_cmp(&b.0));
            cand.truncate(CANDIDATES);
            let n = cand.len();
            if n <= SOURCE_VIEWS {
                return cand.into_iter().map(|c| c.1).collect();
            }
            // Evenly spread: positions (2k + 1)·n / (2·SOURCE_VIEWS).
            (0..SOURCE_VIEWS).map(|k| cand[(2 * k + 1) * n / (2 * SOURCE_VIEWS)].1).collect()
        })
        .collect()
}

/// Frames the bounds sweep looks through (evenly spread over the capture).
const BOUNDS_FRAMES: usize = 64;
/// Pixels per frame the bounds sweep tries: a grid of this many columns (rows in
/// proportion); flat patches are skipped.
const BOUNDS_GRID: u32 = 48;
/// Disparity samples of the bounds sweep.
const BOUNDS_SAMPLES: usize = 192;
/// The bounds sweep's least convincing score.
const BOUNDS_MIN_NCC: f32 = 0.8;
/// Its depths span this range, in units of the camera centres' spread.
const BOUNDS_NEAR: f64 = 0.05;
const BOUNDS_FAR: f64 = 8.0;

/// Surface points found in the photographs alone, for a dataset with no depth, points or
/// box: a plane sweep (in disparity, from [`BOUNDS_NEAR`] to [`BOUNDS_FAR`] times the
/// spread of the camera centres, so it works in any units) through a grid of pixels of
/// up to [`BOUNDS_FRAMES`] frames, each matched against its source views among the same
/// frames, kept where the match is convincing and unique as in [`Stereo::depth`].
#[derive(Debug, Clone)]
pub struct PhotoPoints {
    pub points: Vec<glam::DVec3>,
    /// The swept frame (an index into the chosen images) that found each point.
    pub found_by: Vec<usize>,
    /// Frames swept.
    pub frames: usize,
}

/// The frames the bounds sweep uses: up to [`BOUNDS_FRAMES`], evenly spread.
pub fn bounds_frames(n: usize) -> Vec<usize> {
    let k = n.min(BOUNDS_FRAMES);
    (0..k).map(|i| i * n / k.max(1)).collect()
}

/// The bounds sweep over `images` (frame index and its decoded image, as chosen by
/// [`bounds_frames`]) of a scene with `cameras`.
pub fn points_from_photographs(
    cameras: &[(Intrinsics, Pose)],
    images: &[(usize, crate::image::Image8)],
) -> PhotoPoints {
    use rayon::prelude::*;
    let centres: Vec<glam::DVec3> = images.iter().map(|(i, _)| cameras[*i].1.center()).collect();
    let spread = geom::Aabb::from_points(&centres).diagonal();
    let none = PhotoPoints { points: Vec::new(), found_by: Vec::new(), frames: images.len() };
    if images.len() < 3 || !(spread > 0.0 && spread.is_finite()) {
        return none;
    }
    // A Stereo over the chosen frames alone: local indices 0..k.
    let poses: Vec<Pose> = images.iter().map(|(i, _)| cameras[*i].1).collect();
    let local: Vec<usize> = (0..images.len()).collect();
    let st = Stereo {
        grey: images.iter().map(|(_, img)| img.grey_levels()).collect(),
        size: images.iter().map(|(_, img)| (img.width as i64, img.height as i64)).collect(),
        cameras: images.iter().map(|(i, _)| cameras[*i]).collect(),
        sources: source_views(&poses, &local),
        normalization: Normalization::IDENTITY,
        min_ncc: BOUNDS_MIN_NCC,
        window: 0.0,
        uniqueness: UNIQUENESS,
    };
    let (near, far) = (BOUNDS_NEAR * spread, BOUNDS_FAR * spread);
    let found: Vec<(glam::DVec3, usize)> = local
        .par_iter()
        .flat_map_iter(|&f| {
            let (k, pose) = st.cameras[f];
            let step = (k.width / BOUNDS_GRID).max(1);
            let mut pts = Vec::new();
            for row in (step / 2..k.height).step_by(step as usize) {
                for col in (step / 2..k.width).step_by(step as usize) {
                    let Some(reference) = st.patch_at(f, col as i64, row as i64) else { continue };
                    let ray = geom::pixel_center_ray(&k, &pose, col, row);
                    let Some(t) = st.world_depth(f, &reference, &ray, near, far) else { continue };
                    let p = ray.at(t);
                    if st.supported(f, &reference, p) {
                        pts.push((p, f));
                    }
                }
            }
            pts
        })
        .collect();
    let (points, found_by) = found.into_iter().unzip();
    PhotoPoints { points, found_by, frames: images.len() }
}

/// Two points found by different frames agree when they lie within this fraction of the
/// distance from the finding camera: the sweep samples in disparity, so its error grows
/// with depth.
pub const AGREE_REL: f64 = 0.03;

impl PhotoPoints {
    /// The points that points found by at least `frames` other swept frames lie near
    /// (within [`AGREE_REL`] of the point's distance from the camera that found it), each
    /// with that distance. A false match that survives the sweep's own checks is rarely
    /// repeated from another viewpoint; a true surface is found again by every frame
    /// that sees it. `centres`: the camera centres of the swept frames (as `found_by`).
    pub fn agreed(&self, centres: &[glam::DVec3], frames: usize) -> Vec<(glam::DVec3, f64)> {
        use std::collections::HashMap;
        let depth: Vec<f64> =
            self.points.iter().zip(&self.found_by).map(|(p, &f)| (*p - centres[f]).length()).collect();
        if depth.is_empty() {
            return Vec::new();
        }
        let mut sorted = depth.clone();
        sorted.sort_by(f64::total_cmp);
        // Cells of the agreement radius at the median depth; a farther point searches
        // more cells, up to MAX_REACH (beyond, it is taken as unconfirmed).
        const MAX_REACH: i64 = 4;
        let cell = (AGREE_REL * sorted[sorted.len() / 2]).max(f64::MIN_POSITIVE);
        let key = |p: glam::DVec3| (p / cell).floor().as_i64vec3().to_array();
        let mut grid: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
        for (i, p) in self.points.iter().enumerate() {
            grid.entry(key(*p)).or_default().push(i);
        }
        let mut seen = Vec::new();
        self.points
            .iter()
            .enumerate()
            .filter(|&(i, p)| {
                let r = AGREE_REL * depth[i];
                let reach = (r / cell).ceil() as i64;
                if reach > MAX_REACH {
                    return false;
                }
                let c = key(*p);
                seen.clear();
                for dx in -reach..=reach {
                    for dy in -reach..=reach {
                        for dz in -reach..=reach {
                            let Some(near) = grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) else { continue };
                            for &j in near {
                                let f = self.found_by[j];
                                if f != self.found_by[i] && !seen.contains(&f) && (self.points[j] - *p).length() < r {
                                    seen.push(f);
                                }
                            }
                        }
                    }
                }
                seen.len() >= frames
            })
            .map(|(i, p)| (*p, depth[i]))
            .collect()
    }
}

/// Least NCC with which a frame other than the matched ones confirms a sweep's point.
const SUPPORT_NCC: f32 = 0.7;

impl Stereo {
    /// True when a frame besides `f` and its source views sees point `p` look like the
    /// `reference` patch of `f` (NCC at least [`SUPPORT_NCC`]): a false match between three
    /// views rarely holds in a fourth.
    fn supported(&self, f: usize, reference: &[f32], p: glam::DVec3) -> bool {
        (0..self.cameras.len()).filter(|j| *j != f && !self.sources[f].contains(j)).any(|j| {
            let (intr, pose) = &self.cameras[j];
            intr.project(pose.world_to_camera(p))
                .and_then(|px| self.correlate(reference, j, px.x, px.y))
                .is_some_and(|c| c >= SUPPORT_NCC)
        })
    }

    /// The distance along the world ray of the pixel of frame `f` whose patch is `reference`
    /// (the ray's parameter), swept evenly in disparity between `near` and `far`; `None` when not
    /// convincing (score below `min_ncc`, best within four samples of an end of the range,
    /// or a rival more than four samples away within `uniqueness` of it).
    fn world_depth(&self, f: usize, reference: &[f32], ray: &geom::Ray, near: f64, far: f64) -> Option<f64> {
        let src = &self.sources[f];
        if src.len() < 2 {
            return None;
        }
        let (u0, u1) = (1.0 / near, 1.0 / far);
        let at = |k: f64| 1.0 / (u0 + (u1 - u0) * k / (BOUNDS_SAMPLES - 1) as f64);
        let mut scores = [f32::NEG_INFINITY; BOUNDS_SAMPLES];
        let mut ncc = Vec::with_capacity(src.len());
        for (k, score) in scores.iter_mut().enumerate() {
            *score = self.score(reference, src, ray.at(at(k as f64)), &mut ncc);
        }
        let (best, &s_best) = scores.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?;
        // A best score at an end of the range is no peak: the surface may lie beyond it.
        if !(s_best >= self.min_ncc) || best < 4 || best + 4 >= BOUNDS_SAMPLES {
            return None;
        }
        let rival = scores.iter().enumerate().any(|(k, &s)| k.abs_diff(best) > 4 && s > s_best - self.uniqueness);
        if rival {
            return None;
        }
        Some(at(best as f64 + peak_offset(&scores, best) as f64))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    /// A surface found from three frames is confirmed; a false match found once, and a
    /// patch of points that one frame alone found, are not.
    #[test]
    fn agreed_keeps_what_other_frames_find_again() {
        let centres = [DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::new(1.0, 1.0, 0.0), DVec3::NEG_X];
        let surface = DVec3::new(0.5, 0.5, 5.0);
        let mut points = Vec::new();
        let mut found_by = Vec::new();
        // Frames 0, 1 and 2 find the same spot within 1 cm of one another (5 m away: the
        // agreement radius is 15 cm).
        for f in 0..3 {
            points.push(surface + DVec3::splat(0.01 * f as f64));
            found_by.push(f);
        }
        // Frame 3 alone finds a patch of its own, its points 2 cm apart.
        for k in 0..4 {
            points.push(DVec3::new(3.0 + 0.02 * k as f64, 3.0, 9.0));
            found_by.push(3);
        }
        // Frame 4 finds a point 10 cm from the surface, within the radius: confirmed by
        // frames 0, 1 and 2.
        points.push(surface + DVec3::new(0.1, 0.0, 0.0));
        found_by.push(4);
        let found = PhotoPoints { points, found_by, frames: centres.len() };
        let kept = found.agreed(&centres, 2);
        assert_eq!(kept.len(), 4, "{kept:?}");
        assert!(kept.iter().all(|(p, _)| (*p - surface).length() < 0.2), "{kept:?}");
        let (p, d) = kept[0];
        assert!((d - (p - centres[0]).length()).abs() < 1e-12, "the distance from the camera that found it");
        // Each of the four has three other frames' points within its radius; none has
        // four.
        let strict = found.agreed(&centres, 3);
        assert_eq!(strict.len(), 4, "{strict:?}");
        assert!(found.agreed(&centres, 4).is_empty());
        let none = PhotoPoints { points: Vec::new(), found_by: Vec::new(), frames: 0 };
        assert!(none.agreed(&centres, 1).is_empty());
    }
}
