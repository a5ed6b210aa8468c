//! Batches of camera rays in the normalised frame, drawn from the pixels of a decoded scene.
//!
//! Rays follow [`geom::pixel_center_ray`]: the centre of pixel (col, row) is at
//! (col + 0.5, row + 0.5), lens distortion is removed, directions are unit length. Origins
//! are mapped into the normalised frame with the scene's [`geom::Normalization`]; a uniform
//! scale leaves unit directions unchanged, so `t` along a ray is in normalised units.
//!
//! Directions are computed on the fly from the intrinsics (with Newton undistortion where
//! the camera has distortion): a few hundred flops per ray, negligible next to rendering
//! it, and no per-pixel tables to keep for scenes with many cameras.

use crate::error::RenderError;
use data::Scene;
use engine::encodings::Rng;
use geom::{Intrinsics, Pose};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// An axis-aligned box in f32, for the hot loops of the samplers (the normalised-frame
/// counterpart of [`geom::Aabb`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Aabb32 {
    pub min: [f32; 3],
    pub max: [f32; 3],
}

impl Aabb32 {
    pub fn new(min: [f32; 3], max: [f32; 3]) -> Self {
        Aabb32 { min, max }
    }

    /// The cube `[-half, half]³`.
    pub fn cube(half: f32) -> Self {
        Aabb32 { min: [-half; 3], max: [half; 3] }
    }

    pub fn from_aabb(b: &geom::Aabb) -> Self {
        Aabb32 {
            min: [b.min.x as f32, b.min.y as f32, b.min.z as f32],
            max: [b.max.x as f32, b.max.y as f32, b.max.z as f32],
        }
    }

    pub fn to_aabb(&self) -> geom::Aabb {
        geom::Aabb::new(
            glam::DVec3::new(self.min[0] as f64, self.min[1] as f64, self.min[2] as f64),
            glam::DVec3::new(self.max[0] as f64, self.max[1] as f64, self.max[2] as f64),
        )
    }

    /// True when every bound is finite and `min < max` in every axis.
    pub fn is_valid(&self) -> bool {
        (0..3).all(|k| self.min[k].is_finite() && self.max[k].is_finite() && self.min[k] < self.max[k])
    }

    pub fn extent(&self) -> [f32; 3] {
        [self.max[0] - self.min[0], self.max[1] - self.min[1], self.max[2] - self.min[2]]
    }

    pub fn diagonal(&self) -> f32 {
        let e = self.extent();
        (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt()
    }

    pub fn contains(&self, p: [f32; 3]) -> bool {
        (0..3).all(|k| p[k] >= self.min[k] && p[k] <= self.max[k])
    }

    /// `p` moved onto the box where it lies outside (a no-op inside).
    pub fn clamp(&self, p: [f32; 3]) -> [f32; 3] {
        [
            p[0].clamp(self.min[0], self.max[0]),
            p[1].clamp(self.min[1], self.max[1]),
            p[2].clamp(self.min[2], self.max[2]),
        ]
    }
}

/// Parameters `(t0, t1)` where the ray `o + t·d` enters and leaves `b`, clipped to `t ≥ 0`
/// (a camera inside a room starts at 0); `None` when it misses or is not finite.
pub fn ray_box(o: [f32; 3], d: [f32; 3], b: &Aabb32) -> Option<(f32, f32)> {
    if !o.iter().chain(&d).all(|v| v.is_finite()) {
        return None;
    }
    let mut near = 0.0f32;
    let mut far = f32::INFINITY;
    for k in 0..3 {
        if d[k] == 0.0 {
            // Parallel to this slab: inside it for every t (faces included) or never; this
            // also avoids the 0·∞ = NaN of a ray lying in a face plane.
            if o[k] < b.min[k] || o[k] > b.max[k] {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d[k];
        let a = (b.min[k] - o[k]) * inv;
        let c = (b.max[k] - o[k]) * inv;
        near = near.max(a.min(c));
        far = far.min(a.max(c));
    }
    (near <= far).then_some((near, far))
}

/// Rays as a structure of arrays (f32, normalised frame). Ray `i` owns
/// `origins[3i..3i+3]`, `directions[3i..3i+3]` and `colors[3i..3i+3]`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RayBatch {
    /// Ray origins, n × 3, normalised frame.
    pub origins: Vec<f32>,
    /// Unit directions, n × 3.
    pub directions: Vec<f32>,
    /// Target colours, n × 3, RGB in [0, 1].
    pub colors: Vec<f32>,
    /// Camera-space z of the unit direction: a z-depth `d` is reached at `t = d / z_scale`.
    pub z_scales: Vec<f32>,
    /// Index into `scene.frames` of the image each ray comes from.
    pub frames: Vec<u32>,
    /// Pixel (col, row) of each ray.
    pub pixels: Vec<[u32; 2]>,
}

impl RayBatch {
    pub fn with_capacity(n: usize) -> Self {
        RayBatch {
            origins: Vec::with_capacity(3 * n),
            directions: Vec::with_capacity(3 * n),
            colors: Vec::with_capacity(3 * n),
            z_scales: Vec::with_capacity(n),
            frames: Vec::with_capacity(n),
            pixels: Vec::with_capacity(n),
        }
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    pub fn origin(&self, i: usize) -> [f32; 3] {
        [self.origins[3 * i], self.origins[3 * i + 1], self.origins[3 * i + 2]]
    }

    pub fn direction(&self, i: usize) -> [f32; 3] {
        [self.directions[3 * i], self.directions[3 * i + 1], self.directions[3 * i + 2]]
    }

    pub fn color(&self, i: usize) -> [f32; 3] {
        [self.colors[3 * i], self.colors[3 * i + 1], self.colors[3 * i + 2]]
    }

    /// Appends one ray.
    pub fn push(
        &mut self,
        origin: [f32; 3],
        direction: [f32; 3],
        color: [f32; 3],
        z_scale: f32,
        frame: u32,
        pixel: [u32; 2],
    ) {
        self.origins.extend_from_slice(&origin);
        self.directions.extend_from_slice(&direction);
        self.colors.extend_from_slice(&color);
        self.z_scales.push(z_scale);
        self.frames.push(frame);
        self.pixels.push(pixel);
    }

    /// Appends every ray of `other` (e.g. source-view rays after the reference rays).
    pub fn append(&mut self, other: &RayBatch) {
        self.origins.extend_from_slice(&other.origins);
        self.directions.extend_from_slice(&other.directions);
        self.colors.extend_from_slice(&other.colors);
        self.z_scales.extend_from_slice(&other.z_scales);
        self.frames.extend_from_slice(&other.frames);
        self.pixels.extend_from_slice(&other.pixels);
    }
}

/// One frame's camera as the sampler needs it.
#[derive(Debug, Clone, Copy)]
struct FrameCamera {
    intrinsics: Intrinsics,
    pose: Pose,
}

/// Draws rays from the pixels of a decoded scene's training frames.
///
/// Sampling is uniform over all training pixels (a frame with more pixels is drawn more
/// often) and deterministic for a given [`Rng`] state.
#[derive(Debug, Clone)]
pub struct RaySampler<'a> {
    scene: &'a Scene,
    cameras: Vec<FrameCamera>,
    /// Training frames, indices into `scene.frames`.
    train: Vec<usize>,
    /// `starts[k]` is the number of training pixels before training frame `k`; the last
    /// entry is the total.
    starts: Vec<u64>,
}

impl<'a> RaySampler<'a> {
    /// Checks that every frame has a decoded image of its camera's size and a valid camera,
    /// and that there is at least one training frame.
    pub fn new(scene: &'a Scene) -> Result<Self, RenderError> {
        let frames = scene.frames.len();
        if scene.images.len() != frames {
            return Err(RenderError::NotDecoded { frames, images: scene.images.len() });
        }
        let scale = scene.normalization.scale;
        if !(scale > 0.0) || !scale.is_finite() {
            return Err(RenderError::InvalidNormalization { scale });
        }
        let mut cameras = Vec::with_capacity(frames);
        for (index, (f, img)) in scene.frames.iter().zip(&scene.images).enumerate() {
            let k = f.intrinsics;
            k.validate().map_err(|reason| RenderError::InvalidCamera { index, name: f.name.clone(), reason })?;
            if img.width != k.width
                || img.height != k.height
                || img.data.len() != 3 * k.width as usize * k.height as usize
            {
                return Err(RenderError::ImageSizeMismatch {
                    index,
                    name: f.name.clone(),
                    image_width: img.width,
                    image_height: img.height,
                    camera_width: k.width,
                    camera_height: k.height,
                });
            }
            let pose_finite =
                f.pose.rotation.to_cols_array().iter().chain(&f.pose.translation.to_array()).all(|v| v.is_finite());
            if !pose_finite {
                return Err(RenderError::InvalidCamera {
                    index,
                    name: f.name.clone(),
                    reason: "the pose contains a non-finite number".into(),
                });
            }
            cameras.push(FrameCamera { intrinsics: k, pose: f.pose });
        }
        let train = scene.train_indices();
        if train.is_empty() {
            return Err(RenderError::NoTrainingFrames { frames });
        }
        let mut starts = Vec::with_capacity(train.len() + 1);
        let mut total = 0u64;
        for &i in &train {
            starts.push(total);
            total += cameras[i].intrinsics.width as u64 * cameras[i].intrinsics.height as u64;
        }
        starts.push(total);
        Ok(RaySampler { scene, cameras, train, starts })
    }

    /// The scene rays are drawn from.
    pub fn scene(&self) -> &'a Scene {
        self.scene
    }

    /// Indices into `scene.frames` of the frames [`RaySampler::sample`] draws from.
    pub fn train_frames(&self) -> &[usize] {
        &self.train
    }

    /// Number of training pixels (rays one epoch holds).
    pub fn num_train_pixels(&self) -> u64 {
        self.starts.last().copied().unwrap_or(0)
    }

    /// `n` rays through uniformly random pixels of the training frames.
    pub fn sample(&self, n: usize, rng: &mut Rng) -> RayBatch {
        let total = self.num_train_pixels();
        let mut batch = RayBatch::with_capacity(n);
        for _ in 0..n {
            // Modulo bias is below 2⁻³⁰ for any image collection that fits in memory.
            let u = rng.next_u64() % total;
            // The training frame whose pixel range holds `u`: the last start ≤ u.
            let k = self.starts.partition_point(|&s| s <= u) - 1;
            let frame = self.train[k];
            let p = u - self.starts[k];
            let w = self.cameras[frame].intrinsics.width as u64;
            self.push_ray(&mut batch, frame, (p % w) as u32, (p / w) as u32);
        }
        batch
    }

    /// `count` square patches of `size × size` rays whose pixels are `stride` apart (the
    /// depth-consistency patches of the paper's §3.3). Patch `k` owns rays
    /// `k·size²..(k+1)·size²`, row-major within the patch. Patch positions are uniform over
    /// all places a patch fits in the training frames.
    pub fn sample_patches(&self, count: usize, size: u32, stride: u32, rng: &mut Rng) -> Result<RayBatch, RenderError> {
        let size = size.max(1);
        let stride = stride.max(1);
        let span = (size as u64 - 1) * stride as u64 + 1;
        // Number of top-left corners that keep the patch inside each training frame.
        let fits: Vec<(u64, u64)> = self
            .train
            .iter()
            .map(|&i| {
                let k = &self.cameras[i].intrinsics;
                let (w, h) = (k.width as u64, k.height as u64);
                if span > w || span > h {
                    (0, 0)
                } else {
                    (w - span + 1, h - span + 1)
                }
            })
            .collect();
        let mut starts = Vec::with_capacity(fits.len() + 1);
        let mut total = 0u64;
        for &(cw, ch) in &fits {
            starts.push(total);
            total += cw * ch;
        }
        if total == 0 {
            return Err(RenderError::PatchTooLarge { size, stride, span });
        }
        let mut batch = RayBatch::with_capacity(count * (size * size) as usize);
        for _ in 0..count {
            let u = rng.next_u64() % total;
            let k = starts.partition_point(|&s| s <= u) - 1;
            let p = u - starts[k];
            let (c0, r0) = ((p % fits[k].0) as u32, (p / fits[k].0) as u32);
            for dr in 0..size {
                for dc in 0..size {
                    self.push_ray(&mut batch, self.train[k], c0 + dc * stride, r0 + dr * stride);
                }
            }
        }
        Ok(batch)
    }

    /// Every pixel-centre ray of frame `index` (any frame, held-out ones included), in
    /// row-major order, with the image's colours as targets.
    pub fn frame_rays(&self, index: usize) -> Result<RayBatch, RenderError> {
        self.frame_rays_binned(index, 1)
    }

    /// Frame `index` seen at `1/bin` of its size: one ray through the centre of each
    /// `bin`×`bin` block of pixels (the image cropped to whole blocks), row-major over the
    /// blocks, with the block's mean colour as the target and its centre pixel in
    /// `pixels`. `bin` 1 is [`RaySampler::frame_rays`].
    pub fn frame_rays_binned(&self, index: usize, bin: u32) -> Result<RayBatch, RenderError> {
        let cam = self.camera(index)?;
        let bin = bin.max(1);
        let (w, h) = (cam.intrinsics.width / bin, cam.intrinsics.height / bin);
        let rows: Vec<RayBatch> = (0..h)
            .into_par_iter()
            .map(|row| {
                let mut b = RayBatch::with_capacity(w as usize);
                for col in 0..w {
                    if bin == 1 {
                        self.push_ray(&mut b, index, col, row);
                    } else {
                        self.push_block_ray(&mut b, index, col, row, bin);
                    }
                }
                b
            })
            .collect();
        let mut batch = RayBatch::with_capacity(w as usize * h as usize);
        for r in &rows {
            batch.append(r);
        }
        Ok(batch)
    }

    /// The dataset's metric depth at the pixels of rays `0..n` of `rays` as the parameter
    /// `t` along each ray (normalised units: a z-depth `d` is reached at `t = d·scale /
    /// z_scale`); `None` where the frame has no metric depth or the pixel none.
    pub fn metric_depth_targets(&self, rays: &RayBatch, n: usize) -> Vec<Option<f32>> {
        let scene = self.scene;
        let scale = scene.normalization.scale;
        (0..n.min(rays.len()))
            .map(|i| {
                let d = scene.depths.get(rays.frames[i] as usize)?.as_ref()?;
                if d.kind != data::DepthKind::Metric {
                    return None;
                }
                let [col, row] = rays.pixels[i];
                Some((d.get(col, row)? * scale) as f32 / rays.z_scales[i])
            })
            .collect()
    }

    /// The rays through the given pixels (col, row) of frame `index`.
    pub fn rays_at(&self, index: usize, pixels: &[[u32; 2]]) -> Result<RayBatch, RenderError> {
        let cam = self.camera(index)?;
        let (width, height) = (cam.intrinsics.width, cam.intrinsics.height);
        let mut batch = RayBatch::with_capacity(pixels.len());
        for &[col, row] in pixels {
            if col >= width || row >= height {
                return Err(RenderError::PixelOutOfRange { index, col, row, width, height });
            }
            self.push_ray(&mut batch, index, col, row);
        }
        Ok(batch)
    }

    fn camera(&self, index: usize) -> Result<&FrameCamera, RenderError> {
        self.cameras.get(index).ok_or(RenderError::FrameOutOfRange { index, frames: self.cameras.len() })
    }

    /// The ray through the centre of block (col, row) of `bin`×`bin` pixels, its target the
    /// block's mean colour.
    fn push_block_ray(&self, batch: &mut RayBatch, frame: usize, col: u32, row: u32, bin: u32) {
        let cam = &self.cameras[frame];
        let (x0, y0) = (col * bin, row * bin);
        let centre = glam::DVec2::new(x0 as f64 + 0.5 * bin as f64, y0 as f64 + 0.5 * bin as f64);
        let ray = geom::pixel_ray(&cam.intrinsics, &cam.pose, centre);
        let img = &self.scene.images[frame];
        let mut mean = [0.0f32; 3];
        for y in y0..y0 + bin {
            for x in x0..x0 + bin {
                let c = img.get(x, y);
                (0..3).for_each(|k| mean[k] += c[k]);
            }
        }
        let n = (bin * bin) as f32;
        self.push_world_ray(batch, frame, &ray, mean.map(|v| v / n), [x0 + bin / 2, y0 + bin / 2]);
    }

    /// Appends the ray of a pixel already known to lie inside frame `frame`.
    fn push_ray(&self, batch: &mut RayBatch, frame: usize, col: u32, row: u32) {
        let cam = &self.cameras[frame];
        let ray = geom::pixel_center_ray(&cam.intrinsics, &cam.pose, col, row);
        self.push_world_ray(batch, frame, &ray, self.scene.images[frame].get(col, row), [col, row]);
    }

    /// Appends a world-frame ray of frame `frame`, mapped into the normalised frame, with
    /// its target colour and the pixel it stands for.
    fn push_world_ray(&self, batch: &mut RayBatch, frame: usize, ray: &geom::Ray, color: [f32; 3], pixel: [u32; 2]) {
        let o = self.scene.normalization.to_normalized(ray.origin);
        let d = ray.direction;
        batch.push(
            [o.x as f32, o.y as f32, o.z as f32],
            [d.x as f32, d.y as f32, d.z as f32],
            color,
            ray.z_scale as f32,
            frame as u32,
            pixel,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_box_matches_geom() {
        let b = Aabb32::cube(1.0);
        let (n, f) = ray_box([-3.0, 0.0, 0.0], [1.0, 0.0, 0.0], &b).unwrap();
        assert!((n - 2.0).abs() < 1e-6 && (f - 4.0).abs() < 1e-6);
        let (n, f) = ray_box([0.0; 3], [0.0, 1.0, 0.0], &b).unwrap();
        assert!(n == 0.0 && (f - 1.0).abs() < 1e-6);
        assert!(ray_box([-3.0, 2.0, 0.0], [1.0, 0.0, 0.0], &b).is_none());
        // In a face plane: the ray grazes the box.
        let (n, f) = ray_box([-3.0, 1.0, 0.0], [1.0, 0.0, 0.0], &b).unwrap();
        assert!((n - 2.0).abs() < 1e-6 && (f - 4.0).abs() < 1e-6);
        // Pointing away from the box, or not a ray at all.
        assert!(ray_box([3.0, 0.0, 0.0], [1.0, 0.0, 0.0], &b).is_none());
        assert!(ray_box([0.0; 3], [f32::NAN, 0.0, 0.0], &b).is_none());
        let mut rng = Rng::new(3);
        let gb = b.to_aabb();
        for _ in 0..200 {
            let o = [rng.range(-3.0, 3.0), rng.range(-3.0, 3.0), rng.range(-3.0, 3.0)];
            let d = glam::DVec3::new(rng.normal() as f64, rng.normal() as f64, rng.normal() as f64).normalize();
            let ours = ray_box(o, [d.x as f32, d.y as f32, d.z as f32], &b);
            let theirs = gb.intersect_ray(glam::DVec3::new(o[0] as f64, o[1] as f64, o[2] as f64), d);
            match (ours, theirs) {
                (Some(a), Some(g)) => {
                    assert!((a.0 as f64 - g.0).abs() < 1e-5 && (a.1 as f64 - g.1).abs() < 1e-5, "{a:?} {g:?}")
                }
                (None, None) => {}
                // A ray that grazes an edge may be decided differently in f32 and f64.
                (a, g) => {
                    assert!(g.map(|g| g.1 - g.0 < 1e-5).unwrap_or(true) && a.map(|a| a.1 - a.0 < 1e-5).unwrap_or(true))
                }
            }
        }
    }
}
