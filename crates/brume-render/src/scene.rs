//! The render scene: everything the integrators read, already validated and loaded.

use glam::Vec3;

use crate::camera::Camera;
use crate::envmap::{EnvMap, Environment};
use crate::light_tree::{LIGHT_TREE_MIN_LIGHTS, LightTree};
use crate::lights::{Light, SphereLight};
use crate::medium::GridMedium;
use crate::surfaces::Surfaces;
use crate::volume_light::VolumeLight;

/// A scene ready to render. Built by `brume-scene`; the render crate does no I/O.
#[derive(Debug)]
pub struct Scene {
    /// The camera.
    pub camera: Camera,
    /// Delta lights.
    pub lights: Vec<Light>,
    /// Constant environment radiance, if any (ignored when there is an `environment_map`).
    pub environment: Option<Vec3>,
    /// An equirectangular environment map, importance-sampled; replaces `environment`.
    pub environment_map: Option<EnvMap>,
    /// Sphere lights: area lights that are also opaque, black-reflecting geometry.
    pub sphere_lights: Vec<SphereLight>,
    /// The participating media (their coefficients add where they overlap).
    pub media: Vec<GridMedium>,
    /// Triangle meshes; `None` when the scene has none (then no triangle work is done).
    pub surfaces: Option<Surfaces>,
    /// A BVH over the media's oriented bounds, for scenes with many volumes (with a few,
    /// testing each medium's box directly is faster).
    pub volume_bvh: Option<brume_bvh::VolumeBvh>,
    /// A light tree over the point lights, for scenes with many of them (from
    /// [`LIGHT_TREE_MIN_LIGHTS`] on); with fewer, next-event estimation weighs every light by
    /// its exact contribution. Must be rebuilt ([`Scene::build_light_tree`]) if `lights`
    /// changes.
    pub light_tree: Option<LightTree>,
    /// The emissive media as a light for next-event estimation (volpath), built by
    /// [`Scene::new`] when a medium emits; `None` turns emission sampling off (emission is
    /// then gathered by delta tracking only). Rebuild with [`Scene::build_volume_light`] if
    /// `media` changes.
    pub volume_light: Option<VolumeLight>,
    /// Motion blur (issue 14): the shutter camera samples draw their time from; `None`
    /// (the default) draws no time and advects nothing.
    pub motion: Option<MotionBlur>,
}

/// The shutter of a motion-blurred render, in seconds relative to the frame the files
/// hold (`open <= close`, not both zero).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionBlur {
    /// Shutter open, seconds.
    pub open: f64,
    /// Shutter close, seconds.
    pub close: f64,
}

impl MotionBlur {
    /// The time of a camera sample from a uniform `u` in [0, 1): uniform in the shutter.
    #[inline]
    pub fn time(&self, u: f64) -> f32 {
        (self.open + (self.close - self.open) * u) as f32
    }

    /// The largest |time| a sample may carry.
    pub fn max_abs_time(&self) -> f64 {
        self.open.abs().max(self.close.abs())
    }
}

/// From this many media on, [`Scene::new`] builds a volume BVH.
pub const VOLUME_BVH_MIN_MEDIA: usize = 8;

impl Scene {
    /// A scene; builds the volume BVH when there are many media.
    pub fn new(camera: Camera, lights: Vec<Light>, environment: Option<Vec3>, media: Vec<GridMedium>, surfaces: Option<Surfaces>) -> Self {
        let mut scene = Scene {
            camera,
            lights,
            environment,
            environment_map: None,
            sphere_lights: Vec::new(),
            media,
            surfaces,
            volume_bvh: None,
            light_tree: None,
            volume_light: None,
            motion: None,
        };
        if scene.media.len() >= VOLUME_BVH_MIN_MEDIA {
            scene.build_volume_bvh();
        }
        let points = scene.lights.iter().filter(|l| matches!(l, Light::Point { .. })).count();
        if points >= LIGHT_TREE_MIN_LIGHTS {
            scene.build_light_tree();
        }
        if scene.has_emission() {
            scene.build_volume_light();
        }
        scene
    }

    /// Builds (or rebuilds) the volume-emission light over the emitting media.
    pub fn build_volume_light(&mut self) {
        self.volume_light = VolumeLight::build(&self.media);
    }

    /// Builds (or rebuilds) the light tree over the point lights, whatever their number.
    pub fn build_light_tree(&mut self) {
        self.light_tree = LightTree::build(&self.lights);
    }

    /// Builds (or rebuilds) the BVH over the media's oriented bounds.
    pub fn build_volume_bvh(&mut self) {
        let boxes = self.media.iter().map(|m| m.oriented_box()).collect();
        self.volume_bvh = Some(brume_bvh::VolumeBvh::build(boxes));
    }

    /// Whether a surface or a sphere light blocks the segment from `o` along unit `d` over
    /// `(0, t_max)`.
    #[inline]
    pub fn occluded(&self, o: glam::DVec3, d: glam::DVec3, t_max: f64) -> bool {
        self.occluded_except(o, d, t_max, usize::MAX)
    }

    /// [`Self::occluded`], ignoring sphere light `skip` (the one a shadow ray aims at).
    #[inline]
    pub fn occluded_except(&self, o: glam::DVec3, d: glam::DVec3, t_max: f64, skip: usize) -> bool {
        self.sphere_lights
            .iter()
            .enumerate()
            .any(|(i, s)| i != skip && s.intersect(o, d, t_max).is_some())
            || self.surfaces.as_ref().is_some_and(|s| s.occluded(o, d, t_max))
    }

    /// What a ray meets first: the closest surface, unless a sphere light lies in front of
    /// it (then the surface is `None`), the sphere light `(t, index, from outside)`, and the
    /// parameter that bounds the medium walk (infinite when the ray meets nothing).
    #[inline(always)]
    pub fn closest_hit(&self, ray: &crate::Ray) -> (Option<crate::surfaces::SurfaceHit>, Option<(f64, usize, bool)>, f64) {
        let hit = self.surfaces.as_ref().and_then(|s| s.intersect(ray, f64::INFINITY));
        let t_surface = hit.map_or(f64::INFINITY, |h| h.t);
        match self.intersect_sphere_lights(ray.o, ray.d, t_surface) {
            Some(sphere) => (None, Some(sphere), sphere.0),
            None => (hit, None, t_surface),
        }
    }

    /// The closest sphere light the ray meets over `(0, t_max)`: `(t, index, from outside)`.
    #[inline]
    pub fn intersect_sphere_lights(&self, o: glam::DVec3, d: glam::DVec3, t_max: f64) -> Option<(f64, usize, bool)> {
        let mut best: Option<(f64, usize, bool)> = None;
        for (i, s) in self.sphere_lights.iter().enumerate() {
            let limit = best.map_or(t_max, |b| b.0);
            if let Some((t, outside)) = s.intersect(o, d, limit) {
                best = Some((t, i, outside));
            }
        }
        best
    }

    /// The environment: the map if there is one, else the constant radiance.
    #[inline]
    pub fn environment_light(&self) -> Option<Environment<'_>> {
        match &self.environment_map {
            Some(map) => Some(Environment::Map(map)),
            None => self.environment.map(Environment::Constant),
        }
    }

    /// Whether any medium has chromatic extinction (then the integrators take their
    /// spectral-MIS path, `crate::spectral`; grey scenes keep the scalar one).
    pub fn is_chromatic(&self) -> bool {
        self.media.iter().any(GridMedium::is_chromatic)
    }

    /// Whether any medium emits.
    pub fn has_emission(&self) -> bool {
        self.media.iter().any(GridMedium::emits)
    }
}
