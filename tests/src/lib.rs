//! Shared helpers of the integration tests: paths, scene construction, exact optical
//! depths, and the statistics of image comparisons (per-pixel z-tests with a Sidak
//! correction, as Mitsuba's test suite does).

pub use brume_compare::stats;

use std::path::{Path, PathBuf};

use brume_render::{RenderOutput, RenderSettings, VolPath, render};
use brume_scene::build::{BuiltScene, build_scene};

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from(".."))
}

/// The shared assets, scenes and references (`../shared` beside the checkout).
pub fn shared_dir() -> PathBuf {
    workspace_root().join("..").join("shared")
}

/// A path under `../shared`.
pub fn shared(rel: &str) -> PathBuf {
    shared_dir().join(rel)
}

/// A scratch folder under `target/` for files a test writes.
pub fn scratch_dir(name: &str) -> PathBuf {
    let dir = workspace_root().join("target").join("test-scratch").join(name);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

/// Writes `toml` as `name.toml` in a scratch folder and builds it.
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
