//! The render loop: tiles in parallel, per-sample random streams, a box-filtered film.

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use crate::integrators::{Integrator, ThreadContext};
use crate::sampler::Sampler;
use crate::scene::Scene;
use crate::stats::RenderStats;

/// Tile edge in pixels.
const TILE: u32 = 8;

/// Film and sampling settings.
#[derive(Clone, Copy, Debug)]
pub struct RenderSettings {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Samples per pixel.
    pub spp: u32,
    /// Seed of every random stream.
    pub seed: u64,
}

/// A rendered image.
#[derive(Clone, Debug)]
pub struct RenderOutput {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Linear RGB radiance and alpha per pixel, row-major, (0, 0) top-left.
    pub rgba: Vec<[f32; 4]>,
    /// Per-pixel variance of the RGB mean (sample variance / spp), for z-tests.
    pub variance: Vec<[f32; 3]>,
    /// Counters.
    pub stats: RenderStats,
}

struct Tile {
    x0: u32,
    y0: u32,
    x1: u32,
    y1: u32,
}

/// Renders `scene` with `integrator`. `progress` is called with the number of camera
/// samples finished, once per tile, from any thread. The image depends only on the scene,
/// the settings and the integrator, never on the number of threads.
pub fn render(scene: &Scene, integrator: &dyn Integrator, settings: &RenderSettings, progress: &(dyn Fn(u64) + Sync)) -> RenderOutput {
    let (w, h) = (settings.width, settings.height);
    let tiles: Vec<Tile> = (0..h.div_ceil(TILE))
        .flat_map(|ty| {
            (0..w.div_ceil(TILE)).map(move |tx| Tile {
                x0: tx * TILE,
                y0: ty * TILE,
                x1: ((tx + 1) * TILE).min(w),
                y1: ((ty + 1) * TILE).min(h),
            })
        })
        .collect();
    let results: Vec<(Vec<([f32; 4], [f32; 3])>, RenderStats)> = tiles
        .par_iter()
        .map(|tile| {
            let mut ctx = ThreadContext::new(scene);
            let mut pixels = Vec::with_capacity(((tile.x1 - tile.x0) * (tile.y1 - tile.y0)) as usize);
            for y in tile.y0..tile.y1 {
                for x in tile.x0..tile.x1 {
                    pixels.push(render_pixel(scene, integrator, settings, x, y, &mut ctx));
                }
            }
            progress(pixels.len() as u64 * u64::from(settings.spp));
            (pixels, ctx.stats)
        })
        .collect();
    let mut rgba = vec![[0.0f32; 4]; (w * h) as usize];
    let mut variance = vec![[0.0f32; 3]; (w * h) as usize];
    let mut stats = RenderStats::default();
    for (tile, (pixels, tile_stats)) in tiles.iter().zip(results) {
        let mut k = 0;
        for y in tile.y0..tile.y1 {
            for x in tile.x0..tile.x1 {
                rgba[(y * w + x) as usize] = pixels[k].0;
                variance[(y * w + x) as usize] = pixels[k].1;
                k += 1;
            }
        }
        stats += tile_stats;
    }
    stats.nonfinite_voxels = scene.media.iter().map(|m| m.density().nonfinite_count()).sum();
    RenderOutput {
        width: w,
        height: h,
        rgba,
        variance,
        stats,
    }
}

fn render_pixel(
    scene: &Scene,
    integrator: &dyn Integrator,
    settings: &RenderSettings,
    x: u32,
    y: u32,
    ctx: &mut ThreadContext<'_>,
) -> ([f32; 4], [f32; 3]) {
    let pixel = u64::from(y) * u64::from(settings.width) + u64::from(x);
    let mut sum = DVec3::ZERO;
    let mut sum2 = DVec3::ZERO;
    let mut alpha = 0.0f64;
    for s in 0..settings.spp {
        let mut sampler = Sampler::new(settings.seed, pixel, u64::from(s));
        let ray = scene.camera.generate_ray(x, y, sampler.next_f64(), sampler.next_f64());
        let sample = integrator.radiance(scene, ray, &mut sampler, ctx);
        ctx.stats.camera_samples += 1;
        if sample.radiance.is_finite() {
            let v = sample.radiance.as_dvec3();
            sum += v;
            sum2 += v * v;
        } else {
            // Never written to the image; counted so a regression shows.
            debug_assert!(false, "non-finite radiance at pixel ({x}, {y}) sample {s}");
            ctx.stats.nonfinite_samples += 1;
        }
        alpha += f64::from(sample.alpha);
    }
    let n = f64::from(settings.spp.max(1));
    let mean = sum / n;
    // Unbiased sample variance, divided by n: the variance of the pixel mean.
    let var = if n > 1.0 {
        ((sum2 - sum * mean) / (n - 1.0)).max(DVec3::ZERO) / n
    } else {
        DVec3::ZERO
    };
    let c: Vec3 = mean.as_vec3();
    let v: Vec3 = var.as_vec3();
    ([c.x, c.y, c.z, (alpha / n) as f32], [v.x, v.y, v.z])
}
