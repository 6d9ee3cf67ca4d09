//! The seeded generator used for every draw in this crate (SplitMix64 from
//! unif-core, plus the few helpers the samplers need).

use glam::Vec3;
use unif_core::init::SplitMix64;

/// Deterministic generator: same seed, same draws, on every platform.
#[derive(Debug, Clone)]
pub struct Rng(SplitMix64);

impl Rng {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self(SplitMix64::new(seed))
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0.uniform()
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.0.uniform() as f32
    }

    /// Uniform integer in [0, n); n > 0.
    pub fn below(&mut self, n: usize) -> usize {
        ((self.0.uniform() * n as f64) as usize).min(n - 1)
    }

    /// Standard normal.
    pub fn normal(&mut self) -> f32 {
        self.0.normal() as f32
    }

    /// A vector of three independent standard normals.
    pub fn normal3(&mut self) -> Vec3 {
        Vec3::new(self.normal(), self.normal(), self.normal())
    }

    /// A uniformly distributed unit vector.
    pub fn unit3(&mut self) -> Vec3 {
        loop {
            if let Some(v) = self.normal3().try_normalize() {
                return v;
            }
        }
    }

    /// Derives an independent stream (for per-frame or per-view seeds).
    pub fn fork(&mut self, salt: u64) -> Rng {
        Rng::new(self.0.next_u64() ^ salt.wrapping_mul(0xD6E8_FEB8_6659_FD93))
    }
}

/// Mixes a seed and an index into a new seed (stable across runs).
pub fn mix_seed(seed: u64, index: u64) -> u64 {
    let mut r = SplitMix64::new(seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    r.next_u64()
}
