//! The ray marcher's bias, measured: it converges to the volpath single-scattering image
//! as the step shrinks, and a pure absorber stays within the step's analytic error bound.
//!
//! Set `BRUME_SLOW_TESTS=1` to add steps down to 0.25 voxels and a larger image (the figures in
//! benches/README.md come from that tier).

use brume_render::{RayMarch, Sampler, VolPath, render};
use brume_tests::{build_file, density_integral, shared};

fn slow() -> bool {
    std::env::var_os("BRUME_SLOW_TESTS").is_some_and(|v| v != "0")
}

/// Squared bias of `a` against `b`, estimated without the noise: mean of
/// (a - b)^2 - var(a) - var(b), with its standard error.
fn bias2(a: &brume_render::RenderOutput, b: &brume_render::RenderOutput) -> (f64, f64) {
    let mut terms = Vec::new();
    for i in 0..a.rgba.len() {
        for c in 0..3 {
            let d = f64::from(a.rgba[i][c]) - f64::from(b.rgba[i][c]);
            terms.push(d * d - f64::from(a.variance[i][c]) - f64::from(b.variance[i][c]));
        }
    }
    let n = terms.len() as f64;
    let mean = terms.iter().sum::<f64>() / n;
    let var = terms.iter().map(|t| (t - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

#[test]
fn raymarch_converges_to_volpath_single_scattering() {
    let mut built = build_file(&shared("scenes/cloud_sky.toml"));
    let (w, h) = if slow() { (80, 60) } else { (40, 30) };
    built.settings.width = w;
    built.settings.height = h;
    built.scene.camera = brume_render::Camera::new(
        glam::DVec3::new(0.0, 1.1, 3.3),
        glam::DVec3::new(0.15, 0.9, -0.1),
        glam::DVec3::Y,
        40.0,
        w,
        h,
    );
    let mut ref_settings = built.settings;
    ref_settings.spp = 8192;
    ref_settings.seed = 77;
    let reference = render(&built.scene, &VolPath::new(2), &ref_settings, &|_| {});
    let steps: &[f64] = if slow() {
        &[16.0, 8.0, 4.0, 2.0, 1.0, 0.5, 0.25]
    } else {
        &[16.0, 8.0, 4.0, 2.0]
    };
    let mut results = Vec::new();
    for &step in steps {
        let mut settings = built.settings;
        settings.spp = 32;
        let out = render(&built.scene, &RayMarch { step, max_depth: 2 }, &settings, &|_| {});
        let (b2, se2) = bias2(&out, &reference);
        let (rel, rel_se) = relative_mean_bias(&out, &reference);
        eprintln!("raymarch step {step}: relative image-mean bias {rel:+.3e} ± {rel_se:.1e}; per-pixel bias^2 {b2:.2e} ± {se2:.1e}");
        results.push((step, rel, rel_se));
    }
    // The image-mean bias shrinks as the step shrinks, until it reaches the noise floor.
    for pair in results.windows(2) {
        let ((s0, b0, e0), (s1, b1, e1)) = (pair[0], pair[1]);
        assert!(
            b1.abs() < b0.abs() + 3.0 * (e0 * e0 + e1 * e1).sqrt(),
            "bias grew from step {s0} to {s1}: {b0:e} -> {b1:e}"
        );
    }
    let (s_coarse, b_coarse, e_coarse) = results[0];
    let (s_fine, b_fine, e_fine) = results[results.len() - 1];
    assert!(
        b_coarse.abs() > 4.0 * e_coarse,
        "no measurable bias at step {s_coarse}: the test can't see convergence"
    );
    assert!(
        b_fine.abs() < 0.2 * b_coarse.abs(),
        "bias at step {s_fine} ({b_fine:e}) not well below step {s_coarse} ({b_coarse:e})"
    );
    // At the finest step raymarch and volpath agree to within 0.05% of the image mean
    // (plus noise): the measured bias of the preview integrator at its finest setting.
    assert!(
        b_fine.abs() < 5e-4 + 3.0 * e_fine,
        "step {s_fine}: relative bias {b_fine:e} ± {e_fine:e}"
    );
}

/// Relative difference of the image means and its standard error from the variances.
fn relative_mean_bias(a: &brume_render::RenderOutput, b: &brume_render::RenderOutput) -> (f64, f64) {
    let (mut sa, mut sb, mut var) = (0.0, 0.0, 0.0);
    for i in 0..a.rgba.len() {
        for c in 0..3 {
            sa += f64::from(a.rgba[i][c]);
            sb += f64::from(b.rgba[i][c]);
            var += f64::from(a.variance[i][c]) + f64::from(b.variance[i][c]);
        }
    }
    ((sa - sb) / sb, var.sqrt() / sb)
}

/// A pure absorber (box_absorb.toml): along a ray the density rises, stays at 1 and
/// falls, so its total variation is 2 and a one-sample-per-step Riemann sum of
/// sigma_t = k·density with steps of at most h is within 2·k·h of the exact optical depth.
/// Every marched sample's transmittance thus lies in T·[e^(-2kh), e^(2kh)]: a
/// deterministic bound per pixel (same camera rays as the renderer traced).
#[test]
fn raymarch_absorber_within_analytic_step_bound() {
    let mut built = build_file(&shared("scenes/box_absorb.toml"));
    built.settings.width = 80;
    built.settings.height = 60;
    built.scene.camera = brume_render::Camera::new(
        glam::DVec3::new(0.0, 0.5, 3.0),
        glam::DVec3::new(0.0, 0.5, 0.0),
        glam::DVec3::Y,
        40.0,
        80,
        60,
    );
    let spp = 4u32;
    built.settings.spp = spp;
    let k = 2.0;
    let env = built.scene.environment.expect("env");
    let medium = &built.scene.media[0];
    for step in [2.0, 0.5] {
        let out = render(&built.scene, &RayMarch { step, max_depth: 2 }, &built.settings, &|_| {});
        let mut worst: f64 = 0.0;
        for y in 0..60u32 {
            for x in 0..80u32 {
                let pixel = u64::from(y * 80 + x);
                let (mut lo, mut hi, mut exact) = (0.0, 0.0, 0.0);
                for s in 0..spp {
                    let mut smp = Sampler::with_kind(built.settings.seed, pixel, u64::from(s), built.settings.sampler);
                    let ray = built.scene.camera.sample_ray(x, y, &mut smp);
                    let t = (-k * density_integral(medium, &ray, 0.0, f64::INFINITY)).exp();
                    let h = medium.intersect(&ray, f64::INFINITY).map_or(0.0, |lr| step / lr.d.length());
                    lo += t * (-2.0 * k * h).exp() / f64::from(spp);
                    hi += t * (2.0 * k * h).exp() / f64::from(spp);
                    exact += t / f64::from(spp);
                }
                let v = f64::from(out.rgba[(y * 80 + x) as usize][0]) / f64::from(env[0]);
                assert!(
                    v >= lo * (1.0 - 1e-5) && v <= hi.min(1.0) * (1.0 + 1e-5),
                    "step {step}, pixel ({x}, {y}): {v} outside [{lo}, {hi}]"
                );
                worst = worst.max((v - exact).abs());
            }
        }
        eprintln!("box absorber, step {step}: worst |T_march - T_exact| = {worst:.2e}");
    }
}
