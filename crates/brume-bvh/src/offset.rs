//! Robust origins for rays leaving a surface.

use glam::DVec3;

/// Relative size of the offset: 2^-32 of the point's largest coordinate.
const OFFSET_RELATIVE: f64 = 1.0 / 4_294_967_296.0;

/// The offset never drops below 2^-32 m (0.23 nm), for points near the world origin on
/// triangles whose vertices are far from it.
const OFFSET_ABSOLUTE: f64 = 1.0 / 4_294_967_296.0;

/// The origin for a ray leaving the surface point `p` towards the side of
/// `geometric_normal` that `towards` (the new ray's direction) points to: `p` pushed off
/// the surface along `±n` by `2^-32 max(|p|_inf, 1 m)`.
///
/// The size follows from the error bounds of this crate's f64 tests (the approach of
/// Wächter & Binder, Ray Tracing Gems ch. 6, and pbrt-v4 §6.8.6, with f64 error terms):
///
/// * a hit point from [`crate::TriangleBvh::hit_point`] lies within a few f64 ulps
///   (~1e-16 relative) of the triangle's plane, and `o + t d` within ~1e-16 of
///   `|o| + |t d|`; the offset is ~1e6 times larger, so the new origin is on the requested
///   side unless the ray came from ~1e5 times farther away than `|p|`;
/// * the triangle test then rejects every hit not provably beyond `t_min` (pbrt-v4's
///   bound on the computed `t`), so from that side the surface itself is never found
///   again, whatever the angle, however large the triangle;
/// * the offset is small enough (0.23 nm at 1 m, 23 nm at 100 m) that a second surface in
///   contact is found unless it is closer than the offset: no leaks at contact.
///
/// A zero or non-finite normal returns `p` unchanged; `towards` perpendicular to the
/// normal offsets along `+n`.
pub fn offset_ray_origin(p: DVec3, geometric_normal: DVec3, towards: DVec3) -> DVec3 {
    let n = geometric_normal.normalize_or_zero();
    if n == DVec3::ZERO || !p.is_finite() {
        return p;
    }
    let magnitude = p.abs().max_element().max(1.0);
    let distance = OFFSET_RELATIVE.max(OFFSET_ABSOLUTE / magnitude) * magnitude;
    if n.dot(towards) < 0.0 { p - n * distance } else { p + n * distance }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moves_to_the_requested_side() {
        let p = DVec3::new(3.0, 0.0, -2.0);
        let up = offset_ray_origin(p, DVec3::new(0.0, 5.0, 0.0), DVec3::new(0.3, 1.0, 0.0));
        let down = offset_ray_origin(p, DVec3::new(0.0, 5.0, 0.0), DVec3::new(0.3, -1.0, 0.0));
        assert!(up.y > 0.0 && down.y < 0.0);
        assert_eq!((up.x, up.z), (3.0, -2.0));
        assert!(up.y < 1e-8);
        assert_eq!(offset_ray_origin(p, DVec3::ZERO, DVec3::Y), p);
    }
}
