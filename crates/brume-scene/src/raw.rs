//! The file schema as serde sees it: every table rejects unknown keys, every key is
//! optional here, so that the validation pass can say which required key is missing and
//! what it should hold. Numbers are read as `f64` (TOML and JSON alike) and narrowed
//! after checking.
//!
//! Two rules are enforced here because serde's defaults would blur them:
//! - a table is a table: serde's derived structs also accept a JSON array (or TOML array)
//!   of the fields' values in order, which turned a top-level JSON array into "`[0][0]`:
//!   expected i64". Every table goes through [`Table`], which accepts only maps, so an
//!   array says "expected a [film] table" (or "a scene" at the top level);
//! - a count is a whole number: `32` and `32.0` alike (JSON writers often emit floats),
//!   but `32.5`, NaN, or a float too large to be an exact integer (above 2^53) is refused
//!   as "expected a whole number".

use std::fmt;
use std::marker::PhantomData;

use serde::Deserialize;
use serde::de::value::MapAccessDeserializer;
use serde::de::{self, DeserializeOwned, Deserializer, MapAccess, Unexpected, Visitor};

/// A table of the schema, deserialised from a map only (see the module docs).
pub(crate) trait Table: DeserializeOwned {
    /// What the table is, for "invalid type: ..., expected ..." messages.
    const EXPECTING: &'static str;
}

/// `T`, read from a map and from nothing else.
pub(crate) struct MapOnly<T>(pub T);

impl<'de, T: Table> Deserialize<'de> for MapOnly<T> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct MapVisitor<T>(PhantomData<T>);
        impl<'de, T: Table> Visitor<'de> for MapVisitor<T> {
            type Value = T;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(T::EXPECTING)
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<T, A::Error> {
                T::deserialize(MapAccessDeserializer::new(map))
            }
        }
        deserializer.deserialize_map(MapVisitor(PhantomData)).map(MapOnly)
    }
}

/// An optional table (`#[serde(default, deserialize_with = "table")]`; JSON `null` is
/// "absent").
fn table<'de, D: Deserializer<'de>, T: Table>(deserializer: D) -> Result<Option<T>, D::Error> {
    Option::<MapOnly<T>>::deserialize(deserializer).map(|table| table.map(|table| table.0))
}

/// An optional array of tables.
fn tables<'de, D: Deserializer<'de>, T: Table>(deserializer: D) -> Result<Option<Vec<T>>, D::Error> {
    Option::<Vec<MapOnly<T>>>::deserialize(deserializer).map(|items| items.map(|items| items.into_iter().map(|item| item.0).collect()))
}

/// The largest float that is an exact integer with all smaller ones: 2^53.
const MAX_EXACT_FLOAT: f64 = 9_007_199_254_740_992.0;

/// A whole number of type `T`, written as an integer or as an integral float.
struct WholeVisitor<T>(PhantomData<T>);

impl<T: TryFrom<i128>> WholeVisitor<T> {
    fn fit<E: de::Error>(&self, value: i128, unexpected: Unexpected<'_>) -> Result<T, E> {
        T::try_from(value).map_err(|_| E::invalid_value(unexpected, &"a whole number in range"))
    }
}

impl<'de, T: TryFrom<i128>> Visitor<'de> for WholeVisitor<T> {
    type Value = T;
    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a whole number")
    }
    fn visit_i64<E: de::Error>(self, value: i64) -> Result<T, E> {
        self.fit(i128::from(value), Unexpected::Signed(value))
    }
    fn visit_u64<E: de::Error>(self, value: u64) -> Result<T, E> {
        self.fit(i128::from(value), Unexpected::Unsigned(value))
    }
    fn visit_f64<E: de::Error>(self, value: f64) -> Result<T, E> {
        if value.fract() != 0.0 || !value.is_finite() {
            return Err(E::invalid_value(Unexpected::Float(value), &"a whole number (no fractional part)"));
        }
        if value.abs() > MAX_EXACT_FLOAT {
            return Err(E::invalid_value(
                Unexpected::Float(value),
                &"a whole number written without a decimal point (a float above 2^53 may not be the number written)",
            ));
        }
        // Exact: |value| <= 2^53 and integral.
        self.fit(value as i128, Unexpected::Float(value))
    }
}

/// A whole number of type `T`.
struct Whole<T>(T);

impl<'de, T: TryFrom<i128>> Deserialize<'de> for Whole<T> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_any(WholeVisitor(PhantomData)).map(Whole)
    }
}

/// An optional whole number (`#[serde(default, deserialize_with = "whole")]`; JSON
/// `null` is "absent").
fn whole<'de, D: Deserializer<'de>, T: TryFrom<i128>>(deserializer: D) -> Result<Option<T>, D::Error> {
    Option::<Whole<T>>::deserialize(deserializer).map(|value| value.map(|value| value.0))
}

/// Three numbers, as written in the file.
pub(crate) type Triple = [f64; 3];

/// `N` numbers, exactly. serde reads a `[f64; N]` by taking N elements and stopping, and
/// the toml crate's sequences (and this crate's TOML reader's) do not report what is left,
/// so `albedo = [0.9, 0.9, 0.9, 7.0]` or a four-number camera position used to be read as
/// their first three numbers, silently. Too many or too few is an error naming the count.
struct Numbers<const N: usize>([f64; N]);

impl<'de, const N: usize> Deserialize<'de> for Numbers<N> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct NumbersVisitor<const N: usize>;
        impl<'de, const N: usize> Visitor<'de> for NumbersVisitor<N> {
            type Value = [f64; N];
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                match N {
                    2 => f.write_str("an array of two numbers"),
                    3 => f.write_str("an array of three numbers"),
                    _ => write!(f, "an array of {N} numbers"),
                }
            }
            fn visit_seq<A: de::SeqAccess<'de>>(self, mut seq: A) -> Result<[f64; N], A::Error> {
                let mut values = [0.0; N];
                for (index, value) in values.iter_mut().enumerate() {
                    *value = seq.next_element()?.ok_or_else(|| de::Error::invalid_length(index, &self))?;
                }
                // Count the rest (bounded by the file) so that the message says how many.
                let mut len = N;
                while seq.next_element::<de::IgnoredAny>()?.is_some() {
                    len += 1;
                }
                if len != N {
                    return Err(de::Error::invalid_length(len, &self));
                }
                Ok(values)
            }
        }
        deserializer.deserialize_seq(NumbersVisitor::<N>).map(Numbers)
    }
}

/// An optional array of exactly `N` numbers (`#[serde(default, deserialize_with =
/// "numbers")]`; JSON `null` is "absent").
fn numbers<'de, D: Deserializer<'de>, const N: usize>(deserializer: D) -> Result<Option<[f64; N]>, D::Error> {
    Option::<Numbers<N>>::deserialize(deserializer).map(|value| value.map(|value| value.0))
}

/// The top level of a scene file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawScene {
    /// The scene-format version the file states (optional: 1 or 2).
    #[serde(default, deserialize_with = "whole")]
    pub version: Option<i64>,
    #[serde(default, deserialize_with = "table")]
    pub film: Option<RawFilm>,
    #[serde(default, deserialize_with = "table")]
    pub camera: Option<RawCamera>,
    #[serde(default, deserialize_with = "table")]
    pub integrator: Option<RawIntegrator>,
    #[serde(default, deserialize_with = "table")]
    pub environment: Option<RawEnvironment>,
    #[serde(default, deserialize_with = "tables")]
    pub lights: Option<Vec<RawLight>>,
    #[serde(default, deserialize_with = "tables")]
    pub volumes: Option<Vec<RawVolume>>,
    #[serde(default, deserialize_with = "tables")]
    pub meshes: Option<Vec<RawMesh>>,
    /// v2: `[animation]` (issue 14).
    #[serde(default, deserialize_with = "table")]
    pub animation: Option<RawAnimation>,
}

/// `[animation]` (v2, issue 14).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawAnimation {
    #[serde(default, deserialize_with = "whole")]
    pub frame: Option<i64>,
    pub fps: Option<f64>,
    #[serde(default, deserialize_with = "numbers")]
    pub shutter: Option<[f64; 2]>,
}

impl Table for RawAnimation {
    const EXPECTING: &'static str = "an [animation] table { frame, fps, shutter }";
}

/// `[film]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawFilm {
    // Signed and wide, so that a negative or huge count gets the range message.
    #[serde(default, deserialize_with = "whole")]
    pub width: Option<i64>,
    #[serde(default, deserialize_with = "whole")]
    pub height: Option<i64>,
    #[serde(default, deserialize_with = "whole")]
    pub spp: Option<i64>,
    #[serde(default, deserialize_with = "whole")]
    pub seed: Option<u64>,
    pub output: Option<String>,
    #[serde(default, deserialize_with = "table")]
    pub filter: Option<RawFilter>,
    // v2 (issue 15): extra EXR layers.
    pub aovs: Option<Vec<String>>,
    // Extension (issue 17): "sobol" (default) or "independent".
    pub sampler: Option<String>,
}

/// `filter = { .. }` of `[film]` (v2). The keys of every kind are accepted here;
/// validation rejects a key that does not belong to the filter's kind.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawFilter {
    pub kind: Option<String>,
    pub stddev: Option<f64>,
    pub width: Option<f64>,
}

/// `[camera]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawCamera {
    #[serde(default, deserialize_with = "numbers")]
    pub position: Option<Triple>,
    #[serde(default, deserialize_with = "numbers")]
    pub look_at: Option<Triple>,
    #[serde(default, deserialize_with = "numbers")]
    pub up: Option<Triple>,
    pub fov_y: Option<f64>,
    // v2: projection, thin lens and a rigid transform.
    pub kind: Option<String>,
    pub height: Option<f64>,
    pub aperture_radius: Option<f64>,
    pub focus_distance: Option<f64>,
    #[serde(default, deserialize_with = "table")]
    pub transform: Option<RawTransform>,
}

/// `[integrator]`. `max_depth` is signed so that `-1` ("unlimited") parses.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawIntegrator {
    pub kind: Option<String>,
    #[serde(default, deserialize_with = "whole")]
    pub max_depth: Option<i64>,
    pub step: Option<f64>,
    // Extension: next-event estimation of emissive media (volpath).
    pub emission_nee: Option<bool>,
}

/// `[environment]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawEnvironment {
    #[serde(default, deserialize_with = "numbers")]
    pub radiance: Option<Triple>,
    // v2: an equirectangular map.
    pub map: Option<String>,
    pub scale: Option<f64>,
    pub rotate_y: Option<f64>,
}

/// One `[[lights]]` entry. The keys of every kind are accepted here; validation rejects
/// keys that do not belong to the entry's `kind` (this keeps key paths and TOML positions
/// that an internally tagged serde enum would lose).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawLight {
    pub kind: Option<String>,
    #[serde(default, deserialize_with = "numbers")]
    pub direction: Option<Triple>,
    #[serde(default, deserialize_with = "numbers")]
    pub irradiance: Option<Triple>,
    #[serde(default, deserialize_with = "numbers")]
    pub position: Option<Triple>,
    #[serde(default, deserialize_with = "numbers")]
    pub intensity: Option<Triple>,
    // v2: the sun's angular diameter; sphere and spot lights.
    pub angle: Option<f64>,
    pub radius: Option<f64>,
    #[serde(default, deserialize_with = "numbers")]
    pub radiance: Option<Triple>,
    #[serde(default, deserialize_with = "numbers")]
    pub look_at: Option<Triple>,
    pub cutoff_angle: Option<f64>,
    pub beam_width: Option<f64>,
}

/// `transform = { .. }` of a volume, mesh or camera; each key defaults to the identity's.
/// `rotate` and `matrix` are v2.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawTransform {
    #[serde(default, deserialize_with = "numbers")]
    pub translate: Option<Triple>,
    #[serde(default, deserialize_with = "numbers")]
    pub rotate: Option<Triple>,
    pub rotate_y: Option<f64>,
    pub scale: Option<RawScale>,
    pub matrix: Option<Vec<f64>>,
}

/// `scale`: a number (uniform, v1) or three numbers (per axis, v2).
#[derive(Debug, Clone, Copy)]
pub(crate) enum RawScale {
    Uniform(f64),
    Axes(Triple),
}

impl<'de> Deserialize<'de> for RawScale {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct ScaleVisitor;
        impl<'de> Visitor<'de> for ScaleVisitor {
            type Value = RawScale;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a number or three numbers")
            }
            fn visit_f64<E: de::Error>(self, value: f64) -> Result<RawScale, E> {
                Ok(RawScale::Uniform(value))
            }
            fn visit_i64<E: de::Error>(self, value: i64) -> Result<RawScale, E> {
                Ok(RawScale::Uniform(value as f64))
            }
            fn visit_u64<E: de::Error>(self, value: u64) -> Result<RawScale, E> {
                Ok(RawScale::Uniform(value as f64))
            }
            fn visit_seq<A: de::SeqAccess<'de>>(self, seq: A) -> Result<RawScale, A::Error> {
                // Exactly three, as every array of numbers ([`Numbers`]).
                Numbers::<3>::deserialize(de::value::SeqAccessDeserializer::new(seq)).map(|axes| RawScale::Axes(axes.0))
            }
        }
        deserializer.deserialize_any(ScaleVisitor)
    }
}

/// One `[[volumes]]` entry.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawVolume {
    pub file: Option<String>,
    pub density_grid: Option<String>,
    pub density_scale: Option<f64>,
    #[serde(default, deserialize_with = "numbers")]
    pub albedo: Option<Triple>,
    pub anisotropy: Option<f64>,
    #[serde(default, deserialize_with = "table")]
    pub phase: Option<RawPhase>,
    pub emission_grid: Option<String>,
    pub emission_scale: Option<f64>,
    #[serde(default, deserialize_with = "numbers")]
    pub emission_color: Option<Triple>,
    // v2, chromatic media (issue 12).
    #[serde(default, deserialize_with = "numbers")]
    pub extinction_color: Option<Triple>,
    pub color_grid: Option<String>,
    // v2, Blender's Principled Volume (issue 12).
    #[serde(default, deserialize_with = "table")]
    pub shader: Option<RawShader>,
    // v2, motion blur (issue 14).
    pub velocity_grid: Option<String>,
    pub velocity_scale: Option<f64>,
    #[serde(default, deserialize_with = "table")]
    pub transform: Option<RawTransform>,
}

/// `shader = { kind = "principled", .. }` of a volume (Blender's Principled Volume inputs).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawShader {
    pub kind: Option<String>,
    #[serde(default, deserialize_with = "numbers")]
    pub color: Option<Triple>,
    pub color_grid: Option<String>,
    pub density: Option<f64>,
    pub density_grid: Option<String>,
    pub anisotropy: Option<f64>,
    #[serde(default, deserialize_with = "numbers")]
    pub absorption_color: Option<Triple>,
    pub emission_strength: Option<f64>,
    #[serde(default, deserialize_with = "numbers")]
    pub emission_color: Option<Triple>,
    pub blackbody_intensity: Option<f64>,
    #[serde(default, deserialize_with = "numbers")]
    pub blackbody_tint: Option<Triple>,
    pub temperature: Option<f64>,
    pub temperature_grid: Option<String>,
}

/// `phase = { kind = .., .. }` of a volume. The keys of every kind are accepted here;
/// validation rejects keys that do not belong to the entry's `kind` (as for lights).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawPhase {
    pub kind: Option<String>,
    pub g: Option<f64>,
    pub g1: Option<f64>,
    pub g2: Option<f64>,
    pub weight: Option<f64>,
    pub alpha: Option<f64>,
    pub diameter: Option<f64>,
}

/// `material = { .. }` of a mesh.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawMaterial {
    #[serde(default, deserialize_with = "numbers")]
    pub base_color: Option<Triple>,
}

/// One `[[meshes]]` entry.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawMesh {
    pub file: Option<String>,
    #[serde(default, deserialize_with = "table")]
    pub transform: Option<RawTransform>,
    #[serde(default, deserialize_with = "table")]
    pub material: Option<RawMaterial>,
}

impl Table for RawScene {
    const EXPECTING: &'static str =
        "a scene: a table (a JSON object) of the tables film, camera, integrator, environment, lights, volumes, meshes, animation";
}

impl Table for RawFilm {
    const EXPECTING: &'static str = "a [film] table";
}

impl Table for RawCamera {
    const EXPECTING: &'static str = "a [camera] table";
}

impl Table for RawIntegrator {
    const EXPECTING: &'static str = "an [integrator] table";
}

impl Table for RawEnvironment {
    const EXPECTING: &'static str = "an [environment] table";
}

impl Table for RawLight {
    const EXPECTING: &'static str = "a light table (kind = \"directional\", \"point\", \"sphere\" or \"spot\")";
}

impl Table for RawTransform {
    const EXPECTING: &'static str = "a transform table { translate, rotate, rotate_y, scale } or { matrix }";
}

impl Table for RawFilter {
    const EXPECTING: &'static str = "a filter table { kind, stddev | width }";
}

impl Table for RawVolume {
    const EXPECTING: &'static str = "a volume table";
}

impl Table for RawPhase {
    const EXPECTING: &'static str = "a phase table { kind = \"hg\" | \"two_lobe\" | \"draine\" | \"cloud\", .. }";
}

impl Table for RawShader {
    const EXPECTING: &'static str = "a shader table { kind = \"principled\", .. }";
}

impl Table for RawMaterial {
    const EXPECTING: &'static str = "a material table { base_color }";
}

impl Table for RawMesh {
    const EXPECTING: &'static str = "a mesh table";
}
