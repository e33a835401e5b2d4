//! Reading OpenVDB's compressed value arrays (`readCompressedValues`): the per-array
//! metadata byte, inactive values, the selection mask, the active-mask compaction and the
//! zip / blosc / raw byte streams.

use std::borrow::Cow;
use std::io::Read;

use crate::blosc;
use crate::cursor::{Ctx, Cursor};
use crate::error::VdbError;
use crate::mask::NodeMask;
use crate::value::{GridValue, Scalar, stored_size};

/// A grid's compression flags (from its stream header).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Compression(pub u32);

impl Compression {
    /// zlib streams.
    pub const ZIP: u32 = 0x1;
    /// Only active values are stored (inactive ones are reconstructed).
    pub const ACTIVE_MASK: u32 = 0x2;
    /// blosc frames.
    pub const BLOSC: u32 = 0x4;

    /// Whether the flag bit(s) `bit` are set.
    pub fn has(self, bit: u32) -> bool {
        self.0 & bit != 0
    }

    /// OpenVDB's description, e.g. `"blosc + active values"` or `"none"`.
    pub fn describe(self) -> String {
        let mut words = Vec::new();
        if self.has(Self::ZIP) {
            words.push("zip");
        }
        if self.has(Self::BLOSC) {
            words.push("blosc");
        }
        if self.has(Self::ACTIVE_MASK) {
            words.push("active values");
        }
        if words.is_empty() { "none".to_owned() } else { words.join(" + ") }
    }
}

/// How a grid's values are stored: the full value type (backgrounds, tiles, inactive values)
/// and the type of the value arrays (half for `_HalfFloat` grids).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Codec {
    /// Scalar type of backgrounds, root tiles and inactive values.
    pub full: Scalar,
    /// Scalar type of the value arrays.
    pub stored: Scalar,
    /// The grid's compression flags.
    pub compression: Compression,
}

/// The per-array metadata byte.
mod meta {
    pub const NO_MASK_OR_INACTIVE_VALS: i8 = 0;
    #[cfg_attr(not(test), allow(dead_code))]
    pub const NO_MASK_AND_MINUS_BG: i8 = 1;
    pub const NO_MASK_AND_ONE_INACTIVE_VAL: i8 = 2;
    pub const MASK_AND_NO_INACTIVE_VALS: i8 = 3;
    pub const MASK_AND_ONE_INACTIVE_VAL: i8 = 4;
    pub const MASK_AND_TWO_INACTIVE_VALS: i8 = 5;
    pub const NO_MASK_AND_ALL_VALS: i8 = 6;
}

/// Reads one full-precision value.
pub(crate) fn read_full<T: GridValue>(cur: &mut Cursor<'_>, codec: &Codec, what: &str) -> Result<T, VdbError> {
    let bytes = cur.bytes(stored_size::<T>(codec.full), what)?;
    Ok(T::decode(bytes, codec.full))
}

/// Reads `count` values of a node whose value mask is `value_mask` into `out` (cleared first).
pub(crate) fn read_compressed_values<T: GridValue>(
    cur: &mut Cursor<'_>,
    codec: &Codec,
    count: usize,
    value_mask: &NodeMask,
    background: T,
    out: &mut Vec<T>,
) -> Result<(), VdbError> {
    let ctx = cur.ctx;
    let frame = read_frame(cur, codec, count, value_mask, background)?;
    out.clear();
    out.resize(count, background);
    frame.expand(&ctx, codec, value_mask, out)
}

/// A value array as stored: its framing (metadata byte, inactive values, selection mask)
/// read, its data still compressed. Reading frames is sequential; expanding them
/// ([`Frame::expand`]) is independent per array, so leaf buffers expand in parallel.
pub(crate) struct Frame<'c, T> {
    inactive0: T,
    inactive1: T,
    selection: NodeMask,
    compacted: bool,
    /// Offset of the data, for errors.
    data_at: usize,
    data: Data<'c>,
}

/// A value array's bytes as they are in the file.
enum Data<'c> {
    /// The values themselves (no compression, or stored uncompressed).
    Plain(Cow<'c, [u8]>),
    /// A blosc or zlib chunk of `n_bytes` bytes once decompressed; `size_at` is the offset
    /// of its size field (errors name it).
    Compressed {
        blosc: bool,
        chunk: Cow<'c, [u8]>,
        n_bytes: usize,
        size_at: usize,
    },
}

impl<T: GridValue> Frame<'_, T> {
    /// The same frame owning its bytes (to outlive the cursor's window).
    pub(crate) fn into_owned(self) -> Frame<'static, T> {
        let own = |bytes: Cow<'_, [u8]>| Cow::Owned(bytes.into_owned());
        Frame {
            inactive0: self.inactive0,
            inactive1: self.inactive1,
            selection: self.selection,
            compacted: self.compacted,
            data_at: self.data_at,
            data: match self.data {
                Data::Plain(bytes) => Data::Plain(own(bytes)),
                Data::Compressed {
                    blosc,
                    chunk,
                    n_bytes,
                    size_at,
                } => Data::Compressed {
                    blosc,
                    chunk: own(chunk),
                    n_bytes,
                    size_at,
                },
            },
        }
    }

    /// Decompresses the data and writes the `out.len()` values of the array (active slots
    /// in order from the stored values, inactive ones an inactive value when compacted);
    /// slots without a stored value keep what `out` held.
    pub(crate) fn expand(&self, ctx: &Ctx<'_>, codec: &Codec, value_mask: &NodeMask, out: &mut [T]) -> Result<(), VdbError> {
        self.expand_with(ctx, codec, value_mask, out, &mut Scratch::default())
    }

    /// As [`Frame::expand`], decompressing into `scratch` (reused between arrays, so that
    /// a batch of leaves allocates its buffers once).
    pub(crate) fn expand_with(
        &self,
        ctx: &Ctx<'_>,
        codec: &Codec,
        value_mask: &NodeMask,
        out: &mut [T],
        scratch: &mut Scratch,
    ) -> Result<(), VdbError> {
        let bytes: &[u8] = match &self.data {
            Data::Plain(bytes) => bytes,
            Data::Compressed {
                blosc,
                chunk,
                n_bytes,
                size_at,
            } => {
                decompress(ctx, *blosc, chunk, *n_bytes, *size_at, scratch)?;
                &scratch.decoded
            }
        };
        let elem = stored_size::<T>(codec.stored);
        if self.compacted {
            // Active slots take the next stored value, inactive ones an inactive value.
            let mut stored = bytes.chunks_exact(elem);
            let mut slots = out.iter_mut();
            for (&active_word, &select_word) in value_mask.words().iter().zip(self.selection.words()) {
                for bit in 0..64 {
                    let value = if (active_word >> bit) & 1 == 1 {
                        match stored.next() {
                            Some(chunk) => T::decode(chunk, codec.stored),
                            None => return Err(ctx.corrupt(self.data_at, "fewer stored values than active voxels")),
                        }
                    } else if (select_word >> bit) & 1 == 1 {
                        self.inactive1
                    } else {
                        self.inactive0
                    };
                    match slots.next() {
                        Some(slot) => *slot = value,
                        None => return Ok(()),
                    }
                }
            }
        } else {
            for (slot, chunk) in out.iter_mut().zip(bytes.chunks_exact(elem)) {
                *slot = T::decode(chunk, codec.stored);
            }
        }
        Ok(())
    }
}

/// Reads the framing of `count` values of a node whose value mask is `value_mask`, and
/// the bytes of its data (not decompressed).
pub(crate) fn read_frame<'c, T: GridValue>(
    cur: &'c mut Cursor<'_>,
    codec: &Codec,
    count: usize,
    value_mask: &NodeMask,
    background: T,
) -> Result<Frame<'c, T>, VdbError> {
    let meta_at = cur.pos();
    let metadata = cur.i8("compressed-values metadata byte")?;
    if !(0..=6).contains(&metadata) {
        return Err(cur
            .ctx
            .corrupt(meta_at, format!("value-array metadata byte is {metadata}, expected 0..=6")));
    }
    let mut inactive1 = background;
    let mut inactive0 = if metadata == meta::NO_MASK_OR_INACTIVE_VALS {
        background
    } else {
        background.negate()
    };
    if matches!(
        metadata,
        meta::NO_MASK_AND_ONE_INACTIVE_VAL | meta::MASK_AND_ONE_INACTIVE_VAL | meta::MASK_AND_TWO_INACTIVE_VALS
    ) {
        inactive0 = read_full(cur, codec, "inactive value")?;
        if metadata == meta::MASK_AND_TWO_INACTIVE_VALS {
            inactive1 = read_full(cur, codec, "second inactive value")?;
        }
    }
    let selection = if matches!(
        metadata,
        meta::MASK_AND_NO_INACTIVE_VALS | meta::MASK_AND_ONE_INACTIVE_VAL | meta::MASK_AND_TWO_INACTIVE_VALS
    ) {
        NodeMask::read(cur, value_mask.len(), "inactive-value selection mask")?
    } else {
        NodeMask::empty(value_mask.len())
    };
    let compacted = codec.compression.has(Compression::ACTIVE_MASK) && metadata != meta::NO_MASK_AND_ALL_VALS;
    let n_stored = if compacted { value_mask.count_on() } else { count };
    let elem = stored_size::<T>(codec.stored);
    let data_at = cur.pos();
    // OpenVDB's half reader returns before touching the stream when there is nothing to
    // read; the full-precision path still writes an (empty) chunk.
    let data = if n_stored == 0 && codec.stored == Scalar::F16 {
        Data::Plain(Cow::Borrowed(&[][..]))
    } else {
        read_data(cur, codec.compression, n_stored * elem)?
    };
    Ok(Frame {
        inactive0,
        inactive1,
        selection,
        compacted,
        data_at,
        data,
    })
}

/// Reads the bytes of `n_bytes` bytes of value data stored with `compression`.
fn read_data<'c>(cur: &'c mut Cursor<'_>, compression: Compression, n_bytes: usize) -> Result<Data<'c>, VdbError> {
    if !compression.has(Compression::BLOSC | Compression::ZIP) {
        return Ok(Data::Plain(Cow::Borrowed(cur.bytes(n_bytes, "uncompressed values")?)));
    }
    let kind = if compression.has(Compression::BLOSC) { "blosc" } else { "zip" };
    let size_at = cur.pos();
    let n_compressed = cur.i64("compressed chunk size")?;
    if n_compressed <= 0 {
        // Stored uncompressed (OpenVDB does this when compression would not pay).
        let n_raw = n_compressed.unsigned_abs();
        if n_raw != n_bytes as u64 {
            return Err(cur.ctx.corrupt(
                size_at,
                format!("uncompressed {kind} chunk holds {n_raw} bytes, expected {n_bytes}"),
            ));
        }
        return Ok(Data::Plain(Cow::Borrowed(cur.bytes(n_bytes, "uncompressed values")?)));
    }
    let n_compressed = usize::try_from(n_compressed).unwrap_or(usize::MAX);
    if n_compressed > cur.remaining() {
        return Err(cur.ctx.truncated(size_at, &format!("{kind} chunk"), n_compressed, cur.remaining()));
    }
    let chunk = cur.bytes(n_compressed, "compressed values")?;
    Ok(Data::Compressed {
        blosc: compression.has(Compression::BLOSC),
        chunk: Cow::Borrowed(chunk),
        n_bytes,
        size_at,
    })
}

/// Buffers for decompressing value arrays, kept between arrays.
#[derive(Default)]
pub(crate) struct Scratch {
    /// The last array's decompressed bytes.
    decoded: Vec<u8>,
    /// A blosc block before it is unshuffled.
    block: Vec<u8>,
}

/// Decompresses a blosc or zlib chunk to exactly `n_bytes` bytes, into `scratch.decoded`.
fn decompress(ctx: &Ctx<'_>, blosc: bool, chunk: &[u8], n_bytes: usize, size_at: usize, scratch: &mut Scratch) -> Result<(), VdbError> {
    let kind = if blosc { "blosc" } else { "zip" };
    let decoded = &mut scratch.decoded;
    if blosc {
        // OpenVDB pads very small inputs before compressing: accept a little more.
        blosc::decompress_into(chunk, n_bytes + 256, decoded, &mut scratch.block).map_err(|e| ctx.corrupt(size_at, e))?;
    } else {
        inflate(chunk, n_bytes, decoded).map_err(|e| ctx.corrupt(size_at, e))?;
    }
    if decoded.len() < n_bytes {
        return Err(ctx.corrupt(
            size_at,
            format!("{kind} chunk decompressed to {} bytes, expected {n_bytes}", decoded.len()),
        ));
    }
    decoded.truncate(n_bytes);
    Ok(())
}

/// Inflates a zlib stream into `out`, reading at most `n_bytes + 1` bytes of output.
fn inflate(chunk: &[u8], n_bytes: usize, out: &mut Vec<u8>) -> Result<(), String> {
    out.clear();
    out.reserve(n_bytes);
    flate2::read::ZlibDecoder::new(chunk)
        .take(n_bytes as u64 + 1)
        .read_to_end(out)
        .map_err(|e| format!("zlib: {e}"))?;
    if out.len() != n_bytes {
        return Err(format!("zlib chunk decompressed to {} bytes, expected {n_bytes}", out.len()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;
    use std::path::Path;

    fn codec(flags: u32) -> Codec {
        Codec {
            full: Scalar::F32,
            stored: Scalar::F32,
            compression: Compression(flags),
        }
    }

    fn floats(values: &[f32]) -> Vec<u8> {
        values.iter().flat_map(|v| v.to_le_bytes()).collect()
    }

    fn read(data: &[u8], codec: &Codec, mask: &NodeMask, bg: f32) -> Result<Vec<f32>, VdbError> {
        let mut cur = Cursor::new(data, 0, Ctx::file(Path::new("t.vdb")));
        let mut out = Vec::new();
        read_compressed_values(&mut cur, codec, 64, mask, bg, &mut out)?;
        Ok(out)
    }

    #[test]
    fn describe_matches_openvdb() {
        assert_eq!(Compression(6).describe(), "blosc + active values");
        assert_eq!(Compression(3).describe(), "zip + active values");
        assert_eq!(Compression(0).describe(), "none");
        assert_eq!(Compression(4).describe(), "blosc");
    }

    #[test]
    fn mask_expansion_with_selection_and_two_inactive_values() {
        let value_mask = NodeMask::from_words(vec![0b1001]);
        let mut data = vec![meta::MASK_AND_TWO_INACTIVE_VALS as u8];
        data.extend(floats(&[-7.0, 9.0]));
        data.extend(0b0110u64.to_le_bytes());
        data.extend(floats(&[1.0, 2.0]));
        let out = read(&data, &codec(Compression::ACTIVE_MASK), &value_mask, 3.0).expect("valid");
        assert_eq!(&out[..5], &[1.0, 9.0, 9.0, 2.0, -7.0]);
        assert_eq!(out.len(), 64);
    }

    #[test]
    fn minus_background_and_all_values() {
        let value_mask = NodeMask::from_words(vec![1]);
        let mut data = vec![meta::NO_MASK_AND_MINUS_BG as u8];
        data.extend(floats(&[5.0]));
        let out = read(&data, &codec(Compression::ACTIVE_MASK), &value_mask, 0.5).expect("valid");
        assert_eq!((out[0], out[1], out[63]), (5.0, -0.5, -0.5));
        let mut data = vec![meta::NO_MASK_AND_ALL_VALS as u8];
        let all: Vec<f32> = (0..64).map(|i| i as f32).collect();
        data.extend(floats(&all));
        assert_eq!(read(&data, &codec(Compression::ACTIVE_MASK), &value_mask, 0.5).expect("valid"), all);
    }

    #[test]
    fn zip_and_blosc_streams() {
        let all: Vec<f32> = (0..64).map(|i| (i % 5) as f32).collect();
        let mask = NodeMask::empty(64);
        let mut zlib = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        zlib.write_all(&floats(&all)).expect("in memory");
        let zipped = zlib.finish().expect("in memory");
        let mut data = vec![meta::NO_MASK_AND_ALL_VALS as u8];
        data.extend((zipped.len() as i64).to_le_bytes());
        data.extend(&zipped);
        assert_eq!(read(&data, &codec(Compression::ZIP), &mask, 0.0).expect("zip"), all);

        let frame = crate::blosc::tests::encode(&floats(&all), 4, true, false);
        let mut data = vec![meta::NO_MASK_AND_ALL_VALS as u8];
        data.extend((frame.len() as i64).to_le_bytes());
        data.extend(&frame);
        assert_eq!(read(&data, &codec(Compression::BLOSC), &mask, 0.0).expect("blosc"), all);

        let mut data = vec![meta::NO_MASK_AND_ALL_VALS as u8];
        data.extend((-256i64).to_le_bytes());
        data.extend(floats(&all));
        assert_eq!(read(&data, &codec(Compression::BLOSC), &mask, 0.0).expect("raw blosc"), all);
    }

    #[test]
    fn hostile_sizes_are_errors() {
        let mask = NodeMask::empty(64);
        let mut data = vec![meta::NO_MASK_AND_ALL_VALS as u8];
        data.extend(i64::MAX.to_le_bytes());
        let err = read(&data, &codec(Compression::ZIP), &mask, 0.0)
            .expect_err("must fail")
            .to_string();
        assert!(err.contains("t.vdb") && err.contains("zip chunk"), "{err}");
        let data = vec![9u8];
        assert!(
            read(&data, &codec(0), &mask, 0.0)
                .expect_err("must fail")
                .to_string()
                .contains("metadata byte")
        );
    }
}
