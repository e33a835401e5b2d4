//! Error metrics of a test image against a reference, per channel and overall.

use crate::stats::{ZTest, rel_mse, z_test};

/// Metrics of one channel (or of all channels together).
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
    /// Pixels with a non-finite value in the test image (excluded from the metrics).
    pub nonfinite_test: usize,
    /// Pixels with a non-finite value in the reference.
    pub nonfinite_ref: usize,
    /// The z-test, when variances were given.
    pub z_test: Option<ZTest>,
    /// Per-pixel-channel z (or the signed relative difference without variances), for
    /// difference images: row-major, 3 per pixel.
    pub z: Vec<f64>,
}

fn metrics(a: &[f64], b: &[f64]) -> ChannelMetrics {
    let n = a.len().max(1) as f64;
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

/// Compares `test` with `reference` (RGB, same size). With `ref_var` (variance of the
/// reference's pixel means) the z-test runs; `test_var` is the test's own variance of the
/// mean (zero when absent, i.e. the test is treated as converged). `alpha` is the
/// family-wise significance level of the Sidak-corrected per-value test.
pub fn compare_images(
    size: (usize, usize),
    test: &[[f32; 3]],
    reference: &[[f32; 3]],
    test_var: Option<&[[f32; 3]]>,
    ref_var: Option<&[[f32; 3]]>,
    alpha: f64,
) -> Comparison {
    let finite = |p: &[f32; 3]| p.iter().all(|v| v.is_finite());
    let nonfinite_test = test.iter().filter(|p| !finite(p)).count();
    let nonfinite_ref = reference.iter().filter(|p| !finite(p)).count();
    let mut per: [(Vec<f64>, Vec<f64>); 3] = Default::default();
    let (mut a, mut b, mut va, mut vb) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut keep = Vec::with_capacity(test.len());
    for i in 0..test.len().min(reference.len()) {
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
            va.push(test_var.map_or(0.0, |v| f64::from(v[i][c]).max(0.0)));
            vb.push(ref_var.map_or(0.0, |v| f64::from(v[i][c]).max(0.0)));
        }
    }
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
        nonfinite_test,
        nonfinite_ref,
        z_test: zt,
        z,
    }
}
