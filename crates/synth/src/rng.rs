//! Deterministic randomness: a SplitMix64 stream for layout and camera jitter, and
//! stateless lattice hashes for procedural textures (so a texture value depends only on
//! the point and the seed, never on the order pixels are rendered in).

/// SplitMix64 (Steele, Lea & Flood 2014): tiny, fast, and good enough for jitter.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix(self.0)
    }

    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [a, b).
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.next_f64()
    }

    /// Uniform in [−s, s).
    pub fn jitter(&mut self, s: f64) -> f64 {
        self.range(-s, s)
    }

    /// Standard normal (Box–Muller, one of the pair).
    pub fn normal(&mut self) -> f64 {
        let u = 1.0 - self.next_f64();
        let v = self.next_f64();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// The SplitMix64 finaliser: a bijective 64-bit mixer.
#[inline]
pub fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Hash of an integer lattice point and a seed, uniform in [0, 1).
#[inline]
pub fn hash3(x: i64, y: i64, z: i64, seed: u64) -> f32 {
    let h = mix(seed
        ^ mix((x as u64).wrapping_mul(0x8CB9_2BA7_2F3D_8DD7)
            ^ (y as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15).rotate_left(21)
            ^ (z as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F).rotate_left(42)));
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// Hash of two integers and a seed, uniform in [0, 1).
#[inline]
pub fn hash2(x: i64, y: i64, seed: u64) -> f32 {
    hash3(x, y, 0x5EED, seed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_spread() {
        let a: Vec<u64> = (0..5).scan(SplitMix64::new(3), |r, _| Some(r.next_u64())).collect();
        let b: Vec<u64> = (0..5).scan(SplitMix64::new(3), |r, _| Some(r.next_u64())).collect();
        assert_eq!(a, b);
        let mut r = SplitMix64::new(1);
        let mean = (0..10_000).map(|_| r.next_f64()).sum::<f64>() / 10_000.0;
        assert!((mean - 0.5).abs() < 0.02);
        let m = (0..10_000).map(|i| hash3(i, -i, i * 7, 9) as f64).sum::<f64>() / 10_000.0;
        assert!((m - 0.5).abs() < 0.02);
    }
}
