//! The render loop: tiles in parallel, per-sample random streams; the camera's pixel filter
//! is importance-sampled, so every sample has weight 1.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use rayon::prelude::*;

use crate::accum::PixelSums;
use crate::adaptive::{Adaptive, SppMap};
use crate::aov::{AovAccum, AovImage, AovSet, aov_sampler, first_hit};
use crate::integrators::{Integrator, ThreadContext};
use crate::sampler::{PixelStreams, SamplerKind, slot};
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
    /// Which numbers the samples' decisions use (`render.sampler`).
    pub sampler: SamplerKind,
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
    /// The per-sample AOV layers asked for (`RenderControls::aovs`; empty without).
    pub aovs: AovImage,
    /// Samples of each pixel, row-major, when they differ between pixels (adaptive
    /// sampling; the `spp.Y` layer).
    pub spp_map: Option<Vec<u32>>,
}

/// Render controls beyond the film (issue 15): AOVs, adaptive sampling, progressive
/// snapshots. The default is none of them: `render` exactly.
#[derive(Clone, Copy, Default)]
pub struct RenderControls<'a> {
    /// AOVs to estimate per sample (`film.aovs`).
    pub aovs: AovSet,
    /// Adaptive sampling (`settings.spp` is the cap), see [`crate::adaptive`].
    pub adaptive: Option<Adaptive>,
    /// Progressive output: a snapshot of the samples so far about every period.
    pub progressive: Option<Progressive<'a>>,
}

/// Progressive rendering: the image is rendered in passes of whole samples per pixel
/// (sizes chosen from timing so a pass lasts about `every`), and `snapshot` gets the image
/// of the samples so far, with their count per pixel capped at the second argument, after
/// each pass ending at least `every` after the previous snapshot. The final image is
/// bit-identical to the one of a render without: every pixel still adds its samples in the
/// order 0, 1, ... into the same sums.
#[derive(Clone, Copy)]
pub struct Progressive<'a> {
    /// Time between snapshots.
    pub every: Duration,
    /// Called from the calling thread between passes (never after the last).
    pub snapshot: &'a (dyn Fn(&RenderOutput, u32) + Sync),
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
    render_with(scene, integrator, settings, &RenderControls::default(), progress)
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
    render_controlled(scene, integrator, settings, &RenderControls::default(), progress, stop)
}

/// [`render`] with AOVs, adaptive sampling and progressive snapshots (`controls`). The
/// image is the same function of the scene, settings, integrator and controls on any
/// number of threads; with default controls it is [`render`]'s.
pub fn render_with(
    scene: &Scene,
    integrator: &dyn Integrator,
    settings: &RenderSettings,
    controls: &RenderControls<'_>,
    progress: &(dyn Fn(u64) + Sync),
) -> RenderOutput {
    render_controlled(scene, integrator, settings, controls, progress, &|| false)
}

/// [`render_with`] that starts no tile of the main pass once `stop` returns true.
fn render_controlled(
    scene: &Scene,
    integrator: &dyn Integrator,
    settings: &RenderSettings,
    controls: &RenderControls<'_>,
    progress: &(dyn Fn(u64) + Sync),
    stop: &(dyn Fn() -> bool + Sync),
) -> RenderOutput {
    let (w, h) = (settings.width, settings.height);
    let spp_map = match &controls.adaptive {
        Some(adaptive) => crate::adaptive::plan(scene, integrator, settings, adaptive),
        None => SppMap::uniform(w, h, settings.spp),
    };
    let aov_set = controls.aovs;
    let n_pixels = w as usize * h as usize;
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
                        accumulate_pixel(scene, integrator, settings, x, y, 0..1, &mut acc, None, &mut ctx);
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
        rgba: vec![[0.0f32; 4]; n_pixels],
        variance: vec![[0.0f32; 3]; n_pixels],
        stats: RenderStats::default(),
        aov_set,
        aovs: AovImage::new(aov_set, if aov_set.needs_samples() { n_pixels } else { 0 }),
    });
    let next = AtomicUsize::new(0);
    if let Some(prog) = &controls.progressive {
        render_progressive(scene, integrator, settings, &tiles, &spp_map, aov_set, prog, &image, progress);
    } else {
        rayon::scope(|scope| {
            for _ in 0..rayon::current_num_threads() {
                scope.spawn(|_| {
                    let mut ctx = ThreadContext::new(scene);
                    let mut acc: Vec<PixelAccum> = Vec::with_capacity((TILE * TILE) as usize);
                    let mut aov_acc: Vec<AovAccum> = Vec::new();
                    loop {
                        if stop() {
                            break;
                        }
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        let Some(&tile_idx) = order.get(k) else { break };
                        let Some(tile) = tiles.get(tile_idx) else { break };
                        acc.clear();
                        acc.resize(tile.pixel_count(), PixelAccum::default());
                        if aov_set.needs_samples() {
                            aov_acc.clear();
                            aov_acc.resize(tile.pixel_count(), AovAccum::default());
                        }
                        ctx.stats = RenderStats::default();
                        let samples = render_tile(scene, integrator, settings, tile, &spp_map, 0, &mut acc, &mut aov_acc, &mut ctx);
                        progress(samples);
                        let stats = ctx.stats;
                        if let Ok(mut film) = image.lock() {
                            film.put(tile, &acc, &aov_acc, |x, y| spp_map.at(x, y), stats);
                        }
                    }
                });
            }
        });
    }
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
        aovs: film.aovs,
        spp_map: controls.adaptive.is_some().then(|| spp_map.per_pixel()),
    }
}

/// Per-tile running sums kept across the passes of a progressive render.
struct TileSums {
    acc: Vec<PixelAccum>,
    aov: Vec<AovAccum>,
    stats: RenderStats,
}

/// The passes of a progressive render (see [`Progressive`]); leaves the final image in `image`.
#[allow(clippy::too_many_arguments)]
fn render_progressive(
    scene: &Scene,
    integrator: &dyn Integrator,
    settings: &RenderSettings,
    tiles: &[Tile],
    spp_map: &SppMap,
    aov_set: AovSet,
    prog: &Progressive<'_>,
    image: &Mutex<Film>,
    progress: &(dyn Fn(u64) + Sync),
) {
    let mut sums: Vec<TileSums> = tiles
        .iter()
        .map(|t| TileSums {
            acc: vec![PixelAccum::default(); t.pixel_count()],
            aov: if aov_set.needs_samples() {
                vec![AovAccum::default(); t.pixel_count()]
            } else {
                Vec::new()
            },
            stats: RenderStats::default(),
        })
        .collect();
    let cap = settings.spp;
    let (mut done, mut pass) = (0u32, 1u32);
    let mut last = Instant::now();
    let write = |sums: &[TileSums], limit: u32| {
        let Ok(mut film) = image.lock() else { return };
        film.stats = RenderStats::default();
        for (tile, s) in tiles.iter().zip(sums) {
            film.put(tile, &s.acc, &s.aov, |x, y| spp_map.at(x, y).min(limit), s.stats);
        }
    };
    while done < cap {
        let end = done.saturating_add(pass).min(cap);
        let started = Instant::now();
        sums.par_iter_mut().zip(tiles).for_each_init(
            || ThreadContext::new(scene),
            |ctx, (s, tile)| {
                ctx.stats = RenderStats::default();
                let samples = render_tile(scene, integrator, settings, tile, spp_map, done..end, &mut s.acc, &mut s.aov, ctx);
                s.stats += ctx.stats;
                progress(samples);
            },
        );
        let seconds = started.elapsed().as_secs_f64() / f64::from(end - done);
        done = end;
        // The next pass lasts about one period (at least one sample).
        let per_period = (prog.every.as_secs_f64() / seconds.max(1e-9)).floor();
        pass = if per_period.is_finite() {
            (per_period as u32).clamp(1, cap)
        } else {
            1
        };
        if done < cap && last.elapsed() >= prog.every {
            write(&sums, done);
            if let Ok(film) = image.lock() {
                let partial = film.output(settings, spp_map, done);
                drop(film);
                (prog.snapshot)(&partial, done);
            }
            last = Instant::now();
        }
    }
    write(&sums, u32::MAX);
}

/// The image being filled tile by tile.
struct Film {
    width: u32,
    rgba: Vec<[f32; 4]>,
    variance: Vec<[f32; 3]>,
    stats: RenderStats,
    aov_set: AovSet,
    aovs: AovImage,
}

impl Film {
    /// Writes a finished tile (its pixels in row-major order, `spp(x, y)` samples each) and
    /// adds its statistics; `aov` is empty or holds the tile's AOV sums.
    fn put(&mut self, tile: &Tile, acc: &[PixelAccum], aov: &[AovAccum], spp: impl Fn(u32, u32) -> u32, stats: RenderStats) {
        for (k, ((x, y), a)) in tile.pixels().zip(acc).enumerate() {
            let i = y as usize * self.width as usize + x as usize;
            let n = spp(x, y);
            if let (Some(c), Some(v)) = (self.rgba.get_mut(i), self.variance.get_mut(i)) {
                (*c, *v) = a.finish();
            }
            if let Some(s) = aov.get(k) {
                self.aovs.put(self.aov_set, i, s, n);
            }
        }
        self.stats += stats;
    }

    /// A copy as an output whose pixels hold at most `limit` samples.
    fn output(&self, settings: &RenderSettings, spp_map: &SppMap, limit: u32) -> RenderOutput {
        let map = spp_map.per_pixel();
        RenderOutput {
            width: settings.width,
            height: settings.height,
            rgba: self.rgba.clone(),
            variance: self.variance.clone(),
            stats: self.stats,
            aovs: self.aovs.clone(),
            spp_map: Some(map.into_iter().map(|n| n.min(limit)).collect()),
        }
    }
}

impl RenderOutput {
    /// Bytes held by the image (radiance, alpha and variance).
    pub fn film_bytes(&self) -> usize {
        self.rgba.capacity() * std::mem::size_of::<[f32; 4]>()
            + self.variance.capacity() * std::mem::size_of::<[f32; 3]>()
            + self.aovs.bytes()
            + self.spp_map.as_ref().map_or(0, |m| m.capacity() * 4)
    }
}

/// Running sums of one pixel's samples: exact, so any split of them merges to the same bits
/// (see [`crate::accum`]).
type PixelAccum = PixelSums;

impl Tile {
    fn pixel_count(&self) -> usize {
        ((self.x1 - self.x0) * (self.y1 - self.y0)) as usize
    }

    /// The tile's pixels in row-major order.
    fn pixels(&self) -> impl Iterator<Item = (u32, u32)> + '_ {
        (self.y0..self.y1).flat_map(move |y| (self.x0..self.x1).map(move |x| (x, y)))
    }
}

/// Adds samples `range` (those below the pixel's count in `spp_map`) of every pixel of
/// `tile` to `acc` and, where `aov` is not empty, its AOVs to `aov` (both row-major within
/// the tile). Returns the number of samples taken.
#[allow(clippy::too_many_arguments)]
fn render_tile(
    scene: &Scene,
    integrator: &dyn Integrator,
    settings: &RenderSettings,
    tile: &Tile,
    spp_map: &SppMap,
    range: impl Into<SampleRange>,
    acc: &mut [PixelAccum],
    aov: &mut [AovAccum],
    ctx: &mut ThreadContext<'_>,
) -> u64 {
    let range = range.into();
    let mut taken = 0u64;
    let mut aov = aov.iter_mut();
    for ((x, y), a) in tile.pixels().zip(acc.iter_mut()) {
        let n = spp_map.at(x, y);
        let samples = range.start.min(n)..range.end.min(n);
        taken += u64::from(samples.end - samples.start);
        accumulate_pixel(scene, integrator, settings, x, y, samples, a, aov.next(), ctx);
    }
    ctx.stats.advected_lookups += std::mem::take(&mut ctx.accessors.advected);
    taken
}

/// Samples `start .. end` of a pixel (`0` alone: all of them).
struct SampleRange {
    start: u32,
    end: u32,
}

impl From<u32> for SampleRange {
    fn from(start: u32) -> Self {
        SampleRange { start, end: u32::MAX }
    }
}

impl From<std::ops::Range<u32>> for SampleRange {
    fn from(r: std::ops::Range<u32>) -> Self {
        SampleRange {
            start: r.start,
            end: r.end,
        }
    }
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn accumulate_pixel(
    scene: &Scene,
    integrator: &dyn Integrator,
    settings: &RenderSettings,
    x: u32,
    y: u32,
    samples: std::ops::Range<u32>,
    acc: &mut PixelAccum,
    mut aov: Option<&mut AovAccum>,
    ctx: &mut ThreadContext<'_>,
) {
    let pixel = u64::from(y) * u64::from(settings.width) + u64::from(x);
    let streams = PixelStreams::new(settings.seed, pixel, settings.sampler);
    for s in samples {
        let mut sampler = streams.sample(u64::from(s));
        let ray = scene.camera.sample_ray(x, y, &mut sampler);
        // Motion blur: the sample's time, the next number of its own stream (drawn only
        // with a shutter, so that static renders keep their streams bit for bit).
        if let Some(motion) = &scene.motion {
            ctx.accessors.time = motion.time(sampler.ld_1d(slot::CAMERA_TIME));
            ctx.stats.time_samples += 1;
        }
        let sample = integrator.radiance(scene, ray, &mut sampler, ctx);
        ctx.stats.camera_samples += 1;
        if !acc.add(sample.radiance, sample.alpha) {
            // Never written to the image (non-finite, or beyond accum::MAX_SAMPLE); counted
            // so a regression shows.
            debug_assert!(sample.radiance.is_finite(), "non-finite radiance at pixel ({x}, {y}) sample {s}");
            ctx.stats.nonfinite_samples += 1;
        }
        if let Some(aov) = aov.as_deref_mut() {
            let mut aov_stream = aov_sampler(settings.seed, pixel, u64::from(s));
            aov.add(&first_hit(scene, &ray, &mut aov_stream, ctx));
        }
    }
}
