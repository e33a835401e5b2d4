//! The render loop: tiles in parallel, per-sample random streams; the camera's pixel filter
//! is importance-sampled, so every sample has weight 1.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use glam::{DVec3, Vec3};
use rayon::prelude::*;

use crate::integrators::{Integrator, ThreadContext};
use crate::sampler::Sampler;
use crate::scene::Scene;
use crate::stats::RenderStats;

/// Tile edge in pixels.
const TILE: u32 = 8;

/// Smallest spp at which the pilot pass (a tile-cost estimate for scheduling) pays.
const PILOT_MIN_SPP: u32 = 16;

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
    render_until(scene, integrator, settings, progress, &|| false)
}

/// As [`render`], but no tile is started once `stop` returns true (it is asked before each
/// tile, from any thread): the output then holds only the tiles already finished, zero
/// elsewhere, and the caller, who knows it asked to stop, discards or flags it. With a
/// `stop` that never returns true the image is [`render`]'s, bit for bit.
pub fn render_until(
    scene: &Scene,
    integrator: &dyn Integrator,
    settings: &RenderSettings,
    progress: &(dyn Fn(u64) + Sync),
    stop: &(dyn Fn() -> bool + Sync),
) -> RenderOutput {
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
    // Pilot pass (spp >= PILOT_MIN_SPP): time sample 0 of every fourth pixel of each tile,
    // then discard it (it costs 1/(4·spp) of the render; its image and statistics are not
    // kept, so nothing of it reaches the output). Below that spp, tiles go in image order.
    let mut order: Vec<usize> = (0..tiles.len()).collect();
    if settings.spp >= PILOT_MIN_SPP {
        let cost: Vec<f64> = tiles
            .par_iter()
            .map(|tile| {
                let started = Instant::now();
                let mut ctx = ThreadContext::new(scene);
                let mut acc = PixelAccum::default();
                for (k, (x, y)) in tile.pixels().enumerate() {
                    if k % 4 == 0 {
                        accumulate_pixel(scene, integrator, settings, x, y, 0..1, &mut acc, &mut ctx);
                    }
                }
                started.elapsed().as_secs_f64()
            })
            .collect();
        // Longest-processing-time-first list scheduling: the most expensive tiles first,
        // handed out one at a time, so no thread is left with a long tile at the end.
        order.sort_by(|&a, &b| cost[b].total_cmp(&cost[a]).then(a.cmp(&b)));
    }
    // Main pass. The schedule depends on timings; the image does not: every pixel
    // accumulates its samples in the order 0, 1, ..., spp - 1. A finished tile goes
    // straight into the image, so the film holds the image and one tile of sums per thread.
    let image = Mutex::new(Film {
        width: w,
        rgba: vec![[0.0f32; 4]; w as usize * h as usize],
        variance: vec![[0.0f32; 3]; w as usize * h as usize],
        stats: RenderStats::default(),
    });
    let next = AtomicUsize::new(0);
    rayon::scope(|scope| {
        for _ in 0..rayon::current_num_threads() {
            scope.spawn(|_| {
                let mut ctx = ThreadContext::new(scene);
                let mut acc: Vec<PixelAccum> = Vec::with_capacity((TILE * TILE) as usize);
                loop {
                    if stop() {
                        break;
                    }
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&tile_idx) = order.get(k) else { break };
                    let Some(tile) = tiles.get(tile_idx) else { break };
                    acc.clear();
                    acc.resize(tile.pixel_count(), PixelAccum::default());
                    ctx.stats = RenderStats::default();
                    render_tile(scene, integrator, settings, tile, &mut acc, &mut ctx);
                    progress(acc.len() as u64 * u64::from(settings.spp));
                    let stats = ctx.stats;
                    if let Ok(mut film) = image.lock() {
                        film.put(tile, &acc, settings.spp, stats);
                    }
                }
            });
        }
    });
    let film = match image.into_inner() {
        Ok(film) => film,
        Err(poisoned) => poisoned.into_inner(),
    };
    let mut stats = film.stats;
    // Per distinct grid: volumes sharing one decoded grid count its voxels once.
    let mut grids: Vec<&brume_vdb::FloatGrid> = Vec::new();
    for medium in &scene.media {
        let grid = medium.density();
        if !grids.iter().any(|g| std::ptr::eq(*g, grid)) {
            grids.push(grid);
        }
    }
    stats.nonfinite_voxels = grids.iter().map(|g| g.nonfinite_count()).sum();
    RenderOutput {
        width: w,
        height: h,
        rgba: film.rgba,
        variance: film.variance,
        stats,
    }
}

/// The image being filled tile by tile.
struct Film {
    width: u32,
    rgba: Vec<[f32; 4]>,
    variance: Vec<[f32; 3]>,
    stats: RenderStats,
}

impl Film {
    /// Writes a finished tile (its pixels in row-major order) and adds its statistics.
    fn put(&mut self, tile: &Tile, acc: &[PixelAccum], spp: u32, stats: RenderStats) {
        for ((x, y), a) in tile.pixels().zip(acc) {
            let i = y as usize * self.width as usize + x as usize;
            if let (Some(c), Some(v)) = (self.rgba.get_mut(i), self.variance.get_mut(i)) {
                (*c, *v) = a.finish(spp);
            }
        }
        self.stats += stats;
    }
}

impl RenderOutput {
    /// Bytes held by the image (radiance, alpha and variance).
    pub fn film_bytes(&self) -> usize {
        self.rgba.capacity() * std::mem::size_of::<[f32; 4]>() + self.variance.capacity() * std::mem::size_of::<[f32; 3]>()
    }
}

/// Running sums of one pixel's samples.
#[derive(Clone, Copy, Debug, Default)]
struct PixelAccum {
    sum: DVec3,
    sum2: DVec3,
    alpha: f64,
}

impl PixelAccum {
    /// Mean RGBA and the variance of the RGB mean over `spp` samples.
    fn finish(&self, spp: u32) -> ([f32; 4], [f32; 3]) {
        let n = f64::from(spp.max(1));
        let mean = self.sum / n;
        // Unbiased sample variance, divided by n: the variance of the pixel mean.
        let var = if n > 1.0 {
            ((self.sum2 - self.sum * mean) / (n - 1.0)).max(DVec3::ZERO) / n
        } else {
            DVec3::ZERO
        };
        let c: Vec3 = mean.as_vec3();
        let v: Vec3 = var.as_vec3();
        ([c.x, c.y, c.z, (self.alpha / n) as f32], [v.x, v.y, v.z])
    }
}

impl Tile {
    fn pixel_count(&self) -> usize {
        ((self.x1 - self.x0) * (self.y1 - self.y0)) as usize
    }

    /// The tile's pixels in row-major order.
    fn pixels(&self) -> impl Iterator<Item = (u32, u32)> + '_ {
        (self.y0..self.y1).flat_map(move |y| (self.x0..self.x1).map(move |x| (x, y)))
    }
}

/// Adds all `settings.spp` samples of every pixel of `tile` to `acc` (row-major within
/// the tile).
fn render_tile(
    scene: &Scene,
    integrator: &dyn Integrator,
    settings: &RenderSettings,
    tile: &Tile,
    acc: &mut [PixelAccum],
    ctx: &mut ThreadContext<'_>,
) {
    for ((x, y), a) in tile.pixels().zip(acc.iter_mut()) {
        accumulate_pixel(scene, integrator, settings, x, y, 0..settings.spp, a, ctx);
    }
}

#[allow(clippy::too_many_arguments)]
fn accumulate_pixel(
    scene: &Scene,
    integrator: &dyn Integrator,
    settings: &RenderSettings,
    x: u32,
    y: u32,
    samples: std::ops::Range<u32>,
    acc: &mut PixelAccum,
    ctx: &mut ThreadContext<'_>,
) {
    let pixel = u64::from(y) * u64::from(settings.width) + u64::from(x);
    for s in samples {
        let mut sampler = Sampler::new(settings.seed, pixel, u64::from(s));
        let ray = scene.camera.sample_ray(x, y, &mut sampler);
        let sample = integrator.radiance(scene, ray, &mut sampler, ctx);
        ctx.stats.camera_samples += 1;
        if sample.radiance.is_finite() {
            let v = sample.radiance.as_dvec3();
            acc.sum += v;
            acc.sum2 += v * v;
        } else {
            // Never written to the image; counted so a regression shows.
            debug_assert!(false, "non-finite radiance at pixel ({x}, {y}) sample {s}");
            ctx.stats.nonfinite_samples += 1;
        }
        acc.alpha += f64::from(sample.alpha);
    }
}
