//! Emissive media as a light source for next-event estimation.
//!
//! Every emitting medium's index-space bounds are cut into cells (2 voxels wide, coarser
//! for huge grids: at most 2^18 cells). Each cell keeps a conservative bound `b_c` of the emitted radiance per
//! metre anywhere in it (the channel sum of [`GridMedium::emission_bound`]), so a cell whose
//! bound is 0 truly emits nothing. A point is sampled by
//! 1. a medium `m` with probability `P_m(x) ∝ Φ_m / d_m²` (its power bound
//!    `Φ_m = Σ_c b_c V_c` over the squared distance from the shading point `x`),
//! 2. a cell with probability `b_c V_c / Φ_m`,
//! 3. a point uniform in the cell,
//!
//! so its volume density is `p_V(y) = Σ_m P_m(x) b_c(m, y) / Φ_m`. The bound only shapes the
//! pdf: the estimate uses the actual emission at `y`, so it is unbiased whatever the bound
//! (as long as it is positive wherever emission is). Converted to the shading point's
//! measure `dV = t² dt dω` (`t = |y − x|`), the light's density per solid angle and metre is
//! `p_V(y) t²`, and its *directional marginal*
//! `q(x, ω) = ∫ p_V(x + tω) t² dt` is computed exactly by walking the cells along `ω`.
//!
//! MIS (see `docs/architecture.md`): a light sample at `y` (direction `ω`, distance `t`)
//! has weight `w_L = (P_sel q)² / ((P_sel q)² + p_dir²) · t² / (t² + r²)` (`p_dir` the
//! phase/BSDF density of `ω`, `r` a cell width: [`VolumeLight::taper`]); delta tracking
//! weights the emission it gathers at a tentative collision `y` along a sampled direction
//! by `1 − w_L`. Both techniques estimate their share without bias (delta tracking's
//! collision estimator and a point sample with ratio-tracked transmittance), and the
//! weights sum to one at every point, so the combination is unbiased.

use glam::{DMat4, DVec3, I64Vec3, Vec3};

use crate::medium::{GridMedium, transform_box};
use crate::ray_media::MediaAccessors;

/// The most cells one medium's light may hold (coarser cells beyond it).
const MAX_CELLS: i64 = 1 << 18;

/// Cell width in voxels before coarsening (fine cells keep the bound tight on sparse
/// flames; the walk of `directional_pdf` crosses a few dozen of them).
const BASE_CELL: i64 = 2;

/// A bound this large is clamped (keeps the sums finite; such emission overflows f32
/// radiance anyway and is counted as non-finite by the renderer).
const MAX_BOUND: f64 = 1e30;

/// The emissive media of a scene as one light.
#[derive(Clone, Debug)]
pub struct VolumeLight {
    media: Vec<EmissiveCells>,
    /// Squared taper radius of the light's MIS weight ([`VolumeLight::taper`]): the
    /// largest world cell width.
    taper_r2: f64,
}

/// One emitting medium's cells.
#[derive(Clone, Debug)]
struct EmissiveCells {
    /// Index in `Scene::media`.
    medium: usize,
    world_to_index: DMat4,
    index_to_world: DMat4,
    /// Index-space bounds (the medium's).
    lo: DVec3,
    hi: DVec3,
    /// Cell width in voxels.
    cell: f64,
    dims: [usize; 3],
    /// Per cell (x slowest), `b_c / Φ`: the volume density of a point in it (world).
    density: Vec<f64>,
    /// Cumulative `b_c V_c / Φ` over the cells with a positive bound, and their indices.
    cdf: Vec<f64>,
    cells: Vec<u32>,
    /// `Φ = Σ b_c V_c` (world volume): radiance × m², the power bound.
    power: f64,
    /// A world bounding sphere of the emitting cells.
    centre: DVec3,
    radius: f64,
}

/// A point sampled on the emissive media.
#[derive(Clone, Copy, Debug)]
pub struct VolumeSample {
    /// The world point.
    pub y: DVec3,
    /// Its volume density (selection of the medium included, not that of the light).
    pub pdf: f64,
}

impl VolumeLight {
    /// The light over every emitting medium of `media`; `None` when no cell of any can emit.
    pub fn build(media: &[GridMedium]) -> Option<Self> {
        let media: Vec<EmissiveCells> = media
            .iter()
            .enumerate()
            .filter(|(_, m)| m.emits())
            .filter_map(|(i, m)| EmissiveCells::build(i, m))
            .collect();
        let r = media
            .iter()
            .map(|m| m.cell * m.index_to_world.determinant().abs().cbrt())
            .fold(0.0, f64::max);
        (!media.is_empty()).then_some(VolumeLight { media, taper_r2: r * r })
    }

    /// The distance taper of the light sample's MIS weight for a point at squared distance
    /// `t2` from the vertex: `t² / (t² + r²)` with `r` a cell width. A point sample's
    /// estimate grows as `1 / t²` near the vertex (infinite variance for vertices inside a
    /// flame); tapered, it stays below `1 / (p_V r²)`, and tracking takes the rest.
    #[inline]
    pub fn taper(&self, t2: f64) -> f64 {
        if t2 > 0.0 { t2 / (t2 + self.taper_r2) } else { 0.0 }
    }

    /// Light-selection weight at `x` (before the scattering's mean value): the power bound
    /// over squared distance, summed over the media (as the emissive surfaces').
    pub fn weight(&self, x: DVec3) -> f64 {
        self.media.iter().map(|m| m.weight(x)).sum()
    }

    /// The power bound `Σ Φ_m`.
    pub fn power(&self) -> f64 {
        self.media.iter().map(|m| m.power).sum()
    }

    /// A point drawn from `u` for a shading point `x`, with its volume density.
    pub fn sample(&self, x: DVec3, u: [f64; 5]) -> Option<VolumeSample> {
        let (chosen, p_chosen, total) = self.choose(x, u[0])?;
        let m = self.media.get(chosen)?;
        let (y, density) = m.sample(u[1], [u[2], u[3], u[4]])?;
        let mut pdf = p_chosen * density;
        if self.media.len() > 1 {
            for (k, other) in self.media.iter().enumerate() {
                if k != chosen {
                    pdf += other.weight(x) / total * other.density_at(y);
                }
            }
        }
        (pdf > 0.0 && pdf.is_finite()).then_some(VolumeSample { y, pdf })
    }

    /// The medium for `u`: (index, probability, total weight).
    fn choose(&self, x: DVec3, u: f64) -> Option<(usize, f64, f64)> {
        if self.media.len() == 1 {
            return Some((0, 1.0, 1.0));
        }
        let total = self.weight(x);
        if !(total > 0.0 && total.is_finite()) {
            return None;
        }
        let target = u * total;
        let mut acc = 0.0;
        let mut last = None;
        for (k, m) in self.media.iter().enumerate() {
            let w = m.weight(x);
            acc += w;
            if w > 0.0 {
                last = Some((k, w / total, total));
                if target < acc {
                    break;
                }
            }
        }
        last
    }

    /// The volume density of [`Self::sample`] at `y` for shading point `x`.
    pub fn pdf(&self, x: DVec3, y: DVec3) -> f64 {
        if self.media.len() == 1 {
            return self.media[0].density_at(y);
        }
        let total = self.weight(x);
        if !(total > 0.0 && total.is_finite()) {
            return 0.0;
        }
        self.media.iter().map(|m| m.weight(x) / total * m.density_at(y)).sum()
    }

    /// The density per solid angle with which [`Self::sample`] from `x` draws a point in
    /// direction `w` (unit): `∫ p_V(x + t w) t² dt` over `t > 0`, exact.
    pub fn directional_pdf(&self, x: DVec3, w: DVec3) -> f64 {
        if self.media.len() == 1 {
            return self.media[0].line_integral(x, w);
        }
        let total = self.weight(x);
        if !(total > 0.0 && total.is_finite()) {
            return 0.0;
        }
        self.media
            .iter()
            .map(|m| {
                let wm = m.weight(x);
                if wm > 0.0 { wm / total * m.line_integral(x, w) } else { 0.0 }
            })
            .sum()
    }

    /// The emitted radiance per metre at world point `y`, summed over the emitting media
    /// whose bounds hold it (the same lookups delta tracking makes).
    pub fn emission(&self, media: &[GridMedium], acc: &mut MediaAccessors<'_>, y: DVec3) -> Vec3 {
        let mut le = Vec3::ZERO;
        for m in &self.media {
            let q = m.world_to_index.transform_point3(y);
            if q.cmplt(m.lo).any() || q.cmpgt(m.hi).any() {
                continue;
            }
            if let (Some(medium), Some(em_acc)) = (media.get(m.medium), acc.emission_mut(m.medium)) {
                le += medium.emission_at(em_acc, q.as_vec3());
            }
        }
        le
    }
}

impl EmissiveCells {
    fn build(index: usize, medium: &GridMedium) -> Option<Self> {
        let ob = medium.oriented_box();
        let (lo, hi) = (ob.lo, ob.hi);
        let extent = (hi - lo).max(DVec3::ZERO);
        let ext = extent.ceil().as_i64vec3().max(I64Vec3::ONE);
        let mut cell = BASE_CELL;
        let count = |c: i64| -> i64 {
            let d = (ext + I64Vec3::splat(c - 1)) / c;
            d.x.saturating_mul(d.y).saturating_mul(d.z)
        };
        while count(cell) > MAX_CELLS {
            cell *= 2;
        }
        let d = (ext + I64Vec3::splat(cell - 1)) / cell;
        let dims = [d.x as usize, d.y as usize, d.z as usize];
        let index_to_world = medium.index_to_world();
        let det = index_to_world.determinant().abs();
        if !(det > 0.0 && det.is_finite()) {
            return None;
        }
        let n = dims[0] * dims[1] * dims[2];
        let mut power_cells = vec![0.0f64; n];
        let mut total = 0.0f64;
        let (mut elo, mut ehi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        let cf = cell as f64;
        for i in 0..dims[0] {
            for j in 0..dims[1] {
                for k in 0..dims[2] {
                    let (c_lo, c_hi) = cell_box(lo, hi, cf, [i, j, k]);
                    let bound = medium.emission_bound(c_lo.floor().as_i64vec3(), c_hi.ceil().as_i64vec3());
                    let b = f64::from(bound.x) + f64::from(bound.y) + f64::from(bound.z);
                    let b = if b.is_nan() { MAX_BOUND } else { b.min(MAX_BOUND) };
                    if !(b > 0.0) {
                        continue;
                    }
                    let v = (c_hi - c_lo).element_product() * det;
                    if !(v > 0.0) {
                        continue;
                    }
                    power_cells[(i * dims[1] + j) * dims[2] + k] = b * v;
                    total += b * v;
                    elo = elo.min(c_lo);
                    ehi = ehi.max(c_hi);
                }
            }
        }
        if !(total > 0.0 && total.is_finite()) {
            return None;
        }
        let mut density = vec![0.0f64; n];
        let mut cdf = Vec::new();
        let mut cells = Vec::new();
        let mut acc = 0.0;
        for (c, &pc) in power_cells.iter().enumerate() {
            if pc > 0.0 {
                let [i, j, k] = unlinear(dims, c);
                let (c_lo, c_hi) = cell_box(lo, hi, cf, [i, j, k]);
                let v = (c_hi - c_lo).element_product() * det;
                density[c] = pc / v / total;
                acc += pc / total;
                cdf.push(acc);
                cells.push(c as u32);
            }
        }
        let (wlo, whi) = transform_box(&index_to_world, elo, ehi);
        Some(EmissiveCells {
            medium: index,
            world_to_index: ob.world_to_box,
            index_to_world,
            lo,
            hi,
            cell: cf,
            dims,
            density,
            cdf,
            cells,
            power: total,
            centre: 0.5 * (wlo + whi),
            radius: 0.5 * (whi - wlo).length(),
        })
    }

    /// Selection weight at `x`: `Φ / d²`, `d` the distance to the bounding sphere (at least
    /// its radius, so points inside do not dominate without bound).
    fn weight(&self, x: DVec3) -> f64 {
        let d = ((x - self.centre).length() - self.radius).max(self.radius.max(1e-3));
        self.power / (d * d)
    }

    /// A point by power over the cells, uniform within the cell: (world point, density).
    fn sample(&self, u_cell: f64, u: [f64; 3]) -> Option<(DVec3, f64)> {
        let total = *self.cdf.last()?;
        let k = self.cdf.partition_point(|c| *c <= u_cell * total).min(self.cdf.len() - 1);
        let c = *self.cells.get(k)? as usize;
        let (c_lo, c_hi) = cell_box(self.lo, self.hi, self.cell, unlinear(self.dims, c));
        let q = c_lo + (c_hi - c_lo) * DVec3::from(u);
        Some((self.index_to_world.transform_point3(q), *self.density.get(c)?))
    }

    /// The volume density at world point `y` (0 outside the bounds).
    fn density_at(&self, y: DVec3) -> f64 {
        let q = self.world_to_index.transform_point3(y);
        if !q.is_finite() || q.cmplt(self.lo).any() || q.cmpgt(self.hi).any() {
            return 0.0;
        }
        let c = ((q - self.lo) / self.cell).floor();
        let at = |a: usize, v: f64| (v.max(0.0) as usize).min(self.dims[a] - 1);
        let (i, j, k) = (at(0, c.x), at(1, c.y), at(2, c.z));
        self.density[(i * self.dims[1] + j) * self.dims[2] + k]
    }

    /// `∫ density(x + t w) t² dt` over `t > 0` by a walk through the cells.
    fn line_integral(&self, x: DVec3, w: DVec3) -> f64 {
        let o = self.world_to_index.transform_point3(x);
        let d = self.world_to_index.transform_vector3(w);
        if !(o + d).is_finite() {
            return 0.0;
        }
        let inv = (DVec3::ONE / d).clamp(DVec3::splat(-1e300), DVec3::splat(1e300));
        let ta = (self.lo - o) * inv;
        let tb = (self.hi - o) * inv;
        let t0 = ta.min(tb).max_element().max(0.0);
        let t1 = ta.max(tb).min_element();
        if !(t0 < t1) {
            return 0.0;
        }
        let p = o + d * t0;
        let mut cell = [0i64; 3];
        let mut step = [0i64; 3];
        let mut t_next = [f64::INFINITY; 3];
        let mut delta = [f64::INFINITY; 3];
        for a in 0..3 {
            let c = ((p[a] - self.lo[a]) / self.cell).floor();
            cell[a] = (c.max(0.0) as i64).min(self.dims[a] as i64 - 1);
            if d[a] > 0.0 {
                step[a] = 1;
                t_next[a] = (self.lo[a] + (cell[a] + 1) as f64 * self.cell - o[a]) * inv[a];
                delta[a] = self.cell * inv[a];
            } else if d[a] < 0.0 {
                step[a] = -1;
                t_next[a] = (self.lo[a] + cell[a] as f64 * self.cell - o[a]) * inv[a];
                delta[a] = -self.cell * inv[a];
            }
        }
        let mut t = t0;
        let mut sum = 0.0;
        // At most one step per cell boundary crossed.
        let max_steps = self.dims.iter().sum::<usize>() + 3;
        for _ in 0..max_steps {
            let a = if t_next[0] <= t_next[1] && t_next[0] <= t_next[2] {
                0
            } else if t_next[1] <= t_next[2] {
                1
            } else {
                2
            };
            let te = t_next[a].min(t1).max(t);
            let idx = (cell[0] as usize * self.dims[1] + cell[1] as usize) * self.dims[2] + cell[2] as usize;
            let dens = self.density.get(idx).copied().unwrap_or(0.0);
            if dens > 0.0 {
                sum += dens * (te * te * te - t * t * t) / 3.0;
            }
            t = te;
            if t >= t1 {
                break;
            }
            cell[a] += step[a];
            if cell[a] < 0 || cell[a] >= self.dims[a] as i64 {
                break;
            }
            t_next[a] += delta[a];
        }
        sum
    }
}

/// The index-space box of cell `c`, clipped to the bounds.
fn cell_box(lo: DVec3, hi: DVec3, cell: f64, c: [usize; 3]) -> (DVec3, DVec3) {
    let a = lo + DVec3::new(c[0] as f64, c[1] as f64, c[2] as f64) * cell;
    (a, (a + DVec3::splat(cell)).min(hi))
}

fn unlinear(dims: [usize; 3], c: usize) -> [usize; 3] {
    let k = c % dims[2];
    let j = (c / dims[2]) % dims[1];
    let i = c / (dims[1] * dims[2]);
    [i, j, k]
}
