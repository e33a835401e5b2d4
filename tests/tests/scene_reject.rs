//! brume-scene rejects what it cannot give a meaning to, with an error naming the file,
//! the key path and what was expected — in TOML and, where JSON can say it, in JSON.

// In a test a panic is how a failure is reported.
#![allow(clippy::panic)]

use std::path::{Path, PathBuf};

use brume_scene::{IntegratorDesc, SceneError, SceneFormat, load_scene, parse_scene_str};
use toml::Value;

fn shared(relative: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared").join(relative)
}

/// A valid scene using every table, with absolute asset paths.
fn base_scene() -> Value {
    let assets = shared("assets");
    let text = format!(
        r#"
[film]
width = 32
height = 24
spp = 4
seed = 1
output = "out.exr"

[camera]
position = [0.0, 1.0, 4.0]
look_at = [0.0, 0.5, 0.0]
up = [0.0, 1.0, 0.0]
fov_y = 40.0

[integrator]
kind = "volpath"
max_depth = 64
step = 0.5

[environment]
radiance = [0.05, 0.05, 0.08]

[[lights]]
kind = "directional"
direction = [-0.4, -1.0, -0.3]
irradiance = [3.0, 3.0, 3.0]

[[lights]]
kind = "point"
position = [1.0, 3.0, 1.0]
intensity = [10.0, 10.0, 10.0]

[[volumes]]
file = "{assets}/fire.vdb"
density_grid = "density"
density_scale = 20.0
albedo = [0.9, 0.9, 0.9]
anisotropy = 0.0
emission_grid = "flame"
emission_scale = 1.0
emission_color = [1.0, 0.5, 0.1]
transform = {{ translate = [0.0, 0.0, 0.0], rotate_y = 0.0, scale = 1.0 }}

[[meshes]]
file = "{assets}/floor.gltf"
transform = {{ translate = [0.0, 0.0, 0.0], rotate_y = 0.0, scale = 1.0 }}
material = {{ base_color = [0.8, 0.8, 0.8] }}
"#,
        assets = assets.display()
    );
    toml::from_str(&text).unwrap_or_else(|e| panic!("{e}"))
}

/// The value at a key path such as `volumes[0].transform.scale`, creating tables on the way.
fn slot<'a>(root: &'a mut Value, key: &str) -> (&'a mut toml::Table, String) {
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().unwrap_or_default().to_owned();
    let mut node = root;
    for part in parts {
        let (name, index) = match part.split_once('[') {
            Some((name, rest)) => (name, rest.trim_end_matches(']').parse::<usize>().ok()),
            None => (part, None),
        };
        let table = node.as_table_mut().unwrap_or_else(|| panic!("{key}: not a table"));
        node = table.entry(name).or_insert_with(|| Value::Table(toml::Table::new()));
        if let Some(index) = index {
            node = node
                .as_array_mut()
                .and_then(|array| array.get_mut(index))
                .unwrap_or_else(|| panic!("{key}: no element"));
        }
    }
    (node.as_table_mut().unwrap_or_else(|| panic!("{key}: not a table")), last)
}

fn set(scene: &mut Value, key: &str, value: Value) {
    let (table, name) = slot(scene, key);
    table.insert(name, value);
}

fn remove(scene: &mut Value, key: &str) {
    let (table, name) = slot(scene, key);
    table.remove(&name);
}

fn float3(values: [f64; 3]) -> Value {
    Value::Array(values.iter().map(|v| Value::Float(*v)).collect())
}

const FILE_NAME: &str = "rejected_scene";

/// Loads `scene` as TOML (and as JSON when it has no non-finite number), expects an error
/// whose key is `key` and whose message names the file, the key and `expected_word`.
fn assert_rejected(scene: &Value, key: &str, expected_word: &str) -> String {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let toml_text = toml::to_string(scene).unwrap_or_else(|e| panic!("{e}"));
    let mut texts = vec![("toml", toml_text)];
    if let Ok(json) = serde_json::to_string(scene) {
        if !json.contains("null") {
            texts.push(("json", json));
        }
    }
    let mut first_message = String::new();
    for (extension, text) in texts {
        let path = dir.path().join(format!("{FILE_NAME}.{extension}"));
        std::fs::write(&path, &text).unwrap_or_else(|e| panic!("{e}"));
        let error = match load_scene(&path) {
            Ok(_) => panic!("{extension}: accepted, expected an error at `{key}`:\n{text}"),
            Err(error) => error,
        };
        let message = error.to_string();
        assert!(message.contains(&format!("{FILE_NAME}.{extension}")), "no file name: {message}");
        assert!(message.contains(key), "no key `{key}`: {message}");
        assert_eq!(error.key(), Some(key), "{message}");
        assert!(message.contains("expected"), "no expectation: {message}");
        assert!(message.contains(expected_word), "no `{expected_word}`: {message}");
        assert_eq!(error.path(), path);
        println!("{message}");
        if first_message.is_empty() {
            first_message = message;
        }
    }
    first_message
}

/// Sets `key` to `value` in the base scene and expects it rejected at `key`.
fn reject_value(key: &str, value: Value, expected_word: &str) -> String {
    let mut scene = base_scene();
    set(&mut scene, key, value);
    assert_rejected(&scene, key, expected_word)
}

#[test]
fn the_base_scene_is_valid_in_both_formats() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let scene = base_scene();
    let toml_path = dir.path().join("base.toml");
    let json_path = dir.path().join("base.json");
    std::fs::write(&toml_path, toml::to_string(&scene).unwrap_or_default()).unwrap_or_else(|e| panic!("{e}"));
    std::fs::write(&json_path, serde_json::to_string(&scene).unwrap_or_default()).unwrap_or_else(|e| panic!("{e}"));
    let from_toml = load_scene(&toml_path).unwrap_or_else(|e| panic!("{e}"));
    let mut from_json = load_scene(&json_path).unwrap_or_else(|e| panic!("{e}"));
    from_json.source = from_toml.source.clone();
    assert_eq!(from_toml, from_json);
}

#[test]
fn density_scale_must_be_finite_and_non_negative() {
    reject_value("volumes[0].density_scale", Value::Float(-1.0), ">= 0");
    reject_value("volumes[0].density_scale", Value::Float(f64::NAN), ">= 0");
    reject_value("volumes[0].density_scale", Value::Float(f64::INFINITY), ">= 0");
}

#[test]
fn anisotropy_must_be_inside_the_open_unit_interval() {
    for g in [1.0, -1.0, 1.5, -7.0, 0.999_999_999_9, f64::NAN] {
        reject_value("volumes[0].anisotropy", Value::Float(g), "between -1 and 1");
    }
}

#[test]
fn fov_y_must_be_strictly_between_0_and_180() {
    for fov in [0.0, 180.0, -10.0, 200.0, f64::NAN, f64::INFINITY] {
        reject_value("camera.fov_y", Value::Float(fov), "between 0 and 180");
    }
}

#[test]
fn film_sizes_and_spp_must_be_positive_and_bounded() {
    reject_value("film.width", Value::Integer(0), "1 ..= 65536");
    reject_value("film.height", Value::Integer(0), "1 ..= 65536");
    reject_value("film.spp", Value::Integer(0), "1 ..= 4294967295");
    reject_value("film.width", Value::Integer(65537), "1 ..= 65536");
    reject_value("film.height", Value::Integer(1 << 20), "1 ..= 65536");
    reject_value("film.width", Value::Integer(1 << 40), "1 ..= 65536");
    reject_value("film.width", Value::Integer(-32), "1 ..= 65536");
    reject_value("film.spp", Value::Integer(-4), "1 ..= 4294967295");
    reject_value("film.spp", Value::Integer(1 << 32), "1 ..= 4294967295");
    // A float with a fractional part where a count belongs: refused at the key.
    let message = reject_value("film.width", Value::Float(32.5), "a whole number");
    assert!(message.contains("32.5"), "{message}");
    reject_value("film.spp", Value::Float(1e300), "whole number");
    reject_value("integrator.max_depth", Value::Float(2.5), "whole number");
    reject_value("film.seed", Value::Integer(-1), "whole number");
}

#[test]
fn non_finite_numbers_are_rejected_everywhere() {
    let nan3 = || float3([0.0, f64::NAN, 1.0]);
    let inf3 = || float3([f64::NEG_INFINITY, 0.0, 1.0]);
    for key in [
        "camera.position",
        "camera.look_at",
        "camera.up",
        "lights[0].direction",
        "lights[1].position",
        "volumes[0].transform.translate",
        "meshes[0].transform.translate",
    ] {
        reject_value(key, nan3(), "finite");
        reject_value(key, inf3(), "finite");
    }
    for key in [
        "lights[0].irradiance",
        "lights[1].intensity",
        "environment.radiance",
        "volumes[0].emission_color",
    ] {
        reject_value(key, nan3(), "finite");
        reject_value(key, inf3(), "finite");
    }
    reject_value("volumes[0].albedo", nan3(), "[0, 1]");
    reject_value("meshes[0].material.base_color", inf3(), "[0, 1]");
    reject_value("volumes[0].transform.rotate_y", Value::Float(f64::NAN), "finite");
    reject_value("meshes[0].transform.rotate_y", Value::Float(f64::INFINITY), "finite");
    reject_value("volumes[0].transform.scale", Value::Float(f64::INFINITY), "finite");
    reject_value("volumes[0].emission_scale", Value::Float(f64::INFINITY), "finite");
    reject_value("integrator.step", Value::Float(f64::NAN), "finite");
    // Finite as f64, infinite as f32.
    reject_value("environment.radiance", float3([1e39, 0.0, 0.0]), "finite");
}

#[test]
fn the_camera_needs_a_view_direction_and_a_non_parallel_up() {
    reject_value("camera.look_at", float3([0.0, 1.0, 4.0]), "different from `camera.position`");
    // View direction (0, -0.5, -4); an up along it, or against it, is parallel.
    reject_value("camera.up", float3([0.0, -0.5, -4.0]), "not parallel");
    reject_value("camera.up", float3([0.0, 1.0, 8.0]), "not parallel");
    reject_value("camera.up", float3([0.0, 0.0, 0.0]), "non-zero");
}

#[test]
fn light_directions_must_be_non_zero() {
    reject_value("lights[0].direction", float3([0.0, 0.0, 0.0]), "non-zero direction");
}

#[test]
fn light_and_emission_quantities_must_be_non_negative() {
    reject_value("lights[0].irradiance", float3([3.0, -0.1, 3.0]), ">= 0");
    reject_value("lights[1].intensity", float3([-10.0, 10.0, 10.0]), ">= 0");
    reject_value("environment.radiance", float3([0.05, 0.05, -0.08]), ">= 0");
    reject_value("volumes[0].emission_color", float3([1.0, -0.5, 0.1]), ">= 0");
    reject_value("volumes[0].emission_scale", Value::Float(-1.0), ">= 0");
}

#[test]
fn albedo_and_base_colour_must_be_in_the_unit_interval() {
    reject_value("volumes[0].albedo", float3([1.5, 0.9, 0.9]), "[0, 1]");
    reject_value("volumes[0].albedo", float3([0.9, -0.1, 0.9]), "[0, 1]");
    reject_value("meshes[0].material.base_color", float3([0.8, 2.0, 0.8]), "[0, 1]");
}

#[test]
fn scales_must_be_positive() {
    for scale in [0.0, -1.0] {
        reject_value("volumes[0].transform.scale", Value::Float(scale), "positive");
        reject_value("meshes[0].transform.scale", Value::Float(scale), "positive");
    }
}

#[test]
fn integrator_kind_depth_and_step_are_checked() {
    let message = reject_value("integrator.kind", Value::String("path".into()), "\"volpath\" or \"raymarch\"");
    assert!(message.contains("\"path\""), "{message}");
    reject_value("integrator.max_depth", Value::Integer(0), "-1 for unlimited");
    reject_value("integrator.max_depth", Value::Integer(-2), "-1 for unlimited");
    reject_value("integrator.max_depth", Value::Integer(1 << 33), "-1 for unlimited");
    reject_value("integrator.step", Value::Float(0.0), "positive");
    reject_value("integrator.step", Value::Float(-0.5), "positive");
}

#[test]
fn referenced_files_must_exist() {
    let message = reject_value("volumes[0].file", Value::String("no_such_cloud.vdb".into()), "existing file");
    assert!(message.contains("no_such_cloud.vdb"), "{message}");
    reject_value("meshes[0].file", Value::String("no_such_floor.gltf".into()), "existing file");
    // A folder is not a file, and is called a folder.
    let message = reject_value(
        "volumes[0].file",
        Value::String(shared("assets").display().to_string()),
        "existing file",
    );
    assert!(
        message.contains("is a directory") && !message.contains("does not exist"),
        "{message}"
    );
    reject_value("volumes[0].file", Value::String(String::new()), "non-empty");
    reject_value(
        "meshes[0].file",
        Value::String(shared("assets/box.vdb").display().to_string()),
        ".gltf or .glb",
    );
}

#[test]
fn emission_settings_need_an_emission_grid() {
    let mut scene = base_scene();
    remove(&mut scene, "volumes[0].emission_grid");
    remove(&mut scene, "volumes[0].emission_color");
    assert_rejected(&scene, "volumes[0].emission_scale", "emission_grid");
    let mut scene = base_scene();
    remove(&mut scene, "volumes[0].emission_grid");
    remove(&mut scene, "volumes[0].emission_scale");
    assert_rejected(&scene, "volumes[0].emission_color", "emission_grid");
    reject_value("volumes[0].emission_grid", Value::String(String::new()), "non-empty grid name");
    reject_value("volumes[0].density_grid", Value::String(String::new()), "non-empty grid name");
}

#[test]
fn required_keys_must_be_present() {
    for key in [
        "film",
        "camera",
        "film.width",
        "film.height",
        "film.spp",
        "camera.position",
        "camera.look_at",
        "camera.up",
        "camera.fov_y",
        "environment.radiance",
        "lights[0].kind",
        "lights[0].direction",
        "lights[0].irradiance",
        "lights[1].position",
        "lights[1].intensity",
        "volumes[0].file",
        "volumes[0].density_scale",
        "volumes[0].albedo",
        "meshes[0].file",
        "meshes[0].material.base_color",
    ] {
        let mut scene = base_scene();
        remove(&mut scene, key);
        let message = assert_rejected(&scene, key, "missing");
        assert!(message.contains("expected"), "{message}");
    }
}

#[test]
fn lights_have_known_kinds_and_only_their_own_keys() {
    reject_value("lights[0].kind", Value::String("area".into()), "\"directional\", \"point\"");
    reject_value("lights[0].position", float3([0.0; 3]), "no `position` key in a directional light");
    reject_value(
        "lights[1].direction",
        float3([0.0, -1.0, 0.0]),
        "no `direction` key in a point light",
    );
}

#[test]
fn unknown_keys_are_rejected_with_their_path() {
    for (key, unknown) in [
        ("colour", "colour"),
        ("film.bogus", "bogus"),
        ("camera.fov_x", "fov_x"),
        ("integrator.samples", "samples"),
        ("environment.exposure", "exposure"),
        ("lights[0].colour", "colour"),
        ("volumes[0].densty_scale", "densty_scale"),
        ("volumes[0].transform.rotate_x", "rotate_x"),
        ("meshes[0].material.roughness", "roughness"),
        ("meshes[0].name", "name"),
    ] {
        let message = reject_value(key, Value::Float(1.0), unknown);
        assert!(message.contains("unknown field"), "{message}");
    }
}

#[test]
fn wrong_types_are_rejected_with_their_path() {
    reject_value("film.width", Value::String("320".into()), "whole number");
    reject_value(
        "camera.position",
        Value::Array(vec![Value::Float(1.0), Value::Float(2.0)]),
        "invalid length 2, expected an array of three numbers",
    );
    reject_value("volumes[0].albedo", Value::Float(0.5), "array");
    reject_value("integrator.kind", Value::Integer(1), "string");
    reject_value("volumes[0].transform", Value::Float(1.0), "a transform table");
    reject_value("film", Value::Integer(3), "a [film] table");
    reject_value("film.output", Value::Boolean(true), "string");
    let message = reject_value("lights", Value::Table(toml::Table::new()), "sequence");
    assert!(message.contains("`lights`"), "{message}");
}

#[test]
fn toml_errors_carry_line_numbers() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let path = dir.path().join("lines.toml");
    let text = "[film]\nwidth = 32\nheight = \"tall\"\nspp = 4\n";
    std::fs::write(&path, text).unwrap_or_else(|e| panic!("{e}"));
    let message = load_scene(&path).err().map(|e| e.to_string()).unwrap_or_default();
    assert!(message.contains("lines.toml:3:"), "{message}");
    assert!(message.contains("film.height"), "{message}");

    let error = parse_scene_str("[film\nwidth = 1", SceneFormat::Toml, &path).err();
    let message = error.as_ref().map(ToString::to_string).unwrap_or_default();
    assert!(message.contains("lines.toml:1:"), "{message}");
    assert!(matches!(error, Some(SceneError::Parse { .. })), "{message}");
}

#[test]
fn json_syntax_errors_carry_positions() {
    let path = Path::new("some/dir/broken.json");
    for text in ["{\"film\": {\"width\": 3,}}", "{} trailing", "", "[1, 2]"] {
        let message = parse_scene_str(text, SceneFormat::Json, path)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(message.starts_with("some/dir/broken.json:1:"), "{text:?}: {message}");
    }
}

#[test]
fn files_that_cannot_be_scenes_are_rejected_naming_them() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let yaml = dir.path().join("scene.yaml");
    std::fs::write(&yaml, "film: {}").unwrap_or_else(|e| panic!("{e}"));
    let message = load_scene(&yaml).err().map(|e| e.to_string()).unwrap_or_default();
    assert!(
        message.contains("scene.yaml") && message.contains(".toml") && message.contains(".json"),
        "{message}"
    );

    let missing = dir.path().join("absent.toml");
    let message = load_scene(&missing).err().map(|e| e.to_string()).unwrap_or_default();
    assert!(message.contains("absent.toml"), "{message}");

    let binary = dir.path().join("binary.toml");
    std::fs::write(&binary, [0xff, 0xfe, 0x00, 0x80]).unwrap_or_else(|e| panic!("{e}"));
    let message = load_scene(&binary).err().map(|e| e.to_string()).unwrap_or_default();
    assert!(message.contains("binary.toml"), "{message}");
}

// ---- Issue 18: what a path is, numbers that overflow their type, tables, counts ----

/// Makes a FIFO at `path` with mkfifo(1); false where it is unavailable.
fn make_fifo(path: &Path) -> bool {
    std::process::Command::new("mkfifo")
        .arg(path)
        .status()
        .is_ok_and(|status| status.success())
}

#[test]
fn a_scene_path_that_is_not_a_file_says_what_it_is() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let folder = dir.path().join("folder.toml");
    std::fs::create_dir(&folder).unwrap_or_else(|e| panic!("{e}"));
    let cases = {
        let mut cases = vec![(folder, "is a directory"), (dir.path().join("absent.toml"), "does not exist")];
        #[cfg(unix)]
        {
            let (a, b) = (dir.path().join("a.toml"), dir.path().join("b.toml"));
            std::os::unix::fs::symlink(&b, &a).unwrap_or_else(|e| panic!("{e}"));
            std::os::unix::fs::symlink(&a, &b).unwrap_or_else(|e| panic!("{e}"));
            cases.push((a, "symbolic link loop"));
        }
        let fifo = dir.path().join("fifo.toml");
        if make_fifo(&fifo) {
            // Refused from its metadata: reading it would block until a writer came.
            cases.push((fifo, "is not a regular file (a FIFO)"));
        }
        cases
    };
    for (path, what) in cases {
        let error = load_scene(&path).err().unwrap_or_else(|| panic!("{}: accepted", path.display()));
        let message = error.to_string();
        assert!(matches!(error, SceneError::NotAFile { .. }), "{message}");
        assert!(message.contains(&path.display().to_string()) && message.contains(what), "{message}");
        if what != "does not exist" {
            assert!(!message.contains("does not exist"), "{message}");
        }
        assert_eq!(error.path(), path);
    }
}

#[test]
fn a_referenced_path_that_is_not_a_file_says_what_it_is() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let mut cases: Vec<(PathBuf, &str)> = vec![(dir.path().to_path_buf(), "is a directory")];
    #[cfg(unix)]
    {
        let (a, b) = (dir.path().join("a.vdb"), dir.path().join("b.vdb"));
        std::os::unix::fs::symlink(&b, &a).unwrap_or_else(|e| panic!("{e}"));
        std::os::unix::fs::symlink(&a, &b).unwrap_or_else(|e| panic!("{e}"));
        cases.push((a, "symbolic link loop"));
        let dangling = dir.path().join("dangling.vdb");
        std::os::unix::fs::symlink(dir.path().join("gone.vdb"), &dangling).unwrap_or_else(|e| panic!("{e}"));
        cases.push((dangling, "which does not exist"));
    }
    let fifo = dir.path().join("fifo.vdb");
    if make_fifo(&fifo) {
        cases.push((fifo, "is not a regular file (a FIFO)"));
    }
    for (path, what) in cases {
        let message = reject_value("volumes[0].file", Value::String(path.display().to_string()), what);
        assert!(message.contains(&path.display().to_string()), "{message}");
    }
}

#[test]
fn numbers_that_overflow_their_type_say_so() {
    // A direction whose length overflows an f64 is not "zero".
    let message = reject_value("lights[0].direction", float3([1e300, -1e300, 0.0]), "overflows");
    assert!(
        message.contains("[1e300, -1e300, 0]") && !message.contains("non-zero direction"),
        "{message}"
    );
    reject_value("camera.up", float3([0.0, 1e200, 0.0]), "overflows");
    let message = reject_value("camera.up", float3([1e-170, 1e-170, 0.0]), "underflows");
    assert!(!message.contains("non-zero direction"), "{message}");
    // Points: squared distances must fit an f64.
    for key in [
        "camera.position",
        "camera.look_at",
        "lights[1].position",
        "volumes[0].transform.translate",
    ] {
        reject_value(key, float3([0.0, 2e150, 0.0]), "at most 1e150");
    }
    // Colours and scales stored as f32.
    for key in [
        "lights[0].irradiance",
        "lights[1].intensity",
        "environment.radiance",
        "volumes[0].emission_color",
    ] {
        let message = reject_value(key, float3([1.0, 1e39, 0.0]), "32-bit float");
        assert!(message.contains("1e39"), "{message}");
    }
    let message = reject_value("volumes[0].density_scale", Value::Float(1e39), "32-bit float");
    assert!(message.contains("1e39"), "{message}");
    reject_value("volumes[0].emission_scale", Value::Float(1e39), "32-bit float");
    // Each fits, the product the renderer forms does not.
    let mut scene = base_scene();
    set(&mut scene, "volumes[0].emission_scale", Value::Float(1e20));
    set(&mut scene, "volumes[0].emission_color", float3([1e20, 0.0, 0.0]));
    let message = assert_rejected(&scene, "volumes[0].emission_color", "product with `emission_scale`");
    assert!(message.contains("1e20"), "{message}");
    // A scale whose inverse overflows.
    reject_value("volumes[0].transform.scale", Value::Float(1e-309), "reciprocal");
    // The largest values that fit are accepted.
    let mut scene = base_scene();
    set(&mut scene, "lights[0].direction", float3([1e150, -1e150, 0.0]));
    set(&mut scene, "environment.radiance", float3([3.4e38, 0.0, 0.0]));
    set(&mut scene, "camera.position", float3([0.0, 1.0, 1e150]));
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let path = dir.path().join("edge.toml");
    std::fs::write(&path, toml::to_string(&scene).unwrap_or_default()).unwrap_or_else(|e| panic!("{e}"));
    load_scene(&path).unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn tables_must_be_tables_not_arrays() {
    let path = Path::new("dir/arrays.json");
    // A top-level array is not a scene (it used to say "`[0][0]`: expected i64").
    for text in ["[[32, 24, 4]]", "[]", "3", "\"scene\""] {
        let message = parse_scene_str(text, SceneFormat::Json, path)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            message.starts_with("dir/arrays.json:1:") && message.contains("top level") && message.contains("expected a scene"),
            "{text}: {message}"
        );
        assert!(!message.contains("[0]"), "{text}: {message}");
    }
    // Nested tables given as arrays of their values (serde would take them in field order).
    let json = r#"{"film": [32, 24, 4], "camera": {"position": [0, 0, 1], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov_y": 40}}"#;
    let message = parse_scene_str(json, SceneFormat::Json, path)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(message.contains("`film`") && message.contains("a [film] table"), "{message}");
    let toml_text = "film = [32, 24, 4]\n";
    let message = parse_scene_str(toml_text, SceneFormat::Toml, Path::new("a.toml"))
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(message.contains("`film`") && message.contains("a [film] table"), "{message}");
    reject_value("volumes[0].transform", float3([0.0, 0.0, 0.0]), "a transform table");
    let mut scene = base_scene();
    set(&mut scene, "lights", Value::Array(vec![float3([0.0, -1.0, 0.0])]));
    assert_rejected(&scene, "lights[0]", "a light table");
}

#[test]
fn counts_accept_integral_floats() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let integers = base_scene();
    let mut floats = base_scene();
    set(&mut floats, "film.width", Value::Float(32.0));
    set(&mut floats, "film.height", Value::Float(24.0));
    set(&mut floats, "film.spp", Value::Float(4.0));
    set(&mut floats, "film.seed", Value::Float(1.0));
    set(&mut floats, "integrator.max_depth", Value::Float(64.0));
    let expected = {
        let path = dir.path().join("integers.toml");
        std::fs::write(&path, toml::to_string(&integers).unwrap_or_default()).unwrap_or_else(|e| panic!("{e}"));
        load_scene(&path).unwrap_or_else(|e| panic!("{e}"))
    };
    for (extension, text) in [
        ("json", serde_json::to_string(&floats).unwrap_or_default()),
        ("toml", toml::to_string(&floats).unwrap_or_default()),
    ] {
        assert!(text.contains("32.0"), "{text}");
        let path = dir.path().join(format!("integers.{extension}"));
        std::fs::write(&path, &text).unwrap_or_else(|e| panic!("{e}"));
        let mut scene = load_scene(&path).unwrap_or_else(|e| panic!("{extension}: {e}"));
        scene.source = expected.source.clone();
        assert_eq!(scene, expected, "{extension}");
    }
    // -1.0 is the unlimited depth, as -1 is.
    let mut unlimited = base_scene();
    set(&mut unlimited, "integrator.max_depth", Value::Float(-1.0));
    let path = dir.path().join("unlimited.json");
    std::fs::write(&path, serde_json::to_string(&unlimited).unwrap_or_default()).unwrap_or_else(|e| panic!("{e}"));
    let scene = load_scene(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(scene.integrator.max_depth, IntegratorDesc::UNLIMITED_DEPTH);
}

/// `version` is optional; 1 and 2 load (2 is a superset of 1), anything else is refused.
#[test]
fn the_format_version_is_one_or_two() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    for version in [1, 2] {
        let mut scene = base_scene();
        set(&mut scene, "version", Value::Integer(version));
        let path = dir.path().join(format!("v{version}.toml"));
        std::fs::write(&path, toml::to_string(&scene).unwrap_or_else(|e| panic!("{e}"))).unwrap_or_else(|e| panic!("{e}"));
        if let Err(e) = load_scene(&path) {
            panic!("version = {version} refused: {e}");
        }
    }
    for version in [0, 3, -1] {
        let message = reject_value("version", Value::Integer(version), "1 or 2");
        assert!(message.contains(&format!("= {version}")), "{message}");
    }
    reject_value("version", Value::Float(2.5), "whole number");
}

/// TOML integers are 64-bit: `density_scale = 100000000000000000000` (1e20 written as an
/// integer) is refused with a message naming the key and saying to write a float (it said
/// "invalid type: integer ... as i128, expected f64").
#[test]
fn an_integer_beyond_64_bits_says_to_write_a_float() {
    let text = "[film]\nwidth = 8\nheight = 8\nspp = 1\n[camera]\nposition = [0.0, 1.0, 4.0]\nlook_at = [0.0, 1.0, 0.0]\n\
                [[volumes]]\nfile = \"cloud.vdb\"\ndensity_scale = 100000000000000000000\n";
    let err = parse_scene_str(text, SceneFormat::Toml, Path::new("big.toml")).expect_err("a 67-bit integer");
    let message = err.to_string();
    for part in [
        "big.toml",
        "volumes[0].density_scale",
        "100000000000000000000",
        "64 bits",
        "write it as a float",
    ] {
        assert!(message.contains(part), "`{part}` missing from: {message}");
    }
    assert!(!message.contains("i128"), "{message}");
    // An i64 integer is still a number, and the same value written as a float loads.
    let ok = text.replace("100000000000000000000", "1e20");
    assert!(
        parse_scene_str(&ok, SceneFormat::Toml, Path::new("big.toml")).map_or_else(|e| !e.to_string().contains("density_scale"), |_| true)
    );
}

/// Every array of numbers has its exact length: a fourth albedo or position number used to
/// be dropped silently from TOML (serde takes the first three; the toml crate does not say
/// what is left), and a second or fourth is refused naming the count, in TOML and JSON.
#[test]
fn arrays_of_numbers_have_their_exact_length() {
    let four = || Value::Array([0.5, 0.5, 0.5, 0.5].iter().map(|v| Value::Float(*v)).collect());
    for key in ["camera.position", "camera.look_at", "volumes[0].albedo", "lights[0].direction"] {
        let message = reject_value(key, four(), "invalid length 4, expected an array of three numbers");
        assert!(message.contains(key), "{message}");
        let two = Value::Array(vec![Value::Float(0.5), Value::Float(0.5)]);
        reject_value(key, two, "invalid length 2, expected an array of three numbers");
    }
    // Per-axis scale, and a long array (counted, not read into memory).
    let long = Value::Array(vec![Value::Float(1.0); 10_000]);
    reject_value(
        "volumes[0].transform.scale",
        long,
        "invalid length 10000, expected an array of three numbers",
    );
    reject_value("animation.shutter", four(), "invalid length 4, expected an array of two numbers");
}
