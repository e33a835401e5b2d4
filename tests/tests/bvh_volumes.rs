//! brume-bvh volume intervals against a brute-force slab test over every box.

use brume_bvh::{OrientedBox, VolumeBvh};
use brume_tests::TestRng;
use glam::{DMat4, DQuat, DVec3};

/// The slab test written out independently: the ray in the box frame, then per-axis
/// entry/exit with explicit handling of parallel axes.
fn brute_force(boxes: &[OrientedBox], o: DVec3, d: DVec3, t_max: f64) -> Vec<(u32, f64, f64)> {
    let mut out = Vec::new();
    for (id, b) in boxes.iter().enumerate() {
        let lo_world = b.world_to_box * o.extend(1.0);
        let dir = b.world_to_box * d.extend(0.0);
        let (mut t0, mut t1) = (0.0f64, t_max);
        let mut inside = true;
        for axis in 0..3 {
            if dir[axis] == 0.0 {
                inside &= b.lo[axis] <= lo_world[axis] && lo_world[axis] <= b.hi[axis];
            } else {
                let a = (b.lo[axis] - lo_world[axis]) / dir[axis];
                let c = (b.hi[axis] - lo_world[axis]) / dir[axis];
                t0 = t0.max(a.min(c));
                t1 = t1.min(a.max(c));
            }
        }
        if inside && t0 < t1 && b.world_bounds().is_some() {
            out.push((id as u32, t0, t1));
        }
    }
    out.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    out
}

fn random_boxes(rng: &mut TestRng, count: usize, rotated: bool) -> Vec<OrientedBox> {
    (0..count)
        .map(|_| {
            let axis = rng.vector(1.0).normalize_or(DVec3::Y);
            let rotation = if rotated {
                DQuat::from_axis_angle(axis, rng.range(0.0, 6.3))
            } else {
                DQuat::IDENTITY
            };
            let voxel = DVec3::new(rng.range(0.005, 0.05), rng.range(0.005, 0.05), rng.range(0.005, 0.05));
            let index_to_world = DMat4::from_scale_rotation_translation(voxel, rotation, rng.vector(10.0));
            let lo = rng.vector(40.0).floor();
            let hi = lo + DVec3::new(rng.range(1.0, 120.0), rng.range(1.0, 120.0), rng.range(1.0, 120.0)).floor();
            OrientedBox {
                world_to_box: index_to_world.inverse(),
                lo,
                hi,
            }
        })
        .collect()
}

#[test]
fn intervals_equal_brute_force_for_rotated_boxes() {
    let mut rng = TestRng(42);
    let boxes = random_boxes(&mut rng, 300, true);
    let bvh = VolumeBvh::build(boxes.clone());
    assert_eq!(bvh.len(), 300);
    let mut out = Vec::new();
    let mut crossed = 0;
    for _ in 0..20_000 {
        let o = rng.vector(15.0);
        let d = rng.vector(1.0) * rng.range(0.1, 4.0);
        let t_max = if rng.uniform() < 0.5 { f64::INFINITY } else { rng.range(0.0, 20.0) };
        bvh.intervals(o, d, t_max, &mut out);
        assert_eq!(out, brute_force(&boxes, o, d, t_max), "o {o} d {d} t_max {t_max}");
        assert!(out.windows(2).all(|w| w[0].1 <= w[1].1));
        crossed += out.len();
    }
    assert!(crossed > 10_000, "only {crossed} intervals");
}

#[test]
fn zero_direction_components_and_aligned_boxes() {
    let mut rng = TestRng(9);
    let mut boxes = random_boxes(&mut rng, 200, false);
    // Boxes sharing faces: rays along those faces (zero components, origin on a plane).
    for i in 0..4 {
        boxes.push(OrientedBox {
            world_to_box: DMat4::IDENTITY,
            lo: DVec3::new(f64::from(i), 0.0, 0.0),
            hi: DVec3::new(f64::from(i) + 1.0, 1.0, 1.0),
        });
    }
    let bvh = VolumeBvh::build(boxes.clone());
    let mut out = Vec::new();
    for _ in 0..20_000 {
        let mut o = rng.vector(12.0);
        let mut d = DVec3::ZERO;
        let axis = (rng.uniform() * 3.0) as usize % 3;
        d[axis] = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
        if rng.uniform() < 0.3 {
            d[(axis + 1) % 3] = rng.range(-1.0, 1.0);
        }
        if rng.uniform() < 0.3 {
            // Snap the origin onto the shared-face planes.
            o[(axis + 1) % 3] = (o[(axis + 1) % 3] * 0.1).round().clamp(0.0, 1.0);
        }
        bvh.intervals(o, d, f64::INFINITY, &mut out);
        assert_eq!(out, brute_force(&boxes, o, d, f64::INFINITY), "o {o} d {d}");
    }
    // A ray along the row of face-sharing boxes gets four abutting intervals.
    bvh.intervals(DVec3::new(-1.0, 0.5, 0.5), DVec3::X, f64::INFINITY, &mut out);
    let row: Vec<_> = out.iter().filter(|(id, ..)| *id >= 200).copied().collect();
    assert_eq!(row, vec![(200, 1.0, 2.0), (201, 2.0, 3.0), (202, 3.0, 4.0), (203, 4.0, 5.0)]);
}
