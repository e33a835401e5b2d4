//! Writing EXR files: one part, `f32` channels R, G, B, A plus named extras, ZIP
//! compression (16 scan lines a block), encoded on the calling thread.

use std::io::Cursor;
use std::path::Path;

use exr::prelude::{
    AnyChannel, AnyChannels, Encoding, FlatSamples, Image as ExrImage, Layer, LayerAttributes, SmallVec, Text, WritableImage as _,
};

use crate::ExrError;
use crate::output::{Inputs, OutputFile, OutputFormat};
use crate::provenance::Provenance;

/// Writes a linear RGBA image with extra channels to `path` through the output policy
/// ([`OutputFile`], no inputs): the file is encoded in memory by [`encode_exr`], written to a
/// temporary sibling and renamed over `path`, so an existing file is either replaced whole
/// or left as it was. A program that reads files checks its outputs against them with
/// [`OutputFile::check`] before any work, and writes [`encode_exr`]'s bytes through it.
///
/// # Errors
/// [`ExrError::Refused`] when the policy refuses `path`; otherwise as [`encode_exr`], and
/// [`ExrError::Io`] if writing or renaming fails.
pub fn write_exr(path: &Path, width: usize, height: usize, rgba: &[[f32; 4]], extra: &[(&str, &[f32])]) -> Result<(), ExrError> {
    let output = OutputFile::check(path, OutputFormat::Exr, &Inputs::none())?;
    output.write(&encode_exr(path, width, height, rgba, extra)?)
}

/// Encodes a linear RGBA image with extra channels as the bytes of an EXR file (`path` is
/// only named in errors).
///
/// `rgba` is row-major, pixel (0, 0) at the top left, `width * height` long. Each extra is
/// `(name, data)` with `data` of the same length; by convention names are
/// `layer.channel` (`variance.R`, `albedo.G`). Names must be non-empty, unique, at most
/// 255 bytes of Latin-1 text, and not `R`, `G`, `B` or `A`. Values are written as they
/// are, non-finite ones included.
///
/// # Errors
/// [`ExrError::InvalidInput`] for bad sizes or names, [`ExrError::Exr`] if encoding fails.
pub fn encode_exr(path: &Path, width: usize, height: usize, rgba: &[[f32; 4]], extra: &[(&str, &[f32])]) -> Result<Vec<u8>, ExrError> {
    encode_exr_with(path, width, height, rgba, extra, None)
}

/// As [`encode_exr`], recording `provenance` in the header ([`Provenance`]).
///
/// # Errors
/// As [`encode_exr`].
pub fn encode_exr_with(
    path: &Path,
    width: usize,
    height: usize,
    rgba: &[[f32; 4]],
    extra: &[(&str, &[f32])],
    provenance: Option<&Provenance>,
) -> Result<Vec<u8>, ExrError> {
    let invalid = |reason: String| ExrError::InvalidInput {
        path: path.to_path_buf(),
        reason,
    };
    let n_pixels = pixel_count(path, width, height)?;
    if rgba.len() != n_pixels {
        return Err(invalid(format!(
            "{} RGBA pixels given for a {width} x {height} image ({n_pixels} expected)",
            rgba.len()
        )));
    }

    let mut channels: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    for (component, name) in ["R", "G", "B", "A"].into_iter().enumerate() {
        let data = rgba.iter().map(|pixel| pixel[component]).collect();
        channels.push(AnyChannel::new(Text::from(name), FlatSamples::F32(data)));
    }
    for (index, (name, data)) in extra.iter().enumerate() {
        check_extra_name(name, &extra[..index]).map_err(invalid)?;
        if data.len() != n_pixels {
            return Err(invalid(format!(
                "extra channel `{name}` has {} samples ({n_pixels} expected)",
                data.len()
            )));
        }
        let text = Text::new_or_none(name).ok_or_else(|| invalid(format!("extra channel `{name}`: not Latin-1 text")))?;
        channels.push(AnyChannel::new(text, FlatSamples::F32(data.to_vec())));
    }

    let mut attributes = LayerAttributes::default();
    if let Some(provenance) = provenance {
        provenance.write_to(&mut attributes);
    }
    let layer = Layer::new((width, height), attributes, Encoding::SMALL_LOSSLESS, AnyChannels::sort(channels));
    let mut bytes = Cursor::new(Vec::new());
    ExrImage::from_layer(layer)
        .write()
        .non_parallel()
        .to_buffered(&mut bytes)
        .map_err(|source| ExrError::Exr {
            path: path.to_path_buf(),
            action: "cannot encode the EXR image",
            source,
        })?;
    Ok(bytes.into_inner())
}

/// `width * height`, rejecting empty images and sizes that overflow.
pub(crate) fn pixel_count(path: &Path, width: usize, height: usize) -> Result<usize, ExrError> {
    match width.checked_mul(height) {
        Some(n_pixels) if n_pixels > 0 && width <= i32::MAX as usize && height <= i32::MAX as usize => Ok(n_pixels),
        _ => Err(ExrError::InvalidInput {
            path: path.to_path_buf(),
            reason: format!("image size {width} x {height}: both sides must be at least 1"),
        }),
    }
}

/// Checks an extra channel's name against the rules of [`write_exr`].
fn check_extra_name(name: &str, earlier: &[(&str, &[f32])]) -> Result<(), String> {
    if name.is_empty() {
        return Err("an extra channel has an empty name".to_owned());
    }
    if name.len() > 255 {
        return Err(format!("extra channel name `{name}` is longer than 255 bytes"));
    }
    if ["R", "G", "B", "A"].contains(&name) {
        return Err(format!(
            "extra channel `{name}` would replace the colour channel; name extras `layer.channel`"
        ));
    }
    if earlier.iter().any(|(other, _)| *other == name) {
        return Err(format!("extra channel `{name}` is given twice"));
    }
    Ok(())
}
