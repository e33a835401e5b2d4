//! The file schema as serde sees it: every table rejects unknown keys, every key is
//! optional here, so that the validation pass can say which required key is missing and
//! what it should hold. Numbers are read as `f64` (TOML and JSON alike) and narrowed
//! after checking.

use serde::Deserialize;

/// Three numbers, as written in the file.
pub(crate) type Triple = [f64; 3];

/// The top level of a scene file.
#[derive(Debug, Deserialize)]
#[serde(
    deny_unknown_fields,
    expecting = "a scene: tables film, camera, integrator, environment, lights, volumes, meshes"
)]
pub(crate) struct RawScene {
    pub film: Option<RawFilm>,
    pub camera: Option<RawCamera>,
    pub integrator: Option<RawIntegrator>,
    pub environment: Option<RawEnvironment>,
    pub lights: Option<Vec<RawLight>>,
    pub volumes: Option<Vec<RawVolume>>,
    pub meshes: Option<Vec<RawMesh>>,
}

/// `[film]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a [film] table")]
pub(crate) struct RawFilm {
    // Signed and wide, so that a negative or huge count gets the range message.
    pub width: Option<i64>,
    pub height: Option<i64>,
    pub spp: Option<i64>,
    pub seed: Option<u64>,
    pub output: Option<String>,
}

/// `[camera]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a [camera] table")]
pub(crate) struct RawCamera {
    pub position: Option<Triple>,
    pub look_at: Option<Triple>,
    pub up: Option<Triple>,
    pub fov_y: Option<f64>,
}

/// `[integrator]`. `max_depth` is signed so that `-1` ("unlimited") parses.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, expecting = "an [integrator] table")]
pub(crate) struct RawIntegrator {
    pub kind: Option<String>,
    pub max_depth: Option<i64>,
    pub step: Option<f64>,
}

/// `[environment]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, expecting = "an [environment] table")]
pub(crate) struct RawEnvironment {
    pub radiance: Option<Triple>,
}

/// One `[[lights]]` entry. The keys of every kind are accepted here; validation rejects
/// keys that do not belong to the entry's `kind` (this keeps key paths and TOML positions
/// that an internally tagged serde enum would lose).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a light table (kind = \"directional\" or \"point\")")]
pub(crate) struct RawLight {
    pub kind: Option<String>,
    pub direction: Option<Triple>,
    pub irradiance: Option<Triple>,
    pub position: Option<Triple>,
    pub intensity: Option<Triple>,
}

/// `transform = { .. }` of a volume or mesh; each key defaults to the identity's.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a transform table { translate, rotate_y, scale }")]
pub(crate) struct RawTransform {
    pub translate: Option<Triple>,
    pub rotate_y: Option<f64>,
    pub scale: Option<f64>,
}

/// One `[[volumes]]` entry.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a volume table")]
pub(crate) struct RawVolume {
    pub file: Option<String>,
    pub density_grid: Option<String>,
    pub density_scale: Option<f64>,
    pub albedo: Option<Triple>,
    pub anisotropy: Option<f64>,
    pub emission_grid: Option<String>,
    pub emission_scale: Option<f64>,
    pub emission_color: Option<Triple>,
    pub transform: Option<RawTransform>,
}

/// `material = { .. }` of a mesh.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a material table { base_color }")]
pub(crate) struct RawMaterial {
    pub base_color: Option<Triple>,
}

/// One `[[meshes]]` entry.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a mesh table")]
pub(crate) struct RawMesh {
    pub file: Option<String>,
    pub transform: Option<RawTransform>,
    pub material: Option<RawMaterial>,
}
