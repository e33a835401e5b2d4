//! Golden tests: every scene in `scenes/golden/` rendered by Brume and z-tested against its
//! Mitsuba 3 reference in `tests/golden/NAME.{exr,var.exr,json}` (made by
//! `tools/golden/regenerate.sh`), as `render_reference.rs` does for the shared scenes:
//! robust variance of our render + the reference's variance of the mean, Sidak-corrected
//! per-pixel z-test at family-wise 1% and the image-mean z-test (`ZTest::pass()`). A
//! failing render and its difference image are written to `target/golden-failures/`.

use std::path::PathBuf;

use brume_tests::{Reference, build_file, build_toml, compare_with_reference, read_reference, render_built, workspace_root};

/// Every golden scene and the spp of its Brume render (each ≲ 5 s on two cores; the
/// references have 16 × 1024 spp, 32–64 × more).
const SCENES: &[(&str, u32)] = &[
    ("cloud_floor_small", 256),
    ("suzanne_fog", 256),
    ("suzanne_smooth", 256),
    ("box_absorb_small", 512),
    ("affine_backscatter", 512),
    ("affine_euler", 256),
    ("ortho_box", 256),
    ("thinlens_gauss", 256),
    ("chromatic_smoke", 256),
    // v2 lights: an HDRI with a small sun (rotate_y = 40), and a spot + a sphere light.
    ("cloud_hdri_small", 256),
    ("fog_spot_sphere", 256),
    ("two_lobe_cloud", 256),
    // Blender's fire with the principled shader: a Cycles 3.4 reference (tools/blender/golden.sh),
    // tested by fire_floor_matches_cycles with Cycles' measured step bias.
    ("fire_floor", 256),
    // Motion blur (issue 14): the box at a uniform velocity, against Mitsuba's time average.
    ("moving_box", 512),
];

/// Tolerance of the image mean ratio (the z-test of the mean is the sharper check; this one
/// gives a readable message).
const MAX_RATIO_ERROR: f64 = 0.005;

fn scene(name: &str) -> PathBuf {
    workspace_root().join("scenes").join("golden").join(format!("{name}.toml"))
}

fn reference(name: &str) -> Reference {
    read_reference(&workspace_root().join("tests").join("golden").join(name))
}

fn spp(name: &str) -> u32 {
    SCENES.iter().find(|(n, _)| *n == name).map(|(_, s)| *s).expect("a scene of SCENES")
}

fn golden(name: &str) {
    let t = std::time::Instant::now();
    let built = build_file(&scene(name));
    let out = render_built(&built, Some(spp(name)));
    let cmp = compare_with_reference(name, &out, &reference(name));
    eprintln!(
        "{name}: {} spp in {:.2} s: {:?}, mean ratio {}",
        spp(name),
        t.elapsed().as_secs_f64(),
        cmp.z_test,
        cmp.mean_ratio
    );
    assert!(
        cmp.z_test.pass(),
        "{name}: z-test failed (images in target/golden-failures/): {:?}",
        cmp.z_test
    );
    assert!(
        (cmp.mean_ratio - 1.0).abs() < MAX_RATIO_ERROR,
        "{name}: mean ratio {}",
        cmp.mean_ratio
    );
}

#[test]
fn cloud_floor_small_matches_mitsuba() {
    golden("cloud_floor_small");
}

#[test]
fn suzanne_fog_matches_mitsuba() {
    golden("suzanne_fog");
}

/// Suzanne with her smooth vertex normals. Brume orients a surface by its geometric normal and
/// shades with the shading normal; Mitsuba's `twosided` + `diffuse` use the shading frame for
/// both, so where the view is above the geometric but below the shading hemisphere (Suzanne's
/// eyes) the two differ: Brume is 10–40% brighter on ~10 pixels (4,096 spp: 10 failures,
/// max z 17, image-mean z 5.5). With flat normals (`suzanne_fog`) they agree.
#[test]
fn suzanne_smooth_matches_mitsuba() {
    golden("suzanne_smooth");
}

#[test]
fn box_absorb_small_matches_mitsuba() {
    golden("box_absorb_small");
}

#[test]
fn affine_backscatter_matches_mitsuba() {
    golden("affine_backscatter");
}

/// A volume and a mesh under non-uniform scales and Euler rotations (issue 13).
#[test]
fn affine_euler_matches_mitsuba() {
    golden("affine_euler");
}

/// An orthographic camera (issue 13).
#[test]
fn ortho_box_matches_mitsuba() {
    golden("ortho_box");
}

/// A thin lens with Mitsuba's Gaussian pixel filter (issue 13).
#[test]
fn thinlens_gauss_matches_mitsuba() {
    golden("thinlens_gauss");
}

/// Negative controls of the issue-13 scenes: the Euler angles applied in the wrong order,
/// an orthographic view 4% too tall, and a pinhole instead of the thin lens must all fail.
#[test]
fn golden_comparison_rejects_wrong_transforms_and_cameras() {
    let euler = "rotate = [25.0, 40.0, -15.0]";
    let text = std::fs::read_to_string(scene("affine_euler")).expect("read scene");
    assert_eq!(text.matches(euler).count(), 1, "affine_euler: one volume rotation");
    let built = modified("affine_euler", euler, "rotate = [-15.0, 40.0, 25.0]");
    let out = render_built(&built, Some(spp("affine_euler")));
    let cmp = compare_with_reference("affine_euler_zyx", &out, &reference("affine_euler"));
    assert!(!cmp.z_test.pass(), "Z-Y-X instead of X-Y-Z went unnoticed: {cmp:?}");

    let built = modified("ortho_box", "height   = 2.4", "height   = 2.5");
    let out = render_built(&built, Some(spp("ortho_box")));
    let cmp = compare_with_reference("ortho_box_taller", &out, &reference("ortho_box"));
    assert!(!cmp.z_test.pass(), "a 4% taller orthographic view went unnoticed: {cmp:?}");

    let built = modified("thinlens_gauss", "aperture_radius = 0.25", "aperture_radius = 0.0");
    let out = render_built(&built, Some(spp("thinlens_gauss")));
    let cmp = compare_with_reference("thinlens_gauss_pinhole", &out, &reference("thinlens_gauss"));
    assert!(!cmp.z_test.pass(), "a pinhole instead of the thin lens went unnoticed: {cmp:?}");
}

/// Chromatic extinction (`extinction_color = [0.3, 0.6, 1.0]`, albedo < 1, sun and sky)
/// against Mitsuba 3's volpathmis (spectral MIS) with an RGB sigma_t grid. The reference
/// has 16 x 256 spp (16x this test's).
#[test]
fn chromatic_smoke_matches_mitsuba() {
    golden("chromatic_smoke");
    // Negative control: 10% less extinction in one channel must not pass.
    let built = modified(
        "chromatic_smoke",
        "extinction_color = [0.3, 0.6, 1.0]",
        "extinction_color = [0.3, 0.6, 0.9]",
    );
    let out = render_built(&built, Some(spp("chromatic_smoke")));
    let cmp = compare_with_reference("chromatic_smoke_blue_off_by_10pc", &out, &reference("chromatic_smoke"));
    assert!(
        !cmp.z_test.pass(),
        "a 10% error in one channel's extinction went unnoticed: {cmp:?}"
    );
}

/// cloud.vdb lit only by an equirectangular map with a small bright sun, rotated about +Y
/// (Mitsuba's `envmap`, the map resampled to its row convention by the exporter).
#[test]
fn cloud_hdri_small_matches_mitsuba() {
    golden("cloud_hdri_small");
}

/// Fog over a floor under a spot (Mitsuba's falloff) and a sphere light (a sphere shape with
/// an area emitter and a black BSDF in Mitsuba), seen through a thin lens with a Gaussian
/// pixel filter (`thinlens` and `gaussian` in Mitsuba).
#[test]
fn fog_spot_sphere_matches_mitsuba() {
    golden("fog_spot_sphere");
}

/// A two-lobe phase function (`phase = { kind = "two_lobe" }`) against Mitsuba's `blendphase`
/// of two `hg` (reference: `CHUNKS=16 SPP_PER_CHUNK=256 tools/golden/regenerate.sh two_lobe_cloud`,
/// 4,096 spp, 16× the test's samples).
#[test]
fn two_lobe_cloud_matches_mitsuba() {
    golden("two_lobe_cloud");
}

/// Negative control of the two-lobe comparison: the lobes' weights swapped (0.3 instead of
/// 0.7 on the forward lobe, Mitsuba's opposite `blendphase` convention) must fail.
#[test]
fn two_lobe_cloud_rejects_swapped_weights() {
    let built = modified("two_lobe_cloud", "weight = 0.7", "weight = 0.3");
    let out = render_built(&built, Some(spp("two_lobe_cloud")));
    let cmp = compare_with_reference("two_lobe_cloud_weights_swapped", &out, &reference("two_lobe_cloud"));
    eprintln!("two_lobe_cloud, weights swapped: {:?}", cmp.z_test);
    assert!(!cmp.z_test.pass(), "swapped lobe weights went unnoticed: {cmp:?}");
}

/// A scene added to `scenes/golden/` must get a reference and a test here.
#[test]
fn every_golden_scene_has_a_reference_and_a_test() {
    let dir = workspace_root().join("scenes").join("golden");
    let mut found: Vec<String> = std::fs::read_dir(&dir)
        .expect("scenes/golden")
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter_map(|f| f.strip_suffix(".toml").map(str::to_owned))
        .collect();
    found.sort();
    let mut listed: Vec<String> = SCENES.iter().map(|(n, _)| (*n).to_owned()).collect();
    listed.sort();
    assert_eq!(found, listed, "scenes/golden/*.toml and golden.rs's SCENES differ");
    for name in &found {
        for ext in ["exr", "var.exr", "json"] {
            let p = workspace_root().join("tests").join("golden").join(format!("{name}.{ext}"));
            assert!(p.is_file(), "{} missing: run tools/golden/regenerate.sh {name}", p.display());
        }
    }
}

/// Loads a golden scene with one line replaced (asset paths made absolute, since the
/// modified copy is written elsewhere).
fn modified(name: &str, from: &str, to: &str) -> brume_scene::build::BuiltScene {
    let text = std::fs::read_to_string(scene(name)).expect("read scene");
    assert!(text.contains(from), "{name}: no `{from}`");
    let assets = workspace_root().join("scenes").join("assets");
    let text = text.replace(from, to).replace("../assets/", &format!("{}/", assets.display()));
    build_toml(&format!("{name}_modified"), &text)
}

/// Negative controls: the same comparison must reject a 2% error in the density scale of
/// the small absorber, and the wrong sign of the phase function's asymmetry.
#[test]
fn golden_comparison_rejects_wrong_renders() {
    let built = modified("box_absorb_small", "density_scale = 3.0", "density_scale = 3.06");
    let out = render_built(&built, Some(spp("box_absorb_small")));
    let cmp = compare_with_reference("box_absorb_small_off_by_2pc", &out, &reference("box_absorb_small"));
    assert!(!cmp.z_test.pass(), "a 2% density error went unnoticed: {cmp:?}");

    let built = modified("affine_backscatter", "anisotropy    = -0.5", "anisotropy    = 0.5");
    let out = render_built(&built, Some(spp("affine_backscatter")));
    let cmp = compare_with_reference("affine_backscatter_g_flipped", &out, &reference("affine_backscatter"));
    assert!(!cmp.z_test.pass(), "g = +0.5 instead of -0.5 went unnoticed: {cmp:?}");
}

/// Negative controls of the v2 golden scenes: the map turned the other way (rotate_y = -40)
/// and a narrower spot beam (beam_width 15 -> 10) must fail their comparisons.
#[test]
fn v2_golden_comparison_rejects_wrong_renders() {
    let sky = workspace_root().join("scenes").join("golden").join("sky_sun.exr");
    let text = std::fs::read_to_string(scene("cloud_hdri_small"))
        .expect("read scene")
        .replace("map      = \"sky_sun.exr\"\n", "")
        .replace("rotate_y = 40.0", &format!("rotate_y = -40.0\nmap = \"{}\"", sky.display()))
        .replace(
            "../assets/",
            &format!("{}/", workspace_root().join("scenes").join("assets").display()),
        );
    let built = build_toml("cloud_hdri_small_rotated", &text);
    let out = render_built(&built, Some(spp("cloud_hdri_small")));
    let cmp = compare_with_reference("cloud_hdri_small_rotated", &out, &reference("cloud_hdri_small"));
    assert!(!cmp.z_test.pass(), "the map turned the other way went unnoticed: {cmp:?}");

    let built = modified("fog_spot_sphere", "beam_width   = 15.0", "beam_width   = 10.0");
    let out = render_built(&built, Some(spp("fog_spot_sphere")));
    let cmp = compare_with_reference("fog_spot_sphere_narrow_beam", &out, &reference("fog_spot_sphere"));
    assert!(!cmp.z_test.pass(), "a narrower spot beam went unnoticed: {cmp:?}");
}

// ----------------------------------------------------------------------------- Cycles references

/// Loads and builds a golden scene, or returns `None` with a loud message when this Brume
/// does not know one of `v2_keys` yet (the principled shader of issue 12 and the animation of
/// issue 14 land in other branches): the load error must say the key is unknown. Any other
/// error fails the test.
fn build_or_skip_unknown_key(name: &str, v2_keys: &[&str]) -> Option<brume_scene::build::BuiltScene> {
    load_or_skip(name, &scene(name), v2_keys)
}

/// [`build_or_skip_unknown_key`] for the scene file at `path`.
fn load_or_skip(name: &str, path: &std::path::Path, v2_keys: &[&str]) -> Option<brume_scene::build::BuiltScene> {
    match brume_scene::load_scene(path) {
        Ok(desc) => Some(brume_scene::build::build_scene(&desc).unwrap_or_else(|e| panic!("{e}"))),
        Err(e) => {
            let msg = e.to_string();
            let unknown = msg.contains("unknown field") || msg.contains("unknown key") || msg.contains("unknown variant");
            let key = v2_keys
                .iter()
                .find(|k| msg.contains(&format!("`{k}`")) || msg.contains(&format!("'{k}'")));
            let Some(key) = key.filter(|_| unknown) else {
                panic!("{name}: {msg}")
            };
            eprintln!(
                "\n{bar}\n!!! SKIPPED {name}: this Brume does not know the v2 key `{key}` yet:\n!!! {msg}\n\
                 !!! The Cycles comparison runs once the principled shader (issue 12) and animation (issue 14) are merged.\n{bar}\n",
                bar = "!".repeat(100)
            );
            None
        }
    }
}

/// A Cycles reference's JSON (`tests/golden/NAME.json`), with the step bias that
/// `tools/blender/step_bias.py` measured.
fn reference_json(name: &str) -> serde_json::Value {
    let path = workspace_root().join("tests").join("golden").join(format!("{name}.json"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The number at `keys` inside a JSON value, panicking with the key path.
fn json_f64(v: &serde_json::Value, keys: &[&str]) -> f64 {
    let mut x = v;
    for k in keys {
        x = &x[*k];
    }
    x.as_f64().unwrap_or_else(|| panic!("reference json: no number at {keys:?}"))
}

/// The outcome of [`compare_with_cycles`].
#[derive(Debug)]
struct CyclesComparison {
    /// Per-pixel z-test with the bias floor (and the image-mean z, which `pass()` also reads;
    /// here the image mean has its own test, [`CyclesComparison::mean_ok`]).
    z_test: brume_tests::stats::ZTest,
    /// mean(Brume) / mean(Cycles) per channel.
    ratio: [f64; 3],
    /// Allowed |ratio - 1| per channel: Cycles' bias bound + 4 standard errors of the ratio.
    ratio_tolerance: [f64; 3],
}

impl CyclesComparison {
    fn mean_ok(&self) -> bool {
        (0..3).all(|c| (self.ratio[c] - 1.0).abs() <= self.ratio_tolerance[c])
    }

    fn pass(&self) -> bool {
        self.z_test.n > 0 && self.z_test.z_crit.is_finite() && self.z_test.failures == 0 && self.mean_ok()
    }
}

/// Brume against a Cycles 3.4 reference, which is biased by its ray-marching step: per pixel
/// the z-test of `compare_with_reference` with the measured per-pixel bias bound
/// (`NAME.bias.exr`) added in quadrature to the reference's standard deviation and a small
/// relative floor (a bias of that size passes, a larger difference must be noise); the image
/// mean per channel within the image-level bias bound plus 4 standard errors (both images'
/// variances of the mean).
fn compare_with_cycles(name: &str, out: &brume_render::RenderOutput, r: &Reference, tol: &CyclesTolerance) -> CyclesComparison {
    let (bias, pixel_floor) = (tol.mean_bias, tol.pixel_floor);
    assert_eq!((out.width as usize, out.height as usize), r.size, "{name}: sizes differ");
    let robust = brume_compare::robust_variance(&out.variance, out.width as usize, out.height as usize);
    let (mut a, mut va, mut b, mut vb) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut sum_a, mut sum_b, mut var_a, mut var_b) = ([0.0f64; 3], [0.0f64; 3], [0.0f64; 3], [0.0f64; 3]);
    for i in 0..out.rgba.len() {
        for c in 0..3 {
            a.push(f64::from(out.rgba[i][c]));
            va.push(f64::from(robust[i][c]));
            b.push(f64::from(r.mean[i][c]));
            vb.push(f64::from(r.var[i][c]) + f64::from(tol.pixel_bias[i][c]).powi(2));
            sum_a[c] += f64::from(out.rgba[i][c]);
            sum_b[c] += f64::from(r.mean[i][c]);
            var_a[c] += f64::from(out.variance[i][c]);
            var_b[c] += f64::from(r.var[i][c]);
        }
    }
    let z_test = brume_tests::stats::z_test(&a, &va, &b, &vb, 0.01, pixel_floor);
    let ratio = std::array::from_fn(|c| sum_a[c] / sum_b[c]);
    let ratio_tolerance = std::array::from_fn(|c| bias[c] + 4.0 * (var_a[c] / sum_a[c].powi(2) + var_b[c] / sum_b[c].powi(2)).sqrt());
    let cmp = CyclesComparison {
        z_test,
        ratio,
        ratio_tolerance,
    };
    eprintln!("{name} vs Cycles (relative floor {pixel_floor:.2e}, per-pixel bias from NAME.bias.exr): {cmp:?}");
    if !cmp.pass() {
        let dir = brume_tests::write_failure(name, out, &r.mean);
        eprintln!("{name}: failure images in {}", dir.display());
    }
    cmp
}

/// The relative floor of every pixel's standard deviation against a Cycles reference: its
/// measured image-level bias bound (|b| + 3 se, the largest channel) times this, for the bias
/// varying over the image; the per-pixel bias itself is `NAME.bias.exr`, |I(2R) - I(R)| + 3 se
/// of the paired renders at step rates 2R and R, which bounds the bias at R for any
/// convergence order >= 1 (tools/blender/README.md).
const CYCLES_PIXEL_BIAS_FACTOR: f64 = 3.0;

/// Blender's Mantaflow fire (`blender_smoke_dev.vdb`) with the principled shader, blackbody
/// emission from `temperature`, over the floor (issue 12), against Cycles 3.4
/// (`tools/blender/golden.sh fire_floor`: 16 x 128 spp at step rate 0.1, its step bias
/// measured from paired renders at rates 0.2, 0.4 and 0.8 and stated in fire_floor.json).
#[test]
fn fire_floor_matches_cycles() {
    cycles_golden("fire_floor", &["shader"]);
}

/// What a Cycles reference allows for its step bias (tools/blender/step_bias.py).
struct CyclesTolerance {
    /// Relative bias bound of the image mean, per channel.
    mean_bias: [f64; 3],
    /// Relative floor of every pixel's standard deviation.
    pixel_floor: f64,
    /// Per-pixel absolute bias bound (`NAME.bias.exr`).
    pixel_bias: Vec<[f32; 3]>,
}

/// The [`CyclesTolerance`] of a Cycles reference, from its JSON and `NAME.bias.exr`.
fn cycles_tolerance(name: &str) -> CyclesTolerance {
    let info = reference_json(name);
    let fit = &info["cycles_step_bias"]["fit"];
    let mean_bias: [f64; 3] = std::array::from_fn(|c| json_f64(&fit[c], &["bias_rel_bound"]));
    let pixel_floor = CYCLES_PIXEL_BIAS_FACTOR * json_f64(&info, &["cycles_step_bias", "bias_rel_bound_max"]);
    let path = workspace_root().join("tests").join("golden").join(format!("{name}.bias.exr"));
    let img = brume_exr::read_exr(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let pixel_bias = img.rgb().unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    CyclesTolerance {
        mean_bias,
        pixel_floor,
        pixel_bias,
    }
}

/// A golden scene against its Cycles reference, skipped loudly while this Brume lacks one of
/// `v2_keys` ([`build_or_skip_unknown_key`]).
fn cycles_golden(name: &str, v2_keys: &[&str]) {
    let Some(built) = build_or_skip_unknown_key(name, v2_keys) else {
        return;
    };
    let tol = cycles_tolerance(name);
    let t = std::time::Instant::now();
    let out = render_built(&built, Some(spp(name)));
    let cmp = compare_with_cycles(name, &out, &reference(name), &tol);
    eprintln!("{name}: {} spp in {:.2} s", spp(name), t.elapsed().as_secs_f64());
    assert!(cmp.mean_ok(), "{name}: image mean per channel off Cycles' beyond its bias: {cmp:?}");
    assert!(
        cmp.pass(),
        "{name}: per-pixel z-test against Cycles failed (images in target/golden-failures/): {cmp:?}"
    );
}

/// Negative control of the Cycles comparison: the fire 3% hotter (temperature 1030 instead of
/// 1000: ~12% more blackbody emission) must fail it.
#[test]
fn fire_floor_comparison_rejects_a_hotter_fire() {
    let name = "fire_floor";
    let from = "temperature         = 1000.0";
    let text = std::fs::read_to_string(scene(name)).expect("read scene");
    assert_eq!(text.matches(from).count(), 1, "{name}: one `{from}`");
    let assets = workspace_root().join("scenes").join("assets");
    let text = text
        .replace(from, "temperature         = 1030.0")
        .replace("../assets/", &format!("{}/", assets.display()));
    let path = brume_tests::scratch_dir("scenes").join("fire_floor_hotter.toml");
    std::fs::write(&path, text).expect("write scene");
    let Some(built) = load_or_skip("fire_floor_hotter", &path, &["shader"]) else {
        return;
    };
    let tol = cycles_tolerance(name);
    let out = render_built(&built, Some(spp(name)));
    let cmp = compare_with_cycles("fire_floor_hotter", &out, &reference(name), &tol);
    assert!(!cmp.pass(), "a 3% hotter fire went unnoticed: {cmp:?}");
}

/// Motion blur (issue 14): box.vdb moving at a uniform velocity (a half-float staggered
/// velocity grid, as Blender writes it), against the average of Mitsuba renders of the box
/// translated to stratified times in the shutter.
#[test]
fn moving_box_matches_mitsuba() {
    golden("moving_box");
}
