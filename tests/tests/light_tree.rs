//! The light tree (issue 18, item 7): next-event estimation among many point lights in
//! O(log N), unbiased. Checked against closed-form irradiance sums on a Lambertian floor
//! (z-tests with fixed seeds), against the exact linear selection, by the probabilities of
//! the walk, and by a node-visit counter at 600k lights.

use std::f64::consts::PI;

use brume_render::integrators::scattering::{Scattering, ShadowTransmittance, sample_light};
use brume_render::light_tree::{LIGHT_TREE_MIN_LIGHTS, LightTree, Receiver};
use brume_render::{Camera, Light, Ray, Sampler, Scene, ThreadContext};
use brume_tests::{TestRng, asset, build_toml, render_built};
use glam::{DVec3, Vec3};

/// Shadow rays see nothing (no occluders in these scenes).
struct Unoccluded;

impl ShadowTransmittance for Unoccluded {
    fn media_transmittance(&self, _: &Scene, _: &Ray, _: f64, _: &mut Sampler, _: &mut ThreadContext<'_>) -> glam::Vec3 {
        glam::Vec3::ONE
    }
}

const ALBEDO: f32 = 0.5;

/// `n` point lights on a grid at height 1 over [-2, 2]², intensities varying 1..=4 W/sr.
fn grid_lights(n: usize) -> Vec<Light> {
    let side = (n as f64).sqrt().ceil() as usize;
    (0..n)
        .map(|i| {
            let (a, b) = ((i % side) as f64 / side as f64, (i / side) as f64 / side as f64);
            Light::Point {
                position: DVec3::new(4.0 * a - 2.0, 1.0 + 0.1 * ((i % 7) as f64), 4.0 * b - 2.0),
                intensity: Vec3::splat(1.0 + (i % 4) as f32),
            }
        })
        .collect()
}

/// Outgoing radiance of the floor (y = 0, albedo ρ) at `p`: ρ / π Σ I cos θ / r² over the
/// point lights, plus ρ / π E cos θ for directional ones.
fn closed_form(lights: &[Light], p: DVec3) -> f64 {
    let sum: f64 = lights
        .iter()
        .map(|light| match *light {
            Light::Point { position, intensity } => {
                let to = position - p;
                let r2 = to.length_squared();
                f64::from(intensity.x) * (to.y / r2.sqrt()).max(0.0) / r2
            }
            Light::Directional { to_light, irradiance } => f64::from(irradiance.x) * to_light.y.max(0.0),
            // v2 lights (a spot, or a sun with an angle: E cos θ of its axis when unoccluded).
            ref other => other.incident(p).map_or(0.0, |inc| f64::from(inc.irradiance.x) * inc.wi.y.max(0.0)),
        })
        .sum();
    f64::from(ALBEDO) / PI * sum
}

fn scene(lights: Vec<Light>) -> Scene {
    let camera = Camera::new(DVec3::new(0.0, 3.0, 3.0), DVec3::ZERO, DVec3::Y, 40.0, 4, 4);
    Scene::new(camera, lights, None, Vec::new(), None)
}

const FLOOR: Scattering<'static> = Scattering::Lambert {
    albedo: Vec3::splat(ALBEDO),
    n_shade: DVec3::Y,
    n_geo: DVec3::Y,
};

/// Mean and standard error of `samples` NEE estimates at `p`.
fn estimate(scene: &Scene, p: DVec3, samples: u64, seed: u64) -> (f64, f64) {
    let mut ctx = ThreadContext::new(scene);
    let (mut sum, mut sum2) = (0.0, 0.0);
    for s in 0..samples {
        let mut sampler = Sampler::new(seed, 0, s);
        let (c, _) = sample_light(&Unoccluded, scene, p, DVec3::NEG_Y, &FLOOR, &mut sampler, &mut ctx);
        let v = f64::from(c.x);
        sum += v;
        sum2 += v * v;
    }
    let n = samples as f64;
    let mean = sum / n;
    (mean, ((sum2 / n - mean * mean).max(0.0) / (n - 1.0)).sqrt())
}

#[test]
fn tree_selection_is_unbiased_against_the_closed_form_and_the_exact_selection() {
    let mut lights = grid_lights(2000);
    // One sun too: the tree is one candidate among the lights weighed one by one.
    lights.push(Light::directional(DVec3::new(0.6, -0.8, 0.0), Vec3::splat(0.5)));
    let with_tree = scene(lights.clone());
    assert!(with_tree.light_tree.is_some());
    let mut exact = scene(lights.clone());
    exact.light_tree = None;

    let mut rng = TestRng(3);
    let mut z2 = 0.0;
    let points: u32 = 24;
    for k in 0..points {
        // Inside, at the edge of and outside the lights' footprint.
        let p = DVec3::new(rng.range(-3.0, 3.0), 0.0, rng.range(-3.0, 3.0));
        let expect = closed_form(&lights, p);
        // The exact selection weighs every light by its contribution: zero variance.
        let (mean, error) = estimate(&exact, p, 64, u64::from(k));
        assert!(
            (mean - expect).abs() < 1e-5 * expect && error < 1e-5 * expect,
            "exact at {p}: {mean} vs {expect}"
        );
        // The tree: unbiased, within 4.5 standard errors (fixed seeds; a Sidak-corrected
        // bound for 24 points at a family-wise 1e-4 is 4.6).
        let (mean, error) = estimate(&with_tree, p, 20_000, 100 + u64::from(k));
        let z = (mean - expect) / error;
        assert!(z.abs() < 4.5, "tree at {p}: {mean} ± {error} vs {expect} (z = {z})");
        // Not a degenerate estimator: the relative error per sample stays moderate.
        assert!(error < 0.05 * expect, "tree at {p}: standard error {error} of {expect}");
        z2 += z * z;
    }
    // The z's are standard normal: their mean square is 1 ± 0.3 (chi² with 24 dof).
    let mean_z2 = z2 / f64::from(points);
    assert!(mean_z2 < 2.5, "mean z² {mean_z2}");
}

#[test]
fn walk_probabilities_sum_to_one_and_are_the_ones_returned() {
    let lights = grid_lights(500);
    let tree = LightTree::build(&lights).expect("tree");
    assert_eq!(tree.depth(), 9); // ceil(log2 500)
    let mut rng = TestRng(11);
    for _ in 0..20 {
        let p = DVec3::new(rng.range(-3.0, 3.0), rng.range(-1.0, 1.5), rng.range(-3.0, 3.0));
        for receiver in [Receiver::Medium, Receiver::Surface(DVec3::Y), Receiver::Surface(rng.unit_vector())] {
            let probabilities: Vec<f64> = (0..lights.len()).map(|i| tree.probability(p, receiver, i)).collect();
            let total: f64 = probabilities.iter().sum();
            // In a medium every light can contribute: the walk always ends at a light. At a
            // surface a walk may end where both children lie below the horizon (their
            // parent's bound was loose): no light then, which is exact since none of them
            // contributes — what matters is that every light that contributes can be chosen.
            match receiver {
                Receiver::Medium => assert!((total - 1.0).abs() < 1e-9, "{p}: total {total}"),
                Receiver::Surface(_) => assert!(total <= 1.0 + 1e-9, "{p} {receiver:?}: total {total}"),
            }
            for (i, (light, &probability)) in lights.iter().zip(&probabilities).enumerate() {
                let Light::Point { position, .. } = light else { unreachable!() };
                // Unbiasedness: every light that contributes can be chosen.
                let contributes = match receiver {
                    Receiver::Medium => true,
                    Receiver::Surface(n) => ((*position - p) / (*position - p).length()).dot(n) > 0.0,
                };
                assert_eq!(probability > 0.0, contributes, "light {i} at {p} {receiver:?}");
            }
            for _ in 0..50 {
                if let Some(s) = tree.sample(p, receiver, rng.uniform()) {
                    assert_eq!(s.probability, probabilities[s.light], "{p} {receiver:?}");
                    assert!(s.nodes_visited <= 2 * tree.depth() + 1, "{s:?}");
                }
            }
        }
    }
}

#[test]
fn selection_visits_log_n_nodes_among_600k_lights() {
    let mut rng = TestRng(600);
    let lights: Vec<Light> = (0..600_000)
        .map(|_| Light::Point {
            position: rng.vector(500.0),
            intensity: Vec3::splat(rng.range(0.1, 10.0) as f32),
        })
        .collect();
    let tree = LightTree::build(&lights).expect("tree");
    // ceil(log2 600k) = 20: a selection evaluates both children on each of 20 levels.
    assert_eq!(tree.depth(), 20);
    for _ in 0..2000 {
        let p = rng.vector(600.0);
        let s = tree.sample(p, Receiver::Medium, rng.uniform()).expect("a light");
        assert!(s.nodes_visited <= 41, "{s:?}");
        assert!(s.probability > 0.0 && s.probability <= 1.0);
    }
}

#[test]
fn few_lights_keep_the_exact_selection() {
    // Up to 32 point lights every light is weighed exactly, as before the tree (images of
    // existing scenes unchanged); from 33 on the tree is used.
    assert_eq!(LIGHT_TREE_MIN_LIGHTS, 33);
    assert!(scene(grid_lights(32)).light_tree.is_none());
    assert!(scene(grid_lights(33)).light_tree.is_some());
    let mut suns = vec![Light::directional(DVec3::NEG_Y, Vec3::ONE); 100];
    suns.extend(grid_lights(2));
    assert!(scene(suns).light_tree.is_none(), "directional lights are not in the tree");
}

/// The floor of `floor.gltf` (ρ = 0.5) under point lights, seen from above by the
/// renderer: with the tree the image's residuals against the closed form average to zero;
/// with the exact selection each pixel is the closed form.
#[test]
fn render_with_many_lights_matches_the_closed_form() {
    let lights = grid_lights(2000);
    let mut toml = String::from(
        "[film]\nwidth = 24\nheight = 18\nspp = 16\nseed = 9\n\n[camera]\nposition = [0.3, 2.5, 0.2]\nlook_at = [0.3, 0.0, 0.0]\nup = [0.0, 0.0, -1.0]\nfov_y = 60.0\n\n[integrator]\nmax_depth = 2\n\n",
    );
    for light in &lights {
        let Light::Point { position: p, intensity: i } = light else {
            unreachable!()
        };
        toml += &format!(
            "[[lights]]\nkind = \"point\"\nposition = [{}, {}, {}]\nintensity = [{}, {}, {}]\n\n",
            p.x, p.y, p.z, i.x, i.y, i.z
        );
    }
    toml += &format!("[[meshes]]\nfile = \"{}\"\n", asset("floor.gltf"));
    let built = build_toml("many_point_lights", &toml);
    assert!(built.scene.light_tree.is_some());
    let (w, h, spp) = (built.settings.width, built.settings.height, built.settings.spp);
    let expected: Vec<f64> = (0..w * h)
        .map(|pixel| {
            let (x, y) = (pixel % w, pixel / w);
            (0..spp)
                .map(|s| {
                    let mut smp = Sampler::with_kind(built.settings.seed, u64::from(pixel), u64::from(s), built.settings.sampler);
                    let ray = built.scene.camera.sample_ray(x, y, &mut smp);
                    closed_form(&lights, ray.o + ray.d * (-ray.o.y / ray.d.y))
                })
                .sum::<f64>()
                / f64::from(spp)
        })
        .collect();
    let tree_image = render_built(&built, None);
    let residuals: Vec<f64> = tree_image.rgba.iter().zip(&expected).map(|(px, e)| f64::from(px[1]) - e).collect();
    let n = residuals.len() as f64;
    let mean = residuals.iter().sum::<f64>() / n;
    let var = residuals.iter().map(|r| (r - mean) * (r - mean)).sum::<f64>() / (n - 1.0);
    let z = mean / (var / n).sqrt();
    assert!(z.abs() < 4.0, "image mean residual {mean} (z = {z})");
    let mean_expected = expected.iter().sum::<f64>() / n;
    assert!(
        var.sqrt() < 0.1 * mean_expected,
        "per-pixel noise {} of {mean_expected}",
        var.sqrt()
    );

    let mut exact = built;
    exact.scene.light_tree = None;
    let exact_image = render_built(&exact, None);
    for (px, e) in exact_image.rgba.iter().zip(&expected) {
        assert!((f64::from(px[1]) - e).abs() < 2e-5 * e, "{px:?} vs {e}");
    }
}

/// 600k point lights over the floor render a tiny image in well under a second of
/// selection work (the linear selection took ~70 ms per shadow ray here).
#[test]
fn six_hundred_thousand_lights_render_a_tiny_image() {
    let toml = format!(
        "[film]\nwidth = 8\nheight = 6\nspp = 4\nseed = 1\n\n[camera]\nposition = [0.0, 2.5, 0.2]\nlook_at = [0.0, 0.0, 0.0]\nup = [0.0, 0.0, -1.0]\nfov_y = 40.0\n\n[integrator]\nmax_depth = 2\n\n[[lights]]\nkind = \"point\"\nposition = [0.0, 1.0, 0.0]\nintensity = [1.0, 1.0, 1.0]\n\n[[meshes]]\nfile = \"{}\"\n",
        asset("floor.gltf")
    );
    let mut built = build_toml("six_hundred_thousand_lights", &toml);
    // 600k lights on a 775 x 775 grid of spacing 0.01 m at height 1 (built in memory: a
    // 600k-entry scene file would only test the parser).
    let side = 775;
    built.scene.lights = (0..600_000)
        .map(|i| Light::Point {
            position: DVec3::new(((i % side) as f64 - 387.0) * 0.01, 1.0, ((i / side) as f64 - 387.0) * 0.01),
            intensity: Vec3::splat(1e-4),
        })
        .collect();
    built.scene.build_light_tree();
    let image = render_built(&built, None);
    // Under the middle of a 7.75 m square of lights of density 1e4 / m² at height 1:
    // E = ∫ ρ_l I cos θ / r² dA ≈ 2π ρ_l I (1 - 1/√(1 + R²)) with R ≈ 4.4 m (the square's
    // equal-area disc), L = ρ E / π.
    let r = 7.75 / PI.sqrt();
    let expect = 0.5 / PI * 2.0 * PI * 1e4 * 1e-4 * (1.0 - 1.0 / (1.0 + r * r).sqrt());
    let mean = image.rgba.iter().map(|px| f64::from(px[1])).sum::<f64>() / image.rgba.len() as f64;
    assert!((mean - expect).abs() < 0.1 * expect, "{mean} vs {expect}");
}
