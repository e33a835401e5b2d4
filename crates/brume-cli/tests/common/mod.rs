//! What the CLI tests share: running the `brume` binary Cargo built for them.

// Each test file uses its own subset.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The camera of the CLI tests' box scenes, as TOML.
pub const CAMERA: &str = "[camera]
position = [0.6, 1.2, 2.6]
look_at  = [0.0, 0.45, 0.0]
up       = [0.0, 1.0, 0.0]
fov_y    = 40.0";

/// The `brume` binary of this build.
pub const BRUME: &str = env!("CARGO_BIN_EXE_brume");

/// Runs `brume ARGS`, echoing the command line and its output to the test's stderr.
pub fn run(args: &[&str]) -> Output {
    let out = Command::new(BRUME).args(args).output().expect("run brume");
    eprintln!(
        "$ brume {}\n{}{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A path as an argument.
pub fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// The process's stderr as text.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The image data of an EXR (every channel's name and sample bits), without its header:
/// two renders of the same image compare equal although their provenance attributes (render
/// time, scene path) differ. `None` if the file is missing or unreadable.
#[allow(dead_code)]
pub fn pixels(path: &Path) -> Option<Vec<(String, Vec<u32>)>> {
    let image = brume_exr::read_exr(path).ok()?;
    Some(
        image
            .channels
            .iter()
            .map(|c| (c.name.clone(), c.data.iter().map(|v| v.to_bits()).collect()))
            .collect(),
    )
}

/// A fresh folder `dir` (emptied) holding box.vdb and `scene.toml`: the box scattering
/// (albedo 0.8) under a sun and a sky, `width` x `height` at `spp` with `seed`, density
/// scale `density`, with the TOML lines `volume_extra` added to its volume. Returns the scene.
pub fn box_scene(dir: &Path, width: u32, height: u32, spp: u32, seed: u64, density: f64, volume_extra: &str) -> PathBuf {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).expect("create the case folder");
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes/assets");
    std::fs::copy(assets.join("box.vdb"), dir.join("box.vdb")).expect("copy box.vdb");
    let scene = dir.join("scene.toml");
    let text = format!(
        r#"[film]
width  = {width}
height = {height}
spp    = {spp}
seed   = {seed}

{CAMERA}

[environment]
radiance = [0.3, 0.35, 0.5]

[[lights]]
kind       = "directional"
direction  = [-0.4, -1.0, -0.3]
irradiance = [3.0, 3.0, 3.0]

[[volumes]]
file          = "box.vdb"
density_scale = {density}
albedo        = [0.8, 0.8, 0.8]
{volume_extra}transform     = {{ scale = 0.9, rotate_y = 30.0 }}
"#
    );
    std::fs::write(&scene, text).expect("write the scene");
    scene
}
