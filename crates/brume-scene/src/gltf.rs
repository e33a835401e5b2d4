//! glTF 2.0 meshes and materials (`.gltf` with external or `data:` buffers, and `.glb`)
//! for the scene's `[[meshes]]`.
//!
//! [`load_gltf`] reads every triangle primitive of every mesh instanced by the default
//! scene (or scene 0), composes node transforms down the hierarchy, applies the scene's
//! `object_to_world`, and returns world-space [`Mesh`]es with the [`Material`]s they use.
//!
//! Everything from the file is checked before use: the container, the JSON schema and
//! references (gltf's validation), every buffer, view and accessor extent and stride,
//! component types, index ranges and non-finite values. Anything wrong is a
//! [`GltfError`] naming the glTF file, the scene key (`meshes[0]`), the glTF object
//! (`mesh 0 primitive 1`, `material 2`, ...) and what was expected; nothing panics.
//! Buffers and images are resolved here (not by `gltf::import`), lazily: only what the
//! default scene uses is read, and a texture that cannot be decoded is a warning, its
//! material falling back to its factor.

mod accessor;
mod image;

use std::cell::RefCell;
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use brume_render::surface::{Material, Mesh, Texture, Wrap};
use glam::{DMat3, DMat4, DQuat, DVec3, Mat3, Vec2, Vec3};

use accessor::{Buffers, Expect};

/// Extensions whose presence in `extensionsRequired` Brume can honour.
const SUPPORTED_REQUIRED: &[&str] = &[
    "KHR_materials_emissive_strength",
    "KHR_texture_transform",
    "KHR_mesh_quantization",
    "KHR_lights_punctual",
];

/// Deepest node hierarchy accepted (deeper is certainly a malformed file).
const MAX_NODE_DEPTH: usize = 256;

/// Why a glTF file could not be loaded. Every variant names the glTF file and the scene
/// key it was listed under; `location` names the glTF object (`file`, `mesh 0 primitive
/// 1`, `material 2`, `buffer 0`, ...).
#[derive(Debug, thiserror::Error)]
pub enum GltfError {
    /// A file (the glTF itself or one of its buffers) could not be read.
    #[error("{}: `{key}`: {location}: cannot read {}: {source}", path.display(), file.display())]
    Read {
        /// The glTF file.
        path: PathBuf,
        /// The scene key, e.g. `meshes[0]`.
        key: String,
        /// The glTF object the file belongs to.
        location: String,
        /// The file that could not be read.
        file: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },

    /// The file is not valid glTF: broken container or JSON, bad references, data out of
    /// bounds, wrong types, out-of-range indices, non-finite values.
    #[error("{}: `{key}`: {location}: {message}", path.display())]
    Invalid {
        /// The glTF file.
        path: PathBuf,
        /// The scene key, e.g. `meshes[0]`.
        key: String,
        /// The glTF object at fault.
        location: String,
        /// What was found and what was expected.
        message: String,
    },

    /// Valid glTF that Brume cannot render: Draco or meshopt compression, a required
    /// extension it does not implement.
    #[error("{}: `{key}`: {location}: {message}", path.display())]
    Unsupported {
        /// The glTF file.
        path: PathBuf,
        /// The scene key, e.g. `meshes[0]`.
        key: String,
        /// The glTF object that needs the feature.
        location: String,
        /// What is not supported.
        message: String,
    },
}

/// The meshes and materials of one glTF file.
#[derive(Debug, Clone)]
pub struct LoadedMeshes {
    /// World-space triangle meshes, one per (node, primitive); `material` indexes
    /// [`Self::materials`].
    pub meshes: Vec<Mesh>,
    /// The materials the meshes use (only those; in order of first use).
    pub materials: Vec<Material>,
    /// Non-fatal problems (skipped primitives, undecodable textures), for the CLI to print.
    pub warnings: Vec<String>,
    /// Every file read: the glTF file, then its external buffers and images in the order
    /// they were opened (so no output of the run may replace them).
    pub inputs: Vec<PathBuf>,
}

/// Where errors are reported from.
pub(crate) struct Context {
    path: PathBuf,
    key: String,
    /// The files opened so far ([`LoadedMeshes::inputs`]).
    opened: RefCell<Vec<PathBuf>>,
}

impl Context {
    fn invalid(&self, location: &str, message: String) -> GltfError {
        GltfError::Invalid {
            path: self.path.clone(),
            key: self.key.clone(),
            location: location.into(),
            message,
        }
    }

    fn unsupported(&self, location: &str, message: String) -> GltfError {
        GltfError::Unsupported {
            path: self.path.clone(),
            key: self.key.clone(),
            location: location.into(),
            message,
        }
    }

    fn read_error(&self, location: &str, file: &Path, source: std::io::Error) -> GltfError {
        GltfError::Read {
            path: self.path.clone(),
            key: self.key.clone(),
            location: location.into(),
            file: file.into(),
            source,
        }
    }

    fn file_name(&self) -> String {
        self.path
            .file_name()
            .map_or_else(|| self.path.display().to_string(), |n| n.to_string_lossy().into_owned())
    }
}

/// Loads the triangle meshes of `path`'s default scene (or scene 0) into world space:
/// node transforms, then `object_to_world`. `base_color_override` replaces every
/// material's base colour and drops its base colour texture (which is then never
/// decoded). `key` is the scene key (`meshes[0]`) for messages.
pub fn load_gltf(path: &Path, object_to_world: DMat4, base_color_override: Option<[f32; 3]>, key: &str) -> Result<LoadedMeshes, GltfError> {
    let cx = Context {
        path: path.to_path_buf(),
        key: key.to_string(),
        opened: RefCell::new(vec![path.to_path_buf()]),
    };
    let bytes = read_regular(&cx, "file", path)?;
    let folder = path.parent().unwrap_or(Path::new("."));
    let (json_bytes, blob) = split_container(&cx, &bytes)?;
    let document = parse_document(&cx, json_bytes)?;
    let mut loader = Loader {
        cx: &cx,
        doc: &document,
        buffers: Buffers::new(&document, blob, folder),
        folder,
        base_color_override,
        out: LoadedMeshes {
            meshes: Vec::new(),
            materials: Vec::new(),
            warnings: Vec::new(),
            inputs: Vec::new(),
        },
        material_slots: HashMap::new(),
        images: HashMap::new(),
    };
    if !object_to_world.is_finite() {
        return Err(cx.invalid("file", "the scene transform is not finite".into()));
    }
    let scene = document.default_scene().or_else(|| document.scenes().next());
    let Some(scene) = scene else {
        loader
            .out
            .warnings
            .push(format!("{key} ({}): the file has no scene: nothing to load", cx.file_name()));
        loader.out.inputs = cx.opened.take();
        return Ok(loader.out);
    };
    let instances = mesh_instances(&cx, &scene, object_to_world)?;
    let mut uses: HashMap<usize, usize> = HashMap::new();
    for (_, mesh_index, _) in &instances {
        *uses.entry(*mesh_index).or_default() += 1;
    }
    for (node_index, mesh_index, transform) in instances {
        let instanced = uses.get(&mesh_index).copied().unwrap_or(0) > 1;
        loader.load_mesh(node_index, mesh_index, transform, instanced)?;
    }
    loader.out.inputs = cx.opened.take();
    Ok(loader.out)
}

/// Splits a GLB into its JSON and BIN chunks (checked by hand: gltf's own parser
/// underflows on a header length below 12), or passes JSON text through.
fn split_container<'a>(cx: &Context, bytes: &'a [u8]) -> Result<(&'a [u8], Option<&'a [u8]>), GltfError> {
    if !bytes.starts_with(b"glTF") {
        return Ok((bytes, None));
    }
    let word = |at: usize| bytes.get(at..at + 4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]));
    let bad = |message: String| cx.invalid("GLB container", message);
    let (Some(version), Some(length)) = (word(4), word(8)) else {
        return Err(bad(format!("truncated header: {} bytes, expected at least 12", bytes.len())));
    };
    if version != 2 {
        return Err(bad(format!("version {version}; expected 2")));
    }
    let length = length as usize;
    if length > bytes.len() || length < 12 {
        return Err(bad(format!(
            "header says {length} bytes but the file has {}: truncated",
            bytes.len()
        )));
    }
    let mut at = 12;
    let mut json = None;
    let mut bin = None;
    while at + 8 <= length {
        let (Some(chunk_length), Some(chunk_type)) = (word(at), word(at + 4)) else {
            break;
        };
        let start = at + 8;
        let end = start.checked_add(chunk_length as usize).filter(|&end| end <= length);
        let Some(end) = end else {
            return Err(bad(format!(
                "chunk at byte {at} claims {chunk_length} bytes, past the end of the file ({length} bytes): truncated"
            )));
        };
        match &chunk_type.to_le_bytes() {
            b"JSON" if json.is_none() => json = Some(&bytes[start..end]),
            b"BIN\0" if bin.is_none() && json.is_some() => bin = Some(&bytes[start..end]),
            _ => {} // Unknown chunks are skipped, as the spec says.
        }
        at = end.saturating_add(3) & !3;
    }
    let json = json.ok_or_else(|| bad("no JSON chunk".into()))?;
    Ok((json, bin))
}

/// Parses and validates the JSON, after Brume's own checks of what it cannot render
/// (these name the mesh, material or buffer view that needs it).
fn parse_document(cx: &Context, json_bytes: &[u8]) -> Result<gltf::Document, GltfError> {
    let value: serde_json::Value = serde_json::from_slice(json_bytes).map_err(|e| cx.invalid("JSON", format!("not valid JSON: {e}")))?;
    check_extensions(cx, &value)?;
    let mut root: gltf::json::Root =
        serde_json::from_value(value).map_err(|e| cx.invalid("JSON", format!("does not follow the glTF schema: {e}")))?;
    // Required extensions were checked above (gltf's validation rejects those it does not
    // know, KHR_mesh_quantization among them).
    root.extensions_required.clear();
    gltf::Document::from_json(root).map_err(|e| match e {
        gltf::Error::Validation(errors) => {
            let listed: Vec<String> = errors.iter().take(4).map(|(path, error)| format!("{path}: {error}")).collect();
            let more = if errors.len() > 4 {
                format!(" (and {} more)", errors.len() - 4)
            } else {
                String::new()
            };
            cx.invalid("JSON", format!("invalid glTF: {}{more}", listed.join("; ")))
        }
        other => cx.invalid("JSON", format!("invalid glTF: {other}")),
    })
}

fn check_extensions(cx: &Context, root: &serde_json::Value) -> Result<(), GltfError> {
    use serde_json::Value;
    let list = |v: Option<&Value>| -> Vec<String> {
        v.and_then(Value::as_array)
            .map(|a| a.iter().filter_map(|s| s.as_str().map(String::from)).collect())
            .unwrap_or_default()
    };
    let array = |name: &str| root.get(name).and_then(Value::as_array).cloned().unwrap_or_default();
    let has_ext = |v: &Value, name: &str| v.get("extensions").and_then(|e| e.get(name)).is_some();
    // Compression: name the first mesh primitive / buffer view that uses it.
    for (mesh_index, mesh) in array("meshes").iter().enumerate() {
        let primitives = mesh.get("primitives").and_then(Value::as_array).cloned().unwrap_or_default();
        for (primitive_index, primitive) in primitives.iter().enumerate() {
            // gltf's validation indexes the POSITION accessor unchecked: check it first.
            let accessor_count = array("accessors").len();
            if let Some(position) = primitive.get("attributes").and_then(|a| a.get("POSITION")).and_then(Value::as_u64) {
                if position >= accessor_count as u64 {
                    return Err(cx.invalid(
                        &format!("mesh {mesh_index} primitive {primitive_index}"),
                        format!(
                            "POSITION refers to accessor {position}; expected an index below {accessor_count} (the file's accessor count)"
                        ),
                    ));
                }
            }
            if has_ext(primitive, "KHR_draco_mesh_compression") {
                return Err(cx.unsupported(
                    &format!("mesh {mesh_index} primitive {primitive_index}"),
                    "uses KHR_draco_mesh_compression; Draco-compressed meshes are not supported (re-export without compression)".into(),
                ));
            }
        }
    }
    for (view_index, view) in array("bufferViews").iter().enumerate() {
        for name in ["EXT_meshopt_compression", "KHR_meshopt_compression"] {
            if has_ext(view, name) {
                return Err(cx.unsupported(
                    &format!("buffer view {view_index}"),
                    format!("uses {name}; meshopt-compressed buffers are not supported (re-export without compression)"),
                ));
            }
        }
    }
    for name in list(root.get("extensionsRequired")) {
        if SUPPORTED_REQUIRED.contains(&name.as_str()) {
            continue;
        }
        let location = ["materials", "meshes", "textures", "images", "nodes"]
            .iter()
            .find_map(|&kind| {
                array(kind)
                    .iter()
                    .position(|item| serde_json::to_string(item).is_ok_and(|s| s.contains(&format!("\"{name}\""))))
                    .map(|i| format!("{} {i}", kind.trim_end_matches('s')))
            })
            .unwrap_or_else(|| "extensionsRequired".into());
        let location = location.replace("meshe ", "mesh ");
        let message = if name.contains("draco") || name.contains("meshopt") {
            format!("requires {name}; compressed meshes are not supported (re-export without compression)")
        } else {
            format!(
                "requires the extension {name}, which Brume does not support (supported: {})",
                SUPPORTED_REQUIRED.join(", ")
            )
        };
        return Err(cx.unsupported(&location, message));
    }
    Ok(())
}

/// `(node index, mesh index, node-to-world)` for every node with a mesh under the scene.
fn mesh_instances(cx: &Context, scene: &gltf::Scene, object_to_world: DMat4) -> Result<Vec<(usize, usize, DMat4)>, GltfError> {
    let mut out = Vec::new();
    let mut visited = HashSet::new();
    let mut stack: Vec<(gltf::Node, DMat4, usize)> = scene.nodes().map(|n| (n, object_to_world, 0)).collect();
    stack.reverse();
    while let Some((node, parent, depth)) = stack.pop() {
        let location = format!("node {}", node.index());
        if !visited.insert(node.index()) {
            return Err(cx.invalid(
                &location,
                "appears twice in the scene's hierarchy; expected a tree (each node with one parent, no cycles)".into(),
            ));
        }
        if depth > MAX_NODE_DEPTH {
            return Err(cx.invalid(&location, format!("is nested more than {MAX_NODE_DEPTH} levels deep")));
        }
        let local = node_transform(&node);
        if !local.is_finite() {
            return Err(cx.invalid(&location, "has a non-finite transform".into()));
        }
        let world = parent * local;
        if let Some(mesh) = node.mesh() {
            out.push((node.index(), mesh.index(), world));
        }
        let children: Vec<_> = node.children().collect();
        for child in children.into_iter().rev() {
            stack.push((child, world, depth + 1));
        }
    }
    Ok(out)
}

/// A node's local transform in f64: its matrix, or translation x rotation x scale.
fn node_transform(node: &gltf::Node) -> DMat4 {
    match node.transform() {
        gltf::scene::Transform::Matrix { matrix } => DMat4::from_cols_array_2d(&matrix.map(|c| c.map(f64::from))),
        gltf::scene::Transform::Decomposed {
            translation,
            rotation,
            scale,
        } => {
            let [x, y, z, w] = rotation.map(f64::from);
            let q = DQuat::from_xyzw(x, y, z, w);
            let q = if q.length_squared() > 0.0 { q.normalize() } else { DQuat::IDENTITY };
            DMat4::from_scale_rotation_translation(DVec3::from(scale.map(f64::from)), q, DVec3::from(translation.map(f64::from)))
        }
    }
}

struct Loader<'a> {
    cx: &'a Context,
    doc: &'a gltf::Document,
    buffers: Buffers<'a>,
    folder: &'a Path,
    base_color_override: Option<[f32; 3]>,
    out: LoadedMeshes,
    /// glTF material index (None: the default material) -> index in `out.materials`.
    material_slots: HashMap<Option<usize>, u32>,
    /// Decoded images by glTF image index (`Err`: the warning was already given).
    images: HashMap<usize, Result<Arc<image::Decoded>, ()>>,
}

impl Loader<'_> {
    fn load_mesh(&mut self, node_index: usize, mesh_index: usize, transform: DMat4, instanced: bool) -> Result<(), GltfError> {
        let Some(mesh) = self.doc.meshes().nth(mesh_index) else {
            return Err(self
                .cx
                .invalid(&format!("node {node_index}"), format!("mesh {mesh_index} does not exist")));
        };
        for primitive in mesh.primitives() {
            let mut location = format!("mesh {mesh_index} primitive {}", primitive.index());
            if instanced {
                location.push_str(&format!(" (node {node_index})"));
            }
            if primitive.mode() != gltf::mesh::Mode::Triangles {
                self.warn(format!(
                    "{location}: mode {:?} is not supported (triangles only): skipped",
                    primitive.mode()
                ));
                continue;
            }
            if let Some(mesh) = self.load_primitive(&primitive, &location, transform)? {
                self.out.meshes.push(mesh);
            }
        }
        Ok(())
    }

    fn warn(&mut self, message: String) {
        self.out
            .warnings
            .push(format!("{} ({}): {message}", self.cx.key, self.cx.file_name()));
    }

    fn load_primitive(&mut self, primitive: &gltf::Primitive, location: &str, transform: DMat4) -> Result<Option<Mesh>, GltfError> {
        let cx = self.cx;
        let Some(positions) = primitive.get(&gltf::Semantic::Positions) else {
            return Err(cx.invalid(location, "has no POSITION attribute".into()));
        };
        let raw = accessor::read_floats(
            cx,
            &mut self.buffers,
            &positions,
            Expect {
                components: 3,
                allow_integer: true,
            },
            &format!("{location} POSITION"),
        )?;
        let vertex_count = positions.count();
        if let Some(bad) = raw.iter().position(|v| !v.is_finite()) {
            return Err(cx.invalid(
                location,
                format!(
                    "POSITION of vertex {} is not finite ({}); expected finite coordinates",
                    bad / 3,
                    raw[bad]
                ),
            ));
        }
        let mut world_positions = Vec::with_capacity(vertex_count);
        for p in raw.chunks_exact(3) {
            let world = transform.transform_point3(DVec3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])));
            let world = world.as_vec3();
            if !world.is_finite() {
                return Err(cx.invalid(location, "a position is not finite after the node and scene transforms".into()));
            }
            world_positions.push(world);
        }

        let normals = match primitive.get(&gltf::Semantic::Normals) {
            Some(accessor) => self.load_normals(&accessor, location, transform, vertex_count)?,
            None => None,
        };
        let uvs = match primitive.get(&gltf::Semantic::TexCoords(0)) {
            Some(accessor) => {
                check_count(cx, location, "TEXCOORD_0", &accessor, vertex_count)?;
                let raw = accessor::read_floats(
                    cx,
                    &mut self.buffers,
                    &accessor,
                    Expect {
                        components: 2,
                        allow_integer: true,
                    },
                    &format!("{location} TEXCOORD_0"),
                )?;
                if raw.iter().any(|v| !v.is_finite()) {
                    return Err(cx.invalid(location, "TEXCOORD_0 holds a non-finite value".into()));
                }
                Some(raw.chunks_exact(2).map(|uv| Vec2::new(uv[0], uv[1])).collect::<Vec<_>>())
            }
            None => None,
        };

        let flat: Vec<u32> = match primitive.indices() {
            Some(accessor) => accessor::read_indices(cx, &mut self.buffers, &accessor, vertex_count, location)?,
            None => {
                let n = u32::try_from(vertex_count).map_err(|_| cx.invalid(location, format!("{vertex_count} vertices is too many")))?;
                (0..n).collect()
            }
        };
        if flat.len() % 3 != 0 {
            return Err(cx.invalid(
                location,
                format!("has {} indices; expected a multiple of 3 (triangles)", flat.len()),
            ));
        }
        // glTF: a negative determinant flips the winding of front faces; keep them
        // counter-clockwise in world space.
        let mirrored = DMat3::from_mat4(transform).determinant() < 0.0;
        let indices: Vec<[u32; 3]> = flat
            .chunks_exact(3)
            .map(|t| if mirrored { [t[0], t[2], t[1]] } else { [t[0], t[1], t[2]] })
            .collect();
        if indices.is_empty() {
            self.warn(format!("{location}: no triangles: skipped"));
            return Ok(None);
        }
        let material = self.material_slot(primitive.material(), location)?;
        let label = format!("{} ({}) {location}", cx.key, cx.file_name());
        Ok(Some(Mesh {
            positions: world_positions,
            normals,
            uvs,
            indices,
            material,
            label,
        }))
    }

    fn load_normals(
        &mut self,
        accessor: &gltf::Accessor,
        location: &str,
        transform: DMat4,
        vertex_count: usize,
    ) -> Result<Option<Vec<Vec3>>, GltfError> {
        let cx = self.cx;
        check_count(cx, location, "NORMAL", accessor, vertex_count)?;
        let raw = accessor::read_floats(
            cx,
            &mut self.buffers,
            accessor,
            Expect {
                components: 3,
                allow_integer: true,
            },
            &format!("{location} NORMAL"),
        )?;
        if raw.iter().any(|v| !v.is_finite()) {
            return Err(cx.invalid(location, "NORMAL holds a non-finite value".into()));
        }
        let normal_matrix = DMat3::from_mat4(transform).inverse().transpose();
        let mut normals = Vec::with_capacity(vertex_count);
        for n in raw.chunks_exact(3) {
            let world = (normal_matrix * DVec3::new(f64::from(n[0]), f64::from(n[1]), f64::from(n[2]))).normalize_or_zero();
            if world == DVec3::ZERO || !world.is_finite() {
                self.warn(format!(
                    "{location}: a NORMAL is zero or degenerate: the primitive uses geometric normals"
                ));
                return Ok(None);
            }
            normals.push(world.as_vec3());
        }
        Ok(Some(normals))
    }

    /// The output index of glTF material `material` (building it on first use).
    fn material_slot(&mut self, material: gltf::Material, location: &str) -> Result<u32, GltfError> {
        if let Some(&slot) = self.material_slots.get(&material.index()) {
            return Ok(slot);
        }
        let built = self.build_material(&material, location)?;
        let slot = u32::try_from(self.out.materials.len()).map_err(|_| self.cx.invalid(location, "too many materials".into()))?;
        self.out.materials.push(built);
        self.material_slots.insert(material.index(), slot);
        Ok(slot)
    }

    fn build_material(&mut self, material: &gltf::Material, location: &str) -> Result<Material, GltfError> {
        let name = match material.index() {
            Some(i) => format!("material {i}"),
            None => "the default material".to_string(),
        };
        let pbr = material.pbr_metallic_roughness();
        let factor = pbr.base_color_factor();
        let strength = material.emissive_strength().unwrap_or(1.0);
        let emissive = material.emissive_factor().map(|c| c * strength);
        let values = [factor[0], factor[1], factor[2], emissive[0], emissive[1], emissive[2]];
        if values.iter().any(|v| !v.is_finite() || *v < 0.0) {
            return Err(self.cx.invalid(
                &name,
                format!("(used by {location}) has a negative or non-finite colour {values:?}; expected finite values >= 0"),
            ));
        }
        let (base_color, base_color_texture) = match self.base_color_override {
            Some(rgb) => (Vec3::from(rgb), None),
            None => {
                let texture = match pbr.base_color_texture() {
                    Some(info) => self.texture(&info, &name, "base colour"),
                    None => None,
                };
                (Vec3::new(factor[0], factor[1], factor[2]), texture)
            }
        };
        let emission = Vec3::from(emissive);
        let emissive_texture = match material.emissive_texture() {
            Some(info) if emission != Vec3::ZERO => self.texture(&info, &name, "emissive"),
            _ => None,
        };
        Ok(Material {
            base_color,
            base_color_texture,
            emission,
            emissive_texture,
            double_sided: material.double_sided(),
        })
    }

    /// The texture of `info`, or `None` with a warning when its image cannot be used.
    fn texture(&mut self, info: &gltf::texture::Info, material: &str, role: &str) -> Option<Arc<Texture>> {
        let texture = info.texture();
        let image_index = texture.source().index();
        let transform = info.texture_transform();
        let tex_coord = transform.as_ref().and_then(|t| t.tex_coord()).unwrap_or(info.tex_coord());
        if tex_coord != 0 {
            self.warn(format!(
                "{material}: the {role} texture uses TEXCOORD_{tex_coord}; only TEXCOORD_0 is read: texture ignored"
            ));
            return None;
        }
        let decoded = match self.images.get(&image_index) {
            Some(Ok(decoded)) => decoded.clone(),
            Some(Err(())) => return None,
            None => match self.decode_image(&texture.source()) {
                Ok(decoded) => {
                    let decoded = Arc::new(decoded);
                    self.images.insert(image_index, Ok(decoded.clone()));
                    decoded
                }
                Err(reason) => {
                    self.warn(format!(
                        "{material}: {role} texture (texture {}, image {image_index}): {reason}: using the factor alone",
                        texture.index()
                    ));
                    self.images.insert(image_index, Err(()));
                    return None;
                }
            },
        };
        let wrap = |mode: gltf::texture::WrappingMode| match mode {
            gltf::texture::WrappingMode::Repeat => Wrap::Repeat,
            gltf::texture::WrappingMode::ClampToEdge => Wrap::ClampToEdge,
            gltf::texture::WrappingMode::MirroredRepeat => Wrap::MirroredRepeat,
        };
        let sampler = texture.sampler();
        Some(Arc::new(Texture {
            width: decoded.width,
            height: decoded.height,
            texels: decoded.texels.clone(),
            wrap_u: wrap(sampler.wrap_s()),
            wrap_v: wrap(sampler.wrap_t()),
            transform: transform.map_or(Mat3::IDENTITY, |t| texture_transform_matrix(t.offset(), t.rotation(), t.scale())),
        }))
    }

    fn decode_image(&mut self, image: &gltf::Image) -> Result<image::Decoded, String> {
        let bytes = match image.source() {
            gltf::image::Source::View { view, .. } => self
                .buffers
                .view(self.cx, &view, &format!("image {}", image.index()))
                .map_err(|e| e.to_string())?
                .to_vec(),
            gltf::image::Source::Uri { uri, .. } => {
                read_uri(self.cx, self.folder, uri, &format!("image {}", image.index())).map_err(|e| match e {
                    GltfError::Read { file, source, .. } => format!("cannot read {}: {source}", file.display()),
                    other => other.to_string(),
                })?
            }
        };
        let name = match image.source() {
            gltf::image::Source::Uri { uri, .. } if !uri.starts_with("data:") => format!(" {uri}"),
            _ => String::new(),
        };
        image::decode(&bytes).map_err(|reason| format!("image{name}: {reason}"))
    }
}

/// `KHR_texture_transform` as `uv' = T R S [u, v, 1]` (the extension's GLSL, column-major).
pub fn texture_transform_matrix(offset: [f32; 2], rotation: f32, scale: [f32; 2]) -> Mat3 {
    let (sin, cos) = rotation.sin_cos();
    let translation = Mat3::from_cols(Vec3::X, Vec3::Y, Vec3::new(offset[0], offset[1], 1.0));
    let rotation = Mat3::from_cols(Vec3::new(cos, sin, 0.0), Vec3::new(-sin, cos, 0.0), Vec3::Z);
    let scale = Mat3::from_diagonal(Vec3::new(scale[0], scale[1], 1.0));
    translation * rotation * scale
}

/// The bytes behind a buffer or image URI: a `data:` URI (base64) or a file relative to
/// the glTF's folder (percent-decoded).
pub(crate) fn read_uri(cx: &Context, folder: &Path, uri: &str, location: &str) -> Result<Vec<u8>, GltfError> {
    if let Some(rest) = uri.strip_prefix("data:") {
        let Some((header, payload)) = rest.split_once(',') else {
            return Err(cx.invalid(location, "malformed data: URI (no comma)".into()));
        };
        if !header.ends_with(";base64") {
            return Err(cx.unsupported(location, "data: URI without base64 encoding".into()));
        }
        return decode_base64(payload).ok_or_else(|| cx.invalid(location, "data: URI holds invalid base64".into()));
    }
    if uri.contains("://") {
        return Err(cx.unsupported(location, format!("URI {uri:?} is not a local file")));
    }
    let relative = percent_decode(uri).ok_or_else(|| cx.invalid(location, format!("URI {uri:?} has bad percent-encoding")))?;
    let file = folder.join(relative);
    cx.opened.borrow_mut().push(file.clone());
    read_regular(cx, location, &file)
}

/// Reads `file` after checking that it is a regular file, so a FIFO or a device named by a
/// glTF (as the file itself or behind a buffer or image URI) is refused instead of blocking
/// or reading without end, and a directory or a link loop is named as what it is.
fn read_regular(cx: &Context, location: &str, file: &Path) -> Result<Vec<u8>, GltfError> {
    brume_vdb::input::check_regular_file(file).map_err(|problem| cx.invalid(location, format!("{} {problem}", file.display())))?;
    std::fs::read(file).map_err(|e| cx.read_error(location, file, e))
}

fn percent_decode(s: &str) -> Option<String> {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let hex = s.get(i + 1..i + 3)?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

/// Standard base64 (RFC 4648), padding optional, ASCII whitespace ignored.
fn decode_base64(text: &str) -> Option<Vec<u8>> {
    let value = |c: u8| -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => u32::from(c - b'A'),
            b'a'..=b'z' => u32::from(c - b'a') + 26,
            b'0'..=b'9' => u32::from(c - b'0') + 52,
            b'+' | b'-' => 62,
            b'/' | b'_' => 63,
            _ => return None,
        })
    };
    let symbols: Vec<u8> = text.bytes().filter(|c| !c.is_ascii_whitespace()).collect();
    let trimmed = symbols
        .strip_suffix(b"==")
        .or_else(|| symbols.strip_suffix(b"="))
        .unwrap_or(&symbols);
    let mut out = Vec::with_capacity(trimmed.len() * 3 / 4);
    for chunk in trimmed.chunks(4) {
        if chunk.len() == 1 {
            return None;
        }
        let mut acc = 0u32;
        for (i, &c) in chunk.iter().enumerate() {
            acc |= value(c)? << (18 - 6 * i);
        }
        let bytes = acc.to_be_bytes();
        out.extend_from_slice(&bytes[1..chunk.len()]);
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_round_trips() {
        assert_eq!(decode_base64("aGVsbG8gd29ybGQ=").as_deref(), Some(&b"hello world"[..]));
        assert_eq!(decode_base64("aGk").as_deref(), Some(&b"hi"[..]));
        assert_eq!(decode_base64("").as_deref(), Some(&b""[..]));
        assert!(decode_base64("a").is_none());
        assert!(decode_base64("a*bc").is_none());
    }

    #[test]
    fn percent_decoding() {
        assert_eq!(percent_decode("my%20file.bin").as_deref(), Some("my file.bin"));
        assert!(percent_decode("bad%2").is_none());
    }

    #[test]
    fn texture_transform_follows_the_extension() {
        let m = texture_transform_matrix([0.5, 0.25], 0.0, [2.0, 3.0]);
        assert_eq!(m * Vec3::new(1.0, 1.0, 1.0), Vec3::new(2.5, 3.25, 1.0));
        let r = texture_transform_matrix([0.0, 0.0], std::f32::consts::FRAC_PI_2, [1.0, 1.0]);
        let v = r * Vec3::new(1.0, 0.0, 1.0);
        assert!((v - Vec3::new(0.0, 1.0, 1.0)).length() < 1e-6, "{v}");
    }
}

/// A per-vertex attribute must have one element per position.
fn check_count(cx: &Context, location: &str, attribute: &str, accessor: &gltf::Accessor, vertex_count: usize) -> Result<(), GltfError> {
    if accessor.count() == vertex_count {
        return Ok(());
    }
    Err(cx.invalid(
        location,
        format!(
            "{attribute} has {} elements; expected {vertex_count} (the POSITION count)",
            accessor.count()
        ),
    ))
}
