//! Reading a grid's tree (topology, then leaf buffers) straight into the render-ready
//! layout of [`crate::grid`].
//!
//! Topology: `i32` buffer count, the root (background, tile and child counts, tiles, then
//! each upper node), internal nodes (child mask, value mask, compressed tile values, then the
//! children in mask order), leaves (value mask only). Buffers: per leaf, in topology order,
//! the value mask again and the compressed 8³ values.

use std::collections::HashMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use glam::{DMat4, IVec3};

use crate::compression::{Codec, Frame, Scratch, read_compressed_values, read_frame, read_full};
use crate::cursor::{Ctx, Cursor};
use crate::error::VdbError;
use crate::grid::{
    GridClass, LEAF_DIM, LEAF_VOXELS, LOWER_DIM, LOWER_SLOTS, Ranges, RootEntry, RootSlot, RowTables, SparseGrid, Stats, TILE_BIT,
    UPPER_DIM, UPPER_SLOTS, ValueRange, origin_cmp, slot_local,
};
use crate::mask::NodeMask;
use crate::value::{GridValue, stored_size};

/// The grid-level facts the tree does not carry.
pub(crate) struct GridInfo {
    pub name: String,
    pub class: GridClass,
    pub index_to_world: DMat4,
    pub voxel_size: glam::DVec3,
}

/// Accumulates the flat arrays while the tree is read.
struct Builder<T> {
    codec: Codec,
    background: T,
    root: Vec<RootEntry>,
    upper_origins: Vec<IVec3>,
    upper_table: RowTables,
    /// The rows of `upper_table` seen so far (shared between nodes).
    upper_rows: HashMap<[u32; 32], u32>,
    /// The dense table of the upper node being read.
    upper_scratch: Vec<u32>,
    lower_origins: Vec<IVec3>,
    lower_table: Vec<u32>,
    leaf_origins: Vec<IVec3>,
    tile_values: Vec<T>,
    stats: Stats,
    scratch: Vec<T>,
    leaf_ranges: Vec<ValueRange>,
}

/// Reads the tree at the cursor (the topology start) into a [`SparseGrid`].
pub(crate) fn read_tree<T: GridValue>(cur: &mut Cursor<'_>, codec: Codec, info: GridInfo) -> Result<SparseGrid<T>, VdbError> {
    let at = cur.pos();
    let buffer_count = cur.i32("tree buffer count")?;
    if buffer_count != 1 {
        return Err(cur.ctx.unsupported(at, format!("tree has {buffer_count} buffers, expected 1")));
    }
    let background: T = read_full(cur, &codec, "background value")?;
    let mut builder = Builder {
        codec,
        background,
        root: Vec::new(),
        upper_origins: Vec::new(),
        upper_table: RowTables::default(),
        upper_rows: HashMap::new(),
        upper_scratch: Vec::new(),
        lower_origins: Vec::new(),
        lower_table: Vec::new(),
        leaf_origins: Vec::new(),
        tile_values: Vec::new(),
        stats: Stats::default(),
        scratch: Vec::new(),
        leaf_ranges: Vec::new(),
    };
    builder.read_root(cur)?;
    let (leaf_values, leaf_masks) = builder.read_buffers(cur)?;
    let Builder {
        root,
        upper_origins,
        mut upper_table,
        lower_origins,
        lower_table,
        leaf_origins,
        tile_values,
        stats,
        leaf_ranges,
        ..
    } = builder;
    upper_table.shrink_to_fit();
    let world_to_index = info.index_to_world.inverse();
    Ok(SparseGrid {
        name: info.name,
        class: info.class,
        background,
        index_to_world: info.index_to_world,
        world_to_index,
        voxel_size: info.voxel_size,
        root,
        upper_origins,
        upper_table,
        lower_origins,
        lower_table,
        leaf_origins,
        leaf_values,
        leaf_masks,
        tile_values,
        stats,
        ranges: Ranges {
            leaf: leaf_ranges,
            ..Ranges::default()
        },
    })
}

impl<T: GridValue> Builder<T> {
    /// Reads the root node's topology and every internal node below it.
    fn read_root(&mut self, cur: &mut Cursor<'_>) -> Result<(), VdbError> {
        let at = cur.pos();
        let n_tiles = cur.u32("root tile count")? as usize;
        let n_children = cur.u32("root child count")? as usize;
        let tile_bytes = 12 + stored_size::<T>(self.codec.full) + 1;
        let child_bytes = 12 + 2 * UPPER_SLOTS / 8 + 1;
        let needed = n_tiles
            .saturating_mul(tile_bytes)
            .saturating_add(n_children.saturating_mul(child_bytes));
        if needed > cur.remaining() {
            return Err(cur.ctx.corrupt(
                at,
                format!(
                    "root node claims {n_tiles} tiles and {n_children} children, which need at least {needed} bytes, but {} remain",
                    cur.remaining()
                ),
            ));
        }
        for _ in 0..n_tiles {
            let tile_at = cur.pos();
            let origin = IVec3::from_array(cur.vec3i("root tile origin")?);
            let value: T = read_full(cur, &self.codec, "root tile value")?;
            let active = cur.u8("root tile active flag")? != 0;
            check_aligned(cur, tile_at, origin, UPPER_DIM, "root tile")?;
            let value_idx = self.push_tile(value);
            self.add_tile_stats(origin, UPPER_DIM, value, active);
            self.root.push(RootEntry {
                origin,
                slot: RootSlot::Tile(value_idx),
            });
        }
        for _ in 0..n_children {
            let child_at = cur.pos();
            let origin = IVec3::from_array(cur.vec3i("root child origin")?);
            check_aligned(cur, child_at, origin, UPPER_DIM, "upper internal node")?;
            let upper_idx = self.read_upper(cur, origin)?;
            self.root.push(RootEntry {
                origin,
                slot: RootSlot::Upper(upper_idx),
            });
        }
        self.root.sort_by(|a, b| origin_cmp(a.origin, b.origin));
        if let Some(pair) = self.root.windows(2).find(|pair| pair[0].origin == pair[1].origin) {
            return Err(cur.ctx.corrupt(at, format!("root node lists origin {} twice", pair[0].origin)));
        }
        Ok(())
    }

    /// Reads an upper (32³) internal node and its children; returns its index.
    fn read_upper(&mut self, cur: &mut Cursor<'_>, origin: IVec3) -> Result<u32, VdbError> {
        let upper_idx = checked_index(cur, self.upper_origins.len(), "upper nodes")?;
        let (child_mask, value_mask) = self.read_internal_masks_and_tiles(cur, UPPER_SLOTS, "upper internal node")?;
        self.upper_origins.push(origin);
        // The node's dense table is filled here, then stored by shared rows.
        let mut table = std::mem::take(&mut self.upper_scratch);
        table.clear();
        table.resize(UPPER_SLOTS, TILE_BIT);
        let tiles = std::mem::take(&mut self.scratch);
        for (n, &value) in tiles.iter().enumerate() {
            if !child_mask.is_on(n) {
                let tile_origin = origin + (slot_local(n, 5) << 7);
                let value_idx = self.push_tile(value);
                self.add_tile_stats(tile_origin, LOWER_DIM, value, value_mask.is_on(n));
                if let Some(slot) = table.get_mut(n) {
                    *slot = TILE_BIT | value_idx;
                }
            }
        }
        self.scratch = tiles;
        for n in child_mask.iter_on() {
            let child_origin = origin + (slot_local(n, 5) << 7);
            let lower_idx = self.read_lower(cur, child_origin)?;
            if let Some(slot) = table.get_mut(n) {
                *slot = lower_idx;
            }
        }
        self.upper_table.push_node(&table, &mut self.upper_rows);
        self.upper_scratch = table;
        Ok(upper_idx)
    }

    /// Reads a lower (16³) internal node and its leaves' topology; returns its index.
    fn read_lower(&mut self, cur: &mut Cursor<'_>, origin: IVec3) -> Result<u32, VdbError> {
        let lower_idx = checked_index(cur, self.lower_origins.len(), "lower nodes")?;
        let (child_mask, value_mask) = self.read_internal_masks_and_tiles(cur, LOWER_SLOTS, "lower internal node")?;
        self.lower_origins.push(origin);
        let table_start = self.lower_table.len();
        self.lower_table.resize(table_start + LOWER_SLOTS, TILE_BIT);
        let tiles = std::mem::take(&mut self.scratch);
        for (n, &value) in tiles.iter().enumerate() {
            if !child_mask.is_on(n) {
                let tile_origin = origin + (slot_local(n, 4) << 3);
                let value_idx = self.push_tile(value);
                self.add_tile_stats(tile_origin, LEAF_DIM, value, value_mask.is_on(n));
                self.set_slot(table_start + n, TILE_BIT | value_idx);
            }
        }
        self.scratch = tiles;
        for n in child_mask.iter_on() {
            let leaf_idx = checked_index(cur, self.leaf_origins.len(), "leaves")?;
            // Leaf topology is its value mask; the buffers repeat it, and that copy is used.
            cur.bytes(LEAF_VOXELS / 8, "leaf value mask (topology)")?;
            self.leaf_origins.push(origin + (slot_local(n, 4) << 3));
            self.set_slot(table_start + n, leaf_idx);
        }
        Ok(lower_idx)
    }

    /// Reads an internal node's child and value masks and its tile values (into `scratch`).
    fn read_internal_masks_and_tiles(&mut self, cur: &mut Cursor<'_>, slots: usize, what: &str) -> Result<(NodeMask, NodeMask), VdbError> {
        let child_mask = NodeMask::read(cur, slots, &format!("{what} child mask"))?;
        let value_mask = NodeMask::read(cur, slots, &format!("{what} value mask"))?;
        let mut tiles = std::mem::take(&mut self.scratch);
        read_compressed_values(cur, &self.codec, slots, &value_mask, self.background, &mut tiles)?;
        tiles.resize(slots, self.background);
        self.scratch = tiles;
        Ok((child_mask, value_mask))
    }

    /// Reads every leaf's buffer: its value mask and its 512 values.
    ///
    /// The calling thread reads the buffers in batches (the framing of each leaf, its mask,
    /// metadata and the bytes of its chunk, in file order) and hands each batch to the rayon
    /// pool, which decompresses and expands it straight into its place in the values, masks
    /// and ranges while the next batches are read; when [`MAX_IN_FLIGHT`] batches wait, the
    /// reader decodes the batch it just read itself, which bounds the memory of the batches
    /// and keeps every thread busy. There is no barrier between batches: the statistics
    /// are folded once every batch is done. The grid, its statistics and the first error
    /// (in file order) are those of a sequential read on any number of threads.
    fn read_buffers(&mut self, cur: &mut Cursor<'_>) -> Result<(Vec<T>, Vec<[u64; 8]>), VdbError> {
        let n_leaves = self.leaf_origins.len();
        // Each leaf buffer takes at least its mask and the metadata byte.
        if n_leaves.saturating_mul(LEAF_VOXELS / 8 + 1) > cur.remaining() {
            return Err(cur
                .ctx
                .truncated(cur.pos(), &format!("buffers of {n_leaves} leaves"), n_leaves * 65, cur.remaining()));
        }
        let (codec, background) = (self.codec, self.background);
        // Allocated whole (a zero background is a zeroed allocation, whose pages the decode
        // tasks touch first), then split between the batches.
        let mut values: Vec<T> = vec![background; n_leaves * LEAF_VOXELS];
        let mut masks = vec![[0u64; 8]; n_leaves];
        let mut ranges = vec![ValueRange::EMPTY; n_leaves];
        let outcomes: Mutex<Vec<(usize, BatchOutcome)>> = Mutex::new(Vec::new());
        let in_flight = AtomicUsize::new(0);
        let failed = AtomicBool::new(false);
        let mut read_error = None;
        let ctx = cur.ctx;
        let origins = self.leaf_origins.as_slice();
        rayon::scope(|scope| {
            let (outcomes, in_flight, failed) = (&outcomes, &in_flight, &failed);
            let (mut values, mut masks, mut ranges, mut origins) = (&mut values[..], &mut masks[..], &mut ranges[..], origins);
            let mut index = 0;
            while !origins.is_empty() && !failed.load(Ordering::Relaxed) {
                let LeafBatch { leaves, error } = read_leaf_batch(cur, &codec, background, origins.len());
                let n = leaves.len().min(origins.len());
                let job;
                (job, values, masks, ranges, origins) = {
                    let (v, values) = std::mem::take(&mut values).split_at_mut(n * LEAF_VOXELS);
                    let (m, masks) = std::mem::take(&mut masks).split_at_mut(n);
                    let (r, ranges) = std::mem::take(&mut ranges).split_at_mut(n);
                    let (o, origins) = origins.split_at(n);
                    let job = BatchJob {
                        leaves,
                        values: v,
                        masks: m,
                        ranges: r,
                        origins: o,
                    };
                    (job, values, masks, ranges, origins)
                };
                let run = move || {
                    let outcome = job.run(&ctx, &codec);
                    if outcome.error.is_some() {
                        failed.store(true, Ordering::Relaxed);
                    }
                    outcomes
                        .lock()
                        .unwrap_or_else(std::sync::PoisonError::into_inner)
                        .push((index, outcome));
                };
                if in_flight.load(Ordering::Acquire) >= MAX_IN_FLIGHT {
                    run();
                } else {
                    in_flight.fetch_add(1, Ordering::AcqRel);
                    scope.spawn(move |_| {
                        run();
                        in_flight.fetch_sub(1, Ordering::AcqRel);
                    });
                }
                index += 1;
                if let Some(error) = error {
                    read_error = Some(error);
                    break;
                }
            }
        });
        let mut outcomes = outcomes.into_inner().unwrap_or_else(std::sync::PoisonError::into_inner);
        outcomes.sort_by_key(|&(index, _)| index);
        // Batches are read in file order, so the first failed batch holds the first error
        // of the leaves, and a read error comes after the leaves read before it.
        for (_, outcome) in outcomes {
            if let Some(error) = outcome.error {
                return Err(error);
            }
            self.add_batch_summary(&outcome.summary);
        }
        if let Some(error) = read_error {
            return Err(error);
        }
        self.leaf_ranges = ranges;
        Ok((values, masks))
    }

    /// Stores a tile value, sharing it with the previous one when bitwise equal.
    fn push_tile(&mut self, value: T) -> u32 {
        if let Some(last) = self.tile_values.last() {
            if last.same_bits(value) {
                return (self.tile_values.len() - 1) as u32;
            }
        }
        self.tile_values.push(value);
        (self.tile_values.len() - 1) as u32
    }

    /// Writes a lower-node table slot (indices are in range by construction).
    fn set_slot(&mut self, at: usize, value: u32) {
        if let Some(slot) = self.lower_table.get_mut(at) {
            *slot = value;
        }
    }

    /// Counts a tile of `dim`³ voxels at `origin`.
    fn add_tile_stats(&mut self, origin: IVec3, dim: i32, value: T, active: bool) {
        let voxels = (dim as u64).pow(3);
        if active {
            self.stats.active_voxel_count = self.stats.active_voxel_count.saturating_add(voxels);
            self.stats.active_tile_count += 1;
            self.stats.extend_bbox(origin, origin + IVec3::splat(dim - 1));
        }
        if !value.is_finite_value() {
            self.stats.nonfinite_count = self.stats.nonfinite_count.saturating_add(voxels);
        }
        if value.is_negative_value() {
            self.stats.negative_count = self.stats.negative_count.saturating_add(voxels);
        }
    }

    /// Adds a batch's counts and bounds.
    fn add_batch_summary(&mut self, summary: &BatchSummary) {
        if let Some((lo, hi)) = summary.active_bbox {
            self.stats.extend_bbox(lo, hi);
        }
        self.stats.active_voxel_count += summary.active;
        self.stats.nonfinite_count += summary.nonfinite;
        self.stats.negative_count += summary.negative;
    }
}

/// Compressed bytes of leaf buffers read per batch (the batches in flight are the only
/// memory the parallel decode adds: at most [`MAX_IN_FLIGHT`] + 1 of them, next to a grid
/// of many megabytes).
const BATCH_BYTES: usize = 1 << 18;
/// Leaves per batch at most (uncompressed files).
const BATCH_LEAVES: usize = 1024;
/// Batches handed to the pool and not yet decoded, at most; past it the reader decodes.
const MAX_IN_FLIGHT: usize = 3;

/// One leaf buffer as read from the file, not yet expanded.
struct LeafFrame<T> {
    mask: NodeMask,
    frame: Frame<'static, T>,
}

/// Consecutive leaf buffers, and the error that ended the batch early (reported once the
/// leaves before it are expanded, so that an earlier leaf's error comes first).
struct LeafBatch<T> {
    leaves: Vec<LeafFrame<T>>,
    error: Option<VdbError>,
}

/// A batch of leaf buffers and the parts of the grid's arrays they expand into.
struct BatchJob<'a, T> {
    leaves: Vec<LeafFrame<T>>,
    values: &'a mut [T],
    masks: &'a mut [[u64; 8]],
    ranges: &'a mut [ValueRange],
    origins: &'a [IVec3],
}

/// What a decoded batch adds to the grid: its statistics, or the first error of its leaves.
struct BatchOutcome {
    summary: BatchSummary,
    error: Option<VdbError>,
}

/// A batch's counts and bounds.
#[derive(Default)]
struct BatchSummary {
    active: u64,
    /// Inclusive bounds of the active voxels (none when there are none).
    active_bbox: Option<(IVec3, IVec3)>,
    nonfinite: u64,
    negative: u64,
}

impl<T: GridValue> BatchJob<'_, T> {
    /// Expands every leaf of the batch in file order, stopping at the first error.
    fn run(self, ctx: &Ctx<'_>, codec: &Codec) -> BatchOutcome {
        let mut summary = BatchSummary::default();
        let mut scratch = Scratch::default();
        let leaves = self.leaves.iter().zip(self.values.chunks_exact_mut(LEAF_VOXELS));
        let slots = self.masks.iter_mut().zip(self.ranges.iter_mut()).zip(self.origins);
        for ((leaf, out), ((mask, range), &origin)) in leaves.zip(slots) {
            if let Err(error) = leaf.frame.expand_with(ctx, codec, &leaf.mask, out, &mut scratch) {
                return BatchOutcome {
                    summary,
                    error: Some(error),
                };
            }
            mask.copy_from_slice(leaf.mask.words());
            summary.active += leaf.mask.count_on() as u64;
            if let Some((lo, hi)) = mask_bbox(mask) {
                let (lo, hi) = (origin + lo, origin + hi);
                summary.active_bbox = Some(summary.active_bbox.map_or((lo, hi), |(a, b)| (a.min(lo), b.max(hi))));
            }
            summary.nonfinite += out.iter().filter(|v| !v.is_finite_value()).count() as u64;
            summary.negative += out.iter().filter(|v| v.is_negative_value()).count() as u64;
            *range = T::leaf_range(out);
        }
        BatchOutcome { summary, error: None }
    }
}

/// Reads up to `left` leaf buffers' framing and bytes, about [`BATCH_BYTES`] of them.
fn read_leaf_batch<T: GridValue>(cur: &mut Cursor<'_>, codec: &Codec, background: T, left: usize) -> LeafBatch<T> {
    let mut leaves = Vec::new();
    let batch_start = cur.pos();
    while leaves.len() < left.min(BATCH_LEAVES) && cur.pos() - batch_start < BATCH_BYTES {
        let leaf = NodeMask::read(cur, LEAF_VOXELS, "leaf value mask")
            .and_then(|mask| Ok((read_frame(cur, codec, LEAF_VOXELS, &mask, background)?.into_owned(), mask)));
        match leaf {
            Ok((frame, mask)) => leaves.push(LeafFrame { mask, frame }),
            Err(error) => {
                return LeafBatch {
                    leaves,
                    error: Some(error),
                };
            }
        }
    }
    LeafBatch { leaves, error: None }
}

/// Local inclusive bounds of the voxels on in a leaf mask (word `x`, byte `y`, bit `z`);
/// none when none is on.
fn mask_bbox(words: &[u64; 8]) -> Option<(IVec3, IVec3)> {
    let x_lo = words.iter().position(|&w| w != 0)?;
    let x_hi = words.iter().rposition(|&w| w != 0)?;
    let rows = words.iter().fold(0u64, |acc, &w| acc | w);
    // Byte `y` of `rows` is on where some row `y` has a voxel; OR-ing its bytes gives `z`.
    let y_bits = (0..8).filter(|y| (rows >> (8 * y)) & 0xff != 0).fold(0u8, |acc, y| acc | (1 << y));
    let z_bits = rows.to_le_bytes().iter().fold(0u8, |acc, &b| acc | b);
    let span = |bits: u8| (bits.trailing_zeros() as i32, 7 - bits.leading_zeros() as i32);
    let ((y_lo, y_hi), (z_lo, z_hi)) = (span(y_bits), span(z_bits));
    Some((IVec3::new(x_lo as i32, y_lo, z_lo), IVec3::new(x_hi as i32, y_hi, z_hi)))
}

/// Rejects node origins that are not multiples of the node's span.
fn check_aligned(cur: &Cursor<'_>, at: usize, origin: IVec3, dim: i32, what: &str) -> Result<(), VdbError> {
    if (origin & IVec3::splat(dim - 1)) != IVec3::ZERO {
        return Err(cur.ctx.corrupt(at, format!("{what} origin {origin} is not a multiple of {dim}")));
    }
    Ok(())
}

/// The next index of a node array, which must fit beside [`TILE_BIT`].
fn checked_index(cur: &Cursor<'_>, len: usize, what: &str) -> Result<u32, VdbError> {
    u32::try_from(len)
        .ok()
        .filter(|&idx| idx < TILE_BIT)
        .ok_or_else(|| cur.ctx.corrupt(cur.pos(), format!("too many {what}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bounds from the mask's words equal those of its voxels one by one.
    #[test]
    fn mask_bbox_equals_the_voxels_bounds() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut checked = 0;
        for case in 0..2000 {
            let mut words = [0u64; 8];
            // Sparse masks (a few voxels), dense ones, and single voxels at the corners.
            let voxels = [1, 3, 40, 512][case % 4];
            for _ in 0..voxels {
                let n = (next() % 512) as usize;
                words[n >> 6] |= 1 << (n & 63);
            }
            if case < 8 {
                words = [0; 8];
                let n = [0, 7, 56, 63, 448, 455, 504, 511][case];
                words[n >> 6] |= 1 << (n & 63);
            }
            let mask = NodeMask::from_words(words.to_vec());
            let mut expected: Option<(IVec3, IVec3)> = None;
            for n in mask.iter_on() {
                let l = slot_local(n, 3);
                expected = Some(expected.map_or((l, l), |(lo, hi)| (lo.min(l), hi.max(l))));
            }
            assert_eq!(mask_bbox(&words), expected, "{words:x?}");
            checked += 1;
        }
        assert_eq!(mask_bbox(&[0; 8]), None);
        assert_eq!(checked, 2000);
    }
}
