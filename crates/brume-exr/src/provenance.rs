//! The provenance Brume records in the header of every image it writes: samples per pixel,
//! seed, scene file, Brume version and render time, as custom attributes `brume.spp` (int),
//! `brume.seed` (string: a u64 does not fit an EXR int), `brume.scene` (string),
//! `brume.version` (string) and `brume.renderTime` (double, seconds).

use std::io::BufReader;
use std::path::Path;

use exr::meta::MetaData;
use exr::meta::attribute::{AttributeValue, Text};
use exr::prelude::LayerAttributes;

use crate::ExrError;

/// What made an image.
#[derive(Clone, Debug, PartialEq)]
pub struct Provenance {
    /// Samples per pixel reached.
    pub spp: u32,
    /// Seed of the random streams.
    pub seed: u64,
    /// The scene file, as given.
    pub scene: String,
    /// Brume's version.
    pub version: String,
    /// Seconds spent rendering (all passes and resumed runs together).
    pub render_seconds: f64,
}

const SPP: &str = "brume.spp";
const SEED: &str = "brume.seed";
const SCENE: &str = "brume.scene";
const VERSION: &str = "brume.version";
const RENDER_TIME: &str = "brume.renderTime";

impl Provenance {
    /// Adds the attributes to a layer's header (text that is not Latin-1 is written with
    /// `?` for the other characters).
    pub(crate) fn write_to(&self, attributes: &mut LayerAttributes) {
        let text = |s: &str| {
            let latin1: String = s.chars().map(|c| if u32::from(c) < 256 { c } else { '?' }).collect();
            AttributeValue::Text(Text::new_or_none(latin1.as_str()).unwrap_or_else(|| Text::from("")))
        };
        let other = &mut attributes.other;
        other.insert(Text::from(SPP), AttributeValue::I32(i32::try_from(self.spp).unwrap_or(i32::MAX)));
        other.insert(Text::from(SEED), text(&self.seed.to_string()));
        other.insert(Text::from(SCENE), text(&self.scene));
        other.insert(Text::from(VERSION), text(&self.version));
        other.insert(Text::from(RENDER_TIME), AttributeValue::F64(self.render_seconds));
    }
}

/// Reads the provenance attributes of an EXR file's first part (`None` if it has none).
///
/// # Errors
/// [`ExrError::Io`] or [`ExrError::Exr`] when the file cannot be read or its header decoded.
pub fn read_exr_provenance(path: &Path) -> Result<Option<Provenance>, ExrError> {
    let file = std::fs::File::open(path).map_err(|source| ExrError::Io {
        path: path.to_path_buf(),
        action: "cannot open the file",
        source,
    })?;
    let meta = MetaData::read_from_buffered(BufReader::new(file), true).map_err(|source| ExrError::Exr {
        path: path.to_path_buf(),
        action: "cannot decode the EXR header",
        source,
    })?;
    let Some(header) = meta.headers.first() else { return Ok(None) };
    let other = &header.own_attributes.other;
    let text = |key: &str| match other.get(&Text::from(key)) {
        Some(AttributeValue::Text(t)) => Some(t.to_string()),
        _ => None,
    };
    let spp = match other.get(&Text::from(SPP)) {
        Some(AttributeValue::I32(n)) => u32::try_from(*n).ok(),
        _ => None,
    };
    let seed = text(SEED).and_then(|s| s.parse().ok());
    let render_seconds = match other.get(&Text::from(RENDER_TIME)) {
        Some(AttributeValue::F64(t)) => Some(*t),
        _ => None,
    };
    Ok(match (spp, seed, text(SCENE), text(VERSION), render_seconds) {
        (Some(spp), Some(seed), Some(scene), Some(version), Some(render_seconds)) => Some(Provenance {
            spp,
            seed,
            scene,
            version,
            render_seconds,
        }),
        _ => None,
    })
}
