//! Texture images: PNG and JPEG decoded to linear RGB (sRGB transfer function removed).
//! Anything else, or a broken file, is an `Err(reason)` that the loader turns into a
//! warning.

use std::io::Cursor;

use glam::Vec3;

/// Largest texture accepted, in texels (a 16k x 16k image).
const MAX_TEXELS: u64 = 1 << 28;

/// A decoded image: width, height, row-major linear texels (row 0 at the top).
pub(super) struct Decoded {
    pub(super) width: u32,
    pub(super) height: u32,
    pub(super) texels: Vec<Vec3>,
}

/// The sRGB electro-optical transfer function (IEC 61966-2-1).
fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) }
}

/// Decodes PNG or JPEG bytes (recognised by their signature, not the MIME type).
pub(super) fn decode(bytes: &[u8]) -> Result<Decoded, String> {
    if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        decode_png(bytes)
    } else if bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
        decode_jpeg(bytes)
    } else if bytes.len() >= 12 && &bytes[0..4] == b"RIFF" && &bytes[8..12] == b"WEBP" {
        Err("WebP images are not supported (PNG and JPEG are)".into())
    } else {
        Err("not a PNG or JPEG image".into())
    }
}

fn check_size(width: u32, height: u32) -> Result<(), String> {
    if width == 0 || height == 0 || u64::from(width) * u64::from(height) > MAX_TEXELS {
        return Err(format!("image size {width} x {height} is empty or too large"));
    }
    Ok(())
}

fn decode_png(bytes: &[u8]) -> Result<Decoded, String> {
    let mut decoder = png::Decoder::new(Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().map_err(|e| format!("PNG: {e}"))?;
    let (width, height) = reader.info().size();
    check_size(width, height)?;
    let size = reader.output_buffer_size().ok_or("PNG: image too large")?;
    let mut buffer = Vec::new();
    buffer.try_reserve_exact(size).map_err(|_| "PNG: image too large".to_string())?;
    buffer.resize(size, 0);
    let frame = reader.next_frame(&mut buffer).map_err(|e| format!("PNG: {e}"))?;
    let (color, depth) = (frame.color_type, frame.bit_depth);
    let channels = match color {
        png::ColorType::Grayscale => 1,
        png::ColorType::GrayscaleAlpha => 2,
        png::ColorType::Rgb => 3,
        png::ColorType::Rgba => 4,
        png::ColorType::Indexed => return Err("PNG: palette not expanded".into()),
    };
    let bytes_per_sample = match depth {
        png::BitDepth::Eight => 1,
        png::BitDepth::Sixteen => 2,
        _ => return Err(format!("PNG: unexpected bit depth {depth:?} after expansion")),
    };
    let lut: Vec<f32> = (0..256).map(|i| srgb_to_linear(i as f32 / 255.0)).collect();
    let sample = |at: usize| -> f32 {
        if bytes_per_sample == 1 {
            buffer.get(at).map_or(0.0, |&b| lut[usize::from(b)])
        } else {
            let hi = buffer.get(at).copied().unwrap_or(0);
            let lo = buffer.get(at + 1).copied().unwrap_or(0);
            srgb_to_linear(f32::from(u16::from_be_bytes([hi, lo])) / 65535.0)
        }
    };
    let line = frame.line_size;
    let pixel = channels * bytes_per_sample;
    let mut texels = Vec::with_capacity(width as usize * height as usize);
    for y in 0..height as usize {
        for x in 0..width as usize {
            let at = y * line + x * pixel;
            texels.push(if channels < 3 {
                Vec3::splat(sample(at))
            } else {
                Vec3::new(sample(at), sample(at + bytes_per_sample), sample(at + 2 * bytes_per_sample))
            });
        }
    }
    Ok(Decoded { width, height, texels })
}

fn decode_jpeg(bytes: &[u8]) -> Result<Decoded, String> {
    let mut decoder = jpeg_decoder::Decoder::new(Cursor::new(bytes));
    decoder.read_info().map_err(|e| format!("JPEG: {e}"))?;
    let info = decoder.info().ok_or("JPEG: no image header")?;
    let (width, height) = (u32::from(info.width), u32::from(info.height));
    check_size(width, height)?;
    let pixels = decoder.decode().map_err(|e| format!("JPEG: {e}"))?;
    let lut: Vec<f32> = (0..256).map(|i| srgb_to_linear(i as f32 / 255.0)).collect();
    let n = width as usize * height as usize;
    let at = |i: usize| pixels.get(i).map_or(0.0, |&b| lut[usize::from(b)]);
    let texels = match info.pixel_format {
        jpeg_decoder::PixelFormat::L8 => (0..n).map(|i| Vec3::splat(at(i))).collect(),
        jpeg_decoder::PixelFormat::L16 => (0..n)
            .map(|i| {
                let hi = pixels.get(2 * i).copied().unwrap_or(0);
                let lo = pixels.get(2 * i + 1).copied().unwrap_or(0);
                Vec3::splat(srgb_to_linear(f32::from(u16::from_be_bytes([hi, lo])) / 65535.0))
            })
            .collect(),
        jpeg_decoder::PixelFormat::RGB24 => (0..n).map(|i| Vec3::new(at(3 * i), at(3 * i + 1), at(3 * i + 2))).collect(),
        jpeg_decoder::PixelFormat::CMYK32 => return Err("JPEG: CMYK images are not supported".into()),
    };
    Ok(Decoded { width, height, texels })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_round_values() {
        assert_eq!(srgb_to_linear(0.0), 0.0);
        assert!((srgb_to_linear(1.0) - 1.0).abs() < 1e-6);
        assert!((srgb_to_linear(0.5) - 0.214_041).abs() < 1e-5);
    }

    #[test]
    fn decodes_a_small_png() {
        let mut bytes = Vec::new();
        {
            let mut encoder = png::Encoder::new(&mut bytes, 2, 1);
            encoder.set_color(png::ColorType::Rgb);
            encoder.set_depth(png::BitDepth::Eight);
            let mut writer = encoder.write_header().expect("header");
            writer.write_image_data(&[255, 0, 0, 0, 128, 255]).expect("data");
        }
        let decoded = decode(&bytes).expect("decode");
        assert_eq!((decoded.width, decoded.height), (2, 1));
        assert_eq!(decoded.texels[0], Vec3::new(1.0, 0.0, 0.0));
        assert!((decoded.texels[1].y - srgb_to_linear(128.0 / 255.0)).abs() < 1e-6);
        assert!(decode(b"RIFF\0\0\0\0WEBPVP8 ").is_err());
        assert!(decode(&bytes[..bytes.len() / 2]).is_err());
    }
}
