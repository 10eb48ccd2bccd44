//! The one seeded pseudo-random generator of the host: SplitMix64 (Steele,
//! Lea, Flood 2014; `rand_xoshiro::SplitMix64`), with the draws the
//! simulator (camera noise, fault injection) and the random tests take
//! from it. Same seed, same sequence, on every machine.

use rand_xoshiro::rand_core::{Rng, SeedableRng};
use rand_xoshiro::SplitMix64;

/// A SplitMix64 generator and its draws.
#[derive(Clone, Debug)]
pub struct SeededRng(SplitMix64);

impl SeededRng {
    /// A generator whose state is `seed`.
    pub fn new(seed: u64) -> Self {
        Self(SplitMix64::seed_from_u64(seed))
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in `[0, 1)`: the top 53 bits of [`next_u64`](Self::next_u64)
    /// times 2⁻⁵³.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi)`: `lo + (hi − lo) ·` [`next_f64`](Self::next_f64).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }

    /// All 64 bits of [`next_u64`](Self::next_u64) as a fraction of 2⁶⁴,
    /// rounded to the nearest `f64` (so in `[0, 1]`).
    pub fn next_f64_rounded(&mut self) -> f64 {
        self.next_u64() as f64 / (u64::MAX as f64 + 1.0)
    }

    /// Two independent standard normal samples (Box–Muller).
    pub fn normal_pair(&mut self) -> (f64, f64) {
        let u1 = 1.0 - self.next_f64(); // (0, 1]
        let u2 = self.next_f64();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (2.0 * core::f64::consts::PI * u2).sin_cos();
        (r * c, r * s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The hand-written SplitMix64 the host carried before this module.
    fn reference_next(state: &mut u64) -> u64 {
        *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    #[test]
    fn streams_are_the_hand_written_ones() {
        // The reference implementation's first outputs for seed 0.
        let mut g = SeededRng::new(0);
        assert_eq!(g.next_u64(), 0xe220_a839_7b1d_cdaf);
        assert_eq!(g.next_u64(), 0x6e78_9e6a_a1b9_65f4);
        for seed in [0u64, 1, 5, 0x5eed_ca3e, 0xfa17 ^ 5, u64::MAX] {
            let mut g = SeededRng::new(seed);
            let mut s = seed;
            for _ in 0..1000 {
                assert_eq!(g.next_u64(), reference_next(&mut s));
            }
            // The float draws as the old copies wrote them.
            let (mut g, mut s) = (SeededRng::new(seed), seed);
            for _ in 0..1000 {
                let old = (reference_next(&mut s) >> 11) as f64 / (1u64 << 53) as f64;
                assert_eq!(g.next_f64().to_bits(), old.to_bits());
                let old =
                    0.2 + (0.5 - 0.2) * (reference_next(&mut s) >> 11) as f64 / (1u64 << 53) as f64;
                assert_eq!(g.uniform(0.2, 0.5).to_bits(), old.to_bits());
                let old = reference_next(&mut s) as f64 / (u64::MAX as f64 + 1.0);
                assert_eq!(g.next_f64_rounded().to_bits(), old.to_bits());
            }
        }
    }

    #[test]
    fn uniform_and_normal_moments() {
        let mut g = SeededRng::new(42);
        let n = 20_000;
        let m = (0..n).map(|_| g.next_f64()).sum::<f64>() / n as f64;
        assert!((m - 0.5).abs() < 0.01, "{m}");
        let (mut s, mut s2) = (0.0, 0.0);
        for _ in 0..n / 2 {
            let (a, b) = g.normal_pair();
            s += a + b;
            s2 += a * a + b * b;
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.03, "{mean}");
        assert!((var - 1.0).abs() < 0.05, "{var}");
    }
}
