//! glTF loading: the shared assets give the documented geometry and materials, and
//! malformed variants of them give clear errors.

use std::path::{Path, PathBuf};

use brume_scene::gltf::{GltfError, LoadedMeshes, load_gltf};
use brume_tests::{scratch_dir, shared};
use glam::{DMat4, DVec3, Vec3};
use serde_json::{Value, json};

fn load(path: &Path) -> LoadedMeshes {
    load_gltf(path, DMat4::IDENTITY, None, "meshes[0]").unwrap_or_else(|e| panic!("{e}"))
}

fn bounds(loaded: &LoadedMeshes) -> (Vec3, Vec3) {
    let points = loaded.meshes.iter().flat_map(|m| m.positions.iter().copied());
    points.fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), p| (lo.min(p), hi.max(p)))
}

fn triangle_count(loaded: &LoadedMeshes) -> usize {
    loaded.meshes.iter().map(|m| m.indices.len()).sum()
}

/// The geometric normal of every triangle (from the winding).
fn face_normals(loaded: &LoadedMeshes) -> Vec<Vec3> {
    loaded
        .meshes
        .iter()
        .flat_map(|m| {
            m.indices.iter().map(|t| {
                let [a, b, c] = t.map(|i| m.positions[i as usize]);
                (b - a).cross(c - a).normalize()
            })
        })
        .collect()
}

#[test]
fn floor_is_two_triangles_at_y0() {
    let loaded = load(&shared("assets/floor.gltf"));
    assert_eq!(loaded.meshes.len(), 1);
    assert_eq!(triangle_count(&loaded), 2);
    let (lo, hi) = bounds(&loaded);
    assert_eq!((lo, hi), (Vec3::new(-5.0, 0.0, -5.0), Vec3::new(5.0, 0.0, 5.0)));
    let mesh = &loaded.meshes[0];
    for n in mesh.normals.as_ref().expect("normals") {
        assert!((*n - Vec3::Y).length() < 1e-6);
    }
    for n in face_normals(&loaded) {
        assert!((n - Vec3::Y).length() < 1e-6, "winding gives {n}");
    }
    assert!(mesh.uvs.as_ref().is_some_and(|uv| uv.len() == 4));
    assert_eq!(loaded.materials.len(), 1);
    let material = &loaded.materials[mesh.material as usize];
    assert_eq!(material.base_color, Vec3::splat(0.5));
    assert!(material.base_color_texture.is_none() && !material.is_emissive() && material.double_sided);
    assert!(loaded.warnings.is_empty(), "{:?}", loaded.warnings);
    assert_eq!(mesh.label, "meshes[0] (floor.gltf) mesh 0 primitive 0");
}

#[test]
fn suzanne_faces_plus_z() {
    let loaded = load(&shared("assets/suzanne.glb"));
    assert_eq!(triangle_count(&loaded), 968);
    let (lo, hi) = bounds(&loaded);
    let expected = Vec3::new(1.367, 0.984, 0.852);
    assert!(
        (hi - expected).abs().max_element() < 1e-3 && (lo + expected).abs().max_element() < 1e-3,
        "{lo} {hi}"
    );
    let mesh = &loaded.meshes[0];
    let normals = mesh.normals.as_ref().expect("smooth normals");
    assert_eq!(normals.len(), mesh.positions.len());
    assert!(normals.iter().all(|n| (n.length() - 1.0).abs() < 1e-5));
    // Smooth: vertex normals differ from the face normals of most triangles.
    let faces = face_normals(&loaded);
    let smooth = mesh
        .indices
        .iter()
        .zip(&faces)
        .filter(|(t, f)| t.iter().any(|&i| normals[i as usize].dot(**f) < 0.999))
        .count();
    assert!(smooth > 900, "{smooth} of 968 triangles have interpolated normals");
    // Faces +Z: the face (eyes, brow, nose) is the detailed, forward-facing side, so the
    // area-weighted normal of the front half points +Z and the eyes' sockets are there.
    let front: Vec3 = mesh
        .indices
        .iter()
        .map(|t| t.map(|i| mesh.positions[i as usize]))
        .filter(|[a, b, c]| (*a + *b + *c).z > 0.0)
        .map(|[a, b, c]| (b - a).cross(c - a))
        .sum();
    assert!(front.z > 0.0, "front half normal {front}");
    let vertex_mean_z = mesh.positions.iter().map(|p| p.z).sum::<f32>() / mesh.positions.len() as f32;
    assert!(vertex_mean_z > 0.05, "vertices crowd the face: mean z {vertex_mean_z}");
    let material = &loaded.materials[mesh.material as usize];
    assert!((material.base_color - Vec3::new(0.8, 0.3, 0.2)).abs().max_element() < 1e-6);
}

#[test]
fn emitter_is_an_emissive_quad_facing_down() {
    let loaded = load(&shared("assets/emitter.gltf"));
    assert_eq!(triangle_count(&loaded), 2);
    let (lo, hi) = bounds(&loaded);
    assert_eq!((lo, hi), (Vec3::new(-0.25, 0.0, -0.25), Vec3::new(0.25, 0.0, 0.25)));
    let mesh = &loaded.meshes[0];
    for n in mesh.normals.as_ref().expect("normals") {
        assert!((*n - Vec3::NEG_Y).length() < 1e-6, "{n}");
    }
    for n in face_normals(&loaded) {
        assert!((n - Vec3::NEG_Y).length() < 1e-6, "winding gives {n}");
    }
    let material = &loaded.materials[mesh.material as usize];
    assert!(
        (material.emission - Vec3::new(10.0, 9.0, 8.0)).abs().max_element() < 1e-5,
        "{}",
        material.emission
    );
    assert_eq!(material.base_color, Vec3::ZERO);
}

#[test]
fn transforms_and_overrides_apply() {
    let transform = DMat4::from_translation(DVec3::new(1.0, 2.0, 3.0))
        * DMat4::from_rotation_y(90f64.to_radians())
        * DMat4::from_scale(DVec3::splat(2.0));
    let loaded = load_gltf(&shared("assets/emitter.gltf"), transform, Some([0.1, 0.2, 0.3]), "meshes[3]").expect("load");
    let (lo, hi) = bounds(&loaded);
    assert!(
        (lo - Vec3::new(0.5, 2.0, 2.5)).abs().max_element() < 1e-6 && (hi - Vec3::new(1.5, 2.0, 3.5)).abs().max_element() < 1e-6,
        "{lo} {hi}"
    );
    for n in loaded.meshes[0].normals.as_ref().expect("normals") {
        assert!((*n - Vec3::NEG_Y).length() < 1e-6);
    }
    let material = &loaded.materials[0];
    assert_eq!(material.base_color, Vec3::new(0.1, 0.2, 0.3));
    assert!(material.is_emissive());
    assert!(loaded.meshes[0].label.starts_with("meshes[3] (emitter.gltf)"));
    // A mirroring transform keeps the front face: the winding still gives -Y.
    let mirror = DMat4::from_scale(DVec3::new(-1.0, 1.0, 1.0));
    let loaded = load_gltf(&shared("assets/emitter.gltf"), mirror, None, "meshes[0]").expect("load");
    for n in face_normals(&loaded) {
        assert!((n - Vec3::NEG_Y).length() < 1e-6, "mirrored winding gives {n}");
    }
}

/// A scratch copy of floor.gltf (+ floor.bin) whose JSON and binary `edit` changes.
fn floor_variant(name: &str, edit: impl FnOnce(&mut Value, &mut Vec<u8>)) -> PathBuf {
    let dir = scratch_dir(&format!("gltf/{name}"));
    let mut json: Value = serde_json::from_slice(&std::fs::read(shared("assets/floor.gltf")).expect("read")).expect("json");
    let mut bin = std::fs::read(shared("assets/floor.bin")).expect("read bin");
    edit(&mut json, &mut bin);
    std::fs::write(dir.join("floor.bin"), &bin).expect("write bin");
    let path = dir.join("floor.gltf");
    std::fs::write(&path, serde_json::to_vec_pretty(&json).expect("encode")).expect("write");
    path
}

fn error_of(path: &Path) -> String {
    match load_gltf(path, DMat4::IDENTITY, None, "meshes[2]") {
        Ok(loaded) => panic!("{} loaded ({} meshes); expected an error", path.display(), loaded.meshes.len()),
        Err(e) => {
            let message = e.to_string();
            assert!(message.contains("meshes[2]"), "no scene key in: {message}");
            assert!(message.contains(&path.display().to_string()), "no file in: {message}");
            message
        }
    }
}

fn assert_mentions(message: &str, parts: &[&str]) {
    for part in parts {
        assert!(message.contains(part), "expected {part:?} in: {message}");
    }
}

#[test]
fn truncated_glb() {
    let bytes = std::fs::read(shared("assets/suzanne.glb")).expect("read");
    let dir = scratch_dir("gltf/truncated");
    for (name, cut) in [("half.glb", bytes.len() / 2), ("header.glb", 10), ("json.glb", 100)] {
        let path = dir.join(name);
        std::fs::write(&path, &bytes[..cut]).expect("write");
        let message = error_of(&path);
        assert_mentions(&message, &["GLB container", "truncated"]);
    }
}

#[test]
fn bad_accessor_index() {
    let path = floor_variant("bad_accessor", |json, _| {
        json["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = json!(17)
    });
    assert_mentions(&error_of(&path), &["mesh 0 primitive 0", "accessor 17", "below 4"]);
    let path = floor_variant("bad_normal_accessor", |json, _| {
        json["meshes"][0]["primitives"][0]["attributes"]["NORMAL"] = json!(9)
    });
    assert_mentions(&error_of(&path), &["meshes[0].primitives[0].attributes", "invalid glTF"]);
    let path = floor_variant("bad_indices_accessor", |json, _| {
        json["meshes"][0]["primitives"][0]["indices"] = json!(4)
    });
    assert_mentions(&error_of(&path), &["meshes[0].primitives[0].indices", "invalid glTF"]);
    let path = floor_variant("bad_view", |json, _| json["accessors"][1]["bufferView"] = json!(12));
    assert_mentions(&error_of(&path), &["accessors[1].bufferView", "invalid glTF"]);
}

#[test]
fn accessor_past_its_view() {
    let path = floor_variant("accessor_bounds", |json, _| json["accessors"][0]["count"] = json!(40));
    assert_mentions(&error_of(&path), &["mesh 0 primitive 0 POSITION (accessor 0)", "40 elements"]);
    let path = floor_variant("view_bounds", |json, _| json["bufferViews"][3]["byteLength"] = json!(400));
    assert_mentions(&error_of(&path), &["buffer view 3", "past the end of buffer 0"]);
    let path = floor_variant("wrong_type", |json, _| json["accessors"][0]["componentType"] = json!(5123));
    assert_mentions(&error_of(&path), &["POSITION", "expected FLOAT"]);
    let path = floor_variant("stride", |json, _| json["bufferViews"][0]["byteStride"] = json!(8));
    assert!(!error_of(&path).is_empty());
}

#[test]
fn out_of_range_indices() {
    let path = floor_variant("index_range", |_, bin| bin[130..132].copy_from_slice(&200u16.to_le_bytes()));
    assert_mentions(&error_of(&path), &["mesh 0 primitive 0", "index 200", "out of range", "< 4"]);
}

#[test]
fn missing_buffer() {
    let path = floor_variant("missing_buffer", |json, _| json["buffers"][0]["uri"] = json!("nowhere.bin"));
    let message = error_of(&path);
    assert_mentions(&message, &["buffer 0", "nowhere.bin", "does not exist"]);
    let path = floor_variant("short_buffer", |json, _| json["buffers"][0]["byteLength"] = json!(4000));
    assert_mentions(&error_of(&path), &["buffer 0", "byteLength is 4000"]);
}

#[test]
fn nan_positions() {
    let path = floor_variant("nan", |_, bin| bin[4..8].copy_from_slice(&f32::NAN.to_le_bytes()));
    assert_mentions(&error_of(&path), &["mesh 0 primitive 0", "POSITION", "not finite"]);
    let path = floor_variant("inf", |_, bin| bin[0..4].copy_from_slice(&f32::INFINITY.to_le_bytes()));
    assert_mentions(&error_of(&path), &["mesh 0 primitive 0", "not finite"]);
}

#[test]
fn unknown_required_extension() {
    let path = floor_variant("required", |json, _| {
        json["extensionsUsed"] = json!(["EXT_bogus_shading"]);
        json["extensionsRequired"] = json!(["EXT_bogus_shading"]);
        json["materials"][0]["extensions"] = json!({"EXT_bogus_shading": {}});
    });
    let message = error_of(&path);
    assert_mentions(&message, &["material 0", "EXT_bogus_shading", "does not support"]);
    assert!(matches!(
        load_gltf(&path, DMat4::IDENTITY, None, "k"),
        Err(GltfError::Unsupported { .. })
    ));
}

#[test]
fn draco_and_meshopt() {
    let path = floor_variant("draco", |json, _| {
        json["extensionsUsed"] = json!(["KHR_draco_mesh_compression"]);
        json["extensionsRequired"] = json!(["KHR_draco_mesh_compression"]);
        json["meshes"][0]["primitives"][0]["extensions"] =
            json!({"KHR_draco_mesh_compression": {"bufferView": 0, "attributes": {"POSITION": 0}}});
    });
    assert_mentions(
        &error_of(&path),
        &["mesh 0 primitive 0", "KHR_draco_mesh_compression", "not supported"],
    );
    let path = floor_variant("meshopt", |json, _| {
        json["extensionsUsed"] = json!(["EXT_meshopt_compression"]);
        json["bufferViews"][2]["extensions"] =
            json!({"EXT_meshopt_compression": {"buffer": 0, "byteLength": 48, "byteStride": 12, "count": 4, "mode": "ATTRIBUTES"}});
    });
    assert_mentions(&error_of(&path), &["buffer view 2", "EXT_meshopt_compression"]);
}

#[test]
fn non_triangle_modes_are_skipped_with_a_warning() {
    let path = floor_variant("lines", |json, _| json["meshes"][0]["primitives"][0]["mode"] = json!(1));
    let loaded = load(&path);
    assert!(loaded.meshes.is_empty());
    assert_eq!(loaded.warnings.len(), 1, "{:?}", loaded.warnings);
    assert!(loaded.warnings[0].contains("mesh 0 primitive 0"));
}

fn png_2x2(rgb: [[u8; 3]; 4]) -> Vec<u8> {
    let mut bytes = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut bytes, 2, 2);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header().expect("header");
        writer.write_image_data(&rgb.concat()).expect("data");
    }
    bytes
}

fn textured_floor(name: &str, image_bytes: &[u8], mime: &str) -> PathBuf {
    let uri = format!("data:{mime};base64,{}", brume_tests::base64(image_bytes));
    floor_variant(name, |json, _| {
        json["images"] = json!([{"uri": uri}]);
        json["samplers"] = json!([{"wrapS": 33071, "wrapT": 33648}]);
        json["textures"] = json!([{"source": 0, "sampler": 0}]);
        json["extensionsUsed"] = json!(["KHR_texture_transform"]);
        json["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"] =
            json!({"index": 0, "extensions": {"KHR_texture_transform": {"offset": [0.5, 0.0], "scale": [2.0, 2.0]}}});
    })
}

#[test]
fn textures_decode_lazily_and_fall_back() {
    let png = png_2x2([[255, 255, 255], [0, 0, 0], [188, 188, 188], [255, 0, 0]]);
    let loaded = load(&textured_floor("texture_ok", &png, "image/png"));
    assert!(loaded.warnings.is_empty(), "{:?}", loaded.warnings);
    let texture = loaded.materials[0].base_color_texture.as_ref().expect("texture");
    assert_eq!((texture.width, texture.height, texture.texels.len()), (2, 2, 4));
    assert!(
        (texture.texels[2].x - 0.5029).abs() < 1e-3,
        "sRGB 188 -> linear 0.503, got {}",
        texture.texels[2].x
    );
    assert_eq!(texture.wrap_u, brume_render::surface::Wrap::ClampToEdge);
    assert_eq!(texture.wrap_v, brume_render::surface::Wrap::MirroredRepeat);
    assert_eq!(texture.transform * Vec3::new(0.25, 0.5, 1.0), Vec3::new(1.0, 1.0, 1.0));

    // An undecodable texture (WebP, a broken PNG) is a warning naming the material and image.
    for (name, bytes, mime) in [
        ("webp", b"RIFF\x10\0\0\0WEBPVP8 junkjunk".to_vec(), "image/webp"),
        ("broken_png", png[..png.len() / 2].to_vec(), "image/png"),
    ] {
        let loaded = load(&textured_floor(name, &bytes, mime));
        assert!(loaded.materials[0].base_color_texture.is_none());
        assert_eq!(loaded.materials[0].base_color, Vec3::splat(0.5));
        assert_eq!(loaded.warnings.len(), 1, "{:?}", loaded.warnings);
        assert_mentions(&loaded.warnings[0], &["material 0", "image 0", "floor.gltf"]);
    }
    // With an override the texture is never decoded: no warning.
    let path = textured_floor("override", b"not an image", "image/png");
    let loaded = load_gltf(&path, DMat4::IDENTITY, Some([0.2, 0.2, 0.2]), "meshes[0]").expect("load");
    assert!(loaded.warnings.is_empty() && loaded.materials[0].base_color_texture.is_none());
}

/// A buffer that is a FIFO, a folder or a link loop is refused at once, named as what it is
/// (reading a FIFO would block; before this it did).
#[test]
fn buffers_that_are_not_regular_files_say_what_they_are() {
    // A previous run leaves the last case (a link loop) behind: clear it first.
    let _ = std::fs::remove_file(scratch_dir("gltf/fifo_buffer").join("floor.bin"));
    let path = floor_variant("fifo_buffer", |_, _| {});
    let bin = path.with_file_name("floor.bin");
    let remake = |make: &dyn Fn()| {
        let _ = std::fs::remove_file(&bin);
        let _ = std::fs::remove_dir(&bin);
        make();
    };
    remake(&|| {
        let ok = std::process::Command::new("mkfifo").arg(&bin).status().is_ok_and(|s| s.success());
        assert!(ok, "mkfifo {}", bin.display());
    });
    assert_mentions(&error_of(&path), &["floor.bin", "not a regular file (a FIFO)"]);
    remake(&|| std::fs::create_dir(&bin).expect("mkdir"));
    assert_mentions(&error_of(&path), &["floor.bin", "is a directory"]);
    #[cfg(unix)]
    {
        remake(&|| std::os::unix::fs::symlink(&bin, &bin).expect("symlink"));
        assert_mentions(&error_of(&path), &["floor.bin", "symbolic link loop"]);
    }
    let _ = std::fs::remove_file(&bin);
}
