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
//! - Shadow rays by **ratio tracking**: `T ≈ Π (1 - sigma_t / sigma_maj)`, with Russian
//!   roulette once the running estimate is small (pbrt-v4 §14.2.2); unbiased.
//! - **Next-event estimation**: one light chosen among the delta lights and the
//!   environment with probability proportional to its unshadowed contribution at the
//!   vertex (Mitsuba chooses uniformly; this halves the variance on a sun-and-sky cloud);
//!   the environment is sampled uniformly over the sphere and combined with
//!   phase-function sampling by the power heuristic. The MIS weights
//!   depend on directions only; both techniques estimate transmittance without bias
//!   (delta vs. ratio tracking), so the combination is unbiased.
//! - `max_depth` counts like Mitsuba 3: 1 = emission seen directly, 2 = single scattering.
//! - **Russian roulette** from depth `rr_depth` on, survival `min(max(beta), 0.95)`.

use std::ops::ControlFlow;

use glam::{DVec3, Vec3};

use super::{Integrator, PathSample, ThreadContext};
use crate::Ray;
use crate::lights::{UNIFORM_SPHERE_PDF, power_heuristic, uniform_sphere};
use crate::ray_media::{PhaseMix, RayMedia};
use crate::sampler::Sampler;
use crate::scene::Scene;
use crate::tracking::sample_t_maj;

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
        let mut l = Vec3::ZERO;
        let mut beta = Vec3::ONE;
        let mut alpha = 0.0f32;
        let mut depth = 0u32;
        // Solid-angle density of the direction of the current ray, for MIS against
        // environment sampling; `None` for the camera ray.
        let mut dir_pdf: Option<f64> = None;
        // Probability that light sampling at the previous vertex chose the environment.
        let mut env_select = 0.0f64;
        let mut ray = camera_ray;
        let emits = scene.has_emission();
        loop {
            // Sample the next real collision along the ray (delta tracking).
            let media = RayMedia::new(scene, &ray, f64::INFINITY);
            let mut collision: Option<(f64, f32)> = None;
            if !media.is_empty() {
                let stats = &mut ctx.stats;
                let acc = &mut ctx.accessors;
                sample_t_maj(media.segments(scene), sampler, |t, sigma_maj, smp| {
                    let (sigma_t, emission) = if emits {
                        let c = media.coefficients(scene, acc, t);
                        (c.sigma_t, c.emission)
                    } else {
                        (media.sigma_t(scene, acc, t), Vec3::ZERO)
                    };
                    // Gather emission at every tentative collision.
                    if emits {
                        l += beta * emission / sigma_maj as f32;
                    }
                    if smp.next_f64() * sigma_maj < f64::from(sigma_t) {
                        stats.real_collisions += 1;
                        collision = Some((t, sigma_t));
                        ControlFlow::Break(())
                    } else {
                        stats.null_collisions += 1;
                        ControlFlow::Continue(())
                    }
                });
            }

            let Some((t, sigma_t)) = collision else {
                // The ray escaped: the environment, MIS-weighted against light sampling.
                if let Some(env) = scene.environment {
                    let w = match dir_pdf {
                        None => 1.0,
                        Some(pdf) => power_heuristic(pdf, UNIFORM_SPHERE_PDF * env_select),
                    };
                    l += beta * env * w as f32;
                }
                break;
            };

            // A real collision: scattering with probability albedo (folded into beta).
            if depth == 0 {
                alpha = 1.0;
            }
            depth += 1;
            if depth >= self.max_depth {
                break;
            }
            let p = ray.o + ray.d * t;
            let scatter = media.scatter(scene, &mut ctx.accessors, t, sigma_t);
            beta *= scatter.albedo;
            if beta == Vec3::ZERO {
                break;
            }

            // Next-event estimation.
            let (direct, p_env) = self.sample_light(scene, p, ray.d, &scatter.phase, sampler, ctx);
            l += beta * direct;
            env_select = p_env;

            // Phase-function sampling for the next direction.
            let (d_out, weight, pdf) = scatter.phase.sample(ray.d, sampler.next_f64(), sampler.next_f64(), sampler.next_f64());
            beta *= weight;
            dir_pdf = Some(pdf);
            ray = Ray { o: p, d: d_out };

            // Russian roulette.
            if depth >= self.rr_depth {
                let q = beta.max_element().min(0.95);
                if !(q > 0.0) || sampler.next_f32() >= q {
                    break;
                }
                beta /= q;
            }
        }
        PathSample { radiance: l, alpha }
    }
}

impl VolPath {
    /// Next-event estimation at medium point `p` for a path travelling along `d_in`.
    ///
    /// One light is chosen with probability proportional to its unshadowed contribution
    /// at `p`: `E · p(d_in, wi)` for a delta light, `L_env` for the environment (the phase
    /// function integrates to one). Every light that could contribute has a non-zero
    /// probability, so the estimate is unbiased. Returns the contribution and the
    /// probability with which the environment was eligible (for MIS on escape).
    fn sample_light(&self, scene: &Scene, p: DVec3, d_in: DVec3, phase: &PhaseMix, sampler: &mut Sampler, ctx: &mut ThreadContext<'_>) -> (Vec3, f64) {
        const MAX_LIGHTS: usize = 16;
        let mut weights = [0.0f64; MAX_LIGHTS + 1];
        let n_delta = scene.lights.len().min(MAX_LIGHTS);
        let mut total = 0.0;
        for (i, light) in scene.lights.iter().take(n_delta).enumerate() {
            if let Some(inc) = light.incident(p) {
                let f = phase.eval(d_in, inc.wi).value;
                weights[i] = f64::from((inc.irradiance * f).element_sum());
                total += weights[i];
            }
        }
        if let Some(env) = scene.environment {
            weights[n_delta] = f64::from(env.element_sum());
            total += weights[n_delta];
        }
        if !(total > 0.0) {
            return (Vec3::ZERO, 0.0);
        }
        let p_env = weights[n_delta] / total;
        let u = sampler.next_f64() * total;
        let mut acc = 0.0;
        let mut chosen = n_delta;
        for (i, w) in weights.iter().take(n_delta).enumerate() {
            acc += w;
            if u < acc && *w > 0.0 {
                chosen = i;
                break;
            }
        }
        if chosen < n_delta {
            let light = &scene.lights[chosen];
            let p_light = weights[chosen] / total;
            let Some(inc) = light.incident(p) else { return (Vec3::ZERO, p_env) };
            let f = phase.eval(d_in, inc.wi).value;
            let tr = transmittance(scene, &Ray { o: p, d: inc.wi }, inc.distance, sampler, ctx);
            return (inc.irradiance * f * (tr / p_light as f32), p_env);
        }
        // The environment: a uniform direction, MIS with phase sampling.
        let Some(env) = scene.environment else { return (Vec3::ZERO, p_env) };
        let wi = uniform_sphere(sampler.next_f64(), sampler.next_f64());
        let pdf_light = UNIFORM_SPHERE_PDF * p_env;
        let e = phase.eval(d_in, wi);
        if e.value == Vec3::ZERO {
            return (Vec3::ZERO, p_env);
        }
        let tr = transmittance(scene, &Ray { o: p, d: wi }, f64::INFINITY, sampler, ctx);
        let w = power_heuristic(pdf_light, e.pdf);
        (env * e.value * (tr * (w / pdf_light) as f32), p_env)
    }
}

/// Ratio-tracking estimate of the transmittance along `ray` over `[0, t_max]`.
pub fn transmittance(scene: &Scene, ray: &Ray, t_max: f64, sampler: &mut Sampler, ctx: &mut ThreadContext<'_>) -> f32 {
    ctx.stats.shadow_rays += 1;
    let media = RayMedia::new(scene, ray, t_max);
    if media.is_empty() {
        return 1.0;
    }
    let mut tr = 1.0f64;
    let stats = &mut ctx.stats;
    let acc = &mut ctx.accessors;
    sample_t_maj(media.segments(scene), sampler, |t, sigma_maj, smp| {
        stats.shadow_collisions += 1;
        let sigma_t = f64::from(media.sigma_t(scene, acc, t));
        tr *= (1.0 - sigma_t / sigma_maj).max(0.0);
        // Russian roulette on a small running estimate keeps the walk short, unbiased.
        if tr < 0.05 {
            if smp.next_f64() < 0.75 {
                tr = 0.0;
            } else {
                tr /= 0.25;
            }
        }
        if tr > 0.0 { ControlFlow::Continue(()) } else { ControlFlow::Break(()) }
    });
    tr as f32
}
