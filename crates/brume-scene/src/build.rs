//! From a validated [`SceneDesc`] to a render-ready [`brume_render::Scene`]: VDB grids are
//! loaded (only the grids the scene references; each file parsed once), placed in the
//! world, and checked for what the renderer can't use.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use brume_render::surfaces::Surfaces;
use brume_render::{Camera, Emission, GridMedium, Light, MediumParams, RenderSettings, Scene};
use brume_vdb::{FloatGrid, GridClass, VdbError, VdbFile};
use glam::{DVec3, Vec3};

use crate::desc::{IntegratorDesc, LightDesc, SceneDesc, VolumeDesc};

/// Why a valid scene description could not be turned into a render scene.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// A VDB file or grid could not be read.
    #[error("{scene}: {key}: {source}")]
    Vdb {
        /// The scene file.
        scene: PathBuf,
        /// The scene key that referenced the grid, e.g. `volumes[0].density_grid`.
        key: String,
        /// The reader's error (names the VDB file and grid).
        source: VdbError,
    },
    /// The grid exists but can't be rendered as asked.
    #[error("{scene}: {key}: {file}: {reason}")]
    Unusable {
        /// The scene file.
        scene: PathBuf,
        /// The scene key.
        key: String,
        /// The VDB file.
        file: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A glTF file could not be loaded.
    #[error("{scene}: {source}")]
    Gltf {
        /// The scene file.
        scene: PathBuf,
        /// The loader's error (names the glTF file, the scene key and the mesh/material).
        source: crate::gltf::GltfError,
    },
    /// A feature the renderer does not support yet.
    #[error("{scene}: {key}: {reason}")]
    Unsupported {
        /// The scene file.
        scene: PathBuf,
        /// The scene key.
        key: String,
        /// What is missing.
        reason: String,
    },
}

/// A scene ready to render, with the settings it asks for.
#[derive(Debug)]
pub struct BuiltScene {
    /// The render scene.
    pub scene: Scene,
    /// Film and sampling settings from the file.
    pub settings: RenderSettings,
    /// The integrator the file asks for.
    pub integrator: IntegratorDesc,
    /// Output path from the file, if any.
    pub output: Option<PathBuf>,
    /// Non-fatal remarks for the user.
    pub warnings: Vec<String>,
    /// Every file the scene read: the scene file, its VDB files, its glTF files with their
    /// external buffers and images (no output of the run may replace them).
    pub inputs: Vec<PathBuf>,
}

/// Loads every grid `desc` references and assembles the render scene.
pub fn build_scene(desc: &SceneDesc) -> Result<BuiltScene, BuildError> {
    let scene_path = desc.source.clone();
    let mut warnings = Vec::new();
    let mut inputs = vec![scene_path.clone()];
    inputs.extend(desc.volumes.iter().map(|vol| vol.file.clone()));
    let surfaces = build_surfaces(desc, &mut warnings, &mut inputs)?;
    let mut files: BTreeMap<PathBuf, VdbFile> = BTreeMap::new();
    let mut media = Vec::new();
    for vol in &desc.volumes {
        let medium = build_medium(&scene_path, vol, &mut files, &mut warnings)?;
        match medium {
            Some(m) => media.push(m),
            None => warnings.push(format!(
                "{}: {}: grid has no active voxels; nothing to render",
                vol.file.display(),
                vol.key
            )),
        }
    }
    let c = &desc.camera;
    let camera = Camera::new(
        DVec3::from(c.position),
        DVec3::from(c.look_at),
        DVec3::from(c.up),
        c.fov_y,
        desc.film.width,
        desc.film.height,
    );
    let lights = desc
        .lights
        .iter()
        .map(|l| match l {
            LightDesc::Directional { direction, irradiance } => Light::directional(DVec3::from(*direction), Vec3::from(*irradiance)),
            LightDesc::Point { position, intensity } => Light::Point {
                position: DVec3::from(*position),
                intensity: Vec3::from(*intensity),
            },
        })
        .collect();
    let environment = desc
        .environment
        .as_ref()
        .map(|e| Vec3::from(e.radiance))
        .filter(|e| *e != Vec3::ZERO);
    let settings = RenderSettings {
        width: desc.film.width,
        height: desc.film.height,
        spp: desc.film.spp,
        seed: desc.film.seed,
    };
    Ok(BuiltScene {
        scene: Scene::new(camera, lights, environment, media, surfaces),
        settings,
        integrator: desc.integrator.clone(),
        output: desc.film.output.clone(),
        warnings,
        inputs,
    })
}

fn open<'f>(scene: &Path, key: &str, path: &Path, files: &'f mut BTreeMap<PathBuf, VdbFile>) -> Result<&'f VdbFile, BuildError> {
    if !files.contains_key(path) {
        let f = VdbFile::open(path).map_err(|source| BuildError::Vdb {
            scene: scene.to_path_buf(),
            key: key.to_string(),
            source,
        })?;
        files.insert(path.to_path_buf(), f);
    }
    files.get(path).ok_or_else(|| BuildError::Unsupported {
        scene: scene.to_path_buf(),
        key: key.to_string(),
        reason: "internal: file cache".into(),
    })
}

/// The density grid's name: as given, else "density", else the file's only scalar grid.
fn density_grid_name(scene: &Path, vol: &VolumeDesc, file: &VdbFile) -> Result<String, BuildError> {
    if let Some(name) = &vol.density_grid {
        return Ok(name.clone());
    }
    let names: Vec<&str> = file.grids().iter().map(|g| g.name.as_str()).collect();
    if names.contains(&"density") {
        return Ok("density".into());
    }
    let scalar: Vec<&str> = file
        .grids()
        .iter()
        .filter(|g| g.value_type.is_scalar())
        .map(|g| g.name.as_str())
        .collect();
    match scalar.as_slice() {
        [one] => Ok((*one).to_string()),
        _ => Err(BuildError::Unusable {
            scene: scene.to_path_buf(),
            key: format!("{}.density_grid", vol.key),
            file: vol.file.clone(),
            reason: format!(
                "no grid named \"density\" and {} scalar grids ({}); name one with density_grid",
                scalar.len(),
                names.join(", ")
            ),
        }),
    }
}

fn load_scalar(scene: &Path, key: &str, vol: &VolumeDesc, file: &VdbFile, name: &str) -> Result<FloatGrid, BuildError> {
    let grid = file.read_float_grid(name).map_err(|source| BuildError::Vdb {
        scene: scene.to_path_buf(),
        key: key.to_string(),
        source,
    })?;
    if matches!(grid.class(), GridClass::LevelSet) {
        return Err(BuildError::Unusable {
            scene: scene.to_path_buf(),
            key: key.to_string(),
            file: vol.file.clone(),
            reason: format!("grid \"{name}\": level set grids are surfaces, convert to a fog volume"),
        });
    }
    Ok(grid)
}

fn build_medium(
    scene: &Path,
    vol: &VolumeDesc,
    files: &mut BTreeMap<PathBuf, VdbFile>,
    warnings: &mut Vec<String>,
) -> Result<Option<GridMedium>, BuildError> {
    let file = open(scene, &format!("{}.file", vol.key), &vol.file, files)?;
    let name = density_grid_name(scene, vol, file)?;
    let key = format!("{}.density_grid", vol.key);
    let density = load_scalar(scene, &key, vol, file, &name)?;
    let nonfinite = density.nonfinite_count();
    if nonfinite > 0 {
        warnings.push(format!(
            "{}: grid \"{name}\": {nonfinite} non-finite voxels are treated as zero density",
            vol.file.display()
        ));
    }
    let object_to_world = vol.transform.to_matrix();
    let emission = match &vol.emission_grid {
        None => None,
        Some(em_name) => {
            let key = format!("{}.emission_grid", vol.key);
            let grid = load_scalar(scene, &key, vol, file, em_name)?;
            let radiance = Vec3::from(vol.emission_color) * vol.emission_scale;
            let index_to_world = object_to_world * grid.index_to_world();
            (radiance != Vec3::ZERO).then(|| Emission {
                grid: Arc::new(grid),
                radiance,
                index_to_world,
            })
        }
    };
    let params = MediumParams {
        density_scale: vol.density_scale as f32,
        albedo: Vec3::from(vol.albedo),
        anisotropy: f64::from(vol.anisotropy),
    };
    Ok(GridMedium::new(Arc::new(density), object_to_world, &params, emission))
}

/// Loads every `[[meshes]]` file and builds the surface BVH; `None` without meshes.
fn build_surfaces(desc: &SceneDesc, warnings: &mut Vec<String>, inputs: &mut Vec<PathBuf>) -> Result<Option<Surfaces>, BuildError> {
    if desc.meshes.is_empty() {
        return Ok(None);
    }
    let mut meshes = Vec::new();
    let mut materials = Vec::new();
    for m in &desc.meshes {
        let loaded =
            crate::gltf::load_gltf(&m.file, m.transform.to_matrix(), m.base_color_override, &m.key).map_err(|source| BuildError::Gltf {
                scene: desc.source.clone(),
                source,
            })?;
        let offset = materials.len() as u32;
        warnings.extend(loaded.warnings);
        inputs.extend(loaded.inputs);
        materials.extend(loaded.materials);
        meshes.extend(loaded.meshes.into_iter().map(|mut mesh| {
            mesh.material += offset;
            mesh
        }));
    }
    if meshes.iter().all(|m| m.indices.is_empty()) {
        warnings.push(format!("{}: the [[meshes]] hold no triangles", desc.source.display()));
        return Ok(None);
    }
    Ok(Some(Surfaces::new(meshes, materials)))
}
