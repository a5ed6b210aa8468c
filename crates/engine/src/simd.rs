//! Elementwise kernels of the hot path (activations and their derivatives), written as
//! branch-free scalar code that LLVM vectorises, compiled several times for different
//! instruction sets and chosen at run time (AVX-512 → AVX2+FMA → baseline x86-64), so the
//! binary runs on any x86-64 CPU and uses the wide units where they exist.
//!
//! `exp` and `ln` are polynomial approximations (relative error below 2e-7 over the
//! ranges used), because the C library's scalar versions cost ~20–40 cycles each and an
//! MLP evaluates one per hidden unit.

use crate::mlp::Activation;

/// e^x for x in about [−87, 88] (clamped outside): 2^n · p(r) with x = n·ln 2 + r.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    let n = (x * std::f32::consts::LOG2_E).round_ties_even();
    let r = n.mul_add(2.121_944_4e-4, n.mul_add(-0.693_359_4, x)); // ln 2 split in two for accuracy
                                                                   // Taylor polynomial of e^r on |r| ≤ ln2/2 (fused multiply-adds where the CPU has them).
    let p = r.mul_add(0.001_388_9, 0.008_333_6);
    let p = r.mul_add(p, 0.041_666_5);
    let p = r.mul_add(p, 0.166_666_67);
    let p = r.mul_add(p, 0.5);
    let p = r.mul_add(p, 1.0);
    let p = r.mul_add(p, 1.0);
    let bits = ((n as i32 + 127) as u32) << 23;
    p * f32::from_bits(bits)
}

/// ln(1 + u) for u in [0, 1], through s = u / (2 + u): ln(1+u) = 2 atanh(s), |s| ≤ 1/3.
#[inline(always)]
pub fn ln_1p_unit(u: f32) -> f32 {
    let s = u / (2.0 + u);
    let s2 = s * s;
    let p = s2.mul_add(1.0 / 13.0, 1.0 / 11.0);
    let p = s2.mul_add(p, 1.0 / 9.0);
    let p = s2.mul_add(p, 1.0 / 7.0);
    let p = s2.mul_add(p, 0.2);
    let p = s2.mul_add(p, 1.0 / 3.0);
    let p = s2.mul_add(p, 1.0);
    2.0 * s * p
}

/// softplus_β(z) = max(z, 0) + ln(1 + e^{−β|z|}) / β, stable for any z.
#[inline(always)]
pub fn softplus(z: f32, beta: f32) -> f32 {
    z.max(0.0) + ln_1p_unit(exp(-beta * z.abs())) / beta
}

#[inline(always)]
pub fn sigmoid(z: f32) -> f32 {
    1.0 / (1.0 + exp(-z))
}

#[inline(always)]
fn apply_generic(act: Activation, v: &mut [f32]) {
    match act {
        Activation::None => {}
        Activation::Relu => v.iter_mut().for_each(|x| *x = x.max(0.0)),
        Activation::Softplus { beta } => v.iter_mut().for_each(|x| *x = softplus(*x, beta)),
        Activation::Sigmoid => v.iter_mut().for_each(|x| *x = sigmoid(*x)),
    }
}

/// `d[i] *= act'(z_i)` with the derivative expressed through the output `y[i]`.
#[inline(always)]
fn backward_generic(act: Activation, y: &[f32], d: &mut [f32]) {
    match act {
        Activation::None => {}
        Activation::Relu => d.iter_mut().zip(y).for_each(|(g, y)| *g = if *y > 0.0 { *g } else { 0.0 }),
        // y = softplus(z) ⇒ σ(βz) = 1 − e^{−βy}
        Activation::Softplus { beta } => d.iter_mut().zip(y).for_each(|(g, y)| *g *= 1.0 - exp(-beta * *y)),
        Activation::Sigmoid => d.iter_mut().zip(y).for_each(|(g, y)| *g *= *y * (1.0 - *y)),
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::*;

    #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
    pub unsafe fn apply_avx512(act: Activation, v: &mut [f32]) {
        apply_generic(act, v)
    }

    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn apply_avx2(act: Activation, v: &mut [f32]) {
        apply_generic(act, v)
    }

    #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
    pub unsafe fn backward_avx512(act: Activation, y: &[f32], d: &mut [f32]) {
        backward_generic(act, y, d)
    }

    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn backward_avx2(act: Activation, y: &[f32], d: &mut [f32]) {
        backward_generic(act, y, d)
    }
}

/// The instruction set chosen at run time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    Avx512,
    Avx2,
    Baseline,
}

pub fn isa() -> Isa {
    use std::sync::OnceLock;
    static ISA: OnceLock<Isa> = OnceLock::new();
    *ISA.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512vl")
                && std::arch::is_x86_feature_detected!("avx512dq")
            {
                return Isa::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                return Isa::Avx2;
            }
        }
        Isa::Baseline
    })
}

/// Applies an activation in place.
pub fn apply(act: Activation, v: &mut [f32]) {
    match isa() {
        // SAFETY: the features these functions are compiled for were detected at run time.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { x86::apply_avx512(act, v) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { x86::apply_avx2(act, v) },
        _ => apply_generic(act, v),
    }
}

/// Multiplies a gradient by the activation's derivative, given the activation's outputs.
pub fn backward(act: Activation, y: &[f32], d: &mut [f32]) {
    match isa() {
        // SAFETY: as in `apply`.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { x86::backward_avx512(act, y, d) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { x86::backward_avx2(act, y, d) },
        _ => backward_generic(act, y, d),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_and_softplus_are_accurate() {
        let mut worst: f32 = 0.0;
        let mut x = -80.0f32;
        while x < 80.0 {
            let (a, b) = (exp(x), x.exp());
            worst = worst.max(((a - b) / b).abs());
            x += 0.0137;
        }
        assert!(worst < 3e-7, "exp relative error {worst}");
        for &(z, beta) in &[(-1.0f32, 100.0f32), (0.0, 100.0), (0.003, 100.0), (0.5, 1.0), (-3.0, 1.0), (30.0, 1.0)] {
            let want = ((beta * z) as f64).exp().ln_1p() / beta as f64;
            let got = softplus(z, beta) as f64;
            assert!((got - want).abs() <= 1e-6 * (1.0 + want.abs()), "softplus({z}, {beta}) = {got}, want {want}");
        }
        for u in [0.0f32, 1e-6, 0.1, 0.5, 1.0] {
            assert!((ln_1p_unit(u) - u.ln_1p()).abs() < 2e-7);
        }
    }

    #[test]
    fn every_isa_gives_the_same_result() {
        let v: Vec<f32> = (0..1000).map(|i| (i as f32 - 500.0) * 0.01).collect();
        for act in [Activation::Relu, Activation::Sigmoid, Activation::Softplus { beta: 100.0 }] {
            let mut a = v.clone();
            apply(act, &mut a);
            let mut b = v.clone();
            apply_generic(act, &mut b);
            for (p, q) in a.iter().zip(&b) {
                assert!((p - q).abs() <= 1e-6 * (1.0 + q.abs()));
            }
        }
    }
}
