//! Reading EXR files of any channel layout into `f32` channels, within a memory limit.
//!
//! Reading happens in two steps so that nothing a file claims is allocated unchecked:
//! 1. The path must name a regular file (a FIFO, a device such as `/dev/zero`, a socket or
//!    a directory is refused before it is opened, and checked again on the open handle),
//!    and no more than the size its metadata gives is read, so an endless stream cannot
//!    fill memory.
//! 2. The header alone is parsed ([`exr::meta::MetaData`]) and validated, and the bytes the
//!    decode will hold are computed from it in `u128` (no overflow for any data window:
//!    the `exr` crate already refuses windows beyond ±2^30 and inverted ones); a file that
//!    needs more than the caller's `max_bytes` is refused with [`ExrError::TooLarge`]
//!    before the `exr` crate allocates its sample buffers. Without this, a 36 KB file
//!    whose data window claims 60000 × 60000 made the `exr` crate abort the process on a
//!    failed 14.4 GB allocation (it allocates every channel's samples up front). Deep data,
//!    subsampled channels, parts of different sizes and duplicate channel names are refused
//!    at this step too.
//!
//! Fuzzing (`fuzz_compare`, 1.2M cases in release) found no panic or abort in the `exr`
//! crate behind these checks. One `debug_assert` of the crate (`samples.rs`: "line should
//! have been filtered") fired in debug builds on a tiled mip-map file whose chunk header
//! lies about its level: tiled files with several resolution levels (mip-maps, rip-maps)
//! are refused at step 2 (a render or a reference has one level).

use std::fs::File;
use std::io::{BufReader, Cursor, Read as _};
use std::path::Path;

use exr::meta::attribute::{LevelMode, SampleType};
use exr::meta::header::Header;
use exr::meta::{BlockDescription, MetaData};
use exr::prelude::{FlatSamples, ReadChannels as _, ReadLayers as _, Vec2};

use crate::ExrError;
use crate::image::{Channel, Image};

/// The memory limit of [`read_exr`] and [`read_exr_header`]'s callers that have none of
/// their own: 8 GiB (a 16k × 16k RGBA `f32` image decodes in about 4.3 GB).
pub const DEFAULT_MAX_BYTES: u64 = 8 << 30;

/// Blocks (chunks) the decoder may hold at once, each compressed and decompressed, with the
/// compressors' scratch space: an allowance of this many uncompressed block sizes.
const BLOCK_BUFFERS: u128 = 4;

/// What an EXR file's header says, read without decoding any pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExrHeader {
    /// Width of the data window, in pixels.
    pub width: usize,
    /// Height of the data window, in pixels.
    pub height: usize,
    /// The channel names [`read_exr`] would give the image, sorted.
    pub channels: Vec<String>,
    /// The size of the file, in bytes.
    pub file_bytes: u64,
    /// An upper bound of the bytes [`read_exr_limited`] holds while decoding the file: the
    /// file itself, every channel's samples as stored, their `f32` copies (for `f16` and
    /// `u32` channels), the chunk offset tables and block buffers. Saturates at
    /// `u64::MAX`.
    pub decode_bytes: u64,
}

impl ExrHeader {
    /// Whether the image has a channel named exactly `name`.
    pub fn has_channel(&self, name: &str) -> bool {
        self.channels.iter().any(|channel| channel == name)
    }
}

/// [`read_exr_limited`] with [`DEFAULT_MAX_BYTES`].
///
/// # Errors
/// As [`read_exr_limited`].
pub fn read_exr(path: &Path) -> Result<Image, ExrError> {
    read_exr_limited(path, DEFAULT_MAX_BYTES)
}

/// Reads every channel of the EXR file at `path` as `f32`: `f16` and `f32` samples
/// convert exactly, `u32` samples as the nearest `f32` (exact below 2^24). Refuses, before
/// decoding, a file whose decode needs more than `max_bytes` ([`ExrHeader::decode_bytes`]).
///
/// The image is the data window of the largest resolution level. A single-part file's
/// channels keep their stored names; in a multi-part file each named part's channels are
/// prefixed `part.` (the `layer.channel` convention). All parts must have the same size.
///
/// # Errors
/// [`ExrError::NotAFile`] for a path that is not a regular file, [`ExrError::Io`] if the
/// file cannot be read, [`ExrError::Exr`] if it is not a valid EXR (including truncated
/// files), [`ExrError::TooLarge`] over the limit, [`ExrError::Unsupported`] for deep data,
/// subsampled channels, parts of different sizes or duplicate channel names. Each names
/// the file.
pub fn read_exr_limited(path: &Path, max_bytes: u64) -> Result<Image, ExrError> {
    let bytes = read_regular_file_limited(path, max_bytes)?;
    decode_exr(path, bytes, max_bytes)
}

/// The bytes of the regular file at `path`, refused (before reading) when it is larger than
/// `max_bytes`; never more bytes than its size.
pub(crate) fn read_regular_file_limited(path: &Path, max_bytes: u64) -> Result<Vec<u8>, ExrError> {
    let (file, file_bytes) = open_regular_file(path)?;
    if file_bytes > max_bytes {
        return Err(ExrError::TooLarge {
            path: path.to_path_buf(),
            what: format!("the file itself ({file_bytes} bytes)"),
            needed: file_bytes,
            limit: max_bytes,
        });
    }
    let mut bytes = Vec::new();
    file.take(file_bytes).read_to_end(&mut bytes).map_err(|source| ExrError::Io {
        path: path.to_path_buf(),
        action: "cannot read the file",
        source,
    })?;
    Ok(bytes)
}

/// Reads only the header of the EXR file at `path` (no pixel is decoded): its size, the
/// channel names [`read_exr`] would give, and the bytes a decode would need. The same
/// checks as [`read_exr_limited`] apply, except the memory limit.
///
/// # Errors
/// As [`read_exr_limited`], without [`ExrError::TooLarge`].
pub fn read_exr_header(path: &Path) -> Result<ExrHeader, ExrError> {
    let (file, file_bytes) = open_regular_file(path)?;
    let meta = MetaData::read_from_buffered(BufReader::new(file.take(file_bytes)), true).map_err(|source| ExrError::Exr {
        path: path.to_path_buf(),
        action: "cannot decode the EXR header",
        source,
    })?;
    summarize(path, &meta, file_bytes)
}

/// Decodes an EXR file already in memory, as [`read_exr_limited`] does after reading the
/// file (`source` is the file named in errors and in [`Image::source`]; `bytes.len()`
/// counts against `max_bytes`). Used by the fuzzer so that it runs the exact decode path.
///
/// # Errors
/// As [`read_exr_limited`], without [`ExrError::NotAFile`] and [`ExrError::Io`].
pub fn decode_exr(source: &Path, bytes: Vec<u8>, max_bytes: u64) -> Result<Image, ExrError> {
    let exr_error = |source_error| ExrError::Exr {
        path: source.to_path_buf(),
        action: "cannot decode the EXR file",
        source: source_error,
    };
    let file_bytes = bytes.len() as u64;
    let meta = MetaData::read_from_buffered(Cursor::new(bytes.as_slice()), true).map_err(exr_error)?;
    let header = summarize(source, &meta, file_bytes)?;
    if header.decode_bytes > max_bytes {
        return Err(ExrError::TooLarge {
            path: source.to_path_buf(),
            what: format!(
                "the header's {} x {} data window with {} channels",
                header.width,
                header.height,
                header.channels.len()
            ),
            needed: header.decode_bytes,
            limit: max_bytes,
        });
    }
    drop(meta);

    let decoded = exr::prelude::read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .all_layers()
        .all_attributes()
        .non_parallel()
        .from_buffered(Cursor::new(bytes))
        .map_err(exr_error)?;

    let unsupported = |reason: String| ExrError::Unsupported {
        path: source.to_path_buf(),
        reason,
    };
    let layers = decoded.layer_data;
    let Some(first) = layers.first() else {
        return Err(unsupported("the file has no image parts".to_owned()));
    };
    let size = first.size;
    let Vec2(width, height) = size;
    if (width, height) != (header.width, header.height) {
        return Err(unsupported(format!(
            "decoded {width} x {height} pixels, the header says {} x {}",
            header.width, header.height
        )));
    }
    let n_pixels = width * height;
    let prefix_with_part = layers.len() > 1;

    let mut channels = Vec::new();
    for layer in layers {
        if layer.size != size {
            return Err(unsupported(format!(
                "parts of different sizes ({} x {} and {} x {})",
                width, height, layer.size.0, layer.size.1
            )));
        }
        let part_prefix = part_prefix(layer.attributes.layer_name.as_ref().map(ToString::to_string), prefix_with_part);
        for channel in layer.channel_data.list {
            let name = format!("{part_prefix}{}", channel.name);
            if channel.sampling != Vec2(1, 1) {
                return Err(unsupported(format!("channel `{name}` is subsampled")));
            }
            let data = into_f32(channel.sample_data);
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
        source: source.to_path_buf(),
        width,
        height,
        channels,
    })
}

/// Opens `path` if it is a regular file (following symlinks) and returns it with its size.
/// The type is checked before opening, since opening a FIFO blocks until a writer comes,
/// and again on the open handle, in case the path was replaced in between.
fn open_regular_file(path: &Path) -> Result<(File, u64), ExrError> {
    let io_error = |action, source| ExrError::Io {
        path: path.to_path_buf(),
        action,
        source,
    };
    let metadata = std::fs::metadata(path).map_err(|source| io_error("cannot read the file", source))?;
    check_regular(path, &metadata)?;
    let file = File::open(path).map_err(|source| io_error("cannot open the file", source))?;
    let metadata = file
        .metadata()
        .map_err(|source| io_error("cannot read the file's metadata", source))?;
    check_regular(path, &metadata)?;
    Ok((file, metadata.len()))
}

fn check_regular(path: &Path, metadata: &std::fs::Metadata) -> Result<(), ExrError> {
    if metadata.is_file() {
        return Ok(());
    }
    let kind = if metadata.is_dir() {
        "a directory"
    } else {
        "not a regular file (a FIFO, a device or a socket)"
    };
    Err(ExrError::NotAFile {
        path: path.to_path_buf(),
        kind,
    })
}

/// `part.` for the channels of a named part of a multi-part file, else nothing.
fn part_prefix(part_name: Option<String>, prefix_with_part: bool) -> String {
    match (part_name, prefix_with_part) {
        (Some(part_name), true) => format!("{part_name}."),
        _ => String::new(),
    }
}

/// Checks what [`decode_exr`] refuses that the header already shows, and sums the bytes
/// the decode needs.
fn summarize(path: &Path, meta: &MetaData, file_bytes: u64) -> Result<ExrHeader, ExrError> {
    let unsupported = |reason: String| ExrError::Unsupported {
        path: path.to_path_buf(),
        reason,
    };
    MetaData::validate(&meta.headers, false).map_err(|source| ExrError::Exr {
        path: path.to_path_buf(),
        action: "invalid EXR header",
        source,
    })?;
    let Some(first) = meta.headers.first() else {
        return Err(unsupported("the file has no image parts".to_owned()));
    };
    let size = first.layer_size;
    let prefix_with_part = meta.headers.len() > 1;
    let mut channels = Vec::new();
    let mut decode_bytes = u128::from(file_bytes);
    for header in &meta.headers {
        if header.deep {
            return Err(unsupported("deep data".to_owned()));
        }
        if let BlockDescription::Tiles(tiles) = &header.blocks {
            // The exr crate trusts each chunk's level coordinates (a debug_assert in its
            // `samples.rs` fires on a chunk that lies about its level): only one level.
            if tiles.level_mode != LevelMode::Singular {
                return Err(unsupported(format!(
                    "a tiled {:?} image (several resolution levels); save the full-resolution level only",
                    tiles.level_mode
                )));
            }
        }
        if header.layer_size != size {
            return Err(unsupported(format!(
                "parts of different sizes ({} x {} and {} x {})",
                size.0, size.1, header.layer_size.0, header.layer_size.1
            )));
        }
        let prefix = part_prefix(header.own_attributes.layer_name.as_ref().map(ToString::to_string), prefix_with_part);
        for channel in &header.channels.list {
            let name = format!("{prefix}{}", channel.name);
            if channel.sampling != Vec2(1, 1) {
                return Err(unsupported(format!("channel `{name}` is subsampled")));
            }
            channels.push(name);
        }
        decode_bytes = decode_bytes.saturating_add(header_decode_bytes(header));
    }
    channels.sort();
    if let Some(pair) = channels.windows(2).find(|pair| pair[0] == pair[1]) {
        return Err(unsupported(format!("channel `{}` appears twice", pair[0])));
    }
    Ok(ExrHeader {
        width: size.0,
        height: size.1,
        channels,
        file_bytes,
        decode_bytes: u64::try_from(decode_bytes).unwrap_or(u64::MAX),
    })
}

/// The bytes one part needs while decoded at its largest resolution level, in `u128` so
/// that no header overflows it.
fn header_decode_bytes(header: &Header) -> u128 {
    let Vec2(width, height) = header.layer_size;
    let (width, height) = (width as u128, height as u128);
    let area = width * height;
    let mut bytes_per_pixel = 0u128;
    let mut stored_bytes_per_pixel = 0u128;
    for channel in &header.channels.list {
        let stored = channel.sample_type.bytes_per_sample() as u128;
        stored_bytes_per_pixel += stored;
        // f32 samples move into the image; f16 and u32 ones are converted to a new buffer.
        bytes_per_pixel += stored + if channel.sample_type == SampleType::F32 { 0 } else { 4 };
    }
    let block_pixels = match header.blocks {
        BlockDescription::ScanLines => width * (header.compression.scan_lines_per_block() as u128).min(height),
        BlockDescription::Tiles(tiles) => (tiles.tile_size.0 as u128).min(width) * (tiles.tile_size.1 as u128).min(height),
    };
    // Each chunk's offset, read and then filtered.
    let offset_tables = 16 * header.chunk_count as u128;
    area * bytes_per_pixel + BLOCK_BUFFERS * block_pixels * stored_bytes_per_pixel + offset_tables
}

/// The samples as `f32`, moving `f32` samples rather than copying them.
fn into_f32(samples: FlatSamples) -> Vec<f32> {
    match samples {
        FlatSamples::F16(values) => values.iter().map(|value| value.to_f32()).collect(),
        FlatSamples::F32(values) => values,
        FlatSamples::U32(values) => values.iter().map(|value| *value as f32).collect(),
    }
}
