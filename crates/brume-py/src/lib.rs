//! `brume`, the Python module of the Brume volume renderer (pyo3 + maturin).
//!
//! Everything goes through the crates the CLI uses, so a scene loads with the same
//! validation and messages, renders to the same image bit for bit, and compares with the
//! same statistics. Errors are raised as `brume.BrumeError` carrying the CLI's message (the
//! text after `brume: error: `); nothing a user passes can crash the interpreter.
//!
//! The crate writes no `unsafe` itself (pyo3's macros generate some, so the workspace's
//! `forbid(unsafe_code)` can't apply here).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Condvar, Mutex};
use std::time::Duration;

use brume_render::{Integrator, RayMarch, RenderOutput, RenderSettings, VolPath};
use brume_scene::build::BuiltScene;
use brume_scene::{IntegratorDesc, IntegratorKind, SceneDesc};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::exceptions::{PyException, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

mod compare;
mod grid;

pyo3::create_exception!(
    brume,
    BrumeError,
    PyException,
    "Bad input or a failed operation; the message is the one `brume` (the CLI) prints after `brume: error: `."
);

/// The message the CLI prints for `error` (after `brume: error: `): the error and its
/// sources, leaving out a cause its context already quotes (as `brume`'s `main`).
pub(crate) fn cli_message(error: &(dyn std::error::Error + 'static)) -> String {
    let mut msg = error.to_string();
    let mut cause = error.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !msg.contains(&text) {
            msg.push_str(": ");
            msg.push_str(&text);
        }
        cause = c.source();
    }
    msg
}

/// A `BrumeError` with the CLI's message for `error`.
pub(crate) fn brume_err(error: &(dyn std::error::Error + 'static)) -> PyErr {
    BrumeError::new_err(cli_message(error))
}

/// Converts a Python object (dicts, lists, tuples, str, int, float, bool; numpy arrays and
/// scalars through `tolist()`) to the TOML value tree the scene loader reads. `None` in a
/// dict means the key is absent (as JSON's `null`). Only what TOML cannot hold is refused
/// here; everything else is the scene loader's to validate.
fn to_toml(obj: &Bound<'_, PyAny>, key: &str, scene: &Path) -> PyResult<toml::Value> {
    let refuse = |what: String| {
        let shown = if key.is_empty() {
            "top level".to_owned()
        } else {
            format!("`{key}`")
        };
        BrumeError::new_err(format!("{}: {shown}: {what}", scene.display()))
    };
    let type_name = || obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".to_owned());
    if let Ok(dict) = obj.cast::<PyDict>() {
        let mut table = toml::map::Map::new();
        for (k, v) in dict.iter() {
            let Ok(name) = k.cast::<PyString>() else {
                return Err(refuse(format!(
                    "a key must be a string, got a {}",
                    k.get_type().name().map(|n| n.to_string()).unwrap_or_default()
                )));
            };
            let name: String = name.extract()?;
            if v.is_none() {
                continue;
            }
            let sub = if key.is_empty() { name.clone() } else { format!("{key}.{name}") };
            table.insert(name, to_toml(&v, &sub, scene)?);
        }
        return Ok(toml::Value::Table(table));
    }
    if obj.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(obj.extract::<bool>()?));
    }
    if obj.is_instance_of::<PyInt>() {
        return match obj.extract::<i64>() {
            Ok(v) => Ok(toml::Value::Integer(v)),
            Err(_) => Err(refuse(format!("the integer {obj} does not fit in 64 bits"))),
        };
    }
    if obj.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(obj.extract::<f64>()?));
    }
    if let Ok(s) = obj.cast::<PyString>() {
        return Ok(toml::Value::String(s.extract::<String>()?));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let mut items = Vec::new();
        for (i, item) in obj.try_iter()?.enumerate() {
            let item = item?;
            let sub = format!("{key}[{i}]");
            if item.is_none() {
                return Err(refuse(format!("item {i} is None: a list holds values only")));
            }
            items.push(to_toml(&item, &sub, scene)?);
        }
        return Ok(toml::Value::Array(items));
    }
    // numpy arrays and scalars (and anything else that lists itself the same way).
    if let Ok(tolist) = obj.getattr("tolist") {
        if let Ok(listed) = tolist.call0() {
            if !listed.is(obj) {
                return to_toml(&listed, key, scene);
            }
        }
    }
    Err(refuse(format!(
        "a {} cannot be written in a scene (expected a dict, list, str, int, float or bool)",
        type_name()
    )))
}

/// A loaded scene: validated and built (its grids decoded), ready to render any number of
/// times.
#[pyclass(frozen, module = "brume")]
struct Scene {
    desc: SceneDesc,
    built: BuiltScene,
}

/// Loads a scene file (`.toml` or `.json`), or a dict with the same schema. `path` is the
/// file a dict stands for: it is named in errors and its folder is the base of the scene's
/// relative paths (default: `<dict>` in the current folder).
#[pyfunction]
#[pyo3(signature = (source, *, path = None))]
fn load(py: Python<'_>, source: &Bound<'_, PyAny>, path: Option<PathBuf>) -> PyResult<Scene> {
    let desc = if source.is_instance_of::<PyDict>() {
        let stands_for = match path {
            Some(p) => p,
            None => std::env::current_dir().unwrap_or_default().join("<dict>"),
        };
        let value = to_toml(source, "", &stands_for)?;
        brume_scene::parse_scene_value(value, &stands_for).map_err(|e| brume_err(&e))?
    } else {
        if path.is_some() {
            return Err(PyTypeError::new_err("path= is for a dict scene; a file is its own path"));
        }
        let file: PathBuf = source
            .extract()
            .map_err(|_| PyTypeError::new_err("load() takes a scene file's path (str or os.PathLike) or a dict"))?;
        py.detach(|| brume_scene::load_scene(&file)).map_err(|e| brume_err(&e))?
    };
    // Decoding the grids takes a while: other Python threads run meanwhile.
    let built = py.detach(|| brume_scene::build::build_scene(&desc)).map_err(|e| brume_err(&e))?;
    if !built.warnings.is_empty() {
        let category = py.get_type::<pyo3::exceptions::PyUserWarning>();
        for w in &built.warnings {
            let text = std::ffi::CString::new(w.replace('\0', " ")).unwrap_or_default();
            PyErr::warn(py, &category, &text, 1)?;
        }
    }
    Ok(Scene { desc, built })
}

/// Threads per core above which `threads` is capped, as `brume render --threads`.
const MAX_THREADS_PER_CORE: usize = 4;

/// How often the waiting interpreter looks for signals and calls `progress`.
const POLL: Duration = Duration::from_millis(50);

#[pymethods]
impl Scene {
    /// Film width in pixels.
    #[getter]
    fn width(&self) -> u32 {
        self.built.settings.width
    }

    /// Film height in pixels.
    #[getter]
    fn height(&self) -> u32 {
        self.built.settings.height
    }

    /// The scene's samples per pixel (film.spp).
    #[getter]
    fn spp(&self) -> u32 {
        self.built.settings.spp
    }

    /// The scene's seed (film.seed).
    #[getter]
    fn seed(&self) -> u64 {
        self.built.settings.seed
    }

    /// The scene file (or the path a dict stands for).
    #[getter]
    fn source(&self) -> PathBuf {
        self.desc.source.clone()
    }

    /// The scene's film.output, resolved against its folder, or None.
    #[getter]
    fn output(&self) -> Option<PathBuf> {
        self.built.output.clone()
    }

    /// Every file the scene read (scene, VDB, glTF and their buffers and images).
    #[getter]
    fn inputs(&self) -> Vec<PathBuf> {
        self.built.inputs.clone()
    }

    /// Renders the scene: a float32 array of shape (height, width, 4), linear RGB and alpha,
    /// row 0 at the top. `spp`, `seed` and `max_depth` override the scene's (as the CLI's
    /// flags); `threads` is the number of worker threads (default: all cores; the image does
    /// not depend on it). `progress(done, total)` is called every 50 ms with the camera
    /// samples done; an exception it raises stops the render and is re-raised. Ctrl-C
    /// stops the render and raises KeyboardInterrupt. The GIL is released while rendering.
    #[pyo3(signature = (*, spp = None, seed = None, threads = None, max_depth = None, progress = None))]
    fn render<'py>(
        &self,
        py: Python<'py>,
        spp: Option<u32>,
        seed: Option<u64>,
        threads: Option<usize>,
        max_depth: Option<i64>,
        progress: Option<Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let out = self.render_output(py, spp, seed, threads, max_depth, progress)?;
        rgba_array(py, &out)
    }

    /// As `render`, returning a dict: `rgba` (height, width, 4), `variance` (height, width,
    /// 3: the per-pixel variance of the RGB mean, as `brume render --variance` writes) and
    /// `stats` (the render's counters).
    #[pyo3(signature = (*, spp = None, seed = None, threads = None, max_depth = None, progress = None))]
    fn render_layers<'py>(
        &self,
        py: Python<'py>,
        spp: Option<u32>,
        seed: Option<u64>,
        threads: Option<usize>,
        max_depth: Option<i64>,
        progress: Option<Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let out = self.render_output(py, spp, seed, threads, max_depth, progress)?;
        let dict = PyDict::new(py);
        dict.set_item("rgba", rgba_array(py, &out)?)?;
        let var: Vec<f32> = out.variance.iter().flatten().copied().collect();
        dict.set_item(
            "variance",
            PyArray1::from_vec(py, var).reshape([out.height as usize, out.width as usize, 3])?,
        )?;
        let s = &out.stats;
        let stats = PyDict::new(py);
        for (name, value) in [
            ("camera_samples", s.camera_samples),
            ("real_collisions", s.real_collisions),
            ("null_collisions", s.null_collisions),
            ("minorant_accepts", s.minorant_accepts),
            ("shadow_rays", s.shadow_rays),
            ("shadow_collisions", s.shadow_collisions),
            ("nonfinite_samples", s.nonfinite_samples),
            ("nonfinite_voxels", s.nonfinite_voxels),
            ("majorant_segments", s.majorant_segments),
        ] {
            stats.set_item(name, value)?;
        }
        dict.set_item("stats", stats)?;
        Ok(dict)
    }

    fn __repr__(&self) -> String {
        let s = &self.built.settings;
        format!(
            "<brume.Scene {} ({}x{}, {} spp, {} volumes)>",
            self.desc.source.display(),
            s.width,
            s.height,
            s.spp,
            self.desc.volumes.len()
        )
    }
}

impl Scene {
    /// The settings and integrator `brume render` would use with these flags.
    fn plan(&self, spp: Option<u32>, seed: Option<u64>, max_depth: Option<i64>) -> PyResult<(RenderSettings, Box<dyn Integrator>)> {
        if spp == Some(0) {
            return Err(PyValueError::new_err("spp must be at least 1"));
        }
        let max_depth = match max_depth {
            None => self.built.integrator.max_depth,
            Some(depth) => IntegratorDesc::max_depth_from(depth).ok_or_else(|| {
                PyValueError::new_err(format!(
                    "max_depth must be a path depth of at least 1 (1 = emission only, 2 = single scattering), or -1 for unlimited, got {depth}"
                ))
            })?,
        };
        let mut settings = self.built.settings;
        if let Some(spp) = spp {
            settings.spp = spp;
        }
        if let Some(seed) = seed {
            settings.seed = seed;
        }
        // As brume-cli's render_cmd: the same integrator for the same scene and flags.
        let integrator: Box<dyn Integrator> = match self.built.integrator.kind {
            IntegratorKind::VolPath => Box::new(VolPath::new(max_depth)),
            IntegratorKind::RayMarch => Box::new(RayMarch {
                step: self.built.integrator.step,
                max_depth: max_depth.min(2),
            }),
        };
        Ok((settings, integrator))
    }

    fn render_output(
        &self,
        py: Python<'_>,
        spp: Option<u32>,
        seed: Option<u64>,
        threads: Option<usize>,
        max_depth: Option<i64>,
        progress: Option<Bound<'_, PyAny>>,
    ) -> PyResult<RenderOutput> {
        let (settings, integrator) = self.plan(spp, seed, max_depth)?;
        let mut pool = rayon::ThreadPoolBuilder::new();
        match threads {
            None => {}
            Some(0) => return Err(PyValueError::new_err("threads must be at least 1")),
            Some(n) => {
                let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
                let cap = cores.saturating_mul(MAX_THREADS_PER_CORE);
                if n > cap {
                    let category = py.get_type::<pyo3::exceptions::PyUserWarning>();
                    let text = std::ffi::CString::new(format!(
                        "threads={n} is more than {MAX_THREADS_PER_CORE} threads for each of the {cores} cores: using {cap}"
                    ))
                    .unwrap_or_default();
                    PyErr::warn(py, &category, &text, 1)?;
                }
                pool = pool.num_threads(n.min(cap));
            }
        }
        let pool = pool
            .build()
            .map_err(|e| BrumeError::new_err(format!("starting the worker threads: {e}")))?;
        let total = u64::from(settings.width) * u64::from(settings.height) * u64::from(settings.spp);
        let done = AtomicU64::new(0);
        let stop = AtomicBool::new(false);
        let finished = (Mutex::new(false), Condvar::new());
        let scene = &self.built.scene;
        let integrator = integrator.as_ref();
        std::thread::scope(|s| {
            let worker = s.spawn(|| {
                let out = pool.install(|| {
                    brume_render::render_until(
                        scene,
                        integrator,
                        &settings,
                        &|n| {
                            done.fetch_add(n, Ordering::Relaxed);
                        },
                        &|| stop.load(Ordering::Relaxed),
                    )
                });
                if let Ok(mut f) = finished.0.lock() {
                    *f = true;
                }
                finished.1.notify_all();
                out
            });
            // The interpreter waits without the GIL, waking every POLL to run signal
            // handlers (Ctrl-C) and the progress callback; after a stop it waits for the
            // tiles in flight.
            let mut raised: Option<PyErr> = None;
            loop {
                let over = py.detach(|| {
                    let Ok(guard) = finished.0.lock() else { return true };
                    if *guard {
                        return true;
                    }
                    match finished.1.wait_timeout(guard, POLL) {
                        Ok((guard, _)) => *guard,
                        Err(_) => true,
                    }
                });
                // A worker that panicked never sets the flag.
                if over || worker.is_finished() {
                    break;
                }
                if raised.is_none() {
                    let checked = py.check_signals().and_then(|()| match &progress {
                        Some(callback) => callback.call1((done.load(Ordering::Relaxed), total)).map(|_| ()),
                        None => Ok(()),
                    });
                    if let Err(e) = checked {
                        stop.store(true, Ordering::Relaxed);
                        raised = Some(e);
                    }
                }
            }
            let out = py.detach(|| worker.join());
            match (raised, out) {
                (Some(e), _) => Err(e),
                (None, Ok(out)) => Ok(out),
                (None, Err(_)) => Err(BrumeError::new_err(
                    "the render failed: an internal error (a panic) in a worker thread",
                )),
            }
        })
    }
}

/// The image as a (height, width, 4) float32 array.
fn rgba_array<'py>(py: Python<'py>, out: &RenderOutput) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f32> = out.rgba.iter().flatten().copied().collect();
    Ok(PyArray1::from_vec(py, flat)
        .reshape([out.height as usize, out.width as usize, 4])?
        .into_any())
}

/// Loads `source` (a path or a dict, see `load`) and renders it: `brume.render(x, ...)` is
/// `brume.load(x).render(...)`.
#[pyfunction]
#[pyo3(signature = (source, *, spp = None, seed = None, threads = None, max_depth = None, progress = None))]
fn render<'py>(
    py: Python<'py>,
    source: &Bound<'py, PyAny>,
    spp: Option<u32>,
    seed: Option<u64>,
    threads: Option<usize>,
    max_depth: Option<i64>,
    progress: Option<Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let scene = match source.cast::<Scene>() {
        Ok(scene) => return scene.get().render(py, spp, seed, threads, max_depth, progress),
        Err(_) => load(py, source, None)?,
    };
    scene.render(py, spp, seed, threads, max_depth, progress)
}

/// A serde_json value as Python objects (dict, list, str, int, float, bool, None).
pub(crate) fn json_to_py<'py>(py: Python<'py>, value: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    use pyo3::IntoPyObjectExt;
    Ok(match value {
        serde_json::Value::Null => py.None().into_bound(py),
        serde_json::Value::Bool(b) => b.into_bound_py_any(py)?,
        serde_json::Value::Number(n) => match (n.as_i64(), n.as_u64()) {
            (Some(i), _) => i.into_bound_py_any(py)?,
            (None, Some(u)) => u.into_bound_py_any(py)?,
            _ => n.as_f64().unwrap_or(f64::NAN).into_bound_py_any(py)?,
        },
        serde_json::Value::String(s) => s.into_bound_py_any(py)?,
        serde_json::Value::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(json_to_py(py, item)?)?;
            }
            list.into_any()
        }
        serde_json::Value::Object(map) => {
            let dict = PyDict::new(py);
            for (k, v) in map {
                dict.set_item(k, json_to_py(py, v)?)?;
            }
            dict.into_any()
        }
    })
}

/// What a VDB file holds, grid by grid: `brume info --json FILE` as a dict. Every grid is
/// decoded, so a file with one bad grid raises that grid's error.
#[pyfunction]
fn info<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let report = py.detach(|| brume_vdb::report::file_report(&path)).map_err(|e| brume_err(&e))?;
    let value = serde_json::to_value(&report).map_err(|e| BrumeError::new_err(format!("serialising the report: {e}")))?;
    json_to_py(py, &value)
}

/// Reads an EXR file: a dict of channel name to a (height, width) float32 array.
#[pyfunction]
fn read_exr<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let image = py
        .detach(|| brume_exr::read_exr(&path))
        .map_err(|e| BrumeError::new_err(format!("reading {}: {}", path.display(), cli_message(&e))))?;
    let dict = PyDict::new(py);
    for name in image.channel_names() {
        let values = image.channel(name).unwrap_or(&[]).to_vec();
        dict.set_item(name, PyArray1::from_vec(py, values).reshape([image.height, image.width])?)?;
    }
    Ok(dict)
}

/// Writes `rgba` (a (height, width, 4) float32 array) as an EXR file, as `brume render`
/// does; with `variance` ((height, width, 3)) also the channels variance.R/G/B, as
/// `brume render --variance`.
#[pyfunction]
#[pyo3(signature = (path, rgba, variance = None))]
fn write_exr(py: Python<'_>, path: PathBuf, rgba: &Bound<'_, PyAny>, variance: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
    let (h, w, rgba) = compare::pixels::<4>(rgba, "rgba")?;
    let var = match variance {
        Some(v) => {
            let (vh, vw, v) = compare::pixels::<3>(v, "variance")?;
            if (vh, vw) != (h, w) {
                return Err(PyValueError::new_err(format!("variance is {vw}x{vh}, rgba is {w}x{h}")));
            }
            Some(v)
        }
        None => None,
    };
    let planes: Vec<Vec<f32>> = match &var {
        Some(v) => (0..3).map(|c| v.iter().map(|p| p[c]).collect()).collect(),
        None => Vec::new(),
    };
    let names = ["variance.R", "variance.G", "variance.B"];
    let extra: Vec<(&str, &[f32])> = planes.iter().zip(names).map(|(p, n)| (n, p.as_slice())).collect();
    py.detach(|| brume_exr::write_exr(&path, w, h, &rgba, &extra))
        .map_err(|e| BrumeError::new_err(format!("writing {}: {}", path.display(), cli_message(&e))))
}

/// The `brume` module.
#[pymodule(name = "brume")]
fn brume_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("BrumeError", m.py().get_type::<BrumeError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<Scene>()?;
    m.add_class::<grid::Grid>()?;
    m.add_function(wrap_pyfunction!(load, m)?)?;
    m.add_function(wrap_pyfunction!(render, m)?)?;
    m.add_function(wrap_pyfunction!(info, m)?)?;
    m.add_function(wrap_pyfunction!(grid::read_grid, m)?)?;
    m.add_function(wrap_pyfunction!(compare::compare, m)?)?;
    m.add_function(wrap_pyfunction!(read_exr, m)?)?;
    m.add_function(wrap_pyfunction!(write_exr, m)?)?;
    Ok(())
}
