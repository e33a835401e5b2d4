//! `adaptive-vs-uniform`: adaptive sampling against uniform sampling at equal total samples
//! (the adaptive render's image samples plus its pilot), both against a reference, in one
//! run. Prints one line per method: spp, samples, render seconds, relMSE.
//!
//! ```sh
//! cargo run --release -p brume-benches --bin adaptive-vs-uniform -- ../shared/scenes/cloud_sun.toml \
//!     --ref ../shared/refs/cloud_sun.exr --threshold 0.02 --min-spp 16 --cap 1024
//! ```

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use brume_render::{Adaptive, RenderControls, RenderOutput, VolPath, render, render_with};
use clap::Parser;

#[derive(Debug, Parser)]
#[command(about = "Adaptive against uniform sampling at equal total samples.")]
struct Args {
    /// The scene.
    scene: PathBuf,
    /// The reference image.
    #[arg(long = "ref")]
    reference: PathBuf,
    /// Relative standard error target.
    #[arg(long, default_value_t = 0.02)]
    threshold: f64,
    /// Pilot samples per pixel (and the fewest a pixel gets).
    #[arg(long, default_value_t = 16)]
    min_spp: u32,
    /// The spp cap.
    #[arg(long, default_value_t = 1024)]
    cap: u32,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

fn rel_mse(out: &RenderOutput, reference: &[[f32; 3]]) -> f64 {
    let a: Vec<f64> = out.rgba.iter().flat_map(|p| [p[0], p[1], p[2]]).map(f64::from).collect();
    let b: Vec<f64> = reference.iter().flat_map(|p| *p).map(f64::from).collect();
    brume_compare::stats::rel_mse(&a, &b)
}

fn main() -> Result<()> {
    let args = Args::parse();
    let reference = brume_exr::read_exr(&args.reference)?.rgb()?;
    let desc = brume_scene::load_scene(&args.scene)?;
    let built = brume_scene::build::build_scene(&desc)?;
    let integrator = VolPath::new(built.integrator.max_depth);
    let mut settings = built.settings;
    settings.seed = args.seed;
    settings.spp = args.cap;
    let pixels = u64::from(settings.width) * u64::from(settings.height);
    let controls = RenderControls {
        adaptive: Some(Adaptive {
            threshold: args.threshold,
            min_spp: args.min_spp,
        }),
        ..RenderControls::default()
    };
    let t = Instant::now();
    let adaptive = render_with(&built.scene, &integrator, &settings, &controls, &|_| {});
    let adaptive_s = t.elapsed().as_secs_f64();
    let map = adaptive.spp_map.clone().unwrap_or_default();
    let image_samples: u64 = map.iter().map(|&n| u64::from(n)).sum();
    let total = image_samples + pixels * u64::from(args.min_spp);
    let uniform_spp = u32::try_from((total as f64 / pixels as f64).round() as u64)?.max(1);
    settings.spp = uniform_spp;
    let t = Instant::now();
    let uniform = render(&built.scene, &integrator, &settings, &|_| {});
    let uniform_s = t.elapsed().as_secs_f64();
    let (min, max) = (map.iter().min().copied().unwrap_or(0), map.iter().max().copied().unwrap_or(0));
    println!(
        "adaptive: threshold {}, spp {min}..{max} (mean {:.1} + {} pilot), {total} samples, {adaptive_s:.2} s, relMSE {:.4e}",
        args.threshold,
        image_samples as f64 / pixels as f64,
        args.min_spp,
        rel_mse(&adaptive, &reference)
    );
    println!(
        "uniform:  spp {uniform_spp}, {} samples, {uniform_s:.2} s, relMSE {:.4e}",
        u64::from(uniform_spp) * pixels,
        rel_mse(&uniform, &reference)
    );
    Ok(())
}
