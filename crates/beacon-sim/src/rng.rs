//! Counter-based random numbers: every sample is a pure function of (seed, frame, place).
//!
//! Rendering must be deterministic in `(seed, frame)` whatever the thread or order, so there is
//! no stateful generator shared across frames: each pixel or object hashes its own coordinates.

/// SplitMix64 finaliser: a bijective 64-bit mixer with full avalanche.
#[inline(always)]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Golden-ratio increment used to separate consecutive counters.
pub const GOLDEN: u64 = 0x9e37_79b9_7f4a_7c15;

/// Hash of a seed and up to three counters.
#[inline]
pub fn hash3(seed: u64, a: u64, b: u64, c: u64) -> u64 {
    mix64(mix64(mix64(seed ^ a.wrapping_mul(GOLDEN)) ^ b.wrapping_mul(0xd6e8_feb8_6659_fd93)) ^ c)
}

/// Uniform in `[0, 1)` from the top 53 bits.
#[inline(always)]
pub fn unit(h: u64) -> f64 {
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A small sequential generator (SplitMix64) for set-up work: scene layout, hot pixels.
#[derive(Debug, Clone)]
pub struct SplitMix {
    state: u64,
}

impl SplitMix {
    /// A generator for `seed` and a purpose tag (so that different uses do not correlate).
    pub fn new(seed: u64, tag: u64) -> Self {
        SplitMix {
            state: mix64(seed ^ tag.wrapping_mul(GOLDEN)),
        }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GOLDEN);
        mix64(self.state)
    }

    /// Uniform in `[0, 1)`.
    pub fn unit(&mut self) -> f64 {
        unit(self.next_u64())
    }

    /// Uniform in `[lo, hi)`.
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Log-uniform in `[lo, hi)` (both positive).
    pub fn log_range(&mut self, lo: f64, hi: f64) -> f64 {
        (lo.ln() + (hi.ln() - lo.ln()) * self.unit()).exp()
    }

    /// Uniform integer in `0..n` (`n > 0`).
    pub fn below(&mut self, n: u64) -> u64 {
        ((u128::from(self.next_u64()) * u128::from(n)) >> 64) as u64
    }

    /// A standard normal sample.
    pub fn normal(&mut self) -> f64 {
        inverse_normal_cdf(self.unit().max(1e-300))
    }
}

/// Standard normal cumulative distribution function.
#[inline]
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * libm::erfc(-x * std::f64::consts::FRAC_1_SQRT_2)
}

/// Inverse of the standard normal CDF (Acklam's rational approximation refined by one Halley
/// step, relative error below 1e-12 in double precision).
pub fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let p = p.clamp(1e-300, 1.0 - 1e-16);
    let plow = 0.02425;
    let x = if p < plow {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - plow {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    // One Halley step against the exact CDF.
    let e = normal_cdf(x) - p;
    let u = e * (2.0 * std::f64::consts::PI).sqrt() * (x * x / 2.0).exp();
    x - u / (1.0 + x * u / 2.0)
}

/// Size of the [`NormalTable`] (quantiles of the standard normal).
pub const NORMAL_TABLE_BITS: u32 = 12;

/// Stratified quantiles of the standard normal for fast sampling in large bright regions.
#[derive(Debug, Clone)]
pub struct NormalTable {
    q: Vec<f32>,
}

impl NormalTable {
    /// Builds the table of `2^NORMAL_TABLE_BITS` mid-bin quantiles.
    pub fn new() -> Self {
        let n = 1usize << NORMAL_TABLE_BITS;
        let q = (0..n)
            .map(|i| inverse_normal_cdf((i as f64 + 0.5) / n as f64) as f32)
            .collect();
        NormalTable { q }
    }

    /// A standard normal sample from 32 random bits: table quantile for the bulk, exact
    /// inversion in the outermost bins (so the tails are right).
    #[inline]
    pub fn sample(&self, bits: u32) -> f32 {
        let i = (bits >> (32 - NORMAL_TABLE_BITS)) as usize;
        if i == 0 || i == self.q.len() - 1 {
            let n = self.q.len() as f64;
            let frac = f64::from(bits & ((1 << (32 - NORMAL_TABLE_BITS)) - 1) | 1)
                / f64::from(1u32 << (32 - NORMAL_TABLE_BITS));
            let p = (i as f64 + frac) / n;
            return inverse_normal_cdf(p) as f32;
        }
        self.q[i]
    }
}

impl Default for NormalTable {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_normal_round_trips() {
        for &p in &[1e-9, 1e-4, 0.01, 0.2, 0.5, 0.77, 0.999, 1.0 - 1e-7] {
            let x = inverse_normal_cdf(p);
            assert!(
                (normal_cdf(x) - p).abs() < 1e-12 * p.max(1e-3),
                "p {p} x {x}"
            );
        }
        assert!((inverse_normal_cdf(0.841_344_746_068_542_9) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn normal_table_has_unit_moments() {
        let t = NormalTable::new();
        let n = 200_000u64;
        let (mut s, mut s2, mut above3) = (0.0f64, 0.0f64, 0u64);
        for k in 0..n {
            let x = f64::from(t.sample((mix64(k) >> 32) as u32));
            s += x;
            s2 += x * x;
            if x > 3.0 {
                above3 += 1;
            }
        }
        let mean = s / n as f64;
        let var = s2 / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.02, "var {var}");
        // P(X > 3) = 1.35e-3: the tail must be present, not cut at the last table bin.
        let p3 = above3 as f64 / n as f64;
        assert!((p3 - 1.35e-3).abs() < 4e-4, "P(x>3) {p3}");
    }

    #[test]
    fn hashes_differ_per_counter() {
        assert_ne!(hash3(1, 0, 0, 0), hash3(1, 1, 0, 0));
        assert_ne!(hash3(1, 0, 1, 0), hash3(1, 0, 0, 1));
        assert_eq!(hash3(5, 6, 7, 8), hash3(5, 6, 7, 8));
        let mut r = SplitMix::new(3, 4);
        let v: Vec<u64> = (0..5).map(|_| r.below(10)).collect();
        assert!(v.iter().all(|&x| x < 10));
    }
}
