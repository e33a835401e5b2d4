//! `brume.compare`: the statistics of `brume compare --json`, for files or arrays.

use std::path::PathBuf;

use brume_compare::compare_images;
use brume_compare::report::{self, TestVariance, VARIANCE_CHANNELS};
use numpy::{PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use crate::{BrumeError, cli_message, json_to_py};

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

/// `brume compare`'s check of a variance image, as a Python exception.
fn check_variance(name: &str, names: [&str; 3], var: &[[f32; 3]], paired: &[[f32; 3]], width: usize) -> PyResult<()> {
    report::check_variance(name, names, var, paired, width).map_err(BrumeError::new_err)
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
        return Err(BrumeError::new_err(report::size_mismatch(
            &test.name,
            size,
            &reference.name,
            reference.size,
            others[1],
            others[2],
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
        (TestVariance::NoiseFree, None)
    } else if let Some((img, v, names)) = test_var_img {
        check_variance(&img.name, names, &v, &test.rgb, width)?;
        (TestVariance::File, Some(v))
    } else if let Some(v) = test.variance.take() {
        check_variance(&test.name, VARIANCE_CHANNELS, &v, &test.rgb, width)?;
        (TestVariance::Channels, Some(v))
    } else {
        (TestVariance::None, None)
    };
    let test_var = if robust_var {
        test_var.map(|v| brume_compare::robust_variance(&v, size.0, size.1))
    } else {
        test_var
    };
    let cmp = py.detach(|| compare_images(size, &test.rgb, &reference.rgb, test_var.as_deref(), ref_var.as_deref(), alpha));
    json_to_py(py, &report::to_json(&test.name, &reference.name, alpha, &cmp, test_variance))
}
