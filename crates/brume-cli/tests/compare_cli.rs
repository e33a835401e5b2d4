//! `brume compare` end to end: renders written by `brume render --variance` and compared
//! through the command line, checking the exit statuses (0 compared, 3 z-test failure with
//! `--require-pass`, 2 size mismatch, 1 unreadable input).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;
use common::{BRUME, run, s, stderr};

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

fn render(scene: &Path, out: &Path, seed: u32, spp: &str) {
    let seed = seed.to_string();
    let o = run(&["render", s(scene), "-o", s(out), "--spp", spp, "--seed", &seed, "--variance"]);
    assert!(o.status.success(), "brume render failed");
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
    // environment, whose z is 0, so mean z^2 is well below 1: 0.23 measured with
    // independent samples, 0.045 with the default Sobol samples, whose variance layer
    // over-estimates the variance of the mean (docs/scene-format.md, "Samplers").
    let mean_z2 = j["z_test"]["mean_z2"].as_f64().expect("mean_z2");
    assert!(mean_z2 > 0.01 && mean_z2 < 2.0, "mean z^2 {mean_z2}");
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

// ---- Adversarial inputs, written by the tests (small images, no render needed) ----

const W: usize = 16;
const H: usize = 8;

/// A smooth 16x8 image (never zero) with optional extra channels.
fn pattern() -> Vec<[f32; 4]> {
    (0..W * H)
        .map(|i| [0.2 + 0.01 * (i % W) as f32, 0.5, 0.3 + 0.02 * (i / W) as f32, 1.0])
        .collect()
}

fn write(name: &str, rgba: &[[f32; 4]], extra: &[(&str, &[f32])]) -> PathBuf {
    let path = scratch(name);
    brume_exr::write_exr(&path, W, H, rgba, extra).expect("write test image");
    path
}

/// A reference, its variance file (RGB 1e-4) and a test image with variance channels of
/// 1e-4, all equal in value: they pass.
fn small_set() -> (PathBuf, PathBuf, PathBuf) {
    let var = vec![1e-4f32; W * H];
    let reference = write("small_ref.exr", &pattern(), &[]);
    let ref_var = write("small_ref.var.exr", &vec![[1e-4, 1e-4, 1e-4, 1.0]; W * H], &[]);
    let test = write(
        "small_test.exr",
        &pattern(),
        &[("variance.R", &var), ("variance.G", &var), ("variance.B", &var)],
    );
    (reference, ref_var, test)
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn equal_small_images_pass_and_the_report_counts_everything() {
    let (reference, ref_var, test) = small_set();
    let o = run(&["compare", s(&test), s(&reference), "--var", s(&ref_var), "--require-pass", "--json"]);
    assert_eq!(o.status.code(), Some(0));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(j["pass"], true);
    assert_eq!(j["compared_pixels"], W * H);
    assert_eq!(j["nonfinite_test_values"]["R"], 0);
    assert_eq!(j["test_variance"], "channels");
    assert_eq!(j["z_test"]["n"], 3 * W * H);
}

#[test]
fn an_all_nan_test_image_or_reference_fails() {
    let (reference, ref_var, test) = small_set();
    let nan = write("all_nan.exr", &vec![[f32::NAN, f32::NAN, f32::NAN, 1.0]; W * H], &[]);
    for (t, r) in [(&nan, &reference), (&test, &nan)] {
        let o = run(&["compare", s(t), s(r), "--var", s(&ref_var), "--test-noise-free", "--require-pass"]);
        assert_eq!(o.status.code(), Some(3), "an all-NaN image passed");
        let text = stdout(&o);
        assert!(text.contains("over 0 of 128 pixels"), "{text}");
        assert!(text.contains("0 of 0 values") && text.contains("FAIL"), "{text}");
        assert!(text.contains("no finite value") && text.contains("R 128, G 128, B 128"), "{text}");
        // Without --require-pass the comparison is reported, exit 0, metrics not faked.
        let o = run(&["compare", s(t), s(r), "--var", s(&ref_var), "--test-noise-free", "--json"]);
        assert_eq!(o.status.code(), Some(0));
        let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
        assert_eq!(j["pass"], false);
        assert_eq!(j["compared_pixels"], 0);
        assert!(j["overall"]["rmse"].is_null(), "RMSE over no pixels: {}", j["overall"]);
    }
}

#[test]
fn a_partly_nan_test_image_is_counted_and_fails_with_require_pass() {
    let (reference, ref_var, _) = small_set();
    let mut rgba = pattern();
    rgba[3][0] = f32::NAN;
    rgba[20] = [f32::INFINITY, f32::NAN, 0.3, 1.0];
    let var = vec![1e-4f32; W * H];
    let test = write(
        "part_nan.exr",
        &rgba,
        &[("variance.R", &var), ("variance.G", &var), ("variance.B", &var)],
    );
    let o = run(&["compare", s(&test), s(&reference), "--var", s(&ref_var), "--json"]);
    assert_eq!(o.status.code(), Some(0));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(j["nonfinite_test"], 2);
    assert_eq!(j["nonfinite_test_values"], serde_json::json!({"R": 2, "G": 1, "B": 0}));
    assert_eq!(j["compared_pixels"], W * H - 2);
    // The other pixels agree exactly: the metrics over them are 0, and say so.
    assert_eq!(j["overall"]["rmse"], 0.0);
    assert_eq!(j["z_test"]["pass"], true);
    assert_eq!(j["pass"], false);
    let o = run(&["compare", s(&test), s(&reference), "--var", s(&ref_var), "--require-pass"]);
    assert_eq!(o.status.code(), Some(3));
    let text = stdout(&o);
    assert!(text.contains("2 test pixels have non-finite values (R 2, G 1, B 0)"), "{text}");
}

#[test]
fn alpha_outside_zero_one_is_refused() {
    let (reference, ref_var, test) = small_set();
    for alpha in ["nan", "0", "1", "2", "-0.1", "inf"] {
        let flag = format!("--alpha={alpha}");
        let o = run(&["compare", s(&test), s(&reference), "--var", s(&ref_var), &flag]);
        assert_eq!(o.status.code(), Some(1), "--alpha {alpha}");
        assert!(stderr(&o).contains("(0, 1)"), "--alpha {alpha}: {}", stderr(&o));
        assert!(stdout(&o).is_empty());
    }
    let o = run(&["compare", s(&test), s(&reference), "--var", s(&ref_var), "--alpha", "0.05"]);
    assert_eq!(o.status.code(), Some(0));
}

#[test]
fn nan_and_negative_variances_are_errors_naming_file_pixel_and_channel() {
    let (reference, good_var, test) = small_set();
    for (name, bad) in [("nan", f32::NAN), ("neg", -1e-4), ("inf", f32::INFINITY)] {
        let mut var = vec![[1e-4, 1e-4, 1e-4, 1.0]; W * H];
        var[2 * W + 5][1] = bad;
        var[7 * W + 1][2] = bad;
        let ref_var = write(&format!("var_{name}.exr"), &var, &[]);
        let o = run(&["compare", s(&test), s(&reference), "--var", s(&ref_var), "--require-pass"]);
        assert_eq!(o.status.code(), Some(1), "{name}");
        let err = stderr(&o);
        assert!(err.contains(&format!("var_{name}.exr")), "{err}");
        assert!(err.contains("channel G at pixel (5, 2)") && err.contains("2 such values"), "{err}");
        // The same variance as the test's own (--test-var), and as its channels.
        let o = run(&["compare", s(&test), s(&reference), "--var", s(&good_var), "--test-var", s(&ref_var)]);
        assert_eq!(o.status.code(), Some(1), "{name}");
        assert!(stderr(&o).contains(&format!("var_{name}.exr: variance")), "{}", stderr(&o));
    }
    let bad = vec![-1.0f32; W * H];
    let test = write(
        "neg_channels.exr",
        &pattern(),
        &[("variance.R", &bad), ("variance.G", &bad), ("variance.B", &bad)],
    );
    let o = run(&["compare", s(&test), s(&reference), "--var", s(&good_var)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("channel variance.R at pixel (0, 0)"), "{}", stderr(&o));
}

/// The offset of the value of the attribute `name` of type `kind` (after its i32 size).
fn attribute_value(bytes: &[u8], name: &str, kind: &str) -> usize {
    let key = format!("{name}\0{kind}\0");
    bytes.windows(key.len()).position(|w| w == key.as_bytes()).expect("attribute") + key.len() + 4
}

/// Patches the dataWindow attribute (xmin ymin xmax ymax as i32) of an EXR written by
/// brume to end at (xmax, ymax), and its chunkCount (ZIP16: 16 lines a chunk) to agree.
fn claim_window(bytes: &mut [u8], xmax: i32, ymax: i32) {
    let at = attribute_value(bytes, "dataWindow", "box2i");
    bytes[at + 8..at + 12].copy_from_slice(&xmax.to_le_bytes());
    bytes[at + 12..at + 16].copy_from_slice(&ymax.to_le_bytes());
    let at = attribute_value(bytes, "chunkCount", "int");
    bytes[at..at + 4].copy_from_slice(&((ymax + 16) / 16).to_le_bytes());
}

#[test]
fn a_header_claiming_60000_squared_is_refused_by_the_budget_in_bounded_memory() {
    let (reference, ref_var, _) = small_set();
    let path = write("claims_60000.exr", &pattern(), &[]);
    let mut bytes = std::fs::read(&path).expect("read");
    claim_window(&mut bytes, 59_999, 59_999);
    std::fs::write(&path, &bytes).expect("write");
    assert!(bytes.len() < 40_000);
    // Under a 2 GiB address-space limit a 14.4 GB allocation would abort (signal, no exit
    // code); the budget refuses it first, exit 1.
    for flags in ["", "--max-memory 64M"] {
        let cmd = format!(
            "ulimit -v 2097152 && exec '{BRUME}' compare '{}' '{}' --var '{}' {flags}",
            s(&path),
            s(&reference),
            s(&ref_var)
        );
        let o = Command::new("sh").arg("-c").arg(&cmd).output().expect("run sh");
        let err = stderr(&o);
        eprintln!("$ {cmd}\n{err}");
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(err.contains("claims_60000.exr") && err.contains("60000x60000"), "{err}");
        assert!(err.contains("needs") && err.contains("--max-memory"), "{err}");
    }
    // A budget too small for even the small images: the comparison is refused too.
    let o = run(&["compare", s(&reference), s(&reference), "--var", s(&ref_var), "--max-memory", "1K"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--max-memory allows"), "{}", stderr(&o));
    let o = run(&["compare", s(&reference), s(&reference), "--max-memory", "lots"]);
    assert_eq!(o.status.code(), Some(1));
}

#[test]
fn dev_zero_a_directory_and_a_fifo_are_refused_at_once() {
    let (reference, _, _) = small_set();
    let o = run(&["compare", s(&reference), "/dev/zero"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("/dev/zero: not a regular file"), "{}", stderr(&o));
    let dir = scratch("a_directory.exr");
    std::fs::create_dir_all(&dir).expect("mkdir");
    let o = run(&["compare", s(&dir), s(&reference)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("a_directory.exr: a directory"), "{}", stderr(&o));

    let fifo = scratch("a_fifo.exr");
    let _ = std::fs::remove_file(&fifo);
    let made = Command::new("mkfifo").arg(&fifo).status().expect("mkfifo");
    assert!(made.success());
    // Should brume open the FIFO, this writer unblocks and feeds it garbage, so a wrong
    // implementation fails the assertion below instead of hanging.
    let writer = {
        let fifo = fifo.clone();
        std::thread::spawn(move || {
            if let Ok(mut f) = std::fs::OpenOptions::new().write(true).open(&fifo) {
                let _ = std::io::Write::write_all(&mut f, b"not an EXR");
            }
        })
    };
    let o = run(&["compare", s(&reference), s(&fifo)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("a_fifo.exr: not a regular file"), "{}", stderr(&o));
    // Release the writer: open the read end ourselves.
    let reader = std::fs::File::open(&fifo).expect("open fifo");
    writer.join().expect("writer");
    drop(reader);
}

#[test]
fn a_test_without_variance_is_reported_and_require_pass_refuses_to_judge_it() {
    let (reference, ref_var, _) = small_set();
    let plain = write("no_variance.exr", &pattern(), &[]);
    let o = run(&["compare", s(&plain), s(&reference), "--var", s(&ref_var)]);
    assert_eq!(o.status.code(), Some(0));
    assert!(stdout(&o).contains("test variance: none (assumed noise-free"), "{}", stdout(&o));
    let o = run(&["compare", s(&plain), s(&reference), "--var", s(&ref_var), "--require-pass"]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(
        err.contains("no_variance.exr") && err.contains("--test-var") && err.contains("--test-noise-free"),
        "{err}"
    );
    assert!(stdout(&o).is_empty());
    // Converged by statement: an equal image passes, one 10% brighter fails.
    let o = run(&[
        "compare",
        s(&plain),
        s(&reference),
        "--var",
        s(&ref_var),
        "--require-pass",
        "--test-noise-free",
    ]);
    assert_eq!(o.status.code(), Some(0));
    assert!(stdout(&o).contains("--test-noise-free"), "{}", stdout(&o));
    let brighter: Vec<[f32; 4]> = pattern().iter().map(|p| [p[0] * 1.1, p[1] * 1.1, p[2] * 1.1, 1.0]).collect();
    let bright = write("brighter.exr", &brighter, &[]);
    let o = run(&[
        "compare",
        s(&bright),
        s(&reference),
        "--var",
        s(&ref_var),
        "--require-pass",
        "--test-noise-free",
    ]);
    assert_eq!(o.status.code(), Some(3));
    // A test variance file works too, and conflicts with --test-noise-free.
    let o = run(&[
        "compare",
        s(&plain),
        s(&reference),
        "--var",
        s(&ref_var),
        "--test-var",
        s(&ref_var),
        "--require-pass",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).expect("json");
    assert_eq!(j["test_variance"], "file");
    let o = run(&[
        "compare",
        s(&plain),
        s(&reference),
        "--var",
        s(&ref_var),
        "--test-var",
        s(&ref_var),
        "--test-noise-free",
    ]);
    assert_eq!(o.status.code(), Some(1));
    // No z-test at all: --require-pass has nothing to pass.
    let o = run(&["compare", s(&plain), s(&reference), "--require-pass", "--test-noise-free"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--var"), "{}", stderr(&o));
}

#[test]
fn a_test_variance_of_another_size_exits_2() {
    let (reference, ref_var, test) = small_set();
    let small = scratch("tiny_var.exr");
    brume_exr::write_exr(&small, 4, 4, &vec![[1e-4, 1e-4, 1e-4, 1.0]; 16], &[]).expect("write");
    let o = run(&["compare", s(&test), s(&reference), "--var", s(&ref_var), "--test-var", s(&small)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("test variance is 4x4"), "{}", stderr(&o));
}
