//! `brume render`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::memory::{self, PeakSampler};

use anyhow::{Context, Result, bail};
use brume_render::{Integrator, RayMarch, RenderOutput, VolPath, render};
use brume_scene::IntegratorKind;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

/// Arguments of `brume render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// The scene file (.toml or .json).
    pub scene: PathBuf,
    /// Output EXR (overrides the scene's film.output; default: the scene's name with .exr).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Samples per pixel (overrides film.spp).
    #[arg(long)]
    pub spp: Option<u32>,
    /// Seed of the random streams (overrides film.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads (default: all cores). The image does not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Also write a tone-mapped sRGB PNG preview here.
    #[arg(long)]
    pub preview: Option<PathBuf>,
    /// Exposure of the preview in stops.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub exposure: f32,
    /// Override the integrator's max_depth (Mitsuba's convention: 1 = emission seen directly).
    #[arg(long)]
    pub max_depth: Option<u32>,
    /// Override the integrator kind: volpath or raymarch.
    #[arg(long, value_parser = ["volpath", "raymarch"])]
    pub integrator: Option<String>,
    /// Override the ray marcher's step, in voxels.
    #[arg(long)]
    pub step: Option<f64>,
    /// Also write the per-pixel variance of the mean as channels variance.R/G/B.
    #[arg(long)]
    pub variance: bool,
    /// Print the statistics line as one JSON object on stdout too, with memory figures
    /// (peak RssAnon while loading and while rendering, sampled every 5 ms; Linux only).
    #[arg(long)]
    pub stats_json: bool,
}

/// Runs `brume render`.
pub fn run(args: &RenderArgs) -> Result<()> {
    let t_start = Instant::now();
    // Memory is measured only when the statistics are asked for (the sampler polls /proc).
    let start_kb = args.stats_json.then(|| memory::status_kb("RssAnon")).flatten();
    let load_memory = args.stats_json.then(PeakSampler::start);
    let desc = brume_scene::load_scene(&args.scene)?;
    let built = brume_scene::build::build_scene(&desc)?;
    for w in &built.warnings {
        eprintln!("brume: warning: {w}");
    }
    let mut settings = built.settings;
    if let Some(spp) = args.spp {
        if spp == 0 {
            bail!("--spp must be at least 1");
        }
        settings.spp = spp;
    }
    if let Some(seed) = args.seed {
        settings.seed = seed;
    }
    let max_depth = args.max_depth.unwrap_or(built.integrator.max_depth);
    if max_depth == 0 {
        bail!("--max-depth must be at least 1");
    }
    let kind = match args.integrator.as_deref() {
        Some("raymarch") => IntegratorKind::RayMarch,
        Some(_) => IntegratorKind::VolPath,
        None => built.integrator.kind,
    };
    let step = args.step.unwrap_or(built.integrator.step);
    if !(step > 0.0 && step.is_finite()) {
        bail!("--step must be a positive number of voxels");
    }
    let integrator: Box<dyn Integrator> = match kind {
        IntegratorKind::VolPath => Box::new(VolPath::new(max_depth)),
        IntegratorKind::RayMarch => Box::new(RayMarch {
            step,
            max_depth: max_depth.min(2),
        }),
    };
    let output = args
        .output
        .clone()
        .or(built.output.clone())
        .unwrap_or_else(|| args.scene.with_extension("exr"));

    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(n) = args.threads {
        if n == 0 {
            bail!("--threads must be at least 1");
        }
        pool = pool.num_threads(n);
    }
    let pool = pool.build().context("starting the worker threads")?;

    let total = u64::from(settings.width) * u64::from(settings.height) * u64::from(settings.spp);
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {wide_bar} {percent:>3}% ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let load_seconds = t_start.elapsed().as_secs_f64();
    let load_peak_kb = load_memory.and_then(PeakSampler::stop);
    let render_memory = args.stats_json.then(PeakSampler::start);
    let t_render = Instant::now();
    let out: RenderOutput = pool.install(|| render(&built.scene, integrator.as_ref(), &settings, &|n| bar.inc(n)));
    let render_seconds = t_render.elapsed().as_secs_f64();
    let render_peak_kb = render_memory.and_then(PeakSampler::stop);
    bar.finish_and_clear();

    write_outputs(&out, &output, args.preview.as_deref(), args.exposure, args.variance)?;
    let s = &out.stats;
    eprintln!(
        "brume: {} ({}x{}, {} spp): load {:.2} s, render {:.2} s, {:.2} Msamples/s; real collisions {}, null {} ({:.2} per real), shadow rays {}, non-finite samples {}, non-finite voxels {}",
        output.display(),
        settings.width,
        settings.height,
        settings.spp,
        load_seconds,
        render_seconds,
        total as f64 / render_seconds.max(1e-9) / 1e6,
        s.real_collisions,
        s.null_collisions,
        s.null_per_real(),
        s.shadow_rays,
        s.nonfinite_samples,
        s.nonfinite_voxels,
    );
    if s.nonfinite_samples > 0 {
        eprintln!(
            "brume: warning: {} of {total} samples were dropped (counted as zero): their radiance was NaN or infinite, an overflow of 32-bit floats (emission, light or density values too large); the image is darker there",
            s.nonfinite_samples
        );
    }
    if args.stats_json {
        // Shared grids counted once.
        let (grid_bytes, voxel_bytes) = (built.grids.grid_bytes, built.grids.leaf_voxel_bytes);
        let json = serde_json::json!({
            "output": output.display().to_string(),
            "width": settings.width, "height": settings.height, "spp": settings.spp, "seed": settings.seed,
            "integrator": match kind { IntegratorKind::VolPath => "volpath", IntegratorKind::RayMarch => "raymarch" },
            "max_depth": max_depth, "step": step,
            "load_seconds": load_seconds, "render_seconds": render_seconds,
            "real_collisions": s.real_collisions, "null_collisions": s.null_collisions,
            "minorant_accepts": s.minorant_accepts, "delta_lookups": s.delta_lookups(),
            "shadow_rays": s.shadow_rays, "shadow_collisions": s.shadow_collisions,
            "nonfinite_samples": s.nonfinite_samples, "nonfinite_voxels": s.nonfinite_voxels,
            "grid_bytes": grid_bytes, "leaf_voxel_bytes": voxel_bytes, "film_bytes": out.film_bytes(),
            "rss_anon_start_kb": start_kb, "rss_anon_peak_load_kb": load_peak_kb, "rss_anon_peak_render_kb": render_peak_kb,
            "vm_hwm_kb": memory::status_kb("VmHWM"),
        });
        println!("{json}");
    }
    Ok(())
}

fn write_outputs(out: &RenderOutput, output: &Path, preview: Option<&Path>, exposure: f32, variance: bool) -> Result<()> {
    let (w, h) = (out.width as usize, out.height as usize);
    let var: Vec<Vec<f32>> = if variance {
        (0..3).map(|c| out.variance.iter().map(|v| v[c]).collect()).collect()
    } else {
        Vec::new()
    };
    let extra: Vec<(&str, &[f32])> = if variance {
        vec![
            ("variance.R", var[0].as_slice()),
            ("variance.G", var[1].as_slice()),
            ("variance.B", var[2].as_slice()),
        ]
    } else {
        Vec::new()
    };
    brume_exr::write_exr(output, w, h, &out.rgba, &extra).with_context(|| format!("writing {}", output.display()))?;
    if let Some(png) = preview {
        let rgb: Vec<[f32; 3]> = out.rgba.iter().map(|p| [p[0], p[1], p[2]]).collect();
        brume_exr::write_png_preview(png, w, h, &rgb, exposure).with_context(|| format!("writing {}", png.display()))?;
    }
    Ok(())
}
