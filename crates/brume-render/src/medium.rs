//! Heterogeneous media backed by VDB grids: optical coefficients and majorants.
//!
//! The VDB crate owns the data and its lookups; this module owns the optics:
//! `sigma_t(x) = density_scale * max(density(x), 0)`, `sigma_s = albedo * sigma_t`,
//! `sigma_a = (1 - albedo) * sigma_t`, a phase function ([`Phase`]), and emitted radiance
//! per metre `Le(x) = emission_scale * emission_color * max(emission(x), 0)` added to
//! dL/ds directly (the scene format's and Cycles' convention).
//!
//! Blender's Principled Volume ([`GridMedium::principled`], formulas in
//! [`crate::principled`]) maps onto the same model: without a colour grid its extinction
//! per unit density `k = c + max(1 − c, 0) · max(1 − sqrt(absorption_color), 0)` is a
//! constant `extinction_color` and `c / k` the albedo; with one, `k` varies per point and
//! the medium's channel ratios are looked up per point (`k(x) / K` against the bound `K`
//! of `k` over the colour grid's values, so the scalar majorant of `density · K · grid`
//! stays conservative; each majorant cell scales it by the bound of `k / K` over the colour
//! values within the cell's reach). Its emission is `emission_strength · emission_color` plus the
//! blackbody term of the temperature, per metre, wherever the medium is.
//!
//! All geometry is in f64 (world and index space); density lookups take an f32 index-space
//! point, which stays precise because it lies inside the grid's index range.

use std::sync::Arc;

use brume_vdb::{FloatAccessor, FloatGrid, Vec3Grid};
use glam::{DMat3, DMat4, DVec3, I64Vec3, Mat3, Vec3};

use crate::Ray;
use crate::majorant::{Dda, MajorantGrid, box_range, extinction, f32_slack};
use crate::majorant_cache::{MajorantCache, MajorantKey};
use crate::phase::{HenyeyGreenstein, Phase};
use crate::principled::{Blackbody, CLOSURE_WEIGHT_CUTOFF, absorption_factor, extinction_factor};

/// Colour voxels the per-cell colour bounds of one medium may scan in total (about a second);
/// beyond it cells take the grid-wide bound.
const COLOR_QUERY_BUDGET: f64 = (1u64 << 28) as f64;

/// Optical parameters of a grid medium.
#[derive(Clone, Debug)]
pub struct MediumParams {
    /// sigma_t per unit density, 1/m.
    pub density_scale: f32,
    /// Single-scattering albedo sigma_s / sigma_t per channel, in [0, 1].
    pub albedo: Vec3,
    /// The phase function (v1's `anisotropy` is `Phase::Hg`).
    pub phase: Phase,
    /// Per-channel factor on sigma_t (chromatic extinction): finite, >= 0, not all zero;
    /// `Vec3::ONE` for the v1 (grey) model.
    pub extinction_color: Vec3,
}

/// Volume emission from a grid: `radiance * max(grid(x), 0)` per metre.
#[derive(Clone, Debug)]
pub struct Emission {
    /// The emission grid.
    pub grid: Arc<FloatGrid>,
    /// `emission_scale * emission_color`.
    pub radiance: Vec3,
    /// Maps the emission grid's index space to the world (scene transform included).
    pub index_to_world: DMat4,
}

/// Blender's Principled Volume on a density grid (see [`crate::principled`]); the
/// inputs as the scene gives them (colours >= 0, numbers finite and >= 0).
#[derive(Clone, Debug)]
pub struct PrincipledParams {
    /// `density`: multiplies the density grid's values.
    pub density: f32,
    /// `color`: the scatter colour.
    pub color: Vec3,
    /// `color_grid`: a vec3 grid multiplying `color`, with its index-to-world map (scene
    /// transform included).
    pub color_grid: Option<(Arc<Vec3Grid>, DMat4)>,
    /// `anisotropy`: the Henyey-Greenstein g.
    pub anisotropy: f32,
    /// `absorption_color`.
    pub absorption_color: Vec3,
    /// `emission_strength`.
    pub emission_strength: f32,
    /// `emission_color`.
    pub emission_color: Vec3,
    /// `blackbody_intensity`.
    pub blackbody_intensity: f32,
    /// `blackbody_tint`.
    pub blackbody_tint: Vec3,
    /// `temperature`, kelvin.
    pub temperature: f32,
    /// `temperature_grid`: a float grid multiplying `temperature`, with its index-to-world
    /// map (scene transform included).
    pub temperature_grid: Option<(Arc<FloatGrid>, DMat4)>,
}

/// Where a medium's emission comes from, before it is placed.
enum EmissionSource {
    Grid(Emission),
    Principled {
        /// The temperature grid (or, without one, the density grid, for the accessor only).
        grid: Arc<FloatGrid>,
        index_to_world: DMat4,
        kind: EmissionKind,
    },
}

/// A ray in a medium's index space over the parameter interval where it crosses the
/// medium's bounds. `t` is the world-space ray parameter (metres along the world ray).
#[derive(Clone, Copy, Debug)]
pub struct LocalRay {
    /// Origin in index space.
    pub o: DVec3,
    /// Direction in index space (not normalised: index units per metre).
    pub d: DVec3,
    /// Its componentwise reciprocal, clamped to ±1e300 (so a zero component gives a huge
    /// finite value: `0 · inv_d` is 0, never NaN).
    pub inv_d: DVec3,
    /// Entry parameter.
    pub t_min: f64,
    /// Exit parameter.
    pub t_max: f64,
}

impl LocalRay {
    /// The index-space point at parameter `t`.
    #[inline]
    pub fn at(&self, t: f64) -> Vec3 {
        (self.o + self.d * t).as_vec3()
    }
}

/// A VDB-backed heterogeneous medium placed in the world.
#[derive(Debug)]
pub struct GridMedium {
    density: Arc<FloatGrid>,
    world_to_index: DMat4,
    index_to_world: DMat4,
    /// Continuous index-space box outside which the density reconstruction is zero.
    bounds_lo: DVec3,
    bounds_hi: DVec3,
    majorant: MajorantGrid,
    /// The least majorant of the cells where emission is non-zero (0 without emission).
    emission_floor: f32,
    density_scale: f32,
    albedo: Vec3,
    phase: Phase,
    emission: Option<EmissionField>,
    /// `extinction_color / max(extinction_color)`: sigma_t per channel is this times the
    /// scalar extinction (which the majorant bounds); `Vec3::ONE` for grey media.
    channel_ratio: Vec3,
    /// `channel_ratio != Vec3::ONE` (read per path and per shadow ray).
    chromatic: bool,
    /// A vec3 grid multiplying the albedo voxel by voxel, clamped to [0, 1] (v1), or the
    /// principled shader's colour grid.
    color: Option<ColorField>,
    /// The channel ratios vary per point ([`GridMedium::sigma_t_rgb`]; a principled shader
    /// with a colour grid and a chromatic extinction).
    varying_ratio: bool,
    /// Motion blur: the velocity field advecting every lookup (`None`: a static medium).
    velocity: Option<VelocityField>,
}

/// A velocity field for motion blur (issue 14), as the scene gives it.
#[derive(Clone, Debug)]
pub struct Velocity {
    /// The vec3 velocity grid (VDB world units per second; NaN components read as 0).
    pub grid: Arc<Vec3Grid>,
    /// Whether the grid is staggered (face-centred, `class = staggered`).
    pub staggered: bool,
    /// Maps the velocity grid's index space to the world (scene transform included).
    pub index_to_world: DMat4,
    /// `velocity_scale`.
    pub scale: f64,
    /// The largest |time| in seconds a camera sample may carry (from the shutter).
    pub max_time: f64,
}

/// The advection of a medium's lookups: the grids seen at `p` at time `t` are those at
/// `p - to_index · v(p) · t` (first-order Eulerian, as Cycles).
#[derive(Debug)]
struct VelocityField {
    grid: Arc<Vec3Grid>,
    staggered: bool,
    /// Density index space to velocity index space (`None`: the same space).
    density_to_velocity: Option<DMat4>,
    /// A velocity (VDB world units per second) to the density-index displacement per
    /// second, `velocity_scale` included: the linear part of the density grid's own
    /// world-to-index map (the scene transform maps velocities and points alike, so it
    /// cancels).
    to_index: Mat3,
    /// The majorant dilation, voxels per axis: the largest over the whole grid (the
    /// bounds' growth, and the build's warning); each cell gets its own
    /// ([`VelocityField::cell_dilation`]).
    dilation: I64Vec3,
    /// `to_index` in f64, and the largest |time| of the shutter, seconds (the dilations).
    to_index_f64: DMat3,
    max_time: f64,
    /// The density-index box outside which the velocity reads exactly zero (the velocity
    /// grid's stored values grown by its reconstruction's reach); `None` for a non-zero
    /// background (everything moves).
    support: Option<(I64Vec3, I64Vec3)>,
}

#[derive(Debug)]
struct ColorField {
    grid: Arc<Vec3Grid>,
    /// Density index space to colour-grid index space.
    density_to_color: DMat4,
    model: ColorModel,
}

/// What a colour grid's value means.
#[derive(Clone, Copy, Debug)]
enum ColorModel {
    /// v1: a factor on the albedo, clamped to [0, 1].
    Albedo,
    /// Blender's Principled Volume: scatter colour `c = color · max(grid, 0)`, extinction per
    /// unit density `k = extinction_factor(c, absorb)`, albedo `c / k`.
    Principled {
        color: Vec3,
        absorb: Vec3,
        /// `1 / K`, `K` the bound of every channel's `k` over the grid.
        inv_k_max: f32,
        /// `k` is 1 in every channel wherever the grid reaches (no absorption colour, `c <= 1`):
        /// the albedo is `c` and the extinction grey.
        grey: bool,
    },
}

#[derive(Debug)]
struct EmissionField {
    /// The emission grid (v1), the temperature grid (principled), or without one the
    /// density grid (its accessor is then unused).
    grid: Arc<FloatGrid>,
    /// Density index space to emission index space.
    density_to_emission: DMat4,
    kind: EmissionKind,
}

/// How emitted radiance per metre follows from the emission field's grid value.
#[derive(Clone, Copy, Debug)]
enum EmissionKind {
    /// v1: `radiance · max(grid(x), 0)`.
    Grid { radiance: Vec3 },
    /// Principled: `constant` plus the blackbody term of `temperature · max(grid(x), 0)` (the
    /// grid's factor only `with_grid`).
    Principled {
        constant: Vec3,
        blackbody: Option<Blackbody>,
        temperature: f32,
        with_grid: bool,
    },
}

/// The coefficients of a medium at a point.
#[derive(Clone, Copy, Debug, Default)]
pub struct MediumSample {
    /// Extinction, 1/m.
    pub sigma_t: f32,
    /// Emitted radiance per metre.
    pub emission: Vec3,
}

impl GridMedium {
    /// Places `density` in the world by `object_to_world` (the scene's transform, applied
    /// after the grid's own index-to-world map). Returns `None` for a grid with no active
    /// voxels (nothing to render).
    pub fn new(density: Arc<FloatGrid>, object_to_world: DMat4, params: &MediumParams, emission: Option<Emission>) -> Option<Self> {
        Self::with_motion(density, object_to_world, params, emission, None)
    }

    /// [`GridMedium::new`] with motion blur by `velocity`: every lookup is advected
    /// ([`GridMedium::advect`]), the bounds and every majorant cell grow by the largest
    /// displacement the velocity grid allows over the shutter. `None` is `new` exactly.
    pub fn with_motion(
        density: Arc<FloatGrid>,
        object_to_world: DMat4,
        params: &MediumParams,
        emission: Option<Emission>,
        velocity: Option<Velocity>,
    ) -> Option<Self> {
        Self::with_motion_shared(density, object_to_world, params, emission, velocity, &mut MajorantCache::new())
    }

    /// [`GridMedium::with_motion`] taking its majorant grid from `cache` when a medium
    /// before it was built from the same inputs (instancing, [`crate::majorant_cache`]):
    /// the same medium bit for bit, its majorant cells shared.
    pub fn with_motion_shared(
        density: Arc<FloatGrid>,
        object_to_world: DMat4,
        params: &MediumParams,
        emission: Option<Emission>,
        velocity: Option<Velocity>,
        cache: &mut MajorantCache,
    ) -> Option<Self> {
        Self::assemble(
            density,
            object_to_world,
            params,
            emission.map(EmissionSource::Grid),
            velocity,
            None,
            cache,
        )
    }

    /// The medium of [`GridMedium::with_motion`] with any emission source.
    fn assemble(
        density: Arc<FloatGrid>,
        object_to_world: DMat4,
        params: &MediumParams,
        emission: Option<EmissionSource>,
        velocity: Option<Velocity>,
        cell_factor: Option<&dyn Fn(&DMat4, I64Vec3, I64Vec3) -> f32>,
        cache: &mut MajorantCache,
    ) -> Option<Self> {
        let (amin, amax) = density.active_index_bbox()?;
        let index_to_world = object_to_world * density.index_to_world();
        let world_to_index = index_to_world.inverse();
        // In i64: the active box grown by a voxel may leave the i32 range.
        let mut lo = amin.as_i64vec3() - I64Vec3::ONE;
        let mut hi = amax.as_i64vec3() + I64Vec3::ONE;
        let emission = emission.map(|e| {
            let (grid, grid_to_world, kind) = match e {
                EmissionSource::Grid(e) => (e.grid, e.index_to_world, EmissionKind::Grid { radiance: e.radiance }),
                EmissionSource::Principled {
                    grid,
                    index_to_world,
                    kind,
                } => (grid, index_to_world, kind),
            };
            EmissionField {
                grid,
                density_to_emission: grid_to_world.inverse() * index_to_world,
                kind,
            }
        });
        // Emission may extend beyond the density's active region: grow the bounds over it.
        let mut emission_bounds = None;
        // (A principled shader without a temperature grid emits inside the density's bounds.)
        let grid_emission = emission.as_ref().filter(|em| match em.kind {
            EmissionKind::Grid { .. } => true,
            EmissionKind::Principled { with_grid, .. } => with_grid,
        });
        if let Some(em) = grid_emission {
            if let Some((emin, emax)) = em.grid.active_index_bbox() {
                let to_density = em.density_to_emission.inverse();
                let (elo, ehi) = transform_box(&to_density, emin.as_dvec3() - 1.0, emax.as_dvec3() + 1.0);
                // Saturating casts; the box is clipped to the i32 range grown by a voxel.
                let limit = I64Vec3::splat(1 << 32);
                let elo = elo.floor().as_i64vec3().clamp(-limit, limit);
                let ehi = ehi.ceil().as_i64vec3().clamp(-limit, limit);
                lo = lo.min(elo);
                hi = hi.max(ehi);
                emission_bounds = Some((elo, ehi));
            }
        }
        // Where emission is non-zero the majorant must be positive, or delta tracking would
        // never stop there to gather it: about four tentative collisions per cell.
        let voxel_len = index_to_world.transform_vector3(DVec3::ONE).length() / 3f64.sqrt();
        let floor = if emission.is_some() {
            (4.0 / (8.0 * voxel_len)) as f32
        } else {
            0.0
        };
        let needs_floor = |c_lo: I64Vec3, c_hi: I64Vec3| -> bool {
            if let Some(em) = emission.as_ref().filter(|em| matches!(em.kind, EmissionKind::Principled { .. })) {
                return em.bound(c_lo, c_hi).max_element() > 0.0;
            }
            let (Some(em), Some((elo, ehi))) = (&emission, emission_bounds) else {
                return false;
            };
            if c_hi.cmplt(elo).any() || c_lo.cmpgt(ehi).any() {
                return false;
            }
            let (blo, bhi) = transform_box(&em.density_to_emission, c_lo.as_dvec3(), c_hi.as_dvec3());
            let r = em.grid.value_range(blo.floor().as_ivec3(), bhi.ceil().as_ivec3());
            r.max > 0.0
        };
        // Chromatic extinction: the majorant stays a scalar, that of the largest channel
        // (sigma_t,c = that extinction times `channel_ratio[c]` <= 1). Grey colours keep the
        // grey model exactly (`[1, 1, 1]` leaves `density_scale` bit for bit).
        let ec = params.extinction_color;
        let (density_scale, channel_ratio) = if ec.x == ec.y && ec.y == ec.z {
            (params.density_scale * ec.x, Vec3::ONE)
        } else {
            let max = ec.max_element();
            (params.density_scale * max, ec / max)
        };
        // Motion blur: the bounds and each cell's footprint grow by the largest displacement.
        let velocity = velocity.map(|v| velocity_field(&density, index_to_world, v));
        let dilation = velocity.as_ref().map_or(I64Vec3::ZERO, |v| v.dilation);
        // Outside the velocity grid's support nothing moves: no lookup there sees density
        // unless it lies in the static bounds, so the grown bounds stop at the union of the
        // two (work stays bounded by the grids' own extents, whatever the velocities).
        let (lo, hi) = match velocity.as_ref().and_then(|v| v.support) {
            Some((slo, shi)) => ((lo - dilation).max(lo.min(slo)), (hi + dilation).min(hi.max(shi))),
            None => (lo - dilation, hi + dilation),
        };
        let cell_factor = cell_factor.map(|f| move |c_lo: I64Vec3, c_hi: I64Vec3| f(&index_to_world, c_lo, c_hi));
        let cell_factor = cell_factor.as_ref().map(|f| f as &dyn Fn(I64Vec3, I64Vec3) -> f32);
        // Each cell is dilated by the displacement its own velocities allow (issue 14).
        let cell_dilation = |c_lo: I64Vec3, c_hi: I64Vec3| velocity.as_ref().map_or(I64Vec3::ZERO, |v| v.cell_dilation(c_lo, c_hi));
        let build = || MajorantGrid::build_dilated(&density, density_scale, lo, hi, &cell_dilation, floor, &needs_floor, cell_factor);
        // Instancing: media built from the same inputs share one majorant grid. (Not where
        // the cells also depend on a velocity or colour grid, which the key does not hold.)
        let majorant = if velocity.is_some() || cell_factor.is_some() {
            build()
        } else {
            let mut key = MajorantKey::new(&density, density_scale, lo, hi, dilation, floor);
            let mut keep = vec![&density];
            if let Some(em) = emission.as_ref().filter(|_| floor > 0.0) {
                em.floor_key(&mut key);
                keep.push(&em.grid);
            }
            cache.get_or_build(key, &keep, build)
        };
        Some(GridMedium {
            density,
            world_to_index,
            index_to_world,
            bounds_lo: lo.as_dvec3(),
            bounds_hi: hi.as_dvec3(),
            majorant,
            emission_floor: floor,
            density_scale,
            albedo: params.albedo,
            phase: params.phase,
            emission,
            channel_ratio,
            chromatic: channel_ratio != Vec3::ONE,
            color: None,
            varying_ratio: false,
            velocity,
        })
    }

    /// Blender's Principled Volume on `density` (placed by `object_to_world` as in
    /// [`GridMedium::new`]); the model is in the module docs and [`crate::principled`].
    /// Returns `None` for a grid with no active voxels.
    pub fn principled(density: Arc<FloatGrid>, object_to_world: DMat4, p: &PrincipledParams, velocity: Option<Velocity>) -> Option<Self> {
        Self::principled_shared(density, object_to_world, p, velocity, &mut MajorantCache::new())
    }

    /// [`GridMedium::principled`] taking its majorant grid from `cache` as
    /// [`GridMedium::with_motion_shared`] does.
    pub fn principled_shared(
        density: Arc<FloatGrid>,
        object_to_world: DMat4,
        p: &PrincipledParams,
        velocity: Option<Velocity>,
        cache: &mut MajorantCache,
    ) -> Option<Self> {
        let absorb = absorption_factor(p.absorption_color);
        let color = p.color.max(Vec3::ZERO);
        let phase = Phase::Hg(HenyeyGreenstein {
            g: f64::from(p.anisotropy),
        });
        // Extinction per unit density and albedo: constants without a colour grid (in f64,
        // so that a grey shader gives exactly 1 and `color`), bounds with one.
        let (k, albedo, color_model) = match &p.color_grid {
            None => {
                let (c, a) = (color.as_dvec3(), absorb.as_dvec3());
                let k = c + (DVec3::ONE - c).max(DVec3::ZERO) * a;
                let albedo = DVec3::select(k.cmpgt(DVec3::ZERO), c / k, DVec3::ZERO);
                (k.as_vec3(), albedo.as_vec3(), None)
            }
            Some((grid, _)) => {
                let cmax = Vec3::from(grid.component_max()).max(Vec3::ZERO);
                let c_hi = color * cmax;
                let grey = absorb == Vec3::ONE && c_hi.cmple(Vec3::ONE).all();
                // Padded against the f32 rounding of the lookups (which are clamped anyway).
                let k_max = if grey {
                    1.0
                } else {
                    (extinction_factor(c_hi, absorb).max_element() * (1.0 + 1e-5)).min(f32::MAX)
                };
                let model = ColorModel::Principled {
                    color,
                    absorb,
                    inv_k_max: if k_max > 0.0 { 1.0 / k_max } else { 0.0 },
                    grey,
                };
                (Vec3::splat(k_max), Vec3::ONE, Some(model))
            }
        };
        // (A density whose product with `K` overflows an f32 saturates there.)
        let (density_scale, extinction_color) = if k.max_element() > 0.0 {
            (p.density.min(f32::MAX / k.max_element()), k)
        } else {
            (0.0, Vec3::ONE)
        };
        let params = MediumParams {
            density_scale,
            albedo,
            phase,
            extinction_color,
        };
        // Emission: the constant term (above Cycles' cutoff) and the blackbody term.
        let constant = if p.emission_strength > CLOSURE_WEIGHT_CUTOFF {
            (p.emission_color * p.emission_strength).min(Vec3::splat(f32::MAX))
        } else {
            Vec3::ZERO
        };
        let blackbody = (p.blackbody_intensity > CLOSURE_WEIGHT_CUTOFF).then_some(Blackbody {
            intensity: p.blackbody_intensity,
            tint: p.blackbody_tint,
        });
        let t_max = match &p.temperature_grid {
            None => p.temperature,
            Some((grid, _)) => {
                let range = grid
                    .active_index_bbox()
                    .map(|(lo, hi)| grid.value_range(lo, hi))
                    .unwrap_or(brume_vdb::ValueRange::EMPTY);
                let mut max = grid.background().max(0.0);
                if !range.is_empty() {
                    max = max.max(range.max);
                }
                p.temperature * max
            }
        };
        let blackbody = blackbody.filter(|bb| bb.bound(t_max).max_element() > 0.0);
        let emission = (constant != Vec3::ZERO || blackbody.is_some()).then(|| {
            let kind = EmissionKind::Principled {
                constant,
                blackbody,
                temperature: p.temperature,
                with_grid: p.temperature_grid.is_some(),
            };
            match &p.temperature_grid {
                Some((grid, index_to_world)) => EmissionSource::Principled {
                    grid: Arc::clone(grid),
                    index_to_world: *index_to_world,
                    kind,
                },
                None => EmissionSource::Principled {
                    grid: Arc::clone(&density),
                    index_to_world: object_to_world * density.index_to_world(),
                    kind,
                },
            }
        });
        // With a colour grid, each majorant cell bounds `k / K` over the colour values its
        // lookups can reach (`k` grows with the colour in every channel), not over the grid.
        // The queries scan the colour voxels of each cell's box (clipped to the colour
        // grid's stored region): past a total of COLOR_QUERY_BUDGET voxels (a colour grid
        // far finer than the density, or a hostile transform) the remaining cells take
        // the grid-wide bound, factor 1, so the build stays bounded.
        let stored = p.color_grid.as_ref().and_then(|(grid, _)| grid.stored_index_bbox());
        let budget = std::cell::Cell::new(COLOR_QUERY_BUDGET);
        let cell_ratio = |density_to_world: &DMat4, c_lo: I64Vec3, c_hi: I64Vec3| -> f32 {
            let (
                Some((grid, color_to_world)),
                Some(ColorModel::Principled {
                    color, absorb, inv_k_max, ..
                }),
            ) = (&p.color_grid, color_model)
            else {
                return 1.0;
            };
            let to_color = color_to_world.inverse() * *density_to_world;
            // Every f32 lookup point of the cell (a sixteenth of a voxel and the f32
            // rounding of far coordinates beyond it), then the trilinear corners of every
            // colour-space point of that box, the same slack again for its own rounding.
            let slack = |v: DVec3| 1.0 / 16.0 + v.abs().max_element() * f64::powi(2.0, -22);
            let (dlo, dhi) = (c_lo.as_dvec3(), c_hi.as_dvec3());
            let pad = slack(dlo).max(slack(dhi));
            let (qlo, qhi) = transform_box(&to_color, dlo - pad, dhi + pad);
            if !(qlo.is_finite() && qhi.is_finite()) {
                return 1.0;
            }
            let pad = slack(qlo).max(slack(qhi));
            // Saturating casts: a far corner maps to the i32 range's end.
            let lo = (qlo - pad).floor().as_ivec3();
            let hi = ((qhi + pad).floor() + 1.0).as_ivec3();
            let cost = match stored {
                Some((slo, shi)) => {
                    let (a, b) = (lo.max(slo).as_i64vec3(), hi.min(shi).as_i64vec3());
                    (b - a + I64Vec3::ONE).max(I64Vec3::ZERO).as_dvec3().element_product()
                }
                None => 0.0,
            };
            if cost > budget.get() {
                budget.set(0.0);
                return 1.0;
            }
            budget.set(budget.get() - cost);
            let ranges = grid.component_ranges(lo, hi);
            let c_max = Vec3::from_array(ranges.map(|r| if r.is_empty() { 0.0 } else { r.max.max(0.0) }));
            let k = extinction_factor(color * c_max, absorb).max_element() * (1.0 + 1e-5);
            if k.is_finite() { (k * inv_k_max).min(1.0) } else { 1.0 }
        };
        let varying = matches!(color_model, Some(ColorModel::Principled { grey: false, inv_k_max, .. }) if inv_k_max > 0.0);
        let cell_ratio = varying.then_some(&cell_ratio as &dyn Fn(&DMat4, I64Vec3, I64Vec3) -> f32);
        let mut medium = Self::assemble(density, object_to_world, &params, emission, velocity, cell_ratio, cache)?;
        if let (Some((grid, index_to_world)), Some(model)) = (&p.color_grid, color_model) {
            medium = medium.with_color_field(Arc::clone(grid), *index_to_world, model);
            if let ColorModel::Principled {
                grey: false, inv_k_max, ..
            } = model
            {
                if inv_k_max > 0.0 {
                    medium.varying_ratio = true;
                    medium.chromatic = true;
                }
            }
        }
        Some(medium)
    }

    /// Per channel, an upper bound of the magnitude of the emitted radiance per metre
    /// ([`GridMedium::emission_at`]) over the inclusive density-index-space box
    /// `lo..=hi` grown by a voxel (the trilinear footprint of every point inside it). Zero
    /// for a medium that does not emit; conservative, cheap (range queries on the VDB tree).
    pub fn emission_bound(&self, lo: I64Vec3, hi: I64Vec3) -> Vec3 {
        match &self.emission {
            None => Vec3::ZERO,
            Some(em) => em.bound(lo, hi + I64Vec3::ONE),
        }
    }

    /// Multiplies the albedo by the vec3 grid `grid` (clamped to [0, 1] per component,
    /// non-finite components count as 0), placed in the world by `index_to_world` (its
    /// own index-to-world map with the scene transform).
    pub fn with_color_grid(self, grid: Arc<Vec3Grid>, index_to_world: DMat4) -> Self {
        self.with_color_field(grid, index_to_world, ColorModel::Albedo)
    }

    fn with_color_field(mut self, grid: Arc<Vec3Grid>, index_to_world: DMat4, model: ColorModel) -> Self {
        let density_to_color = index_to_world.inverse() * self.index_to_world;
        self.color = Some(ColorField {
            grid,
            density_to_color,
            model,
        });
        self
    }

    /// Whether sigma_t differs between channels (then the integrators take their spectral
    /// MIS path; grey media keep the scalar one).
    #[inline]
    pub fn is_chromatic(&self) -> bool {
        self.chromatic
    }

    /// Whether the albedo varies by a colour grid ([`GridMedium::albedo_at`]).
    #[inline]
    pub fn has_color_grid(&self) -> bool {
        self.color.is_some()
    }

    /// sigma_t per channel divided by the scalar extinction [`GridMedium::sigma_t`] returns
    /// (each in [0, 1], the largest 1; `Vec3::ONE` for grey media).
    pub fn channel_ratio(&self) -> Vec3 {
        self.channel_ratio
    }

    /// The constant channel ratios for a per-channel control extinction in ratio tracking;
    /// `None` where they vary per point.
    pub fn control_ratio(&self) -> Option<Vec3> {
        (!self.varying_ratio).then_some(self.channel_ratio)
    }

    /// Extinction per channel at index-space point `p`: [`GridMedium::sigma_t`] times the
    /// channel ratios (constant, or looked up in the colour grid), each at most it.
    #[inline]
    pub fn sigma_t_rgb(&self, acc: &mut FloatAccessor<'_>, p: Vec3) -> Vec3 {
        let s = self.sigma_t(acc, p);
        if !self.varying_ratio {
            return self.channel_ratio * s;
        }
        if s == 0.0 {
            return Vec3::ZERO;
        }
        self.ratio_at(p) * s
    }

    /// The principled shader's colour at `p` (scatter colour `c`) and its extinction per unit
    /// density `k` per channel.
    #[inline]
    fn principled_color(c: &ColorField, color: Vec3, absorb: Vec3, p: Vec3) -> (Vec3, Vec3) {
        let q = c.density_to_color.transform_point3(p.as_dvec3()).as_vec3();
        let v = c.grid.sample_trilinear(q).map(|x| if x.is_finite() { x.max(0.0) } else { 0.0 });
        let col = color * Vec3::from(v);
        (col, extinction_factor(col, absorb))
    }

    /// Per-point channel ratios `k(x) / K` (media with `varying_ratio` only).
    fn ratio_at(&self, p: Vec3) -> Vec3 {
        let Some(c) = &self.color else { return self.channel_ratio };
        let ColorModel::Principled {
            color, absorb, inv_k_max, ..
        } = c.model
        else {
            return self.channel_ratio;
        };
        let (_, k) = Self::principled_color(c, color, absorb, p);
        (k * inv_k_max).min(Vec3::ONE)
    }

    /// The albedo at density-index-space point `p`: the constant albedo, times the colour
    /// grid's trilinear value there (clamped to [0, 1]) if the medium has one.
    #[inline]
    pub fn albedo_at(&self, p: Vec3) -> Vec3 {
        let Some(c) = &self.color else { return self.albedo };
        if let ColorModel::Principled { color, absorb, grey, .. } = c.model {
            let (col, k) = Self::principled_color(c, color, absorb, p);
            if grey {
                return col.min(Vec3::ONE);
            }
            return Vec3::select(k.cmpgt(Vec3::ZERO), col / k, Vec3::ZERO).min(Vec3::ONE);
        }
        let q = c.density_to_color.transform_point3(p.as_dvec3()).as_vec3();
        let v = c
            .grid
            .sample_trilinear(q)
            .map(|x| if x.is_finite() { x.clamp(0.0, 1.0) } else { 0.0 });
        self.albedo * Vec3::from(v)
    }

    /// The density grid.
    pub fn density(&self) -> &FloatGrid {
        &self.density
    }

    /// The single-scattering albedo.
    pub fn albedo(&self) -> Vec3 {
        self.albedo
    }

    /// The phase function.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Whether the medium emits.
    pub fn emits(&self) -> bool {
        self.emission.is_some()
    }

    /// The majorant grid.
    pub fn majorant(&self) -> &MajorantGrid {
        &self.majorant
    }

    /// Full index-to-world map.
    pub fn index_to_world(&self) -> DMat4 {
        self.index_to_world
    }

    /// World-space axis-aligned bounds of the medium.
    pub fn world_bounds(&self) -> (DVec3, DVec3) {
        transform_box(&self.index_to_world, self.bounds_lo, self.bounds_hi)
    }

    /// The medium's bounds as an oriented box (index-space box, world-to-index map).
    pub fn oriented_box(&self) -> brume_bvh::OrientedBox {
        brume_bvh::OrientedBox {
            world_to_box: self.world_to_index,
            lo: self.bounds_lo,
            hi: self.bounds_hi,
        }
    }

    /// The part of `ray` (over `[0, t_max]`) inside the medium's bounds, in index space.
    pub fn intersect(&self, ray: &Ray, t_max: f64) -> Option<LocalRay> {
        let o = self.world_to_index.transform_point3(ray.o);
        let d = self.world_to_index.transform_vector3(ray.d);
        if !(o + d).is_finite() {
            // A non-finite ray crosses nothing (and never reaches the DDA).
            return None;
        }
        // Reciprocals clamped to ±1e300: a zero component gives a huge finite value rather
        // than infinity, so 0 · inv (a ray on a bounding plane) is 0, never NaN.
        let inv_d = (DVec3::ONE / d).clamp(DVec3::splat(-1e300), DVec3::splat(1e300));
        let ta = (self.bounds_lo - o) * inv_d;
        let tb = (self.bounds_hi - o) * inv_d;
        let near = ta.min(tb);
        let far = ta.max(tb);
        let t0 = near.max_element().max(0.0);
        let t1 = far.min_element().min(t_max);
        (t0 < t1).then_some(LocalRay {
            o,
            d,
            inv_d,
            t_min: t0,
            t_max: t1,
        })
    }

    /// The majorant segments along a local ray. Optically thick cells are refined (see
    /// [`Dda`]); in an emitting medium every refined segment keeps the emission floor, so
    /// that a huge extinction stays bounded work there too. A motion-blurred medium keeps
    /// its dilated coarse cells (the refinement bounds the density along the ray itself,
    /// not along its advected points).
    pub fn segments(&self, lr: &LocalRay) -> Dda<'_> {
        let refine = self.velocity.is_none().then_some((&*self.density, self.density_scale));
        let dda = self.majorant.segments(lr.o, lr.d, lr.inv_d, lr.t_min, lr.t_max, refine);
        if self.emission.is_some() {
            dda.with_floor(self.emission_floor)
        } else {
            dda
        }
    }

    /// Extinction at index-space point `p` (of the largest channel for chromatic media).
    /// Non-finite reconstructions count as zero.
    #[inline]
    pub fn sigma_t(&self, acc: &mut FloatAccessor<'_>, p: Vec3) -> f32 {
        let d = acc.sample_trilinear(p);
        extinction(self.density_scale, d)
    }

    /// Emitted radiance per metre at density-index-space point `p` (zero without
    /// emission), looked up through `acc`, this medium's emission accessor
    /// ([`GridMedium::emission_accessor`]).
    ///
    /// This is the one place where a medium's emitted radiance at a point is computed (v1
    /// grid emission and the principled shader's constant and blackbody terms). A principled
    /// shader's blackbody term can be negative in green and blue below about 1900 K
    /// (Blender's colour fit, which Cycles does not clamp); [`GridMedium::emission_bound`]
    /// bounds its magnitude.
    pub fn emission_at(&self, acc: &mut FloatAccessor<'_>, p: Vec3) -> Vec3 {
        let Some(em) = &self.emission else { return Vec3::ZERO };
        match em.kind {
            EmissionKind::Grid { radiance } => {
                let q = em.density_to_emission.transform_point3(p.as_dvec3()).as_vec3();
                let v = acc.sample_trilinear(q);
                if v > 0.0 && v.is_finite() { radiance * v } else { Vec3::ZERO }
            }
            EmissionKind::Principled {
                constant,
                blackbody,
                temperature,
                with_grid,
            } => {
                let Some(bb) = blackbody else { return constant };
                let t = if with_grid {
                    let q = em.density_to_emission.transform_point3(p.as_dvec3()).as_vec3();
                    // `max` maps NaN to 0, as Cycles' `fmaxf`.
                    temperature * acc.sample_trilinear(q).max(0.0)
                } else {
                    temperature
                };
                constant + bb.radiance(t)
            }
        }
    }

    /// The extinction floor kept wherever the medium emits (0 without emission): delta
    /// tracking's tentative collisions there have at least this density.
    pub fn emission_floor(&self) -> f32 {
        self.emission_floor
    }

    /// An accessor for emission lookups, if the medium emits.
    pub fn emission_accessor(&self) -> Option<FloatAccessor<'_>> {
        self.emission.as_ref().map(|em| em.grid.accessor())
    }

    /// An accessor for density lookups (one per thread and medium).
    pub fn accessor(&self) -> FloatAccessor<'_> {
        self.density.accessor()
    }
}

impl EmissionField {
    /// Adds to `key` what the majorant floor's test (`needs_floor` in
    /// [`GridMedium::assemble`]) reads of this field: the grid, the density-to-emission map
    /// and, for the principled model, [`EmissionField::bound`]'s inputs (a v1 emission's
    /// test asks only where the grid is non-zero, not its radiance).
    fn floor_key(&self, key: &mut MajorantKey) {
        key.floor_input_grid(&self.grid);
        key.floor_input_map(&self.density_to_emission);
        match self.kind {
            EmissionKind::Grid { .. } => key.floor_input_f32(&[0.0]),
            EmissionKind::Principled {
                constant,
                blackbody,
                temperature,
                with_grid,
            } => {
                let with_grid = if with_grid { 1.0 } else { 0.0 };
                key.floor_input_f32(&[1.0, constant.x, constant.y, constant.z, temperature, with_grid]);
                let bb = blackbody.map_or([0.0; 5], |b| [1.0, b.intensity, b.tint.x, b.tint.y, b.tint.z]);
                key.floor_input_f32(&bb);
            }
        }
    }

    /// Per channel, an upper bound of `|Le|` over the density-index-space box `lo..=hi`
    /// (the grid's values over the box's image, background included where it leaves the
    /// tree).
    fn bound(&self, lo: I64Vec3, hi: I64Vec3) -> Vec3 {
        let range_max = || {
            let (blo, bhi) = transform_box(&self.density_to_emission, lo.as_dvec3(), hi.as_dvec3());
            let limit = DVec3::splat(4.0e9);
            let (blo, bhi) = (blo.clamp(-limit, limit), bhi.clamp(-limit, limit));
            let r = box_range(
                &self.grid,
                blo.floor().as_i64vec3() - I64Vec3::ONE,
                bhi.ceil().as_i64vec3() + I64Vec3::ONE,
            );
            if r.is_empty() { 0.0 } else { r.max.max(0.0) }
        };
        match self.kind {
            EmissionKind::Grid { radiance } => radiance.abs() * range_max(),
            EmissionKind::Principled {
                constant,
                blackbody,
                temperature,
                with_grid,
            } => {
                let Some(bb) = blackbody else { return constant.abs() };
                let t_max = if with_grid { temperature * range_max() } else { temperature };
                (constant.abs() + bb.bound(t_max)).min(Vec3::splat(f32::MAX))
            }
        }
    }
}

/// The axis-aligned box containing the image of box `[lo, hi]` under affine `m`.
pub fn transform_box(m: &DMat4, lo: DVec3, hi: DVec3) -> (DVec3, DVec3) {
    let mut out_lo = DVec3::splat(f64::INFINITY);
    let mut out_hi = DVec3::splat(f64::NEG_INFINITY);
    for corner in 0..8 {
        let p = DVec3::new(
            if corner & 1 == 0 { lo.x } else { hi.x },
            if corner & 2 == 0 { lo.y } else { hi.y },
            if corner & 4 == 0 { lo.z } else { hi.z },
        );
        let q = m.transform_point3(p);
        out_lo = out_lo.min(q);
        out_hi = out_hi.max(q);
    }
    (out_lo, out_hi)
}

/// Motion blur (issue 14).
impl GridMedium {
    /// Whether the medium is advected by a velocity field.
    #[inline]
    pub fn has_velocity(&self) -> bool {
        self.velocity.is_some()
    }

    /// The majorant dilation in voxels per axis (zero for a static medium).
    pub fn motion_dilation(&self) -> I64Vec3 {
        self.velocity.as_ref().map_or(I64Vec3::ZERO, |v| v.dilation)
    }

    /// The point whose grids are seen at density-index-space point `p` at time `time`
    /// (seconds from the frame): `p - v(p) · time`, `v` the velocity field there (scale
    /// and units folded in), or `p` itself for a static medium. The ONE place lookups are
    /// displaced: every grid of the medium (density, emission, colour, ...) is looked up at
    /// the point this returns.
    #[inline]
    pub fn advect(&self, p: Vec3, time: f32) -> Vec3 {
        let Some(v) = &self.velocity else { return p };
        let q = match &v.density_to_velocity {
            None => p,
            Some(m) => m.transform_point3(p.as_dvec3()).as_vec3(),
        };
        let u = Vec3::from(v.grid.sample_vector_finite(q, v.staggered));
        p - v.to_index * (u * time)
    }
}

/// The advection of a medium with density index-to-world map `index_to_world`, and the
/// majorant dilation it needs: per axis, `Σ_j |to_index[a][j]| · max |v_j| · max |t|`
/// voxels rounded up, plus one for the f32 arithmetic of the lookup point.
fn velocity_field(density: &FloatGrid, index_to_world: DMat4, v: Velocity) -> VelocityField {
    let to_index = DMat3::from_mat4(density.world_to_index()) * v.scale;
    let density_to_velocity = v.index_to_world.inverse() * index_to_world;
    let density_to_velocity = (!density_to_velocity.abs_diff_eq(DMat4::IDENTITY, 1e-12)).then_some(density_to_velocity);
    let vmax = DVec3::from(v.grid.component_abs_max().map(f64::from));
    let dilation = displacement_voxels(&to_index, vmax, v.max_time, true);
    // Trilinear lookups reach one voxel beyond the stored values, staggered ones half a
    // voxel more: two voxels of margin, mapped to density index space.
    let support = (v.grid.background() == [0.0; 3])
        .then(|| v.grid.stored_index_bbox())
        .flatten()
        .map(|(slo, shi)| {
            let to_density = density_to_velocity.map_or(DMat4::IDENTITY, |m| m.inverse());
            let (slo, shi) = transform_box(&to_density, slo.as_dvec3() - 2.0, shi.as_dvec3() + 2.0);
            let limit = I64Vec3::splat(1 << 32);
            (
                slo.floor().as_i64vec3().clamp(-limit, limit),
                shi.ceil().as_i64vec3().clamp(-limit, limit),
            )
        });
    VelocityField {
        grid: v.grid,
        staggered: v.staggered,
        density_to_velocity,
        to_index: to_index.as_mat3(),
        dilation,
        to_index_f64: to_index,
        max_time: v.max_time.abs(),
        support,
    }
}

/// Per axis, the voxels (of density index space) by which lookups move at most over the
/// shutter when every velocity component `j` is at most `vmax[j]` in magnitude:
/// `Σ_j |to_index[a][j]| · vmax[j] · max_time` rounded up, plus one for the f32 arithmetic
/// of the lookup point, clamped to 2^32. Without `always_pad`, 0 where that displacement is
/// exactly 0 (every velocity read is 0, so `p - to_index · (0 · t)` is `p` itself).
fn displacement_voxels(to_index: &DMat3, vmax: DVec3, max_time: f64, always_pad: bool) -> I64Vec3 {
    let rows = to_index.transpose();
    let limit = (1i64 << 32) as f64;
    I64Vec3::from_array([0, 1, 2].map(|a| {
        let d = rows.col(a).abs().dot(vmax) * max_time.abs();
        if d == 0.0 && !always_pad {
            0
        } else if d.is_finite() {
            (d.ceil() + 1.0).min(limit) as i64
        } else {
            limit as i64
        }
    }))
}

/// Per-block majorant dilation (issue 14).
impl VelocityField {
    /// The dilation of the majorant cell over density-index box `[lo, hi]` (continuous:
    /// every lookup point of a ray inside it): the lookups there read the velocity at the
    /// point itself (first-order advection), so they move by at most the shutter's largest
    /// |time| times the largest velocity stored where those reads reach, the box mapped to
    /// the velocity grid's index space grown by the trilinear and staggered footprints (one
    /// voxel below, two above, and the f32 slack far from the origin). Never above the global
    /// [`VelocityField::dilation`]; 0 where every velocity there reads exactly 0.
    fn cell_dilation(&self, lo: I64Vec3, hi: I64Vec3) -> I64Vec3 {
        let (vlo, vhi) = match &self.density_to_velocity {
            None => (lo.as_dvec3(), hi.as_dvec3()),
            Some(m) => transform_box(m, lo.as_dvec3(), hi.as_dvec3()),
        };
        if !(vlo.is_finite() && vhi.is_finite()) {
            return self.dilation;
        }
        let slack = f32_slack(vlo.abs().max(vhi.abs()).max_element()) as f64;
        let (vlo, vhi) = ((vlo - 1.0 - slack).floor(), (vhi + 2.0 + slack).ceil());
        let (min, max) = (DVec3::splat(f64::from(i32::MIN)), DVec3::splat(f64::from(i32::MAX)));
        let (a, b) = (vlo.clamp(min, max), vhi.clamp(min, max));
        let mut m = self.grid.component_abs_max_in(a.as_ivec3(), b.as_ivec3());
        if a != vlo || b != vhi {
            // The box leaves the i32 range: lookups there read the background.
            let bg = self.grid.background();
            for c in 0..3 {
                if bg[c].is_finite() {
                    m[c] = m[c].max(bg[c].abs());
                }
            }
        }
        let vmax = DVec3::from(m.map(f64::from));
        displacement_voxels(&self.to_index_f64, vmax, self.max_time, false).min(self.dilation)
    }
}
