//! `volpath`: the unbiased volumetric path tracer.
//!
//! Glossary (names follow pbrt-v4, 4th ed., ch. 14, and Novák et al. 2018, "Monte Carlo
//! methods for volumetric light transport simulation"):
//! - `beta`: path throughput weight; `sigma_t`, `sigma_maj`: extinction and its majorant.
//! - Free flights by **delta tracking** (Woodcock): tentative collisions drawn from the
//!   majorant; a collision is real with probability `sigma_t / sigma_maj`, else null.
//!   sigma_t is the same in every channel here, so null collisions leave `beta` unchanged
//!   and a real collision multiplies it by the albedo `sigma_s / sigma_t` (absorption is
//!   handled by weighting, not termination, as in Mitsuba 3's volpath).
//! - **Emission** `Le` (radiance per metre) is gathered at every tentative collision as
//!   `beta * Le / sigma_maj`, an unbiased estimate of `∫ T(t) Le(t) dt`.
//!   Where the scene samples its emissive media as lights (`Scene::volume_light`), the
//!   emission gathered along a phase/BSDF-sampled ray is weighted by the power heuristic of
//!   the direction's density against the light's directional density, tapered near the
//!   vertex (`LightSelection::volume_light_weight`; `crate::volume_light` has the pdfs).
//!   Where the random number falls below the segment's minorant the collision is real
//!   whatever the density: no lookup (the same outcome the lookup would give).
//! - Shadow rays by **residual ratio tracking** (`tracking::ratio_tracking`): the
//!   minorant's share of the optical depth exactly, the rest by ratio tracking
//!   `Π (1 - (sigma_t - sigma_min) / (sigma_maj - sigma_min))`, with Russian roulette once
//!   the running estimate is small (pbrt-v4 §14.2.2); unbiased.
//! - **Next-event estimation** (`scattering::sample_light`): one light chosen among the
//!   delta lights, the environment and the emissive surfaces with probability
//!   proportional to an estimate of its unshadowed contribution at the vertex (Mitsuba
//!   chooses uniformly; this lowers the variance on a sun-and-sky cloud by ~30%); the
//!   environment is sampled uniformly over the sphere (a map by its importance
//!   distribution, `envmap.rs`), area lights by area × radiance, sphere lights by the cone
//!   they subtend, emissive media by a point sampled by power over their cells, all
//!   combined with phase/BSDF sampling by the power heuristic; shadow
//!   rays test surfaces (and sphere lights) for occlusion before any medium work.
//! - **Surfaces**: Lambertian (cosine-sampled), one- or two-sided; emitters hit by
//!   BSDF/phase sampling count with their MIS weight. The medium walk of every segment
//!   stops at the closest surface, so media in front of, behind and around surfaces
//!   attenuate everything that crosses them. The MIS weights
//!   depend on directions only; both techniques estimate transmittance without bias
//!   (delta vs. ratio tracking), so the combination is unbiased.
//! - `max_depth` counts like Mitsuba 3: 1 = emission seen directly, 2 = single scattering.
//! - **Russian roulette** from depth `rr_depth` on, survival `min(max(beta), 0.95)`.
//! - **Chromatic extinction** (a scene with a medium whose `extinction_color` is not grey):
//!   the same loop instantiated with `CHROMATIC = true`: a hero channel per path decides
//!   real vs. null collisions, null and real events update `beta` by spectral MIS
//!   (`crate::spectral::SpectralMis`), shadow rays ratio-track all channels at once. Grey
//!   scenes run the `CHROMATIC = false` instance, which is the scalar code unchanged.

use std::ops::ControlFlow;

use glam::Vec3;

use super::scattering::{LightSelection, Scattering, ShadowTransmittance, sample_light};
use super::{Integrator, PathSample, ThreadContext};
use crate::Ray;
use crate::lights::power_heuristic;
use crate::ray_media::RayMedia;
use crate::sampler::{Sampler, slot};
use crate::scene::Scene;
use crate::spectral::{SpectralMis, ratio_tracking_rgb_from};
use crate::tracking::{ratio_tracking_from, sample_t_maj_from};

/// The volumetric path tracer.
#[derive(Clone, Debug)]
pub struct VolPath {
    /// Longest path (Mitsuba's convention); `u32::MAX` for unlimited.
    pub max_depth: u32,
    /// Depth from which Russian roulette may end paths.
    pub rr_depth: u32,
}

impl VolPath {
    /// A path tracer with Mitsuba's default Russian-roulette depth (5).
    pub fn new(max_depth: u32) -> Self {
        VolPath { max_depth, rr_depth: 5 }
    }
}

impl Integrator for VolPath {
    fn radiance(&self, scene: &Scene, camera_ray: Ray, sampler: &mut Sampler, ctx: &mut ThreadContext<'_>) -> PathSample {
        if scene.is_chromatic() {
            self.trace::<true>(scene, camera_ray, sampler, ctx)
        } else {
            self.trace::<false>(scene, camera_ray, sampler, ctx)
        }
    }
}

impl VolPath {
    /// One camera path; `CHROMATIC` selects the spectral-MIS free flights (module docs).
    #[inline(always)]
    fn trace<const CHROMATIC: bool>(
        &self,
        scene: &Scene,
        camera_ray: Ray,
        sampler: &mut Sampler,
        ctx: &mut ThreadContext<'_>,
    ) -> PathSample {
        // The hero channel (chromatic scenes only: grey ones draw no extra number).
        sampler.start_vertex(0);
        let mut mis = SpectralMis::new(if CHROMATIC { sampler.ld_1d(slot::CAMERA_HERO) } else { 0.0 });
        let mut l = Vec3::ZERO;
        let mut beta = Vec3::ONE;
        let mut alpha = 0.0f32;
        let mut depth = 0u32;
        // Solid-angle density of the current ray's direction, for MIS against light
        // sampling; `None` for the camera ray.
        let mut dir_pdf: Option<f64> = None;
        // Light-selection probabilities at the previous vertex.
        let mut selection = LightSelection::default();
        let mut ray = camera_ray;
        let emits = scene.has_emission();
        loop {
            // This vertex's stratified dimensions (free flight, light, continuation).
            sampler.start_vertex(depth);
            // The closest surface bounds the medium walk; a sphere light in front of it
            // hides it.
            let (hit, sphere_hit, t_surface) = scene.closest_hit(&ray);

            // Sample the next real collision before it (delta tracking).
            let media = RayMedia::new(scene, &ray, t_surface);
            // Emission gathered along this ray is MIS-weighted against the volume light's
            // sampling at the previous vertex (`None`: full weight, the v1 code unchanged).
            let emission_mis = match (dir_pdf, &scene.volume_light) {
                (Some(pdf), Some(light)) if emits && selection.volume > 0.0 && !media.is_empty() => {
                    Some((light, selection.volume_light_weight(scene, pdf, ray.d), selection.from, ray))
                }
                _ => None,
            };
            // The weight at a tentative collision at `t`: 1 - the light sample's weight there.
            let emission_weight = |t: f64| -> Option<f32> {
                emission_mis
                    .map(|(light, w_dir, from, ray)| (1.0 - w_dir * light.taper((ray.o + ray.d * t - from).length_squared())) as f32)
            };
            let mut collision: Option<(f64, f32)> = None;
            // Chromatic: the per-channel extinction at the collision; whether a null
            // collision left no channel able to continue.
            let mut collision_rgb = Vec3::ZERO;
            let mut dead = false;
            if !media.is_empty() {
                let stats = &mut ctx.stats;
                let acc = &mut ctx.accessors;
                let mut n_segments = 0u64;
                let segments = media.segments(scene).inspect(|_| n_segments += 1);
                let tau = sampler
                    .ld_optical_depth_opt(slot::FLIGHT)
                    .unwrap_or_else(|| sampler.optical_depth());
                // The first tentative collision's real/null decision is stratified too.
                let mut first = true;
                sample_t_maj_from(segments, tau, sampler, |t, seg, smp| {
                    let u = if first {
                        first = false;
                        smp.ld_1d(slot::FLIGHT_ACCEPT)
                    } else {
                        smp.next_f64()
                    } * seg.sigma_maj;
                    if CHROMATIC {
                        let (sigma_t, emission) = if emits {
                            media.coefficients_rgb(scene, acc, t)
                        } else {
                            (media.sigma_t_rgb(scene, acc, t), Vec3::ZERO)
                        };
                        if emits {
                            match emission_weight(t) {
                                None => l += beta * emission / seg.sigma_maj as f32,
                                Some(w) => l += beta * emission * (w / seg.sigma_maj as f32),
                            }
                        }
                        // Real or null with the hero channel's probabilities.
                        if u < f64::from(mis.of_hero(sigma_t)) {
                            stats.real_collisions += 1;
                            collision = Some((t, sigma_t.max_element()));
                            collision_rgb = sigma_t;
                            return ControlFlow::Break(());
                        }
                        stats.null_collisions += 1;
                        if !mis.null(&mut beta, seg.sigma_maj, sigma_t) {
                            dead = true;
                            return ControlFlow::Break(());
                        }
                        return ControlFlow::Continue(());
                    }
                    // Below the minorant the collision is real whatever the density is:
                    // no lookup (the outcome is the one the lookup would give).
                    if !emits && u < seg.sigma_min && media.is_single() {
                        stats.real_collisions += 1;
                        stats.minorant_accepts += 1;
                        // (The σ_t kept here is read only where media overlap, which
                        // `is_single` excludes.)
                        collision = Some((t, seg.sigma_min as f32));
                        return ControlFlow::Break(());
                    }
                    let (sigma_t, emission) = if emits {
                        let c = media.coefficients(scene, acc, t);
                        (c.sigma_t, c.emission)
                    } else {
                        (media.sigma_t(scene, acc, t), Vec3::ZERO)
                    };
                    // Gather emission at every tentative collision.
                    if emits {
                        match emission_weight(t) {
                            None => l += beta * emission / seg.sigma_maj as f32,
                            Some(w) => l += beta * emission * (w / seg.sigma_maj as f32),
                        }
                    }
                    if u < f64::from(sigma_t) {
                        stats.real_collisions += 1;
                        collision = Some((t, sigma_t));
                        ControlFlow::Break(())
                    } else {
                        stats.null_collisions += 1;
                        ControlFlow::Continue(())
                    }
                });
                ctx.stats.majorant_segments += n_segments;
            }
            if CHROMATIC && dead {
                break;
            }

            // What the ray reached: a medium collision, a surface, or nothing.
            let (p, scatter_medium, surface) = match (collision, hit) {
                (Some((t, _)), _) if CHROMATIC => (
                    ray.o + ray.d * t,
                    Some(media.scatter_rgb(scene, &mut ctx.accessors, t, collision_rgb)),
                    None,
                ),
                (Some((t, sigma_t)), _) => (ray.o + ray.d * t, Some(media.scatter(scene, &mut ctx.accessors, t, sigma_t)), None),
                (None, Some(h)) => (h.p, None, Some(h)),
                (None, None) => {
                    if let Some((_, index, outside)) = sphere_hit {
                        // A sphere light (black from inside), MIS-weighted against its
                        // sampling at the previous vertex.
                        if depth == 0 {
                            alpha = 1.0;
                        }
                        if let (true, Some(sphere)) = (outside, scene.sphere_lights.get(index)) {
                            let w = dir_pdf.map_or(1.0, |pdf| power_heuristic(pdf, selection.sphere_pdf(scene, index)));
                            l += beta * sphere.radiance * w as f32;
                        }
                        break;
                    }
                    // Escaped: the environment, MIS-weighted against light sampling.
                    if let Some(env) = scene.environment_light() {
                        let le = env.eval(ray.d);
                        let w = dir_pdf.map_or(1.0, |pdf| power_heuristic(pdf, env.pdf(ray.d) * selection.env));
                        l += beta * le * w as f32;
                    }
                    break;
                }
            };
            if depth == 0 {
                alpha = 1.0;
            }

            let scattering = if let Some(scatter) = &scatter_medium {
                if CHROMATIC {
                    mis.real(&mut beta, collision_rgb, scatter.albedo);
                } else {
                    beta *= scatter.albedo;
                }
                Scattering::Phase(&scatter.phase)
            } else {
                let Some(h) = surface else { break };
                let Some(surfaces) = &scene.surfaces else { break };
                let wo = -ray.d;
                // Light emitted by the surface, MIS-weighted against area-light sampling.
                let le = surfaces.emitted(&h, wo);
                if le != Vec3::ZERO {
                    let w = dir_pdf.map_or(1.0, |pdf| {
                        let cos = h.n_geo.dot(wo).abs();
                        let pdf_light = selection.area * surfaces.emitter_pdf_area(&h) * h.t * h.t / cos.max(1e-12);
                        power_heuristic(pdf, pdf_light)
                    });
                    l += beta * le * w as f32;
                }
                let material = surfaces.material(&h);
                // The side is the shading normal's (Mitsuba's convention).
                let front = h.n_shade.dot(wo) > 0.0;
                if !front && !material.double_sided {
                    // One-sided surfaces are black from behind.
                    break;
                }
                let flip = if front { 1.0 } else { -1.0 };
                Scattering::Lambert {
                    albedo: material.albedo(h.uv),
                    n_shade: h.n_shade * flip,
                    n_geo: h.n_geo * flip,
                }
            };

            depth += 1;
            if depth >= self.max_depth || beta == Vec3::ZERO {
                break;
            }

            // Next-event estimation.
            let (direct, sel) = sample_light(self, scene, p, ray.d, &scattering, sampler, ctx);
            l += beta * direct;
            selection = sel;

            // Sample the continuation (phase function or BSDF).
            let Some(next) = scattering.sample_stratified(ray.d, sampler) else {
                break;
            };
            beta *= next.weight;
            dir_pdf = Some(next.pdf);
            ray = Ray {
                o: scattering.origin(p, next.wi),
                d: next.wi,
            };

            // Russian roulette.
            if depth >= self.rr_depth {
                let q = beta.max_element().min(0.95);
                if !(q > 0.0) || sampler.ld_roulette(slot::ROULETTE) >= q {
                    break;
                }
                beta /= q;
            }
        }
        PathSample { radiance: l, alpha }
    }
}

impl ShadowTransmittance for VolPath {
    /// Volpath MIS-weights the emission delta tracking gathers, so it samples the
    /// emissive media as lights (where the scene has [`Scene::volume_light`]).
    fn samples_volume_emission(&self) -> bool {
        true
    }

    fn media_transmittance(&self, scene: &Scene, ray: &Ray, t_max: f64, sampler: &mut Sampler, ctx: &mut ThreadContext<'_>) -> Vec3 {
        // The shadow ray's first optical depth is a stratified dimension of the vertex.
        let first = sampler.ld_optical_depth_opt(slot::SHADOW);
        transmittance_rgb_with(scene, ray, t_max, first, sampler, ctx)
    }
}

/// Ratio-tracking estimate of the per-channel transmittance along `ray` over `[0, t_max]`:
/// the scalar [`transmittance`] where every medium crossed is grey, all three channels at
/// once against the common majorant where one is chromatic (`crate::spectral`).
pub fn transmittance_rgb(scene: &Scene, ray: &Ray, t_max: f64, sampler: &mut Sampler, ctx: &mut ThreadContext<'_>) -> Vec3 {
    transmittance_rgb_with(scene, ray, t_max, None, sampler, ctx)
}

/// [`transmittance_rgb`] with the first optical depth `first` given (`None`: from the
/// stream, drawn only where a medium is crossed).
fn transmittance_rgb_with(
    scene: &Scene,
    ray: &Ray,
    t_max: f64,
    first: Option<f64>,
    sampler: &mut Sampler,
    ctx: &mut ThreadContext<'_>,
) -> Vec3 {
    let media = RayMedia::new(scene, ray, t_max);
    if !media.is_chromatic(scene) {
        return Vec3::splat(transmittance_in(scene, &media, first, sampler, ctx));
    }
    ctx.stats.shadow_rays += 1;
    let stats = &mut ctx.stats;
    let acc = &mut ctx.accessors;
    let mut n_segments = 0u64;
    let segments = media.segments(scene).inspect(|_| n_segments += 1);
    let tau = first.unwrap_or_else(|| sampler.optical_depth());
    let tr = ratio_tracking_rgb_from(segments, tau, sampler, media.control_ratio(scene), |t| {
        stats.shadow_collisions += 1;
        media.sigma_t_rgb(scene, acc, t)
    });
    ctx.stats.majorant_segments += n_segments;
    tr
}

/// Ratio-tracking estimate of the transmittance along `ray` over `[0, t_max]`.
pub fn transmittance(scene: &Scene, ray: &Ray, t_max: f64, sampler: &mut Sampler, ctx: &mut ThreadContext<'_>) -> f32 {
    let media = RayMedia::new(scene, ray, t_max);
    transmittance_in(scene, &media, None, sampler, ctx)
}

/// [`transmittance`] through the media `media` of a ray (grey: the scalar extinction).
#[inline]
fn transmittance_in(scene: &Scene, media: &RayMedia, first: Option<f64>, sampler: &mut Sampler, ctx: &mut ThreadContext<'_>) -> f32 {
    ctx.stats.shadow_rays += 1;
    if media.is_empty() {
        return 1.0;
    }
    let stats = &mut ctx.stats;
    let acc = &mut ctx.accessors;
    let mut n_segments = 0u64;
    let segments = media.segments(scene).inspect(|_| n_segments += 1);
    let tau = first.unwrap_or_else(|| sampler.optical_depth());
    let tr = ratio_tracking_from(segments, tau, sampler, |t| {
        stats.shadow_collisions += 1;
        f64::from(media.sigma_t(scene, acc, t))
    });
    ctx.stats.majorant_segments += n_segments;
    tr as f32
}
