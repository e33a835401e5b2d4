//! Render controls of `brume render` (issue 15): AOV layers, adaptive sampling,
//! progressive output and denoising. Their flags, their checks and the EXR channels they add.

use std::time::Duration;

use anyhow::{Result, anyhow, bail};
use brume_render::{Adaptive, Aov, AovSet, RenderOutput};
use clap::Args;

/// The render-control flags of `brume render`.
#[derive(Clone, Debug, Args)]
pub struct ControlArgs {
    /// Extra EXR layers, comma-separated, replacing the scene's film.aovs: depth, normal,
    /// albedo, transmittance, emission, variance (channels depth.Z, normal.X/Y/Z, albedo.R/G/B, ...).
    #[arg(long, value_delimiter = ',', value_name = "LIST")]
    pub aovs: Option<Vec<String>>,
    /// Adaptive sampling: give each 4x4 block of pixels the samples its pixels need for a
    /// relative standard error of the mean (luminance) of E, between --min-spp and --spp
    /// (the cap), as estimated by a pilot of --min-spp samples that is not in the image (an
    /// unbiased image; docs/architecture.md). Adds the layer spp.Y.
    #[arg(long, value_name = "E")]
    pub noise_threshold: Option<f64>,
    /// Adaptive sampling: pilot samples per pixel and the fewest any pixel gets (default 16,
    /// at most --spp; at least 2).
    #[arg(long, value_name = "N")]
    pub min_spp: Option<u32>,
    /// Rewrite the EXR (atomically) and the --preview PNG with the samples so far about
    /// every SECONDS (the render goes in passes of whole samples per pixel; the final image
    /// is the same bit for bit).
    #[arg(long, value_name = "SECONDS")]
    pub progressive_every: Option<f64>,
    /// Denoise with Intel Open Image Denoise (a build with `--features oidn`; needs the
    /// albedo and normal AOVs, which it adds): the beauty is the denoised image, the noisy
    /// one is kept as the layer noisy.R/G/B/A.
    #[arg(long)]
    pub denoise: bool,
}

/// Checked render controls.
#[derive(Clone, Copy, Debug)]
pub struct Controls {
    /// The AOVs to write.
    pub aovs: AovSet,
    /// Adaptive sampling.
    pub adaptive: Option<Adaptive>,
    /// Progressive output period.
    pub progressive_every: Option<Duration>,
    /// Denoise the beauty.
    pub denoise: bool,
}

/// Default pilot size of adaptive sampling.
const DEFAULT_MIN_SPP: u32 = 16;

impl ControlArgs {
    /// Checks the flags against the scene's `film.aovs` and the spp cap.
    pub fn check(&self, film_aovs: &[Aov], spp: u32) -> Result<Controls> {
        let mut aovs = match &self.aovs {
            Some(names) => {
                let mut set = AovSet::NONE;
                for name in names {
                    let aov = Aov::from_name(name.trim()).ok_or_else(|| {
                        anyhow!("--aovs: unknown AOV {name:?}: expected a comma-separated list of depth, normal, albedo, transmittance, emission, variance")
                    })?;
                    set.insert(aov);
                }
                set
            }
            None => AovSet::of(film_aovs),
        };
        let adaptive = match self.noise_threshold {
            None => {
                if self.min_spp.is_some() {
                    bail!("--min-spp needs --noise-threshold (it is the pilot of adaptive sampling)");
                }
                None
            }
            Some(e) => {
                if !(e > 0.0 && e.is_finite()) {
                    bail!("--noise-threshold must be a positive, finite relative standard error (e.g. 0.02), got {e}");
                }
                let min_spp = self.min_spp.unwrap_or(DEFAULT_MIN_SPP.min(spp));
                if min_spp < 2 {
                    bail!("--min-spp must be at least 2 (a variance needs two samples), got {min_spp}");
                }
                if min_spp > spp {
                    bail!("--min-spp {min_spp} is more than the cap --spp {spp}");
                }
                Some(Adaptive { threshold: e, min_spp })
            }
        };
        let progressive_every = match self.progressive_every {
            None => None,
            Some(s) if s > 0.0 && s.is_finite() && s < 1e9 => Some(Duration::from_secs_f64(s)),
            Some(s) => bail!("--progressive-every must be a positive, finite number of seconds, got {s}"),
        };
        if self.denoise {
            aovs.insert(Aov::Albedo);
            aovs.insert(Aov::Normal);
        }
        Ok(Controls {
            aovs,
            adaptive,
            progressive_every,
            denoise: self.denoise,
        })
    }
}

impl Controls {
    /// EXR channels of the film beyond RGBA: the layers asked for, variance (with `variance`
    /// or the AOV) and spp.Y for adaptive renders.
    pub fn channels_per_pixel(&self, variance: bool) -> u64 {
        let per_sample: usize = self.aovs.iter().filter(|a| *a != Aov::Variance).map(|a| a.channels().len()).sum();
        let var = if variance || self.aovs.contains(Aov::Variance) { 3 } else { 0 };
        let spp = u64::from(self.adaptive.is_some());
        let noisy = if self.denoise { 4 } else { 0 };
        per_sample as u64 + var + spp + noisy
    }

    /// The extra channels of `out`, named.
    pub fn extra_channels(&self, out: &RenderOutput, variance: bool) -> Vec<(String, Vec<f32>)> {
        let mut extra: Vec<(String, Vec<f32>)> = out.aovs.channels.iter().map(|(n, p)| ((*n).to_owned(), p.clone())).collect();
        if variance || self.aovs.contains(Aov::Variance) {
            for (c, name) in Aov::Variance.channels().iter().enumerate() {
                extra.push(((*name).to_owned(), out.variance.iter().map(|v| v[c]).collect()));
            }
        }
        if let Some(map) = &out.spp_map {
            extra.push(("spp.Y".to_owned(), map.iter().map(|&n| n as f32).collect()));
        }
        extra
    }
}

/// The spp distribution of an adaptive render: (min, mean, max, total image samples).
pub fn spp_distribution(map: &[u32]) -> (u32, f64, u32, u64) {
    let total: u64 = map.iter().map(|&n| u64::from(n)).sum();
    let min = map.iter().copied().min().unwrap_or(0);
    let max = map.iter().copied().max().unwrap_or(0);
    (min, total as f64 / map.len().max(1) as f64, max, total)
}
