//! Depth from the photographs alone, by a plane sweep along one pixel's ray: where does
//! the pixel's patch reappear in the neighbouring training views? It gives the
//! free-space term (`free_space_cut = "stereo"`) a cut that does not come from the
//! field's own rendering weights, so the carving cannot settle an ambiguity at the box's
//! far faces (what it does with the cut at the largest weight, BENCHMARKS.md).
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

use data::Scene;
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

    /// The sweep a prior trained with `config` carves with (`free_space_cut = "stereo"`):
    /// its least score `free_space_min_ncc`, rivals beyond twice `free_space_margin`.
    pub fn for_config(scene: &Scene, config: &crate::config::PriorConfig) -> Self {
        Stereo::new(scene, config.free_space_min_ncc, 2.0 * config.free_space_margin)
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
            let p = self.normalization.to_world(o + d * t as f64);
            ncc.clear();
            for &j in src {
                let (intr, pose) = &self.cameras[j];
                let Some(px) = intr.project(pose.world_to_camera(p)) else { continue };
                if let Some(c) = self.correlate(&reference, j, px.x, px.y) {
                    ncc.push(c);
                }
            }
            if ncc.len() >= 2 {
                ncc.sort_by(|a, b| b.total_cmp(a));
                *score = 0.5 * (ncc[0] + ncc[1]);
            }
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
        // Between the sweep's depths: the vertex of the parabola through the best score and
        // its neighbours (without it the answers come in steps of 1/127 of the ray, and a
        // surface pulled to them is terraced).
        let offset = match (best.checked_sub(1).map(|k| scores[k]), scores.get(best + 1)) {
            (Some(a), Some(&c)) if a.is_finite() && c.is_finite() => {
                let curvature = a - 2.0 * s_best + c;
                if curvature < 0.0 {
                    (0.5 * (a - c) / curvature).clamp(-0.5, 0.5)
                } else {
                    0.0
                }
            }
            _ => 0.0,
        };
        Some(t_best + offset * step)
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
