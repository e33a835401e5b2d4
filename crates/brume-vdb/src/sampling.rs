//! Sampling a float grid: trilinear interpolation, a caching accessor, value ranges over
//! index boxes and the per-block ranges that majorants are built from.

use glam::{DVec3, IVec3, Vec3};

use crate::grid::{
    LEAF_DIM, LEAF_VOXELS, LOWER_DIM, LOWER_SLOTS, Ranges, Resolved, RootSlot, SparseGrid, TILE_BIT, UPPER_DIM, ValueRange, leaf_offset,
    slot_local,
};
use crate::value::GridValue;

/// A float grid (float, half and double files all load as `f32`).
pub type FloatGrid = SparseGrid<f32>;

/// One leaf or tile of a float grid, with the range of values its trilinear footprint can
/// reach.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Block {
    /// The block's minimum index corner.
    pub origin: IVec3,
    /// Its edge length in voxels: 8 (leaf or lower-node tile), 128 (upper-node tile) or
    /// 4096 (root tile).
    pub dim: i32,
    /// Whether it is a leaf (else a tile, active or not).
    pub is_leaf: bool,
    /// Min/max of the stored values over the block grown by one voxel on every side
    /// (non-finite values ignored).
    pub range: ValueRange,
}

/// Trilinear interpolation of the 8 corner values `c[dx*4 + dy*2 + dz]`.
#[inline]
fn trilinear(c: [f32; 8], f: Vec3) -> f32 {
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let x00 = lerp(c[0], c[4], f.x);
    let x01 = lerp(c[1], c[5], f.x);
    let x10 = lerp(c[2], c[6], f.x);
    let x11 = lerp(c[3], c[7], f.x);
    lerp(lerp(x00, x10, f.y), lerp(x01, x11, f.y), f.z)
}

/// Splits an index-space point into its lower corner voxel and the fractions.
#[inline]
fn split_point(p: Vec3) -> (IVec3, Vec3) {
    // An integer floor (libm's `floorf` is a call on baseline x86-64); `as` saturates and
    // maps NaN to 0, so this never panics.
    let floor = |x: f32| {
        let t = x as i32;
        // Branch-free: a data-dependent branch here mispredicts on random points.
        // Saturating: below -2^31 the cast gives i32::MIN, and MIN - 1 must not wrap.
        t.saturating_sub(i32::from((t as f32) > x))
    };
    let base = IVec3::new(floor(p.x), floor(p.y), floor(p.z));
    (base, p - base.as_vec3())
}

/// The 8 corner offsets in the order `trilinear` expects.
const CORNERS: [IVec3; 8] = [
    IVec3::new(0, 0, 0),
    IVec3::new(0, 0, 1),
    IVec3::new(0, 1, 0),
    IVec3::new(0, 1, 1),
    IVec3::new(1, 0, 0),
    IVec3::new(1, 0, 1),
    IVec3::new(1, 1, 0),
    IVec3::new(1, 1, 1),
];

/// Number of voxels in the inclusive box, as `i128` (no overflow for any `i32` box).
fn box_volume(lo: IVec3, hi: IVec3) -> i128 {
    let extent = |a: i32, b: i32| i128::from(b) - i128::from(a) + 1;
    extent(lo.x, hi.x) * extent(lo.y, hi.y) * extent(lo.z, hi.z)
}

/// The intersection of two inclusive boxes, if any.
fn clip(lo: IVec3, hi: IVec3, node_lo: IVec3, node_hi: IVec3) -> Option<(IVec3, IVec3)> {
    let (a, b) = (lo.max(node_lo), hi.min(node_hi));
    (a.cmple(b).all()).then_some((a, b))
}

/// The inclusive box of a node (`origin + dim - 1` cannot overflow for aligned origins).
fn node_box(origin: IVec3, dim: i32) -> (IVec3, IVec3) {
    (origin, origin + IVec3::splat(dim - 1))
}

impl FloatGrid {
    /// Precomputes the per-node ranges (called once by the reader).
    pub(crate) fn compute_ranges(&mut self) {
        // Leaf ranges were gathered while the leaves were decoded (hot in cache).
        let leaf = std::mem::take(&mut self.ranges.leaf);
        fn node_range(table: impl IntoIterator<Item = u32>, children: &[ValueRange], tiles: &[f32]) -> ValueRange {
            let mut range = ValueRange::EMPTY;
            for slot in table {
                if slot & TILE_BIT != 0 {
                    if let Some(&value) = tiles.get((slot & !TILE_BIT) as usize) {
                        range.include(value);
                    }
                } else if let Some(&child) = children.get(slot as usize) {
                    range.union(child);
                }
            }
            range
        }
        let lower: Vec<ValueRange> = self
            .lower_table
            .chunks_exact(LOWER_SLOTS)
            .map(|t| node_range(t.iter().copied(), &leaf, &self.tile_values))
            .collect();
        let upper: Vec<ValueRange> = (0..self.upper_table.node_count())
            .map(|i| node_range(self.upper_table.node_slots(i), &lower, &self.tile_values))
            .collect();
        self.ranges = Ranges { upper, lower, leaf };
    }

    /// A caching accessor for many nearby lookups.
    pub fn accessor(&self) -> FloatAccessor<'_> {
        FloatAccessor {
            grid: self,
            // Keys are multiples of 8 (of 128): 1 matches no block, so the first lookup
            // resolves (i32::MIN would match the block at the grid's minimum corner).
            key: IVec3::ONE,
            cached: Resolved::Const(self.background),
            lower_key: IVec3::ONE,
            lower: Resolved::Const(self.background),
        }
    }

    /// Trilinear interpolation at an index-space point (voxel centres at integer
    /// coordinates; regions outside the tree give the background).
    pub fn sample_trilinear(&self, p_index: Vec3) -> f32 {
        let (base, f) = split_point(p_index);
        let corners = CORNERS.map(|d| self.value(base.saturating_add(d)));
        trilinear(corners, f)
    }

    /// Trilinear interpolation at a world-space point.
    pub fn sample_world(&self, p_world: DVec3) -> f32 {
        self.sample_trilinear(self.world_to_index.transform_point3(p_world).as_vec3())
    }

    /// Min/max of every stored value in the inclusive index box `lo..=hi`, including the
    /// background where the box leaves the tree; non-finite values are ignored. Uses the
    /// per-node ranges and scans only partially covered leaves.
    pub fn value_range(&self, lo: IVec3, hi: IVec3) -> ValueRange {
        let mut fold = RangeFold {
            ranges: &self.ranges,
            range: ValueRange::EMPTY,
        };
        self.fold_box(lo, hi, &mut fold);
        fold.range
    }

    /// Every leaf and every tile (active or not), with the value range of its trilinear
    /// footprint (its voxels plus a one-voxel border).
    pub fn blocks(&self) -> impl Iterator<Item = Block> + '_ {
        self.root.iter().flat_map(move |entry| -> Box<dyn Iterator<Item = Block> + '_> {
            match entry.slot {
                RootSlot::Tile(_) => Box::new(std::iter::once(self.block(entry.origin, UPPER_DIM, false))),
                RootSlot::Upper(idx) => Box::new(self.upper_blocks(idx as usize)),
            }
        })
    }

    /// The blocks of upper node `idx`.
    fn upper_blocks(&self, idx: usize) -> impl Iterator<Item = Block> + '_ {
        let origin = self.upper_origins.get(idx).copied().unwrap_or(IVec3::ZERO);
        self.upper_table
            .node_slots(idx)
            .enumerate()
            .flat_map(move |(n, slot)| -> Box<dyn Iterator<Item = Block> + '_> {
                let child_origin = origin + (slot_local(n, 5) << 7);
                if slot & TILE_BIT != 0 {
                    Box::new(std::iter::once(self.block(child_origin, LOWER_DIM, false)))
                } else {
                    Box::new(self.lower_blocks(slot as usize, child_origin))
                }
            })
    }

    /// The blocks of lower node `idx` at `origin`.
    fn lower_blocks(&self, idx: usize, origin: IVec3) -> impl Iterator<Item = Block> + '_ {
        let table = self.lower_table.get(idx * LOWER_SLOTS..(idx + 1) * LOWER_SLOTS).unwrap_or(&[]);
        table
            .iter()
            .enumerate()
            .map(move |(n, &slot)| self.block(origin + (slot_local(n, 4) << 3), LEAF_DIM, slot & TILE_BIT == 0))
    }

    /// One block with its footprint range.
    fn block(&self, origin: IVec3, dim: i32, is_leaf: bool) -> Block {
        let lo = origin.saturating_sub(IVec3::ONE);
        let hi = origin.saturating_add(IVec3::splat(dim));
        Block {
            origin,
            dim,
            is_leaf,
            range: self.value_range(lo, hi),
        }
    }
}

/// What a walk over an index box ([`SparseGrid::fold_box`]) gathers: every stored value the
/// box covers, or for a node (or leaf) the box covers whole, its precomputed summary where
/// the grid keeps one.
trait BoxFold<T> {
    /// Folds one stored value (a voxel, a tile or the background).
    fn value(&mut self, value: T);
    /// Folds the summary of a whole node of `level` (`idx` in that level's arrays); `false`
    /// if there is none (the walk then visits the node's values).
    fn whole(&mut self, level: NodeLevel, idx: usize) -> bool;
}

/// The levels of the tree below the root.
#[derive(Clone, Copy)]
enum NodeLevel {
    Upper,
    Lower,
    Leaf,
}

/// Min/max of a float grid's values, whole nodes from their precomputed ranges.
struct RangeFold<'a> {
    ranges: &'a Ranges,
    range: ValueRange,
}

impl BoxFold<f32> for RangeFold<'_> {
    #[inline]
    fn value(&mut self, value: f32) {
        self.range.include(value);
    }

    #[inline]
    fn whole(&mut self, level: NodeLevel, idx: usize) -> bool {
        let table = match level {
            NodeLevel::Upper => &self.ranges.upper,
            NodeLevel::Lower => &self.ranges.lower,
            NodeLevel::Leaf => &self.ranges.leaf,
        };
        if let Some(&node) = table.get(idx) {
            self.range.union(node);
        }
        true
    }
}

/// Per component min/max of a vec3 grid's values (no per-node summaries: every covered
/// voxel is visited).
struct ComponentFold {
    ranges: [ValueRange; 3],
}

impl BoxFold<[f32; 3]> for ComponentFold {
    #[inline]
    fn value(&mut self, value: [f32; 3]) {
        for (range, v) in self.ranges.iter_mut().zip(value) {
            range.include(v);
        }
    }

    #[inline]
    fn whole(&mut self, _level: NodeLevel, _idx: usize) -> bool {
        false
    }
}

/// Walks of index boxes over the tree, shared by the float and vec3 range queries.
impl<T: GridValue> SparseGrid<T> {
    /// Folds every stored value in the inclusive index box `lo..=hi` into `fold`, and the
    /// background once where the box leaves the tree.
    fn fold_box(&self, lo: IVec3, hi: IVec3, fold: &mut impl BoxFold<T>) {
        if lo.cmpgt(hi).any() {
            return;
        }
        let mut covered = 0i128;
        // The root is sorted by x first: only entries whose x slab meets the box matter.
        let x_first = lo.x & !(UPPER_DIM - 1);
        let start = self.root.partition_point(|entry| entry.origin.x < x_first);
        let end = self.root.partition_point(|entry| entry.origin.x <= hi.x);
        for entry in self.root.get(start..end.max(start)).unwrap_or(&[]) {
            let (node_lo, node_hi) = node_box(entry.origin, UPPER_DIM);
            let Some((a, b)) = clip(lo, hi, node_lo, node_hi) else { continue };
            covered += box_volume(a, b);
            match entry.slot {
                RootSlot::Tile(idx) => fold.value(self.tile_value(idx)),
                RootSlot::Upper(idx) => self.fold_upper(idx as usize, a, b, fold),
            }
        }
        if covered < box_volume(lo, hi) {
            fold.value(self.background);
        }
    }

    /// Folds upper node `idx` over `lo..=hi` (inside the node).
    fn fold_upper(&self, idx: usize, lo: IVec3, hi: IVec3, fold: &mut impl BoxFold<T>) {
        let origin = self.upper_origins.get(idx).copied().unwrap_or(IVec3::ZERO);
        if lo == origin && hi == origin + IVec3::splat(UPPER_DIM - 1) && fold.whole(NodeLevel::Upper, idx) {
            return;
        }
        let (s_lo, s_hi): (IVec3, IVec3) = ((lo - origin) >> 7_i32, (hi - origin) >> 7_i32);
        for sx in s_lo.x..=s_hi.x {
            for sy in s_lo.y..=s_hi.y {
                for sz in s_lo.z..=s_hi.z {
                    let n = ((sx << 10) | (sy << 5) | sz) as usize;
                    let Some(slot) = self.upper_table.get(idx, n) else { continue };
                    if slot & TILE_BIT != 0 {
                        fold.value(self.tile_value(slot & !TILE_BIT));
                        continue;
                    }
                    let child_origin = origin + (IVec3::new(sx, sy, sz) << 7);
                    let (node_lo, node_hi) = node_box(child_origin, LOWER_DIM);
                    if let Some((a, b)) = clip(lo, hi, node_lo, node_hi) {
                        self.fold_lower(slot as usize, a, b, fold);
                    }
                }
            }
        }
    }

    /// Folds lower node `idx` over `lo..=hi` (inside the node).
    fn fold_lower(&self, idx: usize, lo: IVec3, hi: IVec3, fold: &mut impl BoxFold<T>) {
        let origin = self.lower_origins.get(idx).copied().unwrap_or(IVec3::ZERO);
        if lo == origin && hi == origin + IVec3::splat(LOWER_DIM - 1) && fold.whole(NodeLevel::Lower, idx) {
            return;
        }
        let table = self.lower_table.get(idx * LOWER_SLOTS..(idx + 1) * LOWER_SLOTS).unwrap_or(&[]);
        let (s_lo, s_hi): (IVec3, IVec3) = ((lo - origin) >> 3_i32, (hi - origin) >> 3_i32);
        for sx in s_lo.x..=s_hi.x {
            for sy in s_lo.y..=s_hi.y {
                for sz in s_lo.z..=s_hi.z {
                    let n = ((sx << 8) | (sy << 4) | sz) as usize;
                    let Some(&slot) = table.get(n) else { continue };
                    if slot & TILE_BIT != 0 {
                        fold.value(self.tile_value(slot & !TILE_BIT));
                        continue;
                    }
                    let leaf_origin = origin + (IVec3::new(sx, sy, sz) << 3);
                    let (node_lo, node_hi) = node_box(leaf_origin, LEAF_DIM);
                    if let Some((a, b)) = clip(lo, hi, node_lo, node_hi) {
                        self.fold_leaf(slot as usize, leaf_origin, a, b, fold);
                    }
                }
            }
        }
    }

    /// Folds leaf `idx` over `lo..=hi` (inside the leaf).
    fn fold_leaf(&self, idx: usize, origin: IVec3, lo: IVec3, hi: IVec3, fold: &mut impl BoxFold<T>) {
        if lo == origin && hi == origin + IVec3::splat(LEAF_DIM - 1) && fold.whole(NodeLevel::Leaf, idx) {
            return;
        }
        let values = self.leaf_values.get(idx * LEAF_VOXELS..(idx + 1) * LEAF_VOXELS).unwrap_or(&[]);
        for x in lo.x..=hi.x {
            for y in lo.y..=hi.y {
                for z in lo.z..=hi.z {
                    if let Some(&v) = values.get(leaf_offset(IVec3::new(x, y, z))) {
                        fold.value(v);
                    }
                }
            }
        }
    }
}

/// A lookup cursor over a [`FloatGrid`] that remembers the last 8³ block it resolved (a leaf,
/// or the constant of a tile or background region) and the last 128³ block (a lower node or
/// a constant), so neighbouring blocks resolve without going through the root.
pub struct FloatAccessor<'a> {
    grid: &'a FloatGrid,
    key: IVec3,
    cached: Resolved<f32>,
    lower_key: IVec3,
    lower: Resolved<f32>,
}

impl FloatAccessor<'_> {
    /// Resolves (and caches) the 8³ block containing `ijk`.
    #[inline]
    fn block(&mut self, ijk: IVec3) -> Resolved<f32> {
        let key = ijk & IVec3::splat(!(LEAF_DIM - 1));
        if key != self.key {
            self.key = key;
            self.cached = self.resolve_via_lower(ijk);
        }
        self.cached
    }

    /// Resolves the 8³ block containing `ijk` through the cached 128³ block.
    #[inline]
    fn resolve_via_lower(&mut self, ijk: IVec3) -> Resolved<f32> {
        let lower_key = ijk & IVec3::splat(!(LOWER_DIM - 1));
        if lower_key != self.lower_key {
            self.lower_key = lower_key;
            self.lower = self.grid.resolve_lower(ijk);
        }
        match self.lower {
            Resolved::Leaf(lower_idx) => self.grid.resolve_in_lower(lower_idx, ijk),
            constant => constant,
        }
    }

    /// The stored value at `ijk` (as [`SparseGrid::value`]).
    #[inline]
    pub fn value(&mut self, ijk: IVec3) -> f32 {
        match self.block(ijk) {
            Resolved::Leaf(leaf_idx) => self.grid.leaf_value(leaf_idx, leaf_offset(ijk)),
            Resolved::Const(value) => value,
        }
    }

    /// Trilinear interpolation at an index-space point (as [`FloatGrid::sample_trilinear`]),
    /// with a fast path when all 8 corners fall in one 8³ block.
    #[inline]
    pub fn sample_trilinear(&mut self, p_index: Vec3) -> f32 {
        let (base, f) = split_point(p_index);
        let local = base & IVec3::splat(LEAF_DIM - 1);
        if local.cmplt(IVec3::splat(LEAF_DIM - 1)).all() {
            match self.block(base) {
                Resolved::Const(value) => return trilinear([value; 8], f),
                Resolved::Leaf(leaf_idx) => {
                    let start = leaf_idx * LEAF_VOXELS + leaf_offset(base);
                    if let Some(v) = self.grid.leaf_values.get(start..start + 64 + 8 + 1 + 1) {
                        let corners = [v[0], v[1], v[8], v[9], v[64], v[65], v[72], v[73]];
                        return trilinear(corners, f);
                    }
                }
            }
        }
        // The corners straddle 8³ blocks (on the axes where the base voxel is the last of
        // its block): resolve each of the (at most 8) distinct blocks once. `bits` has one
        // bit per straddling axis; corner `k` lies in block `k & bits`.
        let edge = local.cmpeq(IVec3::splat(LEAF_DIM - 1));
        let bits = (usize::from(edge.x) << 2) | (usize::from(edge.y) << 1) | usize::from(edge.z);
        let mut blocks = [Resolved::Const(0.0f32); 8];
        blocks[0] = self.block(base);
        let (key, cached) = (self.key, self.cached);
        for (k, block) in blocks.iter_mut().enumerate().skip(1) {
            if k & !bits == 0 {
                *block = self.resolve_via_lower(base.saturating_add(CORNERS[k]));
            }
        }
        let mut corners = [0.0f32; 8];
        for (k, corner) in corners.iter_mut().enumerate() {
            let ijk = base.saturating_add(CORNERS[k]);
            *corner = match blocks[k & bits] {
                Resolved::Leaf(leaf_idx) => self.grid.leaf_value(leaf_idx, leaf_offset(ijk)),
                Resolved::Const(value) => value,
            };
        }
        (self.key, self.cached) = (key, cached);
        trilinear(corners, f)
    }

    /// Trilinear interpolation at a world-space point.
    pub fn sample_world(&mut self, p_world: DVec3) -> f32 {
        let p = self.grid.world_to_index.transform_point3(p_world).as_vec3();
        self.sample_trilinear(p)
    }
}

/// Sampling a vec3 grid (vec3s files, float or half): trilinear interpolation of each
/// component, the same reconstruction as [`FloatGrid::sample_trilinear`].
impl SparseGrid<[f32; 3]> {
    /// Trilinear interpolation at an index-space point (voxel centres at integer
    /// coordinates; regions outside the tree give the background), component by component.
    pub fn sample_trilinear(&self, p_index: Vec3) -> [f32; 3] {
        let (base, f) = split_point(p_index);
        let corners = CORNERS.map(|d| self.value(base.saturating_add(d)));
        [0, 1, 2].map(|c| trilinear(corners.map(|v| v[c]), f))
    }

    /// Per component, the largest finite value stored anywhere in the grid (leaf voxels,
    /// tiles and the background; `-inf` where there is none): an upper bound of every
    /// trilinear lookup's finite components, up to the lookup's f32 rounding.
    pub fn component_max(&self) -> [f32; 3] {
        let mut max = [f32::NEG_INFINITY; 3];
        let values = self
            .leaf_values
            .iter()
            .chain(self.tile_values.iter())
            .chain(std::iter::once(&self.background));
        for v in values {
            for c in 0..3 {
                if v[c].is_finite() && v[c] > max[c] {
                    max[c] = v[c];
                }
            }
        }
        max
    }

    /// Per component, min/max of every finite value stored in the inclusive index box
    /// `lo..=hi`, including the background where the box leaves the tree (the values a
    /// trilinear lookup inside the box shrunk by a voxel interpolates between). Visits every
    /// covered voxel: a vec3 grid keeps no per-node ranges.
    pub fn component_ranges(&self, lo: IVec3, hi: IVec3) -> [ValueRange; 3] {
        let mut fold = ComponentFold {
            ranges: [ValueRange::EMPTY; 3],
        };
        self.fold_box(lo, hi, &mut fold);
        fold.ranges
    }
}

/// Velocity fields (motion blur, issue 14): sampling that reads non-finite components as
/// zero and knows OpenVDB's staggered (face-centred) layout, and the bound of the values a
/// lookup can return.
impl SparseGrid<[f32; 3]> {
    /// The vector at index-space point `p`, each non-finite stored component read as 0.
    /// A cell-centred grid is interpolated trilinearly component by component; a staggered
    /// one (`class = staggered`, MAC layout: voxel `ijk`'s x component sits on the face at
    /// `ijk - (0.5, 0, 0)`, and so on) as OpenVDB's `StaggeredBoxSampler`: component `c`
    /// interpolated trilinearly at `p + 0.5 e_c`.
    pub fn sample_vector_finite(&self, p: Vec3, staggered: bool) -> [f32; 3] {
        let finite = |x: f32| if x.is_finite() { x } else { 0.0 };
        if !staggered {
            let (base, f) = split_point(p);
            let corners = CORNERS.map(|d| self.value(base.saturating_add(d)));
            return [0, 1, 2].map(|c| trilinear(corners.map(|v| finite(v[c])), f));
        }
        [0, 1, 2].map(|c| {
            let mut q = p;
            q[c] += 0.5;
            let (base, f) = split_point(q);
            trilinear(CORNERS.map(|d| finite(self.value(base.saturating_add(d))[c])), f)
        })
    }

    /// The largest magnitude of each component over every stored value (leaf voxels,
    /// tiles and the background), non-finite components left out: no lookup of
    /// [`Self::sample_vector_finite`] returns a component larger in magnitude.
    pub fn component_abs_max(&self) -> [f32; 3] {
        let mut max = [0.0f32; 3];
        let values = self
            .leaf_values
            .iter()
            .chain(&self.tile_values)
            .chain(std::iter::once(&self.background));
        for v in values {
            for c in 0..3 {
                if v[c].is_finite() {
                    max[c] = max[c].max(v[c].abs());
                }
            }
        }
        max
    }

    /// [`Self::component_abs_max`] over the values stored in the inclusive index box
    /// `lo..=hi` (leaf voxels, active or not, and tiles meeting it; the background where the
    /// box leaves the tree): no lookup of [`Self::sample_vector_finite`] whose corners all
    /// lie in the box returns a component larger in magnitude. Work: the tree's nodes
    /// meeting the box and the box's voxels inside leaves (motion blur's per-block majorant
    /// dilation, issue 14).
    pub fn component_abs_max_in(&self, lo: IVec3, hi: IVec3) -> [f32; 3] {
        self.component_ranges(lo, hi)
            .map(|r| if r.is_empty() { 0.0 } else { r.min.abs().max(r.max.abs()) })
    }
}
