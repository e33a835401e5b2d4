//! Version 2 lighting: environment maps (importance sampling, constant-map equivalence,
//! variance against the analytic sun), sphere lights, spot lights and the sun with an
//! angular diameter, against closed forms; bad maps rejected with file and key.
//!
//! Statistical tolerances: per-pixel z-tests with a Sidak correction at a family-wise level
//! of 1% and the image-mean z-test (`ZTest::pass`), a chi-square test at 0.1%, fixed seeds.

use std::f64::consts::PI;
use std::path::PathBuf;

use brume_render::EnvMap;
use brume_render::Sampler;
use brume_tests::stats::z_test;
use brume_tests::{asset, build_toml, render_built, scratch_dir};
use glam::DVec3;

/// Writes an equirectangular map of `w × h` pixels (`f(row, column)`) as an EXR.
fn write_map(name: &str, w: usize, h: usize, f: impl Fn(usize, usize) -> [f32; 3]) -> PathBuf {
    let path = scratch_dir("envmaps").join(format!("{name}.exr"));
    let rgba: Vec<[f32; 4]> = (0..w * h)
        .map(|i| {
            let [r, g, b] = f(i / w, i % w);
            [r, g, b, 1.0]
        })
        .collect();
    brume_exr::write_exr(&path, w, h, &rgba, &[]).expect("write map");
    path
}

/// The unit direction of map coordinates (u, v) (the contract's convention, no rotation).
fn direction(u: f64, v: f64) -> DVec3 {
    let (theta, phi) = (PI * v, 2.0 * PI * u);
    DVec3::new(theta.sin() * phi.sin(), theta.cos(), -theta.sin() * phi.cos())
}

/// A sky of `sky` radiance with a sun disc of angular diameter `diameter_deg` around
/// `sun` (a unit direction toward it) of radiance `sun_radiance`.
fn sky_with_sun(w: usize, h: usize, sky: f32, sun: DVec3, diameter_deg: f64, sun_radiance: f32) -> impl Fn(usize, usize) -> [f32; 3] {
    let cos_half = (0.5 * diameter_deg.to_radians()).cos();
    move |j, k| {
        let d = direction((k as f64 + 0.5) / w as f64, (j as f64 + 0.5) / h as f64);
        let l = if d.dot(sun) >= cos_half { sun_radiance } else { sky };
        [l, l * 0.9, l * 0.8]
    }
}

fn pixels(out: &brume_render::RenderOutput) -> (Vec<f64>, Vec<f64>) {
    let mut a = Vec::new();
    let mut va = Vec::new();
    for (px, var) in out.rgba.iter().zip(&out.variance) {
        for c in 0..3 {
            a.push(f64::from(px[c]));
            va.push(f64::from(var[c]));
        }
    }
    (a, va)
}

const FOG_BOX: &str = r#"
[[volumes]]
file = "BOX"
density_scale = 4.0
albedo = [0.8, 0.8, 0.8]
anisotropy = 0.3
"#;

fn scene(name: &str, body: &str) -> brume_scene::build::BuiltScene {
    let toml = format!(
        "[film]\nwidth = 48\nheight = 36\nspp = 16\nseed = 3\n\n[camera]\nposition = [0.0, 0.5, 3.0]\nlook_at = [0.0, 0.3, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 40.0\n\n{body}\n"
    )
    .replace("FLOOR", &asset("floor.gltf"))
    .replace("BOX", &asset("box.vdb"))
    .replace("CLOUD", &asset("cloud.vdb"));
    build_toml(name, &toml)
}

/// A constant map is the constant environment: the white furnace stays invisible under it,
/// and a fog box lit by it matches the same box under `radiance` (z-test of two renders).
#[test]
fn constant_map_equals_radiance() {
    let map = write_map("constant", 32, 16, |_, _| [0.4, 0.5, 0.6]);
    let furnace = scene(
        "furnace_map",
        &format!(
            "[integrator]\nmax_depth = -1\n\n[environment]\nmap = \"{}\"\nrotate_y = 33.0\n\n[[volumes]]\nfile = \"BOX\"\ndensity_scale = 6.0\nalbedo = [1.0, 1.0, 1.0]\nanisotropy = 0.4\n",
            map.display()
        ),
    );
    assert!(furnace.inputs.contains(&map), "the map is an input of the run");
    // 64 spp: at 16 the furnace's heavy-tailed pixels (roulette, MIS) put a pixel beyond the
    // Bonferroni bound for some seeds under either sampler.
    let out = render_built(&furnace, Some(64));
    let (a, va) = pixels(&out);
    let b: Vec<f64> = (0..a.len()).map(|i| [0.4, 0.5, 0.6][i % 3]).collect();
    let zt = z_test(&a, &va, &b, &vec![0.0; b.len()], 0.01, 1e-6);
    eprintln!("furnace under a constant map: {zt:?}");
    assert!(zt.pass(), "{zt:?}");

    let with_map = scene(
        "fog_const_map",
        &format!(
            "[integrator]\nmax_depth = 8\n\n[environment]\nmap = \"{}\"\nscale = 2.0\n{FOG_BOX}",
            map.display()
        ),
    );
    let with_radiance = scene(
        "fog_const_radiance",
        &format!("[integrator]\nmax_depth = 8\n\n[environment]\nradiance = [0.8, 1.0, 1.2]\n{FOG_BOX}"),
    );
    let (a, va) = pixels(&render_built(&with_map, Some(64)));
    let (b, vb) = pixels(&render_built(&with_radiance, Some(64)));
    let zt = z_test(&a, &va, &b, &vb, 0.01, 1e-6);
    eprintln!("fog box, constant map vs radiance: {zt:?}");
    assert!(zt.pass(), "{zt:?}");
}

/// The map's sampling density integrates to one over the sphere and is the density the
/// sampler draws from: a chi-square test of 200k directions over 16 × 32 (θ, φ) bins against
/// the pdf integrated over each bin (the map has a 2° sun, a gradient and black columns).
#[test]
fn map_pdf_integrates_to_one_and_matches_sampling() {
    let (w, h) = (64, 32);
    let sun = DVec3::new(0.3, 0.8, -0.5).normalize();
    let base = sky_with_sun(w, h, 0.2, sun, 6.0, 400.0);
    let texels: Vec<[f32; 3]> = (0..w * h)
        .map(|i| {
            let (j, k) = (i / w, i % w);
            let mut t = base(j, k);
            t[0] += 0.02 * k as f32;
            if k % 7 == 0 {
                t = [0.0; 3];
            }
            t
        })
        .collect();
    let map = EnvMap::new(w, h, texels, 1.0, 25.0).expect("map");
    assert!(
        map.distribution_bytes() <= 2 * map.texel_bytes(),
        "distribution over twice the map's memory"
    );
    let (nt, np) = (16usize, 32usize);
    // Expected probability per bin by the midpoint rule on a 16x finer grid.
    let sub = 64;
    let mut expected = vec![0.0f64; nt * np];
    let mut total = 0.0;
    for a in 0..nt * sub {
        let theta = PI * (a as f64 + 0.5) / (nt * sub) as f64;
        for b in 0..np * sub {
            let phi = 2.0 * PI * (b as f64 + 0.5) / (np * sub) as f64;
            let d = DVec3::new(theta.sin() * phi.cos(), theta.cos(), theta.sin() * phi.sin());
            let p = map.pdf(d) * theta.sin() * (PI / (nt * sub) as f64) * (2.0 * PI / (np * sub) as f64);
            expected[(a / sub) * np + b / sub] += p;
            total += p;
        }
    }
    assert!((total - 1.0).abs() < 2e-3, "the pdf integrates to {total}");
    let n = 200_000;
    let mut counts = vec![0u64; nt * np];
    let mut rng = Sampler::new(7, 0, 0);
    for _ in 0..n {
        let s = map.sample(rng.next_f64(), rng.next_f64()).expect("a sample");
        assert!((map.pdf(s.wi) - s.pdf).abs() <= 1e-6 * s.pdf, "sample and pdf disagree");
        let theta = s.wi.y.clamp(-1.0, 1.0).acos();
        let mut phi = s.wi.z.atan2(s.wi.x);
        if phi < 0.0 {
            phi += 2.0 * PI;
        }
        let a = ((theta / PI * nt as f64) as usize).min(nt - 1);
        let b = ((phi / (2.0 * PI) * np as f64) as usize).min(np - 1);
        counts[a * np + b] += 1;
    }
    // Chi-square over bins expecting at least 5 samples (the others pooled).
    let (mut chi2, mut dof, mut pooled_e, mut pooled_o) = (0.0, 0usize, 0.0, 0.0);
    for (e, o) in expected.iter().zip(&counts) {
        let e = e / total * f64::from(n);
        if e >= 5.0 {
            chi2 += (*o as f64 - e).powi(2) / e;
            dof += 1;
        } else {
            pooled_e += e;
            pooled_o += *o as f64;
        }
    }
    if pooled_e > 0.0 {
        chi2 += (pooled_o - pooled_e).powi(2) / pooled_e.max(1.0);
        dof += 1;
    }
    let dof = (dof - 1) as f64;
    // Wilson–Hilferty: the 99.9% quantile of chi-square(dof).
    let z = 3.09;
    let crit = dof * (1.0 - 2.0 / (9.0 * dof) + z * (2.0 / (9.0 * dof)).sqrt()).powi(3);
    eprintln!("map sampling: chi2 = {chi2:.1}, dof = {dof}, critical {crit:.1}");
    assert!(chi2 < crit, "chi2 {chi2} over {crit} (dof {dof})");
}

/// A sphere light of radiance L and radius r over a diffuse floor (ρ = 0.5): a floor point
/// sees it fully above its horizon, so E = π L sin²α cos θ (α the sphere's angular radius,
/// θ the angle of its centre from the normal) and the floor's radiance is ρ L sin²α cos θ,
/// averaged over the very camera rays the renderer traced; z-tested per pixel.
#[test]
fn sphere_light_over_floor_matches_closed_form() {
    let toml = format!(
        "[film]\nwidth = 40\nheight = 30\nspp = 32\nseed = 11\n\n[camera]\nposition = [0.3, 2.0, 0.2]\nlook_at = [0.3, 0.0, 0.0]\nup = [0.0, 0.0, -1.0]\nfov_y = 50.0\n\n[integrator]\nmax_depth = 2\n\n[[lights]]\nkind = \"sphere\"\nposition = [1.9, 0.8, 0.1]\nradius = 0.3\nradiance = [4.0, 5.0, 6.0]\n\n[[meshes]]\nfile = \"{}\"\n",
        asset("floor.gltf")
    );
    let built = build_toml("sphere_floor", &toml);
    let out = render_built(&built, None);
    let (centre, radius) = (DVec3::new(1.9, 0.8, 0.1), 0.3);
    let (w, h) = (out.width, out.height);
    let (mut a, mut va, mut b) = (vec![], vec![], vec![]);
    for y in 0..h {
        for x in 0..w {
            let pixel = u64::from(y * w + x);
            let mut expect = 0.0;
            for s in 0..built.settings.spp {
                let mut smp = Sampler::with_kind(built.settings.seed, pixel, u64::from(s), built.settings.sampler);
                let ray = built.scene.camera.sample_ray(x, y, &mut smp);
                let p = ray.o + ray.d * (-ray.o.y / ray.d.y);
                let to = centre - p;
                let d2 = to.length_squared();
                let sin2 = radius * radius / d2;
                let cos = to.y / d2.sqrt();
                expect += 0.5 * sin2 * cos / f64::from(built.settings.spp);
            }
            let i = (y * w + x) as usize;
            for (c, l) in [4.0, 5.0, 6.0].iter().enumerate() {
                a.push(f64::from(out.rgba[i][c]));
                va.push(f64::from(out.variance[i][c]));
                b.push(expect * l);
            }
        }
    }
    let zt = z_test(&a, &va, &b, &vec![0.0; b.len()], 0.01, 1e-6);
    let mean_a: f64 = a.iter().sum::<f64>() / a.len() as f64;
    let mean_b: f64 = b.iter().sum::<f64>() / b.len() as f64;
    eprintln!("sphere light over a floor: {zt:?}, mean {mean_a} vs {mean_b}");
    assert!(zt.pass(), "{zt:?}");
    assert!((mean_a / mean_b - 1.0).abs() < 0.01, "mean {mean_a} vs {mean_b}");
}

/// The camera sees a sphere light's radiance, and a sphere light hides what is behind it.
#[test]
fn sphere_light_seen_directly_and_opaque() {
    let toml = "[film]\nwidth = 8\nheight = 8\nspp = 4\n\n[camera]\nposition = [0.0, 0.0, 3.0]\nlook_at = [0.0, 0.0, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 5.0\n\n[environment]\nradiance = [9.0, 9.0, 9.0]\n\n[[lights]]\nkind = \"sphere\"\nposition = [0.0, 0.0, 0.0]\nradius = 1.0\nradiance = [1.0, 2.0, 3.0]\n";
    let built = build_toml("sphere_direct", toml);
    let out = render_built(&built, None);
    for px in &out.rgba {
        assert_eq!(*px, [1.0, 2.0, 3.0, 1.0]);
    }
}

/// Mitsuba 3's spot falloff, as its `spot.cpp` computes it: 1 inside the beam, linear in
/// the angle to 0 at the cutoff.
fn mitsuba_spot_falloff(cos_theta: f64, cutoff_deg: f64, beam_deg: f64) -> f64 {
    let (cutoff, beam) = (cutoff_deg.to_radians(), beam_deg.to_radians());
    if cos_theta <= cutoff.cos() {
        0.0
    } else if cos_theta >= beam.cos() {
        1.0
    } else {
        (cutoff - cos_theta.acos()) / (cutoff - beam)
    }
}

/// A spot light over a diffuse floor: each floor point's radiance is ρ/π · I · falloff(θ) ·
/// cos θ / r², averaged over the traced camera rays (a delta light: every sample is exact).
#[test]
fn spot_light_falloff_profile_on_floor() {
    let toml = format!(
        "[film]\nwidth = 64\nheight = 48\nspp = 4\nseed = 2\n\n[camera]\nposition = [0.0, 3.0, 0.01]\nlook_at = [0.0, 0.0, 0.0]\nup = [0.0, 0.0, -1.0]\nfov_y = 60.0\n\n[integrator]\nmax_depth = 2\n\n[[lights]]\nkind = \"spot\"\nposition = [0.2, 1.5, 0.0]\nlook_at = [0.4, 0.0, 0.1]\nintensity = [10.0, 10.0, 10.0]\ncutoff_angle = 30.0\nbeam_width = 15.0\n\n[[meshes]]\nfile = \"{}\"\n",
        asset("floor.gltf")
    );
    let built = build_toml("spot_floor", &toml);
    let out = render_built(&built, None);
    let light = DVec3::new(0.2, 1.5, 0.0);
    let axis = (DVec3::new(0.4, 0.0, 0.1) - light).normalize();
    let (w, h) = (out.width, out.height);
    let (mut inside, mut transition, mut outside) = (0, 0, 0);
    for y in 0..h {
        for x in 0..w {
            let pixel = u64::from(y * w + x);
            let mut expect = 0.0;
            for s in 0..built.settings.spp {
                let mut smp = Sampler::with_kind(built.settings.seed, pixel, u64::from(s), built.settings.sampler);
                let ray = built.scene.camera.sample_ray(x, y, &mut smp);
                let p = ray.o + ray.d * (-ray.o.y / ray.d.y);
                let to = light - p;
                let r2 = to.length_squared();
                let wi = to / r2.sqrt();
                let falloff = mitsuba_spot_falloff((-wi).dot(axis), 30.0, 15.0);
                match falloff {
                    f if f >= 1.0 => inside += 1,
                    f if f > 0.0 => transition += 1,
                    _ => outside += 1,
                }
                expect += 0.5 / PI * 10.0 * falloff * wi.y / r2 / f64::from(built.settings.spp);
            }
            let v = f64::from(out.rgba[(y * w + x) as usize][0]);
            // (Absolute part: 1e-6 of the peak, for the samples a hair inside the cutoff.)
            assert!((v - expect).abs() <= 2e-4 * expect + 5e-7, "pixel ({x}, {y}): {v} vs {expect}");
        }
    }
    eprintln!("spot: {inside} samples in the beam, {transition} in the transition, {outside} outside");
    assert!(
        inside > 100 && transition > 100 && outside > 100,
        "the view covers the whole profile"
    );
}

/// The sun with an angle on an unoccluded floor equals the delta sun (ρ E cos θ / π: the
/// vector irradiance of a uniform disc of directions is E along its axis).
#[test]
fn angle_sun_on_floor_equals_delta_sun() {
    let render = |angle: f64| {
        let toml = format!(
            "[film]\nwidth = 32\nheight = 24\nspp = 32\nseed = 4\n\n[camera]\nposition = [0.3, 2.0, 0.2]\nlook_at = [0.3, 0.0, 0.0]\nup = [0.0, 0.0, -1.0]\nfov_y = 50.0\n\n[integrator]\nmax_depth = 2\n\n[[lights]]\nkind = \"directional\"\ndirection = [0.6, -0.8, 0.0]\nirradiance = [2.0, 3.0, 4.0]\nangle = {angle}\n\n[[meshes]]\nfile = \"{}\"\n",
            asset("floor.gltf")
        );
        render_built(&build_toml(&format!("sun_angle_{angle}"), &toml), None)
    };
    let delta = render(0.0);
    let soft = render(8.0);
    let (a, va) = pixels(&soft);
    let (b, _) = pixels(&delta);
    for (i, e) in b.iter().enumerate() {
        let expect = 0.5 * [2.0, 3.0, 4.0][i % 3] * 0.8 / PI;
        assert!((e - expect).abs() < 1e-5 * expect, "delta sun {e} vs {expect}");
    }
    let zt = z_test(&a, &va, &b, &vec![0.0; b.len()], 0.01, 1e-6);
    eprintln!("angle sun vs delta sun: {zt:?}");
    assert!(zt.pass(), "{zt:?}");
}

/// The shadow of a sphere (a black sphere light) cast on the floor by a sun of angular
/// diameter 10° straight overhead, seen from just above the floor: a floor point is in the
/// umbra where the sun's disc (half-angle θ) lies inside the sphere's (angular radius γ),
/// lit where they are disjoint. Along the image's centre row, the band of partly lit
/// pixels (between 2% and 98% of full light) matches the band the small-angle disc-overlap
/// area predicts at the pixel centres, to within a pixel at each end.
#[test]
fn angle_sun_penumbra_matches_geometry() {
    let (w, h) = (96u32, 8u32);
    let toml = format!(
        "[film]\nwidth = {w}\nheight = {h}\nspp = 1024\nseed = 9\n\n[camera]\nposition = [0.0, 0.3, 0.0]\nlook_at = [0.0, 0.0, 0.0]\nup = [0.0, 0.0, -1.0]\nfov_y = 12.0\n\n[integrator]\nmax_depth = 2\n\n[[lights]]\nkind = \"directional\"\ndirection = [0.0, -1.0, 0.0]\nirradiance = [1.0, 1.0, 1.0]\nangle = 10.0\n\n[[lights]]\nkind = \"sphere\"\nposition = [0.0, 1.0, 0.0]\nradius = 0.1\nradiance = [0.0, 0.0, 0.0]\n\n[[meshes]]\nfile = \"{}\"\n",
        asset("floor.gltf")
    );
    let built = build_toml("sun_penumbra", &toml);
    let out = render_built(&built, None);
    let full = 0.5 / PI;
    let theta = 5.0f64.to_radians();
    // Visible fraction of the sun's disc from floor point at horizontal distance rho:
    // planar discs of radii theta (sun) and gamma (sphere) at centre distance beta.
    let visible = |rho: f64| {
        let dc = (rho * rho + 1.0).sqrt();
        let gamma = (0.1 / dc).asin();
        let beta = rho.atan2(1.0);
        let (r1, r2, d) = (theta, gamma, beta);
        let overlap = if d >= r1 + r2 {
            0.0
        } else if d <= (r2 - r1).abs() {
            PI * r1.min(r2).powi(2)
        } else {
            let a1 = ((d * d + r1 * r1 - r2 * r2) / (2.0 * d * r1)).clamp(-1.0, 1.0).acos();
            let a2 = ((d * d + r2 * r2 - r1 * r1) / (2.0 * d * r2)).clamp(-1.0, 1.0).acos();
            r1 * r1 * (a1 - a1.sin() * a1.cos()) + r2 * r2 * (a2 - a2.sin() * a2.cos())
        };
        1.0 - overlap / (PI * r1 * r1)
    };
    let y = h / 2;
    let (mut measured, mut predicted) = (Vec::new(), Vec::new());
    for x in 0..w {
        let ray = built.scene.camera.generate_ray(x, y, 0.5, 0.5);
        let p = ray.o + ray.d * (-ray.o.y / ray.d.y);
        let ratio = f64::from(out.rgba[(y * w + x) as usize][0]) / full;
        let partial = |f: f64| f > 0.02 && f < 0.98;
        if partial(ratio) {
            measured.push(x);
        }
        if partial(visible((p.x * p.x + p.z * p.z).sqrt())) {
            predicted.push(x);
        }
    }
    eprintln!("penumbra pixels: measured {measured:?}, predicted {predicted:?}");
    assert!(predicted.len() >= 10, "the penumbra spans several pixels: {predicted:?}");
    // Two bands (left and right of the umbra): compare their outer and inner ends.
    let ends = |v: &[u32]| {
        let left: Vec<u32> = v.iter().copied().filter(|&x| x < w / 2).collect();
        let right: Vec<u32> = v.iter().copied().filter(|&x| x >= w / 2).collect();
        [
            left.first().copied(),
            left.last().copied(),
            right.first().copied(),
            right.last().copied(),
        ]
    };
    for (m, p) in ends(&measured).iter().zip(ends(&predicted)) {
        let (Some(m), Some(p)) = (m, p) else {
            panic!("missing band end: measured {measured:?}, predicted {predicted:?}")
        };
        assert!(m.abs_diff(p) <= 1, "band end at {m}, geometry says {p}");
    }
}

/// The image's relative MSE estimated from its per-pixel variance of the mean.
fn rel_variance(out: &brume_render::RenderOutput) -> f64 {
    let (a, va) = pixels(out);
    a.iter().zip(&va).map(|(m, v)| v / (m * m + 1e-2)).sum::<f64>() / a.len() as f64
}

/// A cloud lit only by an HDRI with a small bright sun (2°) is about as clean as the same
/// cloud under an analytic directional light of the same irradiance plus the map's sky:
/// relMSE (from the per-pixel variance of the mean) at equal spp within 1.5×.
#[test]
fn hdri_sun_is_as_clean_as_the_analytic_sun() {
    let (w, h) = (512, 256);
    let sun = DVec3::new(0.4, 1.0, 0.3).normalize();
    let sky = 0.05f32;
    let sun_radiance = 5000.0f32;
    let texels = sky_with_sun(w, h, sky, sun, 2.0, sun_radiance);
    let map = write_map("cloud_sun_sky", w, h, &texels);
    // The sun's irradiance on a plane facing it, summed over the map's pixels.
    let mut e_sun = [0.0f64; 3];
    for j in 0..h {
        for k in 0..w {
            let t = texels(j, k);
            if t[0] > sky {
                let v = (j as f64 + 0.5) / h as f64;
                let d = direction((k as f64 + 0.5) / w as f64, v);
                let d_omega = (2.0 * PI / w as f64) * (PI / h as f64) * (PI * v).sin();
                for c in 0..3 {
                    e_sun[c] += f64::from(t[c] - [sky, sky * 0.9, sky * 0.8][c]) * d.dot(sun) * d_omega;
                }
            }
        }
    }
    let volume = "[[volumes]]\nfile = \"CLOUD\"\ndensity_scale = 15.0\nalbedo = [0.9, 0.9, 0.9]\nanisotropy = 0.3\n";
    let camera = "[camera]\nposition = [0.0, 1.1, 3.3]\nlook_at = [0.15, 0.9, -0.1]\nup = [0.0, 1.0, 0.0]\nfov_y = 40.0\n";
    let film = "[film]\nwidth = 40\nheight = 30\nspp = 32\nseed = 1\n";
    let fix = |s: String| s.replace("CLOUD", &asset("cloud.vdb"));
    let hdri = build_toml(
        "cloud_hdri",
        &fix(format!(
            "{film}\n{camera}\n[integrator]\nmax_depth = 16\n\n[environment]\nmap = \"{}\"\n\n{volume}",
            map.display()
        )),
    );
    let analytic = build_toml(
        "cloud_analytic",
        &fix(format!(
            "{film}\n{camera}\n[integrator]\nmax_depth = 16\n\n[environment]\nradiance = [{sky}, {}, {}]\n\n[[lights]]\nkind = \"directional\"\ndirection = [{}, {}, {}]\nirradiance = [{}, {}, {}]\n\n{volume}",
            sky * 0.9,
            sky * 0.8,
            -sun.x,
            -sun.y,
            -sun.z,
            e_sun[0],
            e_sun[1],
            e_sun[2]
        )),
    );
    let out_hdri = render_built(&hdri, None);
    let out_analytic = render_built(&analytic, None);
    let (r_hdri, r_analytic) = (rel_variance(&out_hdri), rel_variance(&out_analytic));
    // The two images agree too (the sun's 2° disc barely softens anything).
    let (a, va) = pixels(&out_hdri);
    let (b, vb) = pixels(&out_analytic);
    let mean_a = a.iter().sum::<f64>() / a.len() as f64;
    let mean_b = b.iter().sum::<f64>() / b.len() as f64;
    let zt = z_test(&a, &va, &b, &vb, 0.01, 1e-6);
    eprintln!(
        "HDRI sun vs analytic sun at 32 spp: relMSE {r_hdri:.3e} vs {r_analytic:.3e} (ratio {:.3}); means {mean_a:.5} vs {mean_b:.5}; {zt:?}",
        r_hdri / r_analytic
    );
    assert!(r_hdri < 1.5 * r_analytic, "the map's sun is noisier: {r_hdri} vs {r_analytic}");
    assert!((mean_a / mean_b - 1.0).abs() < 0.02, "means {mean_a} vs {mean_b}");
}

/// Bad maps: errors name the scene file, the key and the map's problem; non-finite and
/// negative pixels are counted, zeroed and reported.
#[test]
fn bad_maps_are_rejected_with_file_and_key() {
    let dir = scratch_dir("envmaps");
    let try_map = |name: &str, map: &str| -> String {
        let path = scratch_dir("scenes").join(format!("{name}.toml"));
        let toml = format!(
            "[film]\nwidth = 4\nheight = 4\nspp = 1\n\n[camera]\nposition = [0.0, 0.0, 3.0]\nlook_at = [0.0, 0.0, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 40.0\n\n[environment]\nmap = \"{map}\"\n"
        );
        std::fs::write(&path, toml).expect("write scene");
        match brume_scene::load_scene(&path) {
            Err(e) => e.to_string(),
            Ok(desc) => match brume_scene::build::build_scene(&desc) {
                Err(e) => e.to_string(),
                Ok(built) => format!("built; warnings: {:?}", built.warnings),
            },
        }
    };
    let missing = try_map("map_missing", &dir.join("nope.exr").display().to_string());
    assert!(missing.contains("environment.map") && missing.contains("nope.exr"), "{missing}");

    let not_exr = dir.join("not_an_exr.exr");
    std::fs::write(&not_exr, b"P6\n1 1\n255\n\0\0\0").expect("write");
    let message = try_map("map_not_exr", &not_exr.display().to_string());
    assert!(
        message.contains("environment.map") && message.contains("not_an_exr.exr"),
        "{message}"
    );

    let good = write_map("truncate_me", 64, 32, |j, k| [j as f32, k as f32, 1.0]);
    let bytes = std::fs::read(&good).expect("read");
    let truncated = dir.join("truncated.exr");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).expect("write");
    let message = try_map("map_truncated", &truncated.display().to_string());
    assert!(
        message.contains("environment.map") && message.contains("truncated.exr"),
        "{message}"
    );

    let message = try_map("map_png_name", "sky.png");
    assert!(
        message.contains("environment.map") && message.contains(".exr") && message.contains(".hdr"),
        "{message}"
    );

    // A Radiance file that is not one, and one cut short: the RGBE reader's message.
    let not_hdr = dir.join("not_radiance.hdr");
    std::fs::write(&not_hdr, b"P6\n1 1\n255\n\0\0\0").expect("write");
    let message = try_map("map_not_hdr", &not_hdr.display().to_string());
    assert!(
        message.contains("environment.map") && message.contains("not_radiance.hdr") && message.contains("#?RADIANCE"),
        "{message}"
    );
    let short_hdr = dir.join("short.hdr");
    std::fs::write(&short_hdr, b"#?RADIANCE\n\n-Y 4 +X 4\n\x80\x80\x80\x80").expect("write");
    let message = try_map("map_short_hdr", &short_hdr.display().to_string());
    assert!(
        message.contains("environment.map") && message.contains("short.hdr") && message.contains("scanline"),
        "{message}"
    );

    let nan = write_map("nan_pixels", 8, 4, |j, k| match (j, k) {
        (0, 0) => [f32::NAN, 1.0, 1.0],
        (1, 1) => [f32::INFINITY, -2.0, 1.0],
        _ => [1.0; 3],
    });
    let message = try_map("map_nan", &nan.display().to_string());
    assert!(
        message.contains("built") && message.contains("2 non-finite") && message.contains("1 negative"),
        "{message}"
    );

    // `radiance` and `map` exclude each other; `scale` needs a map.
    let path = scratch_dir("scenes").join("map_and_radiance.toml");
    let text = format!(
        "[film]\nwidth = 4\nheight = 4\nspp = 1\n\n[camera]\nposition = [0.0, 0.0, 3.0]\nlook_at = [0.0, 0.0, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 40.0\n\n[environment]\nmap = \"{}\"\nradiance = [1.0, 1.0, 1.0]\n",
        good.display()
    );
    std::fs::write(&path, text).expect("write");
    let message = brume_scene::load_scene(&path).expect_err("rejected").to_string();
    assert!(message.contains("environment.radiance") && message.contains("exclude"), "{message}");
    let path = scratch_dir("scenes").join("scale_without_map.toml");
    std::fs::write(
        &path,
        "[film]\nwidth = 4\nheight = 4\nspp = 1\n\n[camera]\nposition = [0.0, 0.0, 3.0]\nlook_at = [0.0, 0.0, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 40.0\n\n[environment]\nradiance = [1.0, 1.0, 1.0]\nscale = 2.0\n",
    )
    .expect("write");
    let message = brume_scene::load_scene(&path).expect_err("rejected").to_string();
    assert!(message.contains("environment.scale"), "{message}");
}

/// Bad light keys: each names the key and what was expected.
#[test]
fn bad_light_keys_are_rejected() {
    let try_light = |name: &str, light: &str| -> String {
        let path = scratch_dir("scenes").join(format!("{name}.toml"));
        let toml = format!(
            "[film]\nwidth = 4\nheight = 4\nspp = 1\n\n[camera]\nposition = [0.0, 0.0, 3.0]\nlook_at = [0.0, 0.0, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 40.0\n\n[[lights]]\n{light}\n"
        );
        std::fs::write(&path, toml).expect("write scene");
        brume_scene::load_scene(&path).expect_err("rejected").to_string()
    };
    let cases = [
        (
            "sphere_no_radius",
            "kind = \"sphere\"\nposition = [0.0, 1.0, 0.0]\nradiance = [1.0, 1.0, 1.0]",
            "lights[0].radius",
        ),
        (
            "sphere_zero_radius",
            "kind = \"sphere\"\nposition = [0.0, 1.0, 0.0]\nradius = 0.0\nradiance = [1.0, 1.0, 1.0]",
            "lights[0].radius",
        ),
        (
            "sphere_intensity",
            "kind = \"sphere\"\nposition = [0.0, 1.0, 0.0]\nradius = 1.0\nradiance = [1.0, 1.0, 1.0]\nintensity = [1.0, 1.0, 1.0]",
            "no `intensity` key in a sphere light",
        ),
        (
            "spot_beam_wider",
            "kind = \"spot\"\nposition = [0.0, 1.0, 0.0]\nlook_at = [0.0, 0.0, 0.0]\nintensity = [1.0, 1.0, 1.0]\ncutoff_angle = 20.0\nbeam_width = 25.0",
            "lights[0].beam_width",
        ),
        (
            "spot_same_point",
            "kind = \"spot\"\nposition = [0.0, 1.0, 0.0]\nlook_at = [0.0, 1.0, 0.0]\nintensity = [1.0, 1.0, 1.0]\ncutoff_angle = 20.0",
            "lights[0].look_at",
        ),
        (
            "sun_negative_angle",
            "kind = \"directional\"\ndirection = [0.0, -1.0, 0.0]\nirradiance = [1.0, 1.0, 1.0]\nangle = -1.0",
            "lights[0].angle",
        ),
        (
            "point_angle",
            "kind = \"point\"\nposition = [0.0, 1.0, 0.0]\nintensity = [1.0, 1.0, 1.0]\nangle = 1.0",
            "no `angle` key in a point light",
        ),
    ];
    for (name, light, expected) in cases {
        let message = try_light(name, light);
        assert!(message.contains(expected), "{name}: {message}");
    }
}

/// The ray marcher under a constant map (sampled by the map's distribution) matches it under
/// the same `radiance` (sampled by the phase function), with a sphere light and a sun with
/// an angle in both: the v2 lights reach `raymarch` too (z-test of two renders; the step's
/// bias is the same in both).
#[test]
fn raymarch_constant_map_equals_radiance() {
    let map = write_map("constant_rm", 16, 8, |_, _| [0.3, 0.4, 0.5]);
    let lights = "[[lights]]\nkind = \"sphere\"\nposition = [0.9, 0.5, 0.3]\nradius = 0.15\nradiance = [3.0, 3.0, 3.0]\n\n[[lights]]\nkind = \"directional\"\ndirection = [0.3, -1.0, 0.2]\nirradiance = [1.0, 1.0, 1.0]\nangle = 6.0\n";
    let integrator = "[integrator]\nkind = \"raymarch\"\nmax_depth = 2\nstep = 4.0\n";
    let with_map = scene(
        "rm_const_map",
        &format!("{integrator}\n[environment]\nmap = \"{}\"\n\n{lights}{FOG_BOX}", map.display()),
    );
    let with_radiance = scene(
        "rm_const_radiance",
        &format!("{integrator}\n[environment]\nradiance = [0.3, 0.4, 0.5]\n\n{lights}{FOG_BOX}"),
    );
    let render_rm = |built: &brume_scene::build::BuiltScene| {
        let mut settings = built.settings;
        // 32 spp: at 8, the sphere light's and the sun cone's rare samples put a pixel beyond
        // the Bonferroni bound depending on the streams (the map's bilinear sampling changed
        // them: z 5.6 at 8 spp, worst 3.3 and image-mean z 0.17 at 32).
        settings.spp = 32;
        brume_render::render(
            &built.scene,
            &brume_render::RayMarch { step: 4.0, max_depth: 2 },
            &settings,
            &|_| {},
        )
    };
    let (a, va) = pixels(&render_rm(&with_map));
    let (b, vb) = pixels(&render_rm(&with_radiance));
    let zt = z_test(&a, &va, &b, &vb, 0.01, 1e-6);
    eprintln!("raymarch, constant map vs radiance: {zt:?}");
    assert!(zt.pass(), "{zt:?}");
}

/// A Radiance `.hdr` map and an EXR holding the same values light a scene identically (bit
/// for bit): the RGBE pixels are chosen so that their values are exact in `f32`.
#[test]
fn radiance_hdr_map_equals_the_same_exr_map() {
    let (w, h) = (16, 8);
    let rgbe = |j: usize, k: usize| -> [u8; 4] {
        if j == 2 && (k == 5 || k == 6) {
            [255, 230, 200, 140] // a small bright sun, 16x the sky
        } else {
            [(100 + 8 * j) as u8, (120 + 4 * k) as u8, 180, 130]
        }
    };
    let mut bytes = format!("#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y {h} +X {w}\n").into_bytes();
    for j in 0..h {
        for k in 0..w {
            bytes.extend_from_slice(&rgbe(j, k));
        }
    }
    let hdr = scratch_dir("envmaps").join("same_as_exr.hdr");
    std::fs::write(&hdr, &bytes).expect("write hdr");
    let exr = write_map("same_as_hdr", w, h, |j, k| {
        let [r, g, b, e] = rgbe(j, k);
        let scale = 2f32.powi(i32::from(e) - 136);
        [f32::from(r) * scale, f32::from(g) * scale, f32::from(b) * scale]
    });
    let render = |name: &str, map: &PathBuf| {
        let built = scene(
            name,
            &format!(
                "[integrator]\nmax_depth = 8\n\n[environment]\nmap = \"{}\"\nrotate_y = 40.0\n{FOG_BOX}",
                map.display()
            ),
        );
        render_built(&built, Some(4))
    };
    let (a, b) = (render("map_hdr", &hdr), render("map_exr", &exr));
    assert!(a.rgba.iter().any(|p| p[0] > 0.0));
    assert_eq!(a.rgba, b.rgba, "the .hdr and the .exr map must give the same image");
}
