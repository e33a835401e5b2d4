//! Majorants: conservative upper bounds of sigma_t over cells of a coarse grid, and the
//! DDA that walks a ray through them.
//!
//! Each cell covers `cell`^3 voxels of index space; its majorant is `density_scale` times the
//! largest finite value a trilinear lookup anywhere inside the cell can reach: the stored
//! values of the voxels `[lo, lo + cell]` (inclusive, i.e. the cell's voxels plus the
//! one-voxel border on the far side that trilinear interpolation reads). Cells whose
//! majorant is zero are skipped by the trackers without sampling.
//!
//! Each cell also keeps a *minorant*, a lower bound of sigma_t over it (the smallest value
//! of the same footprint, padded for the renderer's f32 arithmetic; zero for a grid that
//! holds any non-finite value, since those reconstruct as zero). Ratio tracking uses it as
//! the control extinction of residual ratio tracking, and delta tracking accepts a
//! collision whose random number falls below it without looking the density up.

use brume_vdb::{FloatGrid, IVec3, ValueRange};
use glam::{DVec3, I64Vec3, Vec3};

use crate::tracking::MajorantSegment;

/// The largest number of cells a majorant grid may hold; coarser cells beyond it (any
/// index box of the `i32` range fits: cells grow up to 2^33 voxels). Cells wider than 8
/// voxels are subdivided along the ray where they are optically thick (see [`Dda`]), so
/// empty index space costs a handful of range queries per level, not a cell per 8 voxels.
const MAX_CELLS: i64 = 1 << 21;

/// A dense grid of per-cell majorants over a medium's index-space bounds.
#[derive(Clone, Debug)]
pub struct MajorantGrid {
    /// The first cell's index corner (`i64`: bounds one voxel beyond the `i32` range).
    origin: I64Vec3,
    cell: i64,
    dims: [i32; 3],
    /// Per cell, x slowest: (majorant, minorant).
    cells: Vec<[f32; 2]>,
}

/// Relative pad of a minorant against the f32 rounding of a trilinear lookup (a few ulps
/// of the largest corner value, with margin).
const MINORANT_PAD: f32 = 1e-5;

/// The minorant of a footprint whose finite values span `range` (at `scale` per unit).
fn minorant(min: f32, max: f32, scale: f32) -> f32 {
    let m = min - MINORANT_PAD * max.abs();
    if m > 0.0 && m.is_finite() { (scale * m).min(f32::MAX) } else { 0.0 }
}

/// Extinction from a reconstructed density value: `scale · d` for positive finite `d`,
/// saturated at `f32::MAX` (an overflowing product is the largest finite extinction, never
/// infinity), zero otherwise. The one definition both the trackers' lookups
/// ([`crate::GridMedium::sigma_t`]) and the exact steps of the DDA use.
#[inline]
pub(crate) fn extinction(scale: f32, d: f32) -> f32 {
    if d > 0.0 && d.is_finite() { (scale * d).min(f32::MAX) } else { 0.0 }
}

/// The majorant of a footprint whose largest finite value is `max`, saturated like
/// [`extinction`] (so it stays `>=` every extinction a lookup can return).
#[inline]
fn majorant_of(scale: f32, max: f32) -> f32 {
    if max.is_finite() {
        (scale * max.max(0.0)).min(f32::MAX)
    } else {
        0.0
    }
}

/// Index coordinates from which the f32 lookup point may lie more than 1/32 voxel off the
/// exact one (2^19): boxes are grown there ([`f32_slack`]) and the fine level stops
/// relying on its sub-voxel pad. Real grids lie well inside; only adversarial ones reach it.
const FAR: f64 = (1u32 << 19) as f64;

/// Voxels by which a box at index coordinates up to `max_abs` must grow to contain every
/// f32 lookup point of the rays inside it: 0 below [`FAR`], else a little over the f32
/// rounding error `max_abs · 2^-24` (129 voxels at 2^31).
fn f32_slack(max_abs: f64) -> i64 {
    if max_abs < FAR {
        0
    } else {
        (max_abs * f64::powi(2.0, -23)).ceil() as i64 + 1
    }
}

/// The value range of `density` over the inclusive index box `lo..=hi` (`i64`, any size),
/// grown by [`f32_slack`] far from the origin and clipped to the `i32` range (the
/// background is included when the box leaves it, conservatively).
pub(crate) fn box_range(density: &FloatGrid, lo: I64Vec3, hi: I64Vec3) -> ValueRange {
    let slack = f32_slack(lo.abs().max(hi.abs()).max_element() as f64);
    clipped_range(density, lo - I64Vec3::splat(slack), hi + I64Vec3::splat(slack))
}

/// The value range over `lo..=hi` clipped to the `i32` range (background included when
/// clipped).
fn clipped_range(density: &FloatGrid, lo: I64Vec3, hi: I64Vec3) -> ValueRange {
    let (min, max) = (I64Vec3::splat(i64::from(i32::MIN)), I64Vec3::splat(i64::from(i32::MAX)));
    let (a, b) = (lo.clamp(min, max), hi.clamp(min, max));
    let mut range = density.value_range(a.as_ivec3(), b.as_ivec3());
    if a != lo || b != hi {
        range.include(density.background());
    }
    range
}

/// A conservative, cheap [`box_range`] for the render-time levels of the DDA: the box
/// (grown by [`f32_slack`]) is widened to whole VDB nodes of the size its extent calls for
/// (4096 from 4096 voxels, 128 from 64, else 8), so the range query reads per-node ranges
/// only — at most a few hundred of them — instead of scanning the voxels of the partly
/// covered nodes along the box's faces.
pub(crate) fn node_aligned_range(density: &FloatGrid, lo: I64Vec3, hi: I64Vec3) -> ValueRange {
    let slack = f32_slack(lo.abs().max(hi.abs()).max_element() as f64);
    let (lo, hi) = (lo - I64Vec3::splat(slack), hi + I64Vec3::splat(slack));
    let extent = (hi - lo).max_element();
    let g = if extent >= 4096 {
        4096
    } else if extent >= 64 {
        128
    } else {
        8
    };
    let g = I64Vec3::splat(g);
    let lo = lo.div_euclid(g) * g;
    let hi = (hi.div_euclid(g) + I64Vec3::ONE) * g - I64Vec3::ONE;
    clipped_range(density, lo, hi)
}

/// `v` clamped to the `i32` range (the lookups saturate their corners the same way).
#[inline]
fn clamp_i32(v: I64Vec3) -> IVec3 {
    v.clamp(I64Vec3::splat(i64::from(i32::MIN)), I64Vec3::splat(i64::from(i32::MAX)))
        .as_ivec3()
}

impl MajorantGrid {
    /// Builds the grid over the continuous index box `[lo, hi]` (integers, `i64`: any box
    /// of the `i32` range grown by a voxel). `floor` is a lower bound applied in cells where
    /// `needs_floor(cell_lo, cell_hi)` says so (used to give emitting, non-absorbing regions
    /// collisions at which emission is gathered).
    pub fn build(
        density: &FloatGrid,
        density_scale: f32,
        lo: I64Vec3,
        hi: I64Vec3,
        floor: f32,
        needs_floor: &dyn Fn(I64Vec3, I64Vec3) -> bool,
    ) -> Self {
        let extent = (hi - lo).max(I64Vec3::ONE);
        let mut cell = 8i64;
        while (0..3).map(|a| i128::from(extent[a] / cell + 2)).product::<i128>() > i128::from(MAX_CELLS) {
            cell *= 2;
        }
        let origin = lo.div_euclid(I64Vec3::splat(cell)) * cell;
        let dims = [0, 1, 2].map(|a| (((hi[a] - origin[a]) + cell - 1).div_euclid(cell).max(1)) as i32);
        let n_cells = dims.iter().map(|&n| n as usize).product();
        let mut cells = Vec::with_capacity(n_cells);
        // Non-finite voxels reconstruct as zero anywhere near them: no minorant at all.
        let finite = density.nonfinite_count() == 0;
        for x in 0..dims[0] {
            for y in 0..dims[1] {
                for z in 0..dims[2] {
                    let c_lo = origin + I64Vec3::new(x.into(), y.into(), z.into()) * cell;
                    let c_hi = c_lo + I64Vec3::splat(cell);
                    let range = box_range(density, c_lo, c_hi);
                    let mut s = majorant_of(density_scale, range.max);
                    if floor > 0.0 && s < floor && needs_floor(c_lo, c_hi) {
                        s = floor;
                    }
                    let m = if finite {
                        minorant(range.min, range.max, density_scale).min(s)
                    } else {
                        0.0
                    };
                    cells.push([s, m]);
                }
            }
        }
        MajorantGrid { origin, cell, dims, cells }
    }

    /// Heap bytes of the cell array (at most `MAX_CELLS` cells of 8 bytes: 16 MiB).
    pub fn memory_bytes(&self) -> usize {
        self.cells.capacity() * std::mem::size_of::<[f32; 2]>()
    }

    /// Cell edge length in voxels.
    pub fn cell_size(&self) -> i64 {
        self.cell
    }

    /// Number of cells per axis.
    pub fn dims(&self) -> [i32; 3] {
        self.dims
    }

    /// The largest majorant of the grid.
    pub fn max_sigma(&self) -> f32 {
        self.cells.iter().map(|c| c[0]).fold(0.0, f32::max)
    }

    /// The majorant of the cell containing index-space point `p` (0 outside the grid).
    pub fn sigma_at(&self, p: DVec3) -> f32 {
        let c = ((p - self.origin.as_dvec3()) / self.cell as f64).floor();
        let idx = [c.x, c.y, c.z];
        if (0..3).any(|a| idx[a] < 0.0 || idx[a] >= f64::from(self.dims[a])) {
            return 0.0;
        }
        self.cells[self.linear(idx[0] as i32, idx[1] as i32, idx[2] as i32)][0]
    }

    #[inline]
    fn linear(&self, x: i32, y: i32, z: i32) -> usize {
        let (ny, nz) = (self.dims[1] as usize, self.dims[2] as usize);
        (x as usize * ny + y as usize) * nz + z as usize
    }

    /// The majorant segments of the index-space ray `o + t d` over `[t_min, t_max]`.
    /// With `refine` (the density grid and its scale), optically thick cells are walked
    /// voxel cell by voxel cell with exact per-cell majorants (see [`Dda`]).
    /// `inv_d` is `1 / d` componentwise.
    pub fn segments<'a>(
        &'a self,
        o: DVec3,
        d: DVec3,
        inv_d: DVec3,
        t_min: f64,
        t_max: f64,
        refine: Option<(&'a FloatGrid, f32)>,
    ) -> Dda<'a> {
        Dda::new(self, o, d, inv_d, t_min, t_max, refine)
    }
}

/// The axis whose next cell boundary comes first.
#[inline]
fn min_axis(t_next: &[f64; 3]) -> usize {
    if t_next[0] < t_next[1] {
        if t_next[0] < t_next[2] { 0 } else { 2 }
    } else if t_next[1] < t_next[2] {
        1
    } else {
        2
    }
}

/// One axis of a DDA starting in cell `c` (unit cells) for the ray `o + t d` on that axis
/// (`inv = 1 / d`): the step direction, the parameter of the first boundary crossing, and
/// the parameter between crossings (infinite along a zero direction component).
#[inline]
fn axis_start(c: f64, o: f64, d: f64, inv: f64) -> (i32, f64, f64) {
    if d > 0.0 {
        (1, (c + 1.0 - o) * inv, inv)
    } else if d < 0.0 {
        (-1, (c - o) * inv, -inv)
    } else {
        (0, f64::INFINITY, f64::INFINITY)
    }
}

/// `x.floor()`: one instruction with SSE4.1 (x86-64-v2 and up); without it, no libm call
/// (exact for |x| < 2^53; saturating beyond, NaN to 0; callers clamp the cell anyway).
#[inline]
fn fast_floor(x: f64) -> f64 {
    if cfg!(any(target_feature = "sse4.1", not(target_arch = "x86_64"))) {
        x.floor()
    } else {
        let t = x as i64 as f64;
        if t > x { t - 1.0 } else { t }
    }
}

/// Expected number of tentative collisions in a coarse segment above which the DDA
/// descends to voxel cells.
const REFINE_TAU: f64 = 4.0;

/// Bisection depth limit of a lattice cell's pieces.
const MAX_DEPTH: u8 = 30;

/// Depth from which pieces are bounded by [`FineDda::tight_bounds`] (the pads of the first
/// levels stay as they were: real densities never bisect this deep, so their images are
/// unchanged).
const TIGHT_DEPTH: u8 = 24;

/// Off: [`FineDda::tight_bounds`] misses an error term (a lookup point rounded across a cell
/// face reads the neighbour's slope; `tests/tests/majorant.rs` found a minorant 7e-5 too
/// high on cloud.vdb at 1e20), so deep pieces keep the conservative pads. Kept for the
/// follow-up that adds the neighbour cells' slopes.
const TIGHT_PADS: bool = false;

/// Marks a piece on the fine stack that is emitted as it is (an exact step).
const FINAL: u8 = u8::MAX;

/// The most f32 lookup points a thick piece may hold for it to be split into exact steps
/// (see [`FineDda`]); a piece is bisected down to this many.
const STEP_POINTS: u32 = 16;

/// The f32 index-space point the trackers look the density up at for parameter `t`:
/// exactly [`crate::medium::LocalRay::at`] (the same f64 operations, then the f32 cast).
#[inline]
fn lookup_point(o: DVec3, d: DVec3, t: f64) -> Vec3 {
    (o + d * t).as_vec3()
}

/// What a lookup at `p` reads: the lower corner voxel and the fractions, computed exactly
/// as brume-vdb's `split_point` does (saturating integer floor, then `p - base` in f32). Two
/// points with the same key give the same density.
#[allow(dead_code)]
#[inline]
fn lookup_key(p: Vec3) -> (IVec3, Vec3) {
    let floor = |x: f32| {
        let t = x as i32;
        t.saturating_sub(i32::from((t as f32) > x))
    };
    let base = IVec3::new(floor(p.x), floor(p.y), floor(p.z));
    (base, p - base.as_vec3())
}

/// `x` as a key whose unsigned order is the order of the floats (finite values).
#[inline]
fn ord64(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 { !b } else { b | (1 << 63) }
}

/// The inverse of [`ord64`].
#[inline]
fn unord64(k: u64) -> f64 {
    f64::from_bits(if k >> 63 == 1 { k & !(1 << 63) } else { !k })
}

/// The distance from `a` to `b` in f32 steps (the number of f32 values after the first
/// one of the closed interval between them).
#[inline]
fn f32_steps(a: f32, b: f32) -> u32 {
    let key = |x: f32| {
        let b = x.to_bits();
        if b >> 31 == 1 { !b } else { b | (1 << 31) }
    };
    key(a).abs_diff(key(b))
}

/// The smallest parameter in `(t, t_end]` whose lookup key ([`lookup_key`]) differs from
/// `t`'s (`t_end` if none). Each coordinate of the lookup point is a monotone function of
/// `t` (f64 multiply, add and the f32 cast all round monotonically), and so is each
/// (base, fraction) pair in lexicographic order, so the parameters sharing `t`'s key form an
/// interval and bisection on the f64 bit patterns finds its end exactly, in at most 64 steps.
fn next_point_change(o: DVec3, d: DVec3, t: f64, t_end: f64) -> f64 {
    let key = |t: f64| lookup_point(o, d, t);
    let p = key(t);
    if key(t_end) == p {
        return t_end;
    }
    let (mut lo, mut hi) = (ord64(t), ord64(t_end));
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if key(unord64(mid)) == p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    unord64(hi)
}

/// A hierarchical 3D DDA (Amanatides & Woo 1987) over a [`MajorantGrid`], yielding one
/// segment per coarse cell — or, where a coarse segment is optically thick
/// (`sigma_maj · length > REFINE_TAU`), finer ones:
/// - a coarse cell wider than 8 voxels (grids whose index bounds are too large for 8-voxel
///   cells within `MAX_CELLS`) is split into 8³ sub-cells (of at least 8 voxels), each
///   bounded by a range query on the VDB tree (per-node ranges: empty index space costs one
///   query per sub-cell the ray crosses), recursively while thick, down to 8-voxel cells;
/// - a thick 8-voxel cell is walked lattice cell by lattice cell (the unit cube between
///   eight voxel centres, over which the trilinear reconstruction is bounded by the largest
///   of its eight corner values), bisected where still thick (see [`FineDda`]), down to
///   exact steps.
///
/// The fine level keeps huge densities cheap: the empty part of a boundary cell is skipped
/// analytically instead of being crossed by millions of null collisions, and where even a
/// piece a few f32 steps long is thick the segments are the exact extinctions the lookups
/// return (see [`FineDda`]).
#[derive(Clone, Debug)]
pub struct Dda<'a> {
    grid: &'a MajorantGrid,
    refine: Option<(&'a FloatGrid, f32)>,
    o: DVec3,
    d: DVec3,
    fine: Option<Box<FineDda>>,
    /// The sub-cell walks of thick coarse cells wider than 8 voxels, innermost last.
    mid: Vec<SubWalk>,
    walk: CoarseWalk,
    t: f64,
    t_max: f64,
    done: bool,
}

/// The coarse level's walk: a linear cell index stepped by per-axis strides, and the
/// number of boundary crossings left on each axis before the walk leaves the grid.
#[derive(Clone, Debug)]
struct CoarseWalk {
    index: isize,
    stride: [isize; 3],
    left: [i32; 3],
    t_next: [f64; 3],
    t_delta: [f64; 3],
}

/// The per-axis state of a unit-cell DDA walk (cells in `i64`: any index coordinate).
#[derive(Clone, Debug)]
struct CellWalk {
    cell: [i64; 3],
    step: [i64; 3],
    t_next: [f64; 3],
    t_delta: [f64; 3],
}

impl CellWalk {
    /// Starts in the unit cell containing `p` for the ray `o + t d` (each cell coordinate
    /// clamped to ±2^40, far outside any index bounds).
    fn new(o: DVec3, d: DVec3, p: DVec3) -> Self {
        let inv_d = DVec3::ONE / d;
        let mut walk = CellWalk {
            cell: [0; 3],
            step: [0; 3],
            t_next: [f64::INFINITY; 3],
            t_delta: [f64::INFINITY; 3],
        };
        for a in 0..3 {
            let c = fast_floor(p[a]).clamp(-1.0e12, 1.0e12);
            walk.cell[a] = c as i64;
            let (step, t_next, t_delta) = axis_start(c, o[a], d[a], inv_d[a]);
            (walk.step[a], walk.t_next[a], walk.t_delta[a]) = (i64::from(step), t_next, t_delta);
        }
        walk
    }

    /// Leaves the current cell: returns it, the axis crossed and the crossing's parameter.
    #[inline]
    fn step(&mut self) -> ([i64; 3], usize, f64) {
        let cell = self.cell;
        let axis = min_axis(&self.t_next);
        let t_cross = self.t_next[axis];
        self.cell[axis] += self.step[axis];
        self.t_next[axis] += self.t_delta[axis];
        (cell, axis, t_cross)
    }
}

/// The walk through the sub-cells (of `size` voxels) of one thick cell, over `[t, t_max]`.
#[derive(Clone, Debug)]
struct SubWalk {
    /// Index corner of the sub-cell lattice (the parent cell's corner).
    origin: I64Vec3,
    size: i64,
    walk: CellWalk,
    t: f64,
    t_max: f64,
}

impl SubWalk {
    /// The walk through the sub-cells of the `size`-voxel cell at `origin` over `[t0, t1]`.
    fn new(origin: I64Vec3, size: i64, o: DVec3, d: DVec3, t0: f64, t1: f64) -> Self {
        let sub = (size / 8).max(8);
        let scale = 1.0 / sub as f64;
        let oc = (o - origin.as_dvec3()) * scale;
        let dc = d * scale;
        // The sub-cell the ray is in just after t0.
        let p = oc + dc * (t0 + (t1 - t0) * 1e-6);
        SubWalk {
            origin,
            size: sub,
            walk: CellWalk::new(oc, dc, p),
            t: t0,
            t_max: t1,
        }
    }
}

impl<'a> Dda<'a> {
    fn new(grid: &'a MajorantGrid, o: DVec3, d: DVec3, inv_d: DVec3, t_min: f64, t_max: f64, refine: Option<(&'a FloatGrid, f32)>) -> Self {
        let cell = grid.cell as f64;
        let scale = 1.0 / cell;
        // Ray in cell units, relative to the grid origin (a local frame keeps precision).
        let oc = (o - grid.origin.as_dvec3()) * scale;
        let dc = d * scale;
        let p = oc + dc * t_min;
        let inv = inv_d * cell;
        let axis_stride = [(grid.dims[1] as isize) * (grid.dims[2] as isize), grid.dims[2] as isize, 1];
        let mut coarse = CoarseWalk {
            index: 0,
            stride: [0; 3],
            left: [i32::MAX; 3],
            t_next: [f64::INFINITY; 3],
            t_delta: [f64::INFINITY; 3],
        };
        for a in 0..3 {
            // The start cell, clamped into the grid (the entry point may round outside).
            let c = fast_floor(p[a]).clamp(0.0, f64::from(grid.dims[a] - 1));
            let ci = c as i32;
            coarse.index += ci as isize * axis_stride[a];
            if dc[a] > 0.0 {
                coarse.stride[a] = axis_stride[a];
                coarse.left[a] = grid.dims[a] - 1 - ci;
                coarse.t_next[a] = (c + 1.0 - oc[a]) * inv[a];
                coarse.t_delta[a] = inv[a];
            } else if dc[a] < 0.0 {
                coarse.stride[a] = -axis_stride[a];
                coarse.left[a] = ci;
                coarse.t_next[a] = (c - oc[a]) * inv[a];
                coarse.t_delta[a] = -inv[a];
            }
        }
        Dda {
            grid,
            refine,
            o,
            d,
            fine: None,
            mid: Vec::new(),
            walk: coarse,
            t: t_min,
            t_max,
            done: !(t_min < t_max),
        }
    }

    /// The next coarse segment, with the index of its cell.
    #[inline]
    fn next_coarse(&mut self) -> Option<(MajorantSegment, isize)> {
        if self.done {
            return None;
        }
        let w = &mut self.walk;
        let axis = min_axis(&w.t_next);
        let t_end = w.t_next[axis].min(self.t_max);
        let index = w.index;
        let [sigma_maj, sigma_min] = self.grid.cells.get(w.index as usize).copied().unwrap_or([0.0; 2]);
        let segment = MajorantSegment {
            t_min: self.t,
            t_max: t_end,
            sigma_maj: f64::from(sigma_maj),
            sigma_min: f64::from(sigma_min),
        };
        self.t = t_end;
        w.index += w.stride[axis];
        w.t_next[axis] += w.t_delta[axis];
        w.left[axis] -= 1;
        if t_end >= self.t_max || w.left[axis] < 0 {
            self.done = true;
        }
        Some((segment, index))
    }

    /// The index corner of coarse cell `index`.
    fn coarse_origin(&self, index: isize) -> I64Vec3 {
        let (ny, nz) = (self.grid.dims[1] as i64, self.grid.dims[2] as i64);
        let i = index as i64;
        I64Vec3::new(i / (ny * nz), (i / nz) % ny, i % nz) * self.grid.cell + self.grid.origin
    }

    /// The next segment of the innermost sub-cell walk (pushing and popping walks), or
    /// `None` when every walk is done.
    fn next_mid(&mut self, density: &FloatGrid, scale: f32) -> Option<MajorantSegment> {
        let finite = density.nonfinite_count() == 0;
        while let Some(walk) = self.mid.last_mut() {
            if !(walk.t < walk.t_max) {
                self.mid.pop();
                continue;
            }
            let (cell, _, t_cross) = walk.walk.step();
            let t0 = walk.t;
            let t1 = t_cross.min(walk.t_max).max(t0);
            walk.t = t1;
            let size = walk.size;
            let lo = walk.origin + I64Vec3::from_array(cell) * size;
            // 8-voxel cells get the build's exact footprint range (the majorants of a
            // grid small enough for 8-voxel coarse cells), wider ones whole-node bounds.
            let hi = lo + I64Vec3::splat(size);
            let range = if size > 8 {
                node_aligned_range(density, lo, hi)
            } else {
                box_range(density, lo, hi)
            };
            let sigma = majorant_of(scale, range.max);
            let sigma_min = if finite {
                minorant(range.min, range.max, scale).min(sigma)
            } else {
                0.0
            };
            let seg = MajorantSegment {
                t_min: t0,
                t_max: t1,
                sigma_maj: f64::from(sigma),
                sigma_min: f64::from(sigma_min),
            };
            // Non-empty sub-cells wider than 8 voxels are always subdivided (their bounds
            // are loose: whole nodes), thick 8-voxel ones go to the lattice level.
            if size > 8 && seg.sigma_maj > 0.0 && t1 > t0 {
                self.mid.push(SubWalk::new(lo, size, self.o, self.d, t0, t1));
                continue;
            }
            if seg.sigma_maj * (t1 - t0) > REFINE_TAU && t1 > t0 {
                let mut fine = Box::new(FineDda::new(self.o, self.d, t0, t1));
                if let Some(first) = fine.next(density, scale, self.o, self.d) {
                    self.fine = Some(fine);
                    return Some(first);
                }
                continue;
            }
            return Some(seg);
        }
        None
    }
}

/// The voxel-cell level of the DDA over one thick coarse segment.
///
/// Inside a lattice cell the trilinear reconstruction is multilinear, so its maximum over
/// any axis-aligned box in the cell is attained at one of the box's corners. A piece of
/// the ray whose majorant is still thick is bisected, each half bounded by the maximum
/// over the corners of its own bounding box, until `sigma_maj · length <= REFINE_TAU`
/// (or 30 levels): a density ramp from 0 to a huge value costs a handful of pieces, not
/// a million null collisions.
///
/// **Exact steps.** The bounds are padded for the f32 lookup point, so near a zero of the
/// density (where the minorant is 0) bisection cannot make a piece both thin and tight once
/// the density is so high that a piece a few f32 steps long is still thick. There, the
/// piece is split at the parameters where the f32 lookup point changes
/// ([`next_point_change`]); on each step the lookup — and so the extinction the trackers
/// see — is one value, computed here by the trackers' own function, and the step is
/// emitted with majorant = minorant = that value. Delta tracking then accepts the first
/// tentative collision without a lookup, and ratio tracking multiplies by
/// `exp(-sigma · length)` (exactly 0 in f64 beyond an optical depth of ~745): no
/// approximation, no null collisions, at most `STEP_POINTS` steps per piece.
///
/// **What is left.** A piece still thick and loose at the depth limit (2^-30 of a lattice
/// cell) with more than `STEP_POINTS` lookup keys keeps its conservative bound (exact, but
/// costly to track). It needs a density zero where a coordinate is within ~2^-6 of an
/// index plane 0 (dense f32 fractions) under a huge extinction: cloud.vdb renders at 1e20
/// (a few seconds at 32x24x4) but not at 1e30.
#[derive(Clone, Debug)]
struct FineDda {
    walk: CellWalk,
    t: f64,
    t_max: f64,
    /// The lattice cell the pieces on the stack belong to, and its eight corner values
    /// (non-finite as 0), x slowest.
    piece_cell: I64Vec3,
    corners: [f32; 8],
    /// Pieces of the current cell still to emit, last one first:
    /// (t0, t1, sigma_maj, sigma_min, depth); depth `FINAL` marks an exact step.
    stack: Vec<(f64, f64, f64, f64, u8)>,
    /// False once a cell of the walk had a non-finite corner (no minorants from then on).
    finite: bool,
}

impl FineDda {
    fn new(o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> Self {
        // The cell the ray is in just after t_min.
        let p = o + d * (t_min + (t_max - t_min) * 1e-6);
        FineDda {
            walk: CellWalk::new(o, d, p),
            t: t_min,
            t_max,
            piece_cell: I64Vec3::ZERO,
            corners: [0.0; 8],
            stack: Vec::new(),
            finite: true,
        }
    }

    /// Smallest and largest trilinear value over the cell-local box spanned by `a` and `b`.
    fn box_min_max(&self, a: DVec3, b: DVec3) -> (f64, f64) {
        let lo = a.min(b).clamp(DVec3::ZERO, DVec3::ONE);
        let hi = a.max(b).clamp(DVec3::ZERO, DVec3::ONE);
        let c = &self.corners;
        let mut m = f64::NEG_INFINITY;
        let mut n = f64::INFINITY;
        for k in 0..8 {
            let x = if k & 4 == 0 { lo.x } else { hi.x };
            let y = if k & 2 == 0 { lo.y } else { hi.y };
            let z = if k & 1 == 0 { lo.z } else { hi.z };
            let lerp = |v0: f32, v1: f32, t: f64| f64::from(v0) + (f64::from(v1) - f64::from(v0)) * t;
            let x00 = lerp(c[0], c[4], x);
            let x01 = lerp(c[1], c[5], x);
            let x10 = lerp(c[2], c[6], x);
            let x11 = lerp(c[3], c[7], x);
            let v = (x00 + (x10 - x00) * y) + ((x01 + (x11 - x01) * y) - (x00 + (x10 - x00) * y)) * z;
            m = m.max(v);
            n = n.min(v);
        }
        (n, m)
    }

    /// Bounds of what the f32 lookups return over the piece `[t0, t1]`: the exact
    /// trilinear range over the piece's box, widened by the slope over the box (largest
    /// |∂v/∂a| at its corners) times each axis's error of the lookup point — its f32
    /// rounding `|p|·2^-24`, the f64 error of `o + d t`, and the rounding of the fraction
    /// `p - base`, exact (Sterbenz) except in the cell at -1 — plus the f32 interpolation's
    /// rounding, 2^-19 of the largest intermediate over the box (three lerps of a few ulps each). All terms shrink with the
    /// values near a density zero, so the pieces become tight instead of hitting the depth
    /// limit.
    fn tight_bounds(&self, o: DVec3, d: DVec3, t0: f64, t1: f64) -> (f64, f64) {
        let origin = self.piece_cell.as_dvec3();
        let (pa, pb) = (o + d * t0 - origin, o + d * t1 - origin);
        let lo = pa.min(pb).clamp(DVec3::ZERO, DVec3::ONE);
        let hi = pa.max(pb).clamp(DVec3::ZERO, DVec3::ONE);
        let c = self.corners.map(f64::from);
        let lerp = |v0: f64, v1: f64, t: f64| v0 + (v1 - v0) * t;
        let (mut vmin, mut vmax, mut inter) = (f64::INFINITY, f64::NEG_INFINITY, 0.0f64);
        let mut grad = [0.0f64; 3];
        for k in 0..8 {
            let x = if k & 4 == 0 { lo.x } else { hi.x };
            let y = if k & 2 == 0 { lo.y } else { hi.y };
            let z = if k & 1 == 0 { lo.z } else { hi.z };
            let (x00, x01, x10, x11) = (lerp(c[0], c[4], x), lerp(c[1], c[5], x), lerp(c[2], c[6], x), lerp(c[3], c[7], x));
            let (y0, y1) = (lerp(x00, x10, y), lerp(x01, x11, y));
            let v = lerp(y0, y1, z);
            vmin = vmin.min(v);
            vmax = vmax.max(v);
            inter = [x00, x01, x10, x11, y0, y1, v].iter().fold(inter, |m, w| m.max(w.abs()));
            // Partial derivatives (each multilinear in the other two coordinates).
            let dx = lerp(lerp(c[4] - c[0], c[6] - c[2], y), lerp(c[5] - c[1], c[7] - c[3], y), z);
            let dz = y1 - y0;
            let dy = lerp(x10 - x00, x11 - x01, z);
            grad = [grad[0].max(dx.abs()), grad[1].max(dy.abs()), grad[2].max(dz.abs())];
        }
        let p = (o + d * t0).abs().max((o + d * t1).abs());
        let f64_err = (o.abs() + (d * t0).abs().max((d * t1).abs())) * 2f64.powi(-50);
        let mut pad = inter * 2f64.powi(-19);
        for a in 0..3 {
            let frac = if self.piece_cell[a] == -1 { 2f64.powi(-23) } else { 0.0 };
            pad += grad[a] * (p[a] * 2f64.powi(-23) + f64_err[a] + frac);
        }
        (vmin - pad, vmax + pad)
    }

    /// Pushes the exact steps of `[t0, t1]` (in reverse, so the first pops first).
    fn push_steps(&mut self, density: &FloatGrid, scale: f32, o: DVec3, d: DVec3, t0: f64, t1: f64) {
        let mut steps: smallvec::SmallVec<[(f64, f64, f64); 20]> = smallvec::SmallVec::new();
        let mut t = t0;
        while t < t1 {
            let end = next_point_change(o, d, t, t1);
            let sigma = f64::from(extinction(scale, density.sample_trilinear(lookup_point(o, d, t))));
            steps.push((t, end, sigma));
            t = end;
        }
        for &(a, b, sigma) in steps.iter().rev() {
            self.stack.push((a, b, sigma, sigma, FINAL));
        }
    }

    fn next(&mut self, density: &FloatGrid, scale: f32, o: DVec3, d: DVec3) -> Option<MajorantSegment> {
        loop {
            if let Some((t0, t1, sigma, sigma_min, depth)) = self.stack.pop() {
                if depth == FINAL {
                    return Some(MajorantSegment {
                        t_min: t0,
                        t_max: t1,
                        sigma_maj: sigma,
                        sigma_min,
                    });
                }
                // Bisect only where it pays: a thick piece whose null-collision fraction
                // (at most 1 - min/max) is still large.
                if sigma * (t1 - t0) > REFINE_TAU && sigma_min < 0.9 * sigma {
                    let (p0, p1) = (lookup_point(o, d, t0), lookup_point(o, d, t1));
                    let points = (0..3).map(|a| f32_steps(p0[a], p1[a])).sum::<u32>();
                    if points <= STEP_POINTS {
                        self.push_steps(density, scale, o, d, t0, t1);
                        continue;
                    }
                }
                if sigma * (t1 - t0) > REFINE_TAU && sigma_min < 0.9 * sigma && depth < MAX_DEPTH {
                    let tm = 0.5 * (t0 + t1);
                    let origin = self.piece_cell.as_dvec3();
                    let local = |t: f64| o + d * t - origin;
                    // Padded for the renderer's f32 evaluation: the f32 index point lies up
                    // to |p|·2^-24 voxels off the exact one, and the trilinear's slope is
                    // at most the largest corner value per voxel; plus 1e-5 relative for
                    // the f32 arithmetic of the interpolation itself.
                    let corner_max = self.corners.iter().fold(0.0f32, |m, v| m.max(v.abs()));
                    if depth >= TIGHT_DEPTH && TIGHT_PADS {
                        // Deep pieces (only extreme extinctions get here): pads from the
                        // piece's own error terms (see `tight_bounds`).
                        for (a, b) in [(tm, t1), (t0, tm)] {
                            let (lo, hi) = self.tight_bounds(o, d, a, b);
                            let bound = f64::from(scale) * (hi.max(0.0) * (1.0 + 1e-5));
                            let floor = (f64::from(scale) * lo * (1.0 - 1e-5)).max(0.0);
                            self.stack.push((a, b, bound, floor.min(bound), depth + 1));
                        }
                        continue;
                    }
                    let reach = (origin.abs().max_element() + 2.0) * 4.0 * f64::from(f32::EPSILON);
                    let pad = f64::from(corner_max) * reach;
                    let (lo_l, hi_l) = self.box_min_max(local(t0), local(tm));
                    let (lo_r, hi_r) = self.box_min_max(local(tm), local(t1));
                    let bound = |hi: f64| f64::from(scale) * ((hi + pad).max(0.0) * (1.0 + 1e-5));
                    let floor = |lo: f64| f64::from(scale) * (lo - pad - f64::from(MINORANT_PAD * corner_max)).max(0.0);
                    self.stack.push((tm, t1, bound(hi_r), floor(lo_r), depth + 1));
                    self.stack.push((t0, tm, bound(hi_l), floor(lo_l), depth + 1));
                    continue;
                }
                return Some(MajorantSegment {
                    t_min: t0,
                    t_max: t1,
                    sigma_maj: sigma,
                    sigma_min: if self.finite { sigma_min.min(sigma) } else { 0.0 },
                });
            }
            if !(self.t < self.t_max) {
                return None;
            }
            let (cell, _, t_cross) = self.walk.step();
            let t_end = t_cross.min(self.t_max).max(self.t);
            let lo = I64Vec3::from_array(cell);
            self.piece_cell = lo;
            if lo.abs().max_element() as f64 >= FAR {
                // Far from the origin the f32 lookup point may lie voxels away from the
                // cell: bound it by the range of the grown box, no minorant, no bisection
                // (a thick piece there holds few f32 points and goes to exact steps).
                let range = node_aligned_range(density, lo, lo + I64Vec3::ONE);
                let sigma = f64::from(majorant_of(scale, range.max));
                self.corners = [0.0; 8];
                self.finite = false;
                self.stack.push((self.t, t_end, sigma, 0.0, MAX_DEPTH));
                self.t = t_end;
                continue;
            }
            let mut max = 0.0f32;
            let mut min = f32::INFINITY;
            let mut nonfinite = false;
            for k in 0..8 {
                let v = density.value(clamp_i32(lo + I64Vec3::new((k >> 2) & 1, (k >> 1) & 1, k & 1)));
                nonfinite |= !v.is_finite();
                let v = if v.is_finite() { v } else { 0.0 };
                self.corners[k as usize] = v;
                max = max.max(v);
                min = min.min(v);
            }
            let sigma = f64::from(majorant_of(scale, max));
            self.finite &= !nonfinite;
            self.stack.push((self.t, t_end, sigma, f64::from(minorant(min, max, scale)), 0));
            self.t = t_end;
        }
    }
}

impl Iterator for Dda<'_> {
    type Item = MajorantSegment;

    #[inline(always)]
    fn next(&mut self) -> Option<MajorantSegment> {
        loop {
            if let Some(fine) = &mut self.fine {
                if let Some((density, scale)) = self.refine {
                    if let Some(seg) = fine.next(density, scale, self.o, self.d) {
                        return Some(seg);
                    }
                }
                self.fine = None;
            }
            if !self.mid.is_empty() {
                if let Some((density, scale)) = self.refine {
                    if let Some(seg) = self.next_mid(density, scale) {
                        return Some(seg);
                    }
                }
                self.mid.clear();
                // `next_mid` may have started a fine walk before its last sub-cell.
                continue;
            }
            let (seg, index) = self.next_coarse()?;
            if self.refine.is_some() && seg.sigma_maj * (seg.t_max - seg.t_min) > REFINE_TAU {
                if self.grid.cell > 8 {
                    // A wide thick cell: walk its sub-cells.
                    let origin = self.coarse_origin(index);
                    self.mid
                        .push(SubWalk::new(origin, self.grid.cell, self.o, self.d, seg.t_min, seg.t_max));
                } else {
                    self.fine = Some(Box::new(FineDda::new(self.o, self.d, seg.t_min, seg.t_max)));
                }
                continue;
            }
            return Some(seg);
        }
    }
}
