//! Majorants: conservative upper bounds of sigma_t over cells of a coarse grid, and the
//! DDA that walks a ray through them.
//!
//! Each cell covers `cell`^3 voxels of index space; its majorant is `density_scale` times the
//! largest finite value a trilinear lookup anywhere inside the cell can reach: the stored
//! values of the voxels `[lo, lo + cell]` (inclusive, i.e. the cell's voxels plus the
//! one-voxel border on the far side that trilinear interpolation reads). Cells whose
//! majorant is zero are skipped by the trackers without sampling.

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
    sigma: Vec<f32>,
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
        let mut sigma = Vec::with_capacity((dims[0] * dims[1] * dims[2]) as usize);
        for x in 0..dims[0] {
            for y in 0..dims[1] {
                for z in 0..dims[2] {
                    let c_lo = origin + IVec3::new(x, y, z) * cell;
                    let c_hi = c_lo + IVec3::splat(cell);
                    let range = density.value_range(c_lo, c_hi);
                    let mut s = if range.max.is_finite() { density_scale * range.max.max(0.0) } else { 0.0 };
                    if floor > 0.0 && s < floor && needs_floor(c_lo, c_hi) {
                        s = floor;
                    }
                    sigma.push(s);
                }
            }
        }
        MajorantGrid { origin, cell, dims, sigma }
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
        self.sigma.iter().copied().fold(0.0, f32::max)
    }

    /// The majorant of the cell containing index-space point `p` (0 outside the grid).
    pub fn sigma_at(&self, p: DVec3) -> f32 {
        let c = ((p - self.origin.as_dvec3()) / f64::from(self.cell)).floor();
        let idx = [c.x, c.y, c.z];
        if (0..3).any(|a| idx[a] < 0.0 || idx[a] >= f64::from(self.dims[a])) {
            return 0.0;
        }
        self.sigma[self.linear(idx[0] as i32, idx[1] as i32, idx[2] as i32)]
    }

    #[inline]
    fn linear(&self, x: i32, y: i32, z: i32) -> usize {
        ((x * self.dims[1] + y) * self.dims[2] + z) as usize
    }

    /// The majorant segments of the index-space ray `o + t d` over `[t_min, t_max]`.
    pub fn segments(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> Dda<'_> {
        Dda::new(self, o, d, t_min, t_max)
    }
}

/// A 3D DDA (Amanatides & Woo 1987) over a [`MajorantGrid`], yielding one segment per cell.
#[derive(Clone, Debug)]
pub struct Dda<'a> {
    grid: &'a MajorantGrid,
    cell: [i32; 3],
    step: [i32; 3],
    t_next: [f64; 3],
    t_delta: [f64; 3],
    t: f64,
    t_max: f64,
    done: bool,
}

impl<'a> Dda<'a> {
    fn new(grid: &'a MajorantGrid, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> Self {
        let scale = 1.0 / f64::from(grid.cell);
        // Ray in cell units, relative to the grid origin (a local frame keeps precision).
        let oc = (o - grid.origin.as_dvec3()) * scale;
        let dc = d * scale;
        let p = oc + dc * t_min;
        let mut cell = [0i32; 3];
        let mut step = [0i32; 3];
        let mut t_next = [f64::INFINITY; 3];
        let mut t_delta = [f64::INFINITY; 3];
        for a in 0..3 {
            let c = p[a].floor().clamp(0.0, f64::from(grid.dims[a] - 1));
            cell[a] = c as i32;
            if dc[a] > 0.0 {
                step[a] = 1;
                t_next[a] = (c + 1.0 - oc[a]) / dc[a];
                t_delta[a] = 1.0 / dc[a];
            } else if dc[a] < 0.0 {
                step[a] = -1;
                t_next[a] = (c - oc[a]) / dc[a];
                t_delta[a] = -1.0 / dc[a];
            }
        }
        Dda { grid, cell, step, t_next, t_delta, t: t_min, t_max, done: !(t_min < t_max) }
    }
}

impl Iterator for Dda<'_> {
    type Item = MajorantSegment;

    #[inline]
    fn next(&mut self) -> Option<MajorantSegment> {
        if self.done {
            return None;
        }
        let axis = if self.t_next[0] < self.t_next[1] {
            if self.t_next[0] < self.t_next[2] { 0 } else { 2 }
        } else if self.t_next[1] < self.t_next[2] {
            1
        } else {
            2
        };
        let t_end = self.t_next[axis].min(self.t_max);
        let sigma = self.grid.sigma[self.grid.linear(self.cell[0], self.cell[1], self.cell[2])];
        let segment = MajorantSegment { t_min: self.t, t_max: t_end, sigma_maj: f64::from(sigma) };
        self.t = t_end;
        self.cell[axis] += self.step[axis];
        self.t_next[axis] += self.t_delta[axis];
        if t_end >= self.t_max || self.cell[axis] < 0 || self.cell[axis] >= self.grid.dims[axis] {
            self.done = true;
        }
        Some(segment)
    }
}
