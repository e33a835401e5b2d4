//! Velocity motion blur and frame sequences (issue 14).
//!
//! - A homogeneous absorbing box moving at a uniform velocity (rotated and scaled by the
//!   volume's transform, `velocity_scale` applied, an off-centre shutter): each pixel is
//!   tested exactly against the closed form, the time average over the shutter of
//!   `exp(-sigma ∫ρ(x - v t))` along the very camera rays the renderer traced (the box's
//!   trilinear density integrated analytically, time by Simpson in the test). Every sample
//!   is 0 or 1 there, so a pixel's absorbed count is Poisson-binomial and its p-value is
//!   exact (`binary_test`). The same render is far from the static closed form, and the
//!   static render matches it (the test can fail, and the closed form is the renderer's box).
//! - Majorants stay conservative: sigma_t at advected points never exceeds the majorant of
//!   the un-advected point's cell.
//! - A closed shutter, or no velocity grid: bit-identical to a static render, no time drawn,
//!   nothing advected (counters).
//! - The staggered (face-centred) layout is sampled as OpenVDB's StaggeredBoxSampler.
//! - Bad input: a velocity grid of the wrong type (open or closed shutter), NaN velocities
//!   (warned, read as zero: bit-identical to zeros), two `#` runs, a frame whose file is
//!   missing (naming the frame and the frames present).
//!
//! Statistical tolerance: Sidak-corrected per-pixel exact tests at family-wise 1% plus a
//! z-test of the total count (|z| < 4), fixed seeds. At 256 spp the per-pixel test tells
//! the velocity's sign, a static box and the shutter's placement apart; a velocity off by
//! 10% is within its noise.

use std::path::{Path, PathBuf};

use brume_render::{Ray, RenderOutput, Sampler, VolPath, render};
use brume_scene::build::{BuiltScene, build_scene};
use brume_tests::scratch_dir;
use brume_tests::vdb_write::{GridSpec, GridValues, write_multi_grid_vdb};
use glam::{DMat4, DQuat, DVec3};

/// The moving box's velocity in the VDB's own units (m/s), and the scene's scale on it.
const VELOCITY: [f32; 3] = [3.2, 0.8, -0.4];
const VELOCITY_SCALE: f64 = 0.5;
/// The volume's transform: rotate_y 30°, uniform scale 1.2.
const ROTATE_Y: f64 = 30.0;
const SCALE: f64 = 1.2;
/// fps 1 and a shutter of [-0.1, 0.4] frames: times in [-0.1, 0.4] s (not centred, so
/// that the time average tells the velocity's sign and the shutter's convention).
const SHUTTER: [f64; 2] = [-0.1, 0.4];

/// A folder holding `box.vdb`: a density cube of 8³ voxels (1 m, value 1, centred on the
/// origin), and vec3 grids "velocity" (uniform `VELOCITY` on a coarser 0.5 m grid covering
/// [-3, 4] m, so that every lookup near the box reads it exactly), "nanvel" (the same with
/// one NaN component inside the box's reach), "zerovel" (that component 0) and "hugevel"
/// (the uniform velocity with one component of 1e30 and two voxels of infinities and NaN).
fn assets(name: &str) -> PathBuf {
    let dir = scratch_dir(&format!("motion_blur_{name}"));
    let density: Vec<([i32; 3], f32)> = (0..8)
        .flat_map(|i| (0..8).flat_map(move |j| (0..8).map(move |k| ([i, j, k], 1.0))))
        .collect();
    let velocity = |hole: Option<f32>| -> Vec<([i32; 3], [f32; 3])> {
        (-6..=8)
            .flat_map(|i| (-6..=8).flat_map(move |j| (-6..=8).map(move |k| [i, j, k])))
            .map(|c| match hole {
                Some(x) if c == [1, 0, 0] => (c, [x, VELOCITY[1], VELOCITY[2]]),
                _ => (c, VELOCITY),
            })
            .collect()
    };
    let grids = [
        GridSpec {
            name: "density".into(),
            values: GridValues::Float(density),
            voxel_size: 0.125,
            translation: [-0.4375; 3],
        },
        GridSpec {
            name: "velocity".into(),
            values: GridValues::Vec3(velocity(None)),
            voxel_size: 0.5,
            translation: [0.0; 3],
        },
        GridSpec {
            name: "nanvel".into(),
            values: GridValues::Vec3(velocity(Some(f32::NAN))),
            voxel_size: 0.5,
            translation: [0.0; 3],
        },
        GridSpec {
            name: "hugevel".into(),
            values: GridValues::Vec3(
                velocity(None)
                    .into_iter()
                    .map(|(c, v)| match c {
                        [0, 0, 0] => (c, [1e30, v[1], v[2]]),
                        [1, 0, 0] => (c, [f32::INFINITY, v[1], v[2]]),
                        [2, 0, 0] => (c, [v[0], f32::NEG_INFINITY, f32::NAN]),
                        _ => (c, v),
                    })
                    .collect(),
            ),
            voxel_size: 0.5,
            translation: [0.0; 3],
        },
        GridSpec {
            name: "zerovel".into(),
            values: GridValues::Vec3(velocity(Some(0.0))),
            voxel_size: 0.5,
            translation: [0.0; 3],
        },
    ];
    write_multi_grid_vdb(&dir.join("box.vdb"), &grids);
    dir
}

/// The scene text: the box as an absorber (sigma_t 2) before a white environment, 12x9;
/// `volume` is added to the `[[volumes]]` table, `rest` at the end.
fn scene_text(spp: u32, volume: &str, rest: &str) -> String {
    format!(
        r#"
[film]
width = 12
height = 9
spp = {spp}
seed = 3

[camera]
position = [0.0, 0.0, 3.0]
look_at = [0.0, 0.0, 0.0]
up = [0.0, 1.0, 0.0]
fov_y = 40.0

[environment]
radiance = [1.0, 1.0, 1.0]

[[volumes]]
file = "box.vdb"
density_grid = "density"
density_scale = 2.0
albedo = [0.0, 0.0, 0.0]
transform = {{ rotate_y = {ROTATE_Y}, scale = {SCALE} }}
{volume}

{rest}
"#
    )
}

fn animation() -> String {
    format!("[animation]\nframe = 1\nfps = 1.0\nshutter = [{}, {}]", SHUTTER[0], SHUTTER[1])
}

fn build_in(dir: &Path, name: &str, text: &str) -> Result<BuiltScene, String> {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).expect("write the scene");
    let desc = brume_scene::load_scene(&path).map_err(|e| e.to_string())?;
    build_scene(&desc).map_err(|e| e.to_string())
}

fn build_ok(dir: &Path, name: &str, text: &str) -> BuiltScene {
    build_in(dir, name, text).unwrap_or_else(|e| panic!("{e}"))
}

fn render_built(built: &BuiltScene) -> RenderOutput {
    render(&built.scene, &VolPath::new(64), &built.settings, &|_| {})
}

/// The world velocity of the box: the transform's linear part times the scaled velocity.
fn world_velocity() -> DVec3 {
    let v = DVec3::from(VELOCITY.map(f64::from)) * VELOCITY_SCALE;
    let m = DMat4::from_scale_rotation_translation(DVec3::splat(SCALE), DQuat::from_rotation_y(ROTATE_Y.to_radians()), DVec3::ZERO);
    m.transform_vector3(v)
}

/// The box's optical depth per unit sigma_t along the world ray `o + s d` (`d` a unit
/// vector, `s >= 0`), in closed form and independent of the renderer's grids and maps: in
/// the box's own index space (undo `rotate_y`, then `scale`, then the VDB's voxel 0.125 and
/// translation -0.4375) the trilinear reconstruction of 8³ unit voxels over a zero
/// background is a product of per-axis trapezoids (1 on [0, 7], linear to 0 at -1 and 8).
/// Along a line that is a cubic between the parameters where a coordinate crosses -1, 0, 7
/// or 8, where Simpson's rule is exact.
fn box_depth(o: DVec3, d: DVec3) -> f64 {
    let rot = DQuat::from_rotation_y(-ROTATE_Y.to_radians());
    let to_index = |p: DVec3| (rot * p / SCALE + 0.4375) / 0.125;
    let a = to_index(o);
    let b = to_index(o + d) - a;
    let (mut s0, mut s1) = (0.0f64, f64::INFINITY);
    for axis in 0..3 {
        if b[axis] == 0.0 {
            if !(-1.0..=8.0).contains(&a[axis]) {
                return 0.0;
            }
            continue;
        }
        let (e0, e1) = ((-1.0 - a[axis]) / b[axis], (8.0 - a[axis]) / b[axis]);
        s0 = s0.max(e0.min(e1));
        s1 = s1.min(e0.max(e1));
    }
    if !(s0 < s1) {
        return 0.0;
    }
    let mut breaks = [s1; 14];
    breaks[0] = s0;
    let mut n = 2;
    for axis in 0..3 {
        if b[axis] != 0.0 {
            for c in [0.0, 7.0] {
                let s = (c - a[axis]) / b[axis];
                if s > s0 && s < s1 {
                    breaks[n] = s;
                    n += 1;
                }
            }
        }
    }
    let breaks = &mut breaks[..n];
    breaks.sort_by(f64::total_cmp);
    let trap = |x: f64| (x + 1.0).min(1.0).min(8.0 - x).max(0.0);
    let f = |s: f64| {
        let p = a + b * s;
        trap(p.x) * trap(p.y) * trap(p.z)
    };
    breaks
        .windows(2)
        .map(|w| (w[1] - w[0]) / 6.0 * (f(w[0]) + 4.0 * f(0.5 * (w[0] + w[1])) + f(w[1])))
        .sum()
}

/// Per pixel, per sample, `f` of the sample's camera ray (the first two numbers of each
/// sample's stream).
fn per_sample(built: &BuiltScene, f: &dyn Fn(&Ray) -> f64) -> Vec<Vec<f64>> {
    let (w, h, spp) = (built.settings.width, built.settings.height, built.settings.spp);
    (0..h * w)
        .map(|pixel| {
            let (x, y) = (pixel % w, pixel / w);
            (0..spp)
                .map(|s| {
                    let mut smp = Sampler::with_kind(built.settings.seed, u64::from(pixel), u64::from(s), built.settings.sampler);
                    f(&built.scene.camera.sample_ray(x, y, &mut smp))
                })
                .collect()
        })
        .collect()
}

/// The time average over the shutter of `exp(-2 ∫ρ(x - v t) ds)` along `ray`: the box
/// moved by `v t` is the static box seen from the origin moved by `-v t`. Composite
/// Simpson over 128 intervals of time (the optical depth is a smooth function of time
/// but where the ray grazes the box's corners).
fn moving_transmittance(ray: &Ray) -> f64 {
    let v = world_velocity();
    let (t0, t1) = (SHUTTER[0], SHUTTER[1]);
    let n = 128;
    let h = (t1 - t0) / f64::from(n);
    let f = |t: f64| (-2.0 * box_depth(ray.o - v * t, ray.d)).exp();
    let mut sum = f(t0) + f(t1);
    for i in 1..n {
        sum += f(t0 + h * f64::from(i)) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    sum * h / 3.0 / (t1 - t0)
}

/// The outcome of [`binary_test`].
#[derive(Debug)]
struct BinaryTest {
    /// Pixels whose count is beyond the Sidak-corrected level.
    failures: usize,
    /// The smallest two-sided p-value: (p, pixel, absorbed samples seen, expected).
    worst: (f64, usize, usize, f64),
    /// z of all pixels' absorbed samples together against their exact mean and variance.
    total_z: f64,
}

/// An exact test of a binary estimator. In these scenes (a black absorber before a white
/// environment, a box filter) every sample is 1 (it escaped) or 0 (absorbed): the sample
/// of pixel `i` escapes with probability `escape[i][s]` (the closed form for its camera ray),
/// and pixel `i` renders `values[i]` = escaped samples / spp. The absorbed count of a pixel
/// is Poisson-binomial: its two-sided p-value is computed exactly and compared with the
/// Sidak-corrected level for family-wise `alpha`. (A z-test with the render's own sample
/// variance cannot do this: at the blur's fringe, where the box is met at a few samples'
/// times only, most pixels see no absorption at all, their sample variance is 0, and any
/// closed form below 1 gives an infinite z.) The total count over all pixels is z-tested
/// against its exact mean and variance.
fn binary_test(values: &[f64], escape: &[Vec<f64>], alpha: f64) -> BinaryTest {
    let level = -((-alpha).ln_1p() / values.len() as f64).exp_m1();
    let mut out = BinaryTest {
        failures: 0,
        worst: (1.0, 0, 0, 0.0),
        total_z: 0.0,
    };
    let (mut seen, mut mean, mut var) = (0.0, 0.0, 0.0);
    for (i, (&a, p)) in values.iter().zip(escape).enumerate() {
        let n = p.len();
        let escaped = a * n as f64;
        assert!(
            (escaped - escaped.round()).abs() < 1e-3,
            "pixel {i}: {a} is not a count of {n} binary samples"
        );
        let k = n - escaped.round() as usize;
        // pmf[j]: the probability of j absorbed samples.
        let mut pmf = vec![0.0; n + 1];
        pmf[0] = 1.0;
        for (s, &e) in p.iter().enumerate() {
            for j in (0..=s + 1).rev() {
                pmf[j] = pmf[j] * e + if j > 0 { pmf[j - 1] * (1.0 - e) } else { 0.0 };
            }
        }
        let below: f64 = pmf[..=k].iter().sum();
        let above: f64 = pmf[k..].iter().sum();
        let pv = (2.0 * below.min(above)).min(1.0);
        let expected: f64 = p.iter().map(|e| 1.0 - e).sum();
        out.failures += usize::from(pv < level);
        if pv < out.worst.0 {
            out.worst = (pv, i, k, expected);
        }
        seen += k as f64;
        mean += expected;
        var += p.iter().map(|e| e * (1.0 - e)).sum::<f64>();
    }
    out.total_z = (seen - mean) / var.max(1e-300).sqrt();
    out
}

/// The red channel of a render.
fn red(out: &RenderOutput) -> Vec<f64> {
    out.rgba.iter().map(|p| f64::from(p[0])).collect()
}

#[test]
fn moving_box_matches_the_time_averaged_closed_form_per_pixel() {
    let dir = assets("closed_form");
    let volume = format!("velocity_grid = \"velocity\"\nvelocity_scale = {VELOCITY_SCALE}");
    let built = build_ok(&dir, "moving", &scene_text(256, &volume, &animation()));
    assert!(built.scene.motion.is_some());
    assert!(built.scene.media[0].has_velocity());
    let out = render_built(&built);
    // Every sample drew a time; every lookup in the box was advected.
    assert_eq!(out.stats.time_samples, 12 * 9 * 256);
    assert!(out.stats.advected_lookups > 0);
    let a = red(&out);
    let expect = per_sample(&built, &moving_transmittance);
    let t = binary_test(&a, &expect, 0.01);
    assert!(
        t.failures == 0 && t.total_z.abs() < 4.0,
        "moving box vs the time-averaged closed form: {t:?}"
    );
    // The static closed form is far off: the blur is really there.
    let still = per_sample(&built, &|ray| (-2.0 * box_depth(ray.o, ray.d)).exp());
    let ts = binary_test(&a, &still, 0.01);
    assert!(ts.failures > 10, "the moving box should not match the static one: {ts:?}");
    // The closed form is the renderer's static box: a static render passes the same test.
    let static_built = build_ok(&dir, "static", &scene_text(256, "", ""));
    let static_out = render_built(&static_built);
    let st = binary_test(&red(&static_out), &still, 0.01);
    assert!(st.failures == 0 && st.total_z.abs() < 4.0, "static box vs its closed form: {st:?}");
    // The cost of the dilated majorants, for the record.
    eprintln!(
        "null collisions: static {} ({:.3} per real), blurred {} ({:.3} per real); dilation {:?} voxels",
        static_out.stats.null_collisions,
        static_out.stats.null_per_real(),
        out.stats.null_collisions,
        out.stats.null_per_real(),
        built.scene.media[0].motion_dilation()
    );
}

#[test]
fn advected_lookups_stay_under_the_majorant() {
    let dir = assets("majorant");
    let volume = format!("velocity_grid = \"velocity\"\nvelocity_scale = {VELOCITY_SCALE}");
    let built = build_ok(&dir, "moving", &scene_text(1, &volume, &animation()));
    let m = &built.scene.media[0];
    let motion = built.scene.motion.expect("motion blur");
    let mut acc = m.accessor();
    let mut rng = Sampler::new(11, 0, 0);
    let mut inside = 0;
    for _ in 0..200_000 {
        // Index-space points around the box, well beyond its static support.
        let p = glam::Vec3::new(
            rng.next_f32() * 24.0 - 8.0,
            rng.next_f32() * 24.0 - 8.0,
            rng.next_f32() * 24.0 - 8.0,
        );
        let time = motion.time(rng.next_f64());
        let s = m.sigma_t(&mut acc, m.advect(p, time));
        let maj = m.majorant().sigma_at(p.as_dvec3());
        assert!(s <= maj, "sigma_t {s} above the majorant {maj} at {p} (time {time})");
        inside += usize::from(s > 0.0);
    }
    assert!(inside > 1000, "too few points in the moving box: {inside}");
}

#[test]
fn closed_shutter_or_no_velocity_is_bit_identical_and_does_no_extra_work() {
    let dir = assets("identical");
    let reference = render_built(&build_ok(&dir, "plain", &scene_text(8, "", "")));
    assert_eq!((reference.stats.time_samples, reference.stats.advected_lookups), (0, 0));
    let closed = "[animation]\nframe = 1\nfps = 24.0\nshutter = [0.0, 0.0]";
    let cases = [
        ("closed", "velocity_grid = \"velocity\"".to_owned(), closed.to_owned()),
        ("no_velocity", String::new(), animation()),
        (
            "equal_bounds",
            "velocity_grid = \"velocity\"".to_owned(),
            "[animation]\nshutter = [0.5, 0.5]".to_owned(),
        ),
    ];
    for (name, volume, rest) in cases {
        let built = build_ok(&dir, name, &scene_text(8, &volume, &rest));
        assert!(built.scene.motion.is_none(), "{name}");
        assert!(!built.scene.media[0].has_velocity(), "{name}");
        let out = render_built(&built);
        assert_eq!(out.stats, reference.stats, "{name}: counters differ");
        assert!(
            out.rgba
                .iter()
                .zip(&reference.rgba)
                .all(|(a, b)| a.map(f32::to_bits) == b.map(f32::to_bits)),
            "{name}: image differs"
        );
    }
}

#[test]
fn nan_velocities_are_warned_and_read_as_zero() {
    let dir = assets("nan");
    let nan = build_ok(&dir, "nan", &scene_text(16, "velocity_grid = \"nanvel\"", &animation()));
    assert!(
        nan.warnings
            .iter()
            .any(|w| w.contains("nanvel") && w.contains("1 non-finite velocity")),
        "{:?}",
        nan.warnings
    );
    let zero = build_ok(&dir, "zero", &scene_text(16, "velocity_grid = \"zerovel\"", &animation()));
    let (a, b) = (render_built(&nan), render_built(&zero));
    assert!(a.rgba.iter().all(|p| p.iter().all(|c| c.is_finite())));
    assert!(a.rgba.iter().zip(&b.rgba).all(|(x, y)| x.map(f32::to_bits) == y.map(f32::to_bits)));
    assert_eq!(a.stats, b.stats);
}

/// Huge velocities: non-finite voxels are counted, warned and read as zero; a finite 1e30
/// dilates the majorants to the 2^32 clamp, but the bounds stop at the velocity grid's
/// stored extent (nothing moves outside it), so the work stays bounded; a warning names the
/// grid and points at `velocity_scale`.
#[test]
fn huge_velocities_are_warned_and_stay_bounded() {
    let dir = assets("huge");
    let built = build_ok(&dir, "huge", &scene_text(8, "velocity_grid = \"hugevel\"", &animation()));
    let warned = |parts: &[&str]| built.warnings.iter().any(|w| parts.iter().all(|p| w.contains(p)));
    assert!(warned(&["hugevel", "2 non-finite velocity voxels"]), "{:?}", built.warnings);
    assert!(
        warned(&["volumes[0]", "hugevel", "more than twice the volume's extent", "velocity_scale"]),
        "{:?}",
        built.warnings
    );
    let m = &built.scene.media[0];
    assert_eq!(m.motion_dilation().x, 1 << 32);
    // The velocity's stored values cover index [-128, 127] of its 0.5 m voxels (two lower
    // nodes): the bounds stay within that box (scaled by 1.2), whose diagonal is 266 m.
    let ray = Ray {
        o: DVec3::new(0.0, 0.0, 3.0),
        d: DVec3::new(0.0, 0.0, -1.0),
    };
    let lr = m.intersect(&ray, f64::INFINITY).expect("the ray meets the volume");
    assert!(lr.t_max - lr.t_min < 266.0, "bounds [{}, {}] m along the ray", lr.t_min, lr.t_max);
    let out = render_built(&built);
    assert!(out.rgba.iter().all(|p| p.iter().all(|c| c.is_finite())));
    // Majorant 2/m over at most 266 m: about 530 null collisions per sample at most.
    let per_sample = out.stats.null_collisions as f64 / out.stats.camera_samples as f64;
    assert!(per_sample < 1000.0, "{per_sample} null collisions per sample");
}

#[test]
fn velocity_grid_of_the_wrong_type_is_refused() {
    let dir = assets("wrong_type");
    for (name, rest) in [("open", animation()), ("closed", "[animation]\nshutter = [0.0, 0.0]".to_owned())] {
        let e = build_in(&dir, name, &scene_text(1, "velocity_grid = \"density\"", &rest)).expect_err("a float velocity grid");
        for part in ["volumes[0].velocity_grid", "density", "vec3", "box.vdb"] {
            assert!(e.contains(part), "{name}: expected {part:?} in: {e}");
        }
        let e = build_in(&dir, name, &scene_text(1, "velocity_grid = \"nothere\"", &rest)).expect_err("a missing grid");
        assert!(e.contains("volumes[0].velocity_grid") && e.contains("nothere"), "{e}");
    }
    let e = build_in(&dir, "scale_alone", &scene_text(1, "velocity_scale = 2.0", "")).expect_err("scale without grid");
    assert!(e.contains("volumes[0].velocity_scale") && e.contains("velocity_grid"), "{e}");
    for (shutter, what) in [("[0.3, 0.1]", "open <= close"), ("[0.0, 1e9]", "1000")] {
        let e = build_in(
            &dir,
            "bad_shutter",
            &scene_text(1, "", &format!("[animation]\nshutter = {shutter}")),
        )
        .expect_err(shutter);
        assert!(e.contains("animation.shutter") && e.contains(what), "{e}");
    }
    let e = build_in(&dir, "bad_fps", &scene_text(1, "", "[animation]\nfps = 0.0")).expect_err("fps 0");
    assert!(e.contains("animation.fps"), "{e}");
    let e = build_in(&dir, "unknown", &scene_text(1, "", "[animation]\nspeed = 2.0")).expect_err("unknown key");
    assert!(e.contains("speed"), "{e}");
}

#[test]
fn staggered_velocity_is_face_centred() {
    let dir = scratch_dir("motion_blur_staggered");
    // Component x = i, y = 10 j, z = 100 k at voxel (i, j, k).
    let voxels: Vec<([i32; 3], [f32; 3])> = (0..6)
        .flat_map(|i| (0..6).flat_map(move |j| (0..6).map(move |k| [i, j, k])))
        .map(|[i, j, k]| ([i, j, k], [i as f32, 10.0 * j as f32, 100.0 * k as f32]))
        .collect();
    let path = dir.join("stag.vdb");
    let grid = |name: &str, staggered: bool| GridSpec {
        name: name.into(),
        values: if staggered {
            GridValues::Vec3Staggered(voxels.clone())
        } else {
            GridValues::Vec3(voxels.clone())
        },
        voxel_size: 1.0,
        translation: [0.0; 3],
    };
    write_multi_grid_vdb(&path, &[grid("stag", true), grid("cell", false)]);
    let file = brume_vdb::VdbFile::open(&path).expect("opens");
    let stag = file.read_vec3_grid_at(0).expect("vec3");
    let cell = file.read_vec3_grid_at(1).expect("vec3");
    assert!(matches!(stag.class(), brume_vdb::GridClass::Staggered));
    let p = glam::Vec3::new(2.0, 3.0, 1.25);
    // Cell-centred: the linear field itself.
    assert_eq!(cell.sample_vector_finite(p, false), [2.0, 30.0, 125.0]);
    // Staggered: voxel i's x component sits at i - 0.5, so the field at p is half a voxel
    // further along each component's own axis.
    assert_eq!(stag.sample_vector_finite(p, true), [2.5, 35.0, 175.0]);
    assert_eq!(stag.component_abs_max(), [5.0, 50.0, 500.0]);
}

#[test]
fn frame_patterns_substitute_and_name_the_missing_frame() {
    let dir = assets("frames");
    for frame in [1, 2, 3] {
        std::fs::copy(dir.join("box.vdb"), dir.join(format!("seq_{frame:03}.vdb"))).expect("copy");
    }
    let text = |file: &str, rest: &str| scene_text(1, "", rest).replace("file = \"box.vdb\"", &format!("file = \"{file}\""));
    let path = dir.join("seq.toml");
    std::fs::write(&path, text("seq_###.vdb", "[animation]\nframe = 2")).expect("write");
    let desc = brume_scene::load_scene(&path).expect("frame 2");
    assert_eq!(desc.volumes[0].file, dir.join("seq_002.vdb"));
    let desc = brume_scene::load_scene_frame(&path, Some(3)).expect("frame 3 from the command line");
    assert_eq!(desc.volumes[0].file, dir.join("seq_003.vdb"));
    assert_eq!(desc.animation.and_then(|a| a.frame), Some(3));
    let e = brume_scene::load_scene_frame(&path, Some(7)).expect_err("no frame 7").to_string();
    for part in ["volumes[0].file", "frame 7", "seq_007.vdb", "frames present: 1-3"] {
        assert!(e.contains(part), "expected {part:?} in: {e}");
    }
    // Two runs, and a pattern without a frame.
    std::fs::write(&path, text("seq_##_##.vdb", "[animation]\nframe = 2")).expect("write");
    let e = brume_scene::load_scene(&path).expect_err("two runs").to_string();
    assert!(
        e.contains("volumes[0].file") && e.contains("one run of `#`") && e.contains("has 2"),
        "{e}"
    );
    std::fs::write(&path, text("seq_###.vdb", "")).expect("write");
    let e = brume_scene::load_scene(&path).expect_err("no frame").to_string();
    assert!(e.contains("volumes[0].file") && e.contains("--frame"), "{e}");
    // film.output takes the frame too.
    let film = scene_text(1, "", "[animation]\nframe = 42").replace("seed = 3", "seed = 3\noutput = \"out_#####.exr\"");
    std::fs::write(&path, film).expect("write");
    let desc = brume_scene::load_scene(&path).expect("output pattern");
    assert_eq!(desc.film.output, Some(dir.join("out_00042.exr")));
}

/// Blender's own velocity grid (`blender_smoke_dev.vdb`: half-float vec3s, class
/// `staggered`): it decodes as OpenVDB reads it, the medium is advected, and every
/// advected lookup stays under the (dilated) majorant of its point's cell.
///
/// Units: Blender 3.4's Mantaflow caches store velocity in voxels (grid cells) per second,
/// not in the VDB's world units: two bakes of the same smoke at 24 and 48 cells (tools/
/// blender/mantaflow_units.py) give velocities in the ratio of their resolutions, and
/// their frames advance by `v / 24` cells per frame. Brume and Cycles both read a
/// velocity grid in the VDB's world units per second (Cycles' `velocity_unit = SECOND`),
/// so such a cache takes `velocity_scale` = the voxel size (0.0375 m here) for physical
/// motion. The old scale of 4 read the plume's 31 cells/s as 124 m/s: a dilation of
/// [88, 88, 231] voxels.
#[test]
fn blender_staggered_velocity_stays_under_the_majorant() {
    let dir = scratch_dir("motion_blur_blender");
    // The largest |component| over the active voxels, as pyopenvdb (OpenVDB 10) reads them.
    let file = brume_vdb::VdbFile::open(Path::new(&brume_tests::asset("blender_smoke_dev.vdb"))).expect("opens");
    let velocity = file.read_vec3_grid_at(file.find_grid("velocity").expect("velocity")).expect("vec3");
    assert!(matches!(velocity.class(), brume_vdb::GridClass::Staggered));
    assert_eq!(velocity.component_abs_max(), [38.8125, 38.8125, 103.375]);
    let text = format!(
        r#"
[film]
width = 8
height = 6
spp = 4
[camera]
position = [0.0, 0.5, 4.0]
look_at = [0.0, 0.5, 0.0]
up = [0.0, 1.0, 0.0]
fov_y = 40.0
[environment]
radiance = [1.0, 1.0, 1.0]
[animation]
frame = 1
fps = 24.0
shutter = [-0.5, 0.5]
[[volumes]]
file = "{file}"
density_grid = "density"
density_scale = 20.0
albedo = [0.8, 0.8, 0.8]
velocity_grid = "velocity"
velocity_scale = 0.0375
"#,
        file = brume_tests::asset("blender_smoke_dev.vdb")
    );
    let built = build_ok(&dir, "blender", &text);
    let m = &built.scene.media[0];
    assert!(m.has_velocity());
    // Per axis ceil(max |v_a| / 24 / 2 voxels) + 1 (the f32 margin): 38.8 and 103.4 cells/s
    // over half a frame at 24 fps are 0.81 and 2.15 voxels.
    assert_eq!(m.motion_dilation(), glam::I64Vec3::new(2, 2, 4));
    let motion = built.scene.motion.expect("motion blur");
    let (lo, hi) = m.density().active_index_bbox().expect("active voxels");
    let (lo, hi) = (lo.as_vec3() - 4.0, hi.as_vec3() + 4.0);
    let mut acc = m.accessor();
    let mut rng = Sampler::new(5, 0, 0);
    let (mut moved, mut inside) = (0, 0);
    for _ in 0..200_000 {
        let u = glam::Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32());
        let p = lo + (hi - lo) * u;
        let time = motion.time(rng.next_f64());
        let q = m.advect(p, time);
        moved += usize::from(q != p);
        let s = m.sigma_t(&mut acc, q);
        inside += usize::from(s > 0.0);
        let maj = m.majorant().sigma_at(p.as_dvec3());
        assert!(
            s <= maj,
            "sigma_t {s} above the majorant {maj} at {p} (advected to {q}, time {time})"
        );
    }
    assert!(moved > 10_000 && inside > 1000, "moved {moved}, inside {inside}");
    let out = render_built(&built);
    assert!(out.rgba.iter().all(|p| p.iter().all(|c| c.is_finite())));
    assert!(out.stats.advected_lookups > 0 && out.stats.time_samples == 8 * 6 * 4);
}

/// Per-block majorant dilation (issue 14): a majorant cell is dilated by the displacement
/// its own velocities allow, not the grid's largest. File `blocks.vdb`, voxel 1 m (index =
/// world): density a 8 x 8 x 32 box of hashed values in (0.25, 1] at index [0, 8)² x [0, 32),
/// and three velocity grids over [-8, 40] x [-8, 40] x [-8, 48]: `step` (cell-centred) and
/// `step_stag` (staggered) = (40, 0, 0) m/s for z >= 24 and zero below; `shear` (staggered)
/// = (1.5 z, -0.5 x, 0.3 y) m/s. Shutter [-0.5, 0.5] frames at 1 fps: the global dilation of
/// `step` is ceil(40 · 0.5) + 1 = 21 voxels along x.
fn block_assets() -> PathBuf {
    let dir = scratch_dir("motion_blur_blocks");
    let hash = |i: i32, j: i32, k: i32| -> f32 {
        let h = (i as u32).wrapping_mul(73_856_093) ^ (j as u32).wrapping_mul(19_349_663) ^ (k as u32).wrapping_mul(83_492_791);
        0.25 + 0.75 * ((h % 1000) as f32 + 1.0) / 1000.0
    };
    let density: Vec<([i32; 3], f32)> = (0..8)
        .flat_map(|i| (0..8).flat_map(move |j| (0..32).map(move |k| ([i, j, k], hash(i, j, k)))))
        .collect();
    let region = || (-8..=40).flat_map(|i| (-8..=40).flat_map(move |j| (-8..=48).map(move |k| [i, j, k])));
    let step: Vec<([i32; 3], [f32; 3])> = region()
        .map(|c| (c, if c[2] >= 24 { [40.0, 0.0, 0.0] } else { [0.0; 3] }))
        .collect();
    let shear: Vec<([i32; 3], [f32; 3])> = region()
        .map(|[i, j, k]| ([i, j, k], [1.5 * k as f32, -0.5 * i as f32, 0.3 * j as f32]))
        .collect();
    let spec = |name: &str, values| GridSpec {
        name: name.into(),
        values,
        voxel_size: 1.0,
        translation: [0.0; 3],
    };
    write_multi_grid_vdb(
        &dir.join("blocks.vdb"),
        &[
            spec("density", GridValues::Float(density)),
            spec("step", GridValues::Vec3(step.clone())),
            spec("step_stag", GridValues::Vec3Staggered(step)),
            spec("shear", GridValues::Vec3Staggered(shear)),
        ],
    );
    dir
}

fn block_scene(grid: &str) -> String {
    format!(
        r#"
[film]
width = 8
height = 6
spp = 4
[camera]
position = [4.0, 4.0, 80.0]
look_at = [4.0, 4.0, 16.0]
up = [0.0, 1.0, 0.0]
fov_y = 40.0
[environment]
radiance = [1.0, 1.0, 1.0]
[animation]
frame = 1
fps = 1.0
shutter = [-0.5, 0.5]
[[volumes]]
file = "blocks.vdb"
density_grid = "density"
density_scale = 3.0
albedo = [0.5, 0.5, 0.5]
velocity_grid = "{grid}"
"#
    )
}

#[test]
fn per_block_dilation_stays_conservative_and_follows_the_local_velocity() {
    let dir = block_assets();
    for grid in ["step", "step_stag", "shear"] {
        let built = build_ok(&dir, grid, &block_scene(grid));
        let m = &built.scene.media[0];
        let motion = built.scene.motion.expect("motion blur");
        let maj = m.majorant();
        let mut acc = m.accessor();
        let mut rng = Sampler::new(17, 0, 0);
        let (mut inside, mut moved) = (0, 0);
        for _ in 0..150_000 {
            // Points over the dilated bounds (the density box grown by 24 voxels in x, y, 12 in z).
            let u = glam::Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32());
            let p = glam::Vec3::new(-24.0, -24.0, -12.0) + glam::Vec3::new(56.0, 56.0, 56.0) * u;
            let time = motion.time(rng.next_f64());
            let q = m.advect(p, time);
            moved += usize::from(q != p);
            let s = m.sigma_t(&mut acc, q);
            inside += usize::from(s > 0.0);
            let bound = maj.sigma_at(p.as_dvec3());
            assert!(
                s <= bound,
                "{grid}: sigma_t {s} above the majorant {bound} at {p} (advected to {q}, time {time})"
            );
        }
        assert!(inside > 1_000 && moved > 20_000, "{grid}: inside {inside}, moved {moved}");
        if grid.starts_with("step") {
            // The grid's largest displacement is 20 voxels along x (21 with the f32 margin)...
            assert_eq!(m.motion_dilation(), glam::I64Vec3::new(21, 1, 1), "{grid}");
            // ...but the cells below z = 16 read no moving voxel (their velocity footprint
            // ends at z = 18): 12 voxels beyond the box along x, their majorant is 0 (the
            // global dilation would reach the box)...
            for z in [2.0, 10.0] {
                assert_eq!(maj.sigma_at(DVec3::new(20.5, 4.0, z)), 0.0, "{grid}: still cell at z = {z}");
                assert!(maj.sigma_at(DVec3::new(4.0, 4.0, z)) > 0.0, "{grid}: the box itself at z = {z}");
            }
            // ...while above, where the box's upper part moves by 20 voxels, it covers it.
            assert!(maj.sigma_at(DVec3::new(20.5, 4.0, 28.0)) > 0.0, "{grid}: moving cell");
            assert_eq!(maj.sigma_at(DVec3::new(-14.5, 4.0, 10.0)), 0.0, "{grid}: still cell, -x");
        }
    }
}
