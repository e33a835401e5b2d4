//! `brume merge`: adds the exact sums of a frame's partial files and writes its EXR.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use brume_exr::{Inputs, OutputFile, OutputFormat, Provenance};
use brume_render::sum_film::{Region, SumFilm};
use clap::Args;

use crate::budget::Budget;
use crate::partial::{self, Header};

/// Arguments of `brume merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// The partial files (.bpart) of one frame, in any order.
    #[arg(required = true)]
    pub partials: Vec<PathBuf>,
    /// The merged image (.exr), replaced atomically.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Also write a tone-mapped sRGB PNG preview here (named .png).
    #[arg(long)]
    pub preview: Option<PathBuf>,
    /// Exposure of the preview in stops (finite).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub exposure: f32,
    /// Also write the per-pixel variance of the mean as channels variance.R/G/B.
    #[arg(long)]
    pub variance: bool,
    /// Most memory the merge may take, e.g. 512M or 8G (default: half of physical memory).
    #[arg(long, value_name = "SIZE")]
    pub max_memory: Option<String>,
}

/// Runs `brume merge`.
pub fn run(args: &MergeArgs) -> Result<()> {
    if !args.exposure.is_finite() {
        bail!("--exposure must be a finite number of stops, got {}", args.exposure);
    }
    let budget = Budget::from_flag(args.max_memory.as_deref()).map_err(anyhow::Error::msg)?;
    let inputs = Inputs::new(&args.partials);
    let exr = OutputFile::check(&args.output, OutputFormat::Exr, &inputs).context("-o")?;
    let preview = match &args.preview {
        Some(path) => Some(OutputFile::check(path, OutputFormat::Png, &inputs).context("--preview")?),
        None => None,
    };
    let this_build = partial::build_id();
    let mut headers: Vec<(PathBuf, Header)> = Vec::new();
    let mut film: Option<SumFilm> = None;
    for path in &args.partials {
        let name = path.display();
        let part = partial::read(path, Some(budget.bytes))?;
        if part.header.resume.is_some() {
            if let Some((x, y, n)) = part.first_unfinished() {
                bail!(
                    "{name}: an unfinished checkpoint (pixel ({x}, {y}) has {n} of its {} samples): finish it with `brume render --resume {name}`",
                    part.header.samples[1] - part.header.samples[0]
                );
            }
        }
        if let Some((x, y, n)) = part.first_unfinished() {
            bail!(
                "{name}: corrupted: pixel ({x}, {y}) has {n} samples, its header says {}",
                part.header.describe()
            );
        }
        let h = &part.header;
        if h.build_id != this_build {
            bail!(
                "{name}: written by another build of Brume (build {}, this one is {}): merge with the build that rendered it",
                h.build_id,
                this_build
            );
        }
        if let Some((first_path, first)) = headers.first() {
            let other = first_path.display();
            if h.scene_hash != first.scene_hash {
                bail!(
                    "{name} and {other} are renders of different scenes (fingerprints {} of {} and {} of {})",
                    h.scene_hash,
                    h.scene,
                    first.scene_hash,
                    first.scene
                );
            }
            let pairs = [
                ("seeds", h.seed.to_string(), first.seed.to_string()),
                (
                    "image sizes",
                    format!("{}x{}", h.width, h.height),
                    format!("{}x{}", first.width, first.height),
                ),
                ("total spp", h.spp.to_string(), first.spp.to_string()),
                (
                    "integrators",
                    format!("{} depth {} step {}", h.integrator, h.max_depth, h.step),
                    format!("{} depth {} step {}", first.integrator, first.max_depth, first.step),
                ),
                ("AOV lists", aov_list(&h.aovs), aov_list(&first.aovs)),
            ];
            for (what, a, b) in pairs {
                if a != b {
                    bail!("{name} and {other} have different {what} ({a} and {b})");
                }
            }
        }
        if film.is_none() {
            let pixels = u64::from(h.width) * u64::from(h.height);
            let aov_set = part.film.aov_set;
            budget
                .check(
                    &format!("the merged sums of the {} x {} image", h.width, h.height),
                    pixels.checked_mul(SumFilm::bytes_per_pixel(aov_set) as u64 + 64),
                )
                .map_err(anyhow::Error::msg)?;
            film = Some(SumFilm::with_aovs(Region::full(h.width, h.height), 0, aov_set));
        }
        let Some(film) = film.as_mut() else { bail!("no film") };
        if !film.merge(&part.film) {
            bail!("{name}: its region or AOVs do not fit the frame of the first partial file");
        }
        headers.push((path.clone(), part.header));
    }
    let (Some(film), Some((_, first))) = (film, headers.first()) else {
        bail!("no partial files given");
    };
    check_coverage(&headers)?;

    let provenance = Provenance {
        spp: first.spp,
        seed: first.seed,
        scene: first.scene.clone(),
        version: env!("CARGO_PKG_VERSION").to_owned(),
        render_seconds: headers.iter().map(|(_, h)| h.render_seconds).sum(),
    };
    crate::farm::write_film(&film, &exr, preview.as_ref(), args.exposure, args.variance, &provenance)?;
    eprintln!(
        "brume: {} ({}x{}, {} spp) merged from {} partial files",
        exr.path().display(),
        first.width,
        first.height,
        first.spp,
        headers.len()
    );
    Ok(())
}

/// An AOV list for messages: `depth,normal`, or `none`.
fn aov_list(aovs: &[String]) -> String {
    if aovs.is_empty() { "none".to_owned() } else { aovs.join(",") }
}

/// Checks that every pixel has every sample `0..spp` exactly once, naming the partials that
/// overlap or the samples and pixels that none holds.
fn check_coverage(headers: &[(PathBuf, Header)]) -> Result<()> {
    let Some((_, first)) = headers.first() else { return Ok(()) };
    let (width, height, spp) = (first.width, first.height, first.spp);
    // Cells between every region edge: inside one, every pixel is covered alike.
    let mut xs: Vec<u32> = vec![0, width];
    let mut ys: Vec<u32> = vec![0, height];
    for (_, h) in headers {
        xs.extend([h.region[0], h.region[2]]);
        ys.extend([h.region[1], h.region[3]]);
    }
    xs.sort_unstable();
    xs.dedup();
    ys.sort_unstable();
    ys.dedup();
    for cy in ys.windows(2) {
        for cx in xs.windows(2) {
            let (x0, y0, x1, y1) = (cx[0], cy[0], cx[1], cy[1]);
            let mut covering: Vec<(&PathBuf, [u32; 2])> = headers
                .iter()
                .filter(|(_, h)| h.region[0] <= x0 && x1 <= h.region[2] && h.region[1] <= y0 && y1 <= h.region[3])
                .map(|(p, h)| (p, h.samples))
                .collect();
            covering.sort_by_key(|(_, s)| (s[0], s[1]));
            let mut pos = 0u32;
            let mut last: Option<&PathBuf> = None;
            for (path, [a, b]) in covering {
                if a < pos {
                    bail!(
                        "{} and {} overlap: both hold samples {a}..{} of pixels {x0},{y0}..{x1},{y1}",
                        last.map_or_else(String::new, |p| p.display().to_string()),
                        path.display(),
                        pos.min(b)
                    );
                }
                if a > pos {
                    bail!("samples {pos}..{a} of pixels {x0},{y0}..{x1},{y1} are in no partial file");
                }
                pos = b;
                last = Some(path);
            }
            if pos < spp {
                bail!("samples {pos}..{spp} of pixels {x0},{y0}..{x1},{y1} are in no partial file (the render has {spp} spp)");
            }
        }
    }
    Ok(())
}
