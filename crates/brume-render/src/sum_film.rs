//! The exact running sums of a rectangle of pixels, rendered in passes that may stop at any
//! pixel and go on later: what sample-range and region partials, checkpoints and time-limited
//! renders hold. Every pixel continues from its own next sample index, and its sums are exact
//! ([`crate::accum`]), so a film rendered in any number of stops, or merged from partials of
//! disjoint sample ranges, holds the same bits as one uninterrupted [`crate::render`].

use std::ops::Range;

use rayon::prelude::*;

use crate::accum::PixelSums;
use crate::integrators::{Integrator, ThreadContext};
use crate::render::{RenderSettings, accumulate_pixel};
use crate::scene::Scene;
use crate::stats::RenderStats;

/// A pixel rectangle `[x0, x1) x [y0, y1)`, (0, 0) top left.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Region {
    /// Left column.
    pub x0: u32,
    /// Top row.
    pub y0: u32,
    /// Column after the last.
    pub x1: u32,
    /// Row after the last.
    pub y1: u32,
}

impl Region {
    /// The whole `width` x `height` image.
    pub fn full(width: u32, height: u32) -> Self {
        Self {
            x0: 0,
            y0: 0,
            x1: width,
            y1: height,
        }
    }

    /// Columns.
    pub fn width(&self) -> u32 {
        self.x1.saturating_sub(self.x0)
    }

    /// Rows.
    pub fn height(&self) -> u32 {
        self.y1.saturating_sub(self.y0)
    }

    /// Pixels.
    pub fn pixel_count(&self) -> usize {
        self.width() as usize * self.height() as usize
    }
}

/// The sums of `region`'s pixels (row-major within it) for samples from `first` on.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SumFilm {
    /// The rectangle held.
    pub region: Region,
    /// Index of every pixel's first sample.
    pub first: u32,
    /// Per pixel: sums of samples `first .. first + count`.
    pub pixels: Vec<PixelSums>,
}

impl SumFilm {
    /// An empty film of `region` starting at sample `first` (allocates
    /// `region.pixel_count()` sums: check the size first).
    pub fn new(region: Region, first: u32) -> Self {
        Self {
            region,
            first,
            pixels: vec![PixelSums::default(); region.pixel_count()],
        }
    }

    /// Bytes a pixel of a film takes.
    pub const BYTES_PER_PIXEL: usize = std::mem::size_of::<PixelSums>();

    /// The samples every pixel holds at least (`first .. first + min count`).
    pub fn samples_done(&self) -> Range<u32> {
        let least = self.pixels.iter().map(|p| p.count).min().unwrap_or(0);
        self.first..self.first.saturating_add(least)
    }

    /// Mean RGBA and variance of the mean per pixel of the region.
    pub fn finish(&self) -> (Vec<[f32; 4]>, Vec<[f32; 3]>) {
        self.pixels.iter().map(PixelSums::finish).unzip()
    }

    /// Adds the samples of every pixel from its next one up to `until` (exclusive), in
    /// parallel over rows. `stop` is asked before each pixel: once it says true, the pixels
    /// not started keep their sums, so the film can be saved and continued. `progress`
    /// gets the number of samples of each finished row. `settings.spp` is not used: the
    /// samples are `until` and the counts.
    pub fn render(
        &mut self,
        scene: &Scene,
        integrator: &dyn Integrator,
        settings: &RenderSettings,
        until: u32,
        stop: &(dyn Fn() -> bool + Sync),
        progress: &(dyn Fn(u64) + Sync),
    ) -> RenderStats {
        let region = self.region;
        let first = self.first;
        let row_len = region.width().max(1) as usize;
        let mut stats = self
            .pixels
            .par_chunks_mut(row_len)
            .enumerate()
            .map_init(
                || ThreadContext::new(scene),
                |ctx, (row, pixels)| {
                    ctx.stats = RenderStats::default();
                    let y = region.y0 + row as u32;
                    let mut done = 0u64;
                    for (dx, p) in pixels.iter_mut().enumerate() {
                        let next = first.saturating_add(p.count);
                        if next >= until {
                            continue;
                        }
                        if stop() {
                            break;
                        }
                        accumulate_pixel(scene, integrator, settings, region.x0 + dx as u32, y, next..until, p, None, ctx);
                        done += u64::from(until - next);
                    }
                    progress(done);
                    ctx.stats
                },
            )
            .reduce(RenderStats::default, |mut a, b| {
                a += b;
                a
            });
        let mut grids: Vec<&brume_vdb::FloatGrid> = Vec::new();
        for medium in &scene.media {
            let grid = medium.density();
            if !grids.iter().any(|g| std::ptr::eq(*g, grid)) {
                grids.push(grid);
            }
        }
        stats.nonfinite_voxels = grids.iter().map(|g| g.nonfinite_count()).sum();
        stats
    }
}
