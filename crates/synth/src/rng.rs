//! Stateless lattice hashes for procedural textures (so a texture value depends only on
//! the point and the seed, never on the order pixels are rendered in). Layout and camera
//! jitter draw from the workspace's generator, [`geom::rng::Rng`].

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
    fn hashes_spread() {
        let m = (0..10_000).map(|i| hash3(i, -i, i * 7, 9) as f64).sum::<f64>() / 10_000.0;
        assert!((m - 0.5).abs() < 0.02);
    }
}
