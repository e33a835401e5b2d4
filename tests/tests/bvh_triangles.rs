//! brume-bvh triangle queries: closest hit against brute force and an independent
//! reference test, watertightness on closed meshes, occlusion, and robust ray offsets.

use brume_bvh::{Hit, TriangleBvh, offset_ray_origin};
use glam::{DVec3, Vec3};
use std::collections::HashMap;

use brume_tests::TestRng;

/// Möller–Trumbore in f64 (an independent reference, fine away from edges).
fn reference_hit(triangle: &[Vec3; 3], o: DVec3, d: DVec3) -> Option<(f64, f64, f64)> {
    let [a, b, c] = triangle.map(Vec3::as_dvec3);
    let (e1, e2) = (b - a, c - a);
    let pvec = d.cross(e2);
    let det = e1.dot(pvec);
    if det.abs() < 1e-300 {
        return None;
    }
    let tvec = o - a;
    let u = tvec.dot(pvec) / det;
    let qvec = tvec.cross(e1);
    let v = d.dot(qvec) / det;
    let t = e2.dot(qvec) / det;
    (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 0.0).then_some((t, u, v))
}

fn random_triangles(rng: &mut TestRng, count: usize) -> Vec<[Vec3; 3]> {
    (0..count)
        .map(|_| {
            let centre = rng.point_in_ball(5.0);
            let size = rng.range(0.05, 1.5);
            let mut vertex = || (centre + rng.unit_vector() * size).as_vec3();
            [vertex(), vertex(), vertex()]
        })
        .collect()
}

#[test]
fn closest_hit_equals_brute_force_and_reference() {
    let mut rng = TestRng(1);
    let triangles = random_triangles(&mut rng, 3000);
    let bvh = TriangleBvh::build(triangles.clone());
    assert_eq!(bvh.len(), 3000);
    let (mut hits, mut checked_against_reference) = (0, 0);
    for ray in 0..30_000 {
        let o = rng.point_in_ball(9.0);
        let d = rng.unit_vector() * rng.range(0.2, 3.0);
        let t_max = if ray % 3 == 0 { rng.range(0.5, 5.0) } else { f64::INFINITY };
        let hit = bvh.intersect(o, d, 0.0, t_max);
        assert_eq!(hit, bvh.intersect_brute_force(o, d, 0.0, t_max), "ray {ray}: o {o} d {d}");
        assert_eq!(hit.is_some(), bvh.occluded(o, d, 0.0, t_max), "ray {ray}: occluded disagrees");
        // The independent reference: closest t within 1e-9 relative (edges excluded).
        let mut reference: Option<(f64, usize)> = None;
        for (id, triangle) in triangles.iter().enumerate() {
            if let Some((t, u, v)) = reference_hit(triangle, o, d) {
                let margin = u.min(v).min(1.0 - u - v);
                if t < t_max && reference.is_none_or(|(best, _)| t < best) && margin > 1e-7 {
                    reference = Some((t, id));
                }
            }
        }
        if let (Some((t_ref, id_ref)), Some(hit)) = (reference, hit) {
            if hit.prim as usize == id_ref {
                assert!((hit.t - t_ref).abs() <= 1e-9 * t_ref.max(1.0), "ray {ray}: t {} vs {t_ref}", hit.t);
                checked_against_reference += 1;
            } else {
                // Another triangle is closer, legitimately (or the reference skipped it as near an edge).
                assert!(
                    hit.t <= t_ref * (1.0 + 1e-9),
                    "ray {ray}: bvh {} farther than reference {t_ref}",
                    hit.t
                );
            }
        } else if let Some((t_ref, _)) = reference {
            panic!("ray {ray}: bvh missed a reference hit at t = {t_ref}");
        }
        hits += usize::from(hit.is_some());
    }
    assert!(
        hits > 5000 && checked_against_reference > 5000,
        "{hits} hits, {checked_against_reference} checked"
    );
}

/// An icosphere of unit radius subdivided `levels` times, vertices shared by index.
fn icosphere(levels: u32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let t = (1.0 + 5.0f32.sqrt()) / 2.0;
    let mut vertices: Vec<Vec3> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|&v| Vec3::from(v).normalize())
    .collect();
    let mut faces: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut midpoints: HashMap<(u32, u32), u32> = HashMap::new();
        let mut midpoint = |a: u32, b: u32, vertices: &mut Vec<Vec3>| {
            *midpoints.entry((a.min(b), a.max(b))).or_insert_with(|| {
                vertices.push(((vertices[a as usize] + vertices[b as usize]) * 0.5).normalize());
                vertices.len() as u32 - 1
            })
        };
        let mut next = Vec::with_capacity(faces.len() * 4);
        for [a, b, c] in faces {
            let ab = midpoint(a, b, &mut vertices);
            let bc = midpoint(b, c, &mut vertices);
            let ca = midpoint(c, a, &mut vertices);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        faces = next;
    }
    (vertices, faces)
}

/// A cube [-1, 1]^3, each face an `n` x `n` grid of quads split into two triangles: every
/// edge axis-aligned or diagonal, the hardest case for the f32 node boxes.
fn grid_cube(n: u32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let mut index: HashMap<[i64; 3], u32> = HashMap::new();
    let mut vertices = Vec::new();
    let mut faces = Vec::new();
    let mut vertex = |p: [i64; 3], vertices: &mut Vec<Vec3>| {
        *index.entry(p).or_insert_with(|| {
            vertices.push(Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32) * (2.0 / n as f32) - Vec3::ONE);
            vertices.len() as u32 - 1
        })
    };
    let n = i64::from(n);
    for axis in 0..3 {
        for side in [0, n] {
            for i in 0..n {
                for j in 0..n {
                    let corner = |di: i64, dj: i64| {
                        let mut p = [0i64; 3];
                        p[axis] = side;
                        p[(axis + 1) % 3] = i + di;
                        p[(axis + 2) % 3] = j + dj;
                        p
                    };
                    let q = [corner(0, 0), corner(1, 0), corner(1, 1), corner(0, 1)].map(|p| vertex(p, &mut vertices));
                    // Alternate the diagonal so both orientations occur.
                    if (i + j) % 2 == 0 {
                        faces.extend([[q[0], q[1], q[2]], [q[0], q[2], q[3]]]);
                    } else {
                        faces.extend([[q[0], q[1], q[3]], [q[1], q[2], q[3]]]);
                    }
                }
            }
        }
    }
    (vertices, faces)
}

fn triangles_of(vertices: &[Vec3], faces: &[[u32; 3]], offset: Vec3, scale: f32) -> Vec<[Vec3; 3]> {
    faces.iter().map(|f| f.map(|i| vertices[i as usize] * scale + offset)).collect()
}

/// Counts rays from `origins` that find no triangle; every ray must hit a closed mesh.
fn count_holes(bvh: &TriangleBvh, rays: impl Iterator<Item = (DVec3, DVec3)>) -> (usize, usize, Vec<(DVec3, DVec3)>) {
    let (mut count, mut holes, mut examples) = (0, 0, Vec::new());
    for (o, d) in rays {
        count += 1;
        if bvh.intersect(o, d, 0.0, f64::INFINITY).is_none() || !bvh.occluded(o, d, 0.0, f64::INFINITY) {
            holes += 1;
            if examples.len() < 5 {
                examples.push((o, d));
            }
        }
    }
    (count, holes, examples)
}

#[test]
fn closed_meshes_have_no_holes() {
    let mut rng = TestRng(7);
    let (sphere_vertices, sphere_faces) = icosphere(5);
    let (cube_vertices, cube_faces) = grid_cube(48);
    // Near the origin, and far from it (where f32 vertices are coarse).
    for (name, vertices, faces, offset, scale) in [
        ("icosphere", &sphere_vertices, &sphere_faces, Vec3::ZERO, 1.0f32),
        (
            "icosphere far",
            &sphere_vertices,
            &sphere_faces,
            Vec3::new(1000.0, -3000.0, 500.0),
            2.5,
        ),
        ("grid cube", &cube_vertices, &cube_faces, Vec3::ZERO, 1.0),
        ("grid cube far", &cube_vertices, &cube_faces, Vec3::new(-700.0, 250.0, 4000.0), 3.0),
    ] {
        let bvh = TriangleBvh::build(triangles_of(vertices, faces, offset, scale));
        let centre = offset.as_dvec3();
        let radius = f64::from(scale) * 0.55;
        // 100k random rays per mesh in the default tier, 600k in the slow one
        // (`BRUME_SLOW_TESTS=1`); the aimed rays below are the targeted part either way.
        let n_random = if std::env::var_os("BRUME_SLOW_TESTS").is_some_and(|v| v != "0") {
            600_000
        } else {
            100_000
        };
        let random = (0..n_random).map(|_| (centre + rng.point_in_ball(radius), rng.unit_vector()));
        let (count, holes, examples) = count_holes(&bvh, random);
        assert_eq!(holes, 0, "{name}: {holes} of {count} random rays escaped, e.g. {examples:?}");
        // Rays aimed exactly at every vertex and edge midpoint, from the centre and from
        // random inside points; axis-aligned rays through the grid's lines.
        let mut aimed = Vec::new();
        for face in faces.iter() {
            for k in 0..3 {
                let a = (vertices[face[k] as usize] * scale + offset).as_dvec3();
                let b = (vertices[face[(k + 1) % 3] as usize] * scale + offset).as_dvec3();
                let from = centre + rng.point_in_ball(radius);
                aimed.push((centre, a - centre));
                aimed.push((from, a - from));
                aimed.push((from, (a + b) * 0.5 - from));
            }
        }
        let (count, holes, examples) = count_holes(&bvh, aimed.into_iter());
        assert_eq!(holes, 0, "{name}: {holes} of {count} vertex/edge rays escaped, e.g. {examples:?}");
        let mut axis_aligned = Vec::new();
        for i in 0..=200 {
            for j in 0..=20 {
                let (u, v) = (f64::from(i) / 100.0 - 1.0, f64::from(j) / 10.0 - 1.0);
                for axis in 0..3 {
                    for sign in [-1.0, 1.0] {
                        let mut o = DVec3::ZERO;
                        o[(axis + 1) % 3] = u * 0.5 * f64::from(scale);
                        o[(axis + 2) % 3] = v * 0.5 * f64::from(scale);
                        let mut d = DVec3::ZERO;
                        d[axis] = sign;
                        axis_aligned.push((centre + o, d));
                    }
                }
            }
        }
        let (count, holes, examples) = count_holes(&bvh, axis_aligned.into_iter());
        assert_eq!(holes, 0, "{name}: {holes} of {count} axis-aligned rays escaped, e.g. {examples:?}");
    }
}

#[test]
fn occluded_agrees_with_intersect() {
    let mut rng = TestRng(3);
    let bvh = TriangleBvh::build(random_triangles(&mut rng, 2000));
    for _ in 0..50_000 {
        let o = rng.point_in_ball(8.0);
        let d = rng.unit_vector();
        let t_min = if rng.uniform() < 0.3 { rng.range(0.0, 2.0) } else { 0.0 };
        let t_max = rng.range(t_min, 12.0);
        let hit = bvh.intersect(o, d, t_min, t_max);
        assert_eq!(hit.is_some(), bvh.occluded(o, d, t_min, t_max), "o {o} d {d} [{t_min}, {t_max}]");
        if let Some(Hit { t, .. }) = hit {
            assert!(t > t_min && t < t_max);
        }
    }
}

/// Occlusion stops at its first hit. Until then it traverses exactly as the closest-hit
/// query does (same node ray, same order), so it never visits more nodes; on a ray
/// through a stack of 400 quads it finds one hit, where a traversal that only left the
/// leaf loop on a hit (the bug) found one per crossed triangle.
#[test]
fn occlusion_stops_at_the_first_hit() {
    let layers = 400;
    let mut triangles = Vec::new();
    for k in 0..layers {
        let z = k as f32 * 0.01;
        let (a, b, c, d) = (
            Vec3::new(-1.0, -1.0, z),
            Vec3::new(1.0, -1.0, z),
            Vec3::new(1.0, 1.0, z),
            Vec3::new(-1.0, 1.0, z),
        );
        triangles.extend([[a, b, c], [a, c, d]]);
    }
    let bvh = TriangleBvh::build(triangles);
    let mut rng = TestRng(17);
    for _ in 0..200 {
        let o = DVec3::new(rng.range(-0.5, 0.5), rng.range(-0.5, 0.5), -1.0);
        let d = DVec3::new(rng.range(-0.05, 0.05), rng.range(-0.05, 0.05), 1.0);
        let (blocked, occlusion) = bvh.occluded_with_stats(o, d, 0.0, 10.0);
        assert!(blocked);
        assert_eq!(occlusion.hits, 1, "o {o} d {d}: {occlusion:?}");
        // The ray crosses every layer (each once, in one of its two triangles).
        let crossed = (0..2 * layers as u32)
            .filter(|&prim| reference_hit(&bvh.triangle(prim).expect("kept"), o, d).is_some_and(|(t, _, _)| t < 10.0))
            .count();
        assert!(crossed >= layers, "{crossed} crossed");
        let (hit, closest) = bvh.intersect_with_stats(o, d, 0.0, 10.0);
        assert_eq!(hit, bvh.intersect_brute_force(o, d, 0.0, 10.0));
        assert!(
            occlusion.nodes <= closest.nodes && occlusion.triangles <= closest.triangles,
            "{occlusion:?} vs {closest:?}"
        );
    }
    // Random soup: same answer as closest hit; one hit when blocked. Both traverse nearest
    // entry first, and until its first hit closest hit prunes nothing, so occlusion's work
    // is a prefix of closest hit's: never more on a blocked ray, the same on a miss.
    let bvh = TriangleBvh::build(random_triangles(&mut rng, 3000));
    let mut blocked_rays = 0;
    for _ in 0..20_000 {
        let o = rng.point_in_ball(8.0);
        let d = rng.unit_vector();
        let t_max = rng.range(0.0, 16.0);
        let (hit, closest) = bvh.intersect_with_stats(o, d, 0.0, t_max);
        let (blocked, occlusion) = bvh.occluded_with_stats(o, d, 0.0, t_max);
        assert_eq!(hit.is_some(), blocked, "o {o} d {d} t_max {t_max}");
        if blocked {
            assert_eq!(occlusion.hits, 1, "o {o} d {d}: {occlusion:?}");
            assert!(
                occlusion.nodes <= closest.nodes && occlusion.triangles <= closest.triangles,
                "o {o} d {d}: {occlusion:?} vs {closest:?}"
            );
            blocked_rays += 1;
        } else {
            assert_eq!(occlusion, closest, "a miss crosses the same nodes");
        }
    }
    assert!(blocked_rays > 1000, "{blocked_rays} blocked");
}

#[test]
fn zero_direction_components() {
    // A floor quad split along x = 0 and z = 0 into four pairs: rays straight down through
    // the shared lines and the shared centre vertex must hit.
    let mut triangles = Vec::new();
    for (x0, z0) in [(-2.0f32, -2.0f32), (0.0, -2.0), (-2.0, 0.0), (0.0, 0.0)] {
        let (a, b) = (Vec3::new(x0, 0.0, z0), Vec3::new(x0 + 2.0, 0.0, z0));
        let (c, d) = (Vec3::new(x0 + 2.0, 0.0, z0 + 2.0), Vec3::new(x0, 0.0, z0 + 2.0));
        triangles.extend([[a, b, c], [a, c, d]]);
    }
    let bvh = TriangleBvh::build(triangles);
    for x in [-2.0, -1.0, -1e-12, -0.0, 0.0, 1e-12, 0.5, 1.0, 2.0] {
        for z in [-2.0, -1e-9, 0.0, 1e-9, 1.25, 2.0] {
            for (o, d) in [
                (DVec3::new(x, 1.0, z), DVec3::NEG_Y),
                (DVec3::new(x, -1.0, z), DVec3::new(-0.0, 3.0, 0.0)),
            ] {
                let hit = bvh.intersect(o, d, 0.0, f64::INFINITY);
                let hit = hit.unwrap_or_else(|| panic!("missed at x {x} z {z} d {d}"));
                assert!((hit.t * d.length() - 1.0).abs() < 1e-12);
                assert!(bvh.occluded(o, d, 0.0, 10.0));
            }
        }
    }
    // In the plane of the floor: no hit (parallel), and no NaN trouble.
    assert!(bvh.intersect(DVec3::new(-3.0, 0.0, 0.5), DVec3::X, 0.0, 10.0).is_none());
    assert!(bvh.intersect(DVec3::new(-3.0, 1e-3, 0.5), DVec3::X, 0.0, 10.0).is_none());
}

/// Rays leaving a surface through `offset_ray_origin` never find the surface again,
/// and find a second surface lying `gap` away, for gaps down to ~10 x the offset.
#[test]
fn offset_origins_neither_self_intersect_nor_leak() {
    let mut rng = TestRng(11);
    for (centre, half_size) in [
        (DVec3::ZERO, 1.0),
        (DVec3::new(0.0, 0.0, 0.0), 2000.0),
        (DVec3::new(300.0, 40.0, -250.0), 5.0),
    ] {
        // Surface A: a large two-triangle square at y = c.y. Surface B: the same square
        // tilted by a random tiny angle, lying `gap` above A over the test region.
        for gap_relative in [1e-6, 1e-8] {
            // Relative to the largest coordinate of the test region (the offset is 2^-32 of it).
            let magnitude = (centre.abs().max_element() + half_size).max(1.0);
            let gap = gap_relative * magnitude;
            let corners = |y: f64| {
                [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                    .map(|(x, z)| (centre + DVec3::new(x * half_size, y, z * half_size)).as_vec3())
            };
            let a = corners(0.0);
            let b = corners(gap);
            let b_y = f64::from(b[0].y) - f64::from(a[0].y);
            if b_y <= 0.0 {
                continue; // The gap is below f32 resolution here.
            }
            let bvh = TriangleBvh::build(vec![[a[0], a[1], a[2]], [a[0], a[2], a[3]], [b[0], b[2], b[1]], [b[0], b[3], b[2]]]);
            let normal = DVec3::Y;
            for _ in 0..20_000 {
                // A point on A (from a hit, as the integrator gets it), leaving upwards.
                let target = centre + DVec3::new(rng.range(-0.9, 0.9) * half_size, 0.0, rng.range(-0.9, 0.9) * half_size);
                let camera = target + rng.unit_vector().abs().with_y(-1.0) * rng.range(0.1, 10.0) * half_size;
                let Some(first) = bvh.intersect(camera, target - camera, 0.0, f64::INFINITY) else {
                    continue;
                };
                let p = bvh.hit_point(&first).expect("hit point");
                let on_a = first.prim < 2;
                let mut d = rng.unit_vector();
                let leaving_up = on_a;
                if (d.y > 0.0) != leaving_up {
                    d.y = -d.y;
                }
                let origin = offset_ray_origin(p, normal, d);
                let next = bvh.intersect(origin, d, 0.0, f64::INFINITY);
                // Where the ray meets the other plane; inside the square it must hit there.
                let other = p + d * (b_y / d.y.abs());
                let inside = ((other - centre).abs().with_y(0.0)).max_element() < 0.99 * half_size;
                if let Some(next) = next {
                    assert_ne!(next.prim < 2, on_a, "self-intersection from {p} d {d}: {next:?}");
                } else {
                    assert!(!inside, "leak: from {} {p} d {d}, gap {gap}", if on_a { "A" } else { "B" });
                }
                // Leaving A downwards (or B upwards) escapes: the surface must not be re-hit.
                let mut away = d;
                away.y = -away.y;
                let origin = offset_ray_origin(p, normal, away);
                if let Some(hit) = bvh.intersect(origin, away, 0.0, f64::INFINITY) {
                    panic!("leaving {} away from the other surface hit {hit:?}", if on_a { "A" } else { "B" });
                }
            }
        }
    }
}

#[test]
fn offset_origins_on_a_curved_mesh() {
    // Random points on an icosphere, rays to either side: outward rays escape, inward rays
    // hit the far side (never their own triangle at t ~ 0).
    let mut rng = TestRng(5);
    let (vertices, faces) = icosphere(4);
    for (offset, scale) in [(Vec3::ZERO, 1.0f32), (Vec3::new(500.0, 20.0, -80.0), 10.0)] {
        let bvh = TriangleBvh::build(triangles_of(&vertices, &faces, offset, scale));
        let centre = offset.as_dvec3();
        for _ in 0..40_000 {
            let from = centre + rng.unit_vector() * 3.0 * f64::from(scale);
            let hit = bvh.intersect(from, centre + rng.point_in_ball(0.5 * f64::from(scale)) - from, 0.0, f64::INFINITY);
            let hit = hit.expect("camera ray hits the sphere");
            let p = bvh.hit_point(&hit).expect("point");
            let [a, b, c] = bvh.triangle(hit.prim).expect("triangle").map(Vec3::as_dvec3);
            let n = (b - a).cross(c - a);
            let outward = if n.dot(p - centre) > 0.0 { n } else { -n };
            let mut d = rng.unit_vector();
            if d.dot(outward) > 0.0 {
                d = -d;
            }
            let inside = bvh.intersect(offset_ray_origin(p, n, d), d, 0.0, f64::INFINITY);
            let inside = inside.expect("an inward ray hits the sphere again");
            assert!(inside.prim != hit.prim || inside.t > 1e-3, "self-hit {inside:?}");
            let out = bvh.intersect(offset_ray_origin(p, n, -d), -d, 0.0, f64::INFINITY);
            assert!(
                out.is_none() || out.is_some_and(|h| h.prim != hit.prim && h.t > 1e-6),
                "outward ray hit {out:?}"
            );
        }
    }
}
