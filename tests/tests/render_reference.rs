//! Renders of the shared scenes against their Mitsuba 3 references (mean + variance of
//! the mean), by per-pixel z-test with a Sidak correction at family-wise level 1%.

use brume_render::RenderOutput;
use brume_tests::{Reference, build_file, compare_with_reference, read_reference, render_built, shared};

/// Samples per pixel of the renders compared with the references: enough for the z-test to
/// see a 2% error in the density scale (the negative control below).
const SPP: u32 = 512;

fn reference(name: &str) -> Reference {
    read_reference(&shared(&format!("refs/{name}")))
}

/// Our per-pixel sample variance from a few hundred samples underestimates the variance
/// where contributions are rare events (grazing rays, thin wisps): the shared comparison
/// makes it robust by raising each value to its 3x3 neighbourhood mean.
fn compare(name: &str, out: &RenderOutput, r: &Reference) -> (brume_tests::stats::ZTest, f64, f64) {
    let c = compare_with_reference(name, out, r);
    (c.z_test, c.mean_ratio, c.rel_mse)
}

/// Renders `built` at `SPP` and asserts it passes the z-test against reference `reference`
/// with an image-mean ratio within `tolerance` of 1.
fn assert_matches(name: &str, built: &brume_scene::build::BuiltScene, reference_name: &str, tolerance: f64) {
    let out = render_built(built, Some(SPP));
    let (zt, ratio, _) = compare(name, &out, &reference(reference_name));
    assert!(zt.pass(), "{name}: {zt:?}");
    assert!((ratio - 1.0).abs() < tolerance, "{name}: mean ratio {ratio}");
}

#[test]
fn box_absorb_matches_mitsuba() {
    assert_matches("box_absorb", &build_file(&shared("scenes/box_absorb.toml")), "box_absorb", 0.002);
}

#[test]
fn cloud_sky_matches_mitsuba() {
    assert_matches("cloud_sky", &build_file(&shared("scenes/cloud_sky.toml")), "cloud_sky", 0.005);
}

#[test]
fn cloud_sun_matches_mitsuba() {
    assert_matches("cloud_sun", &build_file(&shared("scenes/cloud_sun.toml")), "cloud_sun", 0.005);
}

#[test]
fn cloud_sun_single_scattering_matches_mitsuba() {
    let mut built = build_file(&shared("scenes/cloud_sun.toml"));
    built.integrator.max_depth = 2;
    assert_matches("cloud_sun_ss", &built, "cloud_sun_ss", 0.005);
}

/// The negative control: the same comparison must reject a render whose density scale is
/// off by 2% (so the tests above can fail). A pure absorber shows it plainly; on the
/// bright, optically thick cloud_sky the same error changes the image by less than the
/// noise of a 512-spp render (its relMSE against the reference moves from 2.94e-4 to
/// 2.91e-4), so no test at this cost could see it there.
#[test]
fn density_scale_off_by_two_percent_fails_the_z_test() {
    let text = std::fs::read_to_string(shared("scenes/box_absorb.toml")).expect("read scene");
    let text = text
        .replace("density_scale = 2.0", "density_scale = 2.04")
        .replace("../assets/box.vdb", &brume_tests::asset("box.vdb"));
    let built = brume_tests::build_toml("box_absorb_off_by_2pc", &text);
    let out = render_built(&built, Some(SPP));
    let (zt, ratio, _) = compare("box_absorb_off_by_2pc", &out, &reference("box_absorb"));
    assert!(!zt.pass(), "a 2% density error went unnoticed: mean ratio {ratio}, {zt:?}");
}
