//! The cameras of the scene format: perspective (vertical field of view, optionally a thin
//! lens) and orthographic, with an importance-sampled pixel filter. Pixel (0, 0) is the
//! top-left pixel.

use glam::DVec3;

use crate::Ray;
use crate::filter::PixelFilter;
use crate::sampler::{Sampler, slot};

/// How film positions map to rays.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Projection {
    /// A pinhole (or thin lens) with this vertical field of view in degrees, in (0, 180).
    Perspective {
        /// Vertical field of view, degrees.
        fov_y_deg: f64,
    },
    /// Parallel rays along the view direction from a film `height` metres tall.
    Orthographic {
        /// The film's height in metres, positive.
        height: f64,
    },
}

/// A thin lens (perspective cameras only), as pbrt's perspective camera and Mitsuba 3's
/// `thinlens`: the lens point is uniform on a disc perpendicular to the view axis; the ray
/// passes through the point of the focal plane (at `focus_distance` along the view axis)
/// that the pinhole ray through the same film position reaches.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ThinLens {
    /// Radius of the lens disc in metres, positive.
    pub aperture_radius: f64,
    /// Distance from the lens to the focal plane along the view axis, metres, positive.
    pub focus_distance: f64,
}

/// Everything that defines a camera, in world space.
#[derive(Clone, Debug)]
pub struct CameraParams {
    /// Eye (lens centre) position.
    pub position: DVec3,
    /// A point on the view axis.
    pub look_at: DVec3,
    /// Approximate up direction, not parallel to the view.
    pub up: DVec3,
    /// Perspective or orthographic.
    pub projection: Projection,
    /// A thin lens; `None` is a pinhole.
    pub lens: Option<ThinLens>,
    /// The pixel filter.
    pub filter: PixelFilter,
    /// Film width in pixels.
    pub width: u32,
    /// Film height in pixels.
    pub height: u32,
}

/// A camera. World-space, in f64 so that cameras far from the origin stay precise.
#[derive(Clone, Debug)]
pub struct Camera {
    origin: DVec3,
    forward: DVec3,
    /// Right vector scaled by tan(fov_y / 2) * aspect (perspective) or by half the film's
    /// width in metres (orthographic).
    right: DVec3,
    /// Up vector scaled by tan(fov_y / 2) (perspective) or by half the film's height in
    /// metres (orthographic).
    up: DVec3,
    orthographic: bool,
    lens: Option<Lens>,
    filter: PixelFilter,
    width: u32,
    height: u32,
}

/// A thin lens in world space.
#[derive(Clone, Copy, Debug)]
struct Lens {
    /// Unit right vector times the aperture radius.
    right: DVec3,
    /// Unit up vector times the aperture radius.
    up: DVec3,
    focus_distance: f64,
}

impl Camera {
    /// A pinhole camera with a box filter at `position` looking at `look_at` (the v1
    /// camera). The scene crate has validated that the view direction is non-zero, `up` is
    /// not parallel to it, and `0 < fov_y < 180`.
    pub fn new(position: DVec3, look_at: DVec3, up: DVec3, fov_y_deg: f64, width: u32, height: u32) -> Self {
        Self::from_params(&CameraParams {
            position,
            look_at,
            up,
            projection: Projection::Perspective { fov_y_deg },
            lens: None,
            filter: PixelFilter::BOX,
            width,
            height,
        })
    }

    /// A camera as `params` describe it (validated by the scene crate).
    pub fn from_params(params: &CameraParams) -> Self {
        let forward = (params.look_at - params.position).normalize();
        let right = forward.cross(params.up).normalize();
        let true_up = right.cross(forward);
        let aspect = f64::from(params.width) / f64::from(params.height);
        let (half_up, orthographic) = match params.projection {
            Projection::Perspective { fov_y_deg } => ((fov_y_deg.to_radians() * 0.5).tan(), false),
            Projection::Orthographic { height } => (0.5 * height, true),
        };
        let lens = params.lens.map(|lens| Lens {
            right: right * lens.aperture_radius,
            up: true_up * lens.aperture_radius,
            focus_distance: lens.focus_distance,
        });
        Camera {
            origin: params.position,
            forward,
            right: right * (half_up * aspect),
            up: true_up * half_up,
            orthographic,
            lens,
            filter: params.filter.clone(),
            width: params.width,
            height: params.height,
        }
    }

    /// The camera position (the lens centre).
    pub fn origin(&self) -> DVec3 {
        self.origin
    }

    /// The unit view direction.
    pub fn forward(&self) -> DVec3 {
        self.forward
    }

    /// The pixel filter.
    pub fn filter(&self) -> &PixelFilter {
        &self.filter
    }

    /// The camera ray of one sample of pixel (`px`, `py`): the film position from the
    /// filter (the film dimensions of `sampler`), then, with a thin lens, the lens point
    /// (the lens dimensions). With [`crate::sampler::SamplerKind::Independent`], a pinhole
    /// with the box filter draws exactly what v1 drew.
    #[inline]
    pub fn sample_ray(&self, px: u32, py: u32, sampler: &mut Sampler) -> Ray {
        sampler.start_vertex(0);
        let (u, v) = sampler.ld_2d(slot::CAMERA_FILM);
        let (fx, fy) = self.filter.film_position(px, py, u, v);
        if self.lens.is_some() {
            let lens = sampler.ld_2d(slot::CAMERA_LENS);
            self.ray_at(fx, fy, lens)
        } else {
            self.ray_at(fx, fy, (0.0, 0.0))
        }
    }

    /// The ray through film position (`px + u`, `py + v`), with (u, v) in [0, 1)^2 inside
    /// pixel (`px`, `py`), through the lens centre: a box filter of one pixel width.
    pub fn generate_ray(&self, px: u32, py: u32, u: f64, v: f64) -> Ray {
        self.ray_at(f64::from(px) + u, f64::from(py) + v, (0.0, 0.0))
    }

    /// The ray through film position (`fx`, `fy`) in pixels ((0, 0) the image's top-left
    /// corner; positions outside the image are fine) and, with a thin lens, the lens point
    /// drawn from the uniform pair `lens` (ignored by a pinhole).
    pub fn ray_at(&self, fx: f64, fy: f64, lens: (f64, f64)) -> Ray {
        let ndc_x = 2.0 * fx / f64::from(self.width) - 1.0;
        let ndc_y = 1.0 - 2.0 * fy / f64::from(self.height);
        if self.orthographic {
            return Ray {
                o: self.origin + self.right * ndc_x + self.up * ndc_y,
                d: self.forward,
            };
        }
        let pinhole = self.forward + self.right * ndc_x + self.up * ndc_y;
        match &self.lens {
            None => Ray {
                o: self.origin,
                d: pinhole.normalize(),
            },
            Some(l) => {
                // `pinhole` has a unit component along the view axis: the focal plane is
                // reached at parameter focus_distance.
                let focus = self.origin + pinhole * l.focus_distance;
                let r = lens.0.sqrt();
                let (s, c) = (2.0 * std::f64::consts::PI * lens.1).sin_cos();
                let o = self.origin + l.right * (r * c) + l.up * (r * s);
                Ray {
                    o,
                    d: (focus - o).normalize(),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_and_corners() {
        let cam = Camera::new(DVec3::new(0.0, 0.0, 5.0), DVec3::ZERO, DVec3::Y, 90.0, 200, 100);
        let centre = cam.generate_ray(100, 50, 0.0, 0.0);
        assert!((centre.d - DVec3::new(0.0, 0.0, -1.0)).length() < 1e-12);
        // Top-left corner: left (-x) and up (+y); tan(45°) = 1, aspect 2.
        let tl = cam.generate_ray(0, 0, 0.0, 0.0);
        let expect = DVec3::new(-2.0, 1.0, -1.0).normalize();
        assert!((tl.d - expect).length() < 1e-12);
    }

    fn params(projection: Projection, lens: Option<ThinLens>) -> CameraParams {
        CameraParams {
            position: DVec3::new(0.0, 0.0, 5.0),
            look_at: DVec3::ZERO,
            up: DVec3::Y,
            projection,
            lens,
            filter: PixelFilter::BOX,
            width: 200,
            height: 100,
        }
    }

    #[test]
    fn orthographic_rays_are_parallel_and_span_the_film() {
        let cam = Camera::from_params(&params(Projection::Orthographic { height: 2.0 }, None));
        let tl = cam.ray_at(0.0, 0.0, (0.0, 0.0));
        assert_eq!(tl.d, DVec3::new(0.0, 0.0, -1.0));
        // Height 2 m, aspect 2: the top-left corner is at (-2, 1).
        assert!((tl.o - DVec3::new(-2.0, 1.0, 5.0)).length() < 1e-12, "{}", tl.o);
        let br = cam.ray_at(200.0, 100.0, (0.0, 0.0));
        assert!((br.o - DVec3::new(2.0, -1.0, 5.0)).length() < 1e-12, "{}", br.o);
    }

    #[test]
    fn thin_lens_rays_meet_on_the_focal_plane() {
        let lens = ThinLens {
            aperture_radius: 0.3,
            focus_distance: 3.0,
        };
        let pinhole = Camera::from_params(&params(Projection::Perspective { fov_y_deg: 40.0 }, None));
        let cam = Camera::from_params(&params(Projection::Perspective { fov_y_deg: 40.0 }, Some(lens)));
        for (fx, fy) in [(100.0, 50.0), (13.5, 80.25), (199.0, 1.0)] {
            let p = pinhole.ray_at(fx, fy, (0.0, 0.0));
            // The pinhole ray reaches the plane z = 5 - 3 at this point.
            let target = p.o + p.d * (3.0 / -p.d.z);
            for lens_u in [(0.0, 0.0), (0.9, 0.1), (0.5, 0.7), (0.999, 0.5)] {
                let r = cam.ray_at(fx, fy, lens_u);
                assert!((r.o.z - 5.0).abs() < 1e-12 && (r.o - p.o).length() <= 0.3 + 1e-12);
                let hit = r.o + r.d * ((r.o.z - 2.0) / -r.d.z);
                assert!((hit - target).length() < 1e-12, "{hit} vs {target}");
            }
        }
    }
}
