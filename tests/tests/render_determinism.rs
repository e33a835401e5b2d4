//! Same scene + seed + spp gives the same image: on any thread count, and whether the
//! scene was written in TOML or JSON.

use brume_render::{VolPath, render};
use brume_tests::{build_file, scratch_dir, shared};

fn render_with_threads(path: &std::path::Path, threads: usize) -> Vec<[f32; 4]> {
    render_with(path, threads, 4)
}

/// Renders `path` at `spp` on `threads` threads.
fn render_with(path: &std::path::Path, threads: usize, spp: u32) -> Vec<[f32; 4]> {
    let built = build_file(path);
    let mut settings = built.settings;
    settings.spp = spp;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
    let integrator = VolPath::new(built.integrator.max_depth);
    pool.install(|| render(&built.scene, &integrator, &settings, &|_| {})).rgba
}

fn bits(img: &[[f32; 4]]) -> Vec<u32> {
    img.iter().flat_map(|p| p.map(f32::to_bits)).collect()
}

#[test]
fn one_and_two_threads_are_bit_identical() {
    let scene = shared("scenes/cloud_sky.toml");
    let one = render_with_threads(&scene, 1);
    let two = render_with_threads(&scene, 2);
    assert!(one.iter().any(|p| p[0] > 0.0));
    assert_eq!(bits(&one), bits(&two));
}

/// From 16 spp on, a timed pilot pass orders the tiles (longest first): the order changes
/// with the timings, the image must not.
#[test]
fn pilot_scheduled_renders_are_bit_identical_on_any_thread_count() {
    let scene = shared("scenes/cloud_sky.toml");
    let one = render_with(&scene, 1, 16);
    assert!(one.iter().any(|p| p[0] > 0.0));
    for threads in [2, 3] {
        let other = render_with(&scene, threads, 16);
        assert_eq!(bits(&one), bits(&other), "{threads} threads");
    }
}

#[test]
fn toml_and_json_render_identically() {
    let toml_path = shared("scenes/cloud_sky.toml");
    let text = std::fs::read_to_string(&toml_path).expect("read");
    let value: toml::Value = toml::from_str(&text).expect("toml");
    let mut json = serde_json::to_value(&value).expect("json");
    // Paths are relative to the scene file: make the copy's asset path absolute.
    json["volumes"][0]["file"] = serde_json::Value::String(shared("assets/cloud.vdb").display().to_string());
    let json_path = scratch_dir("determinism").join("cloud_sky.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&json).expect("serialise")).expect("write");
    let a = render_with_threads(&toml_path, 2);
    let b = render_with_threads(&json_path, 2);
    assert_eq!(bits(&a), bits(&b));
}

/// With many volumes the media a ray crosses come from the volume BVH: the image must be
/// bit-identical to testing every medium's box directly.
#[test]
fn volume_bvh_matches_direct_box_tests() {
    let mut toml = String::from(
        "[film]\nwidth = 48\nheight = 36\nspp = 4\nseed = 3\n[camera]\nposition = [0.0, 1.0, 6.0]\nlook_at = [0.0, 1.0, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 50.0\n[integrator]\nmax_depth = 16\n[environment]\nradiance = [0.5, 0.5, 0.5]\n[[lights]]\nkind = \"directional\"\ndirection = [-0.3, -1.0, -0.2]\nirradiance = [2.0, 2.0, 2.0]\n",
    );
    for i in 0..12 {
        let (x, z) = (f64::from(i % 4) - 1.5, f64::from(i / 4) - 1.0);
        toml += &format!(
            "[[volumes]]\nfile = \"{}\"\ndensity_scale = {}\nalbedo = [0.8, 0.8, 0.8]\ntransform = {{ translate = [{x}, {}, {z}], rotate_y = {}, scale = 0.8 }}\n",
            brume_tests::asset("box.vdb"),
            1.0 + f64::from(i),
            0.2 * f64::from(i % 3),
            15.0 * f64::from(i)
        );
    }
    let mut built = brume_tests::build_toml("many_volumes", &toml);
    assert!(built.scene.volume_bvh.is_some(), "12 media should get a volume BVH");
    let integrator = VolPath::new(16);
    let with_bvh = render(&built.scene, &integrator, &built.settings, &|_| {});
    built.scene.volume_bvh = None;
    let direct = render(&built.scene, &integrator, &built.settings, &|_| {});
    assert!(with_bvh.stats.real_collisions > 0);
    assert_eq!(bits(&with_bvh.rgba), bits(&direct.rgba));
    assert_eq!(with_bvh.stats, direct.stats);
}
