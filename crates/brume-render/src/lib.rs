//! Brume's rendering core: camera, sampler, film, lights, media, phase functions and the
//! integrators.
//!
//! **Architecture invariant:** this crate does no I/O and cannot fail once a [`Scene`] is
//! built: bad input is rejected by `brume-scene` and `brume-vdb`. Every medium provides a
//! conservative majorant, so the unbiased estimators stay unbiased.
#![forbid(unsafe_code)]

pub mod accum;
pub mod adaptive;
pub mod aov;
pub mod camera;
pub mod envmap;
pub mod filter;
pub mod frame;
pub mod integrators;
pub mod light_tree;
pub mod lights;
pub mod majorant;
pub mod majorant_cache;
pub mod medium;
pub mod phase;
pub mod principled;
pub mod ray_media;
pub mod render;
pub mod sampler;
pub mod scene;
pub mod spectral;
pub mod stats;
pub mod sum_film;
pub mod surface;
pub mod surfaces;
pub mod tracking;
pub mod volume_light;

use glam::DVec3;

pub use camera::{Camera, CameraParams, Projection, ThinLens};
pub use envmap::{EnvMap, Environment};
pub use filter::{FilterKind, PixelFilter};
pub use integrators::{Integrator, PathSample, RayMarch, ThreadContext, VolPath};
pub use lights::{Light, SphereLight};
pub use majorant_cache::MajorantCache;
pub use medium::{Emission, GridMedium, MediumParams, PrincipledParams, Velocity};
pub use render::{RenderOutput, RenderSettings, render, render_until};
// Render controls (issue 15): AOVs, adaptive sampling, progressive output.
pub use adaptive::{Adaptive, SppMap};
pub use aov::{Aov, AovImage, AovSet};
pub use render::{Progressive, RenderControls, render_with};
pub use sampler::Sampler;
pub use scene::{MotionBlur, Scene};
pub use stats::RenderStats;
pub use volume_light::VolumeLight;

/// A world-space ray `o + t d`, `d` of unit length, in f64.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    /// Origin.
    pub o: DVec3,
    /// Unit direction.
    pub d: DVec3,
}
