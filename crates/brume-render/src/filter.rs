//! Pixel reconstruction filters, importance-sampled: a camera sample's film position is
//! drawn from the (normalised) filter centred on the pixel centre, so every sample keeps
//! weight 1, the pixel value is the filter-weighted expectation of the radiance (including
//! the part of the filter outside the image), and the per-pixel variance of the mean stays
//! the plain sample variance over spp.
//!
//! Every filter here is separable, as in Mitsuba 3 (`ReconstructionFilter` evaluates the
//! weight as `f(dx) * f(dy)`) and Cycles (one inverse-CDF table read per axis): the two
//! offsets are drawn independently from the 1D filter. The 1D filter is sampled through a
//! table: the density is the filter's piecewise-linear interpolant on [`TABLE_INTERVALS`]
//! equal intervals over its support, sampled exactly (bin by binary search on the CDF, then
//! the inverse of the bin's quadratic CDF). The interpolant is within `h^2 / 8 · max |f''|`
//! of the filter (about 5e-7 of its peak, whatever the filter's scale); the table is
//! deterministic, so the image is the same on any thread count.

use std::f64::consts::PI;
use std::sync::Arc;

/// Intervals of the 1D table over the filter's support.
pub const TABLE_INTERVALS: usize = 4096;

/// A pixel filter of the scene format (`film.filter`), in pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FilterKind {
    /// A box one pixel wide: a uniform point in the pixel (v1).
    Box,
    /// Mitsuba 3's `gaussian`: `exp(-x^2 / (2 s^2)) - exp(-(4 s)^2 / (2 s^2))` for
    /// `|x| < 4 s`, 0 beyond, per axis.
    Gaussian {
        /// Standard deviation `s`, in pixels.
        stddev: f64,
    },
    /// Cycles' Blackman-Harris: `0.35875 - 0.48829 cos(v) + 0.14128 cos(2 v) - 0.01168 cos(3 v)`
    /// with `v = 2 pi (x / (2 w) + 1/2)` for `|x| <= w`, per axis. Cycles doubles the
    /// filter width before building its table, so a width `w` spans `2 w` pixels.
    BlackmanHarris {
        /// Cycles' filter width `w`, in pixels.
        width: f64,
    },
}

impl FilterKind {
    /// Half the support of the 1D filter, in pixels (`0.5` for the box).
    pub fn radius(&self) -> f64 {
        match *self {
            FilterKind::Box => 0.5,
            FilterKind::Gaussian { stddev } => 4.0 * stddev,
            FilterKind::BlackmanHarris { width } => width,
        }
    }

    /// The (unnormalised) 1D filter at offset `x` pixels from the pixel centre.
    pub fn eval(&self, x: f64) -> f64 {
        match *self {
            FilterKind::Box => {
                if x.abs() <= 0.5 {
                    1.0
                } else {
                    0.0
                }
            }
            FilterKind::Gaussian { stddev } => {
                let radius = 4.0 * stddev;
                if x.abs() >= radius {
                    return 0.0;
                }
                let alpha = -1.0 / (2.0 * stddev * stddev);
                ((alpha * x * x).exp() - (alpha * radius * radius).exp()).max(0.0)
            }
            FilterKind::BlackmanHarris { width } => {
                if x.abs() > width {
                    return 0.0;
                }
                let v = 2.0 * PI * (x / (2.0 * width) + 0.5);
                (0.35875 - 0.48829 * v.cos() + 0.14128 * (2.0 * v).cos() - 0.01168 * (3.0 * v).cos()).max(0.0)
            }
        }
    }
}

/// Draws film offsets from a [`FilterKind`]: the box directly, the others from a table
/// shared by every clone.
#[derive(Clone, Debug)]
pub struct PixelFilter {
    kind: FilterKind,
    table: Option<Arc<FilterTable>>,
}

impl PixelFilter {
    /// The v1 box filter.
    pub const BOX: Self = PixelFilter {
        kind: FilterKind::Box,
        table: None,
    };

    /// A sampler for `kind`. The scene crate has checked that its parameter is positive
    /// and finite.
    pub fn new(kind: FilterKind) -> Self {
        let table = match kind {
            FilterKind::Box => None,
            other => Some(Arc::new(FilterTable::new(&other))),
        };
        PixelFilter { kind, table }
    }

    /// The filter this samples.
    pub fn kind(&self) -> FilterKind {
        self.kind
    }

    /// The film position (in pixels, (0, 0) the top-left corner of the image) of a sample
    /// of pixel (`px`, `py`) drawn from two uniform numbers in [0, 1). The box gives
    /// `px + u` exactly (the v1 estimator, bit for bit).
    #[inline]
    pub fn film_position(&self, px: u32, py: u32, u: f64, v: f64) -> (f64, f64) {
        match &self.table {
            None => (f64::from(px) + u, f64::from(py) + v),
            Some(table) => (f64::from(px) + 0.5 + table.sample(u), f64::from(py) + 0.5 + table.sample(v)),
        }
    }

    /// A 1D offset from the pixel centre drawn from the filter with uniform `u`.
    pub fn sample_offset(&self, u: f64) -> f64 {
        match &self.table {
            None => u - 0.5,
            Some(table) => table.sample(u),
        }
    }
}

impl Default for PixelFilter {
    fn default() -> Self {
        Self::BOX
    }
}

/// The piecewise-linear interpolant of a 1D filter on [`TABLE_INTERVALS`] intervals of
/// `[-radius, radius]`, with its CDF.
#[derive(Debug)]
struct FilterTable {
    /// Left end of the support.
    lo: f64,
    /// Interval width.
    h: f64,
    /// `1 / h` (exact when `h` is a power of two, as for Mitsuba's default Gaussian,
    /// stddev 0.5: there the product is the quotient bit for bit).
    inv_h: f64,
    /// Filter values at the `TABLE_INTERVALS + 1` nodes.
    values: Vec<f64>,
    /// Unnormalised CDF at the nodes (trapezoid masses; `cdf[0] = 0`).
    cdf: Vec<f64>,
    /// Guide table: `guide[k]` is the interval search's answer for `u = k / guide.len()`,
    /// so the answer for any `u` in bucket `k` lies in `guide[k]..=guide[k + 1]`: one
    /// interval in the filter's body, a few hundred in its flat tails, where the search
    /// bisects (a 12-step binary search over the whole table was 10% of a Gaussian-filtered
    /// render; a linear walk from the guide was ~45 steps on average, from the tails).
    guide: Vec<u32>,
}

impl FilterTable {
    fn new(kind: &FilterKind) -> Self {
        let radius = kind.radius();
        let n = TABLE_INTERVALS;
        let h = 2.0 * radius / n as f64;
        let values: Vec<f64> = (0..=n).map(|i| kind.eval(-radius + h * i as f64)).collect();
        let mut cdf = Vec::with_capacity(n + 1);
        let mut sum = 0.0;
        cdf.push(0.0);
        for pair in values.windows(2) {
            sum += 0.5 * h * (pair[0] + pair[1]);
            cdf.push(sum);
        }
        let mut table = FilterTable {
            lo: -radius,
            h,
            inv_h: 1.0 / h,
            values,
            cdf,
            guide: Vec::new(),
        };
        // (n fits in u32: TABLE_INTERVALS is a constant.) Each search starts from the
        // previous bucket's answer: the targets increase, so the build is one pass.
        let mut p = 0;
        table.guide = (0..n)
            .map(|k| {
                p = table.interval(k as f64 / n as f64 * sum, p);
                p as u32
            })
            .collect();
        table
    }

    /// The number of nodes `j` in `1..=n` with `cdf[j] <= target` (the CDF is monotone),
    /// searched from `guess`: what `cdf[1..].partition_point(|c| *c <= target)` gives.
    #[inline]
    fn interval(&self, target: f64, guess: usize) -> usize {
        let n = self.values.len() - 1;
        let mut p = guess.min(n);
        while p < n && self.cdf[p + 1] <= target {
            p += 1;
        }
        while p > 0 && self.cdf[p] > target {
            p -= 1;
        }
        p
    }

    /// [`FilterTable::interval`] for `target = u · total`: bisection between the guide's
    /// bounds for `u`'s bucket, then the walk (which moves only if rounding at a bucket's
    /// edge put the answer just outside them).
    #[inline]
    fn locate(&self, u: f64, target: f64) -> usize {
        let n = self.values.len() - 1;
        let buckets = self.guide.len();
        let bucket = ((u * buckets as f64) as usize).min(buckets - 1);
        let lo = (self.guide[bucket] as usize).min(n);
        let hi = self.guide.get(bucket + 1).map_or(n, |g| *g as usize).clamp(lo, n);
        let guess = lo + self.cdf[lo + 1..=hi].partition_point(|c| *c <= target);
        self.interval(target, guess)
    }

    /// The offset with CDF `u` (in [0, 1)) under the interpolant.
    fn sample(&self, u: f64) -> f64 {
        let n = self.values.len() - 1;
        let total = self.cdf[n];
        let target = u * total;
        // The first interval whose upper CDF exceeds the target.
        let i = self.locate(u, target).min(n - 1);
        let rest = (target - self.cdf[i]).max(0.0);
        let (f0, f1) = (self.values[i], self.values[i + 1]);
        // Within the interval the CDF is f0 t + (f1 - f0) t^2 / (2 h): solve for t in the
        // cancellation-free form t = 2 rest / (f0 + sqrt(f0^2 + 2 (f1 - f0) rest / h)).
        let disc = (f0 * f0 + 2.0 * (f1 - f0) * rest * self.inv_h).max(0.0);
        let denominator = f0 + disc.sqrt();
        let t = if denominator > 0.0 { 2.0 * rest / denominator } else { 0.0 };
        self.lo + self.h * i as f64 + t.clamp(0.0, self.h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_is_the_v1_film_position() {
        let f = PixelFilter::BOX;
        assert_eq!(f.film_position(3, 7, 0.25, 0.75), (3.25, 7.75));
    }

    #[test]
    fn table_inverts_its_cdf_and_stays_in_the_support() {
        for kind in [FilterKind::Gaussian { stddev: 0.5 }, FilterKind::BlackmanHarris { width: 1.5 }] {
            let f = PixelFilter::new(kind);
            let r = kind.radius();
            let mut previous = -f64::INFINITY;
            for k in 0..10_000 {
                let x = f.sample_offset(k as f64 / 10_000.0);
                assert!(x >= -r && x <= r, "{kind:?}: {x}");
                assert!(x >= previous, "monotone: {previous} then {x}");
                previous = x;
            }
            // The guided search is the binary search's answer, at the buckets' edges too.
            let table = f.table.as_ref().expect("table");
            let total = table.cdf[TABLE_INTERVALS];
            let mut s = crate::Sampler::new(1, 2, 3);
            let edges = (0..=4 * TABLE_INTERVALS).map(|k| k as f64 / (4 * TABLE_INTERVALS) as f64);
            for u in edges.chain((0..20_000).map(|_| s.next_f64())).filter(|u| *u < 1.0) {
                let target = u * total;
                assert_eq!(
                    table.locate(u, target),
                    table.cdf[1..].partition_point(|c| *c <= target),
                    "{kind:?}: u = {u}"
                );
            }
            // The one-pass guide is the guide of independent searches.
            for (k, g) in table.guide.iter().enumerate() {
                let target = k as f64 / TABLE_INTERVALS as f64 * total;
                assert_eq!(
                    *g as usize,
                    table.cdf[1..].partition_point(|c| *c <= target),
                    "{kind:?}: bucket {k}"
                );
            }
            // Mitsuba's default Gaussian (stddev 0.5) has a power-of-two interval, so the
            // multiplication by 1/h is the division by h bit for bit (its images are those
            // of the division); other filters agree to rounding.
            let exact = kind == FilterKind::Gaussian { stddev: 0.5 };
            for u in (0..5_000).map(|k| (k as f64 + 0.37) / 5_000.0) {
                let target = u * total;
                let i = table.locate(u, target).min(TABLE_INTERVALS - 1);
                let rest = (target - table.cdf[i]).max(0.0);
                let (f0, f1) = (table.values[i], table.values[i + 1]);
                let disc = (f0 * f0 + 2.0 * (f1 - f0) * rest / table.h).max(0.0);
                let d = f0 + disc.sqrt();
                let t = if d > 0.0 { 2.0 * rest / d } else { 0.0 };
                let divided = table.lo + table.h * i as f64 + t.clamp(0.0, table.h);
                let got = table.sample(u);
                if exact {
                    assert_eq!(got.to_bits(), divided.to_bits(), "u = {u}");
                } else {
                    assert!((got - divided).abs() <= 1e-12 * r, "{kind:?}: u = {u}: {got} vs {divided}");
                }
            }
            // Symmetric filter: the median is the centre.
            assert!(f.sample_offset(0.5).abs() < 1e-9, "{}", f.sample_offset(0.5));
        }
    }
}
