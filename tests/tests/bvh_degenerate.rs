//! brume-bvh on degenerate input (issue 18, item 6): coincident, zero-area (equal or
//! collinear vertices), near-collinear and nested triangles, alone and mixed with a normal
//! mesh. The build's work is bounded by counters (clustering passes, cost evaluations,
//! depth), never by wall time, and every answer is checked against brute force.

use brume_bvh::{BuildStats, TriangleBvh};
use brume_tests::TestRng;
use glam::{DVec3, Vec3};

/// The builder's search radius (6) and progress fraction (1/8), as documented in
/// brume-bvh's `build` module: each pass removes at least `count / 8` clusters, so over all
/// passes there are at most `8 n` cluster visits of at most 6 pair costs each (each pair
/// computed once, plus a few at the edges of the search's chunks: a factor 2 of margin),
/// and at most `log(n) / log(8/7)` passes (plus one for rounding).
fn assert_n_log_n(stats: &BuildStats, what: &str) {
    let n = stats.primitives as f64;
    let max_passes = (n.ln() / (8.0f64 / 7.0).ln()).ceil() as u32 + 1;
    let max_evaluations = 2 * 6 * 8 * stats.primitives as u64;
    assert!(stats.passes <= max_passes, "{what}: {stats:?}, more than {max_passes} passes");
    assert!(
        stats.cost_evaluations <= max_evaluations,
        "{what}: {stats:?}, more than {max_evaluations} evaluations"
    );
    assert!(stats.binary_depth <= stats.passes, "{what}: {stats:?}");
    // obvhs's CWBVH traversal stack holds 32 entries: a deeper tree would drop nodes.
    assert!(stats.wide_depth <= 31, "{what}: {stats:?}");
}

const TRIANGLE: [Vec3; 3] = [Vec3::new(-1.0, -1.0, 0.0), Vec3::new(1.0, -1.0, 0.0), Vec3::new(0.0, 1.0, 0.0)];

#[test]
fn coincident_triangles_build_in_n_log_n_and_hit_the_lowest_id() {
    let n = 100_000;
    let bvh = TriangleBvh::build(vec![TRIANGLE; n]);
    let stats = bvh.build_stats();
    assert_eq!((bvh.len(), bvh.hittable_len(), stats.primitives), (n, n, n));
    assert_n_log_n(&stats, "100k coincident");
    // The old builder merged one pair per pass here: ~n passes.
    assert!(stats.passes < 40, "{stats:?}");
    // A ray through the stack: every copy is hit at t = 2; the lowest id wins.
    let (o, d) = (DVec3::new(0.1, 0.2, 2.0), DVec3::NEG_Z);
    let hit = bvh.intersect(o, d, 0.0, f64::INFINITY).expect("hit");
    assert_eq!((hit.t, hit.prim), (2.0, 0));
    assert_eq!(Some(hit), bvh.intersect_brute_force(o, d, 0.0, f64::INFINITY));
    assert!(bvh.occluded(o, d, 0.0, 3.0));
    assert!(!bvh.occluded(o, d, 0.0, 1.5));
    // Grazing the stack's edge and missing it.
    assert!(bvh.intersect(DVec3::new(1.5, 0.0, 2.0), d, 0.0, f64::INFINITY).is_none());
}

#[test]
fn zero_area_triangles_are_left_out_exactly() {
    // Three equal vertices, or three collinear ones: the watertight test's edge functions
    // sum to det = 0 for every ray (exactly so when two vertices coincide: the edge
    // functions of the other two edges are exact negatives), so no ray ever hits them and
    // leaving them out changes no answer.
    let mut triangles = vec![[Vec3::splat(0.25); 3]; 50_000];
    triangles.extend(std::iter::repeat_n(
        [Vec3::ZERO, Vec3::new(0.5, 0.5, 0.0), Vec3::new(1.0, 1.0, 0.0)],
        50_000,
    ));
    triangles.push(TRIANGLE);
    let bvh = TriangleBvh::build(triangles);
    assert_eq!((bvh.len(), bvh.hittable_len()), (100_001, 1));
    let hit = bvh.intersect(DVec3::new(0.25, 0.25, 1.0), DVec3::NEG_Z, 0.0, 9.0).expect("hit");
    assert_eq!((hit.t, hit.prim), (1.0, 100_000));
}

#[test]
fn coincident_slivers_and_nested_triangles_build_in_n_log_n() {
    // Near-collinear (non-zero area in f64, so kept) and all coincident.
    let sliver = [Vec3::ZERO, Vec3::new(1.0, 1.0, 1.0), Vec3::new(2.0, 2.0, 2.000_001)];
    let bvh = TriangleBvh::build(vec![sliver; 100_000]);
    assert_eq!(bvh.hittable_len(), 100_000);
    assert_n_log_n(&bvh.build_stats(), "100k slivers");

    // A fan of nested similar triangles sharing a corner, each 1.0001 times the previous:
    // every box contains the previous ones, so the cheapest partner of each cluster is
    // always a smaller one and plain PLOC merges one pair per pass.
    let nested: Vec<[Vec3; 3]> = (0..100_000)
        .map(|i| {
            let s = 1.0001f32.powi(i);
            [Vec3::ZERO, Vec3::new(s, 0.0, 0.0), Vec3::new(0.0, s, 0.0)]
        })
        .collect();
    let bvh = TriangleBvh::build(nested);
    let stats = bvh.build_stats();
    assert_n_log_n(&stats, "100k nested");
    // Rays through the fan cross every larger triangle's box (all coplanar, so all at the
    // same t: the lowest id wins): each costs O(n), inherently.
    let mut rng = TestRng(18);
    for _ in 0..40 {
        let o = DVec3::new(rng.range(0.0, 3e4), rng.range(0.0, 3e4), rng.range(-5.0, 5.0));
        let d = DVec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), -o.z.signum());
        assert_eq!(
            bvh.intersect(o, d, 0.0, f64::INFINITY),
            bvh.intersect_brute_force(o, d, 0.0, f64::INFINITY),
            "{o} {d}"
        );
    }
}

/// A closed-ish bumpy grid mesh of `2 side²` triangles over [0, side]² in x-z.
fn mesh(side: usize) -> Vec<[Vec3; 3]> {
    let mut triangles = Vec::new();
    let p = |i: usize, j: usize| Vec3::new(i as f32, ((i * 7 + j * 13) % 5) as f32 * 0.1, j as f32);
    for j in 0..side {
        for i in 0..side {
            triangles.push([p(i, j), p(i + 1, j), p(i + 1, j + 1)]);
            triangles.push([p(i, j), p(i + 1, j + 1), p(i, j + 1)]);
        }
    }
    triangles
}

#[test]
fn a_mesh_mixed_with_a_degenerate_cloud_answers_as_before() {
    let alone = mesh(60);
    let m = alone.len() as u32;
    let mut mixed = alone.clone();
    // A zero-area cloud all over the mesh (never hittable), then a coincident stack of
    // 30k hittable triangles standing up through it.
    let mut rng = TestRng(7);
    for _ in 0..30_000 {
        let p = Vec3::new(rng.range(0.0, 60.0) as f32, 0.2, rng.range(0.0, 60.0) as f32);
        mixed.push(if rng.below(2) == 0 {
            [p; 3]
        } else {
            [p, p + Vec3::X, p + 2.0 * Vec3::X]
        });
    }
    let stack = [Vec3::new(30.0, -1.0, 30.0), Vec3::new(31.0, -1.0, 30.0), Vec3::new(30.5, 2.0, 30.0)];
    mixed.extend(std::iter::repeat_n(stack, 30_000));
    let bvh_alone = TriangleBvh::build(alone);
    let bvh = TriangleBvh::build(mixed);
    assert_eq!(bvh.hittable_len(), m as usize + 30_000);
    assert_n_log_n(&bvh.build_stats(), "mesh + cloud + stack");
    let (mut through_stack, mut on_mesh) = (0, 0);
    for ray in 0..2500 {
        let o = DVec3::new(rng.range(-5.0, 65.0), rng.range(0.5, 8.0), rng.range(-5.0, 65.0));
        // One ray in ten aimed at the stack.
        let d = if ray % 10 == 0 {
            DVec3::new(rng.range(30.2, 30.8), rng.range(-0.5, 1.0), 30.0) - o
        } else {
            rng.unit_vector()
        };
        let hit = bvh.intersect(o, d, 0.0, f64::INFINITY);
        let expected = bvh_alone.intersect(o, d, 0.0, f64::INFINITY);
        match hit {
            Some(h) if h.prim >= m => {
                // The stack: its lowest id, and in front of whatever the mesh would give.
                through_stack += 1;
                assert_eq!(h.prim, m + 30_000, "ray {ray}");
                assert!(expected.is_none_or(|e| h.t <= e.t), "ray {ray}");
                assert_eq!(hit, bvh.intersect_brute_force(o, d, 0.0, f64::INFINITY), "ray {ray}");
            }
            _ => {
                on_mesh += usize::from(hit.is_some());
                assert_eq!(hit, expected, "ray {ray}: o {o} d {d}");
            }
        }
        assert_eq!(hit.is_some(), bvh.occluded(o, d, 0.0, f64::INFINITY), "ray {ray}");
    }
    assert!(through_stack > 0 && on_mesh > 600, "{through_stack} {on_mesh}");
}
