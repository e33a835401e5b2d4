//! What scatters at a path vertex, for both integrators: a medium's phase function or a
//! surface's Lambertian BSDF, and next-event estimation toward every kind of light.

use std::f64::consts::{FRAC_1_PI, PI};

use glam::{DVec3, Vec3};
use smallvec::SmallVec;

use crate::Ray;
use crate::frame::Frame;
use crate::light_tree::Receiver;
use crate::lights::{IncidentLight, Light, SphereLight, UNIFORM_SPHERE_PDF, power_heuristic};
use crate::ray_media::PhaseMix;
use crate::sampler::{Sampler, slot};
use crate::scene::Scene;
use crate::surfaces::Surfaces;

/// The scattering function at a vertex.
#[derive(Clone, Debug)]
pub enum Scattering<'a> {
    /// A medium point.
    Phase(&'a PhaseMix),
    /// A Lambertian surface point, the shading normal oriented toward the side the path
    /// came from. As in Mitsuba 3, the BSDF lives in the shading frame: it is non-zero
    /// where both directions lie above the shading normal's hemisphere, and the geometric
    /// normal only places ray origins (so images agree with Mitsuba's on smooth meshes).
    Lambert {
        /// Diffuse albedo.
        albedo: Vec3,
        /// Shading normal.
        n_shade: DVec3,
        /// Geometric normal.
        n_geo: DVec3,
    },
}

/// A scattering function's value (cosine included for surfaces) and sampling density.
#[derive(Clone, Copy, Debug)]
pub struct ScatterEval {
    /// `f(d_in, wi)` (times |cos| at surfaces), per channel.
    pub value: Vec3,
    /// Solid-angle density with which `sample` draws `wi`.
    pub pdf: f64,
}

/// A sampled continuation.
#[derive(Clone, Copy, Debug)]
pub struct ScatterSample {
    /// New direction.
    pub wi: DVec3,
    /// value / pdf.
    pub weight: Vec3,
    /// Solid-angle density.
    pub pdf: f64,
}

impl Scattering<'_> {
    /// Evaluates the function for a path travelling along `d_in` leaving along `wi`.
    pub fn eval(&self, d_in: DVec3, wi: DVec3) -> ScatterEval {
        match self {
            Scattering::Phase(phase) => {
                let e = phase.eval(d_in, wi);
                ScatterEval {
                    value: e.value,
                    pdf: e.pdf,
                }
            }
            Scattering::Lambert { albedo, n_shade, .. } => {
                let cos = wi.dot(*n_shade).max(0.0);
                ScatterEval {
                    value: *albedo * (cos * FRAC_1_PI) as f32,
                    pdf: cos * FRAC_1_PI,
                }
            }
        }
    }

    /// Samples a continuation direction.
    pub fn sample(&self, d_in: DVec3, sampler: &mut Sampler) -> Option<ScatterSample> {
        match self {
            Scattering::Phase(_) => {
                let u0 = sampler.next_f64();
                let u1 = sampler.next_f64();
                self.sample_with(d_in, u0, (u1, sampler.next_f64()))
            }
            Scattering::Lambert { .. } => {
                let u1 = sampler.next_f64();
                self.sample_with(d_in, 0.0, (u1, sampler.next_f64()))
            }
        }
    }

    /// [`Scattering::sample`] from the vertex's stratified dimensions (the phase lobe,
    /// then the direction; a surface draws no lobe).
    pub fn sample_stratified(&self, d_in: DVec3, sampler: &mut Sampler) -> Option<ScatterSample> {
        // (A single lobe needs no lobe number; the stream still draws it, as it always did.)
        let u_lobe = match self {
            Scattering::Phase(phase) if phase.lobes() > 1 || !sampler.is_stratified() => sampler.ld_1d(slot::SCATTER_LOBE),
            _ => 0.0,
        };
        self.sample_with(d_in, u_lobe, sampler.ld_2d(slot::SCATTER_DIR))
    }

    /// Samples a continuation direction from the numbers `u_lobe` (the phase lobe; unused
    /// by a surface) and `u` (the direction).
    pub fn sample_with(&self, d_in: DVec3, u_lobe: f64, u: (f64, f64)) -> Option<ScatterSample> {
        match self {
            Scattering::Phase(phase) => {
                let (wi, weight, pdf) = phase.sample(d_in, u_lobe, u.0, u.1);
                Some(ScatterSample { wi, weight, pdf })
            }
            Scattering::Lambert { albedo, n_shade, .. } => {
                // Cosine-weighted hemisphere around the shading normal.
                let (u1, u2) = u;
                let r = u1.sqrt();
                let phi = 2.0 * PI * u2;
                let local = DVec3::new(r * phi.cos(), r * phi.sin(), (1.0 - u1).max(0.0).sqrt());
                let wi = Frame::from_z(*n_shade).to_world(local).normalize();
                if local.z <= 0.0 {
                    return None;
                }
                Some(ScatterSample {
                    wi,
                    weight: *albedo,
                    pdf: local.z * FRAC_1_PI,
                })
            }
        }
    }

    /// What the light tree needs to know of this vertex.
    pub fn receiver(&self) -> Receiver {
        match self {
            Scattering::Phase(_) => Receiver::Medium,
            Scattering::Lambert { n_shade, .. } => Receiver::Surface(*n_shade),
        }
    }

    /// A typical value of the scattering function per channel (channel mean), cosine
    /// excluded: what turns the light tree's `Φ cos / d²` into the scale of the other
    /// candidates' `E · f`. The phase function's mean over the sphere is `1 / 4π`; the
    /// Lambertian's is `albedo / π`. Zero only where nothing scatters.
    pub fn mean_value(&self) -> f64 {
        match self {
            Scattering::Phase(_) => UNIFORM_SPHERE_PDF,
            Scattering::Lambert { albedo, .. } => f64::from(albedo.element_sum()) * FRAC_1_PI / 3.0,
        }
    }

    /// Where shadow and continuation rays start: the point itself in a medium, just off
    /// the surface (on the side of `wi`) at a surface.
    pub fn origin(&self, p: DVec3, wi: DVec3) -> DVec3 {
        match self {
            Scattering::Phase(_) => p,
            Scattering::Lambert { n_geo, .. } => Surfaces::offset(p, *n_geo, wi),
        }
    }
}

/// What light sampling at a vertex leaves behind for MIS on the next hit.
#[derive(Clone, Copy, Debug, Default)]
pub struct LightSelection {
    /// Probability that the environment was the light chosen.
    pub env: f64,
    /// Probability that the emissive surfaces were the light chosen.
    pub area: f64,
    /// Sphere light `i` was chosen with probability `sphere · sphere_weight(i, from)`
    /// ([`sphere_weight`]): the vertex's scattering mean over the total weight.
    pub sphere: f64,
    /// The vertex (where the sphere lights' cones were seen from).
    pub from: DVec3,
    /// Probability that the emissive media were the light chosen (0 where the integrator
    /// does not sample them).
    pub volume: f64,
}

impl LightSelection {
    /// The probability with which light sampling at the previous vertex drew the direction
    /// that met sphere light `sphere` (0 when it could not).
    pub fn sphere_pdf(&self, scene: &Scene, sphere: usize) -> f64 {
        if !(self.sphere > 0.0) {
            return 0.0;
        }
        scene
            .sphere_lights
            .get(sphere)
            .map_or(0.0, |s| sphere_weight(s, self.from) * self.sphere * s.pdf(self.from))
    }
}

impl LightSelection {
    /// The directional part of the light sample's MIS weight along the phase/BSDF-sampled
    /// direction `wi` (solid-angle density `dir_pdf`) from the vertex these probabilities
    /// were drawn at: the power heuristic of the volume light's directional density there
    /// against `dir_pdf` (0 where the emissive media were not light-sampled). A point `y`
    /// along `wi` has light weight `w_L = this · taper(|y - from|²)`; emission delta tracking
    /// gathers there is weighted by `1 - w_L` ([`volume_contribution`] uses `w_L`).
    #[inline]
    pub fn volume_light_weight(&self, scene: &Scene, dir_pdf: f64, wi: DVec3) -> f64 {
        match &scene.volume_light {
            Some(light) if self.volume > 0.0 => power_heuristic(self.volume * light.directional_pdf(self.from, wi), dir_pdf),
            _ => 0.0,
        }
    }
}

/// A sphere light's selection weight at `p` before the scattering mean: its radiance's
/// channel sum times the solid angle it subtends (0 from inside).
#[inline]
pub fn sphere_weight(sphere: &SphereLight, p: DVec3) -> f64 {
    f64::from(sphere.radiance.element_sum()) * sphere.solid_angle(p)
}

/// Transmittance estimator along shadow rays (the integrators plug in ratio tracking or
/// marching); surfaces block before any medium work is done.
pub trait ShadowTransmittance {
    /// Transmittance along `ray` over `(0, t_max)`, media only, per channel (chromatic
    /// extinction; the same in every channel through grey media).
    fn media_transmittance(&self, scene: &Scene, ray: &Ray, t_max: f64, sampler: &mut Sampler, ctx: &mut super::ThreadContext<'_>) -> Vec3;

    /// Whether next-event estimation samples the emissive media ([`Scene::volume_light`]):
    /// only an integrator that MIS-weights the emission it gathers along sampled
    /// directions ([`LightSelection::volume_emission_weight`]) may say yes.
    fn samples_volume_emission(&self) -> bool {
        false
    }

    /// Surface (and sphere light) occlusion, then media transmittance.
    #[inline]
    fn shadow(&self, scene: &Scene, ray: &Ray, t_max: f64, sampler: &mut Sampler, ctx: &mut super::ThreadContext<'_>) -> Vec3 {
        self.shadow_except(scene, ray, t_max, usize::MAX, sampler, ctx)
    }

    /// [`Self::shadow`] toward sphere light `skip` (which does not block its own shadow ray).
    #[inline]
    fn shadow_except(
        &self,
        scene: &Scene,
        ray: &Ray,
        t_max: f64,
        skip: usize,
        sampler: &mut Sampler,
        ctx: &mut super::ThreadContext<'_>,
    ) -> Vec3 {
        if scene.occluded_except(ray.o, ray.d, t_max, skip) {
            return Vec3::ZERO;
        }
        self.media_transmittance(scene, ray, t_max, sampler, ctx)
    }
}

/// A light weighed one by one: (selection weight, incident light, scattering value, the
/// light's index in [`Scene::lights`]; `u32` keeps the tuple at its v1 size).
type Weighed = (f64, IncidentLight, Vec3, u32);

/// Next-event estimation at `p` for a path travelling along `d_in`: one light chosen with
/// probability proportional to an estimate of its unshadowed contribution (delta lights:
/// `E · f`; the sun with an angle: `E · f` at its centre, floored so that a sun straddling
/// the horizon keeps a chance; environment: its mean radiance; emissive surfaces: their
/// power over squared distance; sphere lights: radiance × subtended solid angle; with a
/// [`crate::light_tree::LightTree`], the point lights as one candidate weighed by the
/// tree's importance, then one of them by a walk down the tree, in O(log N)),
/// so every light that can contribute has a non-zero probability and the estimate is
/// unbiased. The environment, area and sphere lights are combined with BSDF/phase sampling
/// by the power heuristic. Returns the contribution (not yet multiplied by the throughput).
pub fn sample_light<T: ShadowTransmittance + ?Sized>(
    tracker: &T,
    scene: &Scene,
    p: DVec3,
    d_in: DVec3,
    scat: &Scattering<'_>,
    sampler: &mut Sampler,
    ctx: &mut super::ThreadContext<'_>,
) -> (Vec3, LightSelection) {
    // Every light weighed one by one that reaches `p` — all of them, or with a light tree
    // the lights not in it. No heap allocation up to 8.
    let tree = scene.light_tree.as_ref();
    let mut delta: SmallVec<[Weighed; 8]> = SmallVec::new();
    let mut total = 0.0;
    let mean_value = scat.mean_value();
    let mut weigh = |index: usize, light: &Light| {
        if let Some(inc) = light.incident(p) {
            let f = scat.eval(d_in, inc.wi).value;
            let mut w = f64::from((inc.irradiance * f).element_sum());
            if light.is_sampled() {
                // Part of the cone may contribute where its centre does not.
                w = w.max(1e-3 * f64::from(inc.irradiance.element_sum()) * mean_value);
            }
            total += w;
            // (Scenes hold far fewer than 2^32 lights: the scene builder's inputs are files.)
            delta.push((w, inc, f, index as u32));
        }
    };
    match tree {
        None => scene.lights.iter().enumerate().for_each(|(i, light)| weigh(i, light)),
        Some(tree) => tree
            .other_lights()
            .iter()
            .filter_map(|&i| scene.lights.get(i).map(|light| (i, light)))
            .for_each(|(i, light)| weigh(i, light)),
    }
    let n_delta = delta.len();
    // The tree's lights as one candidate (zero without a tree: `total` is then unchanged).
    let receiver = scat.receiver();
    let w_tree = tree.map_or(0.0, |tree| tree.importance(p, receiver) * mean_value);
    total += w_tree;
    let env = scene.environment_light();
    let w_env = env.map_or(0.0, |env| env.weight());
    total += w_env;
    let w_area = scene.surfaces.as_ref().map_or(0.0, |s| s.emitter_weight(p) * UNIFORM_SPHERE_PDF);
    total += w_area;
    // Sphere lights' weights, recomputed (identically) where needed: no buffer.
    let n_spheres = scene.sphere_lights.len();
    let w_sphere = |k: usize| scene.sphere_lights.get(k).map_or(0.0, |s| sphere_weight(s, p) * mean_value);
    for k in 0..n_spheres {
        total += w_sphere(k);
    }
    // The emissive media (last, so that scenes without them draw as before).
    let volume_light = scene.volume_light.as_ref().filter(|_| tracker.samples_volume_emission());
    let w_volume = volume_light.map_or(0.0, |v| v.weight(p) * UNIFORM_SPHERE_PDF);
    total += w_volume;
    if !(total > 0.0 && total.is_finite()) {
        return (Vec3::ZERO, LightSelection::default());
    }
    let sel = LightSelection {
        env: w_env / total,
        area: w_area / total,
        sphere: if n_spheres > 0 { mean_value / total } else { 0.0 },
        from: p,
        volume: w_volume / total,
    };
    // Candidate `i`: the light weighed one by one `i` below `n_delta`, then the light tree,
    // the environment, the area lights and the sphere lights.
    let weight = |i: usize| match i.checked_sub(n_delta) {
        None => delta.get(i).map_or(0.0, |d| d.0),
        Some(0) => w_tree,
        Some(1) => w_env,
        Some(2) => w_area,
        Some(k) if k - 3 < n_spheres => w_sphere(k - 3),
        Some(_) => w_volume,
    };
    let n_candidates = n_delta + 4 + n_spheres;
    let u = sampler.ld_1d(slot::LIGHT_CHOICE) * total;
    let mut acc = 0.0;
    let mut chosen = n_candidates;
    for i in 0..n_candidates {
        let w = weight(i);
        acc += w;
        if u < acc && w > 0.0 {
            chosen = i;
            break;
        }
    }
    if chosen == n_candidates {
        // Rounding left u beyond the last positive weight: take the last positive one.
        chosen = (0..n_candidates).rev().find(|&i| weight(i) > 0.0).unwrap_or(0);
    }
    let p_choice = weight(chosen) / total;
    let contribution = if chosen < n_delta {
        let Some(&(_, inc, f, index)) = delta.get(chosen) else {
            return (Vec3::ZERO, sel);
        };
        match scene.lights.get(index as usize).filter(|light| light.is_sampled()) {
            None => delta_contribution(tracker, scene, p, scat, inc, f, p_choice, sampler, ctx),
            Some(light) => {
                // A direction in the sun's cone, weighed by L / pdf.
                let (u1, u2) = sampler.ld_2d(slot::LIGHT_SAMPLE);
                let Some(inc) = light.sample_incident(p, u1, u2) else {
                    return (Vec3::ZERO, sel);
                };
                let f = scat.eval(d_in, inc.wi).value;
                delta_contribution(tracker, scene, p, scat, inc, f, p_choice, sampler, ctx)
            }
        }
    } else if chosen == n_delta {
        // One point light from the tree, with the probability of the walk that chose it.
        let Some(chosen) = tree.and_then(|tree| tree.sample(p, receiver, sampler.ld_1d(slot::LIGHT_EXTRA))) else {
            return (Vec3::ZERO, sel);
        };
        let Some(inc) = scene.lights.get(chosen.light).and_then(|light| light.incident(p)) else {
            return (Vec3::ZERO, sel);
        };
        let f = scat.eval(d_in, inc.wi).value;
        delta_contribution(tracker, scene, p, scat, inc, f, p_choice * chosen.probability, sampler, ctx)
    } else if chosen == n_delta + 1 {
        env_contribution(tracker, scene, p, d_in, scat, p_choice, sampler, ctx)
    } else if chosen == n_delta + 2 {
        area_contribution(tracker, scene, p, d_in, scat, p_choice, sampler, ctx)
    } else if chosen < n_delta + 3 + n_spheres {
        sphere_contribution(tracker, scene, chosen - n_delta - 3, p, d_in, scat, p_choice, sampler, ctx)
    } else {
        volume_contribution(tracker, scene, p, d_in, scat, p_choice, sampler, ctx)
    };
    (contribution, sel)
}

/// The contribution of delta light `inc` (scattering value `f`) chosen with probability
/// `p_choice`.
#[allow(clippy::too_many_arguments)]
fn delta_contribution<T: ShadowTransmittance + ?Sized>(
    tracker: &T,
    scene: &Scene,
    p: DVec3,
    scat: &Scattering<'_>,
    inc: IncidentLight,
    f: Vec3,
    p_choice: f64,
    sampler: &mut Sampler,
    ctx: &mut super::ThreadContext<'_>,
) -> Vec3 {
    if f == Vec3::ZERO {
        return Vec3::ZERO;
    }
    let o = scat.origin(p, inc.wi);
    let t_max = if inc.distance.is_finite() {
        (inc.distance - (o - p).length()).max(0.0)
    } else {
        f64::INFINITY
    };
    let tr = tracker.shadow(scene, &Ray { o, d: inc.wi }, t_max, sampler, ctx);
    inc.irradiance * f * (tr / p_choice as f32)
}

/// A light sample along `ray` (over `(0, t_max)`, sphere light `skip` not blocking it) of
/// radiance `le`, scattering `e` and light-sampling density `pdf_light` (selection
/// included): shadowed and MIS-weighted against the scattering's own sampling by the power
/// heuristic. What the environment, area and sphere lights share.
#[allow(clippy::too_many_arguments)]
fn mis_light_sample<T: ShadowTransmittance + ?Sized>(
    tracker: &T,
    scene: &Scene,
    ray: &Ray,
    t_max: f64,
    skip: usize,
    le: Vec3,
    e: ScatterEval,
    pdf_light: f64,
    sampler: &mut Sampler,
    ctx: &mut super::ThreadContext<'_>,
) -> Vec3 {
    let tr = tracker.shadow_except(scene, ray, t_max, skip, sampler, ctx);
    le * e.value * (tr * (power_heuristic(pdf_light, e.pdf) / pdf_light) as f32)
}

/// The environment's contribution (MIS-weighted), chosen with probability `p_choice`.
#[allow(clippy::too_many_arguments)]
fn env_contribution<T: ShadowTransmittance + ?Sized>(
    tracker: &T,
    scene: &Scene,
    p: DVec3,
    d_in: DVec3,
    scat: &Scattering<'_>,
    p_choice: f64,
    sampler: &mut Sampler,
    ctx: &mut super::ThreadContext<'_>,
) -> Vec3 {
    let Some(env) = scene.environment_light() else { return Vec3::ZERO };
    let (u1, u2) = sampler.ld_2d(slot::LIGHT_SAMPLE);
    let Some(s) = env.sample(u1, u2) else {
        return Vec3::ZERO;
    };
    let pdf_light = s.pdf * p_choice;
    let e = scat.eval(d_in, s.wi);
    if e.value == Vec3::ZERO {
        return Vec3::ZERO;
    }
    let ray = Ray {
        o: scat.origin(p, s.wi),
        d: s.wi,
    };
    mis_light_sample(
        tracker,
        scene,
        &ray,
        f64::INFINITY,
        usize::MAX,
        s.radiance,
        e,
        pdf_light,
        sampler,
        ctx,
    )
}

/// The emissive surfaces' contribution (MIS-weighted), chosen with probability `p_choice`.
#[allow(clippy::too_many_arguments)]
fn area_contribution<T: ShadowTransmittance + ?Sized>(
    tracker: &T,
    scene: &Scene,
    p: DVec3,
    d_in: DVec3,
    scat: &Scattering<'_>,
    p_choice: f64,
    sampler: &mut Sampler,
    ctx: &mut super::ThreadContext<'_>,
) -> Vec3 {
    let Some(surfaces) = &scene.surfaces else {
        return Vec3::ZERO;
    };
    let u0 = sampler.ld_1d(slot::LIGHT_EXTRA);
    let (u1, u2) = sampler.ld_2d(slot::LIGHT_SAMPLE);
    let Some(es) = surfaces.sample_emitter(p, u0, u1, u2) else {
        return Vec3::ZERO;
    };
    if es.le == Vec3::ZERO {
        return Vec3::ZERO;
    }
    let to = es.p - p;
    let dist2 = to.length_squared();
    if !(dist2 > 0.0) {
        return Vec3::ZERO;
    }
    let wi = to / dist2.sqrt();
    let cos_light = es.n.dot(-wi).abs();
    if !(cos_light > 0.0) {
        return Vec3::ZERO;
    }
    let e = scat.eval(d_in, wi);
    if e.value == Vec3::ZERO {
        return Vec3::ZERO;
    }
    let pdf_light = p_choice * es.pdf_area * dist2 / cos_light;
    let o = scat.origin(p, wi);
    let q = Surfaces::offset(es.p, es.n, o - es.p);
    let seg = q - o;
    let len = seg.length();
    mis_light_sample(
        tracker,
        scene,
        &Ray { o, d: seg / len },
        len,
        usize::MAX,
        es.le,
        e,
        pdf_light,
        sampler,
        ctx,
    )
}

/// Sphere light `index`'s contribution (MIS-weighted), chosen with probability `p_choice`:
/// a direction uniform in the cone it subtends.
#[allow(clippy::too_many_arguments)]
fn sphere_contribution<T: ShadowTransmittance + ?Sized>(
    tracker: &T,
    scene: &Scene,
    index: usize,
    p: DVec3,
    d_in: DVec3,
    scat: &Scattering<'_>,
    p_choice: f64,
    sampler: &mut Sampler,
    ctx: &mut super::ThreadContext<'_>,
) -> Vec3 {
    let Some(sphere) = scene.sphere_lights.get(index) else {
        return Vec3::ZERO;
    };
    let (u1, u2) = sampler.ld_2d(slot::LIGHT_SAMPLE);
    let Some(s) = sphere.sample(p, u1, u2) else {
        return Vec3::ZERO;
    };
    let e = scat.eval(d_in, s.wi);
    if e.value == Vec3::ZERO {
        return Vec3::ZERO;
    }
    let o = scat.origin(p, s.wi);
    let t_max = (s.distance - (o - p).length()).max(0.0);
    let ray = Ray { o, d: s.wi };
    mis_light_sample(
        tracker,
        scene,
        &ray,
        t_max,
        index,
        sphere.radiance,
        e,
        p_choice * s.pdf,
        sampler,
        ctx,
    )
}

/// The emissive media's contribution, chosen with probability `p_choice`: a point `y` by
/// power over the emissive cells ([`crate::volume_light`]), its emission over the volume
/// density converted to the vertex's measure (`|p - y|² / pdf`), shadowed by surfaces and
/// ratio-tracked transmittance, and MIS-weighted against delta tracking's gathering along
/// phase/BSDF-sampled directions ([`LightSelection::volume_light_weight`] times the
/// distance taper).
#[allow(clippy::too_many_arguments)]
fn volume_contribution<T: ShadowTransmittance + ?Sized>(
    tracker: &T,
    scene: &Scene,
    p: DVec3,
    d_in: DVec3,
    scat: &Scattering<'_>,
    p_choice: f64,
    sampler: &mut Sampler,
    ctx: &mut super::ThreadContext<'_>,
) -> Vec3 {
    let Some(light) = &scene.volume_light else { return Vec3::ZERO };
    ctx.stats.emission_nee_samples += 1;
    let u = [
        sampler.next_f64(),
        sampler.next_f64(),
        sampler.next_f64(),
        sampler.next_f64(),
        sampler.next_f64(),
    ];
    let Some(s) = light.sample(p, u) else { return Vec3::ZERO };
    let to = s.y - p;
    let dist2 = to.length_squared();
    if !(dist2 > 0.0) {
        return Vec3::ZERO;
    }
    let wi = to / dist2.sqrt();
    let e = scat.eval(d_in, wi);
    if e.value == Vec3::ZERO {
        return Vec3::ZERO;
    }
    let le = light.emission(&scene.media, &mut ctx.accessors, s.y);
    if le == Vec3::ZERO {
        return Vec3::ZERO;
    }
    let o = scat.origin(p, wi);
    let seg = s.y - o;
    let t_max = seg.length();
    if !(t_max > 0.0) {
        return Vec3::ZERO;
    }
    let tr = tracker.shadow(scene, &Ray { o, d: seg / t_max }, t_max, sampler, ctx);
    if tr == Vec3::ZERO {
        return Vec3::ZERO;
    }
    let w = power_heuristic(p_choice * light.directional_pdf(p, wi), e.pdf) * light.taper(dist2);
    // Per solid angle and metre along `wi`: `dV = t² dt dω`.
    let pdf = p_choice * s.pdf * dist2;
    le * e.value * (tr * (w / pdf) as f32)
}
