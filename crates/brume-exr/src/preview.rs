//! PNG previews: exposure, clamp, sRGB encoding, 8 bits.

use std::path::Path;

use crate::ExrError;
use crate::output::{Inputs, OutputFile, OutputFormat};
use crate::write::pixel_count;

/// The colour a preview gives a pixel with any non-finite component, so that NaN and
/// infinite samples are visible rather than silently black or white.
pub const MAGENTA: [u8; 3] = [255, 0, 255];

/// Writes an 8-bit sRGB PNG preview of linear RGB radiance ([`encode_png_preview`]) to
/// `path` through the output policy ([`OutputFile`], no inputs): a temporary sibling renamed
/// over `path`.
///
/// # Errors
/// [`ExrError::Refused`] when the policy refuses `path`; otherwise as
/// [`encode_png_preview`], and [`ExrError::Io`] if writing fails.
pub fn write_png_preview(path: &Path, width: usize, height: usize, rgb: &[[f32; 3]], exposure: f32) -> Result<(), ExrError> {
    let output = OutputFile::check(path, OutputFormat::Png, &Inputs::none())?;
    output.write(&encode_png_preview(path, width, height, rgb, exposure)?)
}

/// Encodes an 8-bit sRGB PNG preview of linear RGB radiance (`path` is only named in
/// errors).
///
/// Each component is scaled by `2^exposure`, clamped to [0, 1], encoded with the sRGB
/// transfer function and rounded to 8 bits. A pixel with any non-finite component is
/// [`MAGENTA`]. The file carries an sRGB chunk. The preview is for looking at, never for
/// measurement: keep the EXR for that.
///
/// # Errors
/// [`ExrError::InvalidInput`] for a zero size, a buffer that is not `width * height`
/// long, a side over `u32::MAX` or a non-finite exposure; [`ExrError::Png`] if encoding
/// fails.
pub fn encode_png_preview(path: &Path, width: usize, height: usize, rgb: &[[f32; 3]], exposure: f32) -> Result<Vec<u8>, ExrError> {
    let invalid = |reason: String| ExrError::InvalidInput {
        path: path.to_path_buf(),
        reason,
    };
    let n_pixels = pixel_count(path, width, height)?;
    if rgb.len() != n_pixels {
        return Err(invalid(format!(
            "{} RGB pixels given for a {width} x {height} image ({n_pixels} expected)",
            rgb.len()
        )));
    }
    if !exposure.is_finite() {
        return Err(invalid(format!("exposure {exposure} is not finite")));
    }
    let (Ok(png_width), Ok(png_height)) = (u32::try_from(width), u32::try_from(height)) else {
        return Err(invalid(format!("image size {width} x {height} is too large for PNG")));
    };

    let gain = exposure.exp2();
    let pixels: Vec<u8> = rgb.iter().flat_map(|pixel| tone_map(*pixel, gain)).collect();

    let png_error = |source| ExrError::Png {
        path: path.to_path_buf(),
        source,
    };
    let mut bytes = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut bytes, png_width, png_height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        encoder.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
        let mut writer = encoder.write_header().map_err(png_error)?;
        writer.write_image_data(&pixels).map_err(png_error)?;
        writer.finish().map_err(png_error)?;
    }
    Ok(bytes)
}

/// One pixel: exposure gain, clamp, sRGB OETF, 8 bits; non-finite -> [`MAGENTA`].
fn tone_map(pixel: [f32; 3], gain: f32) -> [u8; 3] {
    if pixel.iter().any(|value| !value.is_finite()) {
        return MAGENTA;
    }
    pixel.map(|value| {
        let linear = (value * gain).clamp(0.0, 1.0);
        // A finite value times a finite gain can still overflow to infinity; clamp caught it.
        (srgb_oetf(linear) * 255.0).round() as u8
    })
}

/// The sRGB transfer function (IEC 61966-2-1) for a linear value in [0, 1].
fn srgb_oetf(linear: f32) -> f32 {
    if linear <= 0.003_130_8 {
        12.92 * linear
    } else {
        1.055 * linear.powf(1.0 / 2.4) - 0.055
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tone_map_endpoints_and_middle_grey() {
        assert_eq!(tone_map([0.0, 1.0, 2.0], 1.0), [0, 255, 255]);
        assert_eq!(tone_map([-1.0, 0.5, 0.25], 2.0), [0, 255, 188]);
        // Linear 0.18 is sRGB 0.4613 -> 118.
        assert_eq!(tone_map([0.18; 3], 1.0), [118; 3]);
    }

    #[test]
    fn non_finite_pixels_are_magenta() {
        assert_eq!(tone_map([f32::NAN, 0.0, 0.0], 1.0), MAGENTA);
        assert_eq!(tone_map([0.0, f32::INFINITY, 0.0], 1.0), MAGENTA);
        assert_eq!(tone_map([0.0, 0.0, f32::NEG_INFINITY], 1.0), MAGENTA);
    }

    #[test]
    fn oetf_is_continuous_at_the_knee() {
        let below = srgb_oetf(0.003_130_8);
        let above = srgb_oetf(0.003_130_9);
        assert!((above - below).abs() < 1e-5, "{below} {above}");
    }
}
