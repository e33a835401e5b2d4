//! Integrators: one per file. Each turns a camera ray into a radiance estimate and does
//! no I/O; all randomness comes from the [`Sampler`](crate::Sampler) it is handed.

pub mod raymarch;
pub mod scattering;
pub mod volpath;

use glam::Vec3;

use crate::Ray;
use crate::ray_media::MediaAccessors;
use crate::sampler::Sampler;
use crate::scene::Scene;
use crate::stats::RenderStats;

pub use raymarch::RayMarch;
pub use volpath::VolPath;

/// One camera sample's estimate.
#[derive(Clone, Copy, Debug, Default)]
pub struct PathSample {
    /// Radiance along the camera ray.
    pub radiance: Vec3,
    /// Estimate of 1 - transmittance of the camera ray (0 where it escapes unobstructed).
    pub alpha: f32,
}

/// Per-thread mutable state handed to integrators.
pub struct ThreadContext<'s> {
    /// Cached density accessors.
    pub accessors: MediaAccessors<'s>,
    /// Counters.
    pub stats: RenderStats,
}

impl<'s> ThreadContext<'s> {
    /// Fresh state for rendering `scene`.
    pub fn new(scene: &'s Scene) -> Self {
        ThreadContext {
            accessors: MediaAccessors::new(scene),
            stats: RenderStats::default(),
        }
    }
}

/// A light-transport estimator.
pub trait Integrator: Sync {
    /// Estimates the radiance arriving at the camera along `ray`.
    fn radiance(&self, scene: &Scene, ray: Ray, sampler: &mut Sampler, ctx: &mut ThreadContext<'_>) -> PathSample;
}
