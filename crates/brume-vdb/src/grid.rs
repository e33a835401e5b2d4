//! The render-ready sparse grid: a linearised 5-4-3 tree in flat arrays (like NanoVDB), with
//! tiles kept as tiles.
//!
//! - a root table sorted by origin (binary search), each entry an upper node or a tile;
//! - upper nodes (32³ slots of 128³ voxels) and lower nodes (16³ slots of 8³ voxels), each a
//!   run of `u32` slots in one flat table: a child index, or `TILE_BIT | tile-value index`;
//! - leaves: one flat `Vec` of 8³ value blocks (`x` slowest, `z` fastest) and their masks.
//!
//! Every 8³-aligned block of index space is therefore either one leaf or constant (a tile or
//! the background), which is what the accessor caches.

use glam::{DMat4, DVec3, IVec3};

use crate::value::GridValue;

/// Marks a node slot that holds a tile (the low bits index `tile_values`).
pub(crate) const TILE_BIT: u32 = 1 << 31;
/// A slot value that resolves to the background (a tile index past the end).
const MISSING_SLOT: u32 = u32::MAX;
/// Slots of an upper internal node.
pub(crate) const UPPER_SLOTS: usize = 1 << 15;
/// Slots of a lower internal node.
pub(crate) const LOWER_SLOTS: usize = 1 << 12;
/// Voxels of a leaf.
pub(crate) const LEAF_VOXELS: usize = 512;
/// Voxel span of an upper node (4096), a lower node (128) and a leaf (8).
pub(crate) const UPPER_DIM: i32 = 4096;
/// Voxel span of a lower node.
pub(crate) const LOWER_DIM: i32 = 128;
/// Voxel span of a leaf.
pub(crate) const LEAF_DIM: i32 = 8;

/// The class of a grid (its `class` metadata).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum GridClass {
    /// `fog volume`: density-like values, background 0.
    FogVolume,
    /// `level set`: a narrow-band signed distance field (a surface, not a medium).
    LevelSet,
    /// `staggered`: MAC-grid vectors (face-centred velocities).
    Staggered,
    /// `unknown`, or no class metadata.
    Unknown,
    /// Any other string.
    Other(String),
}

impl GridClass {
    /// Parses OpenVDB's class string.
    pub fn from_metadata(text: Option<&str>) -> GridClass {
        match text {
            Some("fog volume") => GridClass::FogVolume,
            Some("level set") => GridClass::LevelSet,
            Some("staggered") => GridClass::Staggered,
            Some("unknown") | None => GridClass::Unknown,
            Some(other) => GridClass::Other(other.to_owned()),
        }
    }

    /// OpenVDB's class string.
    pub fn as_str(&self) -> &str {
        match self {
            GridClass::FogVolume => "fog volume",
            GridClass::LevelSet => "level set",
            GridClass::Staggered => "staggered",
            GridClass::Unknown => "unknown",
            GridClass::Other(text) => text,
        }
    }
}

/// What a root-table entry holds.
#[derive(Clone, Copy, Debug)]
pub(crate) enum RootSlot {
    /// An upper internal node (index into the upper arrays).
    Upper(u32),
    /// A 4096³ tile (index into `tile_values`).
    Tile(u32),
}

/// One root-table entry, keyed by its 4096-aligned origin.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RootEntry {
    /// The node's origin.
    pub origin: IVec3,
    /// What it holds.
    pub slot: RootSlot,
}

/// Statistics gathered while loading.
#[derive(Clone, Debug, Default)]
pub(crate) struct Stats {
    /// Active voxels, tiles counted by their extent.
    pub active_voxel_count: u64,
    /// Inclusive bounds of the active voxels and tiles.
    pub active_bbox: Option<(IVec3, IVec3)>,
    /// Active tiles at any level.
    pub active_tile_count: usize,
    /// Stored voxels (leaf voxels, tiles by extent) holding NaN or ±inf.
    pub nonfinite_count: u64,
    /// Stored voxels (leaf voxels, tiles by extent) finite and below zero (any component for
    /// vectors).
    pub negative_count: u64,
}

impl Stats {
    /// Grows the active bbox by the inclusive box `lo..=hi`.
    pub fn extend_bbox(&mut self, lo: IVec3, hi: IVec3) {
        self.active_bbox = Some(match self.active_bbox {
            Some((min, max)) => (min.min(lo), max.max(hi)),
            None => (lo, hi),
        });
    }
}

/// The min/max of values; empty is `(+inf, -inf)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ValueRange {
    /// Smallest value (`+inf` when empty).
    pub min: f32,
    /// Largest value (`-inf` when empty).
    pub max: f32,
}

impl ValueRange {
    /// The empty range.
    pub const EMPTY: ValueRange = ValueRange {
        min: f32::INFINITY,
        max: f32::NEG_INFINITY,
    };

    /// Whether no value was included.
    pub fn is_empty(&self) -> bool {
        self.min > self.max
    }

    /// Includes `value` if it is finite.
    #[inline]
    pub fn include(&mut self, value: f32) {
        if value.is_finite() {
            self.min = self.min.min(value);
            self.max = self.max.max(value);
        }
    }

    /// Includes another range.
    #[inline]
    pub fn union(&mut self, other: ValueRange) {
        self.min = self.min.min(other.min);
        self.max = self.max.max(other.max);
    }
}

/// The range of the finite values of `values`, in eight independent lanes so that the
/// loop vectorises (a single running min/max is a serial dependency chain).
pub(crate) fn finite_range(values: &[f32]) -> ValueRange {
    let mut lo = [f32::INFINITY; 8];
    let mut hi = [f32::NEG_INFINITY; 8];
    let mut chunks = values.chunks_exact(8);
    for chunk in &mut chunks {
        for lane in 0..8 {
            let v = chunk[lane];
            let finite = v.abs() < f32::INFINITY;
            let for_min = if finite { v } else { f32::INFINITY };
            let for_max = if finite { v } else { f32::NEG_INFINITY };
            lo[lane] = if for_min < lo[lane] { for_min } else { lo[lane] };
            hi[lane] = if for_max > hi[lane] { for_max } else { hi[lane] };
        }
    }
    let mut range = ValueRange::EMPTY;
    for lane in 0..8 {
        range.union(ValueRange {
            min: lo[lane],
            max: hi[lane],
        });
    }
    chunks.remainder().iter().for_each(|&v| range.include(v));
    range
}

/// Per-node value ranges of a float grid (all stored values, finite only).
#[derive(Clone, Debug, Default)]
pub(crate) struct Ranges {
    pub upper: Vec<ValueRange>,
    pub lower: Vec<ValueRange>,
    pub leaf: Vec<ValueRange>,
}

/// A sparse grid of `T` in a layout made for sampling; see the module docs.
#[derive(Clone, Debug)]
pub struct SparseGrid<T> {
    pub(crate) name: String,
    pub(crate) class: GridClass,
    pub(crate) background: T,
    pub(crate) index_to_world: DMat4,
    pub(crate) world_to_index: DMat4,
    pub(crate) voxel_size: DVec3,
    pub(crate) root: Vec<RootEntry>,
    pub(crate) upper_origins: Vec<IVec3>,
    pub(crate) upper_table: RowTables,
    pub(crate) lower_origins: Vec<IVec3>,
    pub(crate) lower_table: Vec<u32>,
    pub(crate) leaf_origins: Vec<IVec3>,
    pub(crate) leaf_values: Vec<T>,
    pub(crate) leaf_masks: Vec<[u64; 8]>,
    pub(crate) tile_values: Vec<T>,
    pub(crate) stats: Stats,
    pub(crate) ranges: Ranges,
}

/// Slots per row of an upper node's table (one z column of 32 children).
const ROW: usize = 32;

/// The child tables of upper (32³) internal nodes, stored by rows of 32 slots with
/// identical rows shared: a node's table is 1,024 row indices (4 kB) instead of 32,768
/// slots (128 kB), since nearly every row of a real upper node is the same background
/// tile. A lookup costs one more load, paid only when the accessor changes lower node.
#[derive(Clone, Debug, Default)]
pub(crate) struct RowTables {
    /// Per node, `UPPER_SLOTS / ROW` indices into `rows`.
    index: Vec<u32>,
    /// Distinct rows, `ROW` slots each.
    rows: Vec<u32>,
}

impl RowTables {
    /// Appends a node's dense table (`UPPER_SLOTS` slots), sharing rows through `seen`.
    pub(crate) fn push_node(&mut self, slots: &[u32], seen: &mut std::collections::HashMap<[u32; ROW], u32>) {
        for chunk in slots.chunks_exact(ROW) {
            let mut row = [0u32; ROW];
            row.copy_from_slice(chunk);
            let next = (self.rows.len() / ROW) as u32;
            let id = *seen.entry(row).or_insert(next);
            if id == next {
                self.rows.extend_from_slice(&row);
            }
            self.index.push(id);
        }
    }

    /// Slot `n` of node `node`.
    #[inline]
    pub(crate) fn get(&self, node: usize, n: usize) -> Option<u32> {
        let row = *self.index.get(node * (UPPER_SLOTS / ROW) + n / ROW)? as usize;
        self.rows.get(row * ROW + n % ROW).copied()
    }

    /// The `UPPER_SLOTS` slots of node `node` in order (none for a missing node).
    pub(crate) fn node_slots(&self, node: usize) -> impl Iterator<Item = u32> + '_ {
        let rows = UPPER_SLOTS / ROW;
        self.index
            .get(node * rows..(node + 1) * rows)
            .unwrap_or(&[])
            .iter()
            .flat_map(move |&row| {
                self.rows
                    .get(row as usize * ROW..(row as usize + 1) * ROW)
                    .unwrap_or(&[])
                    .iter()
                    .copied()
            })
    }

    /// Number of nodes.
    pub(crate) fn node_count(&self) -> usize {
        self.index.len() / (UPPER_SLOTS / ROW)
    }

    /// Heap bytes held.
    pub(crate) fn memory_bytes(&self) -> usize {
        (self.index.capacity() + self.rows.capacity()) * std::mem::size_of::<u32>()
    }

    /// Releases spare capacity.
    pub(crate) fn shrink_to_fit(&mut self) {
        self.index.shrink_to_fit();
        self.rows.shrink_to_fit();
    }
}

/// What an 8³-aligned block of index space resolves to.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Resolved<T> {
    /// A leaf (index into the leaf arrays).
    Leaf(usize),
    /// A constant: a tile's value or the background.
    Const(T),
}

/// Slot of `ijk` in its upper node.
#[inline]
pub(crate) fn upper_offset(ijk: IVec3) -> usize {
    let l: IVec3 = (ijk & IVec3::splat(UPPER_DIM - 1)) >> 7_i32;
    ((l.x << 10) | (l.y << 5) | l.z) as usize
}

/// Slot of `ijk` in its lower node.
#[inline]
pub(crate) fn lower_offset(ijk: IVec3) -> usize {
    let l: IVec3 = (ijk & IVec3::splat(LOWER_DIM - 1)) >> 3_i32;
    ((l.x << 8) | (l.y << 4) | l.z) as usize
}

/// Voxel of `ijk` in its leaf.
#[inline]
pub(crate) fn leaf_offset(ijk: IVec3) -> usize {
    let l: IVec3 = ijk & IVec3::splat(LEAF_DIM - 1);
    ((l.x << 6) | (l.y << 3) | l.z) as usize
}

/// Local coordinates of slot `n` of a node with `log2` slots per axis.
#[inline]
pub(crate) fn slot_local(n: usize, log2: u32) -> IVec3 {
    let mask = (1usize << log2) - 1;
    IVec3::new((n >> (2 * log2)) as i32, ((n >> log2) & mask) as i32, (n & mask) as i32)
}

/// Orders origins as OpenVDB's root map does (x, then y, then z).
#[inline]
pub(crate) fn origin_cmp(a: IVec3, b: IVec3) -> std::cmp::Ordering {
    (a.x, a.y, a.z).cmp(&(b.x, b.y, b.z))
}

impl<T: GridValue> SparseGrid<T> {
    /// The grid's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The grid class. The renderer refuses [`GridClass::LevelSet`] grids: they are
    /// surfaces; convert them to a fog volume first.
    pub fn class(&self) -> &GridClass {
        &self.class
    }

    /// The background value (returned outside the tree).
    pub fn background(&self) -> T {
        self.background
    }

    /// The index-to-world affine matrix, column-vector convention (`world = M * [i,j,k,1]`).
    pub fn index_to_world(&self) -> DMat4 {
        self.index_to_world
    }

    /// The inverse of [`Self::index_to_world`].
    pub fn world_to_index(&self) -> DMat4 {
        self.world_to_index
    }

    /// World-space length of one voxel step along each index axis.
    pub fn voxel_size(&self) -> DVec3 {
        self.voxel_size
    }

    /// Inclusive index bounds of the active voxels (tiles included); `None` when empty.
    pub fn active_index_bbox(&self) -> Option<(IVec3, IVec3)> {
        self.stats.active_bbox
    }

    /// Inclusive index bounds outside which every lookup returns the background: the lower
    /// (128³) nodes and the tiles whose value is not the background, active or not (a
    /// reconstruction reads inactive values too), at 128-voxel granularity (4096 for a root
    /// tile). `None` when every lookup returns the background. (Motion blur: where the
    /// velocity reads zero nothing moves.)
    pub fn stored_index_bbox(&self) -> Option<(IVec3, IVec3)> {
        let mut bbox: Option<(IVec3, IVec3)> = None;
        let mut add = |o: IVec3, dim: i32| {
            let (lo, hi) = (o, o.saturating_add(IVec3::splat(dim - 1)));
            bbox = Some(bbox.map_or((lo, hi), |(a, b)| (a.min(lo), b.max(hi))));
        };
        for entry in &self.root {
            match entry.slot {
                RootSlot::Tile(t) => {
                    if self.tile_value(t) != self.background {
                        add(entry.origin, UPPER_DIM);
                    }
                }
                RootSlot::Upper(u) => {
                    for (n, slot) in self.upper_table.node_slots(u as usize).enumerate() {
                        let background_tile = slot & TILE_BIT != 0 && self.tile_value(slot & !TILE_BIT) == self.background;
                        if slot == MISSING_SLOT || background_tile {
                            continue;
                        }
                        let l = IVec3::new((n >> 10) as i32, ((n >> 5) & 31) as i32, (n & 31) as i32);
                        add(entry.origin + l * LOWER_DIM, LOWER_DIM);
                    }
                }
            }
        }
        bbox
    }

    /// World-space AABB of the voxel centres at the corners of the active index bbox.
    pub fn active_world_bbox(&self) -> Option<(DVec3, DVec3)> {
        let (lo, hi) = self.stats.active_bbox?;
        let (lo, hi) = (lo.as_dvec3(), hi.as_dvec3());
        let mut min = DVec3::splat(f64::INFINITY);
        let mut max = DVec3::splat(f64::NEG_INFINITY);
        for corner in 0..8 {
            let p = DVec3::new(
                if corner & 1 == 0 { lo.x } else { hi.x },
                if corner & 2 == 0 { lo.y } else { hi.y },
                if corner & 4 == 0 { lo.z } else { hi.z },
            );
            let world = self.index_to_world.transform_point3(p);
            min = min.min(world);
            max = max.max(world);
        }
        Some((min, max))
    }

    /// Number of active voxels (tiles count their extent).
    pub fn active_voxel_count(&self) -> u64 {
        self.stats.active_voxel_count
    }

    /// Number of 8³ leaves.
    pub fn leaf_count(&self) -> usize {
        self.leaf_origins.len()
    }

    /// Number of active tiles (at the root and in internal nodes).
    pub fn tile_count(&self) -> usize {
        self.stats.active_tile_count
    }

    /// Number of stored voxels holding NaN or ±inf (leaf voxels, and tiles by extent).
    pub fn nonfinite_count(&self) -> u64 {
        self.stats.nonfinite_count
    }

    /// Stored voxels (leaf voxels, tiles by extent) holding a finite value below zero (for
    /// vectors, a negative component); `-inf` is counted by [`Self::nonfinite_count`]. A density or emission grid's renderer clamps them
    /// to zero.
    pub fn negative_count(&self) -> u64 {
        self.stats.negative_count
    }

    /// Bytes of the leaves' voxel values (`leaf_count() × 512` values): what a render-ready
    /// grid cannot do without; [`memory_bytes`](Self::memory_bytes) adds the tables.
    pub fn leaf_value_bytes(&self) -> usize {
        self.leaf_values.len() * std::mem::size_of::<T>()
    }

    /// Heap memory held by the grid, in bytes.
    pub fn memory_bytes(&self) -> usize {
        use std::mem::size_of;
        self.root.capacity() * size_of::<RootEntry>()
            + (self.upper_origins.capacity() + self.lower_origins.capacity() + self.leaf_origins.capacity()) * size_of::<IVec3>()
            + self.upper_table.memory_bytes()
            + self.lower_table.capacity() * size_of::<u32>()
            + (self.leaf_values.capacity() + self.tile_values.capacity()) * size_of::<T>()
            + self.leaf_masks.capacity() * size_of::<[u64; 8]>()
            + (self.ranges.upper.capacity() + self.ranges.lower.capacity() + self.ranges.leaf.capacity()) * size_of::<ValueRange>()
            + self.name.capacity()
    }

    /// The stored value at `ijk` (active or not, as OpenVDB's `getValue`), the background
    /// outside the tree.
    #[inline]
    pub fn value(&self, ijk: IVec3) -> T {
        match self.resolve(ijk) {
            Resolved::Leaf(leaf_idx) => self.leaf_value(leaf_idx, leaf_offset(ijk)),
            Resolved::Const(value) => value,
        }
    }

    /// Whether the voxel at `ijk` is active. Tiles are reported active only through the
    /// bbox and counts; this looks at leaf masks and treats tiles as inactive.
    pub fn is_leaf_voxel_active(&self, ijk: IVec3) -> bool {
        match self.resolve(ijk) {
            Resolved::Leaf(leaf_idx) => {
                let n = leaf_offset(ijk);
                self.leaf_masks
                    .get(leaf_idx)
                    .is_some_and(|mask| (mask[n >> 6] >> (n & 63)) & 1 == 1)
            }
            Resolved::Const(_) => false,
        }
    }

    /// Every active leaf voxel with its value, leaf by leaf (active tiles are not expanded;
    /// see [`crate::FloatGrid::blocks`] for those).
    pub fn active_leaf_voxels(&self) -> impl Iterator<Item = (IVec3, T)> + '_ {
        self.leaf_origins
            .iter()
            .zip(&self.leaf_masks)
            .enumerate()
            .flat_map(move |(leaf_idx, (&origin, mask))| {
                (0..LEAF_VOXELS)
                    .filter(move |&n| (mask[n >> 6] >> (n & 63)) & 1 == 1)
                    .map(move |n| (origin + slot_local(n, 3), self.leaf_value(leaf_idx, n)))
            })
    }

    /// Value `n` of leaf `leaf_idx` (background if out of range, which cannot happen for a
    /// grid built by the reader).
    #[inline]
    pub(crate) fn leaf_value(&self, leaf_idx: usize, n: usize) -> T {
        self.leaf_values.get(leaf_idx * LEAF_VOXELS + n).copied().unwrap_or(self.background)
    }

    /// The tile value `idx`.
    #[inline]
    pub(crate) fn tile_value(&self, idx: u32) -> T {
        self.tile_values.get(idx as usize).copied().unwrap_or(self.background)
    }

    /// The root entry containing `ijk`.
    #[inline]
    pub(crate) fn root_entry(&self, ijk: IVec3) -> Option<&RootEntry> {
        let key = ijk & IVec3::splat(!(UPPER_DIM - 1));
        if let [only] = self.root.as_slice() {
            return (only.origin == key).then_some(only);
        }
        self.root
            .binary_search_by(|entry| origin_cmp(entry.origin, key))
            .ok()
            .and_then(|i| self.root.get(i))
    }

    /// Resolves the 8³ block containing `ijk`.
    #[inline]
    pub(crate) fn resolve(&self, ijk: IVec3) -> Resolved<T> {
        match self.resolve_lower(ijk) {
            Resolved::Leaf(lower_idx) => self.resolve_in_lower(lower_idx, ijk),
            constant => constant,
        }
    }

    /// Resolves the 128³ block containing `ijk`: `Leaf(i)` here means lower node `i`.
    #[inline]
    pub(crate) fn resolve_lower(&self, ijk: IVec3) -> Resolved<T> {
        let Some(entry) = self.root_entry(ijk) else {
            return Resolved::Const(self.background);
        };
        let upper_idx = match entry.slot {
            RootSlot::Tile(idx) => return Resolved::Const(self.tile_value(idx)),
            RootSlot::Upper(idx) => idx as usize,
        };
        let slot = self.upper_table.get(upper_idx, upper_offset(ijk)).unwrap_or(MISSING_SLOT);
        if slot & TILE_BIT != 0 {
            return Resolved::Const(self.tile_value(slot & !TILE_BIT));
        }
        Resolved::Leaf(slot as usize)
    }

    /// Resolves the 8³ block containing `ijk` inside lower node `lower_idx`.
    #[inline]
    pub(crate) fn resolve_in_lower(&self, lower_idx: usize, ijk: IVec3) -> Resolved<T> {
        let slot = self
            .lower_table
            .get(lower_idx * LOWER_SLOTS + lower_offset(ijk))
            .copied()
            .unwrap_or(MISSING_SLOT);
        if slot & TILE_BIT != 0 {
            return Resolved::Const(self.tile_value(slot & !TILE_BIT));
        }
        Resolved::Leaf(slot as usize)
    }
}
