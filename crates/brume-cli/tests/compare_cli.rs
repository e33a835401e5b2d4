//! `brume compare` end to end: renders written by `brume render --variance` and compared
//! through the command line, checking the exit statuses (0 compared, 3 z-test failure with
//! `--require-pass`, 2 size mismatch, 1 unreadable input).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BRUME: &str = env!("CARGO_BIN_EXE_brume");

/// Samples per pixel of the renders: each is compared with another Brume render of the same
/// noise, so both variances count; 2048 spp lets a 2% density error show.
const SPP: &str = "2048";

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("..")
}

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("compare_cli");
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir.join(name)
}

/// The small golden absorber (box.vdb, 64x48), optionally with one text replacement; the
/// scene is written with an absolute asset path.
fn scene(name: &str, from: &str, to: &str) -> PathBuf {
    let src = workspace().join("scenes/golden/box_absorb_small.toml");
    let text = std::fs::read_to_string(&src).expect("read box_absorb_small.toml");
    assert!(text.contains(from));
    let assets = workspace().join("scenes/assets");
    let text = text.replace(from, to).replace("../assets/", &format!("{}/", assets.display()));
    let path = scratch(&format!("{name}.toml"));
    std::fs::write(&path, text).expect("write scene");
    path
}

fn run(args: &[&str]) -> Output {
    let out = Command::new(BRUME).args(args).output().expect("run brume");
    eprintln!(
        "$ brume {}\n{}{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn render(scene: &Path, out: &Path, seed: u32, spp: &str) {
    let seed = seed.to_string();
    let o = run(&["render", s(scene), "-o", s(out), "--spp", spp, "--seed", &seed, "--variance"]);
    assert!(o.status.success(), "brume render failed");
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// One process renders what every test needs, once (the tests of this file run in parallel
/// threads of one process).
fn renders() -> &'static (PathBuf, PathBuf, PathBuf, PathBuf) {
    static R: std::sync::OnceLock<(PathBuf, PathBuf, PathBuf, PathBuf)> = std::sync::OnceLock::new();
    R.get_or_init(|| {
        let good = scene("cli_box", "density_scale = 3.0", "density_scale = 3.0");
        let off = scene("cli_box_off_2pc", "density_scale = 3.0", "density_scale = 3.06");
        let small = scene("cli_box_small", "width  = 64", "width  = 32");
        let (a, b, c, d) = (scratch("a.exr"), scratch("b.exr"), scratch("off.exr"), scratch("small.exr"));
        render(&good, &a, 11, SPP);
        render(&good, &b, 22, SPP);
        render(&off, &c, 33, SPP);
        render(&small, &d, 44, "16");
        (a, b, c, d)
    })
}

#[test]
fn two_seeds_of_one_scene_pass() {
    let (a, b, _, _) = renders();
    let o = run(&["compare", s(a), s(b), "--var", s(b), "--robust-var", "--require-pass", "--json"]);
    assert_eq!(o.status.code(), Some(0));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(j["z_test"]["pass"], true);
    assert_eq!(j["width"], 64);
    // The variance came from b's variance.R/G/B channels, not from its RGB (the image, ~0.6
    // here, which would make every z ~1e-2 and mean z^2 ~1e-4). Most pixels are the bare
    // environment, whose z is 0, so mean z^2 is well below 1 (0.23 measured).
    let mean_z2 = j["z_test"]["mean_z2"].as_f64().expect("mean_z2");
    assert!(mean_z2 > 0.05 && mean_z2 < 2.0, "mean z^2 {mean_z2}");
}

#[test]
fn a_two_percent_density_error_fails_with_exit_3() {
    let (_, b, off, _) = renders();
    let diff = scratch("off_diff.png");
    let o = run(&[
        "compare",
        s(off),
        s(b),
        "--var",
        s(b),
        "--robust-var",
        "--require-pass",
        "--diff",
        s(&diff),
    ]);
    assert_eq!(o.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&o.stdout).contains("FAIL"));
    assert!(diff.is_file());
    // Without --require-pass the comparison itself succeeded.
    let o = run(&["compare", s(off), s(b), "--var", s(b), "--robust-var"]);
    assert_eq!(o.status.code(), Some(0));
}

#[test]
fn a_size_mismatch_exits_2() {
    let (a, _, _, small) = renders();
    let o = run(&["compare", s(small), s(a), "--var", s(a)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("sizes differ"));
}

#[test]
fn an_unreadable_file_exits_1() {
    let (a, _, _, _) = renders();
    let missing = scratch("does_not_exist.exr");
    let o = run(&["compare", s(&missing), s(a)]);
    assert_eq!(o.status.code(), Some(1));
    let garbage = scratch("garbage.exr");
    std::fs::write(&garbage, b"this is not an OpenEXR file").expect("write");
    let o = run(&["compare", s(a), s(a), "--var", s(&garbage)]);
    assert_eq!(o.status.code(), Some(1));
}
