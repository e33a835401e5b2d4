//! brume-scene accepts the shared scenes with the contract's meanings, TOML and JSON load
//! identically, and the documented defaults and extensions hold.

// In a test a panic is how a failure is reported.
#![allow(clippy::panic)]

use std::path::{Path, PathBuf};

use brume_scene::{
    IntegratorDesc, IntegratorKind, LightDesc, PhaseDesc, SceneDesc, SceneFormat, TransformDesc, load_scene, parse_scene_str,
};
use glam::DVec3;

fn shared(relative: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared").join(relative)
}

fn load(path: &Path) -> SceneDesc {
    load_scene(path).unwrap_or_else(|e| panic!("{e}"))
}

/// The JSON form of a TOML scene, converted through `toml::Value`.
fn toml_to_json(toml_text: &str) -> String {
    let value: toml::Value = toml::from_str(toml_text).unwrap_or_else(|e| panic!("{e}"));
    serde_json::to_string_pretty(&value).unwrap_or_else(|e| panic!("{e}"))
}

const SHARED_SCENES: [&str; 3] = ["box_absorb", "cloud_sky", "cloud_sun"];

#[test]
fn box_absorb_loads_with_its_values() {
    let path = shared("scenes/box_absorb.toml");
    let scene = load(&path);
    let folder = shared("scenes");
    assert_eq!(scene.source, path);
    assert_eq!(
        (scene.film.width, scene.film.height, scene.film.spp, scene.film.seed),
        (160, 120, 64, 0)
    );
    assert_eq!(scene.film.output, Some(folder.join("box_absorb.exr")));
    assert_eq!(scene.camera.position, [0.0, 0.5, 3.0]);
    assert_eq!(scene.camera.look_at, [0.0, 0.5, 0.0]);
    assert_eq!(scene.camera.up, [0.0, 1.0, 0.0]);
    assert_eq!(scene.camera.projection, brume_scene::ProjectionDesc::Perspective { fov_y: 40.0 });
    assert_eq!(
        scene.integrator,
        IntegratorDesc {
            kind: IntegratorKind::VolPath,
            max_depth: 64,
            step: 0.5,
            emission_nee: true,
        }
    );
    assert_eq!(scene.environment.as_ref().map(|e| e.radiance), Some([0.8, 0.9, 1.0]));
    assert!(scene.lights.is_empty());
    assert!(scene.meshes.is_empty());
    let [volume] = scene.volumes.as_slice() else {
        panic!("one volume expected")
    };
    assert_eq!(volume.file, folder.join("../assets/box.vdb"));
    assert!(volume.file.is_file());
    assert_eq!(volume.density_grid.as_deref(), Some("density"));
    assert_eq!(volume.density_scale, 2.0);
    assert_eq!(volume.albedo, [0.0; 3]);
    assert_eq!(volume.phase, PhaseDesc::Hg { g: 0.0 });
    assert_eq!(volume.emission_grid, None);
    assert_eq!((volume.emission_scale, volume.emission_color), (1.0, [1.0; 3]));
    assert_eq!(volume.transform, TransformDesc::IDENTITY);
    assert_eq!(volume.key, "volumes[0]");
}

#[test]
fn cloud_sky_and_cloud_sun_load_with_their_values() {
    for name in ["cloud_sky", "cloud_sun"] {
        let scene = load(&shared(&format!("scenes/{name}.toml")));
        let folder = shared("scenes");
        assert_eq!(
            (scene.film.width, scene.film.height, scene.film.spp, scene.film.seed),
            (160, 120, 256, 0)
        );
        assert_eq!(scene.film.output, Some(folder.join(format!("{name}.exr"))));
        assert_eq!(scene.camera.position, [0.0, 1.1, 3.3]);
        assert_eq!(scene.camera.look_at, [0.15, 0.9, -0.1]);
        assert_eq!(scene.camera.projection, brume_scene::ProjectionDesc::Perspective { fov_y: 40.0 });
        assert_eq!(scene.integrator.kind, IntegratorKind::VolPath);
        assert_eq!(scene.integrator.max_depth, 64);
        assert_eq!(scene.environment.as_ref().map(|e| e.radiance), Some([0.05, 0.05, 0.08]));
        assert_eq!(
            scene.lights,
            [LightDesc::Directional {
                direction: [-0.4, -1.0, -0.3],
                irradiance: [3.0; 3]
            }]
        );
        let [volume] = scene.volumes.as_slice() else {
            panic!("one volume expected")
        };
        assert_eq!(volume.file, folder.join("../assets/cloud.vdb"));
        assert_eq!(volume.density_scale, 15.0);
        assert_eq!(volume.albedo, [0.9; 3]);
        assert_eq!(volume.phase, PhaseDesc::Hg { g: 0.3 });
        assert_eq!(volume.emission_grid, None);
        match name {
            "cloud_sky" => assert!(scene.meshes.is_empty()),
            _ => {
                let [mesh] = scene.meshes.as_slice() else {
                    panic!("one mesh expected")
                };
                assert_eq!(mesh.file, folder.join("../assets/floor.gltf"));
                assert_eq!(mesh.transform, TransformDesc::IDENTITY);
                assert_eq!(mesh.base_color_override, None);
                assert_eq!(mesh.key, "meshes[0]");
            }
        }
    }
}

#[test]
fn toml_and_json_give_identical_scenes() {
    for name in SHARED_SCENES {
        let toml_path = shared(&format!("scenes/{name}.toml"));
        let from_toml = load(&toml_path);
        let json_text = toml_to_json(&std::fs::read_to_string(&toml_path).unwrap_or_else(|e| panic!("{e}")));
        // The JSON stands beside the TOML, so relative paths resolve the same way.
        let json_path = shared(&format!("scenes/{name}.json"));
        let mut from_json = parse_scene_str(&json_text, SceneFormat::Json, &json_path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(from_json.source, json_path);
        from_json.source = from_toml.source.clone();
        assert_eq!(from_json, from_toml, "{name}");
    }
}

#[test]
fn a_json_file_loads_from_disk() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let text = std::fs::read_to_string(shared("scenes/cloud_sun.toml")).unwrap_or_else(|e| panic!("{e}"));
    let text = text.replace("../assets/", &format!("{}/", shared("assets").display()));
    let json_path = dir.path().join("cloud_sun.JSON");
    std::fs::write(&json_path, toml_to_json(&text)).unwrap_or_else(|e| panic!("{e}"));
    let scene = load(&json_path);
    assert_eq!(scene.film.output, Some(dir.path().join("cloud_sun.exr")));
    assert_eq!(scene.meshes.len(), 1);
}

/// Every key the format knows, with non-default values.
fn full_scene() -> String {
    let assets = shared("assets");
    format!(
        r#"
[film]
width = 8
height = 65536
spp = 1
seed = 9007199254740993
output = "renders/full.exr"

[camera]
position = [1, 2, 3]
look_at = [0.0, 0.0, 0.0]
up = [0.0, 0.0, 1.0]
fov_y = 179.5

[integrator]
kind = "raymarch"
max_depth = -1
step = 0.25

[environment]
radiance = [0.0, 0.0, 0.0]

[[lights]]
kind = "point"
position = [1.0, 3.0, 1.0]
intensity = [10.0, 0.0, 1e3]

[[lights]]
kind = "directional"
direction = [0.0, -1.0, 0.0]
irradiance = [0.0, 0.0, 0.0]

[[volumes]]
file = "{assets}/fire.vdb"
density_scale = 0
albedo = [1.0, 0.5, 0.0]
anisotropy = -0.999
emission_grid = "flame"
emission_scale = 2.5
emission_color = [1.0, 0.5, 0.1]
transform = {{ translate = [1.0, 2.0, 3.0], rotate_y = 90.0, scale = 2.0 }}

[[volumes]]
file = "{assets}/cloud.vdb"
density_scale = 1e-3
albedo = [0.5, 0.5, 0.5]
emission_grid = "density"
transform = {{ rotate_y = -30 }}

[[meshes]]
file = "{assets}/suzanne.glb"
transform = {{ scale = 0.5 }}
material = {{ base_color = [0.8, 0.1, 1.0] }}
"#,
        assets = assets.display()
    )
}

#[test]
fn every_key_loads_and_matches_json() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let path = dir.path().join("full.toml");
    std::fs::write(&path, full_scene()).unwrap_or_else(|e| panic!("{e}"));
    let scene = load(&path);

    assert_eq!(scene.film.height, 65536);
    assert_eq!(scene.film.seed, 9_007_199_254_740_993);
    assert_eq!(scene.film.output, Some(dir.path().join("renders/full.exr")));
    assert_eq!(scene.camera.position, [1.0, 2.0, 3.0]);
    assert_eq!(
        scene.integrator,
        IntegratorDesc {
            kind: IntegratorKind::RayMarch,
            max_depth: u32::MAX,
            step: 0.25,
            emission_nee: true,
        }
    );
    assert_eq!(scene.environment.as_ref().map(|e| e.radiance), Some([0.0; 3]));
    assert_eq!(
        scene.lights,
        [
            LightDesc::Point {
                position: [1.0, 3.0, 1.0],
                intensity: [10.0, 0.0, 1000.0]
            },
            LightDesc::Directional {
                direction: [0.0, -1.0, 0.0],
                irradiance: [0.0; 3]
            },
        ]
    );
    let fire = &scene.volumes[0];
    assert_eq!(fire.density_grid, None, "density_grid is optional");
    assert_eq!(fire.density_scale, 0.0);
    assert_eq!(fire.albedo, [1.0, 0.5, 0.0]);
    assert_eq!(fire.phase, PhaseDesc::Hg { g: -0.999 });
    assert_eq!(fire.emission_grid.as_deref(), Some("flame"));
    assert_eq!((fire.emission_scale, fire.emission_color), (2.5, [1.0, 0.5, 0.1]));
    assert_eq!(fire.transform, TransformDesc::v1([1.0, 2.0, 3.0], 90.0, 2.0));
    let cloud = &scene.volumes[1];
    assert_eq!((cloud.emission_scale, cloud.emission_color), (1.0, [1.0; 3]), "emission defaults");
    assert_eq!(cloud.transform, TransformDesc::v1([0.0; 3], -30.0, 1.0));
    assert_eq!(cloud.key, "volumes[1]");
    let mesh = &scene.meshes[0];
    assert_eq!(mesh.transform, TransformDesc::v1([0.0; 3], 0.0, 0.5));
    assert_eq!(mesh.base_color_override, Some([0.8, 0.1, 1.0]));

    // The seed is above 2^53: JSON must carry it as an integer, not a double.
    let json = toml_to_json(&full_scene());
    let mut from_json = parse_scene_str(&json, SceneFormat::Json, &path).unwrap_or_else(|e| panic!("{e}"));
    from_json.source = scene.source.clone();
    assert_eq!(from_json, scene);
}

#[test]
fn optional_tables_and_keys_take_their_defaults() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let minimal =
        "[film]\nwidth = 4\nheight = 3\nspp = 2\n\n[camera]\nposition = [0, 0, 1]\nlook_at = [0, 0, 0]\nup = [0, 1, 0]\nfov_y = 30\n";
    let path = dir.path().join("minimal.toml");
    std::fs::write(&path, minimal).unwrap_or_else(|e| panic!("{e}"));
    let scene = load(&path);
    assert_eq!(scene.film.seed, 0);
    assert_eq!(scene.film.output, None);
    assert_eq!(scene.integrator, IntegratorDesc::DEFAULT);
    assert_eq!(
        scene.integrator,
        IntegratorDesc {
            kind: IntegratorKind::VolPath,
            max_depth: 64,
            step: 0.5,
            emission_nee: true,
        }
    );
    assert_eq!(scene.environment, None);
    assert!(scene.lights.is_empty() && scene.volumes.is_empty() && scene.meshes.is_empty());

    // Each [integrator] key defaults on its own.
    let partial = format!("{minimal}\n[integrator]\nkind = \"raymarch\"\n");
    let scene = parse_scene_str(&partial, SceneFormat::Toml, &path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        scene.integrator,
        IntegratorDesc {
            kind: IntegratorKind::RayMarch,
            max_depth: 64,
            step: 0.5,
            emission_nee: true,
        }
    );
    let partial = format!("{minimal}\n[integrator]\nmax_depth = 2\n");
    let scene = parse_scene_str(&partial, SceneFormat::Toml, &path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        scene.integrator,
        IntegratorDesc {
            kind: IntegratorKind::VolPath,
            max_depth: 2,
            step: 0.5,
            emission_nee: true,
        }
    );

    // JSON null is the same as leaving the key out.
    let json = r#"{"film": {"width": 4, "height": 3, "spp": 2, "seed": null},
                   "camera": {"position": [0, 0, 1], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov_y": 30},
                   "environment": null, "lights": null}"#;
    let scene = parse_scene_str(json, SceneFormat::Json, &path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((scene.film.seed, scene.environment, scene.lights.len()), (0, None, 0));
}

#[test]
fn transform_scales_then_rotates_about_y_then_translates() {
    let transform = TransformDesc::v1([1.0, 2.0, 3.0], 90.0, 2.0);
    let matrix = transform.to_matrix();
    let moved = matrix.transform_point3(DVec3::new(1.0, 0.0, 0.0));
    // Scale: (2, 0, 0); +90 degrees about +Y takes +X to -Z: (0, 0, -2); translate.
    assert!((moved - DVec3::new(1.0, 2.0, 1.0)).length() < 1e-12, "{moved}");
    let up = matrix.transform_point3(DVec3::new(0.0, 1.0, 0.0));
    assert!((up - DVec3::new(1.0, 4.0, 3.0)).length() < 1e-12, "{up}");
    // Column-vector convention: the translation sits in the last column.
    assert_eq!(matrix.w_axis.truncate(), DVec3::new(1.0, 2.0, 3.0));
    assert_eq!(TransformDesc::default().to_matrix(), glam::DMat4::IDENTITY);
}

// ---- Issue 18: shared files decode once; warnings and refusals found while building ----

use brume_scene::build::{BuildError, BuiltScene, build_scene};
use brume_tests::vdb_repack::{self, PackedGrid};

fn assets(relative: &str) -> PathBuf {
    shared("assets").join(relative)
}

/// A scene with a camera on the box, a light and one `[[volumes]]` entry per string of
/// `volumes` (the text after `file = ...`).
fn scene_text(volumes: &[String]) -> String {
    let mut text = String::from(
        r#"
[film]
width = 24
height = 18
spp = 4
seed = 3

[camera]
position = [0.0, 0.6, 4.0]
look_at = [0.0, 0.5, 0.0]
up = [0.0, 1.0, 0.0]
fov_y = 45.0

[environment]
radiance = [0.3, 0.4, 0.5]

[[lights]]
kind = "directional"
direction = [-0.3, -1.0, -0.2]
irradiance = [2.0, 2.0, 2.0]
"#,
    );
    for volume in volumes {
        text.push_str(&format!("\n[[volumes]]\n{volume}\n"));
    }
    text
}

fn volume(file: &Path, translate_x: f64, extra: &str) -> String {
    format!(
        "file = {:?}\ndensity_scale = 2.0\nalbedo = [0.8, 0.8, 0.8]\ntransform = {{ translate = [{translate_x}, 0.0, 0.0], scale = 0.5 }}\n{extra}",
        file.display().to_string()
    )
}

fn try_build(dir: &Path, name: &str, text: &str) -> Result<BuiltScene, BuildError> {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap_or_else(|e| panic!("{e}"));
    let desc = load(&path);
    build_scene(&desc)
}

fn build(dir: &Path, name: &str, text: &str) -> BuiltScene {
    try_build(dir, name, text).unwrap_or_else(|e| panic!("{e}"))
}

fn render(built: &BuiltScene) -> Vec<[f32; 4]> {
    let integrator = brume_render::VolPath::new(built.integrator.max_depth);
    brume_render::render(&built.scene, &integrator, &built.settings, &|_| {}).rgba
}

#[test]
fn a_thousand_volumes_of_one_file_decode_it_once() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let box_vdb = assets("box.vdb");
    let volumes: Vec<String> = (0..1000).map(|i| volume(&box_vdb, f64::from(i % 10) * 0.1 - 0.5, "")).collect();
    let built = build(dir.path(), "thousand", &scene_text(&volumes));
    assert_eq!(built.scene.media.len(), 1000);
    assert_eq!(built.grids.files_opened, 1);
    assert_eq!(built.grids.grids_decoded, 1);
    let first = built.scene.media[0].density();
    assert!(
        built.scene.media.iter().all(|m| std::ptr::eq(m.density(), first)),
        "one shared grid"
    );
    // Memory counted once: the bytes of one decoded grid.
    let single = brume_vdb::VdbFile::open(&box_vdb)
        .and_then(|f| f.read_float_grid("density"))
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(built.grids.grid_bytes, single.memory_bytes());
    assert_eq!(built.grids.leaf_voxel_bytes, single.leaf_value_bytes());
}

#[test]
fn one_file_under_several_names_is_opened_once() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let box_vdb = assets("box.vdb");
    let mut names = vec![box_vdb.clone(), assets("../assets/./box.vdb")];
    #[cfg(unix)]
    {
        let link = dir.path().join("link.vdb");
        std::os::unix::fs::symlink(&box_vdb, &link).unwrap_or_else(|e| panic!("{e}"));
        names.push(link);
    }
    let volumes: Vec<String> = names.iter().map(|name| volume(name, 0.0, "")).collect();
    let built = build(dir.path(), "names", &scene_text(&volumes));
    assert_eq!((built.grids.files_opened, built.grids.grids_decoded), (1, 1));
}

#[test]
fn shared_grids_render_the_image_of_separate_copies() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let box_vdb = assets("box.vdb");
    let copy = dir.path().join("box_copy.vdb");
    std::fs::copy(&box_vdb, &copy).unwrap_or_else(|e| panic!("{e}"));
    let shared_grid = build(
        dir.path(),
        "shared",
        &scene_text(&[volume(&box_vdb, -0.4, ""), volume(&box_vdb, 0.4, "")]),
    );
    let separate = build(
        dir.path(),
        "separate",
        &scene_text(&[volume(&box_vdb, -0.4, ""), volume(&copy, 0.4, "")]),
    );
    assert_eq!(shared_grid.grids.grids_decoded, 1);
    assert_eq!(separate.grids.grids_decoded, 2);
    assert_eq!(separate.grids.grid_bytes, 2 * shared_grid.grids.grid_bytes);
    let (a, b) = (render(&shared_grid), render(&separate));
    assert!(a.iter().any(|p| p[0] != a[0][0]), "the boxes are visible");
    assert!(a == b, "sharing a grid changes no pixel");
}

#[test]
fn negative_and_non_finite_voxels_are_warned_once_per_grid() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let nan = assets("bad/nan.vdb");
    let grid = brume_vdb::VdbFile::open(&nan)
        .and_then(|f| f.read_float_grid("density"))
        .unwrap_or_else(|e| panic!("{e}"));
    let negative = grid.negative_count();
    assert!(negative > 0);
    let built = build(dir.path(), "nan", &scene_text(&[volume(&nan, 0.0, ""), volume(&nan, 1.0, "")]));
    let about = |word: &str| built.warnings.iter().filter(|w| w.contains(word)).cloned().collect::<Vec<_>>();
    let negatives = about("negative voxels");
    assert_eq!(negatives.len(), 1, "{:?}", built.warnings);
    assert!(
        negatives[0].contains(&format!("{negative} negative voxels"))
            && negatives[0].contains("nan.vdb")
            && negatives[0].contains("zero density"),
        "{negatives:?}"
    );
    assert!(negatives[0].contains("-5e-1"), "the most negative value: {negatives:?}");
    let nonfinite = about("non-finite voxels");
    assert_eq!(nonfinite.len(), 1, "{:?}", built.warnings);
    assert!(nonfinite[0].contains("515 non-finite voxels"), "{nonfinite:?}");
    // A clean grid gives no warning.
    let clean = build(dir.path(), "clean", &scene_text(&[volume(&assets("box.vdb"), 0.0, "")]));
    assert!(clean.warnings.is_empty(), "{:?}", clean.warnings);
}

#[test]
fn emission_that_would_overflow_is_refused_at_build_time() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    // Only a grid with values above 1 can overflow (emission_scale × colour fits an f32):
    // cloud_none.vdb stores raw f32 voxels, so one of its largest values is patched to 4.
    let original = std::fs::read(assets("cloud_none.vdb")).unwrap_or_else(|e| panic!("{e}"));
    let file = brume_vdb::VdbFile::from_bytes(Path::new("cloud_none.vdb"), original.clone()).unwrap_or_else(|e| panic!("{e}"));
    let grid = file.read_float_grid("density").unwrap_or_else(|e| panic!("{e}"));
    let (lo, hi) = grid.active_index_bbox().unwrap_or_else(|| panic!("empty"));
    let largest = grid.value_range(lo, hi).max;
    assert!(largest <= 1.0, "{largest}");
    let needle = largest.to_le_bytes();
    let start = file.grids()[0].block_pos as usize;
    let at = start
        + original[start..]
            .windows(4)
            .position(|w| w == needle)
            .unwrap_or_else(|| panic!("value not found"));
    let mut patched = original;
    patched[at..at + 4].copy_from_slice(&4.0f32.to_le_bytes());
    let hot = dir.path().join("hot.vdb");
    std::fs::write(&hot, &patched).unwrap_or_else(|e| panic!("{e}"));
    let grid = brume_vdb::VdbFile::open(&hot)
        .and_then(|f| f.read_float_grid("density"))
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(grid.value_range(lo, hi).max, 4.0, "the patch hit a voxel");
    // emission_scale × colour = f32::MAX / 2 fits; × 4 it does not.
    let emission = |scale: f32| format!("emission_grid = \"density\"\nemission_scale = {scale:e}\nemission_color = [1.0, 0.5, 0.1]");
    let text = scene_text(&[volume(&hot, 0.0, &emission(f32::MAX / 2.0))]);
    let message = try_build(dir.path(), "overflow", &text)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(
        message.contains("volumes[0].emission_grid") && message.contains("hot.vdb") && message.contains("overflows a 32-bit float"),
        "{message}"
    );
    // Eight times less fits: accepted.
    build(dir.path(), "fits", &scene_text(&[volume(&hot, 0.0, &emission(f32::MAX / 16.0))]));
}

#[test]
fn grid_selection_errors_name_the_ambiguity_and_stay_short() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let cloud = vdb_repack::unpack(&std::fs::read(assets("cloud.vdb")).unwrap_or_else(|e| panic!("{e}")));
    let boxed = vdb_repack::unpack(&std::fs::read(assets("box.vdb")).unwrap_or_else(|e| panic!("{e}")));
    let twice = dir.path().join("twice.vdb");
    let grids = [cloud.grids[0].renamed("density"), boxed.grids[0].renamed("density\u{1e}1")];
    std::fs::write(&twice, vdb_repack::pack(&cloud.header, &grids)).unwrap_or_else(|e| panic!("{e}"));
    // Named or defaulted, "density" is ambiguous.
    for extra in ["density_grid = \"density\"", ""] {
        let text = scene_text(&[volume(&twice, 0.0, extra)]);
        let message = try_build(dir.path(), "twice", &text)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            message.contains("twice.vdb") && message.contains("2 grids are named 'density'") && message.contains("indices 0, 1"),
            "{message}"
        );
    }
    // "density[1]" selects the second, as OpenVDB's readGrid does.
    let text = scene_text(&[volume(&twice, 0.0, "density_grid = \"density[1]\"")]);
    let built = build(dir.path(), "second", &text);
    let box_grid = brume_vdb::VdbFile::open(&assets("box.vdb"))
        .and_then(|f| f.read_float_grid("density"))
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(built.scene.media[0].density().active_voxel_count(), box_grid.active_voxel_count());

    // 2,000 grids, none named density: the message lists ten.
    let many = dir.path().join("many.vdb");
    let grids: Vec<PackedGrid> = (0..2000).map(|i| PackedGrid::listed_only(&format!("g{i}"))).collect();
    std::fs::write(&many, vdb_repack::pack(&cloud.header, &grids)).unwrap_or_else(|e| panic!("{e}"));
    for extra in ["", "density_grid = \"smoke\""] {
        let message = try_build(dir.path(), "many", &scene_text(&[volume(&many, 0.0, extra)]))
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            message.len() < 500 && message.contains("g9 and 1990 more"),
            "{} bytes: {message}",
            message.len()
        );
    }
}
