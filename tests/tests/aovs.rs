//! AOVs (`film.aovs`, issue 15) against closed forms: the depth and normal of a known
//! plane, the box absorber's transmittance exp(-σL) per pixel and its first-collision depth
//! distribution, albedo, Suzanne's normals; and the beauty image unchanged by asking for them.

use brume_render::{Aov, AovSet, RenderControls, RenderOutput, VolPath, render, render_with};
use brume_scene::build::BuiltScene;
use brume_tests::{asset, build_toml, density_integral};
use glam::DVec3;

fn all_aovs() -> AovSet {
    AovSet::of(&Aov::ALL)
}

fn render_aovs(built: &BuiltScene, aovs: AovSet) -> RenderOutput {
    let controls = RenderControls {
        aovs,
        ..RenderControls::default()
    };
    render_with(
        &built.scene,
        &VolPath::new(built.integrator.max_depth),
        &built.settings,
        &controls,
        &|_| {},
    )
}

fn plane(out: &RenderOutput, name: &str) -> Vec<f32> {
    out.aovs.channel(name).unwrap_or_else(|| panic!("no channel {name}")).to_vec()
}

/// An orthographic camera 3 m above the floor looking straight down: every sample's depth
/// is 3, its normal +Y, its albedo the floor's colour, its transmittance 1.
#[test]
fn depth_normal_albedo_of_a_known_plane() {
    let built = build_toml(
        "aov_plane",
        &format!(
            r#"
[film]
width = 16
height = 12
spp = 4
aovs = ["depth", "normal", "albedo", "transmittance", "emission"]
[camera]
kind = "orthographic"
height = 2.0
position = [0.3, 3.0, 0.2]
look_at = [0.3, 0.0, 0.2]
up = [0.0, 0.0, -1.0]
[environment]
radiance = [0.5, 0.5, 0.5]
[[meshes]]
file = "{floor}"
material = {{ base_color = [0.3, 0.5, 0.7] }}
"#,
            floor = asset("floor.gltf")
        ),
    );
    let out = render_aovs(&built, all_aovs());
    let n = (out.width * out.height) as usize;
    let (depth, nx, ny, nz) = (
        plane(&out, "depth.Z"),
        plane(&out, "normal.X"),
        plane(&out, "normal.Y"),
        plane(&out, "normal.Z"),
    );
    for i in 0..n {
        assert!((depth[i] - 3.0).abs() < 1e-5, "pixel {i}: depth {}", depth[i]);
        let normal = DVec3::new(f64::from(nx[i]), f64::from(ny[i]), f64::from(nz[i]));
        assert!((normal - DVec3::Y).length() < 1e-5, "pixel {i}: normal {normal}");
        for (c, want) in [("albedo.R", 0.3), ("albedo.G", 0.5), ("albedo.B", 0.7)] {
            let got = plane(&out, c)[i];
            assert!((got - want).abs() < 1e-6, "pixel {i}: {c} {got}");
        }
        for c in ["transmittance.R", "transmittance.G", "transmittance.B"] {
            assert_eq!(plane(&out, c)[i], 1.0, "pixel {i}: {c}");
        }
        assert_eq!(plane(&out, "emission.G")[i], 0.0);
    }
    // The contract's channel names, in its order (variance is the film's).
    let names: Vec<&str> = out.aovs.channels.iter().map(|(n, _)| *n).collect();
    assert_eq!(
        names,
        [
            "depth.Z",
            "normal.X",
            "normal.Y",
            "normal.Z",
            "albedo.R",
            "albedo.G",
            "albedo.B",
            "transmittance.R",
            "transmittance.G",
            "transmittance.B",
            "emission.R",
            "emission.G",
            "emission.B"
        ]
    );
}

/// box.vdb (density 1 on [-0.5, 0.5] x [0, 1] x [-0.5, 0.5]) seen orthographically along -Z
/// from z = 3, density scale `K`, albedo (0.2, 0.4, 0.6), lit by nothing.
const K: f64 = 2.0;

fn box_scene(spp: u32) -> BuiltScene {
    // One file per spp: tests running at once must not rewrite each other's scene.
    build_toml(
        &format!("aov_box_{spp}"),
        &format!(
            r#"
[film]
width = 32
height = 24
spp = {spp}
seed = 3
[camera]
kind = "orthographic"
height = 1.6
position = [0.0, 0.5, 3.0]
look_at = [0.0, 0.5, 0.0]
up = [0.0, 1.0, 0.0]
[environment]
radiance = [1.0, 1.0, 1.0]
[[volumes]]
file = "{boxvdb}"
density_scale = {K}
albedo = [0.2, 0.4, 0.6]
"#,
            boxvdb = asset("box.vdb")
        ),
    )
}

/// Pixel size of `box_scene`: a film 1.6 m high over 24 rows.
const PIXEL: f64 = 1.6 / 24.0;

/// The ray through the centre of pixel (x, y) of `box_scene` (32 x 24 pixels).
fn box_ray(x: u32, y: u32) -> brume_render::Ray {
    let px = (f64::from(x) + 0.5 - 16.0) * PIXEL;
    let py = 0.5 + (12.0 - (f64::from(y) + 0.5)) * PIXEL;
    brume_render::Ray {
        o: DVec3::new(px, py, 3.0),
        d: DVec3::NEG_Z,
    }
}

/// Pixels whose whole footprint crosses the box's flat interior (1/64 m voxels: the
/// trilinear ramp at the faces is half a voxel wide).
fn interior_pixels() -> Vec<(u32, u32)> {
    let mut v = Vec::new();
    for y in 0..24 {
        for x in 0..32 {
            let r = box_ray(x, y);
            let half = 0.5 * PIXEL;
            if r.o.x.abs() + half < 0.49 && r.o.y - half > 0.01 && r.o.y + half < 0.99 {
                v.push((x, y));
            }
        }
    }
    v
}

/// Exact first-collision statistics along a ray: (probability of a collision, mean and
/// variance of its distance given one), by fine quadrature of the trilinear density.
fn collision_moments(built: &BuiltScene, ray: &brume_render::Ray) -> (f64, f64, f64) {
    let medium = &built.scene.media[0];
    let grid = medium.density();
    let lr = medium.intersect(ray, f64::INFINITY).expect("ray meets the box");
    // 128 steps a voxel: the midpoint rule's O(dt²) error is far below the tolerances.
    let steps = 8192;
    let dt = (lr.t_max - lr.t_min) / f64::from(steps);
    let (mut tau, mut p, mut m1, mut m2) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for i in 0..steps {
        let t = lr.t_min + (f64::from(i) + 0.5) * dt;
        let sigma = K * f64::from(grid.sample_trilinear(lr.at(t)).max(0.0));
        // Density of the first collision at t: sigma(t) exp(-tau(t)), tau at the midpoint.
        let f = sigma * (-(tau + 0.5 * sigma * dt)).exp() * dt;
        p += f;
        m1 += f * t;
        m2 += f * t * t;
        tau += sigma * dt;
    }
    let mean = m1 / p;
    (p, mean, m2 / p - mean * mean)
}

/// transmittance.R/G/B has mean exp(-σ ∫ density) per pixel; the first-collision depth's
/// mean over the interior pixels equals its closed form; albedo = (1 - T) · albedo.
///
/// The transmittance is a Monte Carlo estimate, not exact, even where the density is flat:
/// residual ratio tracking is exact only in majorant cells whose minorant equals the
/// density, and every camera ray crosses the front and back cells (8 voxels) that hold the
/// faces z = ±0.5, whose minorant is 0 (the ramp and the empty voxels beyond the face are in
/// the cell); rays within a cell of the side faces cross only such cells. There the control
/// is 0, the residual is the majorant (= σ where the density is flat) and a tentative
/// collision in the flat part zeroes the estimate: close to a binary (delta-tracking)
/// estimator. It lies in [0, 1] (the roulette doubles only estimates below 0.2), so its
/// variance is at most T (1 − T): per pixel |T̂ − T| is judged against that bound, and the
/// mean deviation over the interior pixels (all with the same T) by a t-test on their own
/// scatter.
#[test]
fn box_transmittance_depth_and_albedo_match_closed_forms() {
    let spp = 64;
    let built = box_scene(spp);
    let out = render_aovs(&built, all_aovs());
    let w = out.width as usize;
    let tr = plane(&out, "transmittance.G");
    let depth = plane(&out, "depth.Z");
    let albedo = [plane(&out, "albedo.R"), plane(&out, "albedo.G"), plane(&out, "albedo.B")];
    let pixels = interior_pixels();
    assert!(pixels.len() > 150, "{} interior pixels", pixels.len());
    let (mut sum_dev, mut sum_var) = (0.0f64, 0.0f64);
    let mut closed_form = 0.0f64;
    let mut tr_dev = Vec::with_capacity(pixels.len());
    for &(x, y) in &pixels {
        let i = y as usize * w + x as usize;
        let ray = box_ray(x, y);
        let expected_t = (-K * density_integral(&built.scene.media[0], &ray, 0.0, f64::INFINITY)).exp();
        // An estimator in [0, 1] with mean T has variance at most T (1 - T).
        let dev = f64::from(tr[i]) - expected_t;
        let bound = (expected_t * (1.0 - expected_t) / f64::from(spp)).sqrt();
        assert!(
            dev.abs() < 5.0 * bound,
            "pixel ({x}, {y}): transmittance {} expected {expected_t} (sd at most {bound:.4})",
            tr[i]
        );
        assert!(
            (expected_t - (-K).exp()).abs() < 1e-9,
            "pixel ({x}, {y}): flat interior expected, T = {expected_t}"
        );
        for c in ["transmittance.R", "transmittance.B"] {
            assert_eq!(plane(&out, c)[i], tr[i], "pixel ({x}, {y}): a grey medium's {c}");
        }
        tr_dev.push(dev);
        // Depth: the pixel's mean over its samples that collided (about spp (1 - T) of them).
        let (p, mean, var) = collision_moments(&built, &ray);
        assert!(
            (p - (1.0 - expected_t)).abs() < 1e-3,
            "quadrature: P = {p} vs 1 - T = {}",
            1.0 - expected_t
        );
        let n_coll = f64::from(spp) * p;
        sum_dev += f64::from(depth[i]) - mean;
        sum_var += var / n_coll;
        // Homogeneous closed form: t_in + 1/σ - L e^{-σL} / (1 - e^{-σL}), L = 1, t_in = 2.5.
        closed_form = 2.5 + 1.0 / K - (-K).exp() / (1.0 - (-K).exp());
        assert!(
            (mean - closed_form).abs() < 1.0 / 64.0,
            "quadrature mean {mean} vs closed form {closed_form}"
        );
        // Albedo: a sample that collided gives the medium's albedo, one that escaped 0.
        for (c, a) in [0.2f64, 0.4, 0.6].into_iter().enumerate() {
            let sd = a * (p * (1.0 - p) / f64::from(spp)).sqrt();
            let got = f64::from(albedo[c][i]);
            assert!(
                (got - a * p).abs() < 5.0 * sd + 1e-6,
                "pixel ({x}, {y}): albedo[{c}] {got} vs {}",
                a * p
            );
        }
    }
    // Every interior pixel has the same T: the mean deviation against its own scatter.
    let n = tr_dev.len() as f64;
    let mean_dev = tr_dev.iter().sum::<f64>() / n;
    let var = tr_dev.iter().map(|d| (d - mean_dev).powi(2)).sum::<f64>() / (n - 1.0);
    let t_stat = mean_dev / (var / n).sqrt();
    let binary = (-K).exp() * (1.0 - (-K).exp()) / f64::from(spp);
    eprintln!(
        "box transmittance: mean deviation {mean_dev:.2e}, t = {t_stat:.2}; per-pixel variance {var:.2e} ({:.2} of a binary estimator's)",
        var / binary
    );
    assert!(t_stat.abs() < 4.0, "transmittance: mean deviation {mean_dev}, t = {t_stat}");
    // The control variate works where the minorant is the density: the scatter is well below
    // delta tracking's (a binary estimate would give T (1 - T) / spp).
    assert!(var < 0.6 * binary, "transmittance variance {var} vs a binary estimator's {binary}");
    let z = sum_dev / sum_var.sqrt();
    eprintln!(
        "box depth: mean deviation {:.2e} over {} pixels, z = {z:.2}; closed form {closed_form:.5}",
        sum_dev / pixels.len() as f64,
        pixels.len()
    );
    assert!(z.abs() < 4.0, "first-collision depth: z = {z}");
    // Where no sample met anything the depth is +infinity (the corners miss the box).
    assert_eq!(depth[0], f32::INFINITY);
}

/// Suzanne alone in front of a perspective camera: where every sample hits her, the mean
/// shading normal is (nearly) unit and faces the camera.
#[test]
fn suzanne_normals_are_unit_and_face_the_camera() {
    let built = build_toml(
        "aov_suzanne",
        &format!(
            r#"
[film]
width = 64
height = 48
spp = 8
[camera]
position = [0.0, 1.6, 5.5]
look_at = [0.0, 0.9, 0.0]
up = [0.0, 1.0, 0.0]
fov_y = 20.0
[environment]
radiance = [0.5, 0.5, 0.5]
[[meshes]]
file = "{suzanne}"
transform = {{ translate = [0.0, 0.99, 0.0] }}
"#,
            suzanne = asset("suzanne.glb")
        ),
    );
    let out = render_aovs(&built, AovSet::of(&[Aov::Normal, Aov::Depth]));
    let (nx, ny, nz) = (plane(&out, "normal.X"), plane(&out, "normal.Y"), plane(&out, "normal.Z"));
    let camera = DVec3::new(0.0, 1.6, 5.5);
    let target = DVec3::new(0.0, 0.9, 0.0);
    let (mut covered, mut facing, mut sum_len) = (0usize, 0usize, 0.0f64);
    for (i, px) in out.rgba.iter().enumerate() {
        let n = DVec3::new(f64::from(nx[i]), f64::from(ny[i]), f64::from(nz[i]));
        if px[3] < 1.0 {
            // Some sample missed: no full coverage (and no normal at all where none hit).
            continue;
        }
        covered += 1;
        let len = n.length();
        assert!(len <= 1.0 + 1e-5 && len > 0.3, "pixel {i}: |n| = {len}");
        sum_len += len;
        if n.dot((camera - target).normalize()) > 0.0 {
            facing += 1;
        }
    }
    assert!(covered > 300, "only {covered} pixels covered by Suzanne");
    let mean_len = sum_len / covered as f64;
    eprintln!("suzanne: {covered} covered pixels, {facing} facing the camera, mean |n| {mean_len:.4}");
    assert!(mean_len > 0.97, "mean |n| = {mean_len}");
    assert!(
        facing as f64 >= 0.97 * covered as f64,
        "{facing} of {covered} normals face the camera"
    );
    // No hit, no normal.
    assert_eq!([nx[0], ny[0], nz[0]], [0.0, 0.0, 0.0]);
}

/// Asking for AOVs leaves the beauty, alpha and variance bit-identical (the AOVs have their
/// own random streams), and without AOVs `render_with` is `render`.
#[test]
fn aovs_leave_the_beauty_bit_identical() {
    let built = box_scene(8);
    let integrator = VolPath::new(built.integrator.max_depth);
    let plain = render(&built.scene, &integrator, &built.settings, &|_| {});
    let with = render_aovs(&built, all_aovs());
    assert_eq!(plain.rgba, with.rgba);
    assert_eq!(plain.variance, with.variance);
    assert_eq!(plain.stats, with.stats);
    let none = render_aovs(&built, AovSet::NONE);
    assert!(none.aovs.channels.is_empty());
    assert_eq!(plain.rgba, none.rgba);
}

/// An emitting box: the emission AOV of an interior pixel is the closed form
/// Le (1 - e^{-σL}) / σ of a homogeneous emitter (ratio tracking, no lights, no scattering).
#[test]
fn emission_of_a_homogeneous_emitter() {
    let spp = 64;
    let built = build_toml(
        "aov_emitter",
        &format!(
            r#"
[film]
width = 32
height = 24
spp = {spp}
[camera]
kind = "orthographic"
height = 1.6
position = [0.0, 0.5, 3.0]
look_at = [0.0, 0.5, 0.0]
up = [0.0, 1.0, 0.0]
[[volumes]]
file = "{boxvdb}"
density_scale = {K}
albedo = [0.0, 0.0, 0.0]
emission_grid = "density"
emission_scale = 1.0
emission_color = [1.0, 0.5, 0.25]
"#,
            boxvdb = asset("box.vdb")
        ),
    );
    let out = render_aovs(&built, AovSet::of(&[Aov::Emission]));
    let w = out.width as usize;
    let em = plane(&out, "emission.R");
    let (mut dev, mut var, mut beauty_dev, mut n) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    for &(x, y) in &interior_pixels() {
        let i = y as usize * w + x as usize;
        // Le(x) = density(x): ∫ e^{-K τ} Le = (1 - e^{-K D}) / K with D = ∫ density.
        let d = density_integral(&built.scene.media[0], &box_ray(x, y), 0.0, f64::INFINITY);
        let expected = (1.0 - (-K * d).exp()) / K;
        // A sample's estimate is Le/σ at a first collision (probability 1 - T), else 0:
        // relative standard deviation sqrt(T / (1 - T)) per sample.
        let t = (-K * d).exp();
        let sd = (t / (1.0 - t) / f64::from(spp)).sqrt();
        let rel = f64::from(em[i]) / expected - 1.0;
        assert!(rel.abs() < 6.0 * sd, "pixel ({x}, {y}): emission {} vs {expected}", em[i]);
        dev += rel;
        var += sd * sd;
        // The beauty of a pure absorbing emitter is the same quantity.
        beauty_dev += f64::from(out.rgba[i][0]) / expected - 1.0;
        n += 1;
    }
    let (z, zb) = (dev / var.sqrt(), beauty_dev / var.sqrt());
    eprintln!("emission: z = {z:.2} over {n} pixels (beauty: z = {zb:.2})");
    assert!(z.abs() < 4.0, "emission: z = {z}");
    assert!(zb.abs() < 4.0, "beauty of the emitter: z = {zb}");
}
