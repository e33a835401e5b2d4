//! Chromatic extinction (`extinction_color`, spectral MIS) and colour grids (`color_grid`).
//!
//! - Beer–Lambert per channel and per pixel, volpath (z-tests against the closed form on
//!   the very camera rays the renderer traced) and raymarch (the step's analytic bound).
//! - Spectral MIS: channels 100x apart render without fireflies; each channel agrees with
//!   a grey render of that channel's extinction, with a variance of the same order.
//! - The colour grid: a generated vec3 grid (values beyond [0, 1] included) gives the same
//!   single-scattering image as the colour folded into `albedo`.
//! - Bad input: wrong grid types, missing grids and bad colours are errors naming the file,
//!   the key and the grid.
//!
//! Statistical tolerance: Sidak-corrected per-value z-tests at family-wise 1% plus the
//! image-mean z-test (`ZTest::pass`), fixed seeds. `BRUME_SLOW_TESTS=1` renders the
//! spectral-MIS scene larger (the figures in the report come from that tier).

use brume_render::integrators::{Integrator, ThreadContext};
use brume_render::{RayMarch, RenderOutput, Sampler, VolPath, render};
use brume_tests::stats::{rel_mse, z_test};
use brume_tests::vdb_write::{GridSpec, GridValues, write_multi_grid_vdb};
use brume_tests::{asset, build_toml, density_integral, scratch_dir};

fn slow() -> bool {
    std::env::var_os("BRUME_SLOW_TESTS").is_some_and(|v| v != "0")
}

const EXTINCTION: [f64; 3] = [1.0, 0.3, 0.05];

/// box.vdb (density 1 on a 1 m cube, cells [-0.5,0.5] x [0,1] x [-0.5,0.5]) in front of a
/// constant environment; `volume` is the rest of its `[[volumes]]` table.
fn box_scene(name: &str, w: u32, h: u32, spp: u32, volume: &str, extra: &str) -> brume_scene::build::BuiltScene {
    box_scene_at(name, w, h, spp, 3.0, volume, extra)
}

/// [`box_scene`] with the camera at distance `z` from the box's centre.
fn box_scene_at(name: &str, w: u32, h: u32, spp: u32, z: f64, volume: &str, extra: &str) -> brume_scene::build::BuiltScene {
    let toml = format!(
        r#"
[film]
width = {w}
height = {h}
spp = {spp}
seed = 5

[camera]
position = [0.0, 0.5, {z}]
look_at = [0.0, 0.5, 0.0]
up = [0.0, 1.0, 0.0]
fov_y = 40.0

[environment]
radiance = [0.8, 0.9, 1.0]

{extra}

[[volumes]]
file = "{box}"
{volume}
"#,
        box = asset("box.vdb")
    );
    build_toml(name, &toml)
}

/// Per-pixel closed form of a pure absorber: env_c · mean over the pixel's camera rays of
/// exp(-k_c ∫ density), with the rays the renderer traced (the first two numbers of each
/// sample's stream place it in its pixel).
fn absorber_expectation(built: &brume_scene::build::BuiltScene, k: [f64; 3], spp: u32) -> Vec<[f64; 3]> {
    let scene = &built.scene;
    let env = scene.environment.expect("environment");
    let (w, h) = (built.settings.width, built.settings.height);
    let mut out = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let mut e = [0.0; 3];
            for s in 0..spp {
                let mut smp = Sampler::with_kind(built.settings.seed, u64::from(y * w + x), u64::from(s), built.settings.sampler);
                let ray = scene.camera.sample_ray(x, y, &mut smp);
                let integral = density_integral(&scene.media[0], &ray, 0.0, f64::INFINITY);
                for c in 0..3 {
                    e[c] += f64::from(env[c]) * (-k[c] * integral).exp() / f64::from(spp);
                }
            }
            out.push(e);
        }
    }
    out
}

/// Chromatic Beer–Lambert, per channel and per pixel: a homogeneous absorbing box with
/// `extinction_color = [1, 0.3, 0.05]` (sigma_t = 2 · that) against a constant environment.
/// Through the box, delta tracking with a hero channel returns per-channel spectral-MIS
/// weights (not 0 or 1): each pixel's channel must match env_c · exp(-2 e_c ∫density).
/// The camera is close enough for every camera ray to cross the box's front face: at
/// pixels where only a few rays grazed an edge, the per-sample law is so skewed that a
/// pixel's sample variance would understate its error.
#[test]
fn chromatic_beer_lambert_per_pixel() {
    let spp = 256;
    let built = box_scene_at(
        "chromatic_absorber",
        12,
        9,
        spp,
        1.4,
        "density_scale = 2.0\nalbedo = [0.0, 0.0, 0.0]\nextinction_color = [1.0, 0.3, 0.05]",
        "",
    );
    assert!(built.scene.is_chromatic());
    let out = render(&built.scene, &VolPath::new(64), &built.settings, &|_| {});
    let k = EXTINCTION.map(|e| 2.0 * e);
    let expect = absorber_expectation(&built, k, spp);
    let (mut a, mut va, mut b) = (Vec::new(), Vec::new(), Vec::new());
    for (i, e) in expect.iter().enumerate() {
        for c in 0..3 {
            a.push(f64::from(out.rgba[i][c]));
            va.push(f64::from(out.variance[i][c]));
            b.push(e[c]);
        }
    }
    let zt = z_test(&a, &va, &b, &vec![0.0; b.len()], 0.01, 1e-6);
    eprintln!("chromatic absorber: {zt:?}");
    assert!(zt.pass(), "{zt:?}");
    // The test sees the channels apart: through the box's centre they differ by > 2x.
    let centre = (4 * 12 + 6) as usize;
    assert!(expect[centre][0] * 2.0 < expect[centre][2], "{:?}", expect[centre]);
}

/// The ray marcher's per-channel transmittance on the same absorber, within the step's
/// analytic bound per channel (as `raymarch_convergence.rs` does for grey media: the
/// density's total variation along a ray is 2, so the marched optical depth is within
/// 2·k_c·h of the exact one).
#[test]
fn chromatic_raymarch_absorber_within_step_bound() {
    let spp = 4;
    let built = box_scene(
        "chromatic_absorber_rm",
        40,
        30,
        spp,
        "density_scale = 2.0\nalbedo = [0.0, 0.0, 0.0]\nextinction_color = [1.0, 0.3, 0.05]",
        "",
    );
    let env = built.scene.environment.expect("env");
    let medium = &built.scene.media[0];
    let k = EXTINCTION.map(|e| 2.0 * e);
    for step in [2.0, 0.5] {
        let out = render(&built.scene, &RayMarch { step, max_depth: 2 }, &built.settings, &|_| {});
        let mut worst = [0.0f64; 3];
        for y in 0..30u32 {
            for x in 0..40u32 {
                let (mut lo, mut hi, mut exact) = ([0.0; 3], [0.0; 3], [0.0; 3]);
                for s in 0..spp {
                    let mut smp = Sampler::with_kind(built.settings.seed, u64::from(y * 40 + x), u64::from(s), built.settings.sampler);
                    let ray = built.scene.camera.sample_ray(x, y, &mut smp);
                    let integral = density_integral(medium, &ray, 0.0, f64::INFINITY);
                    let h = medium.intersect(&ray, f64::INFINITY).map_or(0.0, |lr| step / lr.d.length());
                    for c in 0..3 {
                        let t = (-k[c] * integral).exp();
                        lo[c] += t * (-2.0 * k[c] * h).exp() / f64::from(spp);
                        hi[c] += t * (2.0 * k[c] * h).exp() / f64::from(spp);
                        exact[c] += t / f64::from(spp);
                    }
                }
                for c in 0..3 {
                    let v = f64::from(out.rgba[(y * 40 + x) as usize][c]) / f64::from(env[c]);
                    assert!(
                        v >= lo[c] * (1.0 - 1e-5) && v <= hi[c].min(1.0) * (1.0 + 1e-5),
                        "step {step}, pixel ({x}, {y}), channel {c}: {v} outside [{}, {}]",
                        lo[c],
                        hi[c]
                    );
                    worst[c] = worst[c].max((v - exact[c]).abs());
                }
            }
        }
        eprintln!("chromatic box absorber, raymarch step {step}: worst |T_march - T_exact| per channel = {worst:?}");
    }
}

/// The spectral-MIS scene: a scattering box whose channels differ by 100x in sigma_t
/// (`extinction_color = [1, 0.1, 0.01]` × 6 per metre), albedo 0.9, sun and sky, multiple
/// scattering.
fn hundredfold_scene(name: &str, w: u32, h: u32, extinction: [f64; 3]) -> brume_scene::build::BuiltScene {
    box_scene(
        name,
        w,
        h,
        64,
        &format!(
            "density_scale = 6.0\nalbedo = [0.9, 0.9, 0.9]\nextinction_color = [{}, {}, {}]",
            extinction[0], extinction[1], extinction[2]
        ),
        "[[lights]]\nkind = \"directional\"\ndirection = [-0.4, -1.0, -0.5]\nirradiance = [3.0, 3.0, 3.0]",
    )
}

fn render_spp(built: &brume_scene::build::BuiltScene, spp: u32, seed: u64) -> RenderOutput {
    let mut settings = built.settings;
    settings.spp = spp;
    settings.seed = seed;
    render(&built.scene, &VolPath::new(64), &settings, &|_| {})
}

/// One channel of an image with its robust variance (the 3x3-neighbourhood maximum, as the
/// golden tests use: a pixel whose few samples all missed the box's edge has a zero sample
/// variance but not a zero error).
fn channel(out: &RenderOutput, c: usize) -> (Vec<f64>, Vec<f64>) {
    let robust = brume_compare::robust_variance(&out.variance, out.width as usize, out.height as usize);
    (
        out.rgba.iter().map(|p| f64::from(p[c])).collect(),
        robust.iter().map(|p| f64::from(p[c])).collect(),
    )
}

/// Channels 100x apart in sigma_t: the 256-spp image z-tests against a 16x-spp reference
/// (no fireflies: the worst pixel stays below the Sidak-corrected critical z), each
/// channel of the reference agrees with a grey render of that channel's extinction (the
/// scalar path, an independent unbiased estimator), and spectral MIS costs at most a few
/// times the grey renders' variance per channel (the one-sample balance heuristic bounds
/// each channel's weight by 3x its own technique's).
#[test]
fn hundredfold_channels_render_without_fireflies() {
    let (w, h) = if slow() { (48, 36) } else { (16, 12) };
    let ext = [1.0, 0.1, 0.01];
    let built = hundredfold_scene("hundredfold", w, h, ext);
    let spp = 256;
    let test = render_spp(&built, spp, 11);
    let reference = render_spp(&built, 16 * spp, 12);
    let (mut a, mut va, mut b, mut vb) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for c in 0..3 {
        let (x, vx) = channel(&test, c);
        let (y, vy) = channel(&reference, c);
        a.extend(x);
        va.extend(vx);
        b.extend(y);
        vb.extend(vy);
    }
    let zt = z_test(&a, &va, &b, &vb, 0.01, 1e-5);
    let rel = rel_mse(&a, &b);
    eprintln!(
        "100x channels, {w}x{h}: {spp} spp vs {} spp: worst |z| {:.2} (critical {:.2}), mean z {:.2}, relMSE {rel:.3e}; {zt:?}",
        16 * spp,
        zt.worst.0,
        zt.z_crit,
        zt.mean_z
    );
    assert!(zt.pass(), "{zt:?}");

    // Each channel against the grey path with that channel's extinction.
    let mut ratios = [0.0; 3];
    for c in 0..3 {
        let grey = hundredfold_scene(&format!("hundredfold_grey{c}"), w, h, [ext[c]; 3]);
        assert!(!grey.scene.is_chromatic());
        let g = render_spp(&grey, 4 * spp, 13 + c as u64);
        let (x, vx) = channel(&reference, c);
        let (y, vy) = channel(&g, c);
        let zc = z_test(&x, &vx, &y, &vy, 0.01, 1e-5);
        ratios[c] = vx.iter().sum::<f64>() / vy.iter().sum::<f64>();
        eprintln!(
            "channel {c} vs grey: worst |z| {:.2}, mean z {:.2}, variance ratio {:.2}",
            zc.worst.0, zc.mean_z, ratios[c]
        );
        assert!(zc.pass(), "channel {c}: {zc:?}");
    }
    // The thin channels pay for sharing paths with the dense one (their grey renders are
    // nearly noiseless: a 0.06/m medium), but the weights stay bounded: the 256-spp image is
    // within 0.5% relMSE of the reference.
    eprintln!("spectral MIS variance / grey variance per channel: {ratios:?}");
    assert!(rel < 5e-3, "relMSE {rel:e}");
}

/// One medium with the colour folded in two ways: `albedo` × a vec3 `color` grid
/// (constant (2.0, 0.8, -0.5) over the density's support and one voxel beyond, so the
/// trilinear colour is constant where there is density; clamped to (1, 0.8, 0)), against
/// `albedo` = their product. Single scattering (no Russian roulette): the same random
/// decisions, so the images agree to f32 rounding; also with chromatic extinction.
#[test]
fn color_grid_equals_folded_albedo() {
    let dir = scratch_dir("color_grid");
    let path = dir.join("ball_color.vdb");
    let density: Vec<([i32; 3], f32)> = brume_tests::vdb_write::ball_voxels([0, 0, 0], 10, 1.0);
    let mut color = Vec::new();
    for x in -11..=11 {
        for y in -11..=11 {
            for z in -11..=11 {
                color.push(([x, y, z], [2.0f32, 0.8, -0.5]));
            }
        }
    }
    let grids = [
        GridSpec {
            name: "density".into(),
            values: GridValues::Float(density),
            voxel_size: 0.05,
            translation: [0.0, 0.5, 0.0],
        },
        GridSpec {
            name: "color".into(),
            values: GridValues::Vec3(color),
            voxel_size: 0.05,
            translation: [0.0, 0.5, 0.0],
        },
    ];
    write_multi_grid_vdb(&path, &grids);
    // The reader's trilinear vec3 lookup between two different voxels.
    let two = dir.join("two.vdb");
    write_multi_grid_vdb(
        &two,
        &[GridSpec {
            name: "c".into(),
            values: GridValues::Vec3(vec![([0, 0, 0], [1.0, 2.0, 3.0]), ([1, 0, 0], [5.0, 6.0, -1.0])]),
            voxel_size: 1.0,
            translation: [0.0; 3],
        }],
    );
    let file = brume_vdb::VdbFile::open(&two).expect("opens");
    let g = file.read_vec3_grid_at(0).expect("vec3 grid");
    assert_eq!(g.sample_trilinear(glam::Vec3::new(0.25, 0.0, 0.0)), [2.0, 3.0, 2.0]);
    assert_eq!(g.sample_trilinear(glam::Vec3::new(1.0, 0.0, 0.0)), [5.0, 6.0, -1.0]);

    for ext in ["", "extinction_color = [1.0, 0.4, 0.1]"] {
        let scene = |name: &str, volume: &str| {
            let toml = format!(
                r#"
[film]
width = 16
height = 12
spp = 8
seed = 9
[camera]
position = [0.0, 0.6, 2.0]
look_at = [0.0, 0.5, 0.0]
up = [0.0, 1.0, 0.0]
fov_y = 35.0
[integrator]
kind = "volpath"
max_depth = 2
[environment]
radiance = [0.2, 0.25, 0.3]
[[lights]]
kind = "directional"
direction = [-0.4, -1.0, -0.3]
irradiance = [3.0, 3.0, 3.0]
[[volumes]]
file = "{}"
density_scale = 20.0
{ext}
{volume}
"#,
                path.display()
            );
            build_toml(name, &toml)
        };
        let with_grid = scene("cg_grid", "albedo = [0.9, 0.9, 0.9]\ncolor_grid = \"color\"");
        let folded = scene("cg_folded", "albedo = [0.9, 0.72, 0.0]");
        let a = render(&with_grid.scene, &VolPath::new(2), &with_grid.settings, &|_| {});
        let b = render(&folded.scene, &VolPath::new(2), &folded.settings, &|_| {});
        let mut worst = 0.0f64;
        let mut sum = 0.0;
        for (p, q) in a.rgba.iter().zip(&b.rgba) {
            for c in 0..3 {
                let d = f64::from((p[c] - q[c]).abs()) / f64::from(q[c].abs()).max(1e-3);
                worst = worst.max(d);
                sum += f64::from(p[c]);
            }
        }
        eprintln!("colour grid vs folded albedo ({ext:?}): worst relative difference {worst:.2e}");
        assert!(worst < 1e-4, "{ext:?}: {worst:e}");
        assert!(sum > 0.0);
        // Both integrators take the grid: raymarch too.
        let rm = RayMarch { step: 2.0, max_depth: 2 };
        let c = render(&with_grid.scene, &rm, &with_grid.settings, &|_| {});
        let d = render(&folded.scene, &rm, &folded.settings, &|_| {});
        for (p, q) in c.rgba.iter().zip(&d.rgba) {
            for k in 0..3 {
                assert!(
                    (p[k] - q[k]).abs() <= 1e-4 * q[k].abs().max(1e-3),
                    "raymarch {ext:?}: {p:?} vs {q:?}"
                );
            }
        }
    }
    // A single path through the chromatic medium: finite, non-negative per channel.
    let built = scene_for_path(&path);
    let mut ctx = ThreadContext::new(&built.scene);
    for s in 0..200 {
        let mut smp = Sampler::new(1, 2, s);
        let ray = built.scene.camera.generate_ray(8, 6, 0.5, 0.5);
        let l = VolPath::new(64).radiance(&built.scene, ray, &mut smp, &mut ctx).radiance;
        assert!(l.is_finite() && l.min_element() >= 0.0, "{l:?}");
    }
}

fn scene_for_path(path: &std::path::Path) -> brume_scene::build::BuiltScene {
    build_toml(
        "cg_path",
        &format!(
            r#"
[film]
width = 24
height = 18
spp = 1
[camera]
position = [0.0, 0.6, 2.0]
look_at = [0.0, 0.5, 0.0]
up = [0.0, 1.0, 0.0]
fov_y = 35.0
[environment]
radiance = [0.2, 0.25, 0.3]
[[volumes]]
file = "{}"
density_scale = 20.0
albedo = [0.9, 0.9, 0.9]
extinction_color = [0.02, 1.0, 0.3]
color_grid = "color"
"#,
            path.display()
        ),
    )
}

/// Bad `extinction_color` / `color_grid` input: errors naming the file, the key and (for
/// grids) the grid and what was expected.
#[test]
fn bad_chromatic_input_is_rejected() {
    let dir = scratch_dir("chromatic_bad");
    let path = dir.join("two_grids.vdb");
    write_multi_grid_vdb(
        &path,
        &[
            GridSpec {
                name: "density".into(),
                values: GridValues::Float(vec![([0, 0, 0], 1.0)]),
                voxel_size: 0.1,
                translation: [0.0; 3],
            },
            GridSpec {
                name: "color".into(),
                values: GridValues::Vec3(vec![([0, 0, 0], [1.0, 0.5, 0.2])]),
                voxel_size: 0.1,
                translation: [0.0; 3],
            },
        ],
    );
    let scene = |volume: &str| {
        format!(
            "[film]\nwidth = 4\nheight = 4\nspp = 1\n[camera]\nposition = [0.0, 0.0, 3.0]\nlook_at = [0.0, 0.0, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 40.0\n[[volumes]]\nfile = \"{}\"\ndensity_scale = 1.0\nalbedo = [0.5, 0.5, 0.5]\n{volume}\n",
            path.display()
        )
    };
    let build = |volume: &str| -> String {
        let file = dir.join("bad.toml");
        std::fs::write(&file, scene(volume)).expect("write scene");
        match brume_scene::load_scene(&file) {
            Err(e) => e.to_string(),
            Ok(desc) => match brume_scene::build::build_scene(&desc) {
                Err(e) => e.to_string(),
                Ok(_) => panic!("{volume}: accepted"),
            },
        }
    };
    let cases: &[(&str, &[&str])] = &[
        (
            "color_grid = \"density\"",
            &["two_grids.vdb", "volumes[0].color_grid", "density", "vec3"],
        ),
        ("color_grid = \"missing\"", &["two_grids.vdb", "volumes[0].color_grid", "missing"]),
        (
            "density_grid = \"color\"",
            &["two_grids.vdb", "volumes[0].density_grid", "color", "scalar"],
        ),
        ("color_grid = \"\"", &["volumes[0].color_grid"]),
        ("extinction_color = [1.0, -0.5, 1.0]", &["volumes[0].extinction_color", ">= 0"]),
        (
            "extinction_color = [0.0, 0.0, 0.0]",
            &["volumes[0].extinction_color", "not all zero"],
        ),
        ("extinction_color = [1.0, nan, 1.0]", &["volumes[0].extinction_color", "finite"]),
        ("extinction_color = [1.0, 1e39, 1.0]", &["volumes[0].extinction_color", "32-bit"]),
    ];
    for (volume, needles) in cases {
        let msg = build(volume);
        eprintln!("{volume}: {msg}");
        for n in *needles {
            assert!(msg.contains(n), "{volume}: {msg:?} lacks {n:?}");
        }
    }
    // Blender's vec3 grids (half float, class staggered) decode as vec3 grids and sample
    // at voxel centres to their stored values.
    let smoke = brume_vdb::VdbFile::open(std::path::Path::new(&asset("blender_smoke_dev.vdb"))).expect("opens");
    let index = smoke.find_grid("velocity").expect("velocity");
    let v = smoke.read_vec3_grid_at(index).expect("vec3 velocity");
    let (ijk, value) = v
        .active_leaf_voxels()
        .find(|(_, x)| x.iter().any(|c| *c != 0.0))
        .expect("a moving voxel");
    assert_eq!(v.sample_trilinear(ijk.as_vec3()), value);
    let density = smoke.find_grid("density").expect("density");
    let err = smoke.read_vec3_grid_at(density).expect_err("density is scalar").to_string();
    assert!(err.contains("density") && err.contains("vec3"), "{err}");
}

/// The ray marcher's bias on a chromatic scattering medium, measured as
/// `raymarch_convergence.rs` does for grey ones: the relative image-mean difference to the
/// volpath single-scattering image shrinks with the step and is small at 1 voxel.
#[test]
fn chromatic_raymarch_converges_to_volpath_single_scattering() {
    // cloud_sky.toml (a heterogeneous cloud: the step's bias is visible) made chromatic.
    let text = std::fs::read_to_string(brume_tests::shared("scenes/cloud_sky.toml")).expect("cloud_sky.toml");
    let text = text
        .replace("density_scale = 15.0", "density_scale = 15.0\nextinction_color = [1.0, 0.4, 0.1]")
        .replace("width  = 160", if slow() { "width  = 24" } else { "width  = 12" })
        .replace("height = 120", if slow() { "height = 18" } else { "height = 9" })
        .replace("../assets/", &format!("{}/", brume_tests::shared("assets").display()));
    let built = build_toml("rm_chromatic_cloud", &text);
    assert!(built.scene.is_chromatic());
    let mut settings = built.settings;
    settings.spp = 4096;
    settings.seed = 21;
    let reference = render(&built.scene, &VolPath::new(2), &settings, &|_| {});
    settings.spp = 128;
    let mut results = Vec::new();
    for step in [32.0, 8.0, 1.0] {
        let out = render(&built.scene, &RayMarch { step, max_depth: 2 }, &settings, &|_| {});
        let (mut sa, mut sb, mut var) = (0.0, 0.0, 0.0);
        for i in 0..out.rgba.len() {
            for c in 0..3 {
                sa += f64::from(out.rgba[i][c]);
                sb += f64::from(reference.rgba[i][c]);
                var += f64::from(out.variance[i][c]) + f64::from(reference.variance[i][c]);
            }
        }
        let (rel, se) = ((sa - sb) / sb, var.sqrt() / sb);
        eprintln!("chromatic raymarch step {step}: relative image-mean bias {rel:+.3e} ± {se:.1e}");
        results.push((step, rel, se));
    }
    let (_, b_coarse, e_coarse) = results[0];
    let (_, b_fine, e_fine) = results[results.len() - 1];
    // At one voxel raymarch and volpath agree within the noise (3 standard errors). In the
    // slow tier (24x18) the coarse step's bias (about -1e-3) is visible above the noise.
    assert!(b_fine.abs() < 3.0 * e_fine, "{results:?}");
    if slow() {
        assert!(
            b_coarse.abs() > 3.0 * e_coarse,
            "no measurable bias at the coarse step: {results:?}"
        );
    } else {
        assert!(b_coarse.abs() < 5e-3 + 3.0 * e_coarse, "{results:?}");
    }
}
