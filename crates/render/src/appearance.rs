//! Per-frame colour: an affine transform of the rendered colour for each training frame,
//! `c' = A_f c + b_f` (3 × 3 and 3 parameters), trained with the field, so that frames
//! whose camera changed exposure or white balance do not force the field to average
//! them into a blur of brightness (Urban Radiance Fields' per-image affine colour; the
//! same role as NeRF-W's and nerfstudio's appearance codes with a model that cannot paint
//! geometry).
//!
//! The transforms are defined up to a common one (the field's colours could drift by any
//! affine map the frames undo), so after each update [`FrameColors::recentre`] makes their
//! mean over the training frames the identity: the field's own colour is then the average
//! camera's. Frames that are never trained (held-out views) keep the identity.
//!
//! Views whose appearance was not trained are compared with [`color_corrected`]: the
//! rendering is first mapped by the least-squares affine transform onto the photograph
//! (Mip-NeRF 360's and Zip-NeRF's colour-corrected metrics), which is what a trained
//! per-frame transform would have done.

use glam::{DMat4, DVec4};

/// Parameters per frame: `A` row by row, then `b`.
pub const PARAMS: usize = 12;

/// Adam learning rate of the transforms (before the stage's decay): a change of exposure
/// of ±0.3 stops moves a gain by about 0.1 in sRGB.
pub const LEARNING_RATE: f32 = 1e-2;

/// The transforms of every frame of a scene (`frames × PARAMS`).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameColors {
    pub params: Vec<f32>,
}

impl FrameColors {
    /// The identity for `frames` frames.
    pub fn identity(frames: usize) -> Self {
        FrameColors { params: (0..frames).flat_map(|_| IDENTITY).collect() }
    }

    pub fn frames(&self) -> usize {
        self.params.len() / PARAMS
    }

    fn of(&self, frame: usize) -> &[f32] {
        &self.params[frame * PARAMS..(frame + 1) * PARAMS]
    }

    /// `A_f c + b_f`.
    pub fn apply(&self, frame: usize, c: [f32; 3]) -> [f32; 3] {
        affine(self.of(frame), c)
    }

    /// Maps each ray's colour (`colors`, n × 3) by its frame's transform (`frames[i]`).
    pub fn apply_all(&self, frames: &[u32], colors: &mut [f32]) {
        for (c, &f) in colors.chunks_exact_mut(3).zip(frames) {
            let out = self.apply(f as usize, [c[0], c[1], c[2]]);
            c.copy_from_slice(&out);
        }
    }

    /// Backward of [`FrameColors::apply`] at `c` with `d_out` = ∂L/∂c': returns ∂L/∂c and,
    /// when `d_params` is given (the frame's `PARAMS` slots), adds ∂L/∂(A, b) to it.
    pub fn backward(&self, frame: usize, c: [f32; 3], d_out: [f32; 3], d_params: Option<&mut [f32]>) -> [f32; 3] {
        let p = self.of(frame);
        let mut d_c = [0.0f32; 3];
        for (j, d) in d_c.iter_mut().enumerate() {
            *d = (0..3).map(|i| p[i * 3 + j] * d_out[i]).sum();
        }
        if let Some(g) = d_params {
            for i in 0..3 {
                for j in 0..3 {
                    g[i * 3 + j] += d_out[i] * c[j];
                }
                g[9 + i] += d_out[i];
            }
        }
        d_c
    }

    /// Backward of [`FrameColors::apply_all`]: turns `d_colors` (∂L/∂c', n × 3) into ∂L/∂c
    /// in place, adding the transforms' gradient to `d_params` when given (`frames × PARAMS`).
    pub fn backward_all(&self, frames: &[u32], colors: &[f32], d_colors: &mut [f32], mut d_params: Option<&mut [f32]>) {
        for ((d, c), &f) in d_colors.chunks_exact_mut(3).zip(colors.chunks_exact(3)).zip(frames) {
            let f = f as usize;
            let g = d_params.as_deref_mut().map(|g| &mut g[f * PARAMS..(f + 1) * PARAMS]);
            let d_c = self.backward(f, [c[0], c[1], c[2]], [d[0], d[1], d[2]], g);
            d.copy_from_slice(&d_c);
        }
    }

    /// Makes the mean transform over `trained` frames the identity (the others are left
    /// as they are: the identity for frames never trained).
    pub fn recentre(&mut self, trained: &[usize]) {
        if trained.is_empty() {
            return;
        }
        let mut mean = [0.0f64; PARAMS];
        for &f in trained {
            for (m, p) in mean.iter_mut().zip(self.of(f)) {
                *m += *p as f64 / trained.len() as f64;
            }
        }
        for &f in trained {
            let p = &mut self.params[f * PARAMS..(f + 1) * PARAMS];
            for k in 0..PARAMS {
                p[k] += (IDENTITY[k] as f64 - mean[k]) as f32;
            }
        }
    }
}

const IDENTITY: [f32; PARAMS] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];

fn affine(p: &[f32], c: [f32; 3]) -> [f32; 3] {
    std::array::from_fn(|i| p[i * 3] * c[0] + p[i * 3 + 1] * c[1] + p[i * 3 + 2] * c[2] + p[9 + i])
}

/// The least-squares affine transform (`PARAMS`) taking `rendered` onto `target` (both
/// n × 3), with a small ridge towards `A = I`: where the rendering's colours do not
/// determine `A` (all of them on a line or a plane of colour space) it stays near the
/// identity and the offset takes the difference; the identity for fewer than four pixels.
pub fn fit(rendered: &[f32], target: &[f32]) -> [f32; PARAMS] {
    // Normal equations of each output channel over x = (r, g, b, 1): (XᵀX) a = Xᵀy.
    let mut xtx = DMat4::ZERO;
    let mut xty = [DVec4::ZERO; 3];
    for (c, t) in rendered.chunks_exact(3).zip(target.chunks_exact(3)) {
        let x = DVec4::new(c[0] as f64, c[1] as f64, c[2] as f64, 1.0);
        xtx += DMat4::from_cols(x * x.x, x * x.y, x * x.z, x * x.w);
        for i in 0..3 {
            xty[i] += x * t[i] as f64;
        }
    }
    // A small ridge towards the identity keeps near-degenerate renders (a flat grey view)
    // from fitting wild gains.
    let ridge = 1e-4 * (xtx.col(3).w.max(1.0));
    let reg = xtx + DMat4::from_diagonal(DVec4::new(ridge, ridge, ridge, 0.0));
    if rendered.len() < 12 || reg.determinant().abs() < 1e-300 {
        return IDENTITY;
    }
    let inv = reg.inverse();
    let mut p = [0.0f32; PARAMS];
    for i in 0..3 {
        let prior = DVec4::new(
            if i == 0 { ridge } else { 0.0 },
            if i == 1 { ridge } else { 0.0 },
            if i == 2 { ridge } else { 0.0 },
            0.0,
        );
        let a = inv * (xty[i] + prior);
        p[i * 3] = a.x as f32;
        p[i * 3 + 1] = a.y as f32;
        p[i * 3 + 2] = a.z as f32;
        p[9 + i] = a.w as f32;
    }
    p
}

/// `rendered` mapped by [`fit`] onto `target`: the colour-corrected rendering a metric
/// compares with `target`.
pub fn color_corrected(rendered: &[f32], target: &[f32]) -> Vec<f32> {
    let p = fit(rendered, target);
    rendered.chunks_exact(3).flat_map(|c| affine(&p, [c[0], c[1], c[2]])).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The backward pass agrees with central differences for the colour and every
    /// parameter of a non-trivial transform.
    #[test]
    fn backward_matches_central_differences() {
        let mut fc = FrameColors::identity(2);
        fc.params[PARAMS..].copy_from_slice(&[1.1, 0.05, -0.02, 0.03, 0.9, 0.01, -0.04, 0.02, 1.2, 0.05, -0.03, 0.02]);
        let c = [0.3f32, 0.6, 0.2];
        let weights = [0.7f32, -0.4, 1.3];
        let loss = |fc: &FrameColors, c: [f32; 3]| -> f64 {
            let o = fc.apply(1, c);
            (0..3).map(|i| (weights[i] * o[i] * o[i]) as f64).sum()
        };
        let o = fc.apply(1, c);
        let d_out: [f32; 3] = std::array::from_fn(|i| 2.0 * weights[i] * o[i]);
        let mut g = vec![0.0f32; PARAMS];
        let d_c = fc.backward(1, c, d_out, Some(&mut g));
        let h = 1e-3f32;
        for j in 0..3 {
            let (mut p, mut m) = (c, c);
            p[j] += h;
            m[j] -= h;
            let fd = (loss(&fc, p) - loss(&fc, m)) / (2.0 * h as f64);
            assert!((fd - d_c[j] as f64).abs() < 1e-3, "colour {j}: {fd} vs {}", d_c[j]);
        }
        for k in 0..PARAMS {
            let (mut p, mut m) = (fc.clone(), fc.clone());
            p.params[PARAMS + k] += h;
            m.params[PARAMS + k] -= h;
            let fd = (loss(&p, c) - loss(&m, c)) / (2.0 * h as f64);
            assert!((fd - g[k] as f64).abs() < 1e-3, "parameter {k}: {fd} vs {}", g[k]);
        }
    }

    /// Recentring leaves the relative transforms and makes their mean the identity; a
    /// frame not listed keeps its transform.
    #[test]
    fn recentre_makes_the_mean_the_identity() {
        let mut fc = FrameColors::identity(3);
        fc.params[0] = 1.3;
        fc.params[9] = 0.1;
        fc.params[PARAMS] = 1.1;
        fc.params[2 * PARAMS + 4] = 0.5;
        fc.recentre(&[0, 1]);
        assert!((fc.params[0] - 1.1).abs() < 1e-6 && (fc.params[PARAMS] - 0.9).abs() < 1e-6);
        assert!((fc.params[9] - 0.05).abs() < 1e-6 && (fc.params[PARAMS + 9] + 0.05).abs() < 1e-6);
        assert_eq!(fc.params[2 * PARAMS + 4], 0.5);
    }

    /// A rendering off by a gain and an offset per channel is corrected exactly; a flat
    /// rendering keeps `A = I` and is moved by the offset alone.
    #[test]
    fn fit_recovers_an_exposure_change() {
        let rendered: Vec<f32> = (0..300).map(|i| ((i * 37 % 101) as f32) / 100.0).collect();
        let target: Vec<f32> = rendered
            .chunks_exact(3)
            .flat_map(|c| [0.8 * c[0] + 0.05, 1.2 * c[1] - 0.02, 0.9 * c[2] + 0.1 * c[0]])
            .collect();
        let corrected = color_corrected(&rendered, &target);
        let err = corrected.iter().zip(&target).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(err < 1e-3, "largest error {err}");
        let flat = fit(&[0.5; 30], &[0.2; 30]);
        for k in 0..9 {
            assert!((flat[k] - IDENTITY[k]).abs() < 1e-3, "{flat:?}");
        }
        assert!((flat[9] + 0.3).abs() < 1e-3, "{flat:?}");
    }
}
