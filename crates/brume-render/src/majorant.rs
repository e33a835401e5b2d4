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
    /// Per cell, x slowest: (majorant, minorant). Shared (`Arc`) by the clones of the
    /// grid: instanced media with equal inputs hold one copy (`crate::majorant_cache`).
    cells: std::sync::Arc<[[f32; 2]]>,
    /// Per cell, the `cell_factor` its majorant was scaled by ([`MajorantGrid::build_dilated`]),
    /// which the refined levels apply too; empty without one (factor 1).
    factors: Vec<f32>,
    /// The density scale the grid was built with (the refined levels' scale at factor 1).
    density_scale: f32,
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
pub(crate) fn f32_slack(max_abs: f64) -> i64 {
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
        Self::build_dilated(density, density_scale, lo, hi, &|_, _| I64Vec3::ZERO, floor, needs_floor, None)
    }

    /// [`Self::build`] for a medium whose lookups may be displaced (motion blur's
    /// advection): the lookups of points in the cell over `[c_lo, c_hi]` move by up to
    /// `dilation(c_lo, c_hi)` voxels per axis, and the cell bounds the density of its box
    /// grown by that (and asks `needs_floor` about the grown box). Zero dilation is
    /// [`Self::build`] exactly.
    ///
    /// `cell_factor`, where extinction is `density_scale · density` times a per-point factor
    /// in [0, 1] (a colour grid's channel ratios), bounds that factor over a cell's box: the
    /// cell's majorant is scaled by it (`None`: factor 1 everywhere).
    #[allow(clippy::too_many_arguments)]
    pub fn build_dilated(
        density: &FloatGrid,
        density_scale: f32,
        lo: I64Vec3,
        hi: I64Vec3,
        dilation: &dyn Fn(I64Vec3, I64Vec3) -> I64Vec3,
        floor: f32,
        needs_floor: &dyn Fn(I64Vec3, I64Vec3) -> bool,
        cell_factor: Option<&dyn Fn(I64Vec3, I64Vec3) -> f32>,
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
        let mut factors = Vec::with_capacity(if cell_factor.is_some() { n_cells } else { 0 });
        // Non-finite voxels reconstruct as zero anywhere near them: no minorant at all.
        let finite = density.nonfinite_count() == 0;
        for x in 0..dims[0] {
            for y in 0..dims[1] {
                for z in 0..dims[2] {
                    let cell_lo = origin + I64Vec3::new(x.into(), y.into(), z.into()) * cell;
                    let dilation = dilation(cell_lo, cell_lo + I64Vec3::splat(cell));
                    let c_lo = cell_lo - dilation;
                    let c_hi = c_lo + I64Vec3::splat(cell) + 2 * dilation;
                    let range = box_range(density, c_lo, c_hi);
                    let scale = match cell_factor {
                        Some(factor) => {
                            // (A NaN factor counts as 1.)
                            let f = factor(c_lo, c_hi);
                            let f = if f >= 0.0 {
                                f.min(1.0)
                            } else if f.is_nan() {
                                1.0
                            } else {
                                0.0
                            };
                            factors.push(f);
                            density_scale * f
                        }
                        None => density_scale,
                    };
                    let mut s = majorant_of(scale, range.max);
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
        MajorantGrid {
            origin,
            cell,
            dims,
            cells: cells.into(),
            factors,
            density_scale,
        }
    }

    /// Heap bytes of the cell array (at most `MAX_CELLS` cells of 8 bytes, 12 with factors),
    /// which clones of this grid share.
    pub fn memory_bytes(&self) -> usize {
        self.cells.len() * std::mem::size_of::<[f32; 2]>() + self.factors.len() * std::mem::size_of::<f32>()
    }

    /// Whether `self` and `other` hold the same cell array (one shared copy).
    pub fn shares_cells(&self, other: &MajorantGrid) -> bool {
        std::sync::Arc::ptr_eq(&self.cells, &other.cells)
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

/// Depth from which pieces are bounded by [`FineDda::lookup_bounds`], the exact range of
/// what the f32 lookups of the piece can return (the pads of the first levels stay as they
/// were: real densities never bisect this deep, so their images are unchanged), and
/// bisected at the median f64 parameter, so that after at most 64 more levels a piece holds
/// at most [`STEP_POINTS`] f64 parameters and goes to exact steps.
const TIGHT_DEPTH: u8 = 24;

/// Depth limit of the tight levels (not reached: 64 halvings of the f64 parameters leave
/// one); also the depth of the pieces far from the origin, which are never bisected.
const TIGHT_MAX_DEPTH: u8 = TIGHT_DEPTH + 70;

/// Unit roundoff of f32.
const U32: f64 = 1.0 / (1u32 << 24) as f64;

/// A bound of the rounding error of brume-vdb's f32 `lerp(a, b, t) = a + (b - a) * t`
/// (three roundings) for inputs of magnitude `|a| <= ma`, `|a| + |b| <= mab`, `t <= th`,
/// beyond the error `max(ea, eb)` carried in from inputs that are themselves rounded.
#[inline]
fn lerp_err(ma: f64, mab: f64, th: f64) -> f64 {
    3.01 * U32 * (ma + mab * th)
}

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
    /// The least majorant of refined segments ([`Dda::with_floor`]).
    floor: f64,
    o: DVec3,
    d: DVec3,
    /// The lattice-level walk's storage, allocated once per ray and reused by every thick
    /// cell (`fine_on`: whether a walk is under way).
    fine: Option<Box<FineDda>>,
    fine_on: bool,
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
            floor: 0.0,
            o,
            d,
            fine: None,
            fine_on: false,
            mid: Vec::new(),
            walk: coarse,
            t: t_min,
            t_max,
            done: !(t_min < t_max),
        }
    }

    /// Gives every refined segment (the levels below the coarse cells) a majorant of at
    /// least `floor`: an emitting medium's floor ([`MajorantGrid::build`]), so that delta
    /// tracking still stops to gather emission where the density of a refined cell is zero.
    #[must_use]
    pub fn with_floor(mut self, floor: f32) -> Self {
        self.floor = f64::from(floor);
        self
    }

    /// Starts a lattice-level walk over `[t0, t1]` in the reused storage.
    #[inline]
    fn start_fine(&mut self, t0: f64, t1: f64) -> &mut FineDda {
        let walk = FineDda::new(self.o, self.d, t0, t1);
        self.fine_on = true;
        match &mut self.fine {
            Some(fine) => {
                **fine = walk;
                fine
            }
            none => none.insert(Box::new(walk)),
        }
    }

    /// A refined segment with the floor applied.
    #[inline]
    fn floored(&self, mut seg: MajorantSegment) -> MajorantSegment {
        if seg.sigma_maj < self.floor {
            seg.sigma_maj = self.floor;
        }
        seg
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
                let (o, d) = (self.o, self.d);
                if let Some(first) = self.start_fine(t0, t1).next(density, scale, o, d) {
                    return Some(first);
                }
                self.fine_on = false;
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
/// **Deep pieces.** From depth [`TIGHT_DEPTH`] on, a piece is bounded by exactly what its
/// f32 lookups can return ([`FineDda::lookup_bounds`]: no pad for the lookup point, the
/// interpolation's rounding bounded per lerp, so the bounds stay relatively tight near a
/// density zero on a lattice face) and split at its median f64 parameter; counting the
/// distinct lookups as at most the f64 parameters of the piece, every thick loose piece
/// ends in exact steps within 64 more levels. Where lookup points are dense (a coordinate
/// near 0, where f32 fractions go down to 2^-149) the ray's own f64 resolution bounds them,
/// and near a density zero under an extinction `s` the walk costs O(log s) pieces (about
/// ten per octave of the distance to the zero), not one per f32 point.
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

    /// Bounds (unscaled) of what the f32 lookups of the parameters `[t0, t1]` can return,
    /// and whether every voxel they read is finite; `None` where the lookup points of the
    /// piece span more than two lattice cells on an axis (far from the origin).
    ///
    /// Exact, with no pad for the lookup point: each coordinate of the f32 lookup point,
    /// and so each (base voxel, f32 fraction) pair in lexicographic order, is a monotone
    /// function of `t` (see [`next_point_change`]), so the lookups of the piece read the
    /// cells and fractions between those of its two ends (one cell or two adjacent ones
    /// per axis, the fraction then running to 1 in the first and from 0 in the second).
    /// Over each such box of fractions the trilinear in exact arithmetic is bounded by its
    /// values at the box's corners (multilinear); the f32 interpolation's rounding is
    /// bounded by interval arithmetic per lerp ([`lerp_err`]), which shrinks with the
    /// values: near a density zero on a lattice face the bounds stay relatively tight, so
    /// bisection converges instead of leaving thick, loose pieces.
    fn lookup_bounds(density: &FloatGrid, o: DVec3, d: DVec3, t0: f64, t1: f64) -> Option<(f64, f64, bool)> {
        let (k0, k1) = (lookup_key(lookup_point(o, d, t0)), lookup_key(lookup_point(o, d, t1)));
        // Per axis: one or two (base, fraction low, fraction high).
        let mut spans = [[(0i32, 0.0f64, 0.0f64); 2]; 3];
        let mut counts = [0usize; 3];
        for a in 0..3 {
            let (p, q) = ((k0.0[a], k0.1[a]), (k1.0[a], k1.1[a]));
            if !(p.1.is_finite() && q.1.is_finite()) {
                return None;
            }
            let (lo, hi) = if p <= q { (p, q) } else { (q, p) };
            if lo.0 == hi.0 {
                spans[a][0] = (lo.0, f64::from(lo.1), f64::from(hi.1));
                counts[a] = 1;
            } else if hi.0.checked_sub(lo.0) == Some(1) {
                spans[a] = [(lo.0, f64::from(lo.1), 1.0), (hi.0, 0.0, f64::from(hi.1))];
                counts[a] = 2;
            } else {
                return None;
            }
        }
        let (mut vmin, mut vmax, mut finite) = (f64::INFINITY, f64::NEG_INFINITY, true);
        for &(bx, xl, xh) in &spans[0][..counts[0]] {
            for &(by, yl, yh) in &spans[1][..counts[1]] {
                for &(bz, zl, zh) in &spans[2][..counts[2]] {
                    let base = IVec3::new(bx, by, bz);
                    let mut c = [0.0f64; 8];
                    for (k, v) in c.iter_mut().enumerate() {
                        let off = IVec3::new(((k >> 2) & 1) as i32, ((k >> 1) & 1) as i32, (k & 1) as i32);
                        let x = density.value(base.saturating_add(off));
                        finite &= x.is_finite();
                        *v = if x.is_finite() { f64::from(x) } else { 0.0 };
                    }
                    let lerp = |v0: f64, v1: f64, t: f64| v0 + (v1 - v0) * t;
                    // Exact range over the box of fractions (its corners).
                    let (mut cmin, mut cmax) = (f64::INFINITY, f64::NEG_INFINITY);
                    for k in 0..8 {
                        let x = if k & 4 == 0 { xl } else { xh };
                        let y = if k & 2 == 0 { yl } else { yh };
                        let z = if k & 1 == 0 { zl } else { zh };
                        let (x00, x01) = (lerp(c[0], c[4], x), lerp(c[1], c[5], x));
                        let (x10, x11) = (lerp(c[2], c[6], x), lerp(c[3], c[7], x));
                        let v = lerp(lerp(x00, x10, y), lerp(x01, x11, y), z);
                        cmin = cmin.min(v);
                        cmax = cmax.max(v);
                    }
                    // Rounding, per lerp: (error, magnitude bound of the computed value).
                    let lx = |a: f64, b: f64| {
                        let e = lerp_err(a.abs(), (b - a).abs(), xh);
                        (e, lerp(a, b, xl).abs().max(lerp(a, b, xh).abs()) + e)
                    };
                    let ly = |(ea, ma): (f64, f64), (eb, mb): (f64, f64), th: f64| {
                        let e = ea.max(eb) + lerp_err(ma, ma + mb, th);
                        (e, ma.max(mb) + e)
                    };
                    let y0 = ly(lx(c[0], c[4]), lx(c[2], c[6]), yh);
                    let y1 = ly(lx(c[1], c[5]), lx(c[3], c[7]), yh);
                    let (e, _) = ly(y0, y1, zh);
                    vmin = vmin.min(cmin - e);
                    vmax = vmax.max(cmax + e);
                }
            }
        }
        Some((vmin, vmax, finite))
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
                let thick_loose = sigma * (t1 - t0) > REFINE_TAU && sigma_min < 0.9 * sigma;
                if thick_loose {
                    // The lookups of the piece take at most this many distinct values,
                    // plus one: the f32 steps of the lookup point, and the f64 parameters.
                    let (p0, p1) = (lookup_point(o, d, t0), lookup_point(o, d, t1));
                    let f32_points = (0..3).map(|a| u64::from(f32_steps(p0[a], p1[a]))).sum::<u64>();
                    let points = f32_points.min(ord64(t1).saturating_sub(ord64(t0)));
                    if points <= u64::from(STEP_POINTS) {
                        self.push_steps(density, scale, o, d, t0, t1);
                        continue;
                    }
                }
                if thick_loose && (TIGHT_DEPTH..TIGHT_MAX_DEPTH).contains(&depth) {
                    // Deep pieces (only extreme extinctions get here): split at the median
                    // f64 parameter, each half bounded by what its lookups can return.
                    let (a, b) = (ord64(t0), ord64(t1));
                    let tm = unord64(a + (b - a) / 2);
                    let halves = [(tm, t1), (t0, tm)].map(|(a, b)| Self::lookup_bounds(density, o, d, a, b).map(|r| (a, b, r)));
                    if let [Some(right), Some(left)] = halves {
                        let s = f64::from(scale);
                        for (a, b, (lo, hi, finite)) in [right, left] {
                            let bound = (s * hi.max(0.0) * (1.0 + 1e-6)).min(f64::from(f32::MAX));
                            let floor = if finite { (s * lo * (1.0 - 1e-6)).clamp(0.0, bound) } else { 0.0 };
                            self.stack.push((a, b, bound, floor, depth + 1));
                        }
                        continue;
                    }
                } else if thick_loose && depth < TIGHT_DEPTH {
                    let tm = 0.5 * (t0 + t1);
                    let origin = self.piece_cell.as_dvec3();
                    let local = |t: f64| o + d * t - origin;
                    // Padded for the renderer's f32 evaluation: the f32 index point lies up
                    // to |p|·2^-24 voxels off the exact one, and the trilinear's slope is
                    // at most the largest corner value per voxel; plus 1e-5 relative for
                    // the f32 arithmetic of the interpolation itself.
                    let corner_max = self.corners.iter().fold(0.0f32, |m, v| m.max(v.abs()));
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
                self.stack.push((self.t, t_end, sigma, 0.0, TIGHT_MAX_DEPTH));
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
            let mut sigma = f64::from(majorant_of(scale, max));
            let mut sigma_min = f64::from(minorant(min, max, scale));
            let mut depth = 0;
            self.finite &= !nonfinite;
            if (lo.cmpge(I64Vec3::splat(-1)) & lo.cmple(I64Vec3::ZERO)).any() {
                // Next to an index plane 0 the f32 lookup point is finer than the f64
                // arithmetic of the walk's crossings: a sliver of a few f64 parameters
                // beside the plane may look up inside the neighbour cell, with a non-zero
                // fraction. Where an end of the piece does, its lookups bound it, and so
                // do those of its parts (bisected from the tight levels on).
                let cell = clamp_i32(lo);
                let (k0, k1) = (lookup_key(lookup_point(o, d, self.t)), lookup_key(lookup_point(o, d, t_end)));
                if k0.0 != cell || k1.0 != cell {
                    let s = f64::from(scale);
                    match Self::lookup_bounds(density, o, d, self.t, t_end) {
                        Some((lo_v, hi_v, finite)) => {
                            sigma = sigma.max((s * hi_v.max(0.0) * (1.0 + 1e-6)).min(f64::from(f32::MAX)));
                            let floor = if finite { (s * lo_v * (1.0 - 1e-6)).max(0.0) } else { 0.0 };
                            sigma_min = sigma_min.min(floor);
                        }
                        None => sigma_min = 0.0,
                    }
                    depth = TIGHT_DEPTH;
                }
            }
            self.stack.push((self.t, t_end, sigma, sigma_min, depth));
            self.t = t_end;
        }
    }
}

impl Iterator for Dda<'_> {
    type Item = MajorantSegment;

    #[inline(always)]
    fn next(&mut self) -> Option<MajorantSegment> {
        loop {
            if self.fine_on {
                if let (Some(fine), Some((density, scale))) = (&mut self.fine, self.refine) {
                    if let Some(seg) = fine.next(density, scale, self.o, self.d) {
                        return Some(self.floored(seg));
                    }
                }
                self.fine_on = false;
            }
            if !self.mid.is_empty() {
                if let Some((density, scale)) = self.refine {
                    if let Some(seg) = self.next_mid(density, scale) {
                        return Some(self.floored(seg));
                    }
                }
                self.mid.clear();
                // `next_mid` may have started a fine walk before its last sub-cell.
                continue;
            }
            let (seg, index) = self.next_coarse()?;
            if self.refine.is_some() && seg.sigma_maj * (seg.t_max - seg.t_min) > REFINE_TAU {
                if let (false, Some((density, _))) = (self.grid.factors.is_empty(), self.refine) {
                    // The cell's factor on the refined levels' density bounds.
                    let factor = self.grid.factors.get(index as usize).copied().unwrap_or(1.0);
                    self.refine = Some((density, self.grid.density_scale * factor));
                }
                if self.grid.cell > 8 {
                    // A wide thick cell: walk its sub-cells.
                    let origin = self.coarse_origin(index);
                    self.mid
                        .push(SubWalk::new(origin, self.grid.cell, self.o, self.d, seg.t_min, seg.t_max));
                } else {
                    self.start_fine(seg.t_min, seg.t_max);
                }
                continue;
            }
            return Some(seg);
        }
    }
}
