//! Denoising with Intel Open Image Denoise: `brume render --denoise` and `brume denoise`.
//! OIDN is a C library, reached through the `brume-oidn` crate in builds with the cargo
//! feature `oidn`; the default build has neither and refuses both with a clear message.

use anyhow::Result;
use anyhow::bail;
use brume_render::RenderOutput;

use crate::controls::Controls;

/// Refuses `--denoise` in a build without OIDN, before any work.
pub fn check_available(controls: &Controls) -> Result<()> {
    #[cfg(not(feature = "oidn"))]
    if controls.denoise {
        bail!(
            "--denoise needs a brume built with Open Image Denoise: `cargo build --release -p brume-cli --features oidn` (tools/setup.sh --oidn installs the library)"
        );
    }
    let _ = controls;
    Ok(())
}

/// Replaces the beauty of `out` by its denoised image (albedo and normal AOVs as auxiliary
/// inputs) and keeps the noisy one as the layer `noisy.R/G/B/A` in `extra`. Returns the
/// denoiser's time in seconds.
#[cfg(not(feature = "oidn"))]
pub fn denoise_render(out: &mut RenderOutput, extra: &mut Vec<(String, Vec<f32>)>) -> Result<f64> {
    let _ = (out, extra);
    bail!("--denoise needs a brume built with Open Image Denoise (--features oidn)")
}

/// The RGB planes `layer.{a, b, c}` of `channels`, interleaved, if all three are there.
#[cfg(feature = "oidn")]
fn triple(get: impl Fn(&str) -> Option<Vec<f32>>, names: [&str; 3]) -> Option<Vec<[f32; 3]>> {
    let [a, b, c] = names.map(&get);
    let (a, b, c) = (a?, b?, c?);
    Some(a.iter().zip(&b).zip(&c).map(|((x, y), z)| [*x, *y, *z]).collect())
}

#[cfg(feature = "oidn")]
pub fn denoise_render(out: &mut RenderOutput, extra: &mut Vec<(String, Vec<f32>)>) -> Result<f64> {
    let get = |name: &str| out.aovs.channel(name).map(<[f32]>::to_vec);
    let albedo = triple(get, ["albedo.R", "albedo.G", "albedo.B"]);
    let normal = triple(get, ["normal.X", "normal.Y", "normal.Z"]);
    let color: Vec<[f32; 3]> = out.rgba.iter().map(|p| [p[0], p[1], p[2]]).collect();
    let started = std::time::Instant::now();
    let denoised = brume_oidn::denoise(&brume_oidn::Images {
        width: out.width as usize,
        height: out.height as usize,
        color: &color,
        albedo: albedo.as_deref(),
        normal: normal.as_deref(),
    })?;
    let seconds = started.elapsed().as_secs_f64();
    for (c, name) in ["noisy.R", "noisy.G", "noisy.B", "noisy.A"].into_iter().enumerate() {
        extra.push((name.to_owned(), out.rgba.iter().map(|p| p[c]).collect()));
    }
    for (p, d) in out.rgba.iter_mut().zip(&denoised) {
        p[..3].copy_from_slice(d);
    }
    Ok(seconds)
}

/// `brume denoise`.
#[derive(Debug, clap::Args)]
pub struct DenoiseArgs {
    /// A Brume render (.exr): R, G, B (and A), with the albedo.R/G/B and normal.X/Y/Z layers
    /// used as auxiliary images where present (`film.aovs = ["albedo", "normal"]`).
    pub input: std::path::PathBuf,
    /// The denoised EXR: every channel of the input, R/G/B denoised, the input's R/G/B/A as
    /// noisy.R/G/B/A.
    #[arg(short, long)]
    pub output: std::path::PathBuf,
    /// Most memory the input may take once decoded, e.g. 2G (default: half of physical memory).
    #[arg(long, value_name = "SIZE")]
    pub max_memory: Option<String>,
}

/// Runs `brume denoise` (a build without OIDN refuses).
#[cfg(not(feature = "oidn"))]
pub fn run_denoise(args: &DenoiseArgs) -> Result<()> {
    let _ = args;
    bail!(
        "`brume denoise` needs a brume built with Open Image Denoise: `cargo build --release -p brume-cli --features oidn` (tools/setup.sh --oidn installs the library)"
    )
}

/// Runs `brume denoise`.
#[cfg(feature = "oidn")]
pub fn run_denoise(args: &DenoiseArgs) -> Result<()> {
    use anyhow::Context;
    let budget = crate::budget::Budget::from_flag(args.max_memory.as_deref()).map_err(anyhow::Error::msg)?;
    let inputs = brume_exr::Inputs::new([&args.input]);
    let output = brume_exr::OutputFile::check(&args.output, brume_exr::OutputFormat::Exr, &inputs).context("-o")?;
    let image = brume_exr::read_exr_limited(&args.input, budget.bytes).with_context(|| format!("reading {}", args.input.display()))?;
    let get = |name: &str| image.channel(name).map(<[f32]>::to_vec);
    let color = image.rgb()?;
    let albedo = triple(get, ["albedo.R", "albedo.G", "albedo.B"]);
    let normal = triple(get, ["normal.X", "normal.Y", "normal.Z"]);
    if normal.is_some() && albedo.is_none() {
        bail!(
            "{}: has normal.X/Y/Z but no albedo.R/G/B (Open Image Denoise needs the albedo with the normal)",
            args.input.display()
        );
    }
    let started = std::time::Instant::now();
    let denoised = brume_oidn::denoise(&brume_oidn::Images {
        width: image.width,
        height: image.height,
        color: &color,
        albedo: albedo.as_deref(),
        normal: normal.as_deref(),
    })
    .with_context(|| format!("denoising {}", args.input.display()))?;
    let seconds = started.elapsed().as_secs_f64();
    let alpha = image.channel("A").map_or_else(|| vec![1.0; color.len()], <[f32]>::to_vec);
    let rgba: Vec<[f32; 4]> = denoised.iter().zip(&alpha).map(|(d, a)| [d[0], d[1], d[2], *a]).collect();
    let mut extra: Vec<(String, Vec<f32>)> = image
        .channels
        .iter()
        .filter(|c| !["R", "G", "B", "A"].contains(&c.name.as_str()) && !c.name.starts_with("noisy."))
        .map(|c| (c.name.clone(), c.data.clone()))
        .collect();
    for (c, name) in ["noisy.R", "noisy.G", "noisy.B"].into_iter().enumerate() {
        extra.push((name.to_owned(), color.iter().map(|p| p[c]).collect()));
    }
    extra.push(("noisy.A".to_owned(), alpha));
    let named: Vec<(&str, &[f32])> = extra.iter().map(|(n, p)| (n.as_str(), p.as_slice())).collect();
    let bytes = brume_exr::encode_exr(output.path(), image.width, image.height, &rgba, &named)?;
    output
        .write(&bytes)
        .with_context(|| format!("writing {}", output.path().display()))?;
    eprintln!(
        "brume: {} ({}x{}, auxiliary: {}): denoised in {seconds:.3} s",
        output.path().display(),
        image.width,
        image.height,
        match (albedo.is_some(), normal.is_some()) {
            (true, true) => "albedo, normal",
            (true, false) => "albedo",
            _ => "none",
        }
    );
    Ok(())
}
