//! `brume.compare`: the statistics of `brume compare --json`, for files or arrays.

use std::path::PathBuf;

use brume_compare::{ChannelMetrics, Comparison, compare_images};
use numpy::{PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use crate::{BrumeError, cli_message, json_to_py};

const VARIANCE_CHANNELS: [&str; 3] = ["variance.R", "variance.G", "variance.B"];

/// A (height, width, C) array-like of C >= N channels as pixels of its first N channels.
pub(crate) fn pixels<const N: usize>(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(usize, usize, Vec<[f32; N]>)> {
    let py = obj.py();
    let array = py
        .import("numpy")?
        .call_method1("ascontiguousarray", (obj, "float32"))
        .map_err(|e| PyTypeError::new_err(format!("{what}: expected an array of numbers: {e}")))?;
    let array = array
        .cast::<PyArrayDyn<f32>>()
        .map_err(|_| PyTypeError::new_err(format!("{what}: expected a float32 array")))?;
    let shape = array.shape().to_vec();
    let (h, w, c) = match shape.as_slice() {
        [h, w, c] if *c >= N => (*h, *w, *c),
        _ => {
            return Err(PyValueError::new_err(format!(
                "{what}: expected an array of shape (height, width, {N}{}), got shape {shape:?}",
                if N == 3 { " or 4" } else { "" }
            )));
        }
    };
    let readonly = array.readonly();
    let data = readonly.as_slice()?;
    let px = data
        .chunks_exact(c)
        .map(|p| std::array::from_fn(|i| p.get(i).copied().unwrap_or(0.0)))
        .collect();
    Ok((h, w, px))
}

/// An image given as an EXR path or an array.
struct Loaded {
    name: String,
    size: (usize, usize),
    rgb: Vec<[f32; 3]>,
    variance: Option<Vec<[f32; 3]>>,
}

/// As `brume compare`'s `load`: RGB, and the variance.R/G/B channels when present. An array
/// has no variance channels.
fn load(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Loaded> {
    if let Ok(path) = obj.extract::<PathBuf>() {
        let image = obj
            .py()
            .detach(|| brume_exr::read_exr(&path).and_then(|img| img.rgb().map(|rgb| (img, rgb))));
        let (img, rgb) = image.map_err(|e| BrumeError::new_err(format!("reading {}: {}", path.display(), cli_message(&e))))?;
        let variance = match VARIANCE_CHANNELS.map(|name| img.channel(name)) {
            [Some(r), Some(g), Some(b)] => Some(r.iter().zip(g).zip(b).map(|((r, g), b)| [*r, *g, *b]).collect()),
            _ => None,
        };
        return Ok(Loaded {
            name: path.display().to_string(),
            size: (img.width, img.height),
            rgb,
            variance,
        });
    }
    let (h, w, rgb) = pixels::<3>(obj, what)?;
    Ok(Loaded {
        name: "<array>".to_owned(),
        size: (w, h),
        rgb,
        variance: None,
    })
}

/// As `brume compare`'s `load_variance`: the variance.R/G/B channels, else the RGB.
fn load_variance(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(Loaded, Vec<[f32; 3]>, [&'static str; 3])> {
    let mut img = load(obj, what)?;
    let (var, names) = match img.variance.take() {
        Some(v) => (v, VARIANCE_CHANNELS),
        None => (std::mem::take(&mut img.rgb), ["R", "G", "B"]),
    };
    Ok((img, var, names))
}

/// As `brume compare`'s `check_variance`.
fn check_variance(name: &str, names: [&str; 3], var: &[[f32; 3]], paired: &[[f32; 3]], width: usize) -> PyResult<()> {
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
        Some((i, c, value)) => Err(BrumeError::new_err(format!(
            "{name}: variance {value} in channel {} at pixel ({}, {}): variances must be finite and >= 0 ({count} such values)",
            names[c],
            i % width.max(1),
            i / width.max(1)
        ))),
    }
}

fn metrics_json(m: &ChannelMetrics) -> serde_json::Value {
    serde_json::json!({"rmse": m.rmse, "rel_mse": m.rel_mse, "mae": m.mae, "mean_ratio": m.mean_ratio, "mean_test": m.mean_test, "mean_ref": m.mean_ref})
}

fn rgb_counts(counts: &[usize; 3]) -> serde_json::Value {
    serde_json::json!({"R": counts[0], "G": counts[1], "B": counts[2]})
}

fn worst_pixels(cmp: &Comparison, n: usize) -> Vec<serde_json::Value> {
    let mut idx: Vec<usize> = (0..cmp.z.len()).filter(|&i| cmp.z.get(i).is_some_and(|z| z.is_finite())).collect();
    idx.sort_by(|&a, &b| cmp.z[b].abs().total_cmp(&cmp.z[a].abs()));
    idx.into_iter()
        .take(n)
        .map(|i| {
            let px = i / 3;
            let channel = ["R", "G", "B"][i % 3];
            serde_json::json!({"x": px % cmp.size.0, "y": px / cmp.size.0, "channel": channel, "z": cmp.z[i]})
        })
        .collect()
}

/// Compares `test` with `ref` (EXR paths, or (height, width, 3 or 4) arrays) and returns the
/// statistics `brume compare --json` prints, as a dict with the same keys and values.
/// `var` is the reference's variance of the mean (a path: its variance.R/G/B channels, else
/// its RGB; or an array): it enables the z-test. `test_var` as `--test-var` (default: the
/// test file's variance.R/G/B channels, if it is a file that has them), `test_noise_free`,
/// `alpha` and `robust_var` as the CLI's flags.
#[pyfunction]
#[pyo3(signature = (test, reference, *, var = None, test_var = None, test_noise_free = false, alpha = 0.01, robust_var = false))]
#[allow(clippy::too_many_arguments)]
pub fn compare<'py>(
    py: Python<'py>,
    test: &Bound<'py, PyAny>,
    reference: &Bound<'py, PyAny>,
    var: Option<&Bound<'py, PyAny>>,
    test_var: Option<&Bound<'py, PyAny>>,
    test_noise_free: bool,
    alpha: f64,
    robust_var: bool,
) -> PyResult<Bound<'py, PyAny>> {
    if !(alpha > 0.0 && alpha < 1.0) {
        return Err(PyValueError::new_err(format!(
            "the significance level must be in (0, 1), got {alpha}"
        )));
    }
    if test_noise_free && test_var.is_some() {
        return Err(PyValueError::new_err("test_var and test_noise_free exclude each other"));
    }
    let mut test = load(test, "test")?;
    let reference = load(reference, "reference")?;
    let ref_var = var.map(|v| load_variance(v, "var")).transpose()?;
    let test_var_img = test_var.map(|v| load_variance(v, "test_var")).transpose()?;
    let size = test.size;
    let others = [
        Some(reference.size),
        ref_var.as_ref().map(|(img, _, _)| img.size),
        test_var_img.as_ref().map(|(img, _, _)| img.size),
    ];
    if others.iter().flatten().any(|s| *s != size) {
        let described = |label: &str, size: Option<(usize, usize)>| size.map_or(String::new(), |(w, h)| format!(", {label} is {w}x{h}"));
        return Err(BrumeError::new_err(format!(
            "image sizes differ: {} is {}x{}, {} is {}x{}{}{}",
            test.name,
            size.0,
            size.1,
            reference.name,
            reference.size.0,
            reference.size.1,
            described("variance", others[1]),
            described("test variance", others[2]),
        )));
    }
    let width = size.0;
    let ref_var = match ref_var {
        Some((img, v, names)) => {
            check_variance(&img.name, names, &v, &reference.rgb, width)?;
            Some(v)
        }
        None => None,
    };
    let (test_variance, test_var) = if test_noise_free {
        ("noise-free", None)
    } else if let Some((img, v, names)) = test_var_img {
        check_variance(&img.name, names, &v, &test.rgb, width)?;
        ("file", Some(v))
    } else if let Some(v) = test.variance.take() {
        check_variance(&test.name, VARIANCE_CHANNELS, &v, &test.rgb, width)?;
        ("channels", Some(v))
    } else {
        ("none", None)
    };
    let test_var = if robust_var {
        test_var.map(|v| brume_compare::robust_variance(&v, size.0, size.1))
    } else {
        test_var
    };
    let cmp = py.detach(|| compare_images(size, &test.rgb, &reference.rgb, test_var.as_deref(), ref_var.as_deref(), alpha));
    // As brume-cli's compare::to_json.
    let names = ["R", "G", "B"];
    let channels: serde_json::Map<String, serde_json::Value> = names
        .iter()
        .zip(&cmp.channels)
        .map(|(n, m)| (n.to_string(), metrics_json(m)))
        .collect();
    let z = cmp.z_test.as_ref().map(|zt| {
        serde_json::json!({
            "alpha": alpha, "n": zt.n, "z_crit": zt.z_crit, "failures": zt.failures, "beyond_3_sigma": zt.beyond_3,
            "mean_z2": zt.mean_z2, "mean_z": zt.mean_z, "pass": zt.pass(), "worst": worst_pixels(&cmp, 5),
        })
    });
    let pass = cmp.z_test.is_some().then(|| cmp.pass());
    let json = serde_json::json!({
        "test": test.name, "reference": reference.name,
        "width": cmp.size.0, "height": cmp.size.1,
        "overall": metrics_json(&cmp.overall), "channels": channels,
        "compared_pixels": cmp.compared_pixels,
        "nonfinite_test": cmp.nonfinite_test, "nonfinite_reference": cmp.nonfinite_ref,
        "nonfinite_test_values": rgb_counts(&cmp.nonfinite_test_values),
        "nonfinite_reference_values": rgb_counts(&cmp.nonfinite_ref_values),
        "bad_variances": cmp.bad_variances,
        "test_variance": test_variance,
        "z_test": z,
        "pass": pass, "failures": if pass.is_some() { cmp.failures() } else { Vec::new() },
    });
    json_to_py(py, &json)
}
