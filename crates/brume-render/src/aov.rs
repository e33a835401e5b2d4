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
use crate::accum::{MAX_SAMPLE, Sum};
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

/// Running sums of one pixel's AOV samples, exact and order-independent like the beauty's
/// ([`crate::accum`]): any split of a pixel's samples (sample-range and region partials,
/// checkpoints) adds up to the same bits as one render.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AovAccum {
    depth: Sum,
    depth_count: u32,
    normal: [Sum; 3],
    albedo: [Sum; 3],
    transmittance: [Sum; 3],
    emission: [Sum; 3],
}

/// Whether every component is finite and representable by the exact sums.
fn summable(v: [f64; 3]) -> bool {
    v.iter().all(|c| c.is_finite() && c.abs() < f64::from(MAX_SAMPLE))
}

fn add3(sum: &mut [Sum; 3], v: [f64; 3]) {
    if summable(v) {
        for (s, c) in sum.iter_mut().zip(v) {
            s.add_f64(c);
        }
    }
}

impl AovAccum {
    /// Adds one sample (non-finite values, and values beyond [`MAX_SAMPLE`], are left out of
    /// their sum).
    pub fn add(&mut self, s: &AovSample) {
        if let Some(d) = s.depth.filter(|d| summable([*d; 3])) {
            self.depth.add_f64(d);
            self.depth_count = self.depth_count.wrapping_add(1);
        }
        add3(&mut self.normal, s.normal.to_array());
        add3(&mut self.albedo, s.albedo.as_dvec3().to_array());
        add3(&mut self.transmittance, s.transmittance.as_dvec3().to_array());
        add3(&mut self.emission, s.emission.as_dvec3().to_array());
    }

    /// Adds another pixel's sums (disjoint samples of the same pixel).
    pub fn merge(&mut self, other: &Self) {
        self.depth.merge(&other.depth);
        self.depth_count = self.depth_count.wrapping_add(other.depth_count);
        for (a, b) in [
            (&mut self.normal, &other.normal),
            (&mut self.albedo, &other.albedo),
            (&mut self.transmittance, &other.transmittance),
            (&mut self.emission, &other.emission),
        ] {
            for (x, y) in a.iter_mut().zip(b) {
                x.merge(y);
            }
        }
    }

    /// The values of `aov` over `n` samples (nothing for `variance`, which the film holds).
    pub fn finish(&self, aov: Aov, n: u32) -> [f32; 3] {
        let n = f64::from(n.max(1));
        let v = |x: &[Sum; 3]| x.map(|c| (c.to_f64() / n) as f32);
        match aov {
            Aov::Depth => {
                let z = if self.depth_count > 0 {
                    (self.depth.to_f64() / f64::from(self.depth_count)) as f32
                } else {
                    f32::INFINITY
                };
                [z, 0.0, 0.0]
            }
            Aov::Normal => v(&self.normal),
            Aov::Albedo => v(&self.albedo),
            Aov::Transmittance => v(&self.transmittance),
            Aov::Emission => v(&self.emission),
            Aov::Variance => [0.0; 3],
        }
    }

    /// 64-bit words [`AovAccum::push_words`] writes for the AOVs of `set`.
    pub fn word_count(set: AovSet) -> usize {
        set.iter()
            .map(|a| match a {
                Aov::Depth => 1 + Sum::WORDS,
                Aov::Variance => 0,
                _ => 3 * Sum::WORDS,
            })
            .sum()
    }

    /// Appends the sums of the AOVs of `set` (in the contract's order; `depth` as its count
    /// then its sum), each least significant word first (for partial files).
    pub fn push_words(&self, set: AovSet, out: &mut Vec<u64>) {
        for aov in set.iter() {
            let sums: &[Sum] = match aov {
                Aov::Depth => {
                    out.push(u64::from(self.depth_count));
                    std::slice::from_ref(&self.depth)
                }
                Aov::Normal => &self.normal,
                Aov::Albedo => &self.albedo,
                Aov::Transmittance => &self.transmittance,
                Aov::Emission => &self.emission,
                Aov::Variance => &[],
            };
            for s in sums {
                out.extend(s.words());
            }
        }
    }

    /// The sums [`AovAccum::push_words`] wrote for `set` (the others zero), or `None` when
    /// `words` is not [`AovAccum::word_count`] long or a depth count is not a `u32`.
    pub fn from_words(set: AovSet, words: &[u64]) -> Option<Self> {
        if words.len() != Self::word_count(set) {
            return None;
        }
        let mut acc = AovAccum::default();
        let mut rest = words;
        let take = |rest: &mut &[u64]| -> Option<Sum> {
            let (head, tail) = rest.split_first_chunk::<3>()?;
            *rest = tail;
            Some(Sum::from_words(*head))
        };
        for aov in set.iter() {
            let target = match aov {
                Aov::Depth => {
                    let (count, tail) = rest.split_first()?;
                    acc.depth_count = u32::try_from(*count).ok()?;
                    rest = tail;
                    acc.depth = take(&mut rest)?;
                    continue;
                }
                Aov::Normal => &mut acc.normal,
                Aov::Albedo => &mut acc.albedo,
                Aov::Transmittance => &mut acc.transmittance,
                Aov::Emission => &mut acc.emission,
                Aov::Variance => continue,
            };
            for s in target.iter_mut() {
                *s = take(&mut rest)?;
            }
        }
        Some(acc)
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
