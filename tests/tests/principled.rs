//! Blender's Principled Volume (`shader = { kind = "principled", .. }`), as Cycles 3.4
//! evaluates it.
//!
//! - Closed form: a homogeneous principled absorber with a constant temperature, seen
//!   against black: per camera ray and channel `L = ∫ Le · exp(−σa,c ∫ density)`, with
//!   `Le = emission_strength · emission_color + tint · σ · mix(1, T⁴, intensity) · rgb(T)` and
//!   Blender's blackbody colour `rgb(T)` computed here, independently of the renderer, from
//!   Blender's coefficient tables (in f64). Where the density is 1 this is
//!   `Le / σa · (1 − exp(−σa · L))`; the quadrature along each traced ray also covers the
//!   medium's one-voxel border. Per-pixel z-tests (volpath), both integrators.
//! - The scattering/absorption split against the v1 model: a grey shader equals the v1
//!   volume with `albedo = color` bit for bit; a chromatic one equals the v1 volume with
//!   `extinction_color = k`, `albedo = c / k` bit for bit; a constant colour grid with an
//!   absorption colour (channel ratios looked up per point) agrees with the same colour
//!   folded into `color` (z-test).
//! - Bad input: missing grids, wrong grid types, a vec3 grid as density, negative or NaN
//!   temperatures (key: error; voxels: counted, warned, treated as 0 K), `shader` with v1
//!   keys: each message names the file, the key and what was expected.
//!
//! Statistical tolerance: Sidak-corrected per-value z-tests at family-wise 1% plus the
//! image-mean z-test (`ZTest::pass`), fixed seeds.

use brume_render::{RayMarch, Sampler, VolPath, render};
use brume_tests::stats::z_test;
use brume_tests::vdb_write::{GridSpec, GridValues, write_multi_grid_vdb};
use brume_tests::{build_toml, density_integral, scratch_dir};

/// Blender's blackbody fit (Cycles `svm_math_blackbody_color_rec709`, coefficients from
/// `intern/cycles/kernel/tables.h`), evaluated in f64.
fn blender_blackbody(t: f64) -> [f64; 3] {
    const R: [[f64; 3]; 7] = [
        [1619.19106, -2.05010916e-3, 5.02995757],
        [2488.45471, -1.11330907e-3, 3.22621544],
        [3341.43193, -4.86551192e-4, 1.76486769],
        [4094.61742, -1.27446582e-4, 0.725731635],
        [4670.28036, 2.91258199e-5, 0.126703442],
        [4595.09185, 2.87495649e-5, 0.150345020],
        [3787.17450, 9.35907826e-6, 0.399075871],
    ];
    const G: [[f64; 3]; 7] = [
        [-488.999748, 6.04330754e-4, -7.55807526e-2],
        [-755.994277, 3.16730098e-4, 0.478306139],
        [-1023.63977, 1.20223470e-4, 0.936662319],
        [-1265.71316, 4.87340896e-6, 1.27054498],
        [-1425.29332, -4.01150431e-5, 1.43972784],
        [-1175.54822, -2.16378048e-5, 1.30408023],
        [-500.799571, -4.59832026e-6, 1.09098763],
    ];
    const B: [[f64; 4]; 7] = [
        [5.96945309e-11, -4.85742887e-8, -9.70622247e-5, -4.07936148e-3],
        [2.40430366e-11, 5.55021075e-8, -1.98503712e-4, 2.89312858e-2],
        [-1.40949732e-11, 1.89878968e-7, -3.56632824e-4, 9.10767778e-2],
        [-3.61460868e-11, 2.84822009e-7, -4.93211319e-4, 0.156723440],
        [-1.97075738e-11, 1.75359352e-7, -2.50542825e-4, -2.22783266e-2],
        [-1.61997957e-13, -1.64216008e-8, 3.86216271e-4, -0.738077418],
        [6.72650283e-13, -2.73078809e-8, 4.24098264e-4, -0.752335691],
    ];
    if t >= 12000.0 {
        return [0.8262954810464208, 0.9945080501520986, 1.566307710274283];
    }
    if t < 800.0 {
        return [5.413294490189271, -0.20319390035873933, -0.0822535242887164];
    }
    let bounds = [965.0, 1167.0, 1449.0, 1902.0, 3315.0, 6365.0];
    let i = bounds.iter().filter(|b| t >= **b).count();
    let (r, g, b) = (R[i], G[i], B[i]);
    [
        r[0] / t + r[1] * t + r[2],
        g[0] / t + g[1] * t + g[2],
        ((b[0] * t + b[1]) * t + b[2]) * t + b[3],
    ]
}

/// A 0.1 m cube of 10³ voxels of density 1 (index 0..=9, world [0, 0.9] + voxel offsets)
/// with a constant vec3 `color` grid over 14³ voxels, a float `temperature` grid with some
/// negative and NaN voxels and an extra vec3 grid; returns its path.
fn cube_file(name: &str) -> std::path::PathBuf {
    let dir = scratch_dir("principled");
    let path = dir.join(format!("{name}_cube.vdb"));
    let mut density = Vec::new();
    let mut temperature = Vec::new();
    for x in 0..10 {
        for y in 0..10 {
            for z in 0..10 {
                density.push(([x, y, z], 1.0f32));
                let t = match (x, y, z) {
                    (0, 0, 0) | (9, 9, 9) => -0.5,
                    (0, 9, 0) => f32::NAN,
                    _ => 1.0,
                };
                temperature.push(([x, y, z], t));
            }
        }
    }
    let mut color = Vec::new();
    for x in -2..12 {
        for y in -2..12 {
            for z in -2..12 {
                color.push(([x, y, z], [0.9f32, 0.5, 0.2]));
            }
        }
    }
    let grid = |name: &str, values: GridValues| GridSpec {
        name: name.into(),
        values,
        voxel_size: 0.1,
        translation: [-0.45, 0.05, -0.45],
    };
    write_multi_grid_vdb(
        &path,
        &[
            grid("density", GridValues::Float(density)),
            grid("color", GridValues::Vec3(color)),
            grid("temperature", GridValues::Float(temperature)),
        ],
    );
    path
}

fn scene_toml(file: &std::path::Path, w: u32, h: u32, spp: u32, extra: &str, volume: &str) -> String {
    format!(
        r#"
[film]
width = {w}
height = {h}
spp = {spp}
seed = 3

[camera]
position = [0.0, 0.5, 1.6]
look_at = [0.0, 0.5, 0.0]
up = [0.0, 1.0, 0.0]
fov_y = 40.0

{extra}

[[volumes]]
file = "{}"
{volume}
"#,
        file.display()
    )
}

/// Per pixel and channel, the mean over the pixel's traced camera rays of
/// `∫ le_c · exp(−k_c ∫₀ᵗ density) dt` over the medium's bounds (composite Simpson's rule on
/// 200 pieces; the optical depth to each node by the exact density integral).
fn emitter_expectation(built: &brume_scene::build::BuiltScene, le: [f64; 3], k: [f64; 3], spp: u32) -> Vec<[f64; 3]> {
    let scene = &built.scene;
    let medium = &scene.media[0];
    let (w, h) = (built.settings.width, built.settings.height);
    let mut out = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let mut e = [0.0; 3];
            for s in 0..spp {
                let mut smp = Sampler::with_kind(built.settings.seed, u64::from(y * w + x), u64::from(s), built.settings.sampler);
                let ray = scene.camera.sample_ray(x, y, &mut smp);
                let Some(lr) = medium.intersect(&ray, f64::INFINITY) else {
                    continue;
                };
                let n = 200;
                let dt = (lr.t_max - lr.t_min) / n as f64;
                let (mut tau, mut t0) = (0.0, lr.t_min);
                let f = |tau: f64, c: usize| le[c] * (-k[c] * tau).exp();
                for _ in 0..n {
                    let tm = t0 + 0.5 * dt;
                    let t1 = t0 + dt;
                    let tau_m = tau + density_integral(medium, &ray, t0, tm);
                    let tau_1 = tau_m + density_integral(medium, &ray, tm, t1);
                    for c in 0..3 {
                        e[c] += dt / 6.0 * (f(tau, c) + 4.0 * f(tau_m, c) + f(tau_1, c)) / f64::from(spp);
                    }
                    (tau, t0) = (tau_1, t1);
                }
            }
            out.push(e);
        }
    }
    out
}

/// The closed form of a homogeneous principled absorber with a constant temperature and a
/// constant emission seen against black, per pixel and channel (volpath: z-test; raymarch:
/// exact for a homogeneous step, within a few per mille of it at the density's border).
#[test]
fn principled_absorber_with_blackbody_matches_closed_form() {
    let file = cube_file("t1");
    let (temperature, intensity, tint) = (1500.0f64, 0.8f64, [1.0f64, 0.9, 0.6]);
    let (strength, emission_color) = (0.3f64, [0.2f64, 0.4, 1.0]);
    let (density, absorption) = (3.0f64, [0.04f64, 0.25, 0.64]);
    let shader = format!(
        "shader = {{ kind = \"principled\", color = [0.0, 0.0, 0.0], density = {density}, absorption_color = {absorption:?}, \
         emission_strength = {strength}, emission_color = {emission_color:?}, blackbody_intensity = {intensity}, \
         blackbody_tint = {tint:?}, temperature = {temperature} }}"
    );
    let spp = 64;
    let built = build_toml("principled_absorber", &scene_toml(&file, 10, 8, spp, "", &shader));
    assert!(built.scene.is_chromatic(), "absorption colours differ per channel");
    // Blender's formulas, independently.
    let sigma = 5.670373e-8 * 1e-6 / std::f64::consts::PI;
    let power = sigma * (1.0 + intensity * (temperature.powi(4) - 1.0));
    let bb = blender_blackbody(temperature);
    let le: [f64; 3] = std::array::from_fn(|c| strength * emission_color[c] + tint[c] * power * bb[c]);
    let k: [f64; 3] = std::array::from_fn(|c| density * (1.0 - absorption[c].sqrt()).max(0.0));
    assert!(bb[2] < 0.0, "Blender's blue is negative at 1500 K: {bb:?}");
    eprintln!("Le {le:?} sigma_a {k:?} (blackbody colour {bb:?}, power {power:e})");
    let expect = emitter_expectation(&built, le, k, spp);
    let out = render(&built.scene, &VolPath::new(64), &built.settings, &|_| {});
    let (mut a, mut va, mut b) = (Vec::new(), Vec::new(), Vec::new());
    for (i, e) in expect.iter().enumerate() {
        for c in 0..3 {
            a.push(f64::from(out.rgba[i][c]));
            va.push(f64::from(out.variance[i][c]));
            b.push(e[c]);
        }
    }
    let zt = z_test(&a, &va, &b, &vec![0.0; b.len()], 0.01, 1e-6);
    eprintln!("principled absorber, volpath: {zt:?}");
    assert!(zt.pass(), "{zt:?}");
    // The centre pixel sees the closed form Le / sigma_a (1 - exp(-sigma_a L)) up to the
    // border's share: a sanity check of the expectation itself.
    // (Density 1 over 0.9 m plus a one-voxel ramp on each side; emission over 1.1 m.)
    let centre = expect[(4 * 10 + 5) as usize];
    for c in 0..3 {
        let slab = le[c] / k[c] * (1.0 - (-k[c] * 0.9).exp());
        assert!(
            slab <= centre[c] * 1.01 && centre[c] <= le[c] * 1.1 * 1.01,
            "channel {c}: {} vs slab {slab}",
            centre[c]
        );
    }
    // The ray marcher: its one sample per step is exact where the density is constant; the
    // border voxels make it biased by the step (a few per mille at 0.25 voxel).
    let rm = RayMarch { step: 0.25, max_depth: 1 };
    let out = render(&built.scene, &rm, &built.settings, &|_| {});
    let mut worst = 0.0f64;
    for (i, e) in expect.iter().enumerate() {
        for c in 0..3 {
            let scale = e[c].abs().max(0.05 * le[c].abs() / k[c]);
            worst = worst.max((f64::from(out.rgba[i][c]) - e[c]).abs() / scale);
        }
    }
    eprintln!("principled absorber, raymarch at 0.25 voxel: worst relative error {worst:.2e}");
    assert!(worst < 0.02, "{worst}");
}

/// A temperature grid multiplies `temperature`; its negative and NaN voxels count as 0 K
/// (Cycles' `fmaxf`) and are counted in a warning; the emission bound covers every lookup.
#[test]
fn temperature_grid_scales_temperature_and_warns_on_bad_voxels() {
    let file = cube_file("t2");
    let shader = "shader = { kind = \"principled\", density = 0.5, blackbody_intensity = 1.0, temperature = 2000.0, temperature_grid = \"temperature\" }";
    let built = build_toml("principled_tgrid", &scene_toml(&file, 4, 4, 1, "", shader));
    let warnings = built.warnings.join("\n");
    eprintln!("{warnings}");
    assert!(warnings.contains("cube.vdb") && warnings.contains("\"temperature\""), "{warnings}");
    assert!(
        warnings.contains("1 non-finite voxels") && warnings.contains("2 negative voxels"),
        "{warnings}"
    );
    assert!(warnings.contains("0 K"), "{warnings}");
    let m = &built.scene.media[0];
    assert!(m.emits());
    let mut acc = m.emission_accessor().expect("an emitting medium has an emission accessor");
    let sigma = 5.670373e-8 * 1e-6 / std::f64::consts::PI;
    let bb = blender_blackbody(2000.0);
    // Inside (temperature grid 1): T = 2000 K.
    let le = m.emission_at(&mut acc, glam::Vec3::new(5.0, 5.0, 5.0));
    for c in 0..3 {
        let expect = sigma * 2000f64.powi(4) * bb[c];
        assert!(
            (f64::from(le[c]) - expect).abs() <= 1e-4 * expect.abs() + 1e-9,
            "{c}: {le:?} vs {expect}"
        );
    }
    // At a negative and at the NaN voxel: 0 K, below the cutoff: nothing.
    assert_eq!(m.emission_at(&mut acc, glam::Vec3::ZERO), glam::Vec3::ZERO);
    assert_eq!(m.emission_at(&mut acc, glam::Vec3::new(0.0, 9.0, 0.0)), glam::Vec3::ZERO);
    // The bound of a box holds every lookup inside it (and the centre box emits).
    let lo = glam::I64Vec3::new(2, 2, 2);
    let hi = glam::I64Vec3::new(6, 6, 6);
    let bound = m.emission_bound(lo, hi);
    assert!(bound.max_element() > 0.0);
    let mut rng = brume_tests::TestRng(7);
    for _ in 0..2000 {
        let p = glam::Vec3::new(rng.range(2.0, 6.0) as f32, rng.range(2.0, 6.0) as f32, rng.range(2.0, 6.0) as f32);
        let le = m.emission_at(&mut acc, p);
        assert!(le.abs().cmple(bound).all(), "{p:?}: {le:?} > {bound:?}");
    }
    // Far outside the temperature grid: no emission, a zero bound.
    let far = glam::I64Vec3::splat(40);
    assert_eq!(m.emission_bound(far, far + glam::I64Vec3::splat(8)), glam::Vec3::ZERO);
}

/// The scattering/absorption split against the v1 model: equal images, bit for bit.
#[test]
fn principled_equals_equivalent_v1_volume() {
    let file = cube_file("t3");
    let extra = "[environment]\nradiance = [0.3, 0.35, 0.4]\n[[lights]]\nkind = \"directional\"\ndirection = [-0.4, -1.0, -0.3]\nirradiance = [3.0, 3.0, 3.0]";
    let pair = |name: &str, shader: &str, v1: &str| {
        let a = build_toml(&format!("{name}_shader"), &scene_toml(&file, 12, 9, 8, extra, shader));
        let b = build_toml(&format!("{name}_v1"), &scene_toml(&file, 12, 9, 8, extra, v1));
        assert_eq!(a.scene.is_chromatic(), b.scene.is_chromatic(), "{name}");
        for integrator in [
            &VolPath::new(8) as &dyn brume_render::Integrator,
            &RayMarch { step: 1.0, max_depth: 2 },
        ] {
            let x = render(&a.scene, integrator, &a.settings, &|_| {});
            let y = render(&b.scene, integrator, &b.settings, &|_| {});
            assert!(x.rgba.iter().any(|p| p[0] > 0.0), "{name}: black image");
            assert_eq!(x.rgba, y.rgba, "{name}: images differ");
        }
    };
    // Grey: absorption colour black, so sigma_t = density and the albedo is the colour.
    pair(
        "grey",
        "shader = { kind = \"principled\", density = 8.0, color = [0.7, 0.7, 0.7], anisotropy = 0.3 }",
        "density_scale = 8.0\nalbedo = [0.7, 0.7, 0.7]\nanisotropy = 0.3",
    );
    // Chromatic: k = c + (1 - c)(1 - sqrt(a)), albedo c / k.
    let (c, a) = ([0.9f32, 0.5, 0.2], [0.25f32, 0.09, 0.64]);
    // As the renderer computes them: the absorption factor in f32, k and c / k in f64.
    let k64: [f64; 3] = std::array::from_fn(|i| {
        let absorb = (1.0f32 - a[i].sqrt()).max(0.0);
        let c = f64::from(c[i]);
        c + (1.0 - c).max(0.0) * f64::from(absorb)
    });
    let k: [f32; 3] = k64.map(|k| k as f32);
    let albedo: [f32; 3] = std::array::from_fn(|i| (f64::from(c[i]) / k64[i]) as f32);
    pair(
        "chromatic",
        &format!("shader = {{ kind = \"principled\", density = 8.0, color = {c:?}, absorption_color = {a:?} }}"),
        &format!("density_scale = 8.0\nalbedo = {albedo:?}\nextinction_color = {k:?}"),
    );
    // A colour grid without absorption colour: the v1 colour grid times the albedo.
    pair(
        "color_grid",
        "shader = { kind = \"principled\", density = 8.0, color = [1.0, 1.0, 1.0], color_grid = \"color\" }",
        "density_scale = 8.0\nalbedo = [1.0, 1.0, 1.0]\ncolor_grid = \"color\"",
    );
}

/// A colour grid with an absorption colour makes the channel ratios vary per point; with a
/// grid that is constant over the density, the image must agree with the same colour
/// folded into `color` (z-test), for both integrators.
#[test]
fn principled_color_grid_with_absorption_agrees_with_folded_color() {
    let file = cube_file("t4");
    let extra = "[environment]\nradiance = [0.3, 0.35, 0.4]\n[[lights]]\nkind = \"directional\"\ndirection = [-0.4, -1.0, -0.3]\nirradiance = [3.0, 3.0, 3.0]";
    let grid = "shader = { kind = \"principled\", density = 10.0, color = [1.0, 0.8, 0.5], color_grid = \"color\", absorption_color = [0.1, 0.3, 0.6] }";
    let folded = "shader = { kind = \"principled\", density = 10.0, color = [0.9, 0.4, 0.1], absorption_color = [0.1, 0.3, 0.6] }";
    let a = build_toml("principled_cg_abs", &scene_toml(&file, 10, 8, 64, extra, grid));
    let b = build_toml("principled_cg_folded", &scene_toml(&file, 10, 8, 256, extra, folded));
    assert!(a.scene.is_chromatic() && b.scene.is_chromatic());
    let x = render(&a.scene, &VolPath::new(16), &a.settings, &|_| {});
    let y = render(&b.scene, &VolPath::new(16), &b.settings, &|_| {});
    let flat = |o: &brume_render::RenderOutput| -> (Vec<f64>, Vec<f64>) {
        let v = o.rgba.iter().flat_map(|p| [p[0], p[1], p[2]].map(f64::from)).collect();
        let var = o.variance.iter().flat_map(|p| [p[0], p[1], p[2]].map(f64::from)).collect();
        (v, var)
    };
    let ((xa, xv), (ya, yv)) = (flat(&x), flat(&y));
    let zt = z_test(&xa, &xv, &ya, &yv, 0.01, 1e-6);
    eprintln!("colour grid with absorption vs folded colour: {zt:?}");
    assert!(zt.pass(), "{zt:?}");
    let rm = RayMarch { step: 1.0, max_depth: 2 };
    let settings = brume_render::RenderSettings { spp: 16, ..a.settings };
    let x = render(&a.scene, &rm, &settings, &|_| {});
    let y = render(&b.scene, &rm, &settings, &|_| {});
    let ((xa, xv), (ya, yv)) = (flat(&x), flat(&y));
    let zt = z_test(&xa, &xv, &ya, &yv, 0.01, 1e-4);
    eprintln!("raymarch: {zt:?}");
    assert!(zt.pass(), "{zt:?}");
}

/// Bad principled input: each an error naming the file, the key and what was expected.
#[test]
fn bad_principled_input_is_rejected() {
    let file = cube_file("t5");
    let dir = scratch_dir("principled_bad");
    let build = |volume: &str| -> String {
        let path = dir.join("bad.toml");
        std::fs::write(&path, scene_toml(&file, 4, 4, 1, "", volume)).expect("write scene");
        match brume_scene::load_scene(&path) {
            Err(e) => e.to_string(),
            Ok(desc) => match brume_scene::build::build_scene(&desc) {
                Err(e) => e.to_string(),
                Ok(_) => panic!("{volume}: accepted"),
            },
        }
    };
    let sh = |keys: &str| format!("shader = {{ kind = \"principled\"{keys} }}");
    let cases: Vec<(String, Vec<&str>)> = vec![
        (
            sh(", density_grid = \"smoke\""),
            vec!["cube.vdb", "volumes[0].shader.density_grid", "smoke"],
        ),
        (
            sh(", temperature_grid = \"heat\", blackbody_intensity = 1.0"),
            vec!["cube.vdb", "volumes[0].shader.temperature_grid", "heat"],
        ),
        (
            sh(", color_grid = \"tint\""),
            vec!["cube.vdb", "volumes[0].shader.color_grid", "tint"],
        ),
        (
            sh(", density_grid = \"color\""),
            vec!["cube.vdb", "volumes[0].shader.density_grid", "color", "scalar"],
        ),
        (
            sh(", temperature_grid = \"color\""),
            vec!["cube.vdb", "volumes[0].shader.temperature_grid", "color", "scalar"],
        ),
        (
            sh(", color_grid = \"density\""),
            vec!["cube.vdb", "volumes[0].shader.color_grid", "density", "vec3"],
        ),
        (
            sh(", temperature = -300.0"),
            vec!["volumes[0].shader.temperature", "kelvin", ">= 0"],
        ),
        (sh(", temperature = nan"), vec!["volumes[0].shader.temperature", "finite"]),
        (sh(", density = -1.0"), vec!["volumes[0].shader.density", ">= 0"]),
        (sh(", color = [0.5, -0.1, 0.5]"), vec!["volumes[0].shader.color", ">= 0"]),
        (sh(", anisotropy = 1.0"), vec!["volumes[0].shader.anisotropy", "between -1 and 1"]),
        (
            sh(", blackbody_intensity = inf"),
            vec!["volumes[0].shader.blackbody_intensity", "finite"],
        ),
        (sh(", temperatur = 5.0"), vec!["temperatur", "unknown field"]),
        (
            "shader = { kind = \"glass\" }".to_owned(),
            vec!["volumes[0].shader.kind", "principled"],
        ),
        (
            "shader = { density = 1.0 }".to_owned(),
            vec!["volumes[0].shader.kind", "principled"],
        ),
    ];
    let v1: [(&str, &str); 10] = [
        ("density_grid", "density_grid = \"density\""),
        ("density_scale", "density_scale = 1.0"),
        ("albedo", "albedo = [0.5, 0.5, 0.5]"),
        ("anisotropy", "anisotropy = 0.2"),
        ("phase", "phase = { kind = \"hg\", g = 0.2 }"),
        ("emission_grid", "emission_grid = \"temperature\""),
        ("emission_scale", "emission_scale = 2.0"),
        ("emission_color", "emission_color = [1.0, 0.5, 0.1]"),
        ("extinction_color", "extinction_color = [1.0, 0.5, 0.1]"),
        ("color_grid", "color_grid = \"color\""),
    ];
    let mut all = cases;
    for (name, line) in v1 {
        all.push((format!("{}\n{line}", sh("")), vec![name, "shader", "bad.toml"]));
    }
    for (volume, needles) in &all {
        let msg = build(volume);
        eprintln!("{volume}: {msg}");
        for n in needles {
            assert!(msg.contains(n), "{volume}: {msg:?} lacks {n:?}");
        }
    }
    // The v1 key is named as a key path.
    let msg = build(&format!("{}\ndensity_scale = 1.0", sh("")));
    assert!(msg.contains("volumes[0].density_scale"), "{msg}");
}

/// Only the grids the shader names are decoded; defaults are Blender's.
#[test]
fn principled_decodes_only_named_grids_and_defaults_are_blenders() {
    let file = cube_file("t6");
    let built = build_toml(
        "principled_defaults",
        &scene_toml(&file, 4, 4, 1, "", "shader = { kind = \"principled\" }"),
    );
    assert_eq!(built.grids.grids_decoded, 1, "{:?}", built.grids);
    let m = &built.scene.media[0];
    // Blender's defaults: colour 0.5, density 1, no absorption colour: sigma_t = density,
    // albedo 0.5, no emission (strength 0, blackbody intensity 0).
    assert_eq!(m.albedo(), glam::Vec3::splat(0.5));
    assert!(!m.is_chromatic() && !m.emits());
    let mut acc = m.accessor();
    assert_eq!(m.sigma_t(&mut acc, glam::Vec3::splat(5.0)), 1.0);
    let built = build_toml(
        "principled_three",
        &scene_toml(
            &file,
            4,
            4,
            1,
            "",
            "shader = { kind = \"principled\", color_grid = \"color\", blackbody_intensity = 1.0, temperature_grid = \"temperature\" }",
        ),
    );
    assert_eq!(built.grids.grids_decoded, 3, "{:?}", built.grids);
}

/// A colour grid that steps from 0 to 1 half-way across a dense cube, with an absorption
/// colour: `k` is 0.05–0.16 on one side and 1 on the other. The majorant is bounded per
/// cell from the colour values its lookups reach (low where the colour is 0), never below
/// the extinction at any point (random points, also with the colour grid on another
/// voxel size), and the emission seen directly through the medium (max depth 1, no lights)
/// matches the closed form `∫ Le · exp(−∫ σt,c)` per pixel (z-test).
#[test]
fn color_grid_majorant_is_bounded_per_cell_and_unbiased() {
    use glam::DVec3;
    let dir = scratch_dir("principled");
    let write = |name: &str, color_voxel: f64, color_translation: [f64; 3], step_x: i32| {
        let path = dir.join(name);
        let mut density = Vec::new();
        for x in 0..20 {
            for y in 0..20 {
                for z in 0..20 {
                    density.push(([x, y, z], 1.0f32));
                }
            }
        }
        let n = (1.0 / color_voxel).round() as i32;
        let mut color = Vec::new();
        for x in -2..n + 2 {
            for y in -2..n + 2 {
                for z in -2..n + 2 {
                    let c = if x >= step_x { 1.0f32 } else { 0.0 };
                    color.push(([x, y, z], [c; 3]));
                }
            }
        }
        let spec = |name: &str, values: GridValues, voxel_size: f64, translation: [f64; 3]| GridSpec {
            name: name.into(),
            values,
            voxel_size,
            translation,
        };
        write_multi_grid_vdb(
            &path,
            &[
                spec("density", GridValues::Float(density), 0.05, [-0.475, 0.025, -0.475]),
                spec("color", GridValues::Vec3(color), color_voxel, color_translation),
            ],
        );
        path
    };
    let (density, absorption) = (100.0f64, [0.9f64, 0.8, 0.7]);
    let shader = format!(
        "shader = {{ kind = \"principled\", density = {density}, color = [1.0, 1.0, 1.0], color_grid = \"color\", \
         absorption_color = {absorption:?}, emission_strength = 1.0, emission_color = [1.0, 1.0, 1.0] }}"
    );
    let same = write("step_same.vdb", 0.05, [-0.475, 0.025, -0.475], 10);
    let coarse = write("step_coarse.vdb", 0.1, [-0.43, 0.07, -0.41], 5);
    let (w, h, spp) = (12, 10, 64);
    for (name, file) in [("principled_step_same", &same), ("principled_step_coarse", &coarse)] {
        let built = build_toml(name, &scene_toml(file, w, h, spp, "", &shader));
        let medium = &built.scene.media[0];
        let majorant = medium.majorant();
        // Conservative: every lookup's largest channel is below its cell's majorant.
        let mut acc = medium.accessor();
        let mut rng = brume_tests::TestRng(0x5eed_c01);
        let mut worst = 0.0f64;
        for _ in 0..100_000 {
            let p = DVec3::new(rng.range(-1.5, 21.5), rng.range(-1.5, 21.5), rng.range(-1.5, 21.5));
            let s = medium.sigma_t_rgb(&mut acc, p.as_vec3()).max_element();
            let m = majorant.sigma_at(p);
            assert!(s <= m, "{name}: sigma_t {s} above the majorant {m} at {p}");
            worst = worst.max(f64::from(s / m.max(1e-30)));
        }
        // Tight: the majorant follows the colour, cell by cell.
        let (low, high) = (
            majorant.sigma_at(DVec3::new(3.0, 10.0, 10.0)),
            majorant.sigma_at(DVec3::new(16.0, 10.0, 10.0)),
        );
        eprintln!("{name}: majorant {low} where the colour is 0, {high} where it is 1; largest sigma_t / majorant {worst:.4}");
        assert!(high >= 100.0 && low <= 0.2 * high, "{name}: {low} vs {high}");
    }
    // Hostile: a colour grid of 1 mm voxels with two voxels 4,000 voxels apart, so each
    // cell's box covers ~10^8 colour voxels of its stored region: the scan budget runs out
    // and the cells take the grid-wide bound (still conservative, the build bounded).
    let hostile = dir.join("step_hostile.vdb");
    let density_voxels: Vec<_> = (0..20)
        .flat_map(|x| (0..20).flat_map(move |y| (0..20).map(move |z| ([x, y, z], 1.0f32))))
        .collect();
    write_multi_grid_vdb(
        &hostile,
        &[
            GridSpec {
                name: "density".into(),
                values: GridValues::Float(density_voxels),
                voxel_size: 0.05,
                translation: [-0.475, 0.025, -0.475],
            },
            GridSpec {
                name: "color".into(),
                values: GridValues::Vec3(vec![([-500, -500, -500], [0.0; 3]), ([3500, 3500, 3500], [1.0; 3])]),
                voxel_size: 0.001,
                translation: [0.0, 0.0, 0.0],
            },
        ],
    );
    let built = build_toml("principled_step_hostile", &scene_toml(&hostile, w, h, spp, "", &shader));
    let medium = &built.scene.media[0];
    let (low, high) = (
        medium.majorant().sigma_at(DVec3::new(3.0, 10.0, 10.0)),
        medium.majorant().sigma_at(DVec3::new(16.0, 10.0, 10.0)),
    );
    assert!(
        low >= 100.0 && high >= 100.0,
        "budget exhausted: the grid-wide bound ({low}, {high})"
    );
    // Unbiased: the emission seen directly, against the closed form (same voxel sizes; the
    // colour is 0 below index x = 9, 1 from 10, a linear ramp between).
    // 256 spp: at 64 a pixel's rare large emission samples (a skewed estimate) put one pixel
    // beyond the Bonferroni bound for 2 of 6 seeds with independent samples and 3 of 6 with
    // Sobol ones; at 256 none of 6 under either (worst z 2.1-3.0 Sobol, 2.8-4.0 independent).
    let spp = 256;
    let built = build_toml("principled_step_same", &scene_toml(&same, w, h, spp, "", &shader));
    let medium = &built.scene.media[0];
    let grid = medium.density();
    let a: [f64; 3] = absorption.map(|x| (1.0 - x.sqrt()).max(0.0));
    let sigma = |p: glam::Vec3| -> [f64; 3] {
        let d = f64::from(grid.sample_trilinear(p).max(0.0));
        let c = (f64::from(p.x) - 9.0).clamp(0.0, 1.0);
        std::array::from_fn(|ch| density * d * (c + (1.0 - c).max(0.0) * a[ch]))
    };
    let scene = &built.scene;
    let mut expect = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let mut e = [0.0f64; 3];
            for s in 0..spp {
                let mut smp = Sampler::with_kind(built.settings.seed, u64::from(y * w + x), u64::from(s), built.settings.sampler);
                let ray = scene.camera.sample_ray(x, y, &mut smp);
                let Some(lr) = medium.intersect(&ray, f64::INFINITY) else {
                    continue;
                };
                // Pieces between voxel planes (where the integrand's derivative jumps), each
                // split in 8 for Simpson's rule on sigma and on the emission integral.
                let mut breaks = vec![lr.t_min, lr.t_max];
                for axis in 0..3 {
                    let (o, d) = (lr.o[axis], lr.d[axis]);
                    if d != 0.0 {
                        let (pa, pb) = (o + d * lr.t_min, o + d * lr.t_max);
                        for k in pa.min(pb).ceil() as i64..=pa.max(pb).floor() as i64 {
                            let t = (k as f64 - o) / d;
                            if t > lr.t_min && t < lr.t_max {
                                breaks.push(t);
                            }
                        }
                    }
                }
                breaks.sort_by(f64::total_cmp);
                let mut tau = [0.0f64; 3];
                for piece in breaks.windows(2) {
                    let n = 8;
                    let dt = (piece[1] - piece[0]) / f64::from(n);
                    for i in 0..n {
                        let t0 = piece[0] + dt * f64::from(i);
                        let (s0, sm, s1) = (sigma(lr.at(t0)), sigma(lr.at(t0 + 0.5 * dt)), sigma(lr.at(t0 + dt)));
                        for c in 0..3 {
                            let tau_m = tau[c] + dt / 24.0 * (5.0 * s0[c] + 8.0 * sm[c] - s1[c]);
                            let tau_1 = tau[c] + dt / 6.0 * (s0[c] + 4.0 * sm[c] + s1[c]);
                            let f = |t: f64| (-t).exp();
                            e[c] += dt / 6.0 * (f(tau[c]) + 4.0 * f(tau_m) + f(tau_1)) / f64::from(spp);
                            tau[c] = tau_1;
                        }
                    }
                }
            }
            expect.push(e);
        }
    }
    let out = render(&built.scene, &VolPath::new(1), &built.settings, &|_| {});
    let (mut got, mut var, mut want) = (Vec::new(), Vec::new(), Vec::new());
    for (i, e) in expect.iter().enumerate() {
        for c in 0..3 {
            got.push(f64::from(out.rgba[i][c]));
            var.push(f64::from(out.variance[i][c]));
            want.push(e[c]);
        }
    }
    let zt = z_test(&got, &var, &want, &vec![0.0; want.len()], 0.01, 1e-6);
    eprintln!("colour step, emission through the medium against the closed form: {zt:?}");
    assert!(zt.pass(), "{zt:?}");
}
