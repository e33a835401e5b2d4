//! Reading Radiance RGBE (`.hdr`) images, the other format HDRI skies are shipped in.
//!
//! Written here rather than taken from the `image` crate (whose `hdr` feature is in the
//! dependency tree): its decoder multiplies a run-length multiplier by 256 for every
//! consecutive run marker of the old RLE scheme, so nine markers in a row overflow — a
//! panic in builds with overflow checks, a silently wrong image without them — and it
//! allocates the whole `width × height` image from the header before reading a pixel. The
//! format is small (Greg Ward's RGBE: a text header, one resolution line, then scanlines
//! flat, old-RLE or per-component RLE); this reader bounds every count by the file and the
//! caller's memory limit, grows the image one decoded scanline at a time, and names the file
//! and the byte offset in every error.
//!
//! Conventions: only the standard orientation `-Y H +X W` (top row first, left to right) and
//! `FORMAT=32-bit_rle_rgbe` are read (`xyze` and rotated or mirrored files are refused); the
//! `EXPOSURE` header is ignored, as pbrt-v4, Mitsuba 3 and Cycles ignore it; a pixel
//! `(r, g, b, e)` is `(r, g, b) · 2^(e − 136)` and black when `e = 0`.

use std::path::Path;

use crate::error::ExrError;
use crate::image::{Channel, Image};
use crate::read::read_regular_file_limited;

/// Reads the Radiance RGBE file at `path` as an image with channels `R`, `G`, `B`. Refuses,
/// before decoding pixels, a file whose decode needs more than `max_bytes` (12 bytes per
/// pixel, from the resolution line) or that is larger than `max_bytes` itself.
///
/// # Errors
/// [`ExrError::NotAFile`] for a path that is not a regular file, [`ExrError::Io`] if it
/// cannot be read, [`ExrError::TooLarge`] over the limit, [`ExrError::Unsupported`] for a
/// valid file this reader does not take (XYZE, a non-standard orientation) and
/// [`ExrError::Rgbe`] for a malformed or truncated one. Each names the file.
pub fn read_rgbe_limited(path: &Path, max_bytes: u64) -> Result<Image, ExrError> {
    let bytes = read_regular_file_limited(path, max_bytes)?;
    decode_rgbe(path, &bytes, max_bytes)
}

/// Decodes the bytes of a Radiance RGBE file ([`read_rgbe_limited`]); `path` is named in
/// errors.
///
/// # Errors
/// As [`read_rgbe_limited`], without the I/O errors.
pub fn decode_rgbe(path: &Path, bytes: &[u8], max_bytes: u64) -> Result<Image, ExrError> {
    let malformed = |offset: usize, reason: String| ExrError::Rgbe {
        path: path.to_path_buf(),
        offset,
        reason,
    };
    let unsupported = |reason: String| ExrError::Unsupported {
        path: path.to_path_buf(),
        reason,
    };
    let mut cursor = Cursor { bytes, at: 0 };
    let Some(signature) = cursor.line() else {
        return Err(malformed(0, "no header line: expected `#?RADIANCE` or `#?RGBE`".to_owned()));
    };
    if !signature.starts_with(b"#?") {
        return Err(malformed(
            0,
            "not a Radiance file: expected the first line `#?RADIANCE` or `#?RGBE`".to_owned(),
        ));
    }
    loop {
        let offset = cursor.at;
        let Some(line) = cursor.line() else {
            return Err(malformed(offset, "the header ends before its blank line".to_owned()));
        };
        if line.is_empty() {
            break;
        }
        if let Some(format) = line.strip_prefix(b"FORMAT=") {
            let format = String::from_utf8_lossy(format);
            if format.trim() != "32-bit_rle_rgbe" {
                return Err(unsupported(format!(
                    "pixel format {:?}: expected 32-bit_rle_rgbe (RGB; XYZ files are not read)",
                    format.trim()
                )));
            }
        }
    }
    let offset = cursor.at;
    let Some(resolution) = cursor.line() else {
        return Err(malformed(offset, "no resolution line after the header".to_owned()));
    };
    let resolution = String::from_utf8_lossy(resolution);
    let (width, height) = match resolution.split_ascii_whitespace().collect::<Vec<_>>()[..] {
        ["-Y", h, "+X", w] => match (h.parse::<u32>(), w.parse::<u32>()) {
            (Ok(h), Ok(w)) => (w as usize, h as usize),
            _ => {
                return Err(malformed(
                    offset,
                    format!(
                        "resolution line {:?}: expected `-Y <height> +X <width>` with whole numbers",
                        resolution.trim()
                    ),
                ));
            }
        },
        [a, _, b, _] if ["-Y", "+Y", "-X", "+X"].contains(&a) && ["-Y", "+Y", "-X", "+X"].contains(&b) => {
            return Err(unsupported(format!(
                "orientation {:?}: only the standard `-Y <height> +X <width>` (top row first) is read",
                resolution.trim()
            )));
        }
        _ => {
            return Err(malformed(
                offset,
                format!("resolution line {:?}: expected `-Y <height> +X <width>`", resolution.trim()),
            ));
        }
    };
    let needed = (width as u64).saturating_mul(height as u64).saturating_mul(12);
    if needed > max_bytes {
        return Err(ExrError::TooLarge {
            path: path.to_path_buf(),
            what: format!("the resolution line's {width} x {height} pixels"),
            needed,
            limit: max_bytes,
        });
    }
    let mut pixels: Vec<[u8; 4]> = Vec::new();
    let mut row = vec![[0u8; 4]; width];
    for y in 0..height {
        let start = cursor.at;
        read_scanline(&mut cursor, &mut row).map_err(|reason| malformed(start, format!("scanline {y} of {height}: {reason}")))?;
        pixels.extend_from_slice(&row);
    }
    let mut channels: Vec<Channel> = ["B", "G", "R"]
        .iter()
        .map(|name| Channel {
            name: (*name).to_owned(),
            data: Vec::with_capacity(pixels.len()),
        })
        .collect();
    for pixel in &pixels {
        let [r, g, b] = rgbe_to_rgb(*pixel);
        channels[0].data.push(b);
        channels[1].data.push(g);
        channels[2].data.push(r);
    }
    Ok(Image {
        source: path.to_path_buf(),
        width,
        height,
        channels,
    })
}

/// One RGBE pixel as linear RGB: `(r, g, b) · 2^(e − 136)`, black for `e = 0`.
fn rgbe_to_rgb([r, g, b, e]: [u8; 4]) -> [f32; 3] {
    if e == 0 {
        return [0.0; 3];
    }
    // 2^(e − 136) spans 2^-135 ..= 2^119: computed in f64, where it is exact.
    let scale = 2f64.powi(i32::from(e) - 136);
    [r, g, b].map(|c| (f64::from(c) * scale) as f32)
}

/// A position in the file's bytes.
struct Cursor<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Cursor<'a> {
    /// The next line without its `\n`, or `None` at the end of the bytes.
    fn line(&mut self) -> Option<&'a [u8]> {
        let rest = self.bytes.get(self.at..)?;
        let end = rest.iter().position(|&b| b == b'\n')?;
        self.at += end + 1;
        Some(&rest[..end])
    }

    fn byte(&mut self) -> Result<u8, String> {
        let b = *self.bytes.get(self.at).ok_or("the file ends inside the scanline")?;
        self.at += 1;
        Ok(b)
    }

    fn pixel(&mut self) -> Result<[u8; 4], String> {
        Ok([self.byte()?, self.byte()?, self.byte()?, self.byte()?])
    }
}

/// Decodes one scanline of `row.len()` pixels: per-component RLE when it starts with
/// `2, 2, hi, lo` (widths 8 ..= 32767 only, and `hi·256 + lo` must be the width), else flat
/// pixels with old-style run markers `1, 1, 1, n` (consecutive markers multiply by 256).
fn read_scanline(cursor: &mut Cursor<'_>, row: &mut [[u8; 4]]) -> Result<(), String> {
    let width = row.len();
    let first = cursor.pixel()?;
    if (8..=0x7fff).contains(&width) && first[0] == 2 && first[1] == 2 && first[2] < 128 {
        let declared = usize::from(first[2]) << 8 | usize::from(first[3]);
        if declared != width {
            return Err(format!("a run-length scanline of {declared} pixels in an image {width} wide"));
        }
        for component in 0..4 {
            let mut x = 0;
            while x < width {
                let count = cursor.byte()?;
                if count > 128 {
                    let run = usize::from(count - 128);
                    let value = cursor.byte()?;
                    if x + run > width {
                        return Err(format!("a run of {run} pixels at x = {x} overflows the width {width}"));
                    }
                    row[x..x + run].iter_mut().for_each(|p| p[component] = value);
                    x += run;
                } else {
                    let run = usize::from(count);
                    if run == 0 {
                        return Err(format!("a literal run of 0 pixels at x = {x}"));
                    }
                    if x + run > width {
                        return Err(format!("a literal run of {run} pixels at x = {x} overflows the width {width}"));
                    }
                    for p in &mut row[x..x + run] {
                        p[component] = cursor.byte()?;
                    }
                    x += run;
                }
            }
        }
        return Ok(());
    }
    if first[..3] == [1, 1, 1] {
        return Err("the scanline starts with a run marker (nothing to repeat)".to_owned());
    }
    row[0] = first;
    let (mut x, mut shift) = (1usize, 0u32);
    while x < width {
        let pixel = cursor.pixel()?;
        if pixel[..3] == [1, 1, 1] {
            if shift > 16 {
                return Err(format!("more than three consecutive run markers at x = {x}"));
            }
            let run = usize::from(pixel[3]) << shift;
            if x + run > width {
                return Err(format!("a run of {run} pixels at x = {x} overflows the width {width}"));
            }
            let previous = row[x - 1];
            row[x..x + run].iter_mut().for_each(|p| *p = previous);
            x += run;
            shift += 8;
        } else {
            row[x] = pixel;
            x += 1;
            shift = 0;
        }
    }
    Ok(())
}
