//! Instancing (issue 17): volumes of one file and grid share the decoded grid and, where
//! the majorant's inputs agree, one majorant grid, counted once; the images are those of
//! distinct copies of the file bit for bit.

use std::path::PathBuf;

use brume_scene::build::BuiltScene;
use brume_tests::{asset, build_toml, render_built, scratch_dir};

/// Twelve instances (enough for the volume BVH) with distinct rotations, scales and
/// translations, some overlapping.
fn instance(i: usize) -> String {
    let (x, y) = ((i % 4) as f64 * 0.55 - 0.8, (i / 4) as f64 * 0.45 - 0.2);
    let scale = 0.7 + 0.05 * i as f64;
    format!(
        "transform = {{ translate = [{x}, {y}, {}], rotate = [{}, {}, {}], scale = {scale} }}",
        -0.1 * i as f64,
        7.0 * i as f64,
        23.0 * i as f64,
        -11.0 * i as f64
    )
}

const N: usize = 12;

fn header() -> String {
    String::from(
        "version = 2\n[film]\nwidth = 32\nheight = 24\nspp = 4\nseed = 5\n\
         [camera]\nposition = [0.0, 0.8, 5.0]\nlook_at = [0.0, 0.6, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 50.0\n\
         [environment]\nradiance = [0.3, 0.4, 0.5]\n\
         [[lights]]\nkind = \"directional\"\ndirection = [-0.3, -1.0, -0.2]\nirradiance = [2.0, 2.0, 2.0]\n",
    )
}

/// A scene of `N` instances, instance `i` reading `files(i)` with the keys `extra(i)`.
fn scene(files: impl Fn(usize) -> PathBuf, extra: impl Fn(usize) -> String) -> String {
    let mut text = header();
    for i in 0..N {
        text += &format!(
            "[[volumes]]\nfile = {:?}\nalbedo = [0.8, 0.7, 0.6]\n{}\n{}\n",
            files(i).display().to_string(),
            extra(i),
            instance(i)
        );
    }
    text
}

/// `N` distinct copies of `name` (so that nothing is shared between them), in a folder
/// of the test's own (`test`: tests run concurrently).
#[track_caller]
fn copies(test: &str, name: &str) -> Vec<PathBuf> {
    let dir = scratch_dir(test);
    (0..N)
        .map(|i| {
            let path = dir.join(format!("{i}_{name}"));
            std::fs::copy(asset(name), &path).unwrap_or_else(|e| panic!("{e}"));
            path
        })
        .collect()
}

fn distinct_majorants(built: &BuiltScene) -> usize {
    let media = &built.scene.media;
    (0..media.len())
        .filter(|&i| !(0..i).any(|j| media[i].majorant().shares_cells(media[j].majorant())))
        .count()
}

/// Renders both scenes and checks they agree bit for bit (and show something).
fn assert_same_image(shared: &BuiltScene, separate: &BuiltScene) {
    let (a, b) = (render_built(shared, None), render_built(separate, None));
    assert!(a.rgba.iter().any(|p| p[0] != a.rgba[0][0]), "the volumes are visible");
    assert!(a.rgba == b.rgba, "sharing changes no pixel");
    assert!(a.variance == b.variance, "sharing changes no variance");
    assert_eq!(a.stats.null_collisions, b.stats.null_collisions);
    assert_eq!(a.stats.real_collisions, b.stats.real_collisions);
}

#[test]
fn instances_share_one_grid_and_one_majorant_and_render_the_image_of_copies() {
    let cloud = PathBuf::from(asset("cloud.vdb"));
    let extra = |_| "density_scale = 30.0".to_owned();
    let shared = build_toml("shared", &scene(|_| cloud.clone(), extra));
    let files = copies("shared", "cloud.vdb");
    let separate = build_toml("separate", &scene(|i| files[i].clone(), extra));
    assert_eq!(shared.scene.media.len(), N);
    assert!(shared.scene.volume_bvh.is_some(), "rendered through the volume BVH");
    // One decode and one majorant build for the shared file; one each per copy.
    let (s, c) = (shared.grids, separate.grids);
    assert_eq!((s.files_opened, s.grids_decoded, s.majorants_built), (1, 1, 1), "{s:?}");
    assert_eq!((c.files_opened, c.grids_decoded, c.majorants_built), (N, N, N), "{c:?}");
    assert_eq!(distinct_majorants(&shared), 1);
    assert_eq!(distinct_majorants(&separate), N);
    // Memory counted once: one grid's and one majorant grid's bytes.
    let one = shared.scene.media[0].majorant().memory_bytes();
    assert!(one > 0);
    assert_eq!(s.majorant_bytes, one);
    assert_eq!(c.majorant_bytes, N * one);
    assert_eq!(c.grid_bytes, N * s.grid_bytes);
    assert_same_image(&shared, &separate);
}

#[test]
fn instances_with_another_extinction_scale_get_their_own_majorant() {
    let cloud = PathBuf::from(asset("cloud.vdb"));
    // Three extinction scales: density_scale 20 and 40, and 20 × extinction_color's largest
    // channel 2 = 40 again (same majorant; the channel ratios differ, which it does not read).
    let extra = |i: usize| match i % 3 {
        0 => "density_scale = 20.0".to_owned(),
        1 => "density_scale = 40.0".to_owned(),
        _ => "density_scale = 20.0\nextinction_color = [2.0, 1.0, 0.5]".to_owned(),
    };
    let shared = build_toml("scales", &scene(|_| cloud.clone(), extra));
    assert_eq!(shared.grids.grids_decoded, 1);
    assert_eq!(shared.grids.majorants_built, 2, "{:?}", shared.grids);
    assert_eq!(distinct_majorants(&shared), 2);
    let files = copies("scales", "cloud.vdb");
    let separate = build_toml("scales_separate", &scene(|i| files[i].clone(), extra));
    assert_eq!(separate.grids.majorants_built, N);
    assert_same_image(&shared, &separate);
}

#[test]
fn emitting_instances_share_where_the_floor_inputs_agree() {
    // fire.vdb: density and flame. Same transform for pairs (the floor depends on the voxel
    // size and the density-to-emission map), different emission_scale and albedo within a
    // pair (the floor's test reads neither): one majorant per pair.
    let fire = PathBuf::from(asset("fire.vdb"));
    let text = |files: &dyn Fn(usize) -> PathBuf| {
        let mut text = header();
        for i in 0..N {
            let pair = i / 2;
            text += &format!(
                "[[volumes]]\nfile = {:?}\ndensity_scale = 5.0\nalbedo = [{}, 0.5, 0.5]\nemission_grid = \"flame\"\nemission_scale = {}\n\
                 transform = {{ translate = [{}, {}, 0.0], rotate_y = {}, scale = {} }}\n",
                files(i).display().to_string(),
                0.2 + 0.05 * i as f64,
                1.0 + i as f64,
                (pair % 3) as f64 * 0.9 - 0.9,
                (pair / 3) as f64 * 1.0 - 0.2,
                30.0 * pair as f64,
                0.6 + 0.1 * pair as f64
            );
        }
        text
    };
    let shared = build_toml("fire_shared", &text(&|_| fire.clone()));
    assert_eq!(shared.grids.grids_decoded, 2, "density and flame once");
    assert_eq!(shared.grids.majorants_built, N / 2, "{:?}", shared.grids);
    assert_eq!(distinct_majorants(&shared), N / 2);
    let files = copies("fire", "fire.vdb");
    let separate = build_toml("fire_separate", &text(&|i| files[i].clone()));
    assert_eq!(separate.grids.majorants_built, N);
    assert_same_image(&shared, &separate);
}
