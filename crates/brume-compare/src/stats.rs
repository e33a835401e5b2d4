//! Statistics for Monte Carlo tests.

/// The complementary error function (Numerical Recipes' Chebyshev fit, |error| < 1.2e-7).
pub fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = t
        * (-z * z - 1.265_512_23
            + t * (1.000_023_68
                + t * (0.374_091_96
                    + t * (0.096_784_18
                        + t * (-0.186_288_06
                            + t * (0.278_868_07 + t * (-1.135_203_98 + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77)))))))))
            .exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

/// Two-sided tail probability of a standard normal: P(|Z| > z).
pub fn two_sided_p(z: f64) -> f64 {
    erfc(z.abs() / std::f64::consts::SQRT_2)
}

/// The |z| whose two-sided tail probability is `p` (bisection on [`two_sided_p`]).
pub fn z_for_two_sided_p(p: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 40.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if two_sided_p(mid) > p { lo = mid } else { hi = mid }
    }
    0.5 * (lo + hi)
}

/// The per-test critical |z| of `n` independent two-sided tests at family-wise level
/// `alpha` (Sidak: 1 - (1 - alpha)^(1/n) per test).
pub fn sidak_z(n: usize, alpha: f64) -> f64 {
    let per_test = -((-alpha).ln_1p() / n as f64).exp_m1();
    z_for_two_sided_p(per_test)
}

/// The outcome of a per-pixel z-test between two images with variances.
#[derive(Clone, Debug)]
pub struct ZTest {
    /// Number of values tested.
    pub n: usize,
    /// Critical |z| (Sidak-corrected).
    pub z_crit: f64,
    /// Values beyond it.
    pub failures: usize,
    /// Values beyond 3 standard errors.
    pub beyond_3: usize,
    /// The largest |z| with its index, value and reference.
    pub worst: (f64, usize, f64, f64),
    /// Mean of z^2 (1 for two unbiased estimates with correct variances).
    pub mean_z2: f64,
    /// z of the difference of the image means (the sum of all differences over the square
    /// root of the summed variances): sees small shifts spread over many pixels that no
    /// single pixel shows.
    pub mean_z: f64,
}

/// Critical |z| of the image-mean test (two-sided p = 6.3e-5).
pub const MEAN_Z_CRIT: f64 = 4.0;

impl ZTest {
    /// Whether there was at least one value to test, the level was valid, no value exceeds
    /// the critical z and the image means agree. A test of no values fails: it has shown
    /// nothing.
    pub fn pass(&self) -> bool {
        self.n > 0 && self.z_crit.is_finite() && self.failures == 0 && self.mean_z.abs() < MEAN_Z_CRIT
    }
}

/// Per-value z-test of `a` (variance `va`) against `b` (variance `vb`). `rel_floor` adds
/// `(rel_floor * |b|)^2` to every variance, so that values that are exact on both sides
/// (an unobstructed environment) compare by relative precision instead of dividing by 0.
///
/// A non-finite value or variance, or a negative total variance, gives a non-finite z and
/// counts as a failure. `alpha` must be in (0, 1); otherwise `z_crit` is NaN and the test
/// does not pass. With no values (`n` = 0) the test does not pass either.
pub fn z_test(a: &[f64], va: &[f64], b: &[f64], vb: &[f64], alpha: f64, rel_floor: f64) -> ZTest {
    let n = a.len();
    let z_crit = if alpha > 0.0 && alpha < 1.0 { sidak_z(n, alpha) } else { f64::NAN };
    let mut failures = 0;
    let mut beyond_3 = 0;
    let mut worst = (0.0, 0, 0.0, 0.0);
    let mut sum_z2 = 0.0;
    let (mut sum_d, mut sum_var) = (0.0, 0.0);
    for i in 0..n {
        let var = va[i] + vb[i] + (rel_floor * b[i].abs()).powi(2) + 1e-300;
        let z = (a[i] - b[i]) / var.sqrt();
        sum_d += a[i] - b[i];
        sum_var += var;
        let az = if z.is_finite() { z.abs() } else { f64::INFINITY };
        if az > z_crit || !az.is_finite() {
            failures += 1;
        }
        if az > 3.0 {
            beyond_3 += 1;
        }
        if az > worst.0 || !az.is_finite() {
            worst = (az, i, a[i], b[i]);
        }
        sum_z2 += az.min(1e6).powi(2);
    }
    let mean_z = if sum_var > 0.0 { sum_d / sum_var.sqrt() } else { 0.0 };
    ZTest {
        n,
        z_crit,
        failures,
        beyond_3,
        worst,
        mean_z2: sum_z2 / n.max(1) as f64,
        mean_z,
    }
}

/// relMSE as the references define it: mean over pixels and channels of
/// (a - b)^2 / (b^2 + eps), eps = 1e-2 (this reproduces the `noise_relmse` of
/// `../shared/refs/*.json` from their variance images).
pub fn rel_mse(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2) / (y * y + 1e-2)).sum::<f64>() / a.len().max(1) as f64
}

/// A robust per-pixel variance: each value raised to at least the mean of its 3x3
/// neighbourhood (same channel). A few dozen samples estimate the variance of rare
/// events (a grazing ray, a thin wisp) as zero when no sample saw them; the
/// neighbourhood restores a plausible value. It only ever makes a z-test more lenient.
pub fn robust_variance(var: &[[f32; 3]], width: usize, height: usize) -> Vec<[f32; 3]> {
    let mut out = var.to_vec();
    for y in 0..height {
        for x in 0..width {
            let mut sum = [0.0f64; 3];
            let mut n = 0.0;
            for yy in y.saturating_sub(1)..(y + 2).min(height) {
                for xx in x.saturating_sub(1)..(x + 2).min(width) {
                    for c in 0..3 {
                        sum[c] += f64::from(var[yy * width + xx][c]);
                    }
                    n += 1.0;
                }
            }
            for c in 0..3 {
                out[y * width + x][c] = out[y * width + x][c].max((sum[c] / n) as f32);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_quantiles() {
        assert!((z_for_two_sided_p(0.05) - 1.959_964).abs() < 1e-5);
        assert!((z_for_two_sided_p(0.0027) - 3.0).abs() < 1e-3);
        // 57600 values at family-wise 1%: 5.22.
        let z = sidak_z(57_600, 0.01);
        assert!(z > 5.1 && z < 5.35, "{z}");
    }

    #[test]
    fn a_z_test_of_nothing_fails() {
        let zt = z_test(&[], &[], &[], &[], 0.01, 1e-5);
        assert_eq!(zt.n, 0);
        assert!(!zt.pass(), "{zt:?}");
    }

    #[test]
    fn equal_values_pass_and_a_bad_level_does_not() {
        let (a, v) = ([1.0, 2.0, 3.0], [0.1, 0.1, 0.1]);
        assert!(z_test(&a, &v, &a, &v, 0.01, 1e-5).pass());
        for alpha in [f64::NAN, 0.0, 1.0, 2.0, -0.5] {
            let zt = z_test(&a, &v, &a, &v, alpha, 1e-5);
            assert!(!zt.pass(), "alpha {alpha}: {zt:?}");
        }
    }

    #[test]
    fn non_finite_values_and_variances_are_failures() {
        let b = [1.0, 2.0, 3.0];
        let v = [0.1, 0.1, 0.1];
        let zt = z_test(&[f64::NAN, 2.0, 3.0], &v, &b, &v, 0.01, 1e-5);
        assert_eq!(zt.failures, 1);
        assert!(!zt.pass());
        let zt = z_test(&b, &[0.1, f64::NAN, 0.1], &b, &v, 0.01, 1e-5);
        assert_eq!(zt.failures, 1);
        // A total variance below zero: sqrt is NaN.
        let zt = z_test(&b, &[0.1, 0.1, -1.0], &b, &v, 0.01, 1e-5);
        assert_eq!(zt.failures, 1);
    }
}
