//! Photometric losses with gradients, and the image metrics of held-out evaluation.
//!
//! * [`mse`] and [`l1`]: means over every value (the paper's L_rgb is L1, TensoRF's MSE);
//! * [`psnr`]: 10·log10(1 / MSE) for colours in [0, 1]; [`image_psnr`] of a whole
//!   rendered image against its photograph;
//! * [`ssim`]: structural similarity with the standard 11×11 Gaussian window (σ = 1.5),
//!   K1 = 0.01, K2 = 0.03, over the "valid" region (windows fully inside the image), the
//!   mean over pixels and channels; the formulation of the reference code NeRF papers
//!   report (MipNeRF's `compute_ssim`, copied into TensoRF), including its clamping of
//!   negative variances.

use crate::error::RenderError;

/// A loss value and its gradient with respect to the prediction.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LossGrad {
    pub value: f32,
    /// ∂loss/∂pred, one per predicted value.
    pub grad: Vec<f32>,
}

/// Mean squared error Σ (p − q)² / N and its gradient 2 (p − q) / N.
pub fn mse(pred: &[f32], target: &[f32]) -> LossGrad {
    assert_eq!(pred.len(), target.len(), "prediction and target must have the same length");
    let inv = 1.0 / pred.len().max(1) as f64;
    let mut sum = 0.0f64;
    let grad = pred
        .iter()
        .zip(target)
        .map(|(p, q)| {
            let e = p - q;
            sum += (e as f64) * (e as f64);
            (2.0 * e as f64 * inv) as f32
        })
        .collect();
    LossGrad { value: (sum * inv) as f32, grad }
}

/// Mean absolute error Σ |p − q| / N and its gradient sign(p − q) / N (0 where p = q).
pub fn l1(pred: &[f32], target: &[f32]) -> LossGrad {
    assert_eq!(pred.len(), target.len(), "prediction and target must have the same length");
    let inv = 1.0 / pred.len().max(1) as f64;
    let mut sum = 0.0f64;
    let grad = pred
        .iter()
        .zip(target)
        .map(|(p, q)| {
            let e = p - q;
            sum += e.abs() as f64;
            if e > 0.0 {
                inv as f32
            } else if e < 0.0 {
                -inv as f32
            } else {
                0.0
            }
        })
        .collect();
    LossGrad { value: (sum * inv) as f32, grad }
}

/// Peak signal-to-noise ratio in dB of a mean squared error on [0, 1] values
/// (infinite for a perfect match).
pub fn psnr(mse: f32) -> f32 {
    -10.0 * mse.log10()
}

/// PSNR in dB of a rendered image against its target (same length, values in [0, 1]),
/// its MSE summed in f64 and floored at 1e-12 so that a perfect render scores 120 dB.
pub fn image_psnr(color: &[f32], target: &[f32]) -> f64 {
    let mse = color.iter().zip(target).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>() / color.len().max(1) as f64;
    -10.0 * mse.max(1e-12).log10()
}

/// Side of the SSIM window.
pub const SSIM_WINDOW: usize = 11;
const SSIM_SIGMA: f64 = 1.5;
const SSIM_K1: f64 = 0.01;
const SSIM_K2: f64 = 0.03;

/// SSIM of two RGB images in [0, 1], `width × height × 3` values each, row-major and
/// interleaved (as [`crate::RayBatch::colors`] of a whole frame is).
pub fn ssim(a: &[f32], b: &[f32], width: usize, height: usize) -> Result<f32, RenderError> {
    let expected = width * height * 3;
    if a.len() != expected || b.len() != expected {
        return Err(RenderError::ImageLength { a: a.len(), b: b.len(), width, height, expected });
    }
    if width < SSIM_WINDOW || height < SSIM_WINDOW {
        return Err(RenderError::ImageTooSmall { width, height, window: SSIM_WINDOW });
    }
    let kernel = gaussian_kernel();
    let c1 = SSIM_K1 * SSIM_K1;
    let c2 = SSIM_K2 * SSIM_K2;
    let (ow, oh) = (width - SSIM_WINDOW + 1, height - SSIM_WINDOW + 1);
    let mut total = 0.0f64;
    for ch in 0..3 {
        let x: Vec<f64> = (0..width * height).map(|i| a[3 * i + ch] as f64).collect();
        let y: Vec<f64> = (0..width * height).map(|i| b[3 * i + ch] as f64).collect();
        let xx: Vec<f64> = x.iter().map(|v| v * v).collect();
        let yy: Vec<f64> = y.iter().map(|v| v * v).collect();
        let xy: Vec<f64> = x.iter().zip(&y).map(|(p, q)| p * q).collect();
        let mu_x = filter_valid(&x, width, height, &kernel);
        let mu_y = filter_valid(&y, width, height, &kernel);
        let e_xx = filter_valid(&xx, width, height, &kernel);
        let e_yy = filter_valid(&yy, width, height, &kernel);
        let e_xy = filter_valid(&xy, width, height, &kernel);
        let mut sum = 0.0f64;
        for i in 0..ow * oh {
            let (mx, my) = (mu_x[i], mu_y[i]);
            // Rounding can make a variance slightly negative and the covariance exceed the
            // product of deviations; clamp both as the reference code does.
            let sxx = (e_xx[i] - mx * mx).max(0.0);
            let syy = (e_yy[i] - my * my).max(0.0);
            let sxy_raw = e_xy[i] - mx * my;
            let sxy = sxy_raw.signum() * (sxx * syy).sqrt().min(sxy_raw.abs());
            let num = (2.0 * mx * my + c1) * (2.0 * sxy + c2);
            let den = (mx * mx + my * my + c1) * (sxx + syy + c2);
            sum += num / den;
        }
        total += sum / (ow * oh) as f64;
    }
    Ok((total / 3.0) as f32)
}

/// The normalised 1-D Gaussian of the SSIM window.
fn gaussian_kernel() -> [f64; SSIM_WINDOW] {
    let half = (SSIM_WINDOW / 2) as f64;
    let mut k = [0.0; SSIM_WINDOW];
    for (i, v) in k.iter_mut().enumerate() {
        let x = (i as f64 - half) / SSIM_SIGMA;
        *v = (-0.5 * x * x).exp();
    }
    let s: f64 = k.iter().sum();
    k.map(|v| v / s)
}

/// Separable "valid" filtering of a `w × h` plane: (w − 10) × (h − 10) outputs.
fn filter_valid(src: &[f64], w: usize, h: usize, k: &[f64; SSIM_WINDOW]) -> Vec<f64> {
    let ow = w - SSIM_WINDOW + 1;
    let oh = h - SSIM_WINDOW + 1;
    let mut rows = vec![0.0f64; ow * h];
    for y in 0..h {
        let line = &src[y * w..(y + 1) * w];
        for x in 0..ow {
            rows[y * ow + x] = k.iter().zip(&line[x..x + SSIM_WINDOW]).map(|(a, b)| a * b).sum();
        }
    }
    let mut out = vec![0.0f64; ow * oh];
    for y in 0..oh {
        for x in 0..ow {
            out[y * ow + x] = (0..SSIM_WINDOW).map(|j| k[j] * rows[(y + j) * ow + x]).sum();
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use engine::encodings::Rng;
    use engine::gradcheck::{check, Tolerance};

    fn image(w: usize, h: usize, seed: u64) -> Vec<f32> {
        let mut rng = Rng::new(seed);
        (0..w * h * 3).map(|_| rng.uniform()).collect()
    }

    #[test]
    fn psnr_of_known_mse() {
        assert!((psnr(0.01) - 20.0).abs() < 1e-5);
        assert!((psnr(1e-4) - 40.0).abs() < 1e-4);
        assert!(psnr(0.0).is_infinite());
        let a = vec![0.5f32; 12];
        let b = vec![0.6f32; 12];
        assert!((psnr(mse(&a, &b).value) - 20.0).abs() < 1e-3);
        assert!((image_psnr(&a, &b) - 20.0).abs() < 1e-4);
        assert_eq!(image_psnr(&a, &a), 120.0, "a perfect render is floored, not infinite");
    }

    // MSE: ∂/∂p = 2(p − q)/N; L1: sign(p − q)/N (values kept away from the kink at p = q).
    #[test]
    fn loss_gradients_match_finite_differences() {
        let mut rng = Rng::new(2);
        let target: Vec<f32> = (0..30).map(|_| rng.uniform()).collect();
        let pred: Vec<f32> =
            target.iter().map(|t| t + if rng.uniform() < 0.5 { -1.0 } else { 1.0 } * rng.range(0.05, 0.3)).collect();
        let tol = Tolerance { max_params: 30, ..Default::default() };
        check(
            "mse",
            &pred,
            &[],
            |p, _| vec![mse(p, &target).value],
            |p, _, r| (mse(p, &target).grad.iter().map(|g| g * r[0]).collect(), vec![]),
            tol,
        )
        .unwrap();
        check(
            "l1",
            &pred,
            &[],
            |p, _| vec![l1(p, &target).value],
            |p, _, r| (l1(p, &target).grad.iter().map(|g| g * r[0]).collect(), vec![]),
            tol,
        )
        .unwrap();
    }

    #[test]
    fn ssim_of_an_image_with_itself_is_one() {
        let a = image(40, 30, 1);
        assert!((ssim(&a, &a, 40, 30).unwrap() - 1.0).abs() < 1e-6);
        let b = image(40, 30, 2);
        let s = ssim(&a, &b, 40, 30).unwrap();
        assert!(s < 0.2, "{s}");
        // Symmetric.
        assert!((s - ssim(&b, &a, 40, 30).unwrap()).abs() < 1e-6);
    }

    // Constant images have zero variances, so SSIM = (2ab + C1) / (a² + b² + C1).
    #[test]
    fn ssim_of_constant_images_is_the_luminance_term() {
        let (w, h) = (16, 13);
        let a = vec![0.3f32; w * h * 3];
        let b = vec![0.7f32; w * h * 3];
        let c1 = 1e-4;
        let expected = (2.0 * 0.3 * 0.7 + c1) / (0.09 + 0.49 + c1);
        assert!((ssim(&a, &b, w, h).unwrap() as f64 - expected).abs() < 1e-6);
    }

    // The separable filter against a direct 2-D window sum, on one pixel of noisy images.
    #[test]
    fn ssim_matches_a_direct_window_sum() {
        let (w, h) = (23, 17);
        let a = image(w, h, 5);
        let b: Vec<f32> = a.iter().zip(image(w, h, 6)).map(|(x, y)| 0.7 * x + 0.3 * y).collect();
        let k = gaussian_kernel();
        let (c1, c2) = (1e-4f64, 9e-4f64);
        let (ow, oh) = (w - 10, h - 10);
        let mut total = 0.0;
        for ch in 0..3 {
            for oy in 0..oh {
                for ox in 0..ow {
                    let (mut mx, mut my, mut xx, mut yy, mut xy) = (0.0, 0.0, 0.0, 0.0, 0.0);
                    for j in 0..11 {
                        for i in 0..11 {
                            let g = k[i] * k[j];
                            let p = 3 * ((oy + j) * w + ox + i) + ch;
                            let (x, y) = (a[p] as f64, b[p] as f64);
                            mx += g * x;
                            my += g * y;
                            xx += g * x * x;
                            yy += g * y * y;
                            xy += g * x * y;
                        }
                    }
                    let (sx, sy, sxy) = (xx - mx * mx, yy - my * my, xy - mx * my);
                    total += (2.0 * mx * my + c1) * (2.0 * sxy + c2) / ((mx * mx + my * my + c1) * (sx + sy + c2));
                }
            }
        }
        let expected = total / (3 * ow * oh) as f64;
        let got = ssim(&a, &b, w, h).unwrap() as f64;
        assert!((got - expected).abs() < 1e-6, "{got} vs {expected}");
        assert!(got > 0.5 && got < 1.0);
    }

    #[test]
    fn ssim_rejects_bad_sizes() {
        let a = image(10, 20, 1);
        assert!(matches!(ssim(&a, &a, 10, 20), Err(RenderError::ImageTooSmall { .. })));
        let b = image(20, 20, 1);
        assert!(matches!(ssim(&a, &b, 20, 20), Err(RenderError::ImageLength { .. })));
    }
}
