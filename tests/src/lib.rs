//! Shared helpers of the integration tests: paths, scene construction, exact optical
//! depths, and the statistics of image comparisons (per-pixel z-tests with a Sidak
//! correction, as Mitsuba's test suite does).

pub use brume_compare::stats;

pub mod exr_fuzz;
pub mod fuzz_args;
mod rng;
pub use rng::TestRng;
pub mod mutation;
pub mod vdb_repack;
pub mod vdb_write;

use std::path::{Path, PathBuf};

use brume_render::{RenderOutput, RenderSettings, VolPath, render};
use brume_scene::build::{BuiltScene, build_scene};

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(".."))
}

/// The shared assets, scenes and references (`../shared` beside the checkout).
pub fn shared_dir() -> PathBuf {
    workspace_root().join("..").join("shared")
}

/// A path under `../shared`.
pub fn shared(rel: &str) -> PathBuf {
    shared_dir().join(rel)
}

/// A scratch folder under `target/` for files a test writes, inside a folder named after the
/// calling test module's file: the modules of the one test binary run concurrently, and two
/// of them writing `scenes/box.toml` must not race.
#[track_caller]
pub fn scratch_dir(name: &str) -> PathBuf {
    let module = Path::new(std::panic::Location::caller().file())
        .file_stem()
        .map_or_else(|| "tests".to_owned(), |s| s.to_string_lossy().into_owned());
    let dir = workspace_root().join("target").join("test-scratch").join(module).join(name);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

/// Writes `toml` as `name.toml` in a scratch folder and builds it.
#[track_caller]
pub fn build_toml(name: &str, toml: &str) -> BuiltScene {
    let path = scratch_dir("scenes").join(format!("{name}.toml"));
    std::fs::write(&path, toml).expect("write scene");
    let desc = brume_scene::load_scene(&path).unwrap_or_else(|e| panic!("{e}"));
    build_scene(&desc).unwrap_or_else(|e| panic!("{e}"))
}

/// Loads and builds a scene file.
pub fn build_file(path: &Path) -> BuiltScene {
    let desc = brume_scene::load_scene(path).unwrap_or_else(|e| panic!("{e}"));
    build_scene(&desc).unwrap_or_else(|e| panic!("{e}"))
}

/// Renders a built scene with volpath at its own max_depth, overriding spp / size if given.
pub fn render_built(built: &BuiltScene, spp: Option<u32>) -> RenderOutput {
    let mut settings: RenderSettings = built.settings;
    if let Some(spp) = spp {
        settings.spp = spp;
    }
    let integrator = VolPath::new(built.integrator.max_depth);
    render(&built.scene, &integrator, &settings, &|_| {})
}

/// The absolute path of a shared asset, as a TOML string literal body.
pub fn asset(rel: &str) -> String {
    shared(&format!("assets/{rel}")).display().to_string()
}

/// Writes a render that failed a comparison under `target/golden-failures/` with its
/// reference and a difference image, and returns the folder.
pub fn write_failure(name: &str, out: &RenderOutput, reference: &[[f32; 3]]) -> PathBuf {
    let dir = workspace_root().join("target").join("golden-failures");
    let _ = std::fs::create_dir_all(&dir);
    let (w, h) = (out.width as usize, out.height as usize);
    let _ = brume_exr::write_exr(&dir.join(format!("{name}.exr")), w, h, &out.rgba, &[]);
    let diff: Vec<[f32; 4]> = out
        .rgba
        .iter()
        .zip(reference)
        .map(|(a, b)| [a[0] - b[0], a[1] - b[1], a[2] - b[2], 1.0])
        .collect();
    let _ = brume_exr::write_exr(&dir.join(format!("{name}.diff.exr")), w, h, &diff, &[]);
    dir
}

/// Exact integral of a medium's (unscaled) trilinear density along `ray` over
/// `[t0, t1]` (world parameter). Along a line the trilinear reconstruction is a cubic
/// inside every lattice cell, so Simpson's rule on each piece between lattice crossings is
/// exact up to rounding.
pub fn density_integral(medium: &brume_render::GridMedium, ray: &brume_render::Ray, t0: f64, t1: f64) -> f64 {
    let Some(lr) = medium.intersect(ray, t1) else { return 0.0 };
    let (a, b) = (lr.t_min.max(t0), lr.t_max.min(t1));
    if !(a < b) {
        return 0.0;
    }
    let mut breaks = vec![a, b];
    for axis in 0..3 {
        let (o, d) = (lr.o[axis], lr.d[axis]);
        if d == 0.0 {
            continue;
        }
        let (pa, pb) = (o + d * a, o + d * b);
        let (lo, hi) = (pa.min(pb).ceil() as i64, pa.max(pb).floor() as i64);
        for k in lo..=hi {
            let t = (k as f64 - o) / d;
            if t > a && t < b {
                breaks.push(t);
            }
        }
    }
    breaks.sort_by(f64::total_cmp);
    let grid = medium.density();
    let f = |t: f64| f64::from(grid.sample_trilinear(lr.at(t)).max(0.0));
    breaks
        .windows(2)
        .map(|w| {
            let (x0, x1) = (w[0], w[1]);
            (x1 - x0) / 6.0 * (f(x0) + 4.0 * f(0.5 * (x0 + x1)) + f(x1))
        })
        .sum()
}

/// A Mitsuba reference: the mean of K chunks and the per-pixel variance of that mean.
pub struct Reference {
    /// Mean RGB, row-major.
    pub mean: Vec<[f32; 3]>,
    /// Variance of the mean, RGB.
    pub var: Vec<[f32; 3]>,
    /// Width and height.
    pub size: (usize, usize),
    /// Samples per pixel of the reference (`spp_total` of `PREFIX.json`), if it says.
    pub spp: Option<u64>,
}

/// Reads `PREFIX.exr` and `PREFIX.var.exr` (e.g. `tests/golden/NAME`), panicking with the
/// path on any error.
pub fn read_reference(prefix: &Path) -> Reference {
    let read = |suffix: &str| {
        let path = PathBuf::from(format!("{}{suffix}", prefix.display()));
        let img = brume_exr::read_exr(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let rgb = img.rgb().unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        (rgb, (img.width, img.height))
    };
    let (mean, size) = read(".exr");
    let (var, var_size) = read(".var.exr");
    assert_eq!(size, var_size, "{}: mean and variance sizes differ", prefix.display());
    let json = PathBuf::from(format!("{}.json", prefix.display()));
    let spp = std::fs::read_to_string(&json)
        .ok()
        .and_then(|text| serde_json::from_str::<serde_json::Value>(&text).ok())
        .and_then(|info| info.get("spp_total").and_then(|n| n.as_u64()));
    Reference { mean, var, size, spp }
}

/// The outcome of [`compare_with_reference`].
#[derive(Debug)]
pub struct RefComparison {
    /// Sidak-corrected per-pixel z-test and the image-mean z (`ZTest::pass()` checks both).
    pub z_test: stats::ZTest,
    /// mean(render) / mean(reference) over all pixel-channels.
    pub mean_ratio: f64,
    /// relMSE of the render against the reference.
    pub rel_mse: f64,
}

/// Compares a render with a reference as `tests/render_reference.rs` does: the render's
/// variance made robust (each value raised to its 3x3 neighbourhood mean), plus the
/// reference's variance, per-pixel z-test at family-wise level 1% with a relative floor of
/// 1e-5, and the image-mean z-test. Prints one summary line; on failure writes the render and
/// a difference image under `target/golden-failures/` ([`write_failure`]).
pub fn compare_with_reference(name: &str, out: &RenderOutput, r: &Reference) -> RefComparison {
    assert_eq!(
        (out.width as usize, out.height as usize),
        r.size,
        "{name}: render and reference sizes differ"
    );
    let robust = brume_compare::robust_variance(&out.variance, out.width as usize, out.height as usize);
    // A floor under the render's variance: the reference's per-sample variance at the
    // render's spp. A pixel whose rare bright samples (a lens- or filter-blurred edge) none
    // of the render's samples met has a variance estimate of 0 even with its neighbours,
    // and a correct render then fails by the reference's own tiny noise (thinlens_gauss:
    // pixel (10, 25) is the bare environment in 256 and in 4,096 Brume samples, 1.1e-4
    // above it in the reference's 16,384). Only ever more lenient, and by what the
    // reference measured.
    let pixels = (out.width as u64 * out.height as u64).max(1);
    let render_spp = (out.stats.camera_samples / pixels).max(1);
    let floor_scale = r.spp.map_or(0.0, |ref_spp| ref_spp as f64 / render_spp as f64);
    let n = out.rgba.len() * 3;
    let (mut a, mut va, mut b, mut vb) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    for i in 0..out.rgba.len() {
        for c in 0..3 {
            a.push(f64::from(out.rgba[i][c]));
            va.push(f64::from(robust[i][c]).max(f64::from(r.var[i][c]) * floor_scale));
            b.push(f64::from(r.mean[i][c]));
            vb.push(f64::from(r.var[i][c]));
        }
    }
    let z_test = stats::z_test(&a, &va, &b, &vb, 0.01, 1e-5);
    let mean_ratio = a.iter().sum::<f64>() / b.iter().sum::<f64>();
    let rel_mse = stats::rel_mse(&a, &b);
    eprintln!("{name}: mean ratio {mean_ratio:.5}, relMSE {rel_mse:.3e}, {z_test:?}");
    if !z_test.pass() {
        let dir = write_failure(name, out, &r.mean);
        eprintln!("{name}: failure images in {}", dir.display());
    }
    RefComparison {
        z_test,
        mean_ratio,
        rel_mse,
    }
}

/// Standard base64 with padding (for `data:` URIs in generated glTF files).
pub fn base64(bytes: &[u8]) -> String {
    const TABLE: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for i in 0..4 {
            if i <= chunk.len() {
                out.push(TABLE[((n >> (18 - 6 * i)) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}
