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

use brume_vdb::{FloatGrid, IVec3};
use glam::DVec3;

use crate::tracking::MajorantSegment;

/// The largest number of cells a majorant grid may hold; coarser cells beyond it.
const MAX_CELLS: i64 = 1 << 21;

/// A dense grid of per-cell majorants over a medium's index-space bounds.
#[derive(Clone, Debug)]
pub struct MajorantGrid {
    origin: IVec3,
    cell: i32,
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
    if m > 0.0 && m.is_finite() { scale * m } else { 0.0 }
}

fn floor_div(a: i32, b: i32) -> i32 {
    a.div_euclid(b)
}

impl MajorantGrid {
    /// Builds the grid over the continuous index box `[lo, hi]` (integers). `floor` is a
    /// lower bound applied in cells where `needs_floor(cell_lo, cell_hi)` says so (used to
    /// give emitting, non-absorbing regions collisions at which emission is gathered).
    pub fn build(
        density: &FloatGrid,
        density_scale: f32,
        lo: IVec3,
        hi: IVec3,
        floor: f32,
        needs_floor: &dyn Fn(IVec3, IVec3) -> bool,
    ) -> Self {
        let extent = (hi - lo).max(IVec3::ONE);
        let mut cell = 8i32;
        loop {
            let n: i64 = (0..3).map(|a| i64::from(extent[a] / cell + 2)).product();
            if n <= MAX_CELLS || cell >= (1 << 20) {
                break;
            }
            cell *= 2;
        }
        let origin = IVec3::new(floor_div(lo.x, cell), floor_div(lo.y, cell), floor_div(lo.z, cell)) * cell;
        let dims = [0, 1, 2].map(|a| ((hi[a] - origin[a]) + cell - 1).div_euclid(cell).max(1));
        let n_cells = (dims[0] * dims[1] * dims[2]) as usize;
        let mut cells = Vec::with_capacity(n_cells);
        // Non-finite voxels reconstruct as zero anywhere near them: no minorant at all.
        let finite = density.nonfinite_count() == 0;
        for x in 0..dims[0] {
            for y in 0..dims[1] {
                for z in 0..dims[2] {
                    let c_lo = origin + IVec3::new(x, y, z) * cell;
                    let c_hi = c_lo + IVec3::splat(cell);
                    let range = density.value_range(c_lo, c_hi);
                    let mut s = if range.max.is_finite() {
                        density_scale * range.max.max(0.0)
                    } else {
                        0.0
                    };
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

    /// Cell edge length in voxels.
    pub fn cell_size(&self) -> i32 {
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
        let c = ((p - self.origin.as_dvec3()) / f64::from(self.cell)).floor();
        let idx = [c.x, c.y, c.z];
        if (0..3).any(|a| idx[a] < 0.0 || idx[a] >= f64::from(self.dims[a])) {
            return 0.0;
        }
        self.cells[self.linear(idx[0] as i32, idx[1] as i32, idx[2] as i32)][0]
    }

    #[inline]
    fn linear(&self, x: i32, y: i32, z: i32) -> usize {
        ((x * self.dims[1] + y) * self.dims[2] + z) as usize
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

/// A hierarchical 3D DDA (Amanatides & Woo 1987) over a [`MajorantGrid`], yielding one
/// segment per coarse cell — or, where a coarse segment is optically thick
/// (`sigma_maj · length > REFINE_TAU`), one segment per lattice cell (the unit cube
/// between eight voxel centres, over which the trilinear reconstruction is bounded by
/// the largest of its eight corner values). The fine level keeps huge densities cheap:
/// the empty part of a boundary cell is skipped analytically instead of being crossed by
/// millions of null collisions.
#[derive(Clone, Debug)]
pub struct Dda<'a> {
    grid: &'a MajorantGrid,
    refine: Option<(&'a FloatGrid, f32)>,
    o: DVec3,
    d: DVec3,
    fine: Option<Box<FineDda>>,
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

/// The per-axis state of a unit-cell DDA walk.
#[derive(Clone, Debug)]
struct CellWalk {
    cell: [i32; 3],
    step: [i32; 3],
    t_next: [f64; 3],
    t_delta: [f64; 3],
}

impl CellWalk {
    /// Starts in the unit cell containing `p` for the ray `o + t d` (each cell coordinate
    /// clamped to ±2e9, inside `i32`).
    fn new(o: DVec3, d: DVec3, p: DVec3) -> Self {
        let inv_d = DVec3::ONE / d;
        let mut walk = CellWalk {
            cell: [0; 3],
            step: [0; 3],
            t_next: [f64::INFINITY; 3],
            t_delta: [f64::INFINITY; 3],
        };
        for a in 0..3 {
            let c = fast_floor(p[a]).clamp(-2.0e9, 2.0e9);
            walk.cell[a] = c as i32;
            (walk.step[a], walk.t_next[a], walk.t_delta[a]) = axis_start(c, o[a], d[a], inv_d[a]);
        }
        walk
    }

    /// Leaves the current cell: returns it, the axis crossed and the crossing's parameter.
    #[inline]
    fn step(&mut self) -> ([i32; 3], usize, f64) {
        let cell = self.cell;
        let axis = min_axis(&self.t_next);
        let t_cross = self.t_next[axis];
        self.cell[axis] += self.step[axis];
        self.t_next[axis] += self.t_delta[axis];
        (cell, axis, t_cross)
    }
}

impl<'a> Dda<'a> {
    fn new(grid: &'a MajorantGrid, o: DVec3, d: DVec3, inv_d: DVec3, t_min: f64, t_max: f64, refine: Option<(&'a FloatGrid, f32)>) -> Self {
        let cell = f64::from(grid.cell);
        let scale = 1.0 / cell;
        // Ray in cell units, relative to the grid origin (a local frame keeps precision).
        let oc = (o - grid.origin.as_dvec3()) * scale;
        let dc = d * scale;
        let p = oc + dc * t_min;
        let inv = inv_d * cell;
        let axis_stride = [isize::try_from(grid.dims[1] * grid.dims[2]).unwrap_or(0), grid.dims[2] as isize, 1];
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
            walk: coarse,
            t: t_min,
            t_max,
            done: !(t_min < t_max),
        }
    }

    /// The next coarse segment.
    #[inline]
    fn next_coarse(&mut self) -> Option<MajorantSegment> {
        if self.done {
            return None;
        }
        let w = &mut self.walk;
        let axis = min_axis(&w.t_next);
        let t_end = w.t_next[axis].min(self.t_max);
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
        Some(segment)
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
#[derive(Clone, Debug)]
struct FineDda {
    walk: CellWalk,
    t: f64,
    t_max: f64,
    /// The lattice cell the pieces on the stack belong to, and its eight corner values
    /// (non-finite as 0), x slowest.
    piece_cell: IVec3,
    corners: [f32; 8],
    /// Pieces of the current cell still to emit, last one first:
    /// (t0, t1, sigma_maj, sigma_min, depth).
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
            piece_cell: IVec3::ZERO,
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

    fn next(&mut self, density: &FloatGrid, scale: f32, o: DVec3, d: DVec3) -> Option<MajorantSegment> {
        loop {
            if let Some((t0, t1, sigma, sigma_min, depth)) = self.stack.pop() {
                // Bisect only where it pays: a thick piece whose null-collision fraction
                // (at most 1 - min/max) is still large.
                if sigma * (t1 - t0) > REFINE_TAU && sigma_min < 0.9 * sigma && depth < 30 {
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
            let lo = IVec3::from(cell);
            let mut max = 0.0f32;
            let mut min = f32::INFINITY;
            let mut nonfinite = false;
            for k in 0..8 {
                let v = density.value(lo + IVec3::new((k >> 2) & 1, (k >> 1) & 1, k & 1));
                nonfinite |= !v.is_finite();
                let v = if v.is_finite() { v } else { 0.0 };
                self.corners[k as usize] = v;
                max = max.max(v);
                min = min.min(v);
            }
            let sigma = f64::from(scale * max);
            self.piece_cell = lo;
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
        if let Some(fine) = &mut self.fine {
            if let Some((density, scale)) = self.refine {
                if let Some(seg) = fine.next(density, scale, self.o, self.d) {
                    return Some(seg);
                }
            }
            self.fine = None;
        }
        let seg = self.next_coarse()?;
        if let Some((density, scale)) = self.refine {
            if seg.sigma_maj * (seg.t_max - seg.t_min) > REFINE_TAU {
                let mut fine = Box::new(FineDda::new(self.o, self.d, seg.t_min, seg.t_max));
                let first = fine.next(density, scale, self.o, self.d);
                self.fine = Some(fine);
                return first;
            }
        }
        Some(seg)
    }
}
