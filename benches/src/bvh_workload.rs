//! The triangle workload of the BVH bench and of `bvh_throughput`: a ~1M-triangle
//! displaced sphere and fixed-seed incoherent rays (the same ones in both, and in the
//! Embree comparison, which reads them from `bvh_throughput --dump`).

use glam::{DVec3, Vec3};

/// A sphere of radius ~1 as a latitude-longitude grid of `n_lon` x `n_lat` quads (two
/// triangles each), radially displaced by a few octaves of sines (bumpy, not convex).
pub fn displaced_sphere(n_lon: usize, n_lat: usize) -> Vec<[Vec3; 3]> {
    let point = |i: usize, j: usize| {
        let phi = i as f32 / n_lon as f32 * std::f32::consts::TAU;
        let theta = j as f32 / n_lat as f32 * std::f32::consts::PI;
        let dir = Vec3::new(theta.sin() * phi.cos(), theta.cos(), theta.sin() * phi.sin());
        let bump = 0.08 * (7.0 * phi).sin() * (5.0 * theta).sin()
            + 0.03 * (31.0 * phi + 3.0 * theta).sin()
            + 0.01 * (97.0 * theta).sin() * (53.0 * phi).cos();
        dir * (1.0 + bump)
    };
    let mut triangles = Vec::with_capacity(2 * n_lon * n_lat);
    for j in 0..n_lat {
        for i in 0..n_lon {
            let (a, b) = (point(i, j), point(i + 1, j));
            let (c, d) = (point(i + 1, j + 1), point(i, j + 1));
            triangles.push([a, b, c]);
            triangles.push([a, c, d]);
        }
    }
    triangles
}

/// Fixed-seed incoherent rays: origins in the cube [-2, 2]^3, directions uniform.
/// Occlusion rays are segments between two such points (`t_max` = 1).
pub fn random_rays(n: usize) -> (Vec<(DVec3, DVec3)>, Vec<(DVec3, DVec3)>) {
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut unit = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut point = || DVec3::new(unit(), unit(), unit()) * 4.0 - 2.0;
    let mut closest = Vec::with_capacity(n);
    let mut shadow = Vec::with_capacity(n);
    for _ in 0..n {
        let (o, target) = (point(), point());
        closest.push((o, (target - o).normalize_or(DVec3::Y)));
        shadow.push((o, target - o));
    }
    (closest, shadow)
}
