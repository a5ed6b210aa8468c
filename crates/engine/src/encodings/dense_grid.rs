//! A dense 3D grid of feature vectors with trilinear interpolation: `res` cells per axis,
//! `(res + 1)³` vertices, `features` values per vertex, x-fastest vertex order.

use super::{grid_coord, trilinear, Encoding, Rng};

#[derive(Debug, Clone)]
pub struct DenseGrid {
    pub res: u32,
    pub features: usize,
    pub params: Vec<f32>,
}

impl DenseGrid {
    /// A grid initialised uniformly in [−scale, scale].
    pub fn new(res: u32, features: usize, scale: f32, seed: u64) -> Self {
        let n = (res as usize + 1).pow(3) * features;
        let mut rng = Rng::new(seed);
        DenseGrid { res, features, params: (0..n).map(|_| rng.range(-scale, scale)).collect() }
    }

    #[inline(always)]
    fn corners(&self, p: &[f32]) -> ([usize; 8], [f32; 3], [bool; 3]) {
        let (ix, wx, ox) = grid_coord(p[0], self.res);
        let (iy, wy, oy) = grid_coord(p[1], self.res);
        let (iz, wz, oz) = grid_coord(p[2], self.res);
        let r = self.res as usize + 1;
        let mut idx = [0usize; 8];
        for (c, slot) in idx.iter_mut().enumerate() {
            let (x, y, z) = (ix as usize + (c & 1), iy as usize + ((c >> 1) & 1), iz as usize + ((c >> 2) & 1));
            *slot = (z * r + y) * r + x;
        }
        (idx, [wx, wy, wz], [ox, oy, oz])
    }
}

impl Encoding for DenseGrid {
    fn input_dim(&self) -> usize {
        3
    }

    fn output_dim(&self) -> usize {
        self.features
    }

    fn params(&self) -> &[f32] {
        &self.params
    }

    fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    fn forward(&self, x: &[f32], out: &mut [f32]) {
        let f = self.features;
        for (p, o) in x.chunks_exact(3).zip(out.chunks_exact_mut(f)) {
            let (idx, w, _) = self.corners(p);
            let (wt, _) = trilinear(w);
            o.fill(0.0);
            for c in 0..8 {
                let v = &self.params[idx[c] * f..idx[c] * f + f];
                for k in 0..f {
                    o[k] += wt[c] * v[k];
                }
            }
        }
    }

    fn backward(&self, x: &[f32], d_out: &[f32], d_params: &mut [f32], mut d_x: Option<&mut [f32]>) {
        let f = self.features;
        let scale = self.res as f32;
        for (i, (p, g)) in x.chunks_exact(3).zip(d_out.chunks_exact(f)).enumerate() {
            let (idx, w, inside) = self.corners(p);
            let (wt, dw) = trilinear(w);
            let mut dx = [0.0f32; 3];
            for c in 0..8 {
                let base = idx[c] * f;
                let mut dot = 0.0;
                for k in 0..f {
                    d_params[base + k] += wt[c] * g[k];
                    dot += self.params[base + k] * g[k];
                }
                for a in 0..3 {
                    dx[a] += dw[c][a] * dot;
                }
            }
            if let Some(d_x) = d_x.as_deref_mut() {
                for a in 0..3 {
                    d_x[i * 3 + a] = if inside[a] { dx[a] * scale } else { 0.0 };
                }
            }
        }
    }
}
