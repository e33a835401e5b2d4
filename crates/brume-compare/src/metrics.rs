//! Error metrics of a test image against a reference, per channel and overall.
//!
//! Non-finite values are never skipped silently. A pixel whose test or reference value is
//! NaN or infinite in any channel is left out of every metric and of the z-test, and
//! counted ([`Comparison::nonfinite_test`], per channel in
//! [`Comparison::nonfinite_test_values`], and the same for the reference); the metrics are
//! over the [`Comparison::compared_pixels`] that remain (NaN when none remain), and
//! [`Comparison::failures`] lists any non-finite value as a reason the images do not match.

use crate::stats::{ZTest, rel_mse, z_test};

/// Metrics of one channel (or of all channels together), over the compared pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct ChannelMetrics {
    /// Root mean squared error.
    pub rmse: f64,
    /// Mean of (a - b)^2 / (b^2 + 1e-2).
    pub rel_mse: f64,
    /// Mean absolute error.
    pub mae: f64,
    /// mean(test) / mean(reference).
    pub mean_ratio: f64,
    /// mean(test).
    pub mean_test: f64,
    /// mean(reference).
    pub mean_ref: f64,
}

/// The comparison of two RGB images.
#[derive(Clone, Debug)]
pub struct Comparison {
    /// Width and height.
    pub size: (usize, usize),
    /// R, G, B.
    pub channels: [ChannelMetrics; 3],
    /// All channels together.
    pub overall: ChannelMetrics,
    /// Pixels finite in all channels of both images: those the metrics and the z-test use.
    pub compared_pixels: usize,
    /// Pixels with a non-finite value in the test image (excluded from the metrics).
    pub nonfinite_test: usize,
    /// Pixels with a non-finite value in the reference (excluded from the metrics).
    pub nonfinite_ref: usize,
    /// Non-finite values of the test image per channel (R, G, B).
    pub nonfinite_test_values: [usize; 3],
    /// Non-finite values of the reference per channel (R, G, B).
    pub nonfinite_ref_values: [usize; 3],
    /// Variance values (test or reference) at compared pixels that are NaN, infinite or
    /// negative: each makes its z non-finite, a z-test failure.
    pub bad_variances: usize,
    /// The z-test, when variances were given.
    pub z_test: Option<ZTest>,
    /// Per-pixel-channel z (or the signed relative difference without variances), for
    /// difference images: row-major, 3 per pixel; NaN at excluded pixels.
    pub z: Vec<f64>,
}

impl Comparison {
    /// Why the test image cannot be said to match the reference: non-finite values on
    /// either side, bad variances, no z-test (no reference variance), a z-test of no
    /// values, values beyond the critical z, an image-mean z beyond its limit. Empty when
    /// the images match.
    pub fn failures(&self) -> Vec<String> {
        let mut reasons = Vec::new();
        let per_channel = |counts: &[usize; 3]| format!("R {}, G {}, B {}", counts[0], counts[1], counts[2]);
        if self.nonfinite_test > 0 {
            reasons.push(format!(
                "{} test pixels have non-finite values ({})",
                self.nonfinite_test,
                per_channel(&self.nonfinite_test_values)
            ));
        }
        if self.nonfinite_ref > 0 {
            reasons.push(format!(
                "{} reference pixels have non-finite values ({})",
                self.nonfinite_ref,
                per_channel(&self.nonfinite_ref_values)
            ));
        }
        if self.bad_variances > 0 {
            reasons.push(format!("{} variance values are NaN, infinite or negative", self.bad_variances));
        }
        match &self.z_test {
            None => reasons.push("no z-test (no reference variance)".to_owned()),
            Some(zt) if zt.n == 0 => reasons.push("the z-test had no finite value to test".to_owned()),
            Some(zt) if !zt.z_crit.is_finite() => reasons.push("the significance level is not in (0, 1)".to_owned()),
            Some(zt) => {
                if zt.failures > 0 {
                    reasons.push(format!("{} of {} values beyond |z| {:.2}", zt.failures, zt.n, zt.z_crit));
                }
                if zt.mean_z.is_nan() || zt.mean_z.abs() >= crate::stats::MEAN_Z_CRIT {
                    reasons.push(format!("image-mean z {:.2} beyond {}", zt.mean_z, crate::stats::MEAN_Z_CRIT));
                }
            }
        }
        reasons
    }

    /// Whether the images match: a z-test ran on at least one value and passed, and
    /// neither image nor variance had a bad value ([`Comparison::failures`] is empty).
    pub fn pass(&self) -> bool {
        self.failures().is_empty()
    }
}

fn metrics(a: &[f64], b: &[f64]) -> ChannelMetrics {
    if a.is_empty() {
        return ChannelMetrics {
            rmse: f64::NAN,
            rel_mse: f64::NAN,
            mae: f64::NAN,
            mean_ratio: f64::NAN,
            mean_test: f64::NAN,
            mean_ref: f64::NAN,
        };
    }
    let n = a.len() as f64;
    let mse = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / n;
    let mae = a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f64>() / n;
    let mean_test = a.iter().sum::<f64>() / n;
    let mean_ref = b.iter().sum::<f64>() / n;
    ChannelMetrics {
        rmse: mse.sqrt(),
        rel_mse: rel_mse(a, b),
        mae,
        mean_ratio: mean_test / mean_ref,
        mean_test,
        mean_ref,
    }
}

/// A variance as the z-test takes it: NaN (a failure) unless finite and at least 0.
fn checked_variance(value: f32) -> f64 {
    if value.is_finite() && value >= 0.0 {
        f64::from(value)
    } else {
        f64::NAN
    }
}

/// Compares `test` with `reference` (RGB, same size). With `ref_var` (variance of the
/// reference's pixel means) the z-test runs; `test_var` is the test's own variance of the
/// mean (zero when absent, i.e. the test is treated as converged). `alpha` is the
/// family-wise significance level of the Sidak-corrected per-value test, in (0, 1).
///
/// Pixels non-finite in either image are excluded and counted (see the module notes).
/// Variances must be finite and at least 0: a bad one at a compared pixel is counted in
/// [`Comparison::bad_variances`] and fails its value's z-test. Variances shorter than the
/// images count as missing at the pixels they lack (bad).
pub fn compare_images(
    size: (usize, usize),
    test: &[[f32; 3]],
    reference: &[[f32; 3]],
    test_var: Option<&[[f32; 3]]>,
    ref_var: Option<&[[f32; 3]]>,
    alpha: f64,
) -> Comparison {
    let finite = |p: &[f32; 3]| p.iter().all(|v| v.is_finite());
    let count_values = |image: &[[f32; 3]]| {
        let mut counts = [0usize; 3];
        for pixel in image {
            for c in 0..3 {
                counts[c] += usize::from(!pixel[c].is_finite());
            }
        }
        counts
    };
    let nonfinite_test = test.iter().filter(|p| !finite(p)).count();
    let nonfinite_ref = reference.iter().filter(|p| !finite(p)).count();
    let variance = |var: Option<&[[f32; 3]]>, i: usize, c: usize| match var {
        None => 0.0,
        Some(v) => v.get(i).map_or(f64::NAN, |p| checked_variance(p[c])),
    };
    let n = test.len().min(reference.len());
    let mut per: [(Vec<f64>, Vec<f64>); 3] = std::array::from_fn(|_| (Vec::with_capacity(n), Vec::with_capacity(n)));
    let values = || Vec::with_capacity(3 * n);
    let (mut a, mut b, mut va, mut vb) = (values(), values(), values(), values());
    let mut bad_variances = 0;
    let mut keep = Vec::with_capacity(test.len());
    for i in 0..n {
        let ok = finite(&test[i]) && finite(&reference[i]);
        keep.push(ok);
        if !ok {
            continue;
        }
        for c in 0..3 {
            let (x, y) = (f64::from(test[i][c]), f64::from(reference[i][c]));
            per[c].0.push(x);
            per[c].1.push(y);
            a.push(x);
            b.push(y);
            let (v_test, v_ref) = (variance(test_var, i, c), variance(ref_var, i, c));
            bad_variances += usize::from(v_test.is_nan()) + usize::from(ref_var.is_some() && v_ref.is_nan());
            va.push(v_test);
            vb.push(v_ref);
        }
    }
    let compared_pixels = a.len() / 3;
    let channels = [0, 1, 2].map(|c| metrics(&per[c].0, &per[c].1));
    let overall = metrics(&a, &b);
    let zt = ref_var.map(|_| z_test(&a, &va, &b, &vb, alpha, 1e-5));
    let mut z = Vec::with_capacity(test.len() * 3);
    let mut k = 0;
    for ok in keep {
        for _ in 0..3 {
            if ok {
                let d = a[k] - b[k];
                let s = if ref_var.is_some() {
                    (va[k] + vb[k] + (1e-5 * b[k]).powi(2) + 1e-300).sqrt()
                } else {
                    b[k].abs() + 1e-2
                };
                z.push(d / s);
                k += 1;
            } else {
                z.push(f64::NAN);
            }
        }
    }
    Comparison {
        size,
        channels,
        overall,
        compared_pixels,
        nonfinite_test,
        nonfinite_ref,
        nonfinite_test_values: count_values(test),
        nonfinite_ref_values: count_values(reference),
        bad_variances,
        z_test: zt,
        z,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NAN: f32 = f32::NAN;

    /// A 4 x 2 gradient, its variance 0.01 everywhere.
    fn image() -> (Vec<[f32; 3]>, Vec<[f32; 3]>) {
        let rgb = (0..8).map(|i| [0.1 * i as f32 + 0.1, 0.5, 1.0]).collect();
        (rgb, vec![[0.01; 3]; 8])
    }

    #[test]
    fn equal_images_pass() {
        let (rgb, var) = image();
        let cmp = compare_images((4, 2), &rgb, &rgb, Some(&var), Some(&var), 0.01);
        assert!(cmp.pass(), "{:?}", cmp.failures());
        assert_eq!(cmp.compared_pixels, 8);
        assert_eq!(cmp.overall.rmse, 0.0);
        assert_eq!(cmp.z_test.as_ref().map(|zt| zt.n), Some(24));
    }

    #[test]
    fn an_all_nan_test_image_fails_and_says_why() {
        let (rgb, var) = image();
        let nan = vec![[NAN; 3]; 8];
        for (test, reference) in [(&nan, &rgb), (&rgb, &nan)] {
            let cmp = compare_images((4, 2), test, reference, None, Some(&var), 0.01);
            assert!(!cmp.pass());
            assert_eq!(cmp.compared_pixels, 0);
            assert_eq!(cmp.z_test.as_ref().map(|zt| zt.n), Some(0));
            assert!(!cmp.z_test.as_ref().is_some_and(ZTest::pass));
            // No metric pretends a perfect match over no pixels.
            assert!(cmp.overall.rmse.is_nan() && cmp.channels[0].rel_mse.is_nan());
            let reasons = cmp.failures().join("; ");
            assert!(reasons.contains("8 ") && reasons.contains("R 8, G 8, B 8"), "{reasons}");
            assert!(reasons.contains("no finite value"), "{reasons}");
        }
    }

    #[test]
    fn partly_nan_pixels_are_counted_per_channel_and_fail() {
        let (rgb, var) = image();
        let mut test = rgb.clone();
        test[1][0] = NAN;
        test[5] = [f32::INFINITY, NAN, 0.5];
        let cmp = compare_images((4, 2), &test, &rgb, None, Some(&var), 0.01);
        assert_eq!((cmp.nonfinite_test, cmp.nonfinite_ref), (2, 0));
        assert_eq!(cmp.nonfinite_test_values, [2, 1, 0]);
        assert_eq!(cmp.compared_pixels, 6);
        // The finite pixels agree, so the z-test of the compared values alone passes...
        assert!(cmp.z_test.as_ref().is_some_and(ZTest::pass));
        assert_eq!(cmp.overall.rmse, 0.0);
        // ...but the comparison does not.
        assert!(!cmp.pass());
        assert!(cmp.failures()[0].contains("2 test pixels"), "{:?}", cmp.failures());
        assert!(cmp.z[3].is_nan() && cmp.z[15].is_nan() && cmp.z[0] == 0.0);
    }

    #[test]
    fn nan_and_negative_variances_are_failures() {
        let (rgb, var) = image();
        for bad in [NAN, -0.01, f32::INFINITY] {
            let mut bad_var = var.clone();
            bad_var[2][1] = bad;
            for (tv, rv) in [(Some(bad_var.as_slice()), var.as_slice()), (None, bad_var.as_slice())] {
                let cmp = compare_images((4, 2), &rgb, &rgb, tv, Some(rv), 0.01);
                assert_eq!(cmp.bad_variances, 1, "{bad}");
                assert_eq!(cmp.z_test.as_ref().map(|zt| zt.failures), Some(1), "{bad}");
                assert!(!cmp.pass());
            }
        }
    }

    #[test]
    fn without_a_reference_variance_nothing_passes() {
        let (rgb, _) = image();
        let cmp = compare_images((4, 2), &rgb, &rgb, None, None, 0.01);
        assert!(cmp.z_test.is_none() && !cmp.pass());
        assert_eq!(cmp.overall.rmse, 0.0);
    }
}
