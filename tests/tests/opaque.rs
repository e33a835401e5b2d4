//! Work bounded by the image, not by the numbers: huge extinctions (a density scale of
//! 1e20, voxel values of 1e30, a volume scaled by 1e18, products that overflow f32) render
//! the opaque limit exactly, with bounded counters. Inputs are generated here
//! (`brume_tests::vdb_write`).

use brume_render::RenderOutput;
use brume_render::Sampler;
use brume_tests::vdb_write::{VdbSpec, write_vdb};
use brume_tests::{build_toml, density_integral, render_built, scratch_dir};

/// A 16³ box of value `value` (index 0..=15), voxel 1/16 m, centred on the origin.
fn box_vdb(name: &str, value: f32) -> String {
    let mut voxels = Vec::new();
    for x in 0..16 {
        for y in 0..16 {
            for z in 0..16 {
                voxels.push(([x, y, z], value));
            }
        }
    }
    let path = scratch_dir("opaque").join(format!("{name}.vdb"));
    let spec = VdbSpec {
        voxels,
        voxel_size: 1.0 / 16.0,
        translation: [-0.5; 3],
        ..VdbSpec::default()
    };
    write_vdb(&path, &spec);
    path.display().to_string()
}

/// A scene: the box (scaled by `scale` about the origin) seen from `3 · scale` on +z, in a
/// constant environment, 32x24 at 4 spp.
fn scene(name: &str, file: &str, density_scale: &str, albedo: f32, scale: f64) -> String {
    let pos = 2.2 * scale;
    format!(
        "[film]\nwidth = 32\nheight = 24\nspp = 4\nseed = 7\n[camera]\nposition = [{pos:e}, {:e}, {pos:e}]\nlook_at = [0.0, 0.0, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 40.0\n\
         [integrator]\nkind = \"volpath\"\nmax_depth = -1\n[environment]\nradiance = [0.5, 0.25, 1.0]\n\
         [[lights]]\nkind = \"directional\"\ndirection = [-0.4, -1.0, -0.3]\nirradiance = [3.0, 2.9, 2.7]\n\
         [[volumes]]\nfile = \"{file}\"\ndensity_scale = {density_scale}\nalbedo = [{albedo}, {albedo}, {albedo}]\ntransform = {{ scale = {scale:e} }}\n# {name}\n",
        0.5 * scale
    )
}

/// Renders, and checks each pixel of a pure absorber against the opaque limit: a sample
/// whose camera ray crosses positive density (an optical depth above 50 at these
/// extinctions, computed exactly from the grid) gives radiance 0 and alpha 1; one that
/// crosses none gives the environment and alpha 0. Returns the render.
fn check_opaque_absorber(name: &str, file: &str, density_scale: &str, sigma_per_unit: f64, scale: f64) -> RenderOutput {
    check_opaque_scene(name, &scene(name, file, density_scale, 0.0, scale), sigma_per_unit, 0)
}

/// [`check_opaque_absorber`] on a given scene (a pure absorber seen in an environment),
/// allowing up to `grazing` camera samples whose optical depth lies strictly between 0 and
/// 50 (their pixels are random, and left out).
fn check_opaque_scene(name: &str, text: &str, sigma_per_unit: f64, grazing: u32) -> RenderOutput {
    let built = build_toml(name, text);
    let out = render_built(&built, None);
    let scene = &built.scene;
    let medium = &scene.media[0];
    let env = scene.environment.expect("environment");
    let spp = built.settings.spp;
    let (mut covered, mut clear, mut grazed) = (0, 0, 0u32);
    for y in 0..out.height {
        for x in 0..out.width {
            let pixel = u64::from(y * out.width + x);
            let mut absorbed = 0u32;
            let mut indeterminate = false;
            for s in 0..spp {
                let mut smp = Sampler::with_kind(built.settings.seed, pixel, u64::from(s), built.settings.sampler);
                let ray = scene.camera.sample_ray(x, y, &mut smp);
                let tau = sigma_per_unit * density_integral(medium, &ray, 0.0, f64::INFINITY);
                if tau > 50.0 {
                    absorbed += 1;
                } else if tau > 0.0 {
                    grazed += 1;
                    indeterminate = true;
                    assert!(
                        grazed <= grazing,
                        "{name}: ray of pixel ({x}, {y}) grazes the medium (optical depth {tau}); move the camera"
                    );
                }
            }
            if indeterminate {
                continue;
            }
            let px = out.rgba[pixel as usize];
            let f = 1.0 - absorbed as f32 / spp as f32;
            let want = [env[0] * f, env[1] * f, env[2] * f, 1.0 - f];
            for c in 0..4 {
                assert!(
                    (px[c] - want[c]).abs() <= 1e-6,
                    "{name}: pixel ({x}, {y}) is {px:?}, the opaque limit is {want:?}"
                );
            }
            if absorbed == spp {
                covered += 1;
            } else if absorbed == 0 {
                clear += 1;
            }
        }
    }
    eprintln!("{name}: {covered} pixels covered, {clear} clear, stats {:?}", out.stats);
    assert!(
        covered > 50 && clear > 50,
        "{name}: the box must cover part of the image ({covered} covered, {clear} clear)"
    );
    assert_eq!(out.stats.nonfinite_samples, 0);
    // Bounded work: a handful of segments per camera sample, no null collisions to speak of.
    // (The cloud at 1e30 takes 671 per camera sample with Sobol samples: grazing rays walk
    // deep pieces; 5000 is the scattering checks' bound below.)
    let per_sample = out.stats.majorant_segments as f64 / out.stats.camera_samples as f64;
    assert!(per_sample < 5000.0, "{name}: {per_sample} majorant segments per camera sample");
    // Under one null collision per camera sample. (Not "no more nulls than reals": the
    // cloud's grazing samples make the count heavy-tailed, and the earlier bound held only
    // for seed 7 of the independent stream: its seeds 1-4 give 0.0-0.62 nulls per camera
    // sample, 0-3 per real collision; Sobol samples 0.03-0.35 per camera sample.)
    let nulls = out.stats.null_collisions as f64 / out.stats.camera_samples as f64;
    assert!(nulls < 1.0, "{name}: {nulls} null collisions per camera sample: {:?}", out.stats);
    out
}

#[test]
fn density_scale_1e20_absorber_is_the_opaque_limit() {
    let file = box_vdb("box1", 1.0);
    check_opaque_absorber("opaque_scale", &file, "1e20", 1e20, 1.0);
}

#[test]
fn voxel_value_1e30_absorber_is_the_opaque_limit() {
    let file = box_vdb("box1e30", 1e30);
    check_opaque_absorber("opaque_voxel", &file, "1.0", 1e30, 1.0);
}

#[test]
fn overflowing_extinction_absorber_is_the_opaque_limit() {
    // 3e38 · 1e30 overflows f32: the extinction saturates at f32::MAX, never inf or NaN.
    let file = box_vdb("box1e30b", 1e30);
    check_opaque_absorber("opaque_overflow", &file, "3e38", 3e68, 1.0);
}

#[test]
fn transform_scale_1e18_absorber_is_the_opaque_limit() {
    // Optical depth per unit density: density_scale 1 over a box 1e18 m wide.
    let file = box_vdb("box1b", 1.0);
    check_opaque_absorber("opaque_transform", &file, "1.0", 1.0, 1e18);
}

/// A scattering medium at huge extinction finishes with bounded counters: the walk inside
/// takes real collisions only (minorant accepts), light does not get in.
fn check_scattering(name: &str, file: &str, density_scale: &str, scale: f64) {
    check_scattering_scene(name, &scene(name, file, density_scale, 0.8, scale));
}

/// [`check_scattering`] on a given scene.
fn check_scattering_scene(name: &str, text: &str) {
    let built = build_toml(name, text);
    let out = render_built(&built, None);
    let s = out.stats;
    eprintln!("{name}: {s:?}, null/real {:.4}", s.null_per_real());
    assert!(s.real_collisions > 1000, "{name}: {s:?}");
    // Bounded work per camera sample. The count is heavy-tailed (a few grazing paths take
    // thousands of null collisions): the earlier "under 0.1 per real collision" held for
    // seed 7 of the independent stream only; at 1e20 its seeds 1-3 give 29-65 per real
    // (33-75 per camera sample), Sobol samples 6-47 per real (7-56 per camera sample).
    let nulls = s.null_collisions as f64 / s.camera_samples as f64;
    assert!(
        nulls < 200.0,
        "{name}: {nulls} null collisions per camera sample ({} per real)",
        s.null_per_real()
    );
    let segments_per_sample = s.majorant_segments as f64 / s.camera_samples as f64;
    assert!(
        segments_per_sample < 5000.0,
        "{name}: {segments_per_sample} segments per camera sample"
    );
    // Heavy-tailed too (shadow rays grazing the cloud's zeros at 1e20 take thousands of
    // lookups): "under 10" held for seed 7 of the independent stream only (0.0), its seeds
    // 1-5 give 0-201 per shadow ray and Sobol samples 8-148. The bound is the no-hang one.
    let shadow = s.shadow_collisions as f64 / s.shadow_rays.max(1) as f64;
    assert!(shadow < 2000.0, "{name}: {shadow} ratio-tracking lookups per shadow ray");
    assert_eq!(s.nonfinite_samples, 0);
}

#[test]
fn scattering_at_huge_extinction_has_bounded_counters() {
    let file = box_vdb("box1s", 1.0);
    check_scattering("scatter_scale", &file, "1e20", 1.0);
    let file = box_vdb("box1e30s", 1e30);
    check_scattering("scatter_voxel", &file, "1.0", 1.0);
    check_scattering("scatter_transform", &box_vdb("box1t", 1.0), "1.0", 1e18);
}

/// The shared cloud (OpenVDB, density zeros on the index planes x = 0 and z = 0, where
/// f32 lookup points are dense) as a pure absorber or a scatterer at `density_scale`,
/// seen from the default scene's camera under its sun and sky (`scenes/cloud.toml` at
/// 32x24, 4 spp).
fn cloud_scene(name: &str, density_scale: &str, albedo: f32) -> String {
    format!(
        "[film]\nwidth = 32\nheight = 24\nspp = 4\nseed = 7\n[camera]\nposition = [0.0, 1.1, 3.3]\nlook_at = [0.15, 0.9, -0.1]\nup = [0.0, 1.0, 0.0]\nfov_y = 40.0\n\
         [integrator]\nkind = \"volpath\"\nmax_depth = 64\n[environment]\nradiance = [0.05, 0.06, 0.09]\n\
         [[lights]]\nkind = \"directional\"\ndirection = [-0.4, -1.0, -0.3]\nirradiance = [3.0, 2.9, 2.7]\n\
         [[volumes]]\nfile = \"{}\"\ndensity_scale = {density_scale}\nalbedo = [{albedo}, {albedo}, {albedo}]\nanisotropy = 0.3\n# {name}\n",
        brume_tests::asset("cloud.vdb")
    )
}

#[test]
fn cloud_1e20_absorber_is_the_opaque_limit() {
    for (scale, sigma) in [("1e20", 1e20), ("1e30", 1e30)] {
        let name = format!("opaque_cloud_{scale}");
        check_opaque_scene(&name, &cloud_scene(&name, scale, 0.0), sigma, 4);
    }
}

/// The cloud under its sun at 1e18 .. 3e38 (was: 7 null collisions per real one at 1e18,
/// 151 at 1e20 and ~1,400 ratio-tracking lookups per shadow ray grazing a zero on x = 0;
/// no end at 1e30).
#[test]
fn cloud_at_huge_extinction_has_bounded_counters() {
    for scale in ["1e18", "1e20", "1e30", "3e38"] {
        let name = format!("scatter_cloud_{scale}");
        check_scattering_scene(&name, &cloud_scene(&name, scale, 0.9));
    }
}

/// The box emitting its own density (`emission_grid = "density"`): with emission
/// proportional to extinction, `L = ∫ Le T dt = (emission_scale / density_scale) (1 - T)`
/// plus the environment times `T`, so an opaque emitter radiates `emission_scale /
/// density_scale` (the scene format's convention: emission per metre, not multiplied by
/// sigma_a). Returns the scene text.
fn emissive_scene(name: &str, file: &str, density_scale: &str) -> String {
    scene(name, file, density_scale, 0.0, 1.0) + "emission_grid = \"density\"\nemission_scale = 1.0\n"
}

/// An emissive medium at 1e20 takes the same bounded refined walk (it used to stay on the
/// coarse cells and hang): the opaque limit, radiating 1e-20 — the absorber's image within
/// 1e-6 — with bounded counters.
#[test]
fn emissive_1e20_is_the_opaque_emitter_limit() {
    let file = box_vdb("box1e", 1.0);
    let name = "opaque_emissive";
    let out = check_opaque_scene(name, &emissive_scene(name, &file, "1e20"), 1e20, 0);
    assert!(out.stats.real_collisions > 300, "{:?}", out.stats);
}

/// At density_scale 1e3 (optical depth ~1000 across the box: refined, thick cells) the
/// covered pixels radiate `1 / 1e3` on average (the environment is fully absorbed):
/// emission is still gathered on the refined segments, unbiased.
#[test]
fn opaque_emitter_radiates_emission_over_extinction() {
    let file = box_vdb("box1e3", 1.0);
    let name = "emissive_1e3";
    let built = build_toml(name, &emissive_scene(name, &file, "1e3"));
    let out = render_built(&built, None);
    let medium = &built.scene.media[0];
    let (mut n, mut sum, mut sum2) = (0u32, 0.0f64, 0.0f64);
    for y in 0..out.height {
        for x in 0..out.width {
            let pixel = u64::from(y * out.width + x);
            let covered = (0..built.settings.spp).all(|s| {
                let mut smp = Sampler::with_kind(built.settings.seed, pixel, u64::from(s), built.settings.sampler);
                let ray = built.scene.camera.sample_ray(x, y, &mut smp);
                1e3 * density_integral(medium, &ray, 0.0, f64::INFINITY) > 50.0
            });
            if covered {
                let v = f64::from(out.rgba[pixel as usize][0]);
                n += 1;
                sum += v;
                sum2 += v * v;
            }
        }
    }
    let mean = sum / f64::from(n);
    let se = ((sum2 / f64::from(n) - mean * mean) / f64::from(n)).max(0.0).sqrt();
    eprintln!(
        "{name}: {n} covered pixels, mean {mean:e} (expected 1e-3), standard error {se:e}, {:?}",
        out.stats
    );
    assert!(n > 50, "{n} covered pixels");
    assert!((mean - 1e-3).abs() <= 4.0 * se + 1e-7, "mean {mean} vs 1e-3 (se {se})");
    let segments = out.stats.majorant_segments as f64 / out.stats.camera_samples as f64;
    assert!(segments < 200.0, "{segments} segments per sample");
}
