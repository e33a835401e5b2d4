//! Deterministic random streams.
//!
//! Every camera sample draws from its own PCG32 stream, seeded from `(seed, pixel, sample)`
//! by SplitMix64 hashing. Nothing depends on which thread renders a pixel or in which
//! order, so the same scene, seed and spp give the same image on any number of threads.

/// SplitMix64's finaliser: a bijective 64-bit hash with good avalanche.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// An independent sampler: a PCG32 (XSH-RR) stream per camera sample.
#[derive(Clone, Debug)]
pub struct Sampler {
    state: u64,
    inc: u64,
}

const PCG_MULT: u64 = 6_364_136_223_846_793_005;

impl Sampler {
    /// The stream of sample `sample` of pixel `pixel` (row-major index) under `seed`.
    pub fn new(seed: u64, pixel: u64, sample: u64) -> Self {
        let stream = mix64(mix64(seed ^ 0x5851_f42d_4c95_7f2d) ^ pixel);
        let init = mix64(stream ^ mix64(sample.wrapping_add(0x2545_f491_4f6c_dd1d)));
        let mut sampler = Sampler {
            state: 0,
            inc: (stream << 1) | 1,
        };
        sampler.next_u32();
        sampler.state = sampler.state.wrapping_add(init);
        sampler.next_u32();
        sampler
    }

    /// The next 32 random bits.
    #[inline]
    pub fn next_u32(&mut self) -> u32 {
        let old = self.state;
        self.state = old.wrapping_mul(PCG_MULT).wrapping_add(self.inc);
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        let rot = (old >> 59) as u32;
        xorshifted.rotate_right(rot)
    }

    /// A uniform number in [0, 1) with 24 random bits.
    #[inline]
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u32() >> 8) as f32 * (1.0 / 16_777_216.0)
    }

    /// A uniform number in [0, 1) with 53 random bits.
    #[inline]
    pub fn next_f64(&mut self) -> f64 {
        let hi = u64::from(self.next_u32()) << 21;
        let lo = u64::from(self.next_u32() >> 11);
        (hi | lo) as f64 * (1.0 / 9_007_199_254_740_992.0)
    }

    /// A unit-rate exponential: an optical depth to the next tentative collision.
    #[inline]
    pub fn optical_depth(&mut self) -> f64 {
        -(1.0 - self.next_f64()).ln()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let mut a = Sampler::new(7, 100, 3);
        let mut b = Sampler::new(7, 100, 3);
        let mut c = Sampler::new(7, 100, 4);
        let xs: Vec<u32> = (0..16).map(|_| a.next_u32()).collect();
        let ys: Vec<u32> = (0..16).map(|_| b.next_u32()).collect();
        let zs: Vec<u32> = (0..16).map(|_| c.next_u32()).collect();
        assert_eq!(xs, ys);
        assert_ne!(xs, zs);
    }

    #[test]
    fn uniform_mean_and_range() {
        let mut s = Sampler::new(1, 2, 3);
        let n = 200_000;
        let mut sum = 0.0;
        for _ in 0..n {
            let u = s.next_f64();
            assert!((0.0..1.0).contains(&u));
            sum += u;
        }
        // Standard error of the mean of U(0,1) is 1/sqrt(12 n).
        let se = (1.0 / (12.0 * n as f64)).sqrt();
        assert!((sum / n as f64 - 0.5).abs() < 4.0 * se);
    }
}
