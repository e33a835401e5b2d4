//! `brume render`'s farm and checkpoint flags (issues 15 and 16): `--samples A..B` and
//! `--region` (write a partial file for `brume merge`), `--checkpoint` / `--resume`, and
//! `--time-limit`. All of them render into a [`SumFilm`] of exact sums, in passes that can
//! stop at any pixel, so every way of splitting, stopping and continuing a render gives the
//! bits of one uninterrupted render.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use brume_exr::{Inputs, OutputFile, OutputFormat, Provenance};
use brume_render::sum_film::{Region, SumFilm};
use brume_render::{Integrator, RenderOutput, RenderSettings, RenderStats};
use clap::Args;

use crate::budget::Budget;
use crate::controls::Controls;
use crate::partial::{self, Header, ResumeInfo};

/// The farm and checkpoint flags of `brume render`.
#[derive(Clone, Debug, Default, Args)]
pub struct FarmArgs {
    /// Render only samples A..B (0 <= A < B <= spp) of every pixel, with the same random
    /// streams as a whole render, and write a partial file (-o NAME.bpart) for `brume merge`.
    #[arg(long, value_name = "A..B", value_parser = parse_samples)]
    pub samples: Option<[u32; 2]>,
    /// Render only the pixels x0 <= x < x1, y0 <= y < y1 ((0, 0) top left) and write a
    /// partial file (-o NAME.bpart) for `brume merge`.
    #[arg(long, value_name = "X0,Y0,X1,Y1", value_parser = parse_region)]
    pub region: Option<[u32; 4]>,
    /// Save the running sums to this file (.bpart) every --checkpoint-every seconds and on
    /// SIGINT/SIGTERM (the first one saves and exits with status 130, a second one exits at
    /// once); continue with `brume render --resume FILE`. Removed when the render finishes.
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// Seconds between checkpoints.
    #[arg(long, value_name = "SECONDS", default_value_t = 60.0)]
    pub checkpoint_every: f64,
    /// Continue the render saved in this checkpoint (its scene, settings and outputs); the
    /// image is bit-identical to an uninterrupted render.
    #[arg(long, value_name = "FILE")]
    pub resume: Option<PathBuf>,
    /// Stop after the last pass of whole samples per pixel that fits in this many seconds
    /// (counted from the start, loading included; at least one sample is rendered). The image
    /// equals a render at the spp reached, which the EXR's brume.spp attribute records.
    #[arg(long, value_name = "SECONDS")]
    pub time_limit: Option<f64>,
}

impl FarmArgs {
    /// True when a flag of this block asks for the pass-wise render.
    pub fn active(&self) -> bool {
        self.samples.is_some() || self.region.is_some() || self.checkpoint.is_some() || self.resume.is_some() || self.time_limit.is_some()
    }

    /// True when the output is a partial file rather than an image.
    pub fn writes_partial(&self) -> bool {
        self.samples.is_some() || self.region.is_some()
    }

    /// Checks the values that need no scene.
    pub fn check(&self) -> Result<()> {
        if !(self.checkpoint_every > 0.0 && self.checkpoint_every.is_finite()) {
            bail!(
                "--checkpoint-every must be a positive number of seconds, got {}",
                self.checkpoint_every
            );
        }
        if let Some(t) = self.time_limit {
            if !(t > 0.0 && t.is_finite()) {
                bail!("--time-limit must be a positive number of seconds, got {t}");
            }
        }
        Ok(())
    }
}

fn parse_samples(text: &str) -> Result<[u32; 2], String> {
    let (a, b) = text
        .split_once("..")
        .ok_or_else(|| format!("expected A..B (e.g. 0..64), got `{text}`"))?;
    let a: u32 = a.trim().parse().map_err(|_| format!("`{a}` is not a sample index"))?;
    let b: u32 = b.trim().parse().map_err(|_| format!("`{b}` is not a sample index"))?;
    if a >= b {
        return Err(format!("the range {a}..{b} is empty (A must be less than B)"));
    }
    Ok([a, b])
}

fn parse_region(text: &str) -> Result<[u32; 4], String> {
    let parts: Vec<&str> = text.split(',').collect();
    let [x0, y0, x1, y1] = parts.as_slice() else {
        return Err(format!("expected X0,Y0,X1,Y1, got `{text}`"));
    };
    let n = |s: &str| s.trim().parse::<u32>().map_err(|_| format!("`{s}` is not a pixel coordinate"));
    let r = [n(x0)?, n(y0)?, n(x1)?, n(y1)?];
    if r[0] >= r[2] || r[1] >= r[3] {
        return Err(format!("the region {text} is empty (x0 < x1 and y0 < y1 needed)"));
    }
    Ok(r)
}

/// Everything `brume render` prepared for the farm path.
pub struct Job<'a> {
    pub scene_arg: &'a Path,
    pub built: &'a brume_scene::build::BuiltScene,
    pub settings: RenderSettings,
    pub integrator: &'a dyn Integrator,
    pub integrator_name: &'static str,
    pub max_depth: u32,
    pub step: f64,
    pub output: &'a OutputFile,
    pub preview: Option<&'a OutputFile>,
    pub exposure: f32,
    pub variance: bool,
    pub budget: &'a Budget,
    pub pool: &'a rayon::ThreadPool,
    pub started: Instant,
    /// `--stats-json`: print the spp reached and the time of each pass as JSON on stdout.
    pub stats_json: bool,
    /// The render controls: their AOVs are summed with the samples (the others are refused).
    pub controls: &'a Controls,
}

/// Exit status after a first SIGINT/SIGTERM saved the checkpoint.
pub const INTERRUPTED_STATUS: u8 = 130;

/// The error a render stopped by a signal returns (main exits with [`INTERRUPTED_STATUS`]).
#[derive(Debug)]
pub struct Interrupted(pub String);

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Interrupted {}

/// The flag SIGINT and SIGTERM raise; a second signal while it is up exits at once.
fn interrupt_flag() -> Result<Arc<AtomicBool>> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let flag = Arc::new(AtomicBool::new(false));
    for signal in [SIGINT, SIGTERM] {
        // The shutdown first: it sees the flag as the previous signal left it.
        signal_hook::flag::register_conditional_shutdown(signal, i32::from(INTERRUPTED_STATUS), Arc::clone(&flag))
            .context("installing the signal handlers")?;
        signal_hook::flag::register(signal, Arc::clone(&flag)).context("installing the signal handlers")?;
    }
    Ok(flag)
}

/// `brume render --resume FILE`: the arguments of the run the checkpoint saved, with the
/// flags given now that may change (threads, --time-limit, --stats-json, --max-memory).
pub fn resume_args(args: &crate::render_cmd::RenderArgs) -> Result<crate::render_cmd::RenderArgs> {
    let Some(file) = &args.farm.resume else {
        return Ok(clone_args(args));
    };
    let given: Vec<&str> = [
        ("--spp", args.spp.is_some()),
        ("--seed", args.seed.is_some()),
        ("--max-depth", args.max_depth.is_some()),
        ("--integrator", args.integrator.is_some()),
        ("--step", args.step.is_some()),
        ("-o", args.output.is_some()),
        ("--preview", args.preview.is_some()),
        ("--samples", args.farm.samples.is_some()),
        ("--region", args.farm.region.is_some()),
        ("--checkpoint", args.farm.checkpoint.is_some()),
        ("--aovs", args.controls.aovs.is_some()),
    ]
    .into_iter()
    .filter_map(|(flag, set)| set.then_some(flag))
    .collect();
    if !given.is_empty() {
        bail!(
            "--resume continues the checkpoint's own settings and outputs: drop {}",
            given.join(", ")
        );
    }
    let header = partial::read_header(file)?;
    let name = file.display();
    let Some(info) = header.resume.clone() else {
        bail!("{name}: a partial file of a split render, not a checkpoint: merge it with `brume merge`");
    };
    if let Some(scene) = &args.scene {
        if scene.as_os_str() != std::ffi::OsStr::new(&header.scene) {
            // A different path to the same scene is fine: the fingerprint decides later.
            eprintln!(
                "brume: note: {name} was rendered from {}; resuming with {}",
                header.scene,
                scene.display()
            );
        }
    }
    let mut out = clone_args(args);
    out.scene = Some(args.scene.clone().unwrap_or_else(|| PathBuf::from(&header.scene)));
    out.spp = Some(header.spp);
    out.seed = Some(header.seed);
    out.max_depth = Some(if header.max_depth == brume_scene::IntegratorDesc::UNLIMITED_DEPTH {
        -1
    } else {
        i64::from(header.max_depth)
    });
    out.integrator = Some(header.integrator.clone());
    out.step = Some(header.step);
    out.output = Some(PathBuf::from(&info.output));
    out.preview = info.preview.as_ref().map(PathBuf::from);
    out.exposure = info.exposure;
    out.variance = info.variance;
    out.farm.checkpoint = Some(file.clone());
    // The checkpoint's AOVs, whatever the scene's film.aovs says now.
    out.controls.aovs = Some(header.aovs.clone());
    out.farm.checkpoint_every = info.checkpoint_every;
    let full = [0, 0, header.width, header.height];
    if header.region != full {
        out.farm.region = Some(header.region);
    }
    if header.samples != [0, header.spp] {
        out.farm.samples = Some(header.samples);
    }
    Ok(out)
}

fn clone_args(args: &crate::render_cmd::RenderArgs) -> crate::render_cmd::RenderArgs {
    args.clone()
}

/// The checkpoint's output policy check (a `.bpart`, not an input).
pub fn check_checkpoint(args: &FarmArgs, inputs: &[PathBuf]) -> Result<Option<OutputFile>> {
    match &args.checkpoint {
        Some(path) => Ok(Some(
            OutputFile::check(path, OutputFormat::Partial, &Inputs::new(inputs)).context("--checkpoint")?,
        )),
        None => Ok(None),
    }
}

/// Renders the job in passes into a film of exact sums, saving checkpoints, and writes the
/// partial file or the image.
pub fn run(args: &FarmArgs, job: &Job<'_>, checkpoint: Option<&OutputFile>) -> Result<()> {
    let s = job.settings;
    let (width, height) = (s.width, s.height);
    let region = match args.region {
        Some([x0, y0, x1, y1]) => {
            if x1 > width || y1 > height {
                bail!("--region {x0},{y0},{x1},{y1} is outside the {width} x {height} image");
            }
            Region { x0, y0, x1, y1 }
        }
        None => Region::full(width, height),
    };
    let controls = job.controls;
    let refused = [
        ("--noise-threshold (adaptive sampling)", controls.adaptive.is_some()),
        ("--progressive-every", controls.progressive_every.is_some()),
        ("--denoise", controls.denoise),
    ];
    if let Some((flag, _)) = refused.iter().find(|(_, on)| *on) {
        bail!(
            "{flag} does not combine with --samples, --region, --checkpoint, --resume or --time-limit (denoise a merged frame with `brume denoise`)"
        );
    }
    let aov_set = controls.aovs;
    let [first, end] = args.samples.unwrap_or([0, s.spp]);
    if end > s.spp {
        bail!(
            "--samples {first}..{end} goes beyond the render's {} spp (set the total with --spp)",
            s.spp
        );
    }
    let per_pixel = SumFilm::bytes_per_pixel(aov_set) as u64 + 64;
    let film_bytes = (region.pixel_count() as u64).checked_mul(per_pixel);
    job.budget
        .check(
            &format!(
                "the exact sums of {} pixels ({per_pixel} bytes a pixel, with their encoding)",
                region.pixel_count(),
            ),
            film_bytes,
        )
        .map_err(anyhow::Error::msg)?;
    let scene_abs = std::path::absolute(job.scene_arg).unwrap_or_else(|_| job.scene_arg.to_path_buf());
    let mut header = Header {
        brume_version: env!("CARGO_PKG_VERSION").to_owned(),
        build_id: partial::build_id(),
        scene: scene_abs.display().to_string(),
        scene_hash: partial::scene_hash(
            &std::iter::once(job.scene_arg.to_path_buf())
                .chain(job.built.inputs.iter().cloned())
                .collect::<Vec<_>>(),
        )?,
        seed: s.seed,
        width,
        height,
        spp: s.spp,
        integrator: job.integrator_name.to_owned(),
        max_depth: job.max_depth,
        step: job.step,
        samples: [first, end],
        region: [region.x0, region.y0, region.x1, region.y1],
        render_seconds: 0.0,
        resume: None,
        aovs: Header::aov_names(aov_set),
    };
    // Leftovers of runs killed while writing.
    for file in [Some(job.output), job.preview, checkpoint].into_iter().flatten() {
        brume_exr::remove_stale_temporaries(file.target())?;
    }
    let mut film = match (&args.resume, checkpoint) {
        (Some(file), _) => {
            let saved = partial::read(file, Some(job.budget.bytes))?;
            check_same(file, &saved.header, &header)?;
            header.render_seconds = saved.header.render_seconds;
            saved.film
        }
        _ => SumFilm::with_aovs(region, first, aov_set),
    };
    if checkpoint.is_some() {
        header.resume = Some(ResumeInfo {
            output: std::path::absolute(job.output.path())
                .unwrap_or_else(|_| job.output.path().to_path_buf())
                .display()
                .to_string(),
            preview: job.preview.map(|p| {
                std::path::absolute(p.path())
                    .unwrap_or_else(|_| p.path().to_path_buf())
                    .display()
                    .to_string()
            }),
            exposure: job.exposure,
            variance: job.variance,
            checkpoint_every: args.checkpoint_every,
        });
    }

    let interrupted = if checkpoint.is_some() { Some(interrupt_flag()?) } else { None };
    let prior_seconds = header.render_seconds;
    let t_render = Instant::now();
    let mut last_save = Instant::now();
    let mut stats = RenderStats::default();
    let mut pass_seconds: Vec<f64> = Vec::new();
    let mut last_pass: Option<(u32, f64)> = None;
    let mut reached = film.samples_done().end;
    // A resumed film may be uneven: its first pass brings every pixel to the furthest one.
    let furthest = first + film.pixels.iter().map(|p| p.count).max().unwrap_or(0);
    let mut pass_len = (furthest - reached).max(1);
    let mut pass_elapsed = 0.0;
    while reached < end {
        // The next pass: twice the last one, and with a time limit no more samples than the
        // last pass's time per sample lets fit in the time left.
        let mut until = end.min(reached.saturating_add(pass_len));
        if let (Some(limit), Some((n, t))) = (args.time_limit, last_pass) {
            let per_sample = t / f64::from(n.max(1));
            let left = limit - job.started.elapsed().as_secs_f64();
            let fits = (left / per_sample.max(1e-12)).floor();
            if fits.is_nan() || fits < 1.0 {
                break;
            }
            until = until.min(reached.saturating_add(fits.min(f64::from(u32::MAX)) as u32));
        }
        let every = args.checkpoint_every;
        let flag = interrupted.clone();
        let stop = move || {
            flag.as_ref().is_some_and(|f| f.load(Ordering::Relaxed)) || (checkpoint.is_some() && last_save.elapsed().as_secs_f64() >= every)
        };
        let t_pass = Instant::now();
        stats += job
            .pool
            .install(|| film.render(&job.built.scene, job.integrator, &s, until, &stop, &|_| {}));
        pass_elapsed += t_pass.elapsed().as_secs_f64();
        let done = film.samples_done().end;
        if let (Some(cp), true) = (checkpoint, done < until) {
            // Stopped inside the pass: save, then leave or go on.
            header.render_seconds = prior_seconds + t_render.elapsed().as_secs_f64();
            save(cp, &header, &film)?;
            last_save = Instant::now();
            if interrupted.as_ref().is_some_and(|f| f.load(Ordering::Relaxed)) {
                return Err(Interrupted(format!(
                    "interrupted: saved {} (every pixel has at least {} of its {} samples); continue with `brume render --resume {}`",
                    cp.path().display(),
                    done - first,
                    end - first,
                    cp.path().display()
                ))
                .into());
            }
            continue;
        }
        last_pass = Some((until - reached, pass_elapsed));
        pass_seconds.push(pass_elapsed);
        pass_elapsed = 0.0;
        pass_len = (until - reached).saturating_mul(2);
        reached = done;
    }
    let render_seconds = prior_seconds + t_render.elapsed().as_secs_f64();
    let spp_reached = reached - first;

    if args.writes_partial() {
        let mut out_header = header.clone();
        out_header.samples = [first, reached];
        out_header.render_seconds = render_seconds;
        out_header.resume = None;
        save(job.output, &out_header, &film)?;
    } else {
        let provenance = Provenance {
            spp: spp_reached,
            seed: s.seed,
            scene: job.scene_arg.display().to_string(),
            version: env!("CARGO_PKG_VERSION").to_owned(),
            render_seconds,
        };
        write_film(&film, job.output, job.preview, job.exposure, job.variance, &provenance)?;
    }
    if let Some(cp) = checkpoint {
        match std::fs::remove_file(cp.target()) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                eprintln!(
                    "brume: warning: {}: cannot remove the finished checkpoint: {e}",
                    cp.path().display()
                );
            }
            _ => {}
        }
    }
    let passes: Vec<String> = pass_seconds.iter().map(|t| format!("{t:.2}")).collect();
    eprintln!(
        "brume: {} ({}x{} region {},{}..{},{}, samples {}..{} of {} spp): render {:.2} s in passes of [{}] s; non-finite samples {}",
        job.output.path().display(),
        width,
        height,
        region.x0,
        region.y0,
        region.x1,
        region.y1,
        first,
        reached,
        s.spp,
        render_seconds,
        passes.join(", "),
        stats.nonfinite_samples,
    );
    // Render controls (issue 15): --stats-json of a pass-wise render.
    if job.stats_json {
        let json = serde_json::json!({
            "output": job.output.path().display().to_string(),
            "width": width, "height": height, "spp": s.spp, "seed": s.seed,
            "samples": [first, reached], "spp_reached": spp_reached,
            "region": [region.x0, region.y0, region.x1, region.y1],
            "integrator": job.integrator_name, "max_depth": job.max_depth, "step": job.step,
            "render_seconds": render_seconds, "pass_seconds": pass_seconds,
            "real_collisions": stats.real_collisions, "null_collisions": stats.null_collisions,
            "shadow_rays": stats.shadow_rays, "nonfinite_samples": stats.nonfinite_samples,
        });
        println!("{json}");
    }
    Ok(())
}

/// Writes the image of a whole frame's exact sums (RGBA, the AOV layers of the film's
/// `film.aovs`, variance with `variance` or the `variance` AOV) and its preview, atomically:
/// the layers, names and bits `brume render` writes for the same samples. Used by the
/// checkpointed and time-limited renders and by `brume merge`.
pub fn write_film(
    film: &SumFilm,
    exr: &OutputFile,
    preview: Option<&OutputFile>,
    exposure: f32,
    variance: bool,
    provenance: &Provenance,
) -> Result<()> {
    let r = film.region;
    if (r.x0, r.y0) != (0, 0) {
        bail!(
            "internal error: an image of the region {},{}..{},{} of a frame",
            r.x0,
            r.y0,
            r.x1,
            r.y1
        );
    }
    let (rgba, var) = film.finish();
    let out = RenderOutput {
        width: r.x1,
        height: r.y1,
        rgba,
        variance: var,
        stats: RenderStats::default(),
        aovs: film.finish_aovs(),
        spp_map: None,
    };
    let controls = Controls {
        aovs: film.aov_set,
        adaptive: None,
        progressive_every: None,
        denoise: false,
    };
    let extra = controls.extra_channels(&out, variance);
    crate::render_cmd::write_image_with(&out, exr, preview, exposure, &extra, provenance)
}

/// Writes a partial file atomically.
fn save(file: &OutputFile, header: &Header, film: &SumFilm) -> Result<()> {
    let bytes = partial::encode(header, film)?;
    file.write(&bytes).with_context(|| format!("writing {}", file.path().display()))
}

/// Refuses a checkpoint of another scene, build or setting.
fn check_same(file: &Path, saved: &Header, now: &Header) -> Result<()> {
    let name = file.display();
    if saved.build_id != now.build_id {
        bail!(
            "{name}: written by another build of Brume (build {}, this one is {}): resume it with the build that wrote it",
            saved.build_id,
            now.build_id
        );
    }
    if saved.scene_hash != now.scene_hash {
        bail!(
            "{name}: saved from another scene (fingerprint {} of {}; {} has {} now)",
            saved.scene_hash,
            saved.scene,
            now.scene,
            now.scene_hash
        );
    }
    let pairs = [
        ("seed", saved.seed.to_string(), now.seed.to_string()),
        (
            "size",
            format!("{}x{}", saved.width, saved.height),
            format!("{}x{}", now.width, now.height),
        ),
        ("spp", saved.spp.to_string(), now.spp.to_string()),
        (
            "integrator",
            format!("{} depth {} step {}", saved.integrator, saved.max_depth, saved.step),
            format!("{} depth {} step {}", now.integrator, now.max_depth, now.step),
        ),
        ("samples", format!("{:?}", saved.samples), format!("{:?}", now.samples)),
        ("region", format!("{:?}", saved.region), format!("{:?}", now.region)),
        ("AOVs", format!("{:?}", saved.aovs), format!("{:?}", now.aovs)),
    ];
    for (what, a, b) in pairs {
        if a != b {
            bail!("{name}: saved with {what} {a}, this render has {b}");
        }
    }
    Ok(())
}
