//! Closed forms with surfaces: a sun on a diffuse floor, a point light over it, an
//! emissive quad seen directly, and the seed's compositing rule with a surface seen
//! through an absorbing, emitting medium.

use brume_render::integrators::{Integrator, ThreadContext};
use brume_render::{Sampler, VolPath};
use brume_tests::stats::z_test;
use brume_tests::{asset, build_toml, density_integral, render_built};
use glam::DVec3;

fn scene(name: &str, camera: &str, body: &str) -> brume_scene::build::BuiltScene {
    let toml = format!("[film]\nwidth = 48\nheight = 36\nspp = 8\nseed = 5\n\n{camera}\n\n{body}\n")
        .replace("FLOOR", &asset("floor.gltf"))
        .replace("EMITTER", &asset("emitter.gltf"))
        .replace("BOX", &asset("box.vdb"));
    build_toml(name, &toml)
}

const LOOK_DOWN: &str = r#"[camera]
position = [0.3, 2.0, 0.2]
look_at = [0.3, 0.0, 0.0]
up = [0.0, 0.0, -1.0]
fov_y = 50.0"#;

/// A sun at angle θ from the normal on a Lambertian floor: L = ρ E cos θ / π everywhere.
#[test]
fn sun_on_diffuse_floor() {
    let built = scene(
        "sun_floor",
        LOOK_DOWN,
        r#"
[integrator]
max_depth = 8

[[lights]]
kind = "directional"
direction = [0.6, -0.8, 0.0]
irradiance = [2.0, 3.0, 4.0]

[[meshes]]
file = "FLOOR"
"#,
    );
    assert_sun_on_floor(&render_built(&built, None).rgba);
}

/// Every pixel of a render of the floor under a sun of irradiance (2, 3, 4) at cos θ = 0.8
/// is ρ E cos θ / π (ρ = 0.5), and opaque.
fn assert_sun_on_floor(rgba: &[[f32; 4]]) {
    let cos = 0.8;
    for px in rgba {
        for (c, e) in [2.0, 3.0, 4.0].iter().enumerate() {
            let expect = 0.5 * e * cos / std::f64::consts::PI;
            assert!((f64::from(px[c]) - expect).abs() < 1e-5 * expect, "{px:?} vs {expect}");
        }
        assert_eq!(px[3], 1.0, "alpha of an opaque surface");
    }
}

/// Twenty suns of E/20 each (more lights than next-event estimation kept on the stack
/// once: it used to drop all but 16) give the one sun's closed form ρ E cos θ / π; with the
/// light chosen by its contribution every sample is exact.
#[test]
fn twenty_suns_sum_like_one() {
    let lights: String = (0..20)
        .map(|_| "[[lights]]\nkind = \"directional\"\ndirection = [0.6, -0.8, 0.0]\nirradiance = [0.1, 0.15, 0.2]\n\n")
        .collect();
    let built = scene(
        "twenty_suns",
        LOOK_DOWN,
        &format!("[integrator]\nmax_depth = 8\n\n{lights}[[meshes]]\nfile = \"FLOOR\"\n"),
    );
    assert_eq!(built.scene.lights.len(), 20);
    assert_sun_on_floor(&render_built(&built, None).rgba);
}

/// A point light of intensity I at height h over the floor: L = ρ I cos θ / (π r²) at each
/// floor point, ρ I / (π h²) directly below. The expectation of each pixel is the mean of
/// that closed form over the very camera rays the renderer traced, so the test is exact.
#[test]
fn point_light_over_floor() {
    let built = scene(
        "point_floor",
        LOOK_DOWN,
        r#"
[integrator]
max_depth = 2

[[lights]]
kind = "point"
position = [0.3, 1.5, 0.0]
intensity = [5.0, 5.0, 5.0]

[[meshes]]
file = "FLOOR"
"#,
    );
    let out = render_built(&built, None);
    let light = DVec3::new(0.3, 1.5, 0.0);
    let (w, h) = (out.width, out.height);
    let mut below_checked = false;
    for y in 0..h {
        for x in 0..w {
            let pixel = u64::from(y * w + x);
            let mut expect = 0.0;
            for s in 0..built.settings.spp {
                let mut smp = Sampler::with_kind(built.settings.seed, pixel, u64::from(s), built.settings.sampler);
                let ray = built.scene.camera.sample_ray(x, y, &mut smp);
                let t = -ray.o.y / ray.d.y;
                let p = ray.o + ray.d * t;
                let to = light - p;
                let r2 = to.length_squared();
                let cos = to.y / r2.sqrt();
                expect += 0.5 * 5.0 * cos / (std::f64::consts::PI * r2) / f64::from(built.settings.spp);
            }
            let v = f64::from(out.rgba[(y * w + x) as usize][1]);
            assert!((v - expect).abs() < 2e-5 * expect, "pixel ({x}, {y}): {v} vs {expect}");
            if x == w / 2 && y == h / 2 {
                // Close to the point below the light: ρ I / (π h²) to within the pixel's spread.
                let below = 0.5 * 5.0 / (std::f64::consts::PI * 1.5 * 1.5);
                assert!((v - below).abs() < 0.01 * below, "{v} vs {below}");
                below_checked = true;
            }
        }
    }
    assert!(below_checked);
}

/// An emissive quad seen directly shows its radiance (emissiveFactor × strength).
#[test]
fn emissive_quad_seen_directly() {
    let built = scene(
        "emitter_direct",
        r#"[camera]
position = [0.0, -1.0, 0.0]
look_at = [0.0, 0.0, 0.0]
up = [0.0, 0.0, 1.0]
fov_y = 20.0"#,
        r#"
[integrator]
max_depth = 1

[[meshes]]
file = "EMITTER"
"#,
    );
    let out = render_built(&built, None);
    // The quad (0.5 m at 1 m, 20° fov: ±0.176 m) covers the whole image.
    let le = [10.0f32, 9.0, 8.0];
    for px in &out.rgba {
        for c in 0..3 {
            assert!((px[c] - le[c]).abs() < 1e-4 * le[c], "{px:?}");
        }
    }
}

/// The seed's compositing rule: an emissive quad (c_s) seen through an absorbing,
/// emitting homogeneous box whose emission follows its density, so c_v = Le/σa:
/// C = T·c_s + (1 − T)·c_v, per ray, z-tested.
#[test]
fn surface_through_emitting_absorber_composites() {
    let built = scene(
        "composite",
        r#"[camera]
position = [0.0, 2.5, 0.0]
look_at = [0.0, 0.0, 0.0]
up = [0.0, 0.0, -1.0]
fov_y = 25.0"#,
        r#"
[integrator]
max_depth = 4

[[volumes]]
file = "BOX"
density_scale = 1.5
albedo = [0.0, 0.0, 0.0]
emission_grid = "density"
emission_scale = 2.0
emission_color = [1.0, 0.5, 0.25]

[[meshes]]
file = "EMITTER"
transform = { translate = [0.0, -0.5, 0.0], scale = 6.0 }
"#,
    );
    // The (two-sided) emitter quad lies under the box; the camera looks down through both.
    let integrator = VolPath::new(4);
    let medium = &built.scene.media[0];
    let surfaces = built.scene.surfaces.as_ref().expect("surfaces");
    let (mut a, mut va, mut b, mut vb) = (vec![], vec![], vec![], vec![]);
    let mut ctx = ThreadContext::new(&built.scene);
    let c_v = [2.0 / 1.5, 1.0 / 1.5, 0.5 / 1.5];
    for j in 0..12u32 {
        for i in 0..16u32 {
            let ray = built.scene.camera.generate_ray(i * 3, j * 3, 0.5, 0.5);
            let Some(hit) = surfaces.intersect(&ray, f64::INFINITY) else {
                continue;
            };
            let c_s = surfaces.emitted(&hit, -ray.d);
            let t = (-1.5 * density_integral(medium, &ray, 0.0, hit.t)).exp();
            if t > 0.95 {
                continue;
            }
            let n = 3000;
            let (mut s1, mut s2) = ([0.0f64; 3], [0.0f64; 3]);
            for k in 0..n {
                let mut smp = Sampler::new(9, u64::from(j * 16 + i), k);
                let l = integrator.radiance(&built.scene, ray, &mut smp, &mut ctx).radiance;
                for c in 0..3 {
                    s1[c] += f64::from(l[c]);
                    s2[c] += f64::from(l[c]).powi(2);
                }
            }
            for c in 0..3 {
                let mean = s1[c] / n as f64;
                a.push(mean);
                va.push(((s2[c] - s1[c] * mean) / (n as f64 - 1.0)).max(0.0) / n as f64);
                b.push(t * f64::from(c_s[c]) + (1.0 - t) * c_v[c]);
                vb.push(0.0);
            }
        }
    }
    assert!(a.len() >= 30, "too few rays through box onto the quad: {}", a.len() / 3);
    let zt = z_test(&a, &va, &b, &vb, 0.01, 1e-6);
    eprintln!("compositing: {zt:?}");
    assert!(zt.pass(), "{zt:?}");
}
