//! `brume compare TEST.exr REF.exr`: error metrics and the per-pixel z-test.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use brume_compare::{ChannelMetrics, Comparison, compare_images};
use clap::Args;

/// Arguments of `brume compare`.
#[derive(Debug, Args)]
pub struct CompareArgs {
    /// The image under test.
    pub test: PathBuf,
    /// The reference image (mean).
    pub reference: PathBuf,
    /// Per-pixel variance of the reference's mean: enables the z-test. Read from the file's
    /// variance.R/G/B channels if it has them (a `brume render --variance` output), else
    /// from its RGB (e.g. a Mitsuba reference's NAME.var.exr).
    #[arg(long = "var")]
    pub ref_var: Option<PathBuf>,
    /// Per-pixel variance of the test's mean (variance.R/G/B channels if present, else RGB).
    /// Default: the test file's variance.R/G/B channels (written by `brume render
    /// --variance`) if present, else zero.
    #[arg(long)]
    pub test_var: Option<PathBuf>,
    /// Family-wise significance level of the Sidak-corrected z-test.
    #[arg(long, default_value_t = 0.01)]
    pub alpha: f64,
    /// Write a false-colour difference image, a .png (red: test brighter, blue: darker;
    /// scaled to the critical z with variances, to 10% relative difference without). Never
    /// one of the images compared.
    #[arg(long)]
    pub diff: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Exit with status 3 when the z-test fails.
    #[arg(long)]
    pub require_pass: bool,
    /// Raise each test variance to at least its 3x3 neighbourhood mean (for renders of a
    /// few hundred spp, whose rare events have no sample variance yet).
    #[arg(long)]
    pub robust_var: bool,
}

/// Prints a line to stdout; a closed pipe (`| head`) is not an error worth a panic.
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout().lock(), $($arg)*);
    }};
}

struct Loaded {
    size: (usize, usize),
    rgb: Vec<[f32; 3]>,
    variance: Option<Vec<[f32; 3]>>,
}

fn load(path: &Path) -> Result<Loaded> {
    let img = brume_exr::read_exr(path).with_context(|| format!("reading {}", path.display()))?;
    let rgb = img.rgb().with_context(|| format!("reading {}", path.display()))?;
    let variance = match (img.channel("variance.R"), img.channel("variance.G"), img.channel("variance.B")) {
        (Some(r), Some(g), Some(b)) => Some(r.iter().zip(g).zip(b).map(|((r, g), b)| [*r, *g, *b]).collect()),
        _ => None,
    };
    Ok(Loaded {
        size: (img.width, img.height),
        rgb,
        variance,
    })
}

/// Loads a variance image: its `variance.R/G/B` channels when it has them (a render written by
/// `brume render --variance`), else its RGB (a Mitsuba reference's `NAME.var.exr`).
fn load_variance(path: &Path) -> Result<Loaded> {
    let mut img = load(path)?;
    if let Some(v) = img.variance.take() {
        img.rgb = v;
    }
    Ok(img)
}

fn metrics_json(m: &ChannelMetrics) -> serde_json::Value {
    serde_json::json!({"rmse": m.rmse, "rel_mse": m.rel_mse, "mae": m.mae, "mean_ratio": m.mean_ratio, "mean_test": m.mean_test, "mean_ref": m.mean_ref})
}

/// Runs `brume compare`: exit 0 when compared, 3 on a failed z-test with
/// `--require-pass`, 2 on a size mismatch, 1 (via `Err`) on unreadable files.
pub fn run(args: &CompareArgs) -> Result<ExitCode> {
    // The diff image goes through the output policy, checked before anything is read: never
    // one of the images compared.
    let inputs = brume_exr::Inputs::new(
        [
            Some(&args.test),
            Some(&args.reference),
            args.ref_var.as_ref(),
            args.test_var.as_ref(),
        ]
        .into_iter()
        .flatten(),
    );
    let diff = match &args.diff {
        Some(path) => Some(brume_exr::OutputFile::check(path, brume_exr::OutputFormat::Png, &inputs).context("--diff")?),
        None => None,
    };
    let test = load(&args.test)?;
    let reference = load(&args.reference)?;
    let ref_var = match &args.ref_var {
        Some(p) => Some(load_variance(p)?),
        None => None,
    };
    let mut test_var = match &args.test_var {
        Some(p) => Some(load_variance(p)?.rgb),
        None => test.variance.clone(),
    };
    if args.robust_var {
        test_var = test_var.map(|v| brume_compare::robust_variance(&v, test.size.0, test.size.1));
    }
    let sizes = [Some(test.size), Some(reference.size), ref_var.as_ref().map(|v| v.size)];
    if sizes.iter().flatten().any(|s| *s != test.size) {
        eprintln!(
            "brume: error: image sizes differ: {} is {}x{}, {} is {}x{}{}",
            args.test.display(),
            test.size.0,
            test.size.1,
            args.reference.display(),
            reference.size.0,
            reference.size.1,
            ref_var
                .as_ref()
                .map_or(String::new(), |v| format!(", variance is {}x{}", v.size.0, v.size.1))
        );
        return Ok(ExitCode::from(2));
    }
    let cmp = compare_images(
        test.size,
        &test.rgb,
        &reference.rgb,
        test_var.as_deref(),
        ref_var.as_ref().map(|v| v.rgb.as_slice()),
        args.alpha,
    );
    if let Some(diff) = &diff {
        write_diff(diff, &cmp)?;
    }
    let pass = cmp.z_test.as_ref().is_none_or(brume_compare::ZTest::pass);
    if args.json {
        out!("{}", to_json(args, &cmp));
    } else {
        print_text(args, &cmp);
    }
    Ok(if args.require_pass && !pass {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}

fn to_json(args: &CompareArgs, cmp: &Comparison) -> serde_json::Value {
    let names = ["R", "G", "B"];
    let channels: serde_json::Map<String, serde_json::Value> = names
        .iter()
        .zip(&cmp.channels)
        .map(|(n, m)| (n.to_string(), metrics_json(m)))
        .collect();
    let z = cmp.z_test.as_ref().map(|zt| {
        serde_json::json!({
            "alpha": args.alpha, "n": zt.n, "z_crit": zt.z_crit, "failures": zt.failures, "beyond_3_sigma": zt.beyond_3,
            "mean_z2": zt.mean_z2, "mean_z": zt.mean_z, "pass": zt.pass(), "worst": worst_pixels(cmp, 5),
        })
    });
    serde_json::json!({
        "test": args.test.display().to_string(), "reference": args.reference.display().to_string(),
        "width": cmp.size.0, "height": cmp.size.1,
        "overall": metrics_json(&cmp.overall), "channels": channels,
        "nonfinite_test": cmp.nonfinite_test, "nonfinite_reference": cmp.nonfinite_ref,
        "z_test": z,
    })
}

fn worst_pixels(cmp: &Comparison, n: usize) -> Vec<serde_json::Value> {
    let mut idx: Vec<usize> = (0..cmp.z.len()).filter(|&i| cmp.z[i].is_finite()).collect();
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

fn print_text(args: &CompareArgs, cmp: &Comparison) {
    out!(
        "{} vs {} ({}x{})",
        args.test.display(),
        args.reference.display(),
        cmp.size.0,
        cmp.size.1
    );
    out!(
        "{:<8} {:>12} {:>12} {:>12} {:>12}",
        "channel",
        "RMSE",
        "relMSE",
        "MAE",
        "mean ratio"
    );
    for (name, m) in ["R", "G", "B", "all"]
        .iter()
        .zip(cmp.channels.iter().chain(std::iter::once(&cmp.overall)))
    {
        out!(
            "{name:<8} {:>12.4e} {:>12.4e} {:>12.4e} {:>12.6}",
            m.rmse,
            m.rel_mse,
            m.mae,
            m.mean_ratio
        );
    }
    out!("non-finite pixels: test {}, reference {}", cmp.nonfinite_test, cmp.nonfinite_ref);
    match &cmp.z_test {
        None => out!("z-test: not run (no --var)"),
        Some(zt) => {
            out!(
                "z-test (Sidak, alpha {}): {} — {} of {} values beyond |z| {:.2}; {} beyond 3; mean z^2 {:.3}; image-mean z {:.2} (limit {})",
                args.alpha,
                if zt.pass() { "PASS" } else { "FAIL" },
                zt.failures,
                zt.n,
                zt.z_crit,
                zt.beyond_3,
                zt.mean_z2,
                zt.mean_z,
                brume_compare::stats::MEAN_Z_CRIT
            );
            for w in worst_pixels(cmp, 5) {
                out!("  worst: {w}");
            }
        }
    }
}

fn write_diff(output: &brume_exr::OutputFile, cmp: &Comparison) -> Result<()> {
    let path = output.path();
    let scale = cmp.z_test.as_ref().map_or(0.1, |zt| zt.z_crit);
    let rgb: Vec<[f32; 3]> = cmp
        .z
        .chunks(3)
        .map(|z| {
            let m = z
                .iter()
                .copied()
                .filter(|v| v.is_finite())
                .fold(0.0f64, |acc, v| if v.abs() > acc.abs() { v } else { acc });
            if z.iter().any(|v| !v.is_finite()) {
                return [f32::NAN; 3];
            }
            let v = (m / scale).clamp(-1.0, 1.0) as f32;
            [v.max(0.0), 0.1 * (1.0 - v.abs()), (-v).max(0.0)]
        })
        .collect();
    let bytes =
        brume_exr::encode_png_preview(path, cmp.size.0, cmp.size.1, &rgb, 0.0).with_context(|| format!("writing {}", path.display()))?;
    output.write(&bytes).with_context(|| format!("writing {}", path.display()))
}
