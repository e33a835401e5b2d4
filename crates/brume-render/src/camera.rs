//! The pinhole camera of the scene format: vertical field of view, pixel (0, 0) top-left.

use glam::DVec3;

use crate::Ray;

/// A pinhole camera. World-space, in f64 so that cameras far from the origin stay precise.
#[derive(Clone, Debug)]
pub struct Camera {
    origin: DVec3,
    forward: DVec3,
    /// Right vector scaled by tan(fov_y / 2) * aspect.
    right: DVec3,
    /// Up vector scaled by tan(fov_y / 2).
    up: DVec3,
    width: u32,
    height: u32,
}

impl Camera {
    /// A camera at `position` looking at `look_at`. The scene crate has validated that the
    /// view direction is non-zero, `up` is not parallel to it, and `0 < fov_y < 180`.
    pub fn new(position: DVec3, look_at: DVec3, up: DVec3, fov_y_deg: f64, width: u32, height: u32) -> Self {
        let forward = (look_at - position).normalize();
        let right = forward.cross(up).normalize();
        let true_up = right.cross(forward);
        let tan_half = (fov_y_deg.to_radians() * 0.5).tan();
        let aspect = f64::from(width) / f64::from(height);
        Camera {
            origin: position,
            forward,
            right: right * (tan_half * aspect),
            up: true_up * tan_half,
            width,
            height,
        }
    }

    /// The camera position.
    pub fn origin(&self) -> DVec3 {
        self.origin
    }

    /// The ray through film position (`px + u`, `py + v`), with (u, v) in [0, 1)^2 inside
    /// pixel (`px`, `py`): a box filter of one pixel width.
    pub fn generate_ray(&self, px: u32, py: u32, u: f64, v: f64) -> Ray {
        let ndc_x = 2.0 * (f64::from(px) + u) / f64::from(self.width) - 1.0;
        let ndc_y = 1.0 - 2.0 * (f64::from(py) + v) / f64::from(self.height);
        let d = (self.forward + self.right * ndc_x + self.up * ndc_y).normalize();
        Ray { o: self.origin, d }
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
}
