//! `brume render`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::budget::Budget;
use crate::controls::{ControlArgs, Controls};
use crate::memory::{self, PeakSampler};

use anyhow::{Context, Result, anyhow, bail};
use brume_exr::{Inputs, OutputFile, OutputFormat};
use brume_render::{Integrator, Progressive, RayMarch, RenderControls, RenderOutput, VolPath, render_with};
use brume_scene::{IntegratorDesc, IntegratorKind, SceneDesc};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

/// Arguments of `brume render`.
#[derive(Clone, Debug, Args)]
pub struct RenderArgs {
    /// The scene file (.toml or .json); with --resume, the checkpoint's by default.
    #[arg(required_unless_present = "resume")]
    pub scene: Option<PathBuf>,
    /// Output EXR, named .exr (overrides the scene's film.output; default: the scene's name
    /// with .exr). Never an input of the run, a folder or a device; a symbolic link is
    /// written through to its target.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Let the scene's film.output write outside the scene's folder (an absolute path,
    /// `..`, or a symbolic link leading out); -o never needs it.
    #[arg(long)]
    pub allow_output_outside: bool,
    /// Samples per pixel (overrides film.spp).
    #[arg(long)]
    pub spp: Option<u32>,
    /// Seed of the random streams (overrides film.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads, at least 1 (default: all cores; more than 4 per core is capped with
    /// a warning). The image does not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Also write a tone-mapped sRGB PNG preview here (named .png).
    #[arg(long)]
    pub preview: Option<PathBuf>,
    /// Exposure of the preview in stops (finite).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub exposure: f32,
    /// Override the integrator's max_depth (Mitsuba's convention: 1 = emission seen
    /// directly, 2 = single scattering; -1 = unlimited, as in the scene file).
    #[arg(long, allow_negative_numbers = true)]
    pub max_depth: Option<i64>,
    /// Override the integrator kind: volpath or raymarch.
    #[arg(long, value_parser = ["volpath", "raymarch"])]
    pub integrator: Option<String>,
    /// Override the ray marcher's step, in voxels.
    #[arg(long)]
    pub step: Option<f64>,
    /// Also write the per-pixel variance of the mean as channels variance.R/G/B.
    #[arg(long)]
    pub variance: bool,
    /// Most memory the film may take, e.g. 512M or 8G (default: half of physical memory);
    /// a larger film is refused before anything is loaded.
    #[arg(long, value_name = "SIZE")]
    pub max_memory: Option<String>,
    /// Print the statistics line as one JSON object on stdout too, with memory figures
    /// (peak RssAnon while loading and while rendering, sampled every 5 ms; Linux only).
    #[arg(long)]
    pub stats_json: bool,
    // ---- Animation (issue 14) ----
    /// Frame sequences: --frame, --frames, --keep-going.
    #[command(flatten)]
    pub animation: crate::frames::FrameArgs,
    /// Farm and checkpoint flags (issues 15 and 16).
    #[command(flatten)]
    pub farm: crate::farm::FarmArgs,
    /// Render controls: AOVs, adaptive sampling, progressive output, denoising.
    #[command(flatten)]
    pub controls: ControlArgs,
}

impl RenderArgs {
    /// The scene file (empty before `farm::resume_args` filled it in for --resume).
    fn scene_path(&self) -> &Path {
        self.scene.as_deref().unwrap_or(Path::new(""))
    }
}

/// Bytes a pixel costs at the peak of a render and its writes: brume-render's
/// film (RGBA and variance, f32), under 1 for its tile lists, then while the EXR is encoded
/// its copy of every channel (4 bytes a sample) and the encoded file in a growing buffer
/// (up to twice the raw size); `--variance` adds three channels and the planes split out
/// for them. The PNG preview is encoded after the EXR's buffers are freed and needs less.
fn film_bytes_per_pixel(variance: bool, controls: &Controls) -> u64 {
    const FILM: u64 = 16 + 12 + 1;
    // AOV planes and spp (4 bytes a channel in the film, split out again for the EXR).
    let aov_channels = controls.channels_per_pixel(variance);
    let channels: u64 = 4 + aov_channels;
    let split = 4 * aov_channels;
    FILM + split + 4 * aov_channels + 3 * 4 * channels
}

/// Threads per core above which `--threads` is capped (more only adds scheduling cost).
const MAX_THREADS_PER_CORE: usize = 4;

/// The flags' values, checked before anything is loaded.
pub(crate) struct Flags {
    budget: Budget,
    max_depth: Option<u32>,
    threads: Option<usize>,
}

fn check_flags(args: &RenderArgs) -> Result<Flags> {
    if !args.exposure.is_finite() {
        bail!("--exposure must be a finite number of stops, got {}", args.exposure);
    }
    if args.spp == Some(0) {
        bail!("--spp must be at least 1");
    }
    if let Some(step) = args.step {
        if !(step > 0.0 && step.is_finite()) {
            bail!("--step must be a positive, finite number of voxels, got {step}");
        }
    }
    let max_depth = match args.max_depth {
        None => None,
        Some(depth) => Some(IntegratorDesc::max_depth_from(depth).ok_or_else(|| {
            anyhow!("--max-depth must be a path depth of at least 1 (1 = emission only, 2 = single scattering), or -1 for unlimited, got {depth}")
        })?),
    };
    let threads = match args.threads {
        None => None,
        Some(0) => bail!("--threads must be at least 1"),
        Some(n) => {
            let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
            let cap = cores.saturating_mul(MAX_THREADS_PER_CORE);
            if n > cap {
                eprintln!(
                    "brume: warning: --threads {n} is more than {MAX_THREADS_PER_CORE} threads for each of the {cores} cores: using {cap}"
                );
            }
            Some(n.min(cap))
        }
    };
    let budget = Budget::from_flag(args.max_memory.as_deref()).map_err(anyhow::Error::msg)?;
    Ok(Flags {
        budget,
        max_depth,
        threads,
    })
}

/// The files a render writes, checked by the output policy.
struct Outputs {
    exr: OutputFile,
    preview: Option<OutputFile>,
}

/// Checks the EXR output (`-o`, else the scene's `film.output`, else the scene's name with
/// `.exr`) and the `--preview` against the output policy and `inputs`. A `film.output` must
/// stay in the scene's folder unless `--allow-output-outside`: a scene file from elsewhere
/// must not choose where to write.
fn check_outputs(args: &RenderArgs, cli_output: Option<&Path>, desc: &SceneDesc, inputs: &[PathBuf]) -> Result<Outputs> {
    let inputs = Inputs::new(inputs);
    let scene = args.scene_path().display();
    // Farm flags: --samples and --region write a partial file, named with -o.
    if args.farm.writes_partial() {
        let Some(path) = cli_output else {
            bail!("--samples and --region write a partial file: name it with -o FILE.bpart");
        };
        if args.preview.is_some() {
            bail!("--preview needs the whole image: pass it to `brume merge`");
        }
        let exr = OutputFile::check(path, OutputFormat::Partial, &inputs).context("-o")?;
        return Ok(Outputs { exr, preview: None });
    }
    let exr = match (cli_output, &desc.film.output) {
        (Some(path), _) => OutputFile::check(path, OutputFormat::Exr, &inputs).context("-o")?,
        (None, Some(path)) => {
            let folder = args.scene_path().parent().unwrap_or(Path::new(""));
            let confine = (!args.allow_output_outside).then_some(folder);
            OutputFile::check_within(path, OutputFormat::Exr, &inputs, confine).map_err(|error| {
                let outside = matches!(error, brume_exr::ExrError::Outside { .. });
                anyhow::Error::new(error).context(if outside {
                    format!("{scene}: film.output: a scene may only write inside its own folder (pass --allow-output-outside to allow it, or choose the output with -o)")
                } else {
                    format!("{scene}: film.output")
                })
            })?
        }
        (None, None) => match crate::frames::default_output(args, desc) {
            // A frame given on the command line: the scene's name, `_`, the frame, `.exr`.
            Some(path) => OutputFile::check(&path, OutputFormat::Exr, &inputs)
                .context("the default output of a frame (the scene's name with _FRAME.exr)")?,
            None => OutputFile::check(&args.scene_path().with_extension("exr"), OutputFormat::Exr, &inputs)
                .context("the default output (the scene's name with .exr)")?,
        },
    };
    let preview = match &args.preview {
        Some(path) => Some(OutputFile::check(path, OutputFormat::Png, &inputs).context("--preview")?),
        None => None,
    };
    Ok(Outputs { exr, preview })
}

/// Runs `brume render`: one frame, or (`--frames`) a sequence of them
/// ([`crate::frames::run`]).
pub fn run(args: &RenderArgs) -> Result<()> {
    // Farm flags: --resume takes the checkpoint's scene, settings and outputs.
    let resumed = crate::farm::resume_args(args)?;
    let args = &resumed;
    args.farm.check()?;
    let flags = check_flags(args)?;
    if args.animation.frames.is_some() {
        if args.farm.active() {
            bail!(
                "--frames renders whole frames: --samples, --region, --checkpoint, --resume and --time-limit work on one frame (pass --frame N)"
            );
        }
        return crate::frames::run(args, &flags);
    }
    render_frame(args, &flags, args.animation.frame, &mut None, &mut Vec::new()).map(|_| ())
}

/// What a frame's render reports to a sequence: its counters and times.
pub(crate) struct FrameSummary {
    /// The render's counters.
    pub stats: brume_render::RenderStats,
    /// Seconds loading and rendering.
    pub load_seconds: f64,
    /// Seconds rendering.
    pub render_seconds: f64,
}

/// Renders one frame (`None`: the scene's own, if any): checks the flags, parses the scene,
/// checks the film's memory and every output, loads the assets (reusing the surfaces of
/// `reuse`, the previous frame's, and leaving this frame's there), checks the outputs
/// against them, and only then renders.
pub(crate) fn render_frame(
    args: &RenderArgs,
    flags: &Flags,
    frame: Option<u64>,
    reuse: &mut Option<brume_scene::build::FrameReuse>,
    written: &mut Vec<(u64, PathBuf)>,
) -> Result<FrameSummary> {
    let t_start = Instant::now();
    // Memory is measured only when the statistics are asked for (the sampler polls /proc).
    let start_kb = args.stats_json.then(|| memory::status_kb("RssAnon")).flatten();
    let load_memory = args.stats_json.then(PeakSampler::start);
    let desc = brume_scene::load_scene_frame(args.scene_path(), frame)?;
    let cli_output = crate::frames::frame_output(args.output.as_deref(), desc.animation.and_then(|a| a.frame))?;
    let (width, height) = (desc.film.width, desc.film.height);
    let controls = args.controls.check(&desc.film.aovs, args.spp.unwrap_or(desc.film.spp))?;
    crate::denoise::check_available(&controls)?;
    let per_pixel = film_bytes_per_pixel(args.variance, &controls);
    let film_bytes = u64::from(width)
        .checked_mul(u64::from(height))
        .and_then(|n| n.checked_mul(per_pixel));
    flags
        .budget
        .check(
            &format!("the {width} x {height} film ({per_pixel} bytes a pixel for the image, its variance and the EXR encoding)"),
            film_bytes,
        )
        .map_err(|e| anyhow!("{}: {e}", args.scene_path().display()))?;
    // The outputs are checked against the files the description names before the assets
    // are loaded, then against every file read (glTF buffers and images too).
    let named: Vec<PathBuf> = std::iter::once(desc.source.clone())
        .chain(desc.volumes.iter().map(|v| v.file.clone()))
        .chain(desc.meshes.iter().map(|m| m.file.clone()))
        .collect();
    check_outputs(args, cli_output.as_deref(), &desc, &named)?;
    let mut built = brume_scene::build::build_scene_reusing(&desc, reuse.take())?;
    let outputs = check_outputs(args, cli_output.as_deref(), &desc, &built.inputs)?;
    for w in &built.warnings {
        eprintln!("brume: warning: {w}");
    }
    let mut settings = built.settings;
    if let Some(spp) = args.spp {
        settings.spp = spp;
    }
    if let Some(seed) = args.seed {
        settings.seed = seed;
    }
    let max_depth = flags.max_depth.unwrap_or(built.integrator.max_depth);
    let kind = match args.integrator.as_deref() {
        Some("raymarch") => IntegratorKind::RayMarch,
        Some(_) => IntegratorKind::VolPath,
        None => built.integrator.kind,
    };
    let step = args.step.unwrap_or(built.integrator.step);
    let integrator: Box<dyn Integrator> = match kind {
        IntegratorKind::VolPath => Box::new(VolPath::new(max_depth)),
        IntegratorKind::RayMarch => Box::new(RayMarch {
            step,
            max_depth: max_depth.min(2),
        }),
    };
    let output = outputs.exr.path().to_path_buf();
    if let Some(frame) = frame {
        crate::frames::check_new_output(written, frame, &output)?;
        written.push((frame, output.clone()));
    }
    // Farm flags: the checkpoint is an output too.
    let checkpoint = crate::farm::check_checkpoint(&args.farm, &built.inputs)?;

    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(n) = flags.threads {
        pool = pool.num_threads(n);
    }
    let pool = pool.build().context("starting the worker threads")?;

    // Farm flags: split, checkpointed and time-limited renders go pass by pass.
    if args.farm.active() {
        let job = crate::farm::Job {
            scene_arg: args.scene_path(),
            built: &built,
            settings,
            integrator: integrator.as_ref(),
            integrator_name: match kind {
                IntegratorKind::VolPath => "volpath",
                IntegratorKind::RayMarch => "raymarch",
            },
            max_depth,
            step,
            output: &outputs.exr,
            preview: outputs.preview.as_ref(),
            exposure: args.exposure,
            variance: args.variance,
            budget: &flags.budget,
            pool: &pool,
            started: t_start,
            stats_json: args.stats_json,
            controls: &controls,
        };
        crate::farm::run(&args.farm, &job, checkpoint.as_ref())?;
        return Ok(FrameSummary {
            stats: brume_render::RenderStats::default(),
            load_seconds: t_start.elapsed().as_secs_f64(),
            render_seconds: 0.0,
        });
    }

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
    // Render controls: the time of each progressive snapshot, for --stats-json.
    let pass_ends = std::sync::Mutex::new(Vec::<f64>::new());
    let snapshot = |partial: &RenderOutput, spp: u32| {
        if let Ok(mut ends) = pass_ends.lock() {
            ends.push(t_render.elapsed().as_secs_f64());
        }
        let extra = controls.extra_channels(partial, args.variance);
        let provenance = brume_exr::Provenance {
            spp,
            seed: settings.seed,
            scene: args.scene_path().display().to_string(),
            version: env!("CARGO_PKG_VERSION").to_owned(),
            render_seconds: t_render.elapsed().as_secs_f64(),
        };
        if let Err(e) = write_image_with(partial, &outputs.exr, outputs.preview.as_ref(), args.exposure, &extra, &provenance) {
            bar.suspend(|| eprintln!("brume: warning: progressive output at {spp} spp: {e:#}"));
        }
    };
    let render_controls = RenderControls {
        aovs: controls.aovs,
        adaptive: controls.adaptive,
        progressive: controls.progressive_every.map(|every| Progressive {
            every,
            snapshot: &snapshot,
        }),
    };
    let mut out: RenderOutput =
        pool.install(|| render_with(&built.scene, integrator.as_ref(), &settings, &render_controls, &|n| bar.inc(n)));
    let render_seconds = t_render.elapsed().as_secs_f64();
    let render_peak_kb = render_memory.and_then(PeakSampler::stop);
    bar.finish_and_clear();

    let mut extra = controls.extra_channels(&out, args.variance);
    let denoise_seconds = if controls.denoise {
        Some(crate::denoise::denoise_render(&mut out, &mut extra)?)
    } else {
        None
    };
    let provenance = brume_exr::Provenance {
        spp: settings.spp,
        seed: settings.seed,
        scene: args.scene_path().display().to_string(),
        version: env!("CARGO_PKG_VERSION").to_owned(),
        render_seconds,
    };
    write_image_with(&out, &outputs.exr, outputs.preview.as_ref(), args.exposure, &extra, &provenance)?;
    *reuse = Some(built.take_reuse());
    // Render controls: the spp reached by adaptive sampling, the denoiser's time.
    let spp_line = out.spp_map.as_deref().map(crate::controls::spp_distribution);
    if let Some((min, mean, max, total)) = spp_line {
        eprintln!(
            "brume: adaptive sampling: spp min {min}, mean {mean:.2}, max {max}; {total} image samples + {} pilot samples",
            u64::from(width) * u64::from(height) * u64::from(controls.adaptive.map_or(0, |a| a.min_spp))
        );
    }
    if let Some(seconds) = denoise_seconds {
        eprintln!("brume: denoised with Open Image Denoise in {seconds:.3} s");
    }
    let s = &out.stats;
    eprintln!(
        "brume: {}{} ({}x{}, {} spp): load {:.2} s, render {:.2} s, {:.2} Msamples/s; real collisions {}, null {} ({:.2} per real), shadow rays {}, non-finite samples {}, non-finite voxels {}{}{}",
        crate::frames::frame_prefix(&desc),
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
        // Emission NEE: only where the scene's media emit.
        if built.scene.volume_light.is_some() {
            format!(", emission NEE samples {}", s.emission_nee_samples)
        } else {
            String::new()
        },
        crate::frames::stats_suffix(s, built.surfaces_reused),
    );
    if s.nonfinite_samples > 0 {
        eprintln!(
            "brume: warning: {} of {total} samples were dropped (counted as zero): their radiance was NaN, infinite or beyond 4.6e18 (the exact sums' range), an overflow of 32-bit floats (emission, light or density values too large); the image is darker there",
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
            "emission_nee_samples": s.emission_nee_samples,
            "grid_bytes": grid_bytes, "leaf_voxel_bytes": voxel_bytes, "film_bytes": out.film_bytes(),
            "rss_anon_start_kb": start_kb, "rss_anon_peak_load_kb": load_peak_kb, "rss_anon_peak_render_kb": render_peak_kb,
            "vm_hwm_kb": memory::status_kb("VmHWM"),
            "frame": desc.animation.and_then(|a| a.frame),
            "time_samples": s.time_samples, "advected_lookups": s.advected_lookups,
            "surfaces_reused": built.surfaces_reused,
        });
        let mut json = json;
        // Instancing (issue 17): the distinct grids and majorant grids; volumes sharing one
        // count it once (as `grid_bytes` does).
        if let Some(map) = json.as_object_mut() {
            let g = &built.grids;
            map.insert("grids_decoded".into(), serde_json::json!(g.grids_decoded));
            map.insert("majorants_built".into(), serde_json::json!(g.majorants_built));
            map.insert("majorant_bytes".into(), serde_json::json!(g.majorant_bytes));
            map.insert("volumes".into(), serde_json::json!(built.scene.media.len()));
        }
        if let (Some((min, mean, max, total)), Some(map)) = (spp_line, json.as_object_mut()) {
            map.insert(
                "adaptive_spp".into(),
                serde_json::json!({ "min": min, "mean": mean, "max": max, "image_samples": total,
                "pilot_samples": u64::from(width) * u64::from(height) * u64::from(controls.adaptive.map_or(0, |a| a.min_spp)) }),
            );
        }
        if let (Some(seconds), Some(map)) = (denoise_seconds, json.as_object_mut()) {
            map.insert("denoise_seconds".into(), serde_json::json!(seconds));
        }
        // Render controls: the spp reached (adaptive: the cap, the distribution is in
        // adaptive_spp) and, with --progressive-every, the seconds between snapshots (the
        // last one to the end). Pass-wise renders (--time-limit, --checkpoint) print
        // pass_seconds from crate::farm.
        if let Some(map) = json.as_object_mut() {
            map.insert("spp_reached".into(), serde_json::json!(settings.spp));
            if controls.progressive_every.is_some() {
                let mut ends = pass_ends.lock().map(|e| e.clone()).unwrap_or_default();
                ends.push(render_seconds);
                let spans: Vec<f64> = ends.iter().scan(0.0, |last, &t| Some(t - std::mem::replace(last, t))).collect();
                map.insert("snapshot_seconds".into(), serde_json::json!(spans));
            }
        }
        println!("{json}");
    }
    Ok(FrameSummary {
        stats: out.stats,
        load_seconds,
        render_seconds,
    })
}

/// Encodes and stages every output, then commits them: a failure while writing any of them
/// leaves every target as it was (only a failed rename after the EXR's, which the checks make
/// very unlikely, would leave the EXR replaced and the preview not). `extra`: the EXR
/// channels beyond RGBA (variance, AOV layers), in order.
pub(crate) fn write_image_with(
    out: &RenderOutput,
    exr_file: &OutputFile,
    preview: Option<&OutputFile>,
    exposure: f32,
    extra: &[(String, Vec<f32>)],
    provenance: &brume_exr::Provenance,
) -> Result<()> {
    let (w, h) = (out.width as usize, out.height as usize);
    let exr_path = exr_file.path();
    let writing = |path: &Path| format!("writing {}", path.display());
    let exr = {
        let extra: Vec<(&str, &[f32])> = extra.iter().map(|(n, p)| (n.as_str(), p.as_slice())).collect();
        let bytes = brume_exr::encode_exr_with(exr_path, w, h, &out.rgba, &extra, Some(provenance)).with_context(|| writing(exr_path))?;
        exr_file.stage(&bytes).with_context(|| writing(exr_path))?
    };
    let preview = match preview {
        Some(png) => {
            let rgb: Vec<[f32; 3]> = out.rgba.iter().map(|p| [p[0], p[1], p[2]]).collect();
            let bytes = brume_exr::encode_png_preview(png.path(), w, h, &rgb, exposure).with_context(|| writing(png.path()))?;
            Some((png, png.stage(&bytes).with_context(|| writing(png.path()))?))
        }
        None => None,
    };
    exr.commit().with_context(|| writing(exr_path))?;
    if let Some((png, staged)) = preview {
        staged.commit().with_context(|| writing(png.path()))?;
    }
    Ok(())
}
