//! Closed-form checks of the volumetric path tracer: a pure absorber, an emitting
//! absorber, single scattering of a homogeneous box, and the white furnace.
//!
//! Statistical tolerance: per-pixel (or per-ray) z-tests with a Sidak correction at a
//! family-wise level of 1%, fixed seeds.

use brume_render::integrators::{Integrator, ThreadContext};
use brume_render::{Ray, Sampler, VolPath};
use brume_tests::stats::z_test;
use brume_tests::{asset, build_file, build_toml, density_integral, render_built, shared};
use glam::DVec3;

/// box_absorb.toml: every pixel against env * exp(-sigma_t * ∫density), using the very
/// camera rays the renderer traced (the first two numbers of each sample's stream place it
/// in its pixel), so the only randomness left is the tracking. Through a pure absorber
/// delta tracking returns env (escaped) or 0 (absorbed): the number of absorbed samples
/// of a pixel follows the Poisson-binomial law of the exact per-ray absorption
/// probabilities 1 - T. Each pixel's count gets an exact two-sided p-value (Sidak-corrected
/// at family-wise 1%), and the image-wide count a z-test (it is a sum of ~10^5 Bernoullis).
#[test]
fn box_absorber_matches_beer_lambert_per_pixel() {
    let built = build_file(&shared("scenes/box_absorb.toml"));
    let spp = 32u32;
    let out = render_built(&built, Some(spp));
    let scene = &built.scene;
    let medium = &scene.media[0];
    let env = scene.environment.expect("environment");
    let k = 2.0; // density_scale of box_absorb.toml
    let (w, h) = (out.width, out.height);
    let n_pixels = f64::from(w * h);
    let alpha_pixel = -((-0.01f64).ln_1p() / n_pixels).exp_m1();
    let (mut total_absorbed, mut expected_absorbed, mut var_absorbed) = (0.0f64, 0.0f64, 0.0f64);
    let mut worst_p = (1.0f64, 0u32, 0u32);
    for y in 0..h {
        for x in 0..w {
            let pixel = u64::from(y * w + x);
            // Distribution of the absorbed count, by dynamic programming over the samples.
            let mut dist = vec![1.0f64];
            for s in 0..spp {
                let mut smp = Sampler::with_kind(built.settings.seed, pixel, u64::from(s), built.settings.sampler);
                let ray = scene.camera.sample_ray(x, y, &mut smp);
                let p_abs = 1.0 - (-k * density_integral(medium, &ray, 0.0, f64::INFINITY)).exp();
                expected_absorbed += p_abs;
                var_absorbed += p_abs * (1.0 - p_abs);
                let mut next = vec![0.0; dist.len() + 1];
                for (j, q) in dist.iter().enumerate() {
                    next[j] += q * (1.0 - p_abs);
                    next[j + 1] += q * p_abs;
                }
                dist = next;
            }
            let px = out.rgba[(y * w + x) as usize];
            // Every channel is env times the escaped fraction.
            let escaped = f64::from(px[0]) / f64::from(env[0]) * f64::from(spp);
            let absorbed = (f64::from(spp) - escaped).round();
            assert!(
                (escaped + absorbed - f64::from(spp)).abs() < 1e-3,
                "pixel ({x}, {y}) is not a multiple of env/spp: {px:?}"
            );
            for c in 1..3 {
                assert!((f64::from(px[c]) / f64::from(env[c]) - f64::from(px[0]) / f64::from(env[0])).abs() < 1e-5);
            }
            total_absorbed += absorbed;
            let kk = absorbed as usize;
            let lower: f64 = dist[..=kk].iter().sum();
            let upper: f64 = dist[kk..].iter().sum();
            let p_value = (2.0 * lower.min(upper)).min(1.0);
            if p_value < worst_p.0 {
                worst_p = (p_value, x, y);
            }
        }
    }
    let z = (total_absorbed - expected_absorbed) / var_absorbed.sqrt();
    eprintln!(
        "box absorber: absorbed {total_absorbed} of expected {expected_absorbed:.1} (z = {z:.2}); worst pixel p = {:.2e} at ({}, {}), per-pixel threshold {alpha_pixel:.2e}",
        worst_p.0, worst_p.1, worst_p.2
    );
    assert!(z.abs() < 4.0, "image-wide absorbed count off by z = {z}");
    assert!(
        worst_p.0 > alpha_pixel,
        "pixel ({}, {}) has p = {:e}",
        worst_p.1,
        worst_p.2,
        worst_p.0
    );
}

/// Runs `n` paths along `ray` and returns the per-channel mean and variance of the mean.
fn estimate(built: &brume_scene::build::BuiltScene, integrator: &VolPath, ray: Ray, n: u32, seed: u64) -> ([f64; 3], [f64; 3]) {
    let mut ctx = ThreadContext::new(&built.scene);
    let mut sum = [0.0f64; 3];
    let mut sum2 = [0.0f64; 3];
    for s in 0..n {
        let mut smp = Sampler::new(seed, 0, u64::from(s));
        let l = integrator.radiance(&built.scene, ray, &mut smp, &mut ctx).radiance;
        for c in 0..3 {
            sum[c] += f64::from(l[c]);
            sum2[c] += f64::from(l[c]).powi(2);
        }
    }
    let nf = f64::from(n);
    let mean = sum.map(|s| s / nf);
    let var = [0, 1, 2].map(|c| ((sum2[c] - sum[c] * mean[c]) / (nf - 1.0)).max(0.0) / nf);
    (mean, var)
}

/// Rays from the camera through a coarse grid of image positions.
fn camera_rays(built: &brume_scene::build::BuiltScene, nx: u32, ny: u32) -> Vec<Ray> {
    let (w, h) = (built.settings.width, built.settings.height);
    let mut rays = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            let fx = (f64::from(i) + 0.5) / f64::from(nx) * f64::from(w);
            let fy = (f64::from(j) + 0.5) / f64::from(ny) * f64::from(h);
            rays.push(built.scene.camera.generate_ray(fx as u32, fy as u32, fx.fract(), fy.fract()));
        }
    }
    rays
}

fn box_scene(name: &str, body: &str) -> brume_scene::build::BuiltScene {
    let toml = format!(
        r#"
[film]
width = 64
height = 48
spp = 16
seed = 3

[camera]
position = [0.9, 1.3, 2.6]
look_at = [0.0, 0.5, 0.0]
up = [0.0, 1.0, 0.0]
fov_y = 40.0

{body}
"#
    );
    build_toml(name, &toml.replace("BOX", &asset("box.vdb")))
}

/// An absorbing, emitting medium whose emission is proportional to its extinction
/// (emission_grid = the density grid): along any ray
/// L = env·T + (Le/σa)·(1 − T), T = exp(−k ∫density) — the seed's compositing rule with
/// c_s = env and c_v = Le/σa.
#[test]
fn emitting_absorber_composites_per_ray() {
    let built = box_scene(
        "emissive_box",
        r#"
[integrator]
kind = "volpath"
max_depth = 8

[environment]
radiance = [0.2, 0.3, 0.4]

[[volumes]]
file = "BOX"
density_scale = 3.0
albedo = [0.0, 0.0, 0.0]
emission_grid = "density"
emission_scale = 1.5
emission_color = [1.0, 0.5, 0.25]
"#,
    );
    let integrator = VolPath::new(8);
    let medium = &built.scene.media[0];
    let env = built.scene.environment.expect("env");
    let le_over_sa = [1.5 / 3.0, 0.75 / 3.0, 0.375 / 3.0];
    let (mut a, mut va, mut b, mut vb) = (vec![], vec![], vec![], vec![]);
    for (i, ray) in camera_rays(&built, 16, 12).into_iter().enumerate() {
        let t = (-3.0 * density_integral(medium, &ray, 0.0, f64::INFINITY)).exp();
        // Rays that barely graze the box make absorption a rare event, for which the
        // sample variance of a few thousand paths is no estimate: test rays that interact.
        if t > 0.95 {
            continue;
        }
        let (mean, var) = estimate(&built, &integrator, ray, 4000, i as u64);
        for c in 0..3 {
            a.push(mean[c]);
            va.push(var[c]);
            b.push(f64::from(env[c]) * t + le_over_sa[c] * (1.0 - t));
            vb.push(0.0);
        }
    }
    let zt = z_test(&a, &va, &b, &vb, 0.01, 1e-6);
    eprintln!("emitting absorber: {zt:?}");
    assert!(zt.pass(), "{zt:?}");
}

/// Single scattering (max_depth 2) of sunlight in a homogeneous box, against quadrature:
/// L = ∫ T(0,t) σs(t) p(θ) E T_sun(x(t)) dt, with exact optical depths.
#[test]
fn single_scattering_matches_quadrature() {
    let built = box_scene(
        "single_scatter_box",
        r#"
[integrator]
kind = "volpath"
max_depth = 2

[[lights]]
kind = "directional"
direction = [-0.5, -1.0, -0.2]
irradiance = [2.0, 2.0, 2.0]

[[volumes]]
file = "BOX"
density_scale = 1.5
albedo = [0.9, 0.6, 0.3]
anisotropy = 0.5
"#,
    );
    let integrator = VolPath::new(2);
    let medium = &built.scene.media[0];
    let k = 1.5;
    let albedo = [0.9, 0.6, 0.3];
    let e = 2.0;
    let to_sun = -DVec3::new(-0.5, -1.0, -0.2).normalize();
    let hg = brume_render::phase::HenyeyGreenstein { g: 0.5 };
    let (mut a, mut va, mut b, mut vb) = (vec![], vec![], vec![], vec![]);
    for (i, ray) in camera_rays(&built, 10, 8).into_iter().enumerate() {
        let Some(lr) = medium.intersect(&ray, f64::INFINITY) else {
            continue;
        };
        if density_integral(medium, &ray, 0.0, f64::INFINITY) < 0.05 {
            continue;
        }
        // Gauss–Legendre (8 points) on 400 equal pieces of the crossing.
        let gl_x = [
            -0.960_289_856_497_536,
            -0.796_666_477_413_627,
            -0.525_532_409_916_329,
            -0.183_434_642_495_650,
            0.183_434_642_495_650,
            0.525_532_409_916_329,
            0.796_666_477_413_627,
            0.960_289_856_497_536,
        ];
        let gl_w = [
            0.101_228_536_290_376,
            0.222_381_034_453_374,
            0.313_706_645_877_887,
            0.362_683_783_378_362,
            0.362_683_783_378_362,
            0.313_706_645_877_887,
            0.222_381_034_453_374,
            0.101_228_536_290_376,
        ];
        let pieces = 400;
        let h = (lr.t_max - lr.t_min) / f64::from(pieces);
        let mut integral = 0.0;
        let phase = hg.eval(ray.d, to_sun);
        for p in 0..pieces {
            let c = lr.t_min + h * (f64::from(p) + 0.5);
            for (x, wgt) in gl_x.iter().zip(gl_w) {
                let t = c + 0.5 * h * x;
                let pos = ray.o + ray.d * t;
                let d = f64::from(medium.density().sample_trilinear(lr.at(t)).max(0.0));
                if d == 0.0 {
                    continue;
                }
                let t_cam = (-k * density_integral(medium, &ray, 0.0, t)).exp();
                let t_sun = (-k * density_integral(medium, &Ray { o: pos, d: to_sun }, 0.0, f64::INFINITY)).exp();
                integral += 0.5 * h * wgt * t_cam * k * d * phase * e * t_sun;
            }
        }
        let (mean, var) = estimate(&built, &integrator, ray, 6000, 100 + i as u64);
        for c in 0..3 {
            a.push(mean[c]);
            va.push(var[c]);
            b.push(albedo[c] * integral);
            vb.push(0.0);
        }
    }
    assert!(a.len() >= 45, "too few rays hit the box: {}", a.len());
    let zt = z_test(&a, &va, &b, &vb, 0.01, 1e-4);
    eprintln!("single scattering: {zt:?}");
    assert!(zt.pass(), "{zt:?}");
}

/// White furnace: a dense, purely scattering box in a constant environment is invisible
/// with unlimited depth (Russian roulette ends the paths).
#[test]
fn white_furnace_is_invisible() {
    let built = box_scene(
        "furnace",
        r#"
[integrator]
kind = "volpath"
max_depth = -1

[environment]
radiance = [0.5, 0.5, 0.5]

[[volumes]]
file = "BOX"
density_scale = 6.0
albedo = [1.0, 1.0, 1.0]
anisotropy = 0.4
"#,
    );
    let out = render_built(&built, Some(32));
    let (mut a, mut va, mut b, mut vb) = (vec![], vec![], vec![], vec![]);
    for (px, var) in out.rgba.iter().zip(&out.variance) {
        for c in 0..3 {
            a.push(f64::from(px[c]));
            va.push(f64::from(var[c]));
            b.push(0.5);
            vb.push(0.0);
        }
    }
    let zt = z_test(&a, &va, &b, &vb, 0.01, 1e-6);
    eprintln!("white furnace: {zt:?}");
    assert!(zt.pass(), "{zt:?}");
    let mean: f64 = a.iter().sum::<f64>() / a.len() as f64;
    assert!((mean - 0.5).abs() < 0.005, "image mean {mean}");
}
