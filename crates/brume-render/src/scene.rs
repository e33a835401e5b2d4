//! The render scene: everything the integrators read, already validated and loaded.

use glam::Vec3;

use crate::camera::Camera;
use crate::lights::Light;
use crate::medium::GridMedium;

/// A scene ready to render. Built by `brume-scene`; the render crate does no I/O.
#[derive(Debug)]
pub struct Scene {
    /// The camera.
    pub camera: Camera,
    /// Delta lights.
    pub lights: Vec<Light>,
    /// Constant environment radiance, if any.
    pub environment: Option<Vec3>,
    /// The participating media (their coefficients add where they overlap).
    pub media: Vec<GridMedium>,
}

impl Scene {
    /// Number of light-sampling choices for next-event estimation (delta lights + environment).
    pub fn light_choices(&self) -> usize {
        self.lights.len() + usize::from(self.environment.is_some())
    }

    /// Whether any medium emits.
    pub fn has_emission(&self) -> bool {
        self.media.iter().any(GridMedium::emits)
    }
}
