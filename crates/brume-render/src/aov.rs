//! Arbitrary output variables (`film.aovs`): per-sample first-hit quantities of the camera
//! ray and their per-pixel sums. No I/O: the EXR layers are written by the caller.
//!
//! **Invariant:** the AOVs draw from their own random stream (`aov_sampler`: the camera
//! sample's stream under a derived seed), after the beauty sample; the beauty image is
//! therefore bit-identical with and without AOVs, and nothing here runs when no AOV is asked
//! for. The estimators are independent of the integrator:
//! - the camera ray's closest surface (or sphere light) bounds the walk, as in `volpath`;
//! - `depth` and `albedo`: the first real collision by delta tracking (chromatic media: with
//!   the channel mean of the extinction), else the surface; `depth` averages over the samples
//!   that have one, `albedo` over all samples (0 where nothing was met);
//! - `normal`: the shading normal of the closest surface (0 where none), averaged;
//! - `transmittance`: residual ratio tracking to the surface or to infinity, per channel:
//!   unbiased, with a value in [0, 1]; exact only across majorant cells whose minorant is the
//!   density (a cell holding a medium's face has minorant 0, and there the estimate is close
//!   to delta tracking's binary one);
//! - `emission`: volume emission along the camera ray, `∫ T(t) Le(t) dt`, by ratio tracking
//!   with collision estimates `T · Le / σ_maj`, plus `T ·` the radiance of an emissive surface
//!   or sphere light the ray ends on (the environment is not emission).

use std::ops::ControlFlow;

use glam::{DVec3, Vec3};

use crate::Ray;
use crate::integrators::ThreadContext;
use crate::integrators::volpath::transmittance_rgb;
use crate::ray_media::RayMedia;
use crate::sampler::{Sampler, mix64};
use crate::scene::Scene;
use crate::tracking::sample_t_maj;

/// One of the AOVs of `film.aovs`, in the contract's order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Aov {
    /// `depth.Z`.
    Depth,
    /// `normal.X/Y/Z`.
    Normal,
    /// `albedo.R/G/B`.
    Albedo,
    /// `transmittance.R/G/B`.
    Transmittance,
    /// `emission.R/G/B`.
    Emission,
    /// `variance.R/G/B` (the film's variance of the mean; no per-sample work).
    Variance,
}

impl Aov {
    /// Every AOV, in the contract's order.
    pub const ALL: [Aov; 6] = [
        Aov::Depth,
        Aov::Normal,
        Aov::Albedo,
        Aov::Transmittance,
        Aov::Emission,
        Aov::Variance,
    ];

    /// The name in `film.aovs`.
    pub fn name(self) -> &'static str {
        match self {
            Aov::Depth => "depth",
            Aov::Normal => "normal",
            Aov::Albedo => "albedo",
            Aov::Transmittance => "transmittance",
            Aov::Emission => "emission",
            Aov::Variance => "variance",
        }
    }

    /// The AOV named `name` in `film.aovs`.
    pub fn from_name(name: &str) -> Option<Aov> {
        Aov::ALL.into_iter().find(|a| a.name() == name)
    }

    /// The EXR channel names of its layer.
    pub fn channels(self) -> &'static [&'static str] {
        match self {
            Aov::Depth => &["depth.Z"],
            Aov::Normal => &["normal.X", "normal.Y", "normal.Z"],
            Aov::Albedo => &["albedo.R", "albedo.G", "albedo.B"],
            Aov::Transmittance => &["transmittance.R", "transmittance.G", "transmittance.B"],
            Aov::Emission => &["emission.R", "emission.G", "emission.B"],
            Aov::Variance => &["variance.R", "variance.G", "variance.B"],
        }
    }

    fn bit(self) -> u8 {
        1 << (self as u8)
    }
}

/// A set of AOVs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AovSet(u8);

impl AovSet {
    /// No AOV.
    pub const NONE: AovSet = AovSet(0);

    /// The set of `aovs`.
    pub fn of(aovs: &[Aov]) -> Self {
        AovSet(aovs.iter().fold(0, |bits, a| bits | a.bit()))
    }

    /// Whether `aov` is in the set.
    pub fn contains(self, aov: Aov) -> bool {
        self.0 & aov.bit() != 0
    }

    /// Adds `aov`.
    pub fn insert(&mut self, aov: Aov) {
        self.0 |= aov.bit();
    }

    /// The members, in the contract's order.
    pub fn iter(self) -> impl Iterator<Item = Aov> {
        Aov::ALL.into_iter().filter(move |a| self.contains(*a))
    }

    /// Whether any member needs per-sample work (every one but `variance`).
    pub fn needs_samples(self) -> bool {
        self.iter().any(|a| a != Aov::Variance)
    }
}

/// One camera sample's AOV values.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AovSample {
    /// Distance along the camera ray to the first surface or real collision, if any.
    pub depth: Option<f64>,
    /// Shading normal of the closest surface (0 where none).
    pub normal: DVec3,
    /// Base colour of the first surface, or albedo of the first real collision.
    pub albedo: Vec3,
    /// Transmittance to the closest surface or to infinity.
    pub transmittance: Vec3,
    /// Emission seen along the camera ray through the media.
    pub emission: Vec3,
}

/// A salt for the AOV streams' seed.
const AOV_STREAM: u64 = 0xa0f5_7e1d_c0de_0015;

/// The random stream of the AOVs of sample `sample` of pixel `pixel`: independent of the
/// beauty sample's.
pub fn aov_sampler(seed: u64, pixel: u64, sample: u64) -> Sampler {
    Sampler::new(mix64(seed ^ AOV_STREAM), pixel, sample)
}

/// The AOV values of one camera ray. Counters in `ctx.stats` are left as they were.
pub fn first_hit(scene: &Scene, ray: &Ray, sampler: &mut Sampler, ctx: &mut ThreadContext<'_>) -> AovSample {
    let stats = ctx.stats;
    let (hit, sphere_hit, t_surface) = scene.closest_hit(ray);
    let transmittance = transmittance_rgb(scene, ray, t_surface, sampler, ctx);
    let mut out = AovSample {
        transmittance,
        ..AovSample::default()
    };
    // One walk: delta tracking for the first real collision, ratio tracking (no roulette)
    // for the emission, to the end of the media.
    let media = RayMedia::new(scene, ray, t_surface);
    if !media.is_empty() {
        let emits = scene.has_emission();
        let acc = &mut ctx.accessors;
        let mut collision: Option<f64> = None;
        let mut tr = Vec3::ONE;
        let mut emission = Vec3::ZERO;
        sample_t_maj(media.segments(scene), sampler, |t, seg, smp| {
            let (sigma_t, le) = if emits {
                media.coefficients_rgb(scene, acc, t)
            } else {
                (media.sigma_t_rgb(scene, acc, t), Vec3::ZERO)
            };
            let maj = seg.sigma_maj as f32;
            emission += tr * le / maj;
            let u = smp.next_f64() * seg.sigma_maj;
            if collision.is_none() && u < f64::from(sigma_t.element_sum() / 3.0) {
                collision = Some(t);
                if !emits {
                    return ControlFlow::Break(());
                }
            }
            tr *= (Vec3::ONE - sigma_t / maj).max(Vec3::ZERO);
            if emits && tr == Vec3::ZERO && collision.is_some() {
                return ControlFlow::Break(());
            }
            ControlFlow::Continue(())
        });
        out.emission = emission;
        if let Some(t) = collision {
            let sigma_t = media.sigma_t_rgb(scene, acc, t);
            out.depth = Some(t);
            out.albedo = media.scatter_rgb(scene, acc, t, sigma_t).albedo;
        }
    }
    if let (Some(h), Some(surfaces)) = (hit, &scene.surfaces) {
        out.normal = h.n_shade;
        if out.depth.is_none() {
            out.depth = Some(h.t);
            out.albedo = surfaces.material(&h).albedo(h.uv);
        }
        out.emission += transmittance * surfaces.emitted(&h, -ray.d);
    } else if let Some((t, index, outside)) = sphere_hit {
        if out.depth.is_none() {
            out.depth = Some(t);
        }
        if let (true, Some(sphere)) = (outside, scene.sphere_lights.get(index)) {
            out.emission += transmittance * sphere.radiance;
        }
    }
    ctx.stats = stats;
    out
}

/// Running sums of one pixel's AOV samples.
#[derive(Clone, Copy, Debug, Default)]
pub struct AovAccum {
    depth: f64,
    depth_count: u32,
    normal: DVec3,
    albedo: DVec3,
    transmittance: DVec3,
    emission: DVec3,
}

impl AovAccum {
    /// Adds one sample (non-finite values are left out of their sum).
    pub fn add(&mut self, s: &AovSample) {
        if let Some(d) = s.depth.filter(|d| d.is_finite()) {
            self.depth += d;
            self.depth_count += 1;
        }
        let finite = |v: DVec3| if v.is_finite() { v } else { DVec3::ZERO };
        self.normal += finite(s.normal);
        self.albedo += finite(s.albedo.as_dvec3());
        self.transmittance += finite(s.transmittance.as_dvec3());
        self.emission += finite(s.emission.as_dvec3());
    }

    /// The values of `aov` over `n` samples (nothing for `variance`, which the film holds).
    pub fn finish(&self, aov: Aov, n: u32) -> [f32; 3] {
        let n = f64::from(n.max(1));
        let v = |x: DVec3| (x / n).as_vec3().to_array();
        match aov {
            Aov::Depth => {
                let z = if self.depth_count > 0 {
                    (self.depth / f64::from(self.depth_count)) as f32
                } else {
                    f32::INFINITY
                };
                [z, 0.0, 0.0]
            }
            Aov::Normal => v(self.normal),
            Aov::Albedo => v(self.albedo),
            Aov::Transmittance => v(self.transmittance),
            Aov::Emission => v(self.emission),
            Aov::Variance => [0.0; 3],
        }
    }
}

/// The AOV layers of an image: one plane per channel, row-major.
#[derive(Clone, Debug, Default)]
pub struct AovImage {
    /// (channel name, values), in the contract's order.
    pub channels: Vec<(&'static str, Vec<f32>)>,
}

impl AovImage {
    /// Empty planes of `n` pixels for the per-sample AOVs of `set` (not `variance`).
    pub fn new(set: AovSet, n: usize) -> Self {
        let channels = set
            .iter()
            .filter(|a| *a != Aov::Variance)
            .flat_map(|a| a.channels().iter().map(|c| (*c, vec![0.0f32; n])))
            .collect();
        AovImage { channels }
    }

    /// Writes pixel `i` from its sums over `n` samples.
    pub fn put(&mut self, set: AovSet, i: usize, acc: &AovAccum, n: u32) {
        let mut k = 0;
        for aov in set.iter().filter(|a| *a != Aov::Variance) {
            let v = acc.finish(aov, n);
            for c in 0..aov.channels().len() {
                if let Some(px) = self.channels.get_mut(k).and_then(|(_, plane)| plane.get_mut(i)) {
                    *px = v[c];
                }
                k += 1;
            }
        }
    }

    /// The plane of channel `name`.
    pub fn channel(&self, name: &str) -> Option<&[f32]> {
        self.channels.iter().find(|(n, _)| *n == name).map(|(_, p)| p.as_slice())
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        self.channels.iter().map(|(_, p)| p.capacity() * 4).sum()
    }
}
