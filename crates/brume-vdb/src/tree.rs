//! Reading a grid's tree (topology, then leaf buffers) straight into the render-ready
//! layout of [`crate::grid`].
//!
//! Topology: `i32` buffer count, the root (background, tile and child counts, tiles, then
//! each upper node), internal nodes (child mask, value mask, compressed tile values, then the
//! children in mask order), leaves (value mask only). Buffers: per leaf, in topology order,
//! the value mask again and the compressed 8³ values.

use std::collections::HashMap;

use glam::{DMat4, IVec3};

use rayon::prelude::*;

use crate::compression::{Codec, Frame, read_compressed_values, read_frame, read_full};
use crate::cursor::Cursor;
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
    /// The buffers are read in batches: the framing of each leaf (its mask, metadata and
    /// the bytes of its chunk) in file order, then the batch's leaves are decompressed and
    /// expanded in parallel on the rayon pool, straight into their place in the values,
    /// while the next batch is read. The grid, its statistics and the first error (in file
    /// order) are those of a sequential read on any number of threads.
    fn read_buffers(&mut self, cur: &mut Cursor<'_>) -> Result<(Vec<T>, Vec<[u64; 8]>), VdbError> {
        let n_leaves = self.leaf_origins.len();
        // Each leaf buffer takes at least its mask and the metadata byte.
        if n_leaves.saturating_mul(LEAF_VOXELS / 8 + 1) > cur.remaining() {
            return Err(cur
                .ctx
                .truncated(cur.pos(), &format!("buffers of {n_leaves} leaves"), n_leaves * 65, cur.remaining()));
        }
        let (codec, background) = (self.codec, self.background);
        let mut values: Vec<T> = Vec::with_capacity(n_leaves * LEAF_VOXELS);
        let mut masks = Vec::with_capacity(n_leaves);
        let mut batch = read_leaf_batch(cur, &codec, background, n_leaves);
        loop {
            let LeafBatch { leaves, error } = batch;
            let start = values.len();
            values.resize(start + leaves.len() * LEAF_VOXELS, background);
            let out = &mut values[start..];
            let origins = self.leaf_origins.get(masks.len()..masks.len() + leaves.len()).unwrap_or(&[]);
            let more = error.is_none() && masks.len() + leaves.len() < n_leaves;
            let ctx = cur.ctx;
            let (summaries, next) = rayon::join(
                || {
                    out.par_chunks_mut(LEAF_VOXELS)
                        .zip(leaves.par_iter())
                        .zip(origins.par_iter())
                        .map(|((out, leaf), &origin)| {
                            leaf.frame.expand(&ctx, &codec, &leaf.mask, out)?;
                            Ok(LeafSummary::of(origin, &leaf.mask, out))
                        })
                        .collect::<Vec<Result<LeafSummary, VdbError>>>()
                },
                || more.then(|| read_leaf_batch(cur, &codec, background, n_leaves - masks.len() - leaves.len())),
            );
            for (leaf, summary) in leaves.iter().zip(summaries) {
                self.add_leaf_summary(summary?);
                let mut words = [0u64; 8];
                words.copy_from_slice(leaf.mask.words());
                masks.push(words);
            }
            if let Some(error) = error {
                return Err(error);
            }
            match next {
                Some(next) => batch = next,
                None => return Ok((values, masks)),
            }
        }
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

    /// Adds a leaf's counts, bounds and value range (leaves in file order).
    fn add_leaf_summary(&mut self, leaf: LeafSummary) {
        if let Some((lo, hi)) = leaf.active_bbox {
            self.stats.active_voxel_count += leaf.active as u64;
            self.stats.extend_bbox(lo, hi);
        }
        self.stats.nonfinite_count += leaf.nonfinite as u64;
        self.stats.negative_count += leaf.negative as u64;
        self.leaf_ranges.push(leaf.range);
    }
}

/// Compressed bytes of leaf buffers read per batch (the batches in flight are the only
/// memory the parallel decode adds: two of them, next to a grid of many megabytes).
const BATCH_BYTES: usize = 1 << 19;
/// Leaves per batch at most (uncompressed files).
const BATCH_LEAVES: usize = 2048;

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

/// What a leaf adds to the grid's statistics and ranges.
struct LeafSummary {
    active: usize,
    /// Inclusive bounds of its active voxels (none when it has none).
    active_bbox: Option<(IVec3, IVec3)>,
    nonfinite: usize,
    negative: usize,
    range: ValueRange,
}

impl LeafSummary {
    fn of<T: GridValue>(origin: IVec3, mask: &NodeMask, values: &[T]) -> Self {
        let active = mask.count_on();
        let active_bbox = (active > 0).then(|| {
            let mut lo = IVec3::splat(LEAF_DIM);
            let mut hi = IVec3::splat(-1);
            for n in mask.iter_on() {
                let local = slot_local(n, 3);
                lo = lo.min(local);
                hi = hi.max(local);
            }
            (origin + lo, origin + hi)
        });
        LeafSummary {
            active,
            active_bbox,
            nonfinite: values.iter().filter(|v| !v.is_finite_value()).count(),
            negative: values.iter().filter(|v| v.is_negative_value()).count(),
            range: T::leaf_range(values),
        }
    }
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
