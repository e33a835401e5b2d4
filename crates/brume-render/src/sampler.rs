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

/// The random numbers of one camera sample: a PCG32 (XSH-RR) stream, and (with
/// [`SamplerKind::Sobol`]) stratified dimensions for the decisions that matter most.
#[derive(Clone, Debug)]
pub struct Sampler {
    state: u64,
    inc: u64,
    /// The pixel's key for the stratified dimensions (`None`: they come from the stream).
    ld_key: Option<u64>,
    /// The sample's index within its pixel, bit-reversed.
    index_rev: u32,
    /// The path vertex whose dimensions [`Sampler::ld_1d`]/[`Sampler::ld_2d`] give.
    vertex: u32,
}

/// Which numbers a camera sample's decisions use (`render.sampler`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SamplerKind {
    /// Every number from the sample's PCG32 stream (the v1/v2 streams, bit for bit).
    Independent,
    /// The pixel position, lens, time, hero channel and, per path vertex, the first
    /// free-flight distance, the light choice and sample, the phase/BSDF direction and
    /// roulette come from Owen-scrambled, shuffled Sobol points (a (0, 2)-sequence per pair
    /// of dimensions, scrambled and shuffled independently per pixel and dimension): each
    /// number is uniform and independent of the others, so every estimator stays unbiased,
    /// while each dimension is stratified across the pixel's samples. The rest (delta and
    /// ratio tracking after the first distance) uses the stream.
    #[default]
    Sobol,
}

/// The dimension slots of one path vertex (camera vertex: `Camera*`), for
/// [`Sampler::ld_1d`] and [`Sampler::ld_2d`].
pub mod slot {
    /// The film position (2D).
    pub const CAMERA_FILM: u32 = 0;
    /// The lens point (2D).
    pub const CAMERA_LENS: u32 = 1;
    /// The shutter time (1D).
    pub const CAMERA_TIME: u32 = 2;
    /// The spectral-MIS hero channel (1D).
    pub const CAMERA_HERO: u32 = 3;
    /// The first unit-rate optical depth of the vertex's free flight (1D).
    pub const FLIGHT: u32 = 4;
    /// The real/null decision at the free flight's first tentative collision (1D).
    pub const FLIGHT_ACCEPT: u32 = 11;
    /// The first unit-rate optical depth of the next-event shadow ray (1D).
    pub const SHADOW: u32 = 12;
    /// The light choice of next-event estimation (1D).
    pub const LIGHT_CHOICE: u32 = 5;
    /// The point or direction on the chosen light (2D).
    pub const LIGHT_SAMPLE: u32 = 6;
    /// A third number for the light sample (1D: the emitting triangle).
    pub const LIGHT_EXTRA: u32 = 7;
    /// The phase lobe (1D).
    pub const SCATTER_LOBE: u32 = 8;
    /// The continuation direction (2D).
    pub const SCATTER_DIR: u32 = 9;
    /// Russian roulette (1D).
    pub const ROULETTE: u32 = 10;
    /// Slots per vertex.
    pub(crate) const COUNT: u32 = 13;
}

/// Laine and Karras' nested-uniform permutation in its hashed form (each output bit
/// depends only on the same and lower input bits), applied to bit-reversed values it
/// is an Owen scramble (Burley, "Practical Hash-based Owen Scrambling", JCGT 2020).
#[inline]
fn lk_permute(mut x: u32, seed: u32) -> u32 {
    x ^= x.wrapping_mul(0x3d20_adea);
    x = x.wrapping_add(seed);
    x = x.wrapping_mul((seed >> 16) | 1);
    x ^= x.wrapping_mul(0x0552_6c56);
    x ^= x.wrapping_mul(0x53a2_2864);
    x
}

/// The second Sobol dimension (generator: the Pascal matrix mod 2) in the bit-reversed
/// domain: `SOBOL_1_REV[b][byte]` is the XOR of the bit-reversed direction numbers of the
/// bits of `byte << 8b` of a bit-reversed index, so that four lookups give
/// `reverse(sobol_1(reverse(r)))`.
const SOBOL_1_REV: [[u32; 256]; 4] = sobol_1_rev_tables();

const fn sobol_1_rev_tables() -> [[u32; 256]; 4] {
    // Direction number j of the index's bit j: v_0 = 2^31, v_{j+1} = v_j ^ (v_j >> 1).
    let mut v = [0u32; 32];
    v[0] = 1 << 31;
    let mut j = 1;
    while j < 32 {
        v[j] = v[j - 1] ^ (v[j - 1] >> 1);
        j += 1;
    }
    // Bit b of the reversed index is the index's bit 31 - b.
    let mut t = [[0u32; 256]; 4];
    let mut b = 0;
    while b < 4 {
        let mut byte = 0;
        while byte < 256 {
            let mut acc = 0u32;
            let mut k = 0;
            while k < 8 {
                if byte & (1 << k) != 0 {
                    acc ^= v[31 - (8 * b + k)].reverse_bits();
                }
                k += 1;
            }
            t[b][byte] = acc;
            byte += 1;
        }
        b += 1;
    }
    t
}

/// `reverse(sobol_1(reverse(r)))`: the second Sobol dimension of the point whose
/// bit-reversed index is `r`, bit-reversed.
#[inline]
fn sobol_1_rev(r: u32) -> u32 {
    let [b0, b1, b2, b3] = r.to_le_bytes();
    SOBOL_1_REV[0][usize::from(b0)] ^ SOBOL_1_REV[1][usize::from(b1)] ^ SOBOL_1_REV[2][usize::from(b2)] ^ SOBOL_1_REV[3][usize::from(b3)]
}

/// The second Sobol dimension (generator: the Pascal matrix mod 2) of point `i`, by the
/// definition (for tests of the tables).
#[cfg(test)]
fn sobol_1(mut i: u32) -> u32 {
    let mut v = 1u32 << 31;
    let mut r = 0;
    while i != 0 {
        if i & 1 != 0 {
            r ^= v;
        }
        i >>= 1;
        v ^= v >> 1;
    }
    r
}

const PCG_MULT: u64 = 6_364_136_223_846_793_005;

/// What the samplers of one pixel share: its stream and its key for the stratified
/// dimensions, hashed once per pixel instead of once per sample (four of the seven hashes
/// that start a sample).
#[derive(Clone, Copy, Debug)]
pub struct PixelStreams {
    stream: u64,
    ld_key: Option<u64>,
}

impl PixelStreams {
    /// The streams of pixel `pixel` (row-major index) under `seed`, with stratified
    /// dimensions from `kind`.
    #[inline]
    pub fn new(seed: u64, pixel: u64, kind: SamplerKind) -> Self {
        PixelStreams {
            stream: mix64(mix64(seed ^ 0x5851_f42d_4c95_7f2d) ^ pixel),
            ld_key: (kind == SamplerKind::Sobol).then(|| mix64(mix64(seed ^ 0x1d8e_4e27_c47d_124f) ^ pixel)),
        }
    }

    /// The sampler of sample `sample`: [`Sampler::with_kind`] of the same seed, pixel
    /// and kind.
    #[inline]
    pub fn sample(&self, sample: u64) -> Sampler {
        let init = mix64(self.stream ^ mix64(sample.wrapping_add(0x2545_f491_4f6c_dd1d)));
        let mut sampler = Sampler {
            state: 0,
            inc: (self.stream << 1) | 1,
            ld_key: None,
            index_rev: (sample as u32).reverse_bits(),
            vertex: 0,
        };
        sampler.next_u32();
        sampler.state = sampler.state.wrapping_add(init);
        sampler.next_u32();
        sampler.ld_key = self.ld_key;
        sampler
    }
}

impl Sampler {
    /// The stream of sample `sample` of pixel `pixel` (row-major index) under `seed`.
    pub fn new(seed: u64, pixel: u64, sample: u64) -> Self {
        PixelStreams::new(seed, pixel, SamplerKind::Independent).sample(sample)
    }

    /// The same stream, with stratified dimensions from `kind` (a key of `seed` and `pixel`).
    pub fn with_kind(seed: u64, pixel: u64, sample: u64, kind: SamplerKind) -> Self {
        PixelStreams::new(seed, pixel, kind).sample(sample)
    }

    /// Whether the dimensions are stratified ([`SamplerKind::Sobol`]).
    #[inline]
    pub fn is_stratified(&self) -> bool {
        self.ld_key.is_some()
    }

    /// Starts the dimensions of path vertex `vertex` (0: the camera ray's).
    #[inline]
    pub fn start_vertex(&mut self, vertex: u32) {
        self.vertex = vertex;
    }

    /// The hash of dimension `slot` of the current vertex.
    #[inline]
    fn dimension_hash(&self, key: u64, slot: u32) -> u64 {
        mix64(key ^ (u64::from(self.vertex) * u64::from(slot::COUNT) + u64::from(slot)).wrapping_mul(0x9e37_79b9_7f4a_7c15))
    }

    /// A 32-bit fraction widened to 53 bits with hashed low digits (an Owen scramble's
    /// digits beyond the point set's 32 are independent and uniform).
    #[inline]
    fn widen(x: u32, low: u64) -> f64 {
        ((u64::from(x) << 21) | (low >> 43)) as f64 * (1.0 / 9_007_199_254_740_992.0)
    }

    /// The shuffled index of dimension hash `h`, bit-reversed: `reverse(owen(index))`.
    /// (An Owen-scrambled index permutes the samples within every aligned block of 2^k,
    /// so the first 2^k samples stay a block of the sequence: Burley 2020.)
    #[inline]
    fn shuffled_rev(&self, h: u64) -> u32 {
        lk_permute(self.index_rev, h as u32)
    }

    /// Dimension `slot` of the current vertex: a stratified uniform number in [0, 1)
    /// (the stream's next number with [`SamplerKind::Independent`]).
    #[inline(always)]
    pub fn ld_1d(&mut self, slot: u32) -> f64 {
        let Some(key) = self.ld_key else {
            return self.next_f64();
        };
        let h = self.dimension_hash(key, slot);
        let r = self.shuffled_rev(h);
        // The van der Corput point of the shuffled index i is reverse(i) = r; its Owen
        // scramble is reverse(LK(reverse(r))).
        let x = lk_permute(r.reverse_bits(), (h >> 32) as u32).reverse_bits();
        Self::widen(x, (h ^ u64::from(r)).wrapping_mul(0x9e37_79b9_7f4a_7c15))
    }

    /// Dimensions `slot` (two of them) of the current vertex: a stratified pair in
    /// [0, 1)^2 (the stream's next two numbers with [`SamplerKind::Independent`]).
    #[inline(always)]
    pub fn ld_2d(&mut self, slot: u32) -> (f64, f64) {
        let Some(key) = self.ld_key else {
            let u = self.next_f64();
            return (u, self.next_f64());
        };
        let h = self.dimension_hash(key, slot);
        let r = self.shuffled_rev(h);
        let x = lk_permute(r.reverse_bits(), (h >> 32) as u32).reverse_bits();
        let s_y = (h.wrapping_mul(0xd6e8_feb8_6659_fd93) >> 32) as u32;
        let y = lk_permute(sobol_1_rev(r), s_y).reverse_bits();
        let low = (h ^ u64::from(r)).wrapping_mul(0x9e37_79b9_7f4a_7c15);
        (Self::widen(x, low), Self::widen(y, low << 21))
    }

    /// A unit-rate exponential from dimension `slot`.
    #[inline]
    pub fn ld_optical_depth(&mut self, slot: u32) -> f64 {
        -(1.0 - self.ld_1d(slot)).ln()
    }

    /// [`Sampler::ld_optical_depth`] where the dimensions are stratified, else `None` (the
    /// caller then draws from the stream where it always did).
    #[inline]
    pub fn ld_optical_depth_opt(&mut self, slot: u32) -> Option<f64> {
        self.ld_key.map(|_| self.ld_optical_depth(slot))
    }

    /// A roulette number: dimension `slot` (the stream's 24-bit [`Sampler::next_f32`]
    /// with [`SamplerKind::Independent`], as v1 drew it).
    #[inline]
    pub fn ld_roulette(&mut self, slot: u32) -> f32 {
        if self.ld_key.is_some() {
            // Rounded down to the f32 below (a cast could round up to 1).
            let u = self.ld_1d(slot);
            let f = u as f32;
            if f64::from(f) > u { f.next_down() } else { f }
        } else {
            self.next_f32()
        }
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
    fn pixel_streams_give_the_per_sample_construction() {
        // The construction every sample used before the per-pixel part was hoisted: the
        // streams (and so every image) must be the same bits.
        let reference = |seed: u64, pixel: u64, sample: u64, kind: SamplerKind| {
            let stream = mix64(mix64(seed ^ 0x5851_f42d_4c95_7f2d) ^ pixel);
            let init = mix64(stream ^ mix64(sample.wrapping_add(0x2545_f491_4f6c_dd1d)));
            let mut s = Sampler {
                state: 0,
                inc: (stream << 1) | 1,
                ld_key: None,
                index_rev: (sample as u32).reverse_bits(),
                vertex: 0,
            };
            s.next_u32();
            s.state = s.state.wrapping_add(init);
            s.next_u32();
            if kind == SamplerKind::Sobol {
                s.ld_key = Some(mix64(mix64(seed ^ 0x1d8e_4e27_c47d_124f) ^ pixel));
            }
            s
        };
        for kind in [SamplerKind::Independent, SamplerKind::Sobol] {
            for (seed, pixel) in [(0, 0), (1, 7), (u64::MAX, 123_456), (42, u64::MAX)] {
                let streams = PixelStreams::new(seed, pixel, kind);
                for sample in [0, 1, 2, 255, 1 << 20, u64::MAX] {
                    let (mut a, mut b) = (streams.sample(sample), reference(seed, pixel, sample, kind));
                    assert_eq!((a.state, a.inc, a.ld_key, a.index_rev), (b.state, b.inc, b.ld_key, b.index_rev));
                    let mut c = Sampler::with_kind(seed, pixel, sample, kind);
                    for v in 0..3 {
                        for s in [&mut a, &mut b, &mut c] {
                            s.start_vertex(v);
                        }
                        let x = (a.ld_2d(slot::LIGHT_SAMPLE), a.ld_1d(slot::FLIGHT), a.next_u32());
                        assert_eq!(x, (b.ld_2d(slot::LIGHT_SAMPLE), b.ld_1d(slot::FLIGHT), b.next_u32()));
                        assert_eq!(x, (c.ld_2d(slot::LIGHT_SAMPLE), c.ld_1d(slot::FLIGHT), c.next_u32()));
                    }
                }
            }
        }
    }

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

    /// The byte tables give the second Sobol dimension as its definition does.
    #[test]
    fn sobol_tables_match_the_definition() {
        let mut s = Sampler::new(0, 0, 0);
        for i in (0..4096u32).chain((0..4096).map(|_| s.next_u32())) {
            assert_eq!(sobol_1_rev(i.reverse_bits()), sobol_1(i).reverse_bits(), "index {i}");
        }
        // The first points of the (0, 2)-sequence: 0, 1/2, 3/4, 1/4 (Sobol's second dimension).
        let firsts: Vec<u32> = (0..4).map(sobol_1).collect();
        assert_eq!(firsts, [0, 1 << 31, 3 << 30, 1 << 30]);
    }

    /// The independent kind gives the stream's numbers, in the stream's order.
    #[test]
    fn independent_dimensions_are_the_stream() {
        let mut a = Sampler::new(5, 17, 9);
        let mut b = Sampler::with_kind(5, 17, 9, SamplerKind::Independent);
        for k in 0..8 {
            b.start_vertex(k);
            assert_eq!(a.next_f64().to_bits(), b.ld_1d(slot::FLIGHT).to_bits());
            let (x, y) = b.ld_2d(slot::SCATTER_DIR);
            assert_eq!((a.next_f64().to_bits(), a.next_f64().to_bits()), (x.to_bits(), y.to_bits()));
            assert_eq!(a.next_f32().to_bits(), b.ld_roulette(slot::ROULETTE).to_bits());
            assert!(b.ld_optical_depth_opt(slot::SHADOW).is_none());
        }
    }

    fn sobol(pixel: u64, sample: u32, vertex: u32) -> Sampler {
        let mut s = Sampler::with_kind(3, pixel, u64::from(sample), SamplerKind::Sobol);
        s.start_vertex(vertex);
        s
    }

    /// Each 1D dimension puts the first 2^k samples of a pixel one per interval of width
    /// 2^-k, and each 2D dimension makes them a (0, k, 2)-net: one point in every
    /// elementary box of area 2^-k (every shape). An independent stream fails both.
    #[test]
    fn sobol_dimensions_are_stratified() {
        for (pixel, vertex, slot) in [
            (0u64, 0u32, slot::CAMERA_FILM),
            (77, 3, slot::SCATTER_DIR),
            (12_345, 9, slot::LIGHT_SAMPLE),
        ] {
            for k in [1u32, 4, 8] {
                let n = 1usize << k;
                let mut seen_1d = vec![false; n];
                let pts: Vec<(f64, f64)> = (0..n as u32)
                    .map(|i| {
                        let u = sobol(pixel, i, vertex).ld_1d(slot::FLIGHT);
                        let cell = (u * n as f64) as usize;
                        assert!(!seen_1d[cell], "1D: two samples in interval {cell} of {n}");
                        seen_1d[cell] = true;
                        sobol(pixel, i, vertex).ld_2d(slot)
                    })
                    .collect();
                for a in 0..=k {
                    let (nx, ny) = (1usize << a, 1usize << (k - a));
                    let mut seen = vec![false; n];
                    for &(x, y) in &pts {
                        assert!((0.0..1.0).contains(&x) && (0.0..1.0).contains(&y));
                        let cell = (x * nx as f64) as usize * ny + (y * ny as f64) as usize;
                        assert!(!seen[cell], "2D: two of {n} samples in box {cell} ({nx} x {ny})");
                        seen[cell] = true;
                    }
                }
            }
        }
        // The stream is not stratified: 256 samples leave intervals of 1/256 empty.
        let filled: std::collections::HashSet<usize> = (0..256).map(|i| (Sampler::new(3, 0, i).next_f64() * 256.0) as usize).collect();
        assert!(filled.len() < 256);
    }

    /// Across pixels the stratified numbers are uniform and uncorrelated: between two slots
    /// of one vertex, between one slot of two vertices, and between x and y of a pair
    /// (means within 4 standard errors of 1/2, covariances within 4 of 0).
    #[test]
    fn sobol_dimensions_are_uniform_and_independent() {
        let n = 1 << 16;
        let pairs: [(&dyn Fn(&mut Sampler) -> f64, &dyn Fn(&mut Sampler) -> f64); 3] = [
            (&|s| s.ld_1d(slot::FLIGHT), &|s| s.ld_1d(slot::LIGHT_CHOICE)),
            (&|s| s.ld_1d(slot::FLIGHT), &|s| {
                s.start_vertex(s.vertex + 1);
                s.ld_1d(slot::FLIGHT)
            }),
            (&|s| s.ld_2d(slot::SCATTER_DIR).0, &|s| s.ld_2d(slot::SCATTER_DIR).1),
        ];
        for (k, (fa, fb)) in pairs.iter().enumerate() {
            let (mut sa, mut sb, mut sab) = (0.0, 0.0, 0.0);
            for j in 0..n {
                // Samples 0..16 of 4096 pixels.
                let mut s = sobol(j as u64 / 16, (j % 16) as u32, 2);
                let a = fa(&mut s);
                let b = fb(&mut s);
                sa += a;
                sb += b;
                sab += (a - 0.5) * (b - 0.5);
            }
            let nf = n as f64;
            let se_mean = (1.0 / (12.0 * nf)).sqrt();
            let se_cov = 1.0 / 12.0 / nf.sqrt();
            assert!((sa / nf - 0.5).abs() < 4.0 * se_mean, "pair {k}: mean {}", sa / nf);
            assert!((sb / nf - 0.5).abs() < 4.0 * se_mean, "pair {k}: mean {}", sb / nf);
            assert!((sab / nf).abs() < 4.0 * se_cov, "pair {k}: covariance {}", sab / nf);
        }
    }

    /// A roulette number never rounds up past the f64 it came from.
    #[test]
    fn roulette_numbers_round_down() {
        for i in 0..4096 {
            let mut a = sobol(9, i, 1);
            let mut b = sobol(9, i, 1);
            let f = a.ld_roulette(slot::ROULETTE);
            let u = b.ld_1d(slot::ROULETTE);
            assert!(f64::from(f) <= u && f < 1.0);
        }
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
