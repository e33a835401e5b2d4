//! Adaptive sampling: how many samples each small block of pixels gets.
//!
//! **Rule.** The image is cut into blocks of [`BLOCK`] × [`BLOCK`] pixels (inside the
//! render's tiles). A *pilot* of `min_spp` samples per pixel, drawn from a random stream
//! independent of the image's (a derived seed) and then discarded, estimates each pixel's
//! luminance mean `m` and sample variance `s²`. The pixel needs `n = s² / (E² · max(m,
//! MEAN_FLOOR)²)` samples for the relative standard error of its mean to reach the
//! threshold `E`; the block takes the largest `n` of its pixels, clamped to `[min_spp, spp]`,
//! and every pixel of the block is then rendered with samples `0 .. n` of its ordinary
//! streams (so a block at the cap is exactly the uniform render's).
//!
//! **Why it is safe.** The count of a pixel is fixed before any of its image samples is
//! drawn, from samples that are not in the image: each pixel is the mean of `n`
//! independent samples with `n` independent of them, so the image is unbiased exactly (a
//! stopping rule that looked at the image's own samples would not be: a pixel would stop
//! more often after low draws). The block's maximum keeps one lucky pixel (a pilot that
//! missed a rare bright path) from stopping a noisy neighbourhood; `min_spp` bounds how far
//! a pilot can be wrong in the other way. Everything depends on the scene, seed and
//! settings only, never on threads or timing. The variance of the mean written for a
//! pixel is its sample variance over its own `n`.

use glam::DVec3;
use rayon::prelude::*;

use crate::integrators::{Integrator, ThreadContext};
use crate::render::RenderSettings;
use crate::sampler::{Sampler, mix64};
use crate::scene::Scene;

/// Block edge in pixels (divides the render's tile edge).
pub const BLOCK: u32 = 4;

/// Below this luminance a pixel's mean counts as this (an absolute noise floor: a black
/// pixel with a rare bright sample does not ask for the cap).
pub const MEAN_FLOOR: f64 = 1e-3;

/// A salt for the pilot's seed.
const PILOT_STREAM: u64 = 0x0ada_9715_5eed_0015;

/// Adaptive-sampling settings (`--noise-threshold`, `--min-spp`; `spp` is the cap).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Adaptive {
    /// Target relative standard error of the pixel mean (luminance), positive.
    pub threshold: f64,
    /// Pilot samples per pixel and the fewest any pixel gets, at least 2.
    pub min_spp: u32,
}

/// Samples per pixel, one count per block.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SppMap {
    width: u32,
    height: u32,
    blocks_x: u32,
    counts: Vec<u32>,
    /// Pilot samples drawn (not in the image).
    pub pilot_samples: u64,
}

impl SppMap {
    /// The same count everywhere.
    pub fn uniform(width: u32, height: u32, spp: u32) -> Self {
        let blocks_x = width.div_ceil(BLOCK);
        SppMap {
            width,
            height,
            blocks_x,
            counts: vec![spp; blocks_x as usize * height.div_ceil(BLOCK) as usize],
            pilot_samples: 0,
        }
    }

    /// The count of pixel `(x, y)`.
    #[inline]
    pub fn at(&self, x: u32, y: u32) -> u32 {
        let i = (y / BLOCK) as usize * self.blocks_x as usize + (x / BLOCK) as usize;
        self.counts.get(i).copied().unwrap_or(0)
    }

    /// Per-pixel counts, row-major.
    pub fn per_pixel(&self) -> Vec<u32> {
        (0..self.height)
            .flat_map(|y| (0..self.width).map(move |x| (x, y)))
            .map(|(x, y)| self.at(x, y))
            .collect()
    }

    /// Image samples in total.
    pub fn total(&self) -> u64 {
        (0..self.height)
            .flat_map(|y| (0..self.width).map(move |x| (x, y)))
            .map(|(x, y)| u64::from(self.at(x, y)))
            .sum()
    }
}

/// Runs the pilot and returns each block's count (the rule in the module docs).
pub fn plan(scene: &Scene, integrator: &dyn Integrator, settings: &RenderSettings, adaptive: &Adaptive) -> SppMap {
    let (w, h) = (settings.width, settings.height);
    let mut map = SppMap::uniform(w, h, settings.spp);
    let min_spp = adaptive.min_spp.clamp(2, settings.spp.max(2));
    let seed = mix64(settings.seed ^ PILOT_STREAM);
    let e2 = adaptive.threshold * adaptive.threshold;
    let blocks_x = map.blocks_x;
    map.counts = (0..map.counts.len() as u32)
        .into_par_iter()
        .map_init(
            || ThreadContext::new(scene),
            |ctx, b| {
                let (bx, by) = (b % blocks_x * BLOCK, b / blocks_x * BLOCK);
                let mut need = 0.0f64;
                for y in by..(by + BLOCK).min(h) {
                    for x in bx..(bx + BLOCK).min(w) {
                        let pixel = u64::from(y) * u64::from(w) + u64::from(x);
                        let (mut sum, mut sum2) = (0.0f64, 0.0f64);
                        for s in 0..min_spp {
                            let mut sampler = Sampler::new(seed, pixel, u64::from(s));
                            let ray = scene.camera.sample_ray(x, y, &mut sampler);
                            let l = integrator.radiance(scene, ray, &mut sampler, ctx).radiance;
                            let y_lum = luminance(l.as_dvec3());
                            if y_lum.is_finite() {
                                sum += y_lum;
                                sum2 += y_lum * y_lum;
                            }
                        }
                        let n = f64::from(min_spp);
                        let mean = sum / n;
                        let var = ((sum2 - sum * mean) / (n - 1.0)).max(0.0);
                        let m = mean.abs().max(MEAN_FLOOR);
                        need = need.max(var / (e2 * m * m));
                    }
                }
                let cap = f64::from(settings.spp);
                // NaN (a zero threshold is refused before) goes to the cap.
                let n = if need.is_nan() { cap } else { need.ceil().min(cap) };
                (n as u32).clamp(min_spp.min(settings.spp), settings.spp)
            },
        )
        .collect();
    map.pilot_samples = u64::from(w) * u64::from(h) * u64::from(min_spp);
    map
}

/// Rec.709 luminance.
#[inline]
pub fn luminance(c: DVec3) -> f64 {
    0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z
}
