//! Multi-resolution hash grid (instant-ngp): `levels` grids whose resolution grows
//! geometrically from `base_res` to `max_res`; each stores `features` values per vertex
//! in a table of at most 2^`log2_table_size` rows — densely indexed while the level's
//! vertices fit, spatially hashed (x·1 ⊕ y·2654435761 ⊕ z·805459861) beyond. Features
//! are trilinearly interpolated and concatenated over levels (level-major).
//!
//! Coarse-to-fine training masks the finer levels: [`HashGrid::active_levels`] levels
//! produce features, the others output zeros and receive no gradient.
//!
//! The parameter backward is parallel over **levels** ([`HashGrid::backward_levels`]): each
//! thread owns whole level tables, so there are no atomics and no per-thread copies of the
//! (large) tables to reduce.

use super::{grid_coord, trilinear, Encoding, Rng};
use rayon::prelude::*;

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HashGridConfig {
    pub levels: usize,
    pub features: usize,
    pub log2_table_size: u32,
    pub base_res: u32,
    pub max_res: u32,
}

impl Default for HashGridConfig {
    /// The default of the SDF field on CPU: 16 levels × 2 features, 2^16 rows per level,
    /// resolutions 16 → 1024. A level's table is then 512 KiB of f32, which stays in a
    /// 1 MiB L2 cache while the level-outer loops run over it; measured on this machine
    /// class (`nerfprior bench engine`), 2^17 and larger tables fall out of L2 and the
    /// forward pass slows down 2.5×.
    fn default() -> Self {
        HashGridConfig { levels: 16, features: 2, log2_table_size: 16, base_res: 16, max_res: 1024 }
    }
}

#[derive(Debug, Clone)]
pub struct HashGrid {
    pub config: HashGridConfig,
    /// Cells per axis of each level.
    pub resolutions: Vec<u32>,
    /// Start of each level's table in `params` (in rows), plus the total at the end.
    pub offsets: Vec<usize>,
    /// Whether each level is hashed (else densely indexed).
    pub hashed: Vec<bool>,
    pub params: Vec<f32>,
    /// Levels that produce features (coarse-to-fine); the rest output zeros.
    pub active_levels: usize,
    levels: Vec<Level>,
}

/// What the inner loops need of a level, precomputed.
#[derive(Debug, Clone, Copy)]
struct Level {
    res: u32,
    /// Hash mask (rows − 1) for hashed levels; rows are then a power of two.
    mask: u32,
    hashed: bool,
    /// Offset of the level's table in `params`, in values.
    offset: usize,
}

const PRIMES: [u32; 3] = [1, 2_654_435_761, 805_459_861];

impl HashGrid {
    pub fn new(config: HashGridConfig, seed: u64) -> Self {
        let l = config.levels.max(1);
        let growth =
            if l > 1 { ((config.max_res as f64 / config.base_res as f64).ln() / (l - 1) as f64).exp() } else { 1.0 };
        let max_rows = 1usize << config.log2_table_size;
        let mut resolutions = Vec::with_capacity(l);
        let mut offsets = vec![0usize];
        let mut hashed = Vec::with_capacity(l);
        for i in 0..l {
            let res = (config.base_res as f64 * growth.powi(i as i32)).floor() as u32;
            let verts = (res as usize + 1).pow(3);
            // Hashed levels use exactly 2^log2_table_size rows (so the hash is masked);
            // dense levels their vertex count rounded up to a multiple of 8.
            let rows = if verts > max_rows { max_rows } else { verts.div_ceil(8) * 8 };
            resolutions.push(res);
            hashed.push(verts > max_rows);
            offsets.push(offsets[i] + rows);
        }
        let n = offsets[l] * config.features;
        let mut params = crate::alloc::zeroed_vec(n);
        let mut rng = Rng::new(seed);
        for p in params.iter_mut() {
            *p = rng.range(-1e-4, 1e-4);
        }
        let levels = (0..l)
            .map(|i| Level {
                res: resolutions[i],
                mask: ((offsets[i + 1] - offsets[i]) as u32).wrapping_sub(1),
                hashed: hashed[i],
                offset: offsets[i] * config.features,
            })
            .collect();
        HashGrid { config, resolutions, offsets, hashed, params, active_levels: l, levels }
    }

    /// Table rows of level `l`.
    pub fn level_rows(&self, l: usize) -> usize {
        self.offsets[l + 1] - self.offsets[l]
    }

    /// Row indices (within the level) of the 8 corners around `p`, the fractional position
    /// and whether each axis was inside the unit cube.
    #[inline(always)]
    fn corners(&self, l: usize, p: &[f32]) -> ([u32; 8], [f32; 3], [bool; 3]) {
        let lv = self.levels[l];
        let (ix, wx, ox) = grid_coord(p[0], lv.res);
        let (iy, wy, oy) = grid_coord(p[1], lv.res);
        let (iz, wz, oz) = grid_coord(p[2], lv.res);
        let mut idx = [0u32; 8];
        if lv.hashed {
            let hx = [ix.wrapping_mul(PRIMES[0]), (ix + 1).wrapping_mul(PRIMES[0])];
            let hy = [iy.wrapping_mul(PRIMES[1]), (iy + 1).wrapping_mul(PRIMES[1])];
            let hz = [iz.wrapping_mul(PRIMES[2]), (iz + 1).wrapping_mul(PRIMES[2])];
            for (c, slot) in idx.iter_mut().enumerate() {
                *slot = (hx[c & 1] ^ hy[(c >> 1) & 1] ^ hz[c >> 2]) & lv.mask;
            }
        } else {
            let r = lv.res + 1;
            let base = (iz * r + iy) * r + ix;
            let step = [0, 1, r, r + 1, r * r, r * r + 1, r * r + r, r * r + r + 1];
            for (c, slot) in idx.iter_mut().enumerate() {
                *slot = base + step[c];
            }
        }
        (idx, [wx, wy, wz], [ox, oy, oz])
    }

    /// Forward of one level over a run of points (level-outer loops keep one table hot).
    #[inline(always)]
    fn forward_level<const F: usize>(&self, l: usize, x: &[f32], out: &mut [f32], od: usize) {
        let table = &self.params[self.levels[l].offset..];
        for (p, o) in x.chunks_exact(3).zip(out.chunks_exact_mut(od)) {
            let (idx, w, _) = self.corners(l, p);
            let (wt, _) = trilinear(w);
            let mut acc = [0.0f32; F];
            for c in 0..8 {
                let v = &table[idx[c] as usize * F..idx[c] as usize * F + F];
                for k in 0..F {
                    acc[k] += wt[c] * v[k];
                }
            }
            o[l * F..l * F + F].copy_from_slice(&acc);
        }
    }

    fn forward_runs(&self, x: &[f32], out: &mut [f32]) {
        let od = self.output_dim();
        // Runs of 256 points: small enough that the output rows stay in L1 across levels.
        for (xr, or) in x.chunks(3 * 256).zip(out.chunks_mut(od * 256)) {
            for l in 0..self.config.levels {
                if l >= self.active_levels {
                    let f = self.config.features;
                    for o in or.chunks_exact_mut(od) {
                        o[l * f..l * f + f].fill(0.0);
                    }
                    continue;
                }
                match self.config.features {
                    1 => self.forward_level::<1>(l, xr, or, od),
                    2 => self.forward_level::<2>(l, xr, or, od),
                    4 => self.forward_level::<4>(l, xr, or, od),
                    8 => self.forward_level::<8>(l, xr, or, od),
                    _ => self.forward_level_dyn(l, xr, or, od),
                }
            }
        }
    }

    fn forward_level_dyn(&self, l: usize, x: &[f32], out: &mut [f32], od: usize) {
        let f = self.config.features;
        let table = &self.params[self.levels[l].offset..];
        for (p, o) in x.chunks_exact(3).zip(out.chunks_exact_mut(od)) {
            let (idx, w, _) = self.corners(l, p);
            let (wt, _) = trilinear(w);
            let ol = &mut o[l * f..l * f + f];
            ol.fill(0.0);
            for c in 0..8 {
                for k in 0..f {
                    ol[k] += wt[c] * table[idx[c] as usize * f + k];
                }
            }
        }
    }

    /// Forward over points in parallel chunks.
    pub fn forward_parallel(&self, x: &[f32], out: &mut [f32]) {
        let od = self.output_dim();
        const CHUNK: usize = 1024;
        x.par_chunks(CHUNK * 3).zip(out.par_chunks_mut(CHUNK * od)).for_each(|(xc, oc)| self.forward(xc, oc));
    }

    /// Adds the parameter gradient of level `l` into `d_level` (that level's slice).
    fn backward_level(&self, l: usize, x: &[f32], d_out: &[f32], d_level: &mut [f32]) {
        match self.config.features {
            1 => self.backward_level_f::<1>(l, x, d_out, d_level),
            2 => self.backward_level_f::<2>(l, x, d_out, d_level),
            4 => self.backward_level_f::<4>(l, x, d_out, d_level),
            8 => self.backward_level_f::<8>(l, x, d_out, d_level),
            f => {
                let od = self.output_dim();
                for (p, g) in x.chunks_exact(3).zip(d_out.chunks_exact(od)) {
                    let g = &g[l * f..l * f + f];
                    let (idx, w, _) = self.corners(l, p);
                    let (wt, _) = trilinear(w);
                    for c in 0..8 {
                        for k in 0..f {
                            d_level[idx[c] as usize * f + k] += wt[c] * g[k];
                        }
                    }
                }
            }
        }
    }

    #[inline(always)]
    fn backward_level_f<const F: usize>(&self, l: usize, x: &[f32], d_out: &[f32], d_level: &mut [f32]) {
        let od = self.output_dim();
        for (p, g) in x.chunks_exact(3).zip(d_out.chunks_exact(od)) {
            let mut gl = [0.0f32; F];
            gl.copy_from_slice(&g[l * F..l * F + F]);
            if gl.iter().all(|v| *v == 0.0) {
                continue;
            }
            let (idx, w, _) = self.corners(l, p);
            let (wt, _) = trilinear(w);
            for c in 0..8 {
                let d = &mut d_level[idx[c] as usize * F..idx[c] as usize * F + F];
                for k in 0..F {
                    d[k] += wt[c] * gl[k];
                }
            }
        }
    }

    /// Parameter backward, parallel over levels (no input gradient).
    pub fn backward_levels(&self, x: &[f32], d_out: &[f32], d_params: &mut [f32]) {
        let f = self.config.features;
        let mut slices: Vec<(usize, &mut [f32])> = Vec::with_capacity(self.config.levels);
        let mut rest = d_params;
        for l in 0..self.config.levels {
            let (a, b) = rest.split_at_mut(self.level_rows(l) * f);
            slices.push((l, a));
            rest = b;
        }
        slices
            .into_par_iter()
            .filter(|(l, _)| *l < self.active_levels)
            .for_each(|(l, s)| self.backward_level(l, x, d_out, s));
    }

    /// Input gradient only (∂L/∂x), parallel over chunks of points.
    pub fn input_gradient(&self, x: &[f32], d_out: &[f32], d_x: &mut [f32]) {
        let od = self.output_dim();
        const CHUNK: usize = 1024;
        x.par_chunks(CHUNK * 3).zip(d_out.par_chunks(CHUNK * od)).zip(d_x.par_chunks_mut(CHUNK * 3)).for_each(
            |((xc, gc), dc)| {
                self.input_gradient_seq(xc, gc, dc);
            },
        );
    }

    fn input_gradient_seq(&self, x: &[f32], d_out: &[f32], d_x: &mut [f32]) {
        let f = self.config.features;
        let od = self.output_dim();
        for ((p, g), dx) in x.chunks_exact(3).zip(d_out.chunks_exact(od)).zip(d_x.chunks_exact_mut(3)) {
            dx.fill(0.0);
            for l in 0..self.active_levels {
                let (idx, w, inside) = self.corners(l, p);
                let (_, dw) = trilinear(w);
                let table = &self.params[self.offsets[l] * f..self.offsets[l + 1] * f];
                let gl = &g[l * f..l * f + f];
                let res = self.resolutions[l] as f32;
                for c in 0..8 {
                    let base = idx[c] as usize * f;
                    let dot: f32 = (0..f).map(|k| table[base + k] * gl[k]).sum();
                    for a in 0..3 {
                        if inside[a] {
                            dx[a] += dw[c][a] * dot * res;
                        }
                    }
                }
            }
        }
    }

    /// Pure gather over the same tables and corner indices, without interpolation
    /// arithmetic: the memory-bound limit the encoding is compared with in benchmarks.
    pub fn gather_only(&self, x: &[f32]) -> f32 {
        let f = self.config.features;
        x.par_chunks(3 * 1024)
            .map(|xc| {
                let mut acc = 0.0f32;
                for xr in xc.chunks(3 * 256) {
                    for l in 0..self.active_levels {
                        let table = &self.params[self.levels[l].offset..];
                        for p in xr.chunks_exact(3) {
                            let (idx, _, _) = self.corners(l, p);
                            for c in 0..8 {
                                acc += table[idx[c] as usize * f];
                            }
                        }
                    }
                }
                acc
            })
            .sum()
    }
}

impl Encoding for HashGrid {
    fn input_dim(&self) -> usize {
        3
    }

    fn output_dim(&self) -> usize {
        self.config.levels * self.config.features
    }

    fn params(&self) -> &[f32] {
        &self.params
    }

    fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    fn forward(&self, x: &[f32], out: &mut [f32]) {
        self.forward_runs(x, out);
    }

    fn backward(&self, x: &[f32], d_out: &[f32], d_params: &mut [f32], d_x: Option<&mut [f32]>) {
        let f = self.config.features;
        for l in 0..self.active_levels {
            let s = &mut d_params[self.offsets[l] * f..self.offsets[l + 1] * f];
            self.backward_level(l, x, d_out, s);
        }
        if let Some(d_x) = d_x {
            self.input_gradient_seq(x, d_out, d_x);
        }
    }
}
