//! The workspace's one random number generator: SplitMix64 as `rand_xoshiro` implements
//! it (64 bits of state, so a checkpoint saves it as one number; any seed, zero included,
//! is fine), with the few draws the project needs. Every stochastic step (parameter
//! initialisation, ray and point sampling, procedural scenes, mesh sampling) draws from it,
//! so a seed fixes a run.

use rand_core::{Rng as _, SeedableRng};

/// Added to the seed by [`Rng::new`], so that neighbouring small seeds start far apart.
const SEED_OFFSET: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64 with uniform, range and normal draws in `f32` (the fields' arithmetic) and
/// `f64` (geometry).
#[derive(Debug, Clone)]
pub struct Rng(rand_xoshiro::SplitMix64);

impl Rng {
    /// A generator for `seed`.
    pub fn new(seed: u64) -> Self {
        Self::from_state(seed ^ SEED_OFFSET)
    }

    /// The generator whose state is `state` (as [`Rng::state`] returned it).
    pub fn from_state(state: u64) -> Self {
        Rng(rand_xoshiro::SplitMix64::seed_from_u64(state))
    }

    /// Stream `stream` of `seed`: for work split into chunks, one generator per chunk, so
    /// that results depend on the seed and never on the number of threads.
    pub fn stream(seed: u64, stream: u64) -> Self {
        let mut g = Self::from_state(seed ^ stream.wrapping_mul(0xD1B5_4A32_D192_ED03));
        g.next_u64();
        g
    }

    /// The generator's state, to save in a checkpoint.
    pub fn state(&self) -> u64 {
        u64::from_le_bytes(self.0.state())
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in [0, 1) with 24 random bits.
    pub fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.uniform()
    }

    /// Standard normal (Box–Muller, one of the pair).
    pub fn normal(&mut self) -> f32 {
        let u1 = self.uniform().max(1e-12);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [a, b).
    pub fn range_f64(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.next_f64()
    }

    /// Uniform in [−s, s).
    pub fn jitter(&mut self, s: f64) -> f64 {
        self.range_f64(-s, s)
    }

    /// Standard normal (Box–Muller, one of the pair).
    pub fn normal_f64(&mut self) -> f64 {
        let u = 1.0 - self.next_f64();
        let v = self.next_f64();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The textbook SplitMix64 step: the crate's generator must be this one, since the
    /// recorded scenes and golden checkpoints were made with it.
    fn reference(state: &mut u64) -> u64 {
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    #[test]
    fn the_stream_is_splitmix64_and_its_state_resumes_it() {
        let mut state = 42 ^ SEED_OFFSET;
        let mut g = Rng::new(42);
        for _ in 0..100 {
            assert_eq!(g.next_u64(), reference(&mut state));
        }
        assert_eq!(g.state(), state);
        let mut resumed = Rng::from_state(g.state());
        assert_eq!(resumed.next_u64(), g.next_u64());
    }

    #[test]
    fn draws_are_uniform_and_in_range() {
        let mut g = Rng::new(7);
        let n = 100_000;
        let (mut s32, mut s64, mut sn) = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..n {
            let (a, b) = (g.uniform(), g.next_f64());
            assert!((0.0..1.0).contains(&a) && (0.0..1.0).contains(&b));
            s32 += a as f64;
            s64 += b;
            sn += g.normal_f64();
        }
        // The standard error of the mean of U(0, 1) is sqrt(1/12/n) ≈ 0.0009.
        assert!((s32 / n as f64 - 0.5).abs() < 0.005 && (s64 / n as f64 - 0.5).abs() < 0.005);
        assert!((sn / n as f64).abs() < 0.02);
        assert!((0..1000).all(|_| (-2.0..2.0).contains(&g.jitter(2.0)) && (1.0..3.0).contains(&g.range(1.0, 3.0))));
    }

    #[test]
    fn streams_differ() {
        let a = Rng::stream(1, 0).next_u64();
        let b = Rng::stream(1, 1).next_u64();
        let c = Rng::stream(2, 0).next_u64();
        assert!(a != b && a != c && b != c);
    }
}
