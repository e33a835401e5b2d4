//! Adaptive sampling and progressive output (issue 15): the adaptive image is unbiased (a
//! z-test against the Mitsuba reference), deterministic on any thread count, exactly the
//! uniform render where every block reaches the cap; progressive passes end in the image of
//! a render without them, bit for bit.

use std::sync::Mutex;
use std::time::Duration;

use brume_render::{Adaptive, Aov, AovSet, Progressive, RenderControls, RenderOutput, VolPath, render, render_with};
use brume_scene::build::BuiltScene;
use brume_tests::{asset, build_file, build_toml, compare_with_reference, read_reference, shared};

/// shared/scenes/cloud_sun.toml at another size and spp.
fn small_cloud_sun(width: u32, height: u32, spp: u32) -> BuiltScene {
    let text = std::fs::read_to_string(shared("scenes/cloud_sun.toml")).expect("cloud_sun.toml");
    let text = text
        .replace("width  = 160", &format!("width  = {width}"))
        .replace("height = 120", &format!("height = {height}"))
        .replace("spp    = 256", &format!("spp    = {spp}"))
        .replace("\"../assets/", &format!("\"{}/", asset("").trim_end_matches('/')));
    build_toml(&format!("cloud_sun_{width}x{height}"), &text)
}

fn adaptive_render(built: &BuiltScene, spp: u32, threshold: f64, min_spp: u32, threads: usize) -> RenderOutput {
    let mut settings = built.settings;
    settings.spp = spp;
    let controls = RenderControls {
        adaptive: Some(Adaptive { threshold, min_spp }),
        ..RenderControls::default()
    };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
    pool.install(|| {
        render_with(
            &built.scene,
            &VolPath::new(built.integrator.max_depth),
            &settings,
            &controls,
            &|_| {},
        )
    })
}

/// cloud_sun adaptively (16 .. 512 spp at 3% relative error): the z-test against the
/// reference passes (the counts come from a discarded pilot, so the image is unbiased), and
/// the spp map is constant on 4x4 blocks, within [min_spp, cap], and not uniform.
#[test]
fn adaptive_cloud_sun_passes_the_z_test() {
    let built = build_file(&shared("scenes/cloud_sun.toml"));
    let out = adaptive_render(&built, 512, 0.03, 16, 2);
    let map = out.spp_map.as_ref().expect("an spp map");
    let w = out.width as usize;
    for (i, &n) in map.iter().enumerate() {
        let (x, y) = (i % w, i / w);
        assert!((16..=512).contains(&n), "pixel ({x}, {y}): {n} spp");
        let corner = (y / 4 * 4) * w + x / 4 * 4;
        assert_eq!(n, map[corner], "pixel ({x}, {y}) differs from its block");
    }
    let (min, max) = (map.iter().min().copied().unwrap_or(0), map.iter().max().copied().unwrap_or(0));
    let mean = map.iter().map(|&n| f64::from(n)).sum::<f64>() / map.len() as f64;
    let c = compare_with_reference("cloud_sun_adaptive", &out, &read_reference(&shared("refs/cloud_sun")));
    eprintln!(
        "adaptive cloud_sun: spp {min} .. {max}, mean {mean:.1}; {:?}, mean ratio {}, relMSE {:.3e}",
        c.z_test, c.mean_ratio, c.rel_mse
    );
    assert!(min < max, "the threshold should differ between blocks: spp {min} .. {max}");
    assert!(c.z_test.pass(), "{:?}", c.z_test);
    assert!((c.mean_ratio - 1.0).abs() < 0.005, "mean ratio {}", c.mean_ratio);
}

/// The same image and spp map on 1 and 2 threads; where the threshold is never met every
/// block gets the cap and the image is the uniform render's, bit for bit.
#[test]
fn adaptive_is_deterministic_and_exact_at_the_cap() {
    let built = small_cloud_sun(48, 36, 64);
    let a = adaptive_render(&built, 64, 0.05, 8, 1);
    let b = adaptive_render(&built, 64, 0.05, 8, 2);
    assert_eq!(a.rgba, b.rgba);
    assert_eq!(a.spp_map, b.spp_map);
    let tiny = adaptive_render(&built, 32, 1e-9, 8, 2);
    // A threshold of 1e-9 sends every block with any noise to the cap; a block whose pilot
    // saw none at all (the constant sky around the cloud) has nothing to estimate and stays
    // at the minimum.
    let map = tiny.spp_map.as_ref().expect("map");
    assert!(map.iter().all(|&n| n == 32 || n == 8), "{map:?}");
    let capped = map.iter().filter(|&&n| n == 32).count();
    assert!(capped > map.len() / 4, "{capped} of {} pixels at the cap", map.len());
    let mut settings = built.settings;
    settings.spp = 32;
    let uniform = render(&built.scene, &VolPath::new(built.integrator.max_depth), &settings, &|_| {});
    for (i, &n) in map.iter().enumerate() {
        if n == 32 {
            assert_eq!(tiny.rgba[i], uniform.rgba[i], "pixel {i}");
            assert_eq!(tiny.variance[i], uniform.variance[i], "pixel {i}");
        }
    }
}

/// Progressive passes (a snapshot after every pass): the snapshots' sample counts grow, and
/// the final image, variance, AOVs and spp map equal a render without passes bit for bit.
#[test]
fn progressive_passes_end_in_the_same_image() {
    let built = small_cloud_sun(40, 30, 24);
    let integrator = VolPath::new(built.integrator.max_depth);
    for adaptive in [
        None,
        Some(Adaptive {
            threshold: 0.05,
            min_spp: 4,
        }),
    ] {
        let seen = Mutex::new(Vec::<(u32, f32)>::new());
        let snapshot = |out: &RenderOutput, spp: u32| {
            if let Ok(mut s) = seen.lock() {
                s.push((spp, out.rgba[0][0]));
            }
        };
        let base = RenderControls {
            aovs: AovSet::of(&[Aov::Depth, Aov::Albedo]),
            adaptive,
            progressive: None,
        };
        let progressive = RenderControls {
            progressive: Some(Progressive {
                every: Duration::ZERO,
                snapshot: &snapshot,
            }),
            ..base
        };
        let a = render_with(&built.scene, &integrator, &built.settings, &base, &|_| {});
        let b = render_with(&built.scene, &integrator, &built.settings, &progressive, &|_| {});
        assert_eq!(a.rgba, b.rgba);
        assert_eq!(a.variance, b.variance);
        assert_eq!(a.stats, b.stats);
        assert_eq!(a.spp_map, b.spp_map);
        for ((na, pa), (nb, pb)) in a.aovs.channels.iter().zip(&b.aovs.channels) {
            assert_eq!(na, nb);
            assert!(pa.iter().zip(pb).all(|(x, y)| x.to_bits() == y.to_bits()), "{na}");
        }
        let seen = seen.into_inner().unwrap_or_default();
        assert!(!seen.is_empty(), "no snapshot");
        assert!(seen.windows(2).all(|w| w[0].0 < w[1].0), "snapshot counts {seen:?}");
        assert!(seen.last().is_some_and(|s| s.0 < 24), "a snapshot after the last pass: {seen:?}");
    }
}
