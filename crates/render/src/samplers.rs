//! Points along rays: stratified sampling at a fixed step inside a box (TensoRF's
//! `sample_ray`), and the same with empty-space skipping by an [`OccupancyGrid`].
//!
//! Ray `i` owns samples `offsets[i]..offsets[i + 1]` of the flattened [`Samples`]. The
//! samples of a ray sit at `t_k = t0 + (k + j)·step`, `k = 0, 1, …` while `t_k < t1`, where
//! `[t0, t1]` is the ray's `[near, far]` clipped to the box and `j ∈ [0, 1)` is one jitter
//! per ray (0 without jitter). Each sample stands for the interval `[t_k, t_k + step)`,
//! so every delta is `step`.
//!
//! ```
//! use render::{Aabb32, StepSampler, Rng};
//! let sampler = StepSampler::new(Aabb32::cube(1.0), 0.1, 64, true).unwrap();
//! let s = sampler.sample(&[-2.0, 0.0, 0.0], &[1.0, 0.0, 0.0], 0.0, 10.0, &mut Rng::new(0));
//! assert_eq!(s.num_rays(), 1);
//! assert_eq!(s.len(), 20); // the 2-unit chord at a 0.1 step
//! ```

use crate::error::RenderError;
use crate::rays::{ray_box, Aabb32};
use engine::encodings::Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Rays per task when sampling in parallel.
const CHUNK_RAYS: usize = 256;
/// Below this many rays one thread is faster than spreading the work.
const PARALLEL_MIN_RAYS: usize = 2048;

/// Samples of many rays, flattened.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Samples {
    /// `n_rays + 1` entries; ray `i` owns samples `offsets[i]..offsets[i + 1]`.
    pub offsets: Vec<u32>,
    /// Sample positions, m × 3.
    pub positions: Vec<f32>,
    /// Ray parameter of each sample.
    pub t: Vec<f32>,
    /// Length of the ray interval each sample stands for.
    pub deltas: Vec<f32>,
}

impl Samples {
    /// No samples on any of `n_rays` rays.
    pub fn empty(n_rays: usize) -> Self {
        Samples { offsets: vec![0; n_rays + 1], ..Default::default() }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    pub fn num_rays(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// The samples of ray `i`.
    pub fn range(&self, i: usize) -> std::ops::Range<usize> {
        self.offsets[i] as usize..self.offsets[i + 1] as usize
    }

    /// Repeats a per-ray value of `dim` numbers for each of the ray's samples (e.g. view
    /// directions for a colour field): m × dim.
    pub fn expand(&self, per_ray: &[f32], dim: usize) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.len() * dim);
        for i in 0..self.num_rays() {
            let v = &per_ray[i * dim..(i + 1) * dim];
            for _ in self.range(i) {
                out.extend_from_slice(v);
            }
        }
        out
    }

    /// Index of the ray each sample belongs to.
    pub fn ray_indices(&self) -> Vec<u32> {
        let mut out = Vec::with_capacity(self.len());
        for i in 0..self.num_rays() {
            out.extend(std::iter::repeat_n(i as u32, self.range(i).len()));
        }
        out
    }

    /// Appends `other`'s rays after this one's.
    pub fn append(&mut self, other: &Samples) {
        if self.offsets.is_empty() {
            self.offsets.push(0);
        }
        let base = self.t.len() as u32;
        self.offsets.extend(other.offsets.iter().skip(1).map(|o| o + base));
        self.positions.extend_from_slice(&other.positions);
        self.t.extend_from_slice(&other.t);
        self.deltas.extend_from_slice(&other.deltas);
    }
}

/// The sampling step TensoRF uses for a grid of `resolution` cells over `bounds`: `ratio`
/// times the mean cell edge, with the cell edge `extent / (resolution − 1)` as TensoRF's
/// `units` (TensoRF's `step_ratio` is 0.5, two samples per cell).
pub fn grid_step(bounds: &Aabb32, resolution: [u32; 3], ratio: f32) -> f32 {
    let e = bounds.extent();
    let unit: f32 = (0..3).map(|k| e[k] / (resolution[k].max(2) - 1) as f32).sum::<f32>() / 3.0;
    unit * ratio
}

/// How far each ray is sampled before clipping to the box.
#[derive(Debug, Clone, Copy)]
pub enum RayRange<'a> {
    /// The same `[near, far]` for every ray.
    All { near: f32, far: f32 },
    /// A `[near[i], far[i]]` per ray (e.g. a segment around a depth).
    PerRay { near: &'a [f32], far: &'a [f32] },
}

impl RayRange<'_> {
    fn get(&self, i: usize) -> (f32, f32) {
        match *self {
            RayRange::All { near, far } => (near, far),
            RayRange::PerRay { near, far } => (near[i], far[i]),
        }
    }
}

/// Stratified sampling at a fixed step inside a box.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepSampler {
    bounds: Aabb32,
    step: f32,
    max_samples: usize,
    jitter: bool,
}

impl StepSampler {
    /// A sampler in `bounds` at `step` (normalised units), at most `max_samples` per ray
    /// (the nearest ones are kept), jittering the first sample of each ray when `jitter`.
    pub fn new(bounds: Aabb32, step: f32, max_samples: usize, jitter: bool) -> Result<Self, RenderError> {
        if !(step > 0.0) || !step.is_finite() {
            return Err(RenderError::InvalidStep(step));
        }
        if !bounds.is_valid() {
            return Err(RenderError::InvalidBox { min: bounds.min, max: bounds.max });
        }
        Ok(StepSampler { bounds, step, max_samples, jitter })
    }

    pub fn bounds(&self) -> &Aabb32 {
        &self.bounds
    }

    pub fn step(&self) -> f32 {
        self.step
    }

    pub fn max_samples(&self) -> usize {
        self.max_samples
    }

    pub fn jitter(&self) -> bool {
        self.jitter
    }

    /// The same sampler with jitter on or off (on for training, off for evaluation).
    pub fn with_jitter(mut self, jitter: bool) -> Self {
        self.jitter = jitter;
        self
    }

    /// Samples rays `origins`/`directions` (n × 3 each) within `[near, far]`.
    pub fn sample(&self, origins: &[f32], directions: &[f32], near: f32, far: f32, rng: &mut Rng) -> Samples {
        self.sample_with(origins, directions, RayRange::All { near, far }, None, rng)
    }

    /// As [`StepSampler::sample`], dropping the samples that fall in empty cells of `grid`.
    /// The kept samples are exactly those of `sample` (same `t`, same deltas) for the same
    /// `rng` state, so skipping changes nothing where the field is empty.
    pub fn sample_occupied(
        &self,
        origins: &[f32],
        directions: &[f32],
        near: f32,
        far: f32,
        grid: &OccupancyGrid,
        rng: &mut Rng,
    ) -> Samples {
        self.sample_with(origins, directions, RayRange::All { near, far }, Some(grid), rng)
    }

    /// The general form: per-ray ranges and optional empty-space skipping. One jitter value
    /// per ray is drawn from `rng` (in ray order, before any parallel work) when jitter is on.
    pub fn sample_with(
        &self,
        origins: &[f32],
        directions: &[f32],
        range: RayRange<'_>,
        grid: Option<&OccupancyGrid>,
        rng: &mut Rng,
    ) -> Samples {
        let n = origins.len() / 3;
        assert_eq!(directions.len(), 3 * n, "directions must be n × 3 like origins");
        if let RayRange::PerRay { near, far } = range {
            assert!(near.len() == n && far.len() == n, "per-ray ranges must have one entry per ray");
        }
        let jitter: Vec<f32> = if self.jitter { (0..n).map(|_| rng.uniform()).collect() } else { Vec::new() };
        let run = |r: std::ops::Range<usize>| {
            let mut s = Samples { offsets: Vec::with_capacity(r.len() + 1), ..Default::default() };
            s.offsets.push(0);
            for i in r {
                let j = if self.jitter { jitter[i] } else { 0.0 };
                self.sample_ray(origins, directions, i, range.get(i), j, grid, &mut s);
                s.offsets.push(s.t.len() as u32);
            }
            s
        };
        if n < PARALLEL_MIN_RAYS {
            let mut s = run(0..n);
            if s.offsets.is_empty() {
                s.offsets.push(0);
            }
            return s;
        }
        let parts: Vec<Samples> = (0..n.div_ceil(CHUNK_RAYS))
            .into_par_iter()
            .map(|c| run(c * CHUNK_RAYS..((c + 1) * CHUNK_RAYS).min(n)))
            .collect();
        let total: usize = parts.iter().map(|p| p.len()).sum();
        let mut out = Samples {
            offsets: Vec::with_capacity(n + 1),
            positions: Vec::with_capacity(3 * total),
            t: Vec::with_capacity(total),
            deltas: Vec::with_capacity(total),
        };
        out.offsets.push(0);
        for p in &parts {
            out.append(p);
        }
        out
    }

    fn sample_ray(
        &self,
        origins: &[f32],
        directions: &[f32],
        i: usize,
        (near, far): (f32, f32),
        jitter: f32,
        grid: Option<&OccupancyGrid>,
        out: &mut Samples,
    ) {
        let o = [origins[3 * i], origins[3 * i + 1], origins[3 * i + 2]];
        let d = [directions[3 * i], directions[3 * i + 1], directions[3 * i + 2]];
        let Some((b0, b1)) = ray_box(o, d, &self.bounds) else { return };
        let t0 = near.max(b0);
        let t1 = far.min(b1);
        if !(t1 > t0) {
            return;
        }
        // Samples k with t0 + (k + j)·step < t1; the float count is only an upper bound, the
        // loop below enforces the condition exactly.
        let count = ((t1 - t0) / self.step - jitter).ceil().max(0.0).min(self.max_samples as f32) as usize;
        for k in 0..count {
            let t = t0 + (k as f32 + jitter) * self.step;
            if !(t < t1) {
                break;
            }
            // The clamp only moves points that rounding put an ulp outside the box.
            let p = self.bounds.clamp([o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]]);
            if let Some(g) = grid {
                if !g.is_occupied(p) {
                    continue;
                }
            }
            out.positions.extend_from_slice(&p);
            out.t.push(t);
            out.deltas.push(self.step);
        }
    }
}

/// A dense occupancy bitfield over a box, for empty-space skipping.
///
/// Cell `(x, y, z)` of a `res[0] × res[1] × res[2]` grid covers
/// `min + [x, x+1)·cell` (per axis); it is occupied when the user's function, evaluated at
/// its centre, exceeds the threshold. Points outside the box are empty.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OccupancyGrid {
    bounds: Aabb32,
    res: [u32; 3],
    /// One bit per cell, x fastest.
    bits: Vec<u64>,
}

/// Cell centres handed to the occupancy function per call, to bound its memory.
const BUILD_CHUNK: usize = 1 << 16;

impl OccupancyGrid {
    /// Every cell occupied (no skipping).
    pub fn full(bounds: Aabb32, res: [u32; 3]) -> Result<Self, RenderError> {
        let mut g = Self::empty(bounds, res)?;
        let cells = g.num_cells();
        for c in 0..cells {
            g.bits[c / 64] |= 1 << (c % 64);
        }
        Ok(g)
    }

    /// No cell occupied.
    pub fn empty(bounds: Aabb32, res: [u32; 3]) -> Result<Self, RenderError> {
        if !bounds.is_valid() {
            return Err(RenderError::InvalidBox { min: bounds.min, max: bounds.max });
        }
        if res.iter().any(|&r| r == 0 || r > 2048) {
            return Err(RenderError::InvalidResolution(res));
        }
        let cells = res[0] as usize * res[1] as usize * res[2] as usize;
        Ok(OccupancyGrid { bounds, res, bits: vec![0; cells.div_ceil(64)] })
    }

    /// Evaluates `value(positions) -> values` (positions m × 3, one value per position,
    /// e.g. the prior's alpha) at every cell centre, in chunks, and marks the cells whose
    /// value exceeds `threshold`. A non-finite value marks its cell occupied: skipping must
    /// never drop geometry because of a numerical fault.
    pub fn build<F>(bounds: Aabb32, res: [u32; 3], threshold: f32, mut value: F) -> Result<Self, RenderError>
    where
        F: FnMut(&[f32]) -> Vec<f32>,
    {
        let mut g = Self::empty(bounds, res)?;
        let cells = g.num_cells();
        let mut positions = Vec::with_capacity(3 * BUILD_CHUNK.min(cells));
        let mut start = 0;
        while start < cells {
            let end = (start + BUILD_CHUNK).min(cells);
            positions.clear();
            for c in start..end {
                positions.extend_from_slice(&g.cell_center(g.cell_coords(c)));
            }
            let v = value(&positions);
            if v.len() != end - start {
                return Err(RenderError::OccupancyLength { expected: end - start, got: v.len() });
            }
            for (k, a) in v.iter().enumerate() {
                if *a > threshold || !a.is_finite() {
                    let c = start + k;
                    g.bits[c / 64] |= 1 << (c % 64);
                }
            }
            start = end;
        }
        Ok(g)
    }

    pub fn bounds(&self) -> &Aabb32 {
        &self.bounds
    }

    pub fn resolution(&self) -> [u32; 3] {
        self.res
    }

    pub fn num_cells(&self) -> usize {
        self.res[0] as usize * self.res[1] as usize * self.res[2] as usize
    }

    /// Number of occupied cells.
    pub fn count_occupied(&self) -> usize {
        self.bits.iter().map(|b| b.count_ones() as usize).sum()
    }

    /// Edge lengths of one cell.
    pub fn cell_size(&self) -> [f32; 3] {
        let e = self.bounds.extent();
        [e[0] / self.res[0] as f32, e[1] / self.res[1] as f32, e[2] / self.res[2] as f32]
    }

    /// The centre of cell `(x, y, z)`.
    pub fn cell_center(&self, c: [u32; 3]) -> [f32; 3] {
        let s = self.cell_size();
        [
            self.bounds.min[0] + (c[0] as f32 + 0.5) * s[0],
            self.bounds.min[1] + (c[1] as f32 + 0.5) * s[1],
            self.bounds.min[2] + (c[2] as f32 + 0.5) * s[2],
        ]
    }

    /// The cell holding `p`, `None` outside the box. Points on the upper faces belong to
    /// the last cell.
    pub fn cell_of(&self, p: [f32; 3]) -> Option<[u32; 3]> {
        if !self.bounds.contains(p) {
            return None;
        }
        let mut c = [0u32; 3];
        for k in 0..3 {
            let f = (p[k] - self.bounds.min[k]) / (self.bounds.max[k] - self.bounds.min[k]) * self.res[k] as f32;
            c[k] = (f as u32).min(self.res[k] - 1);
        }
        Some(c)
    }

    pub fn is_occupied(&self, p: [f32; 3]) -> bool {
        self.cell_of(p).is_some_and(|c| self.get(c))
    }

    /// Whether cell `(x, y, z)` is occupied.
    pub fn get(&self, c: [u32; 3]) -> bool {
        let i = self.cell_index(c);
        self.bits[i / 64] >> (i % 64) & 1 == 1
    }

    pub fn set(&mut self, c: [u32; 3], occupied: bool) {
        let i = self.cell_index(c);
        if occupied {
            self.bits[i / 64] |= 1 << (i % 64);
        } else {
            self.bits[i / 64] &= !(1 << (i % 64));
        }
    }

    /// The grid with every cell within `cells` (Chebyshev distance) of an occupied cell
    /// occupied: TensoRF max-pools its alpha mask with a 3³ kernel (`cells = 1`) so that
    /// sampling near a surface is never skipped.
    pub fn dilated(&self, cells: u32) -> Self {
        let mut out = self.clone();
        let r = cells as i64;
        if r == 0 {
            return out;
        }
        // Separable: a Chebyshev ball is a box, so dilate along x, then y, then z.
        for axis in 0..3 {
            let src = out.clone();
            for c in 0..self.num_cells() {
                let cc = self.cell_coords(c);
                if src.get(cc) {
                    continue;
                }
                let lo = (cc[axis] as i64 - r).max(0);
                let hi = (cc[axis] as i64 + r).min(self.res[axis] as i64 - 1);
                let hit = (lo..=hi).any(|v| {
                    let mut q = cc;
                    q[axis] = v as u32;
                    src.get(q)
                });
                if hit {
                    out.set(cc, true);
                }
            }
        }
        out
    }

    /// The smallest box made of whole cells holding every occupied cell (TensoRF shrinks
    /// its box to it); `None` when nothing is occupied.
    pub fn occupied_bounds(&self) -> Option<Aabb32> {
        let mut lo = [u32::MAX; 3];
        let mut hi = [0u32; 3];
        let mut any = false;
        for c in 0..self.num_cells() {
            if self.bits[c / 64] >> (c % 64) & 1 == 1 {
                let cc = self.cell_coords(c);
                for k in 0..3 {
                    lo[k] = lo[k].min(cc[k]);
                    hi[k] = hi[k].max(cc[k]);
                }
                any = true;
            }
        }
        if !any {
            return None;
        }
        let s = self.cell_size();
        let min = [0, 1, 2].map(|k| self.bounds.min[k] + lo[k] as f32 * s[k]);
        let max = [0, 1, 2].map(|k| {
            if hi[k] + 1 == self.res[k] {
                self.bounds.max[k]
            } else {
                self.bounds.min[k] + (hi[k] + 1) as f32 * s[k]
            }
        });
        Some(Aabb32 { min, max })
    }

    fn cell_index(&self, c: [u32; 3]) -> usize {
        c[0] as usize + self.res[0] as usize * (c[1] as usize + self.res[1] as usize * c[2] as usize)
    }

    /// The coordinates of the cell at flat index `i` (x fastest).
    pub fn cell_coords(&self, i: usize) -> [u32; 3] {
        let (rx, ry) = (self.res[0] as usize, self.res[1] as usize);
        [(i % rx) as u32, ((i / rx) % ry) as u32, (i / (rx * ry)) as u32]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Random rays, half starting outside the box, half inside.
    fn rays(n: usize, rng: &mut Rng) -> (Vec<f32>, Vec<f32>) {
        let mut o = Vec::new();
        let mut d = Vec::new();
        for i in 0..n {
            let r = if i % 2 == 0 { 3.0 } else { 0.9 };
            o.extend([rng.range(-r, r), rng.range(-r, r), rng.range(-r, r)]);
            // Point roughly at the origin so most rays cross the box.
            let target = [rng.range(-0.5, 0.5), rng.range(-0.5, 0.5), rng.range(-0.5, 0.5)];
            let v = [target[0] - o[3 * i], target[1] - o[3 * i + 1], target[2] - o[3 * i + 2]];
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-3);
            d.extend(v.map(|x| x / l));
        }
        (o, d)
    }

    #[test]
    fn samples_stay_in_the_box_at_the_step() {
        let bounds = Aabb32::new([-1.0, -0.5, -0.8], [1.0, 0.7, 0.6]);
        let step = grid_step(&bounds, [64, 64, 64], 0.5);
        let sampler = StepSampler::new(bounds, step, 4096, true).unwrap();
        let mut rng = Rng::new(1);
        // Enough rays for the parallel path.
        let (o, d) = rays(3000, &mut rng);
        let (near, far) = (0.3, 4.0);
        let s = sampler.sample(&o, &d, near, far, &mut Rng::new(2));
        assert_eq!(s.num_rays(), 3000);
        assert_eq!(s.positions.len(), 3 * s.len());
        let mut nonempty = 0;
        for i in 0..s.num_rays() {
            let oi = [o[3 * i], o[3 * i + 1], o[3 * i + 2]];
            let di = [d[3 * i], d[3 * i + 1], d[3 * i + 2]];
            let r = s.range(i);
            let Some((b0, b1)) = ray_box(oi, di, &bounds) else {
                assert!(r.is_empty());
                continue;
            };
            let (t0, t1) = (b0.max(near), b1.min(far));
            if r.is_empty() {
                // Only chords shorter than a step can be missed.
                assert!(t1 - t0 < step, "ray {i}: [{t0}, {t1}] got no samples");
                continue;
            }
            nonempty += 1;
            let ts = &s.t[r.clone()];
            assert!(ts[0] >= t0 && ts[0] < t0 + step, "ray {i}: first sample {} outside [{t0}, {t0}+step)", ts[0]);
            assert!(*ts.last().unwrap() < t1);
            // The whole chord is covered: the next sample would fall beyond it.
            assert!(ts.last().unwrap() + step >= t1 - 1e-5);
            for w in ts.windows(2) {
                assert!((w[1] - w[0] - step).abs() < 1e-5);
            }
            for k in r {
                assert_eq!(s.deltas[k], step);
                let p = [s.positions[3 * k], s.positions[3 * k + 1], s.positions[3 * k + 2]];
                assert!(bounds.contains(p), "{p:?}");
                for a in 0..3 {
                    assert!((p[a] - (oi[a] + s.t[k] * di[a])).abs() < 1e-5);
                }
            }
        }
        assert!(nonempty > 2000);
        // Same seed, same samples; no jitter starts every ray at its entry point.
        assert_eq!(s, sampler.sample(&o, &d, near, far, &mut Rng::new(2)));
        let fixed = sampler.with_jitter(false).sample(&o, &d, near, far, &mut Rng::new(2));
        for i in 0..fixed.num_rays() {
            if let (Some((b0, _)), Some(k)) = (
                ray_box([o[3 * i], o[3 * i + 1], o[3 * i + 2]], [d[3 * i], d[3 * i + 1], d[3 * i + 2]], &bounds),
                fixed.range(i).next(),
            ) {
                assert_eq!(fixed.t[k], b0.max(near));
            }
        }
    }

    #[test]
    fn max_samples_keeps_the_nearest() {
        let sampler = StepSampler::new(Aabb32::cube(1.0), 0.01, 10, false).unwrap();
        let s = sampler.sample(&[-2.0, 0.0, 0.0], &[1.0, 0.0, 0.0], 0.0, 100.0, &mut Rng::new(0));
        assert_eq!(s.len(), 10);
        assert!((s.t[0] - 1.0).abs() < 1e-6 && (s.t[9] - 1.09).abs() < 1e-5);
        let ranges = sampler.sample_with(
            &[-2.0, 0.0, 0.0, -2.0, 0.0, 0.0],
            &[1.0, 0.0, 0.0, 1.0, 0.0, 0.0],
            RayRange::PerRay { near: &[1.5, 0.0], far: &[1.52, 0.5] },
            None,
            &mut Rng::new(0),
        );
        // The second ray's range ends before the box.
        assert_eq!(ranges.offsets, vec![0, 2, 2]);
        assert!(StepSampler::new(Aabb32::cube(1.0), 0.0, 10, false).is_err());
        assert!(StepSampler::new(Aabb32::cube(1.0), f32::NAN, 10, false).is_err());
        assert!(StepSampler::new(Aabb32::new([0.0; 3], [0.0, 1.0, 1.0]), 0.1, 10, false).is_err());
    }

    /// Alpha of a ball of radius 0.45 around (0.2, 0, 0): 1 inside, 0 outside.
    fn ball(p: &[f32]) -> Vec<f32> {
        p.chunks(3)
            .map(|q| (((q[0] - 0.2).powi(2) + q[1] * q[1] + q[2] * q[2]) < 0.45f32.powi(2)) as u8 as f32)
            .collect()
    }

    #[test]
    fn occupancy_grid_marks_cells_by_their_centre() {
        let bounds = Aabb32::cube(1.0);
        let g = OccupancyGrid::build(bounds, [16, 12, 20], 0.5, ball).unwrap();
        let mut occupied = 0;
        for z in 0..20 {
            for y in 0..12 {
                for x in 0..16 {
                    let c = g.cell_center([x, y, z]);
                    let inside = ball(&c)[0] > 0.5;
                    assert_eq!(g.get([x, y, z]), inside);
                    assert_eq!(g.is_occupied(c), inside);
                    assert_eq!(g.cell_of(c), Some([x, y, z]));
                    occupied += inside as usize;
                }
            }
        }
        assert_eq!(g.count_occupied(), occupied);
        assert!(occupied > 0);
        assert!(!g.is_occupied([1.5, 0.0, 0.0]));
        // The occupied box holds every occupied centre and lies within the ball's box plus a cell.
        let ob = g.occupied_bounds().unwrap();
        let cs = g.cell_size();
        for k in 0..3 {
            let (lo, hi) = if k == 0 { (-0.25, 0.65) } else { (-0.45, 0.45) };
            assert!(ob.min[k] >= lo - cs[k] && ob.max[k] <= hi + cs[k], "{ob:?}");
        }
        // NaN is occupied; a wrong count of values is an error.
        let nan = OccupancyGrid::build(bounds, [2, 2, 2], 0.5, |p| vec![f32::NAN; p.len() / 3]).unwrap();
        assert_eq!(nan.count_occupied(), 8);
        assert!(matches!(
            OccupancyGrid::build(bounds, [2, 2, 2], 0.5, |_| vec![0.0]),
            Err(RenderError::OccupancyLength { .. })
        ));
        assert!(OccupancyGrid::empty(bounds, [0, 4, 4]).is_err());
    }

    #[test]
    fn dilation_grows_by_whole_cells() {
        let mut g = OccupancyGrid::empty(Aabb32::cube(1.0), [9, 9, 9]).unwrap();
        g.set([4, 4, 4], true);
        g.set([0, 8, 0], true);
        let d = g.dilated(1);
        assert_eq!(d.count_occupied(), 27 + 8);
        assert!(d.get([3, 5, 3]) && d.get([1, 7, 1]) && !d.get([2, 4, 4]));
        assert_eq!(g.dilated(0), g);
    }

    #[test]
    fn skipping_drops_only_samples_in_empty_cells() {
        let bounds = Aabb32::cube(1.0);
        let g = OccupancyGrid::build(bounds, [24, 24, 24], 0.5, ball).unwrap();
        let sampler = StepSampler::new(bounds, 0.02, 1024, true).unwrap();
        let mut rng = Rng::new(4);
        let (o, d) = rays(3000, &mut rng);
        let all = sampler.sample(&o, &d, 0.0, 10.0, &mut Rng::new(8));
        let kept = sampler.sample_occupied(&o, &d, 0.0, 10.0, &g, &mut Rng::new(8));
        assert_eq!(kept.num_rays(), all.num_rays());
        let mut dropped = 0;
        for i in 0..all.num_rays() {
            let mut kk = kept.range(i);
            for k in all.range(i) {
                let p = [all.positions[3 * k], all.positions[3 * k + 1], all.positions[3 * k + 2]];
                if g.is_occupied(p) {
                    let j = kk.next().expect("an occupied sample was dropped");
                    assert_eq!(kept.t[j], all.t[k]);
                    assert_eq!(kept.deltas[j], all.deltas[k]);
                    assert_eq!(&kept.positions[3 * j..3 * j + 3], &p);
                } else {
                    dropped += 1;
                }
            }
            assert!(kk.next().is_none(), "ray {i}: a sample in an empty cell was kept");
        }
        assert!(dropped > 0 && !kept.is_empty());
        // A full grid keeps everything.
        let full = OccupancyGrid::full(bounds, [4, 4, 4]).unwrap();
        assert_eq!(sampler.sample_occupied(&o, &d, 0.0, 10.0, &full, &mut Rng::new(8)), all);
    }

    #[test]
    fn samples_expand_and_append() {
        let s = Samples {
            offsets: vec![0, 2, 2, 3],
            positions: vec![0.0; 9],
            t: vec![1.0, 2.0, 3.0],
            deltas: vec![0.1; 3],
        };
        assert_eq!(s.expand(&[1.0, 2.0, 3.0], 1), vec![1.0, 1.0, 3.0]);
        assert_eq!(s.ray_indices(), vec![0, 0, 2]);
        let mut a = s.clone();
        a.append(&s);
        assert_eq!(a.offsets, vec![0, 2, 2, 3, 5, 5, 6]);
        assert_eq!(a.len(), 6);
        let mut e = Samples::default();
        e.append(&s);
        assert_eq!(e, s);
    }
}
