//! Orthonormal frames.

use glam::DVec3;

/// An orthonormal basis with `z` along a given unit vector.
#[derive(Clone, Copy, Debug)]
pub struct Frame {
    /// First tangent.
    pub x: DVec3,
    /// Second tangent.
    pub y: DVec3,
    /// The given direction.
    pub z: DVec3,
}

impl Frame {
    /// The frame of Duff et al. 2017 ("Building an orthonormal basis, revisited"), branchless.
    pub fn from_z(z: DVec3) -> Self {
        let sign = 1.0f64.copysign(z.z);
        let a = -1.0 / (sign + z.z);
        let b = z.x * z.y * a;
        let x = DVec3::new(1.0 + sign * z.x * z.x * a, sign * b, -sign * z.x);
        let y = DVec3::new(b, sign + z.y * z.y * a, -z.y);
        Frame { x, y, z }
    }

    /// Local coordinates to world.
    #[inline]
    pub fn to_world(&self, v: DVec3) -> DVec3 {
        self.x * v.x + self.y * v.y + self.z * v.z
    }
}
