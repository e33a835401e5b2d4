//! Renders of the shared scenes against their Mitsuba 3 references (mean + variance of
//! the mean), by per-pixel z-test with a Sidak correction at family-wise level 1%.

use brume_render::RenderOutput;
use brume_tests::stats::{rel_mse, z_test};
use brume_tests::{build_file, render_built, shared, write_failure};

struct Reference {
    mean: Vec<[f32; 3]>,
    var: Vec<[f32; 3]>,
}

fn reference(name: &str) -> Reference {
    let mean = brume_exr::read_exr(&shared(&format!("refs/{name}.exr"))).expect("reference").rgb().expect("rgb");
    let var = brume_exr::read_exr(&shared(&format!("refs/{name}.var.exr"))).expect("variance").rgb().expect("rgb");
    Reference { mean, var }
}

/// Our per-pixel sample variance from a few dozen samples underestimates the variance
/// where contributions are rare events (grazing rays, thin wisps); both renderers use
/// delta tracking, so our per-sample variance is bounded below by the reference's:
/// var(ours) >= var(ref) * spp_ref / spp_ours.
fn compare(name: &str, out: &RenderOutput, r: &Reference, spp: u32, spp_ref: u32) -> (brume_tests::stats::ZTest, f64, f64) {
    let floor_scale = f64::from(spp_ref) / f64::from(spp);
    let (mut a, mut va, mut b, mut vb) = (vec![], vec![], vec![], vec![]);
    for i in 0..out.rgba.len() {
        for c in 0..3 {
            a.push(f64::from(out.rgba[i][c]));
            va.push(f64::from(out.variance[i][c]).max(f64::from(r.var[i][c]) * floor_scale));
            b.push(f64::from(r.mean[i][c]));
            vb.push(f64::from(r.var[i][c]));
        }
    }
    let zt = z_test(&a, &va, &b, &vb, 0.01, 1e-5);
    let mean_a = a.iter().sum::<f64>() / a.len() as f64;
    let mean_b = b.iter().sum::<f64>() / b.len() as f64;
    let rel = rel_mse(&a, &b);
    // The image means differ by a sum of independent pixel errors: a z-test of its own.
    let se_mean = (va.iter().zip(&vb).map(|(x, y)| x + y).sum::<f64>()).sqrt() / a.len() as f64;
    let z_mean = (mean_a - mean_b) / se_mean;
    eprintln!("{name}: mean ratio {:.5} (z = {z_mean:.2}), relMSE {rel:.3e}, {zt:?}", mean_a / mean_b);
    if !zt.pass() {
        let dir = write_failure(name, out, &r.mean);
        eprintln!("{name}: failure images in {}", dir.display());
    }
    (zt, mean_a / mean_b, rel)
}

#[test]
fn box_absorb_matches_mitsuba() {
    let built = build_file(&shared("scenes/box_absorb.toml"));
    let out = render_built(&built, Some(64));
    let (zt, ratio, _) = compare("box_absorb", &out, &reference("box_absorb"), 64, 8192);
    assert!(zt.pass(), "{zt:?}");
    assert!((ratio - 1.0).abs() < 0.002, "mean ratio {ratio}");
}

#[test]
fn cloud_sky_matches_mitsuba() {
    let built = build_file(&shared("scenes/cloud_sky.toml"));
    let out = render_built(&built, Some(128));
    let (zt, ratio, _) = compare("cloud_sky", &out, &reference("cloud_sky"), 128, 8192);
    assert!(zt.pass(), "{zt:?}");
    assert!((ratio - 1.0).abs() < 0.005, "mean ratio {ratio}");
}
