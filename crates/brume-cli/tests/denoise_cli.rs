//! The Open Image Denoise tier (issue 15): only with `BRUME_OIDN_TESTS=1` and a build with
//! `--features oidn` (`tools/setup.sh --oidn` first; README, "Tests and benchmarks"). The
//! golden suzanne_fog at 16 spp denoised with its albedo and normal AOVs is closer to its
//! Mitsuba reference than the noisy render (relMSE); the noisy beauty is kept, bit for bit,
//! as the layer noisy.R/G/B/A; `brume denoise` on the noisy render gives the same image as
//! `--denoise`.

use std::path::{Path, PathBuf};

mod common;
use common::{run, s, stderr};

fn enabled() -> bool {
    if std::env::var_os("BRUME_OIDN_TESTS").is_some_and(|v| v == "1") {
        if !cfg!(feature = "oidn") {
            panic!("BRUME_OIDN_TESTS=1 needs `cargo test -p brume-cli --features oidn` (tools/setup.sh --oidn)");
        }
        true
    } else {
        eprintln!("denoise tier skipped (BRUME_OIDN_TESTS=1 and --features oidn run it)");
        false
    }
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn read(path: &Path) -> brume_exr::Image {
    brume_exr::read_exr(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// relMSE (the references' definition) of the R, G, B planes named `names` against `reference`.
fn rel_mse(image: &brume_exr::Image, names: [&str; 3], reference: &brume_exr::Image) -> f64 {
    let mut a = Vec::new();
    let mut b = Vec::new();
    for (name, ref_name) in names.into_iter().zip(["R", "G", "B"]) {
        let plane = image.channel(name).unwrap_or_else(|| panic!("no channel {name}"));
        let refp = reference.channel(ref_name).expect("reference RGB");
        a.extend(plane.iter().map(|&v| f64::from(v)));
        b.extend(refp.iter().map(|&v| f64::from(v)));
    }
    brume_compare::stats::rel_mse(&a, &b)
}

#[test]
fn denoised_render_is_closer_to_the_reference_and_keeps_the_noisy_beauty() {
    if !enabled() {
        return;
    }
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("denoise");
    std::fs::create_dir_all(&dir).expect("mkdir");
    let scene = root().join("scenes/golden/suzanne_fog.toml");
    let reference = read(&root().join("tests/golden/suzanne_fog.exr"));
    let noisy = dir.join("noisy.exr");
    let denoised = dir.join("denoised.exr");
    let out = run(&["render", s(&scene), "-o", s(&noisy), "--spp", "16", "--aovs", "albedo,normal"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let out = run(&["render", s(&scene), "-o", s(&denoised), "--spp", "16", "--denoise", "--stats-json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let stats: serde_json::Value = serde_json::from_slice(&out.stdout).expect("--stats-json");
    assert!(stats["denoise_seconds"].as_f64().is_some_and(|t| t > 0.0), "{stats}");
    let (n, d) = (read(&noisy), read(&denoised));
    // The noisy beauty, bit for bit, as noisy.R/G/B/A; the AOVs --denoise added are there.
    for (c, kept) in ["R", "G", "B", "A"].into_iter().zip(["noisy.R", "noisy.G", "noisy.B", "noisy.A"]) {
        let a = n.channel(c).expect("noisy beauty");
        let b = d.channel(kept).unwrap_or_else(|| panic!("no {kept}"));
        assert!(
            a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()),
            "{kept} is not the noisy {c}"
        );
    }
    for c in ["albedo.R", "albedo.G", "albedo.B", "normal.X", "normal.Y", "normal.Z"] {
        assert_eq!(n.channel(c), d.channel(c), "{c}");
    }
    assert_eq!(n.channel("A"), d.channel("A"), "alpha is not denoised");
    let before = rel_mse(&n, ["R", "G", "B"], &reference);
    let after = rel_mse(&d, ["R", "G", "B"], &reference);
    eprintln!("suzanne_fog 16 spp: relMSE noisy {before:.3e}, denoised {after:.3e}");
    assert!(after < 0.5 * before, "relMSE noisy {before}, denoised {after}");
    // `brume denoise` on the noisy render: the same auxiliary images, the same result.
    let again = dir.join("again.exr");
    let out = run(&["denoise", s(&noisy), "-o", s(&again)]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stderr(&out).contains("auxiliary: albedo, normal"), "{}", stderr(&out));
    let a = read(&again);
    for c in ["R", "G", "B", "noisy.R", "noisy.G", "noisy.B", "noisy.A", "albedo.G", "normal.Z"] {
        assert_eq!(a.channel(c), d.channel(c), "brume denoise and --denoise differ in {c}");
    }
}

/// In any build: a file without R/G/B is refused, naming it (with OIDN), or the missing
/// library is named (without).
#[test]
fn denoise_refuses_what_it_cannot_do() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("denoise_refusals");
    std::fs::create_dir_all(&dir).expect("mkdir");
    let missing = dir.join("missing.exr");
    let out = run(&["denoise", s(&missing), "-o", s(&dir.join("out.exr"))]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    if cfg!(feature = "oidn") {
        assert!(stderr(&out).contains("missing.exr"), "{}", stderr(&out));
    } else {
        assert!(stderr(&out).contains("--features oidn"), "{}", stderr(&out));
    }
}
