//! Reading EXR files of any channel layout into `f32` channels.

use std::io::Cursor;
use std::path::Path;

use exr::prelude::{FlatSamples, ReadChannels as _, ReadLayers as _, Vec2};

use crate::ExrError;
use crate::image::{Channel, Image};

/// Reads every channel of the EXR file at `path` as `f32`: `f16` and `f32` samples
/// convert exactly, `u32` samples as the nearest `f32` (exact below 2^24).
///
/// The image is the data window of the largest resolution level. A single-part file's
/// channels keep their stored names; in a multi-part file each named part's channels are
/// prefixed `part.` (the `layer.channel` convention). All parts must have the same size.
///
/// # Errors
/// [`ExrError::Io`] if the file cannot be read, [`ExrError::Exr`] if it is not a valid
/// EXR (including truncated files), [`ExrError::Unsupported`] for deep data, subsampled
/// channels, parts of different sizes or duplicate channel names. Each names the file.
pub fn read_exr(path: &Path) -> Result<Image, ExrError> {
    let bytes = std::fs::read(path).map_err(|source| ExrError::Io {
        path: path.to_path_buf(),
        action: "cannot read the file",
        source,
    })?;
    let decoded = exr::prelude::read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .all_layers()
        .all_attributes()
        .non_parallel()
        .from_buffered(Cursor::new(bytes))
        .map_err(|source| ExrError::Exr {
            path: path.to_path_buf(),
            action: "cannot decode the EXR file",
            source,
        })?;

    let unsupported = |reason: String| ExrError::Unsupported {
        path: path.to_path_buf(),
        reason,
    };
    let layers = &decoded.layer_data;
    let Some(first) = layers.first() else {
        return Err(unsupported("the file has no image parts".to_owned()));
    };
    let Vec2(width, height) = first.size;
    let n_pixels = width * height;
    let prefix_with_part = layers.len() > 1;

    let mut channels = Vec::new();
    for layer in layers {
        if layer.size != first.size {
            return Err(unsupported(format!(
                "parts of different sizes ({} x {} and {} x {})",
                width, height, layer.size.0, layer.size.1
            )));
        }
        let part_prefix = match (&layer.attributes.layer_name, prefix_with_part) {
            (Some(part_name), true) => format!("{part_name}."),
            _ => String::new(),
        };
        for channel in &layer.channel_data.list {
            let name = format!("{part_prefix}{}", channel.name);
            if channel.sampling != Vec2(1, 1) {
                return Err(unsupported(format!("channel `{name}` is subsampled")));
            }
            let data = to_f32(&channel.sample_data);
            if data.len() != n_pixels {
                return Err(unsupported(format!(
                    "channel `{name}` has {} samples ({n_pixels} expected)",
                    data.len()
                )));
            }
            channels.push(Channel { name, data });
        }
    }
    channels.sort_by(|a, b| a.name.cmp(&b.name));
    if let Some(pair) = channels.windows(2).find(|pair| pair[0].name == pair[1].name) {
        return Err(unsupported(format!("channel `{}` appears twice", pair[0].name)));
    }
    Ok(Image {
        source: path.to_path_buf(),
        width,
        height,
        channels,
    })
}

fn to_f32(samples: &FlatSamples) -> Vec<f32> {
    match samples {
        FlatSamples::F16(values) => values.iter().map(|value| value.to_f32()).collect(),
        FlatSamples::F32(values) => values.clone(),
        FlatSamples::U32(values) => values.iter().map(|value| *value as f32).collect(),
    }
}
