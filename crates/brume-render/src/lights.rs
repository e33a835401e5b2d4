//! Lights: directional (the sun), point lights and the constant environment.

use std::f64::consts::PI;

use glam::{DVec3, Vec3};

/// A delta light.
#[derive(Clone, Debug)]
pub enum Light {
    /// Parallel light travelling along a direction, given as irradiance on a plane facing it.
    Directional {
        /// Unit vector from the scene toward the light (the negated travel direction).
        to_light: DVec3,
        /// W/m^2 per channel.
        irradiance: Vec3,
    },
    /// An isotropic point light.
    Point {
        /// Position.
        position: DVec3,
        /// W/sr per channel.
        intensity: Vec3,
    },
}

/// Incident light from a delta light at a point.
#[derive(Clone, Copy, Debug)]
pub struct IncidentLight {
    /// Unit direction from the point toward the light.
    pub wi: DVec3,
    /// Distance to the light (infinite for directional lights).
    pub distance: f64,
    /// Irradiance arriving at the point on a plane facing the light, before attenuation.
    pub irradiance: Vec3,
}

impl Light {
    /// A directional light from the scene format's travel direction (any length > 0).
    pub fn directional(direction: DVec3, irradiance: Vec3) -> Self {
        Light::Directional {
            to_light: -direction.normalize(),
            irradiance,
        }
    }

    /// The light arriving at `p`, or `None` when `p` is at the point light itself.
    pub fn incident(&self, p: DVec3) -> Option<IncidentLight> {
        match *self {
            Light::Directional { to_light, irradiance } => Some(IncidentLight {
                wi: to_light,
                distance: f64::INFINITY,
                irradiance,
            }),
            Light::Point { position, intensity } => {
                let v = position - p;
                let d2 = v.length_squared();
                if !(d2 > 0.0) {
                    return None;
                }
                let distance = d2.sqrt();
                Some(IncidentLight {
                    wi: v / distance,
                    distance,
                    irradiance: intensity * (1.0 / d2) as f32,
                })
            }
        }
    }
}

/// A uniformly distributed direction on the unit sphere.
#[inline]
pub fn uniform_sphere(u1: f64, u2: f64) -> DVec3 {
    let z = 1.0 - 2.0 * u1;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let phi = 2.0 * PI * u2;
    DVec3::new(r * phi.cos(), r * phi.sin(), z)
}

/// Density of [`uniform_sphere`].
pub const UNIFORM_SPHERE_PDF: f64 = 1.0 / (4.0 * PI);

/// The power heuristic (beta = 2) weight of a technique with density `a` against `b`.
#[inline]
pub fn power_heuristic(a: f64, b: f64) -> f64 {
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 > 0.0 { a2 / (a2 + b2) } else { 0.0 }
}
