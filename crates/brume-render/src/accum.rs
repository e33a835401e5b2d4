//! Exact, order-independent per-pixel sums.
//!
//! A pixel's samples may be rendered in one run, split over sample ranges or regions on many
//! machines, or interrupted and resumed; its image must be the same bits every way. Floating
//! point addition is not associative, so the running sums are kept in fixed point instead:
//! every sample's `f32` value (and its square, exact as a product of two 24-bit mantissas) is
//! turned into an integer multiple of a fixed power of two — rounded once, per sample, the same
//! way wherever it is rendered — and the integers are added in wrapping two's complement
//! arithmetic, which is associative and commutative. Sums of any partition of the samples,
//! added in any order, give the same integer; it is converted to `f64` (correctly rounded)
//! only when the pixel is finished.
//!
//! Ranges: [`Sum`] has 96 fractional bits and 96 integer bits (|sum| < 2^95), [`SquareSum`]
//! 128 and 192 (|sum| < 2^191). A sample is representable when every channel's magnitude is
//! below [`MAX_SAMPLE`] = 2^62 (then 2^32 samples of it cannot overflow either sum); smaller
//! magnitudes than 2^-97 (2^-65 for squares) round to zero, far below anything a 32-bit image
//! can show next to a visible pixel.

use glam::Vec3;

/// Largest sample magnitude (exclusive) the sums represent exactly: 2^62.
pub const MAX_SAMPLE: f32 = 4.611_686e18;

/// A wrapping two's-complement fixed-point number of `64 * N` bits with `FRAC` fractional bits.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct FixedSum<const N: usize, const FRAC: i32> {
    limbs: [u64; N],
}

/// The sum of a channel's samples.
pub type Sum = FixedSum<3, 96>;
/// The sum of a channel's squared samples.
pub type SquareSum = FixedSum<5, 128>;

impl<const N: usize, const FRAC: i32> Default for FixedSum<N, FRAC> {
    fn default() -> Self {
        Self { limbs: [0; N] }
    }
}

/// `x` as `(mantissa, exponent, negative)` with `|x| = mantissa * 2^exponent`; `x` finite.
fn decompose(x: f32) -> (u64, i32, bool) {
    let bits = x.to_bits();
    let negative = bits >> 31 != 0;
    let biased = ((bits >> 23) & 0xff) as i32;
    let fraction = u64::from(bits & 0x007f_ffff);
    if biased == 0 {
        (fraction, -149, negative)
    } else {
        (fraction | 0x0080_0000, biased - 150, negative)
    }
}

/// `x` as `(mantissa, exponent, negative)` with `|x| = mantissa * 2^exponent`; `x` finite.
fn decompose_f64(x: f64) -> (u64, i32, bool) {
    let bits = x.to_bits();
    let negative = bits >> 63 != 0;
    let biased = ((bits >> 52) & 0x7ff) as i32;
    let fraction = bits & 0x000f_ffff_ffff_ffff;
    if biased == 0 {
        (fraction, -1074, negative)
    } else {
        (fraction | 0x0010_0000_0000_0000, biased - 1075, negative)
    }
}

impl<const N: usize, const FRAC: i32> FixedSum<N, FRAC> {
    /// Number of 64-bit words of the number.
    pub const WORDS: usize = N;

    /// Adds `x` (finite), rounded to a multiple of 2^-FRAC (half away from zero).
    #[inline]
    pub fn add_f32(&mut self, x: f32) {
        let (m, e, negative) = decompose(x);
        self.add_scaled(m, e + FRAC, negative);
    }

    /// Adds `x` (finite, an `f64`), rounded to a multiple of 2^-FRAC (half away from zero).
    #[inline]
    pub fn add_f64(&mut self, x: f64) {
        let (m, e, negative) = decompose_f64(x);
        self.add_scaled(m, e + FRAC, negative);
    }

    /// Adds `x²` (exact before rounding to a multiple of 2^-FRAC); `x` finite.
    #[inline]
    pub fn add_f32_squared(&mut self, x: f32) {
        let (m, e, _) = decompose(x);
        self.add_scaled(m * m, 2 * e + FRAC, false);
    }

    /// Adds `m * 2^shift` (in units of 2^-FRAC), rounded to an integer.
    #[inline]
    fn add_scaled(&mut self, m: u64, shift: i32, negative: bool) {
        if m == 0 {
            return;
        }
        let (m, shift) = if shift < 0 {
            let right = shift.unsigned_abs();
            if right > 63 {
                return;
            }
            // Round half away from zero (on the magnitude).
            ((m >> right) + ((m >> (right - 1)) & 1), 0u32)
        } else {
            (m, shift.unsigned_abs())
        };
        if m == 0 {
            return;
        }
        let limb = (shift / 64) as usize;
        let wide = u128::from(m) << (shift % 64);
        let (lo, hi) = (wide as u64, (wide >> 64) as u64);
        if negative {
            self.sub_at(limb, lo, hi);
        } else {
            self.add_at(limb, lo, hi);
        }
    }

    /// Adds `lo + hi * 2^64` at word `limb` (wrapping; words beyond the last are dropped).
    /// Straight-line for the two words a sample spans, then a carry walk that almost never
    /// runs: the sample loop's cost (seven of these per sample), not a general big-integer add.
    #[inline]
    fn add_at(&mut self, limb: usize, lo: u64, hi: u64) {
        let Some(word) = self.limbs.get_mut(limb) else { return };
        let (s, mut carry) = word.overflowing_add(lo);
        *word = s;
        let Some(word) = self.limbs.get_mut(limb + 1) else { return };
        let (s1, c1) = word.overflowing_add(hi);
        let (s2, c2) = s1.overflowing_add(u64::from(carry));
        *word = s2;
        carry = c1 | c2;
        let mut k = limb + 2;
        while carry {
            let Some(word) = self.limbs.get_mut(k) else { return };
            let (s, c) = word.overflowing_add(1);
            *word = s;
            carry = c;
            k += 1;
        }
    }

    /// Subtracts `lo + hi * 2^64` at word `limb` (wrapping), as [`FixedSum::add_at`].
    #[inline]
    fn sub_at(&mut self, limb: usize, lo: u64, hi: u64) {
        let Some(word) = self.limbs.get_mut(limb) else { return };
        let (s, mut borrow) = word.overflowing_sub(lo);
        *word = s;
        let Some(word) = self.limbs.get_mut(limb + 1) else { return };
        let (s1, b1) = word.overflowing_sub(hi);
        let (s2, b2) = s1.overflowing_sub(u64::from(borrow));
        *word = s2;
        borrow = b1 | b2;
        let mut k = limb + 2;
        while borrow {
            let Some(word) = self.limbs.get_mut(k) else { return };
            let (s, b) = word.overflowing_sub(1);
            *word = s;
            borrow = b;
            k += 1;
        }
    }

    /// Adds another sum (exact, associative and commutative).
    pub fn merge(&mut self, other: &Self) {
        let mut carry = false;
        for (word, add) in self.limbs.iter_mut().zip(other.limbs) {
            let (s1, c1) = word.overflowing_add(add);
            let (s2, c2) = s1.overflowing_add(u64::from(carry));
            *word = s2;
            carry = c1 || c2;
        }
    }

    /// The sum, correctly rounded to `f64`.
    pub fn to_f64(&self) -> f64 {
        let negative = self.limbs.last().is_some_and(|top| top >> 63 != 0);
        let mut mag = self.limbs;
        if negative {
            // Two's complement negation.
            let mut carry = true;
            for word in &mut mag {
                let (s, c) = (!*word).overflowing_add(u64::from(carry));
                *word = s;
                carry = c;
            }
        }
        let Some(top) = mag.iter().rposition(|&w| w != 0) else {
            return 0.0;
        };
        let hi = mag[top];
        let (lo, below) = match top.checked_sub(1) {
            Some(k) => (mag[k], mag[..k].iter().any(|&w| w != 0)),
            None => (0, false),
        };
        // 128 leading bits, with any lower bit folded in as a sticky bit: the conversion to
        // f64 then rounds as the whole number would (53 < 127).
        let wide = (u128::from(hi) << 64) | u128::from(lo) | u128::from(below);
        let exponent = 64 * (top as i32 - 1) - FRAC;
        let value = wide as f64 * pow2(exponent);
        if negative { -value } else { value }
    }

    /// The number's words, least significant first (for partial files).
    pub fn words(&self) -> [u64; N] {
        self.limbs
    }

    /// The number with these words, least significant first.
    pub fn from_words(limbs: [u64; N]) -> Self {
        Self { limbs }
    }
}

/// 2^k for -1022 <= k <= 1023 (exact).
fn pow2(k: i32) -> f64 {
    f64::from_bits(((k + 1023).clamp(1, 2046) as u64) << 52)
}

/// The running sums of one pixel's samples: RGB, RGB squared, alpha, and the number of
/// samples taken (a dropped, non-representable sample counts as zero radiance).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct PixelSums {
    /// Sums of R, G, B.
    pub sum: [Sum; 3],
    /// Sums of R², G², B².
    pub sum2: [SquareSum; 3],
    /// Sum of alpha.
    pub alpha: Sum,
    /// Samples taken.
    pub count: u32,
}

impl PixelSums {
    /// 64-bit words of one pixel's sums in [`PixelSums::words`] (the count apart).
    pub const WORDS: usize = 4 * Sum::WORDS + 3 * SquareSum::WORDS;

    /// Adds one sample. Returns false (and adds only the alpha and the count) when the
    /// radiance is non-finite or a channel is not below [`MAX_SAMPLE`] in magnitude.
    #[inline]
    pub fn add(&mut self, radiance: Vec3, alpha: f32) -> bool {
        self.count = self.count.wrapping_add(1);
        if alpha.is_finite() && alpha.abs() < MAX_SAMPLE {
            self.alpha.add_f32(alpha);
        }
        let ok = radiance.is_finite() && radiance.abs().max_element() < MAX_SAMPLE;
        if ok {
            for (c, v) in radiance.to_array().into_iter().enumerate() {
                self.sum[c].add_f32(v);
                self.sum2[c].add_f32_squared(v);
            }
        }
        ok
    }

    /// Adds another pixel's sums (disjoint samples of the same pixel).
    pub fn merge(&mut self, other: &Self) {
        for c in 0..3 {
            self.sum[c].merge(&other.sum[c]);
            self.sum2[c].merge(&other.sum2[c]);
        }
        self.alpha.merge(&other.alpha);
        self.count = self.count.wrapping_add(other.count);
    }

    /// Mean RGBA and the variance of the RGB mean over the samples taken.
    pub fn finish(&self) -> ([f32; 4], [f32; 3]) {
        let n = f64::from(self.count.max(1));
        let mut c = [0.0f32; 4];
        let mut v = [0.0f32; 3];
        for k in 0..3 {
            let sum = self.sum[k].to_f64();
            let mean = sum / n;
            // Unbiased sample variance, divided by n: the variance of the pixel mean.
            let var = if n > 1.0 {
                ((self.sum2[k].to_f64() - sum * mean) / (n - 1.0)).max(0.0) / n
            } else {
                0.0
            };
            c[k] = mean as f32;
            v[k] = var as f32;
        }
        c[3] = (self.alpha.to_f64() / n) as f32;
        (c, v)
    }

    /// The sums' words: R, G, B, alpha sums, then R², G², B² sums, each least significant
    /// word first.
    pub fn words(&self) -> [u64; Self::WORDS] {
        let mut out = [0u64; Self::WORDS];
        let sums = self.sum.iter().chain(std::iter::once(&self.alpha)).flat_map(|s| s.words());
        let squares = self.sum2.iter().flat_map(|s| s.words());
        for (slot, w) in out.iter_mut().zip(sums.chain(squares)) {
            *slot = w;
        }
        out
    }

    /// The pixel with these words (as [`PixelSums::words`]) and count.
    pub fn from_words(words: &[u64; Self::WORDS], count: u32) -> Self {
        let s = |k: usize| {
            let mut l = [0u64; 3];
            l.copy_from_slice(&words[3 * k..3 * k + 3]);
            Sum::from_words(l)
        };
        let q = |k: usize| {
            let mut l = [0u64; 5];
            l.copy_from_slice(&words[12 + 5 * k..12 + 5 * k + 5]);
            SquareSum::from_words(l)
        };
        Self {
            sum: [s(0), s(1), s(2)],
            alpha: s(3),
            sum2: [q(0), q(1), q(2)],
            count,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic stream of awkward values: many magnitudes, both signs, subnormals.
    fn values(n: usize) -> Vec<f32> {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        (0..n)
            .map(|_| {
                state = state
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                let bits = (state >> 32) as u32;
                let exp = (bits % 100) as i32 - 60;
                let sign = if bits & 1 == 0 { 1.0 } else { -1.0 };
                sign * (1.0 + (bits >> 8) as f32 / 16_777_216.0) * 2f32.powi(exp)
            })
            .chain([f32::from_bits(1), 1e-30, 3e17, -3e17])
            .collect()
    }

    /// The general word-by-word add of `parts` at word `limb` (wrapping): what
    /// `add_at`/`sub_at` must equal.
    fn reference_add<const N: usize>(limbs: &mut [u64; N], limb: usize, parts: [u64; 2], negative: bool) {
        let mut carry = false;
        for k in limb..N {
            let x = parts.get(k - limb).copied().unwrap_or(0);
            let (s1, c1, s2, c2);
            if negative {
                (s1, c1) = limbs[k].overflowing_sub(x);
                (s2, c2) = s1.overflowing_sub(u64::from(carry));
            } else {
                (s1, c1) = limbs[k].overflowing_add(x);
                (s2, c2) = s1.overflowing_add(u64::from(carry));
            }
            limbs[k] = s2;
            carry = c1 || c2;
        }
    }

    #[test]
    fn word_adds_equal_the_general_add_on_carry_chains() {
        // Words all ones, all zeros, or random (so that carries and borrows run through
        // every word and off the top), every starting word including the last and beyond.
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for case in 0..20_000 {
            let fill = |k: usize, r: u64| match (case + k) % 3 {
                0 => u64::MAX,
                1 => 0,
                _ => r,
            };
            let mut start = [0u64; 5];
            for (k, w) in start.iter_mut().enumerate() {
                *w = fill(k, next());
            }
            let parts = [next() >> (case % 64), next() >> (case % 61)];
            let limb = case % 6;
            for negative in [false, true] {
                let mut expect = start;
                if limb < 5 {
                    reference_add(&mut expect, limb, parts, negative);
                }
                let mut got = SquareSum::from_words(start);
                if negative {
                    got.sub_at(limb, parts[0], parts[1]);
                } else {
                    got.add_at(limb, parts[0], parts[1]);
                }
                assert_eq!(got.words(), expect, "case {case}, limb {limb}, negative {negative}");
            }
        }
    }

    #[test]
    fn any_split_and_order_gives_the_same_sum() {
        let v = values(1000);
        let mut whole = Sum::default();
        let mut whole2 = SquareSum::default();
        for &x in &v {
            whole.add_f32(x);
            whole2.add_f32_squared(x);
        }
        for split in [1, 7, 333, 999] {
            let (mut a, mut b) = (Sum::default(), Sum::default());
            let (mut a2, mut b2) = (SquareSum::default(), SquareSum::default());
            for &x in &v[..split] {
                a.add_f32(x);
                a2.add_f32_squared(x);
            }
            for &x in v[split..].iter().rev() {
                b.add_f32(x);
                b2.add_f32_squared(x);
            }
            b.merge(&a);
            b2.merge(&a2);
            assert_eq!(b, whole, "split at {split}");
            assert_eq!(b2, whole2, "split at {split}");
        }
    }

    #[test]
    fn exact_for_representable_values() {
        // Integers and binary fractions well inside the range: the sum is exact.
        let mut s = Sum::default();
        for x in [0.5f32, 0.25, -3.0, 1e10, -1e10, 2f32.powi(-90)] {
            s.add_f32(x);
        }
        assert_eq!(s.to_f64(), -2.25 + 2f64.powi(-90));
        let mut q = SquareSum::default();
        for x in [3.0f32, -4.0, 0.1] {
            q.add_f32_squared(x);
        }
        assert_eq!(q.to_f64(), 25.0 + f64::from(0.1f32) * f64::from(0.1f32));
        let mut neg = Sum::default();
        neg.add_f32(-1e18);
        assert_eq!(neg.to_f64(), f64::from(-1e18f32));
        assert_eq!(Sum::default().to_f64(), 0.0);
    }

    #[test]
    fn f64_values_sum_exactly_in_any_split() {
        // Values with more than 24 mantissa bits, exact in the 2^-96 grid: any split, the
        // exact total.
        let v: Vec<f64> = (0..200)
            .map(|k| (f64::from(k) - 99.5) * (1.0 + 2f64.powi(-40)) * 2f64.powi(k % 30 - 10))
            .collect();
        let exact: f64 = v.iter().sum::<f64>();
        let mut whole = Sum::default();
        v.iter().for_each(|&x| whole.add_f64(x));
        for split in [1, 50, 199] {
            let (mut a, mut b) = (Sum::default(), Sum::default());
            v[..split].iter().for_each(|&x| a.add_f64(x));
            v[split..].iter().rev().for_each(|&x| b.add_f64(x));
            b.merge(&a);
            assert_eq!(b, whole, "split at {split}");
        }
        assert!((whole.to_f64() - exact).abs() <= exact.abs() * 1e-12, "{} {exact}", whole.to_f64());
        let mut t = Sum::default();
        t.add_f64(1.0 + 2f64.powi(-52));
        t.add_f64(-2f64.powi(-90));
        assert_eq!(t.to_f64(), 1.0 + 2f64.powi(-52) - 2f64.powi(-90));
    }

    #[test]
    fn to_f64_is_correctly_rounded() {
        // 1 + 2^-60 + 2^-90 rounds to 1; 1 + 2^-53 + 2^-90 rounds up (sticky bit).
        let mut s = Sum::default();
        for x in [1.0f32, 2f32.powi(-53), 2f32.powi(-90)] {
            s.add_f32(x);
        }
        assert_eq!(s.to_f64(), 1.0 + 2f64.powi(-52));
        let mut t = Sum::default();
        t.add_f32(1.0);
        t.add_f32(2f32.powi(-53));
        assert_eq!(t.to_f64(), 1.0, "ties to even");
    }

    #[test]
    fn pixel_words_round_trip_and_refuse_non_finite() {
        let mut p = PixelSums::default();
        assert!(p.add(Vec3::new(0.25, 2.0, -1.0), 1.0));
        assert!(!p.add(Vec3::new(f32::NAN, 0.0, 0.0), 0.5));
        assert!(!p.add(Vec3::splat(MAX_SAMPLE), 0.5));
        assert_eq!(p.count, 3);
        assert_eq!(PixelSums::from_words(&p.words(), p.count), p);
        let (c, _) = p.finish();
        let third = |x: f64| (x / 3.0) as f32;
        assert_eq!(c, [third(0.25), third(2.0), third(-1.0), third(2.0)]);
    }
}
