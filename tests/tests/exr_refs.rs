//! Reading the Mitsuba 3 reference images in `../shared/refs` with `brume_exr::read_exr`.

// In a test a panic is how a failure is reported.
#![allow(clippy::panic)]

use std::path::{Path, PathBuf};

fn refs_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/refs")
}

const NAMES: [&str; 4] = ["box_absorb", "cloud_sky", "cloud_sun", "cloud_sun_ss"];

#[test]
fn every_reference_and_variance_image_is_160_by_120_rgb() {
    for name in NAMES {
        for suffix in ["exr", "var.exr"] {
            let path = refs_dir().join(format!("{name}.{suffix}"));
            let image = brume_exr::read_exr(&path).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!((image.width, image.height), (160, 120), "{}", path.display());
            let names = image.channel_names();
            for required in ["B", "G", "R"] {
                assert!(names.contains(&required), "{}: channels {names:?}", path.display());
            }
            let mut sorted = names.clone();
            sorted.sort_unstable();
            assert_eq!(names, sorted, "channels are sorted by name");
            for channel in &image.channels {
                assert_eq!(channel.data.len(), 160 * 120, "{} {}", path.display(), channel.name);
            }
            let rgb = image.rgb().unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(rgb.len(), 160 * 120);
            assert!(rgb.iter().flatten().all(|v| v.is_finite() && *v >= 0.0), "{}", path.display());
        }
    }
}

#[test]
fn reference_channel_names_are_plain_rgb() {
    let image = brume_exr::read_exr(&refs_dir().join("cloud_sky.exr")).unwrap_or_else(|e| panic!("{e}"));
    let names = image.channel_names();
    // Mitsuba's hdrfilm writes R, G, B (and possibly A); nothing layered.
    assert!(
        names == ["B", "G", "R"] || names == ["A", "B", "G", "R"],
        "unexpected channels {names:?}"
    );
}

#[test]
fn cloud_sky_mean_matches_its_json() {
    let image = brume_exr::read_exr(&refs_dir().join("cloud_sky.exr")).unwrap_or_else(|e| panic!("{e}"));
    let rgb = image.rgb().unwrap_or_else(|e| panic!("{e}"));
    let mut sum = [0.0f64; 3];
    for pixel in &rgb {
        for (total, value) in sum.iter_mut().zip(pixel) {
            *total += f64::from(*value);
        }
    }
    let mean = sum.map(|total| total / rgb.len() as f64);

    let json_text = std::fs::read_to_string(refs_dir().join("cloud_sky.json")).unwrap_or_else(|e| panic!("{e}"));
    let json: serde_json::Value = serde_json::from_str(&json_text).unwrap_or_else(|e| panic!("{e}"));
    for (channel, measured) in mean.iter().enumerate() {
        let expected = json["mean_rgb"][channel].as_f64().unwrap_or(f64::NAN);
        let relative = (measured - expected).abs() / expected.abs();
        assert!(
            relative < 1e-4,
            "channel {channel}: mean {measured}, json {expected}, rel {relative}"
        );
    }
}

#[test]
fn variance_is_distinct_from_the_mean() {
    let mean = brume_exr::read_exr(&refs_dir().join("cloud_sun.exr")).unwrap_or_else(|e| panic!("{e}"));
    let var = brume_exr::read_exr(&refs_dir().join("cloud_sun.var.exr")).unwrap_or_else(|e| panic!("{e}"));
    assert_ne!(mean.channel("R"), var.channel("R"));
}
