//! The exact running sums of a rectangle of pixels, rendered in passes that may stop at any
//! pixel and go on later: what sample-range and region partials, checkpoints and time-limited
//! renders hold. Every pixel continues from its own next sample index, and its sums are exact
//! ([`crate::accum`]), so a film rendered in any number of stops, or merged from partials of
//! disjoint sample ranges, holds the same bits as one uninterrupted [`crate::render`].

use std::ops::Range;

use rayon::prelude::*;

use crate::accum::PixelSums;
use crate::aov::{AovAccum, AovImage, AovSet};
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
    /// The AOVs estimated (`film.aovs`; `variance` needs no sums of its own).
    pub aov_set: AovSet,
    /// Per pixel, when an AOV of `aov_set` needs per-sample work (else empty): the AOV sums
    /// of the same samples as `pixels`.
    pub aovs: Vec<AovAccum>,
}

impl SumFilm {
    /// An empty film of `region` starting at sample `first` (allocates
    /// `region.pixel_count()` sums: check the size first).
    pub fn new(region: Region, first: u32) -> Self {
        Self::with_aovs(region, first, AovSet::NONE)
    }

    /// [`SumFilm::new`] that also sums the AOVs of `aov_set` (allocates
    /// [`SumFilm::bytes_per_pixel`] a pixel).
    pub fn with_aovs(region: Region, first: u32, aov_set: AovSet) -> Self {
        let n = region.pixel_count();
        Self {
            region,
            first,
            pixels: vec![PixelSums::default(); n],
            aov_set,
            aovs: if aov_set.needs_samples() {
                vec![AovAccum::default(); n]
            } else {
                Vec::new()
            },
        }
    }

    /// Bytes a pixel of a film without AOVs takes.
    pub const BYTES_PER_PIXEL: usize = std::mem::size_of::<PixelSums>();

    /// Bytes a pixel of a film summing the AOVs of `aov_set` takes.
    pub fn bytes_per_pixel(aov_set: AovSet) -> usize {
        Self::BYTES_PER_PIXEL
            + if aov_set.needs_samples() {
                std::mem::size_of::<AovAccum>()
            } else {
                0
            }
    }

    /// Adds the sums of `other`, a film of disjoint samples of pixels inside this film's
    /// region with the same AOVs (exact: any order of merges gives the same bits). Returns
    /// false, and adds nothing, when `other` is not inside or its AOVs differ.
    pub fn merge(&mut self, other: &SumFilm) -> bool {
        let (r, o) = (self.region, other.region);
        if o.x0 < r.x0 || o.y0 < r.y0 || o.x1 > r.x1 || o.y1 > r.y1 || other.aov_set != self.aov_set {
            return false;
        }
        let width = r.width() as usize;
        let other_width = o.width().max(1) as usize;
        for (k, p) in other.pixels.iter().enumerate() {
            let x = (o.x0 - r.x0) as usize + k % other_width;
            let y = (o.y0 - r.y0) as usize + k / other_width;
            let i = y * width + x;
            if let Some(total) = self.pixels.get_mut(i) {
                total.merge(p);
            }
            if let (Some(total), Some(a)) = (self.aovs.get_mut(i), other.aovs.get(k)) {
                total.merge(a);
            }
        }
        true
    }

    /// The samples every pixel holds at least (`first .. first + min count`).
    pub fn samples_done(&self) -> Range<u32> {
        let least = self.pixels.iter().map(|p| p.count).min().unwrap_or(0);
        self.first..self.first.saturating_add(least)
    }

    /// Mean RGBA and variance of the mean per pixel of the region.
    pub fn finish(&self) -> (Vec<[f32; 4]>, Vec<[f32; 3]>) {
        self.pixels.iter().map(PixelSums::finish).unzip()
    }

    /// The AOV layers of the region (each pixel over its own sample count), as
    /// [`crate::render_with`] gives them.
    pub fn finish_aovs(&self) -> AovImage {
        let mut image = AovImage::new(self.aov_set, if self.aov_set.needs_samples() { self.pixels.len() } else { 0 });
        for (i, (p, a)) in self.pixels.iter().zip(&self.aovs).enumerate() {
            image.put(self.aov_set, i, a, p.count);
        }
        image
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
        // AOV sums row by row beside the pixels' (empty rows without AOVs).
        let mut aov_rows: Vec<&mut [AovAccum]> = if self.aovs.is_empty() {
            Vec::new()
        } else {
            self.aovs.chunks_mut(row_len).collect()
        };
        aov_rows.resize_with(self.pixels.len().div_ceil(row_len), || &mut []);
        let mut stats = self
            .pixels
            .par_chunks_mut(row_len)
            .zip(aov_rows.into_par_iter())
            .enumerate()
            .map_init(
                || ThreadContext::new(scene),
                |ctx, (row, (pixels, aovs))| {
                    ctx.stats = RenderStats::default();
                    let y = region.y0 + row as u32;
                    let mut done = 0u64;
                    let mut aovs = aovs.iter_mut();
                    for (dx, p) in pixels.iter_mut().enumerate() {
                        let aov = aovs.next();
                        let next = first.saturating_add(p.count);
                        if next >= until {
                            continue;
                        }
                        if stop() {
                            break;
                        }
                        accumulate_pixel(scene, integrator, settings, region.x0 + dx as u32, y, next..until, p, aov, ctx);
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
