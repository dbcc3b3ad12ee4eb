//! Deterministic randomness: a SplitMix64 stream for sequential draws and a stateless
//! hash for per-ray noise (so a scan cast in parallel is identical on any thread count).

/// SplitMix64 (Steele et al. 2014): small, fast, and good enough for simulation noise.
#[derive(Clone, Debug)]
pub struct Rng {
    state: u64,
}

/// The SplitMix64 output function of `x`.
pub fn mix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// A uniform draw in `[0, 1)` from the hash of `key`.
pub fn hash_uniform(key: u64) -> f64 {
    (mix(key) >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A standard normal draw from the hash of `key` (Box-Muller on two hashed uniforms).
pub fn hash_normal(key: u64) -> f64 {
    let u1 = hash_uniform(key).max(1e-300);
    let u2 = hash_uniform(key ^ 0x5851_F42D_4C95_7F2D);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

impl Rng {
    /// A stream seeded by `seed`.
    pub fn new(seed: u64) -> Rng {
        Rng { state: mix(seed ^ 0x2545_F491_4F6C_DD1D) }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix(self.state)
    }

    /// Uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Standard normal.
    pub fn normal(&mut self) -> f64 {
        hash_normal(self.next_u64())
    }

    /// An index in `0..n` (`n > 0`).
    pub fn index(&mut self, n: usize) -> usize {
        ((self.uniform() * n as f64) as usize).min(n.saturating_sub(1))
    }
}

/// A draw of unit variance from a hash: the sum of four uniforms (its 16-bit quarters),
/// centred and scaled (Irwin-Hall: near-Gaussian, bounded at ±3.5σ), at a tenth of the
/// cost of [`hash_normal`]'s Box-Muller (the cameras draw one per pixel).
pub fn fast_normal(h: u64) -> f64 {
    // The quarters summed as integers: exact, as the four quotients' sum is.
    let q = (h & 0xFFFF) + ((h >> 16) & 0xFFFF) + ((h >> 32) & 0xFFFF) + (h >> 48);
    // Below 2^18: through u32, a plain integer conversion on x86-64.
    (q as u32 as f64 / 65536.0 - 2.0) * 3f64.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_draws_have_unit_variance() {
        let mut r = Rng::new(7);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| r.normal()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.02, "variance {var}");
        let u: Vec<f64> = (0..n).map(|_| r.uniform()).collect();
        assert!(u.iter().all(|x| (0.0..1.0).contains(x)));
        assert!((u.iter().sum::<f64>() / n as f64 - 0.5).abs() < 0.01);
        let f: Vec<f64> = (0..n as u64).map(|i| fast_normal(mix(i))).collect();
        let mean = f.iter().sum::<f64>() / n as f64;
        let var = f.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.01 && (var - 1.0).abs() < 0.02, "fast_normal: mean {mean}, variance {var}");
    }
}
