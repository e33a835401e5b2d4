//! What `brume compare --json` prints, and the checks of its inputs, shared by the CLI and
//! the Python module (`brume.compare`): both give the same statistics by construction.

use crate::metrics::{ChannelMetrics, Comparison};

/// The channels of a `brume render --variance` output that hold the variance of the mean.
pub const VARIANCE_CHANNELS: [&str; 3] = ["variance.R", "variance.G", "variance.B"];

/// Where the test image's own variance comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TestVariance {
    /// The test file's variance.R/G/B channels.
    Channels,
    /// A separate variance image (`--test-var FILE`).
    File,
    /// Taken as converged (`--test-noise-free`).
    NoiseFree,
    /// Nothing: taken as zero, which the report says.
    None,
}

impl TestVariance {
    /// The report's `test_variance` value.
    pub fn key(self) -> &'static str {
        match self {
            Self::Channels => "channels",
            Self::File => "file",
            Self::NoiseFree => "noise-free",
            Self::None => "none",
        }
    }
}

/// A variance must be finite and at least 0 wherever its image (`paired`) is finite; where
/// the image is not, the pixel is left out of the comparison (and counted) anyway. `name`
/// names the variance image in the message, `names` its three channels.
pub fn check_variance(name: &str, names: [&str; 3], var: &[[f32; 3]], paired: &[[f32; 3]], width: usize) -> Result<(), String> {
    let bad = |v: f32| !(v.is_finite() && v >= 0.0);
    let mut first = None;
    let mut count = 0usize;
    for (i, (v, p)) in var.iter().zip(paired).enumerate() {
        if p.iter().any(|x| !x.is_finite()) {
            continue;
        }
        for (c, value) in v.iter().enumerate() {
            if bad(*value) {
                count += 1;
                first.get_or_insert((i, c, *value));
            }
        }
    }
    match first {
        None => Ok(()),
        Some((i, c, value)) => Err(format!(
            "{name}: variance {value} in channel {} at pixel ({}, {}): variances must be finite and >= 0 ({count} such values)",
            names[c],
            i % width.max(1),
            i / width.max(1)
        )),
    }
}

/// The message of a size mismatch between the test image and the reference, the
/// reference's variance or the test's variance (whichever are given).
pub fn size_mismatch(
    test: &str,
    test_size: (usize, usize),
    reference: &str,
    ref_size: (usize, usize),
    var_size: Option<(usize, usize)>,
    test_var_size: Option<(usize, usize)>,
) -> String {
    let described = |label: &str, size: Option<(usize, usize)>| size.map_or(String::new(), |(w, h)| format!(", {label} is {w}x{h}"));
    format!(
        "image sizes differ: {test} is {}x{}, {reference} is {}x{}{}{}",
        test_size.0,
        test_size.1,
        ref_size.0,
        ref_size.1,
        described("variance", var_size),
        described("test variance", test_var_size),
    )
}

fn metrics_json(m: &ChannelMetrics) -> serde_json::Value {
    serde_json::json!({"rmse": m.rmse, "rel_mse": m.rel_mse, "mae": m.mae, "mean_ratio": m.mean_ratio, "mean_test": m.mean_test, "mean_ref": m.mean_ref})
}

fn rgb_counts(counts: &[usize; 3]) -> serde_json::Value {
    serde_json::json!({"R": counts[0], "G": counts[1], "B": counts[2]})
}

/// The `n` pixel-channels of largest finite |z|, largest first (ties in index order), as
/// `{"x", "y", "channel", "z"}` objects.
pub fn worst_pixels(cmp: &Comparison, n: usize) -> Vec<serde_json::Value> {
    let mut idx: Vec<usize> = (0..cmp.z.len()).filter(|&i| cmp.z[i].is_finite()).collect();
    idx.sort_by(|&a, &b| cmp.z[b].abs().total_cmp(&cmp.z[a].abs()));
    idx.into_iter()
        .take(n)
        .map(|i| {
            let px = i / 3;
            let channel = ["R", "G", "B"][i % 3];
            serde_json::json!({"x": px % cmp.size.0.max(1), "y": px / cmp.size.0.max(1), "channel": channel, "z": cmp.z[i]})
        })
        .collect()
}

/// The JSON object of `brume compare --json`: the images' names, the metrics overall and
/// per channel, the non-finite counts, where the test variance came from, the z-test at
/// family-wise level `alpha` (with its five worst pixels) and the verdict.
pub fn to_json(test: &str, reference: &str, alpha: f64, cmp: &Comparison, test_variance: TestVariance) -> serde_json::Value {
    let names = ["R", "G", "B"];
    let channels: serde_json::Map<String, serde_json::Value> = names
        .iter()
        .zip(&cmp.channels)
        .map(|(n, m)| (n.to_string(), metrics_json(m)))
        .collect();
    let z = cmp.z_test.as_ref().map(|zt| {
        serde_json::json!({
            "alpha": alpha, "n": zt.n, "z_crit": zt.z_crit, "failures": zt.failures, "beyond_3_sigma": zt.beyond_3,
            "mean_z2": zt.mean_z2, "mean_z": zt.mean_z, "pass": zt.pass(), "worst": worst_pixels(cmp, 5),
        })
    });
    let pass = cmp.z_test.is_some().then(|| cmp.pass());
    serde_json::json!({
        "test": test, "reference": reference,
        "width": cmp.size.0, "height": cmp.size.1,
        "overall": metrics_json(&cmp.overall), "channels": channels,
        "compared_pixels": cmp.compared_pixels,
        "nonfinite_test": cmp.nonfinite_test, "nonfinite_reference": cmp.nonfinite_ref,
        "nonfinite_test_values": rgb_counts(&cmp.nonfinite_test_values),
        "nonfinite_reference_values": rgb_counts(&cmp.nonfinite_ref_values),
        "bad_variances": cmp.bad_variances,
        "test_variance": test_variance.key(),
        "z_test": z,
        "pass": pass, "failures": if pass.is_some() { cmp.failures() } else { Vec::new() },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compare_images;

    #[test]
    fn check_variance_names_the_first_bad_value_and_counts_all() {
        let img = [[1.0f32; 3]; 4];
        let mut var = [[0.1f32; 3]; 4];
        var[1][2] = -1.0;
        var[3][0] = f32::NAN;
        let err = check_variance("v.exr", ["R", "G", "B"], &var, &img, 2).unwrap_err();
        assert_eq!(
            err,
            "v.exr: variance -1 in channel B at pixel (1, 0): variances must be finite and >= 0 (2 such values)"
        );
        // A bad variance where the image itself is non-finite is not an error.
        let mut img2 = img;
        img2[1][0] = f32::INFINITY;
        img2[3][1] = f32::NAN;
        assert!(check_variance("v.exr", ["R", "G", "B"], &var, &img2, 2).is_ok());
    }

    #[test]
    fn json_holds_the_comparison_and_the_worst_pixels_in_order() {
        let reference = [[1.0f32; 3]; 6];
        let mut test = reference;
        test[4] = [2.0, 1.0, 0.8];
        let var = [[0.01f32; 3]; 6];
        let cmp = compare_images((3, 2), &test, &reference, Some(&var), Some(&var), 0.01);
        let json = to_json("t.exr", "r.exr", 0.01, &cmp, TestVariance::Channels);
        assert_eq!(json["width"], 3);
        assert_eq!(json["height"], 2);
        assert_eq!(json["test_variance"], "channels");
        assert_eq!(json["channels"]["R"]["mean_test"], cmp.channels[0].mean_test);
        let worst = json["z_test"]["worst"].as_array().unwrap();
        assert_eq!(worst.len(), 5);
        // Pixel 4 is (1, 1); R is 1 off, B 0.2: z = d / sqrt(0.02).
        assert_eq!(
            (worst[0]["x"].as_u64(), worst[0]["y"].as_u64(), worst[0]["channel"].as_str()),
            (Some(1), Some(1), Some("R"))
        );
        assert_eq!(worst[1]["channel"], "B");
        assert!((worst[0]["z"].as_f64().unwrap() - 1.0 / 0.02f64.sqrt()).abs() < 1e-6);
        assert_eq!(json["pass"], false);
        assert!(!json["failures"].as_array().unwrap().is_empty());
        // Without variances: no z-test, no verdict.
        let cmp = compare_images((3, 2), &test, &reference, None, None, 0.01);
        let json = to_json("t", "r", 0.01, &cmp, TestVariance::None);
        assert!(json["z_test"].is_null() && json["pass"].is_null());
        assert_eq!(json["failures"].as_array().map(Vec::len), Some(0));
    }
}
