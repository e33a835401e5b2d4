//! Empty index space and the ends of the `i32` range: a small ball plus isolated voxels at
//! ±2^30 or at x = -2^31 and 2^31 - 8 costs what the ball alone costs (majorant memory,
//! segments walked, lookups) and renders the ball's image. Inputs are generated here
//! (`brume_tests::vdb_write`); the test build checks integer overflow.

use brume_render::RenderOutput;
use brume_tests::stats::z_test;
use brume_tests::vdb_write::{VdbSpec, ball_voxels, write_vdb};
use brume_tests::{build_toml, render_built, scratch_dir};
use brume_vdb::{IVec3, VdbFile, Vec3};

const MAX: i32 = i32::MAX;
const MIN: i32 = i32::MIN;

/// The ball (radius 12 voxels of 1/16 m at the origin) plus `extra` voxels of value 1.
fn ball_file(name: &str, extra: &[[i32; 3]]) -> String {
    let mut voxels = ball_voxels([0, 0, 0], 12, 1.0);
    voxels.extend(extra.iter().map(|&c| (c, 1.0f32)));
    let path = scratch_dir("index_range").join(format!("{name}.vdb"));
    write_vdb(
        &path,
        &VdbSpec {
            voxels,
            voxel_size: 1.0 / 16.0,
            ..VdbSpec::default()
        },
    );
    path.display().to_string()
}

fn render(name: &str, file: &str) -> (RenderOutput, usize) {
    let text = format!(
        "[film]\nwidth = 16\nheight = 12\nspp = 16\nseed = 3\n[camera]\nposition = [0.3, 0.4, 3.0]\nlook_at = [0.0, 0.0, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 40.0\n\
         [integrator]\nkind = \"volpath\"\nmax_depth = 16\n[environment]\nradiance = [0.2, 0.3, 0.5]\n\
         [[lights]]\nkind = \"directional\"\ndirection = [-0.4, -1.0, -0.3]\nirradiance = [3.0, 2.9, 2.7]\n\
         [[volumes]]\nfile = \"{file}\"\ndensity_scale = 20.0\nalbedo = [0.8, 0.8, 0.8]\n"
    );
    let built = build_toml(name, &text);
    let memory = built.scene.media[0].majorant().memory_bytes();
    (render_built(&built, None), memory)
}

/// The render equals the ball's (per-pixel z-test at family-wise 1% on both renders'
/// variances, mean within 2%) at about the ball's cost.
fn check_like_ball(name: &str, extra: &[[i32; 3]]) {
    let (ball, ball_memory) = render("ball", &ball_file("ball", &[]));
    let (out, memory) = render(name, &ball_file(name, extra));
    let flat = |o: &RenderOutput| -> (Vec<f64>, Vec<f64>) {
        let a = o.rgba.iter().flat_map(|p| [p[0], p[1], p[2]]).map(f64::from).collect();
        let v = o.variance.iter().flat_map(|p| *p).map(f64::from).collect();
        (a, v)
    };
    let ((a, va), (b, vb)) = (flat(&out), flat(&ball));
    let z = z_test(&a, &va, &b, &vb, 0.01, 1e-5);
    let ratio = a.iter().sum::<f64>() / b.iter().sum::<f64>();
    let (s, t) = (out.stats, ball.stats);
    eprintln!("{name}: majorant {memory} B (ball {ball_memory} B), {s:?}\n ball: {t:?}\n mean ratio {ratio:.4}, {z:?}");
    assert!(z.pass(), "{name}: the image is not the ball's: {z:?}");
    assert!((ratio - 1.0).abs() < 0.02, "{name}: mean ratio {ratio}");
    assert!(
        s.real_collisions as f64 > 0.9 * t.real_collisions as f64,
        "{name}: {s:?} vs ball {t:?}"
    );
    // Cost: bounded majorant memory, and the work per sample of the ball's order.
    assert!(memory <= 16 << 20, "{name}: majorant grid of {memory} bytes");
    let lookups = |s: &brume_render::RenderStats| (s.delta_lookups() + s.shadow_collisions) as f64;
    assert!(
        lookups(&s) < 2.5 * lookups(&t),
        "{name}: {} lookups vs the ball's {}",
        lookups(&s),
        lookups(&t)
    );
    assert!(
        (s.majorant_segments as f64) < 3.0 * t.majorant_segments as f64 + 400.0 * s.camera_samples as f64,
        "{name}: {} segments vs the ball's {}",
        s.majorant_segments,
        t.majorant_segments
    );
}

#[test]
fn far_voxels_at_2_pow_30_cost_what_the_ball_costs() {
    let far = 1 << 30;
    check_like_ball("far30", &[[far, far, far], [-far, -far, -far]]);
}

#[test]
fn voxels_at_the_ends_of_i32_render_the_ball() {
    check_like_ball("ends_x", &[[MIN, 0, 0], [MAX - 7, 0, 0]]);
    check_like_ball("ends_xyz", &[[MIN, MIN, MIN], [MAX, MAX, MAX], [MIN, MAX, 0]]);
}

/// Lookups, ranges and the reader at the ends of the range: no overflow, the stored values.
#[test]
fn grid_lookups_at_the_ends_of_i32() {
    let corners = [[MIN, MIN, MIN], [MAX, MAX, MAX], [MIN, MAX, MIN], [MAX - 7, 5, -9]];
    let voxels: Vec<([i32; 3], f32)> = corners.iter().enumerate().map(|(i, &c)| (c, 1.0 + i as f32)).collect();
    let path = scratch_dir("index_range").join("corners.vdb");
    write_vdb(
        &path,
        &VdbSpec {
            voxels: voxels.clone(),
            ..VdbSpec::default()
        },
    );
    let grid = VdbFile::open(&path).expect("opens").read_float_grid("density").expect("density");
    assert_eq!(grid.active_index_bbox(), Some((IVec3::splat(MIN), IVec3::splat(MAX))));
    for &(c, v) in &voxels {
        let ijk = IVec3::from_array(c);
        assert_eq!(grid.value(ijk), v, "value at {ijk}");
        // A fresh accessor resolves the first block it is asked for (even the minimum one).
        assert_eq!(grid.accessor().value(ijk), v, "accessor at {ijk}");
        let p = ijk.as_vec3();
        assert!(grid.sample_trilinear(p).is_finite());
        assert!(grid.accessor().sample_trilinear(p).is_finite());
        let r = grid.value_range(ijk, ijk);
        assert_eq!((r.min, r.max), (v, v));
    }
    // Points beyond the range saturate instead of wrapping.
    for p in [Vec3::splat(-3.0e9), Vec3::splat(3.0e9), Vec3::new(-2147483904.0, 0.0, 2147483904.0)] {
        assert!(grid.sample_trilinear(p).is_finite());
        assert!(grid.accessor().sample_trilinear(p).is_finite());
    }
    assert_eq!(grid.value_range(IVec3::splat(MIN), IVec3::splat(MAX)).max, 4.0);
    assert_eq!(grid.blocks().filter(|b| b.is_leaf).count(), 4);
}
