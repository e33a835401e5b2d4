//! From a validated [`SceneDesc`] to a render-ready [`brume_render::Scene`]: VDB grids are
//! loaded (only the grids the scene references), placed in the world, and checked for
//! what the renderer can't use.
//!
//! **Sharing.** Each distinct VDB file is opened once (files are told apart by identity:
//! device and inode on Unix, the canonical path elsewhere, so two spellings of a path or
//! a hard link are one file), and each distinct (file, grid) is decoded once; volumes
//! that use it share the decoded grid (`Arc`). A scene of 1,000 volumes referencing one
//! file holds one copy of its grid. [`BuiltScene::grids`] counts the decodes and bytes.
//!
//! **Instancing** (issue 17). Volumes whose majorant grids would be built from the same
//! inputs share one too ([`brume_render::MajorantCache`]): the same density grid (same
//! file and grid), the same scalar extinction scale (`density_scale` × the largest channel
//! of `extinction_color`; a principled shader's `density` × its extinction bound), and,
//! for an emitting or motion-blurred volume, the same emission floor, bounds and dilation
//! (see the render crate's `majorant_cache` for the exact key). Transforms, albedo, phase
//! and colour grids are not in it. Each distinct majorant grid is built once and counted
//! once ([`GridLoadStats::majorants_built`], [`GridLoadStats::majorant_bytes`]).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use brume_render::phase::{Draine, HenyeyGreenstein, Phase};
use brume_render::surfaces::Surfaces;
use brume_render::{
    Camera, CameraParams, Emission, EnvMap, FilterKind, GridMedium, Light, MajorantCache, MediumParams, MotionBlur, PixelFilter,
    PrincipledParams, Projection, RenderSettings, Scene, SphereLight, ThinLens, Velocity,
};
use brume_vdb::{FloatGrid, GridClass, VdbError, VdbFile, Vec3Grid};
use glam::{DVec3, Vec3};

use crate::desc::{
    EnvMapDesc, FilterDesc, IntegratorDesc, LightDesc, MeshDesc, PhaseDesc, PrincipledDesc, ProjectionDesc, SceneDesc, VolumeDesc,
};
use crate::prefetch::Prefetch;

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
    /// An environment map could not be read.
    #[error("{scene}: {key}: {source}")]
    Image {
        /// The scene file.
        scene: PathBuf,
        /// The scene key, `environment.map`.
        key: String,
        /// The reader's error (names the image file); boxed, it is large.
        source: Box<brume_exr::ExrError>,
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
    /// What loading the grids cost, each distinct grid counted once.
    pub grids: GridLoadStats,
    /// Whether the surfaces came from the previous frame's build
    /// ([`build_scene_reusing`]) instead of being loaded and built again.
    pub surfaces_reused: bool,
    /// The meshes the surfaces were built from, with the warnings and inputs of loading
    /// them (handed to the next frame's build).
    mesh_part: (Vec<MeshDesc>, Vec<String>, Vec<PathBuf>),
}

/// What one frame's build hands to the next (issue 14): the surfaces (glTF meshes and
/// their BVH), reused when the next frame names the same meshes.
#[derive(Debug)]
pub struct FrameReuse {
    meshes: Vec<MeshDesc>,
    surfaces: Option<Surfaces>,
    warnings: Vec<String>,
    inputs: Vec<PathBuf>,
}

impl BuiltScene {
    /// Moves the surfaces out (the scene keeps none) for [`build_scene_reusing`].
    pub fn take_reuse(&mut self) -> FrameReuse {
        let (meshes, warnings, inputs) = std::mem::take(&mut self.mesh_part);
        FrameReuse {
            meshes,
            surfaces: self.scene.surfaces.take(),
            warnings,
            inputs,
        }
    }
}

/// The grids a build decoded: each distinct (file, grid) once, however many volumes
/// share it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GridLoadStats {
    /// Distinct VDB files opened.
    pub files_opened: usize,
    /// Distinct grids decoded.
    pub grids_decoded: usize,
    /// Memory of the decoded grids ([`brume_vdb::SparseGrid::memory_bytes`]), each once.
    pub grid_bytes: usize,
    /// Bytes of their leaf voxel values, each grid once.
    pub leaf_voxel_bytes: usize,
    /// Distinct majorant grids built (instanced volumes share one; issue 17).
    pub majorants_built: usize,
    /// Memory of the distinct majorant grids' cells (majorant and minorant), each once.
    pub majorant_bytes: usize,
}

/// Loads every grid `desc` references and assembles the render scene.
pub fn build_scene(desc: &SceneDesc) -> Result<BuiltScene, BuildError> {
    build_scene_reusing(desc, None)
}

/// [`build_scene`] for a frame of a sequence: the surfaces of `previous` (the last frame's
/// [`BuiltScene::take_reuse`]) are reused as they are when `desc` names the same meshes
/// (same files, transforms and materials), instead of being loaded and built again.
pub fn build_scene_reusing(desc: &SceneDesc, previous: Option<FrameReuse>) -> Result<BuiltScene, BuildError> {
    let scene_path = desc.source.clone();
    let mut warnings = Vec::new();
    let mut inputs = vec![scene_path.clone()];
    inputs.extend(desc.volumes.iter().map(|vol| vol.file.clone()));
    let (surfaces, mesh_part, surfaces_reused) = match previous.filter(|p| p.meshes == desc.meshes) {
        Some(p) => (p.surfaces, (p.meshes, p.warnings, p.inputs), true),
        None => {
            let (mut mesh_warnings, mut mesh_inputs) = (Vec::new(), Vec::new());
            let surfaces = build_surfaces(desc, &mut mesh_warnings, &mut mesh_inputs)?;
            (surfaces, (desc.meshes.clone(), mesh_warnings, mesh_inputs), false)
        }
    };
    warnings.extend(mesh_part.1.iter().cloned());
    inputs.extend(mesh_part.2.iter().cloned());
    // v2 (issue 14): the shutter in seconds, `None` without blur.
    let shutter = desc.animation.and_then(|a| a.shutter_seconds());
    let mut grids = GridCache::new(&scene_path, &desc.prefetch);
    let mut media = Vec::new();
    for vol in &desc.volumes {
        let medium = build_medium(&scene_path, vol, &mut grids, &mut warnings, shutter)?;
        match medium {
            Some(m) => media.push(m),
            None => warnings.push(format!(
                "{}: {}: grid has no active voxels; nothing to render",
                vol.file.display(),
                vol.key
            )),
        }
    }
    let camera = build_camera(desc);
    let mut lights = Vec::new();
    let mut sphere_lights = Vec::new();
    for light in &desc.lights {
        match light {
            LightDesc::Directional { direction, irradiance } => {
                lights.push(Light::directional(DVec3::from(*direction), Vec3::from(*irradiance)))
            }
            LightDesc::Point { position, intensity } => lights.push(Light::Point {
                position: DVec3::from(*position),
                intensity: Vec3::from(*intensity),
            }),
            LightDesc::Sun {
                direction,
                irradiance,
                angle,
            } => lights.push(Light::sun(DVec3::from(*direction), Vec3::from(*irradiance), *angle)),
            LightDesc::Spot {
                position,
                look_at,
                intensity,
                cutoff_angle,
                beam_width,
            } => lights.push(Light::spot(
                DVec3::from(*position),
                DVec3::from(*look_at),
                Vec3::from(*intensity),
                *cutoff_angle,
                *beam_width,
            )),
            LightDesc::Sphere {
                position,
                radius,
                radiance,
            } => sphere_lights.push(SphereLight {
                center: DVec3::from(*position),
                radius: *radius,
                radiance: Vec3::from(*radiance),
            }),
        }
    }
    let environment = desc
        .environment
        .as_ref()
        .map(|e| Vec3::from(e.radiance))
        .filter(|e| *e != Vec3::ZERO);
    let environment_map = match desc.environment.as_ref().and_then(|e| e.map.as_ref()) {
        Some(map) => {
            inputs.push(map.file.clone());
            Some(load_environment_map(&scene_path, map, &mut warnings)?)
        }
        None => None,
    };
    let settings = RenderSettings {
        width: desc.film.width,
        height: desc.film.height,
        spp: desc.film.spp,
        seed: desc.film.seed,
        sampler: desc.film.sampler,
    };
    let mut scene = Scene::new(camera, lights, environment, media, surfaces);
    scene.environment_map = environment_map;
    scene.sphere_lights = sphere_lights;
    if !desc.integrator.emission_nee {
        // Emission gathered by delta tracking only.
        scene.volume_light = None;
    }
    // Motion blur only where a medium moves: otherwise no sample draws a time.
    if let Some((open, close)) = shutter.filter(|_| scene.media.iter().any(GridMedium::has_velocity)) {
        scene.motion = Some(MotionBlur { open, close });
        // The volume light samples the static emission cells: a moving emitter's light
        // would miss where its advected emission lies (and the MIS weights of tracking
        // assume it does not), so emission is gathered by tracking alone then.
        if scene.media.iter().any(|m| m.has_velocity() && m.emits()) {
            scene.volume_light = None;
        }
    }
    Ok(BuiltScene {
        scene,
        settings,
        integrator: desc.integrator.clone(),
        output: desc.film.output.clone(),
        warnings,
        inputs,
        grids: GridLoadStats {
            majorants_built: grids.majorants.built(),
            majorant_bytes: grids.majorants.bytes(),
            ..grids.stats
        },
        surfaces_reused,
        mesh_part,
    })
}

/// The render camera: the rig's look-at frame moved into the world, its projection, lens
/// and pixel filter.
fn build_camera(desc: &SceneDesc) -> Camera {
    let c = &desc.camera;
    let (position, look_at, up) = c.world_frame();
    let projection = match c.projection {
        ProjectionDesc::Perspective { fov_y } => Projection::Perspective { fov_y_deg: fov_y },
        ProjectionDesc::Orthographic { height } => Projection::Orthographic { height },
    };
    let filter = match desc.film.filter {
        FilterDesc::Box => PixelFilter::BOX,
        FilterDesc::Gaussian { stddev } => PixelFilter::new(FilterKind::Gaussian { stddev }),
        FilterDesc::BlackmanHarris { width } => PixelFilter::new(FilterKind::BlackmanHarris { width }),
    };
    Camera::from_params(&CameraParams {
        position,
        look_at,
        up,
        projection,
        lens: c.lens.map(|l| ThinLens {
            aperture_radius: l.aperture_radius,
            focus_distance: l.focus_distance,
        }),
        filter,
        width: desc.film.width,
        height: desc.film.height,
    })
}

/// Most memory an environment map's decode may take (a 16k × 8k RGBA `f32` map is 2 GiB).
const MAX_ENVIRONMENT_MAP_BYTES: u64 = 4 << 30;

/// Reads an equirectangular map through the bounded EXR or RGBE reader (by extension): RGB (or luminance),
/// non-finite and negative pixels zeroed with a warning, then the sampling distribution.
fn load_environment_map(scene: &Path, map: &EnvMapDesc, warnings: &mut Vec<String>) -> Result<EnvMap, BuildError> {
    let key = "environment.map";
    let image_error = |source| BuildError::Image {
        scene: scene.to_path_buf(),
        key: key.to_owned(),
        source: Box::new(source),
    };
    let unusable = |reason: String| BuildError::Unusable {
        scene: scene.to_path_buf(),
        key: key.to_owned(),
        file: map.file.clone(),
        reason,
    };
    let image = match crate::desc::MapFormat::of(&map.file) {
        Some(crate::desc::MapFormat::Radiance) => brume_exr::read_rgbe_limited(&map.file, MAX_ENVIRONMENT_MAP_BYTES),
        _ => brume_exr::read_exr_limited(&map.file, MAX_ENVIRONMENT_MAP_BYTES),
    }
    .map_err(image_error)?;
    if image.width == 0 || image.height == 0 {
        return Err(unusable(format!(
            "the map is {} x {} pixels: expected at least one pixel",
            image.width, image.height
        )));
    }
    let mut rgb = image.rgb().map_err(image_error)?;
    let (mut nonfinite, mut negative) = (0usize, 0usize);
    for value in rgb.iter_mut().flatten() {
        if !value.is_finite() {
            nonfinite += 1;
            *value = 0.0;
        } else if *value < 0.0 {
            negative += 1;
            *value = 0.0;
        }
    }
    if nonfinite > 0 {
        warnings.push(format!(
            "{}: {key}: {nonfinite} non-finite pixel values (NaN or infinite) are treated as zero",
            map.file.display()
        ));
    }
    if negative > 0 {
        warnings.push(format!(
            "{}: {key}: {negative} negative pixel values are treated as zero",
            map.file.display()
        ));
    }
    EnvMap::new(image.width, image.height, rgb, map.scale, map.rotate_y)
        .ok_or_else(|| unusable("the map's total radiance overflows (scale too large)".to_owned()))
}

/// What a file is, for telling distinct files apart.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub(crate) enum FileId {
    /// Device and inode (Unix).
    Inode(u64, u64),
    /// The canonical path (elsewhere).
    #[cfg(not(unix))]
    Canonical(PathBuf),
}

pub(crate) fn file_id(path: &Path) -> std::io::Result<FileId> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt as _;
        let metadata = std::fs::metadata(path)?;
        Ok(FileId::Inode(metadata.dev(), metadata.ino()))
    }
    #[cfg(not(unix))]
    {
        Ok(FileId::Canonical(std::fs::canonicalize(path)?))
    }
}

/// The scene key `{0}.{1}`, formatted only when an error names it.
struct SubKey<'a>(&'a str, &'a str);

impl std::fmt::Display for SubKey<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}.{}", self.0, self.1)
    }
}

/// The use a grid is put to, for warnings.
#[derive(Clone, Copy)]
enum Role {
    Density,
    Emission,
    /// A principled shader's `temperature_grid`.
    Temperature,
}

/// The open files and decoded grids of one build, each distinct one once.
struct GridCache<'s> {
    scene: &'s Path,
    /// The files and density grids decoded ahead of the build (issue 17; `crate::prefetch`).
    prefetch: &'s Prefetch,
    /// File index to a grid decoded ahead (its index in the file), until it is asked for.
    prefetched: BTreeMap<usize, (usize, FloatGrid)>,
    files: Vec<VdbFile>,
    /// Path as written in the scene (resolved) to index in `files`.
    by_path: BTreeMap<PathBuf, usize>,
    /// File identity to index in `files`.
    by_id: BTreeMap<FileId, usize>,
    /// (file index, grid index) to the decoded grid.
    grids: BTreeMap<(usize, usize), Arc<FloatGrid>>,
    /// (file index, grid index) to the decoded vec3 grid (`color_grid`).
    vec3_grids: BTreeMap<(usize, usize), Arc<Vec3Grid>>,
    /// (file index, grid index, role) already warned about.
    warned: BTreeSet<(usize, usize, u8)>,
    stats: GridLoadStats,
    /// The majorant grids built so far, shared by volumes with equal inputs (issue 17).
    majorants: MajorantCache,
}

impl<'s> GridCache<'s> {
    fn new(scene: &'s Path, prefetch: &'s Prefetch) -> Self {
        GridCache {
            scene,
            prefetch,
            prefetched: BTreeMap::new(),
            files: Vec::new(),
            by_path: BTreeMap::new(),
            by_id: BTreeMap::new(),
            grids: BTreeMap::new(),
            vec3_grids: BTreeMap::new(),
            warned: BTreeSet::new(),
            stats: GridLoadStats::default(),
            majorants: MajorantCache::new(),
        }
    }

    fn vdb_error(&self, key: &(impl std::fmt::Display + ?Sized), source: VdbError) -> BuildError {
        BuildError::Vdb {
            scene: self.scene.to_path_buf(),
            key: key.to_string(),
            source,
        }
    }

    /// The index of the open file at `path`, opening it on first use.
    fn open(&mut self, key: &(impl std::fmt::Display + ?Sized), path: &Path) -> Result<usize, BuildError> {
        if let Some(&index) = self.by_path.get(path) {
            return Ok(index);
        }
        // The file opened (and its density grid decoded) ahead, if it was: the same steps,
        // run earlier; a failed one is run again here, for its error.
        let mut fetched = self.prefetch.take(path);
        let id = match &fetched {
            Some(fetched) => fetched.id.clone(),
            None => file_id(path).map_err(|source| {
                self.vdb_error(
                    key,
                    VdbError::Io {
                        path: path.to_path_buf(),
                        source,
                    },
                )
            })?,
        };
        let index = match self.by_id.get(&id) {
            Some(&index) => index,
            None => {
                let index = self.files.len();
                let file = match fetched.take() {
                    Some(fetched) => {
                        if let Some(grid) = fetched.grid {
                            self.prefetched.insert(index, grid);
                        }
                        fetched.file
                    }
                    None => VdbFile::open(path).map_err(|source| self.vdb_error(key, source))?,
                };
                self.files.push(file);
                self.stats.files_opened += 1;
                self.by_id.insert(id, index);
                index
            }
        };
        self.by_path.insert(path.to_path_buf(), index);
        Ok(index)
    }

    fn file(&self, index: usize) -> &VdbFile {
        &self.files[index]
    }

    /// The scalar grid `name` of file `file`, decoded on first use; a level set is refused.
    fn grid(
        &mut self,
        key: &(impl std::fmt::Display + ?Sized),
        vol: &VolumeDesc,
        file: usize,
        name: &str,
        role: Role,
        warnings: &mut Vec<String>,
    ) -> Result<Arc<FloatGrid>, BuildError> {
        let vdb = &self.files[file];
        let index = vdb.find_grid(name).map_err(|source| self.vdb_error(key, source))?;
        let grid = match self.grids.get(&(file, index)) {
            Some(grid) => Arc::clone(grid),
            None => {
                let grid = match self.prefetched.remove(&file) {
                    Some((decoded, grid)) if decoded == index => grid,
                    other => {
                        if let Some(other) = other {
                            self.prefetched.insert(file, other);
                        }
                        vdb.read_float_grid_at(index).map_err(|source| self.vdb_error(key, source))?
                    }
                };
                self.stats.grids_decoded += 1;
                self.stats.grid_bytes += grid.memory_bytes();
                self.stats.leaf_voxel_bytes += grid.leaf_value_bytes();
                let grid = Arc::new(grid);
                self.grids.insert((file, index), Arc::clone(&grid));
                grid
            }
        };
        if matches!(grid.class(), GridClass::LevelSet) {
            return Err(BuildError::Unusable {
                scene: self.scene.to_path_buf(),
                key: key.to_string(),
                file: vol.file.clone(),
                reason: format!("grid \"{name}\": level set grids are surfaces, convert to a fog volume"),
            });
        }
        if self.warned.insert((file, index, role as u8)) {
            let what = match role {
                Role::Density => "density",
                Role::Emission => "emission",
                Role::Temperature => "temperature (0 K)",
            };
            let nonfinite = grid.nonfinite_count();
            if nonfinite > 0 {
                warnings.push(format!(
                    "{}: grid \"{name}\": {nonfinite} non-finite voxels are treated as zero {what}",
                    vol.file.display()
                ));
            }
            let negative = grid.negative_count();
            if negative > 0 {
                let min = grid
                    .active_index_bbox()
                    .map(|(lo, hi)| grid.value_range(lo, hi).min)
                    .filter(|min| *min < 0.0)
                    .map(|min| format!(" (down to {min:e})"))
                    .unwrap_or_default();
                warnings.push(format!(
                    "{}: grid \"{name}\": {negative} negative voxels{min} are treated as zero {what}",
                    vol.file.display()
                ));
            }
        }
        Ok(grid)
    }
}

impl GridCache<'_> {
    /// The vec3 grid `name` of file `file` (a `color_grid`), decoded on first use; a scalar
    /// grid is refused (naming the file, the grid and the key).
    fn vec3_grid(&mut self, key: &str, file: usize, name: &str) -> Result<Arc<Vec3Grid>, BuildError> {
        let vdb = &self.files[file];
        let index = vdb.find_grid(name).map_err(|source| self.vdb_error(key, source))?;
        if let Some(grid) = self.vec3_grids.get(&(file, index)) {
            return Ok(Arc::clone(grid));
        }
        let grid = vdb.read_vec3_grid_at(index).map_err(|source| self.vdb_error(key, source))?;
        self.stats.grids_decoded += 1;
        self.stats.grid_bytes += grid.memory_bytes();
        self.stats.leaf_voxel_bytes += grid.leaf_value_bytes();
        let grid = Arc::new(grid);
        self.vec3_grids.insert((file, index), Arc::clone(&grid));
        Ok(grid)
    }
}

/// The density grid of a volume that names none: "density", else the file's only scalar
/// grid; `None` when neither is.
pub(crate) fn default_density_grid(file: &VdbFile) -> Option<&str> {
    if file.grids().iter().any(|g| g.name == "density") {
        return Some("density");
    }
    let mut scalar = file.grids().iter().filter(|g| g.value_type.is_scalar());
    match (scalar.next(), scalar.next()) {
        (Some(one), None) => Some(one.name.as_str()),
        _ => None,
    }
}

/// The density grid's name: as given, else [`default_density_grid`].
fn density_grid_name(scene: &Path, vol: &VolumeDesc, file: &VdbFile) -> Result<String, BuildError> {
    if let Some(name) = &vol.density_grid {
        return Ok(name.clone());
    }
    if let Some(name) = default_density_grid(file) {
        return Ok(name.to_owned());
    }
    let names: Vec<&str> = file.grids().iter().map(|g| g.name.as_str()).collect();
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
                "no grid named \"density\" and {} scalar grids (the file has: {}); name one with density_grid",
                scalar.len(),
                brume_vdb::input::capped_list(names, brume_vdb::input::LIST_CAP)
            ),
        }),
    }
}

fn build_medium(
    scene: &Path,
    vol: &VolumeDesc,
    grids: &mut GridCache<'_>,
    warnings: &mut Vec<String>,
    shutter: Option<(f64, f64)>,
) -> Result<Option<GridMedium>, BuildError> {
    // Keys are formatted only for an error (a scene may hold thousands of volumes).
    let file = grids.open(&SubKey(&vol.key, "file"), &vol.file)?;
    if let Some(shader) = &vol.shader {
        return build_principled(scene, vol, shader, file, grids, warnings, shutter);
    }
    let name = density_grid_name(scene, vol, grids.file(file))?;
    let density = grids.grid(&SubKey(&vol.key, "density_grid"), vol, file, &name, Role::Density, warnings)?;
    let object_to_world = vol.transform.to_matrix();
    let emission = match &vol.emission_grid {
        None => None,
        Some(em_name) => {
            let key = format!("{}.emission_grid", vol.key);
            let grid = grids.grid(&key, vol, file, em_name, Role::Emission, warnings)?;
            let radiance = Vec3::from(vol.emission_color) * vol.emission_scale;
            check_emission_range(scene, &key, vol, em_name, &grid, radiance)?;
            let index_to_world = object_to_world * grid.index_to_world();
            (radiance != Vec3::ZERO).then(|| Emission {
                grid,
                radiance,
                index_to_world,
            })
        }
    };
    let params = MediumParams {
        density_scale: vol.density_scale as f32,
        albedo: Vec3::from(vol.albedo),
        phase: phase(vol.phase),
        extinction_color: Vec3::from(vol.extinction_color),
    };
    let velocity = velocity(scene, vol, grids, file, object_to_world, shutter, warnings)?;
    let medium = GridMedium::with_motion_shared(density, object_to_world, &params, emission, velocity, &mut grids.majorants);
    if let Some(m) = medium.as_ref() {
        motion_warnings(vol, m, warnings);
    }
    // v2: the colour grid multiplying the albedo (decoded only when named).
    let color = match &vol.color_grid {
        None => None,
        Some(name) => {
            let key = format!("{}.color_grid", vol.key);
            Some(grids.vec3_grid(&key, file, name)?)
        }
    };
    Ok(match (medium, color) {
        (Some(m), Some(grid)) => {
            let index_to_world = object_to_world * grid.index_to_world();
            Some(m.with_color_grid(grid, index_to_world))
        }
        (medium, _) => medium,
    })
}

/// A volume with Blender's Principled Volume shader: only the grids it names are decoded
/// (float grids for density and temperature, a vec3 grid for colour), each refused if
/// missing or of the wrong type, naming the file, the grid and the key.
fn build_principled(
    scene: &Path,
    vol: &VolumeDesc,
    shader: &PrincipledDesc,
    file: usize,
    grids: &mut GridCache<'_>,
    warnings: &mut Vec<String>,
    shutter: Option<(f64, f64)>,
) -> Result<Option<GridMedium>, BuildError> {
    let key = |name: &str| format!("{}.shader.{name}", vol.key);
    let object_to_world = vol.transform.to_matrix();
    let density = grids.grid(&key("density_grid"), vol, file, &shader.density_grid, Role::Density, warnings)?;
    let color_grid = match &shader.color_grid {
        None => None,
        Some(name) => {
            let grid = grids.vec3_grid(&key("color_grid"), file, name)?;
            let index_to_world = object_to_world * grid.index_to_world();
            Some((grid, index_to_world))
        }
    };
    let temperature_grid = match &shader.temperature_grid {
        None => None,
        Some(name) => {
            let grid = grids.grid(&key("temperature_grid"), vol, file, name, Role::Temperature, warnings)?;
            let index_to_world = object_to_world * grid.index_to_world();
            Some((grid, index_to_world))
        }
    };
    let params = PrincipledParams {
        density: shader.density,
        color: Vec3::from(shader.color),
        color_grid,
        anisotropy: shader.anisotropy,
        absorption_color: Vec3::from(shader.absorption_color),
        emission_strength: shader.emission_strength,
        emission_color: Vec3::from(shader.emission_color),
        blackbody_intensity: shader.blackbody_intensity,
        blackbody_tint: Vec3::from(shader.blackbody_tint),
        temperature: shader.temperature,
        temperature_grid,
    };
    // Motion blur advects the principled medium's every grid as it does a v1 medium's.
    let velocity = velocity(scene, vol, grids, file, object_to_world, shutter, warnings)?;
    let medium = GridMedium::principled_shared(density, object_to_world, &params, velocity, &mut grids.majorants);
    if let Some(m) = medium.as_ref() {
        motion_warnings(vol, m, warnings);
    }
    Ok(medium)
}

/// The motion-blur warnings of a built medium (issue 14): its majorant dilation, and a
/// displacement beyond twice its extent. Nothing for a static medium.
fn motion_warnings(vol: &VolumeDesc, m: &GridMedium, warnings: &mut Vec<String>) {
    if !m.has_velocity() {
        return;
    }
    let d = m.motion_dilation();
    warnings.push(format!(
        "{}: {}: motion blur dilates each majorant cell by [{}, {}, {}] voxels (the largest displacement over the shutter): expect more null collisions",
        vol.file.display(),
        vol.key,
        d.x,
        d.y,
        d.z
    ));
    // Issue 14: a displacement beyond the volume's own size is most likely a unit slip
    // (Blender's Mantaflow caches store voxels per second); the bounds stop at the
    // velocity grid's extent, so the render stays bounded either way.
    if let Some((alo, ahi)) = m.density().active_index_bbox() {
        let extent = (ahi - alo).as_i64vec3() + glam::I64Vec3::ONE;
        if d.cmpgt(extent * 2).any() {
            warnings.push(format!(
                "{}: {}: velocity grid \"{}\" moves lookups by up to [{}, {}, {}] voxels over the shutter, more than twice the volume's extent [{}, {}, {}]: check `velocity_scale` and the velocity's units (Blender's Mantaflow caches store voxels per second: scale by the voxel size)",
                vol.file.display(),
                vol.key,
                vol.velocity_grid.as_deref().unwrap_or_default(),
                d.x,
                d.y,
                d.z,
                extent.x,
                extent.y,
                extent.z
            ));
        }
    }
}

/// The render crate's phase function for a volume's `phase`.
fn phase(desc: PhaseDesc) -> Phase {
    let hg = |g: f32| HenyeyGreenstein { g: f64::from(g) };
    match desc {
        PhaseDesc::Hg { g } => Phase::Hg(hg(g)),
        PhaseDesc::TwoLobe { g1, g2, weight } => Phase::TwoLobe {
            first: hg(g1),
            second: hg(g2),
            weight: f64::from(weight),
        },
        PhaseDesc::Draine { g, alpha } => Phase::Draine(Draine {
            g: f64::from(g),
            alpha: f64::from(alpha),
        }),
        PhaseDesc::Cloud { diameter } => Phase::cloud(f64::from(diameter)),
    }
}

/// Refuses an emission whose radiance, `emission_scale × emission_color × value`, overflows
/// an `f32` for the grid's largest value: every sample there would be dropped as
/// non-finite, leaving a silently darker image.
fn check_emission_range(scene: &Path, key: &str, vol: &VolumeDesc, name: &str, grid: &FloatGrid, radiance: Vec3) -> Result<(), BuildError> {
    let Some((lo, hi)) = grid.active_index_bbox() else { return Ok(()) };
    let largest = grid.value_range(lo, hi).max;
    let peak = radiance.max_element() * largest;
    if largest > 0.0 && !peak.is_finite() {
        return Err(BuildError::Unusable {
            scene: scene.to_path_buf(),
            key: key.to_string(),
            file: vol.file.clone(),
            reason: format!(
                "grid \"{name}\": emission_scale {:e} × emission_color {:?} × the grid's largest value {largest:e} overflows a 32-bit float (at most 3.4e38): every sample there would be dropped; lower emission_scale",
                vol.emission_scale, vol.emission_color
            ),
        });
    }
    Ok(())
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

/// The velocity field of a motion-blurred volume (issue 14): decoded only with an open
/// shutter; with a closed one the grid is still checked to exist and be a vec3 grid (from
/// the file's grid descriptors, nothing decoded). NaN components are warned about and read
/// as zero.
fn velocity(
    scene: &Path,
    vol: &VolumeDesc,
    grids: &mut GridCache<'_>,
    file: usize,
    object_to_world: glam::DMat4,
    shutter: Option<(f64, f64)>,
    warnings: &mut Vec<String>,
) -> Result<Option<Velocity>, BuildError> {
    let Some(name) = &vol.velocity_grid else { return Ok(None) };
    let key = format!("{}.velocity_grid", vol.key);
    let Some((open, close)) = shutter else {
        let vdb = grids.file(file);
        let index = vdb.find_grid(name).map_err(|source| grids.vdb_error(&key, source))?;
        let header = &vdb.grids()[index];
        if header.value_type.is_scalar() {
            return Err(BuildError::Unusable {
                scene: scene.to_path_buf(),
                key,
                file: vol.file.clone(),
                reason: format!(
                    "grid \"{name}\" holds {} values: expected a vec3 grid (vec3s or vec3d) of velocities",
                    header.value_type.as_str()
                ),
            });
        }
        return Ok(None);
    };
    let grid = grids.vec3_grid(&key, file, name)?;
    let nonfinite = grid.nonfinite_count();
    if nonfinite > 0 {
        warnings.push(format!(
            "{}: grid \"{name}\": {nonfinite} non-finite velocity voxels (NaN or infinite components) are treated as zero velocity",
            vol.file.display()
        ));
    }
    Ok(Some(Velocity {
        staggered: matches!(grid.class(), GridClass::Staggered),
        index_to_world: object_to_world * grid.index_to_world(),
        grid,
        scale: vol.velocity_scale,
        max_time: open.abs().max(close.abs()),
    }))
}
