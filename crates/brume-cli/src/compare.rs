//! `brume compare TEST.exr REF.exr`: error metrics and the per-pixel z-test.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use brume_compare::report::{self, TestVariance, VARIANCE_CHANNELS};
use brume_compare::{Comparison, compare_images};
use brume_exr::ExrHeader;
use clap::Args;

use crate::budget::Budget;

/// Arguments of `brume compare`.
#[derive(Debug, Args)]
pub struct CompareArgs {
    /// The image under test.
    pub test: PathBuf,
    /// The reference image (mean).
    pub reference: PathBuf,
    /// Per-pixel variance of the reference's mean: enables the z-test. Read from the file's
    /// variance.R/G/B channels if it has them (a `brume render --variance` output), else
    /// from its RGB (e.g. a Mitsuba reference's NAME.var.exr). Must be finite and >= 0.
    #[arg(long = "var")]
    pub ref_var: Option<PathBuf>,
    /// Per-pixel variance of the test's mean (variance.R/G/B channels if present, else RGB).
    /// Default: the test file's variance.R/G/B channels (written by `brume render
    /// --variance`) if present, else none: the test is taken as noise-free, which the
    /// report says, and which --require-pass refuses to judge without --test-noise-free.
    #[arg(long)]
    pub test_var: Option<PathBuf>,
    /// The test image is converged (e.g. a high-spp render): take its variance as zero,
    /// ignoring any variance.R/G/B channels, and let --require-pass judge it so.
    #[arg(long, conflicts_with = "test_var")]
    pub test_noise_free: bool,
    /// Family-wise significance level of the Sidak-corrected z-test, in (0, 1).
    #[arg(long, default_value_t = 0.01, value_parser = parse_alpha)]
    pub alpha: f64,
    /// Write a false-colour difference image, a .png (red: test brighter, blue: darker;
    /// scaled to the critical z with variances, to 10% relative difference without). Never
    /// one of the images compared.
    #[arg(long)]
    pub diff: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Exit with status 3 unless the z-test passes with no non-finite value in either image
    /// (needs --var, and a test variance or --test-noise-free).
    #[arg(long)]
    pub require_pass: bool,
    /// Raise each test variance to at least its 3x3 neighbourhood mean (for renders of a
    /// few hundred spp, whose rare events have no sample variance yet).
    #[arg(long)]
    pub robust_var: bool,
    /// Most memory the comparison may take (e.g. 512M, 8G), checked against the images'
    /// headers before any pixel is decoded. Default: half of physical memory.
    #[arg(long, value_name = "SIZE")]
    pub max_memory: Option<String>,
}

/// `--alpha`: a probability strictly between 0 and 1 (0 would pass everything, 1 fail
/// everything, and NaN compare false with every z).
fn parse_alpha(text: &str) -> Result<f64, String> {
    let alpha: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("expected a number in (0, 1), got {text:?}"))?;
    if alpha > 0.0 && alpha < 1.0 {
        Ok(alpha)
    } else {
        Err(format!("the significance level must be in (0, 1), got {text}"))
    }
}

/// Bytes per pixel the comparison holds besides the decoded files: the RGB and variance
/// planes kept from each file (4 x 12), a robust variance (12), `compare_images`'s f64
/// copies and z values (~170), the difference image (~20), rounded up.
const COMPARE_BYTES_PER_PIXEL: u64 = 256;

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

fn load(path: &Path, budget: &Budget) -> Result<Loaded> {
    let img = brume_exr::read_exr_limited(path, budget.bytes).with_context(|| format!("reading {}", path.display()))?;
    let rgb = img.rgb().with_context(|| format!("reading {}", path.display()))?;
    let variance = match VARIANCE_CHANNELS.map(|name| img.channel(name)) {
        [Some(r), Some(g), Some(b)] => Some(r.iter().zip(g).zip(b).map(|((r, g), b)| [*r, *g, *b]).collect()),
        _ => None,
    };
    Ok(Loaded {
        size: (img.width, img.height),
        rgb,
        variance,
    })
}

/// Loads a variance image: its `variance.R/G/B` channels when it has them (a render written by
/// `brume render --variance`), else its RGB (a Mitsuba reference's `NAME.var.exr`). Returns
/// the variance and the names of the channels it came from.
fn load_variance(path: &Path, budget: &Budget) -> Result<(Vec<[f32; 3]>, [&'static str; 3])> {
    let img = load(path, budget)?;
    Ok(match img.variance {
        Some(v) => (v, VARIANCE_CHANNELS),
        None => (img.rgb, ["R", "G", "B"]),
    })
}

/// A variance must be finite and at least 0 wherever its image (`paired`) is finite
/// ([`report::check_variance`]).
fn check_variance(path: &Path, names: [&str; 3], var: &[[f32; 3]], paired: &[[f32; 3]], width: usize) -> Result<()> {
    report::check_variance(&path.display().to_string(), names, var, paired, width).map_err(anyhow::Error::msg)
}

/// How the text report describes where the test's own variance comes from.
fn describe(test_variance: TestVariance, args: &CompareArgs) -> String {
    match test_variance {
        TestVariance::Channels => format!("the variance.R/G/B channels of {}", args.test.display()),
        TestVariance::File => format!("{} (--test-var)", args.test_var.as_deref().unwrap_or(Path::new("")).display()),
        TestVariance::NoiseFree => "none (--test-noise-free: the test is taken as converged)".to_owned(),
        TestVariance::None => "none (assumed noise-free; with --require-pass give --test-var or --test-noise-free)".to_owned(),
    }
}

/// Runs `brume compare`: exit 0 when compared, 3 when the comparison fails with
/// `--require-pass`, 2 on a size mismatch, 1 (via `Err`) on unreadable or refused input.
///
/// Every header is read first (sizes, channels, the memory the decodes need), so a size
/// mismatch, a missing variance under `--require-pass` or a file over `--max-memory` is
/// reported before any pixel is decoded.
pub fn run(args: &CompareArgs) -> Result<ExitCode> {
    let budget = Budget::from_flag(args.max_memory.as_deref()).map_err(anyhow::Error::msg)?;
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
    if args.require_pass && args.ref_var.is_none() {
        bail!("--require-pass needs the reference's variance (--var REF.var.exr): without it there is no z-test to pass");
    }
    // Each header, checked against the budget at once: a file whose header claims more than
    // the budget is refused as such, whatever else is wrong.
    let header = |path: &Path| -> Result<ExrHeader> {
        let h = brume_exr::read_exr_header(path).with_context(|| format!("reading {}", path.display()))?;
        let what = format!(
            "{}: decoding its {}x{} data window ({} channels)",
            path.display(),
            h.width,
            h.height,
            h.channels.len()
        );
        budget.check(&what, Some(h.decode_bytes)).map_err(anyhow::Error::msg)?;
        Ok(h)
    };
    let test_header = header(&args.test)?;
    let ref_header = header(&args.reference)?;
    let ref_var_header = args.ref_var.as_deref().map(header).transpose()?;
    let test_var_header = args.test_var.as_deref().map(header).transpose()?;

    let size_of = |h: &ExrHeader| (h.width, h.height);
    let test_size = size_of(&test_header);
    let others = [
        Some(size_of(&ref_header)),
        ref_var_header.as_ref().map(size_of),
        test_var_header.as_ref().map(size_of),
    ];
    if others.iter().flatten().any(|s| *s != test_size) {
        let message = report::size_mismatch(
            &args.test.display().to_string(),
            test_size,
            &args.reference.display().to_string(),
            size_of(&ref_header),
            others[1],
            others[2],
        );
        eprintln!("brume: error: {message}");
        return Ok(ExitCode::from(2));
    }

    let test_variance = if args.test_noise_free {
        TestVariance::NoiseFree
    } else if args.test_var.is_some() {
        TestVariance::File
    } else if VARIANCE_CHANNELS.iter().all(|name| test_header.has_channel(name)) {
        TestVariance::Channels
    } else {
        TestVariance::None
    };
    if args.require_pass && test_variance == TestVariance::None {
        bail!(
            "{}: the test image has no variance (no variance.R/G/B channels, no --test-var), so the z-test would take its noise as zero; --require-pass refuses to judge it: give --test-var FILE, or --test-noise-free if the test is converged",
            args.test.display()
        );
    }

    // Memory: every decode plus the comparison's working set, as if all were held at once
    // (an upper bound).
    let mut total = Some(0u64);
    let headers = [
        Some(&test_header),
        Some(&ref_header),
        ref_var_header.as_ref(),
        test_var_header.as_ref(),
    ];
    for h in headers.into_iter().flatten() {
        total = total.and_then(|t| t.checked_add(h.decode_bytes));
    }
    let pixels = (test_size.0 as u64).checked_mul(test_size.1 as u64);
    total = total
        .zip(pixels.and_then(|p| p.checked_mul(COMPARE_BYTES_PER_PIXEL)))
        .and_then(|(a, b)| a.checked_add(b));
    budget
        .check(&format!("comparing {}x{} images", test_size.0, test_size.1), total)
        .map_err(anyhow::Error::msg)?;

    let mut test = load(&args.test, &budget)?;
    let reference = load(&args.reference, &budget)?;
    let width = test.size.0;
    let ref_var = match &args.ref_var {
        Some(p) => {
            let (var, names) = load_variance(p, &budget)?;
            check_variance(p, names, &var, &reference.rgb, width)?;
            Some(var)
        }
        None => None,
    };
    let mut test_var = match test_variance {
        TestVariance::File => {
            let path = args.test_var.as_deref().unwrap_or(Path::new(""));
            let (var, names) = load_variance(path, &budget)?;
            check_variance(path, names, &var, &test.rgb, width)?;
            Some(var)
        }
        TestVariance::Channels => {
            let var = test.variance.take();
            if let Some(v) = &var {
                check_variance(&args.test, VARIANCE_CHANNELS, v, &test.rgb, width)?;
            }
            var
        }
        TestVariance::NoiseFree | TestVariance::None => None,
    };
    // Sizes were checked from the headers; the decoded images must agree with them.
    let decoded_sizes = [Some(test.size), Some(reference.size)];
    if decoded_sizes.iter().flatten().any(|s| *s != test_size) {
        bail!("{}: the decoded image size differs from its header", args.test.display());
    }
    if args.robust_var {
        test_var = test_var.map(|v| brume_compare::robust_variance(&v, test.size.0, test.size.1));
    }
    let cmp = compare_images(
        test.size,
        &test.rgb,
        &reference.rgb,
        test_var.as_deref(),
        ref_var.as_deref(),
        args.alpha,
    );
    if let Some(diff) = &diff {
        write_diff(diff, &cmp)?;
    }
    if args.json {
        out!("{}", to_json(args, &cmp, test_variance));
    } else {
        print_text(args, &cmp, test_variance);
    }
    Ok(if args.require_pass && !cmp.pass() {
        ExitCode::from(3)
    } else {
        ExitCode::SUCCESS
    })
}

fn to_json(args: &CompareArgs, cmp: &Comparison, test_variance: TestVariance) -> serde_json::Value {
    report::to_json(
        &args.test.display().to_string(),
        &args.reference.display().to_string(),
        args.alpha,
        cmp,
        test_variance,
    )
}

fn print_text(args: &CompareArgs, cmp: &Comparison, test_variance: TestVariance) {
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
    let per_channel = |c: &[usize; 3]| format!("R {}, G {}, B {}", c[0], c[1], c[2]);
    out!(
        "metrics and z-test over {} of {} pixels (pixels with a non-finite value in either image are left out)",
        cmp.compared_pixels,
        cmp.size.0 * cmp.size.1
    );
    out!(
        "non-finite pixels: test {} ({}), reference {} ({})",
        cmp.nonfinite_test,
        per_channel(&cmp.nonfinite_test_values),
        cmp.nonfinite_ref,
        per_channel(&cmp.nonfinite_ref_values)
    );
    out!("test variance: {}", describe(test_variance, args));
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
            for w in report::worst_pixels(cmp, 5) {
                out!("  worst: {w}");
            }
            let failures = cmp.failures();
            if failures.is_empty() {
                out!("result: PASS");
            } else {
                out!("result: FAIL — {}", failures.join("; "));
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
