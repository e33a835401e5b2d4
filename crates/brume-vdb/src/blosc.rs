//! A blosc1 frame decoder (LZ4 codec and stored frames only), written from the blosc1 frame
//! format so that decoding stays pure Rust and bounds-checked.
//!
//! Frame: a 16-byte header (`version`, `versionlz`, `flags`, `typesize`, `u32 nbytes`,
//! `u32 blocksize`, `u32 cbytes`), then (unless the frame is a plain copy) one `i32` start
//! offset per block, and per block one or `typesize` streams, each an `i32` compressed size and
//! that many bytes (stored raw when the size equals the stream's length). Byte shuffling is
//! undone per block.

/// Header flag: the data was byte-shuffled.
const FLAG_SHUFFLE: u8 = 0x1;
/// Header flag: the frame holds a plain copy of the data after the header.
const FLAG_MEMCPYED: u8 = 0x2;
/// Header flag: the data was bit-shuffled.
const FLAG_BITSHUFFLE: u8 = 0x4;
/// Header flag: blocks were not split into per-byte streams.
const FLAG_DONT_SPLIT: u8 = 0x10;
/// Header size.
const HEADER_LEN: usize = 16;

/// Decodes one blosc1 frame. `max_len` bounds the decompressed size the header may announce
/// (checked before allocating). The error is a sentence for [`crate::VdbError`].
#[cfg(test)]
pub(crate) fn decompress(frame: &[u8], max_len: usize) -> Result<Vec<u8>, String> {
    let (mut out, mut scratch) = (Vec::new(), Vec::new());
    decompress_into(frame, max_len, &mut out, &mut scratch)?;
    Ok(out)
}

/// As [`decompress`], into `out` (resized to the decompressed length), with `scratch` for
/// the blocks: buffers that are reused keep their allocation.
pub(crate) fn decompress_into(frame: &[u8], max_len: usize, out: &mut Vec<u8>, scratch: &mut Vec<u8>) -> Result<(), String> {
    out.clear();
    let header = frame
        .get(..HEADER_LEN)
        .ok_or_else(|| format!("blosc frame of {} bytes is shorter than its 16-byte header", frame.len()))?;
    let flags = header[2];
    let typesize = usize::from(header[3]).max(1);
    let nbytes = read_u32(header, 4) as usize;
    let blocksize = read_u32(header, 8) as usize;
    let cbytes = read_u32(header, 12) as usize;
    if nbytes > max_len {
        return Err(format!(
            "blosc frame announces {nbytes} decompressed bytes, expected at most {max_len}"
        ));
    }
    if cbytes > frame.len() {
        return Err(format!(
            "blosc frame announces {cbytes} compressed bytes but only {} are present",
            frame.len()
        ));
    }
    let frame = &frame[..cbytes.max(HEADER_LEN)];
    if flags & FLAG_MEMCPYED != 0 {
        let stored = frame
            .get(HEADER_LEN..HEADER_LEN + nbytes)
            .ok_or_else(|| format!("stored blosc frame holds fewer than its {nbytes} bytes"))?;
        out.extend_from_slice(stored);
        return Ok(());
    }
    if flags & FLAG_BITSHUFFLE != 0 {
        return Err("bit-shuffled blosc data is not supported".to_owned());
    }
    let codec = flags >> 5;
    if codec != 1 {
        return Err(format!("unsupported blosc codec {} (only LZ4 is supported)", codec_name(codec)));
    }
    if nbytes == 0 {
        return Ok(());
    }
    if blocksize == 0 {
        return Err("blosc frame has a zero block size".to_owned());
    }
    let n_blocks = nbytes.div_ceil(blocksize);
    let starts_end = HEADER_LEN + 4 * n_blocks;
    if starts_end > frame.len() {
        return Err(format!("blosc frame too short for its {n_blocks} block offsets"));
    }
    out.resize(nbytes, 0);
    scratch.clear();
    scratch.resize(blocksize.min(nbytes), 0);
    for block_idx in 0..n_blocks {
        let block_start = block_idx * blocksize;
        let block_len = blocksize.min(nbytes - block_start);
        let leftover = block_len < blocksize;
        let offset = read_u32(frame, HEADER_LEN + 4 * block_idx) as usize;
        let dest = &mut scratch[..block_len];
        let n_splits = if flags & FLAG_DONT_SPLIT == 0 && !leftover && typesize <= 16 && block_len / typesize >= 128 {
            typesize
        } else {
            1
        };
        decode_block(frame, offset, dest, n_splits).map_err(|e| format!("blosc block {block_idx}: {e}"))?;
        let target = &mut out[block_start..block_start + block_len];
        if flags & FLAG_SHUFFLE != 0 && typesize > 1 {
            unshuffle(dest, target, typesize);
        } else {
            target.copy_from_slice(dest);
        }
    }
    Ok(())
}

/// Decodes the `n_splits` streams of one block starting at `offset` into `dest`.
fn decode_block(frame: &[u8], mut offset: usize, dest: &mut [u8], n_splits: usize) -> Result<(), String> {
    let stream_len = dest.len() / n_splits;
    if stream_len * n_splits != dest.len() {
        return Err(format!("block of {} bytes does not split into {n_splits} streams", dest.len()));
    }
    for split in 0..n_splits {
        let size_bytes = frame
            .get(offset..offset.saturating_add(4))
            .ok_or("stream size past the frame end")?;
        let csize = read_u32(size_bytes, 0) as i32;
        offset += 4;
        let csize = usize::try_from(csize).map_err(|_| format!("negative stream size {csize}"))?;
        let src = frame
            .get(offset..offset.saturating_add(csize))
            .ok_or_else(|| format!("stream of {csize} bytes runs past the frame end"))?;
        offset += csize;
        let target = &mut dest[split * stream_len..(split + 1) * stream_len];
        if csize == stream_len {
            target.copy_from_slice(src);
        } else {
            let written = lz4_flex::block::decompress_into(src, target).map_err(|e| format!("LZ4: {e}"))?;
            if written != stream_len {
                return Err(format!("LZ4 stream gave {written} bytes, expected {stream_len}"));
            }
        }
    }
    Ok(())
}

/// Undoes blosc's byte shuffle: byte `j` of element `i` was stored at `j * n_elems + i`;
/// trailing bytes that do not make a whole element were left in place.
fn unshuffle(src: &[u8], dst: &mut [u8], typesize: usize) {
    let n_elems = src.len() / typesize;
    for (elem_idx, elem) in dst.chunks_exact_mut(typesize).enumerate() {
        for (byte_idx, byte) in elem.iter_mut().enumerate() {
            *byte = src[byte_idx * n_elems + elem_idx];
        }
    }
    let tail = n_elems * typesize;
    dst[tail..].copy_from_slice(&src[tail..]);
}

/// The little-endian `u32` at `at` (0 past the end).
fn read_u32(bytes: &[u8], at: usize) -> u32 {
    let mut a = [0u8; 4];
    if let Some(src) = bytes.get(at..at + 4) {
        a.copy_from_slice(src);
    }
    u32::from_le_bytes(a)
}

/// The blosc1 name of a compressor code.
fn codec_name(code: u8) -> String {
    match code {
        0 => "blosclz".to_owned(),
        2 => "snappy".to_owned(),
        3 => "zlib".to_owned(),
        4 => "zstd".to_owned(),
        other => format!("#{other}"),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Builds a blosc1 LZ4 frame of `data` (one block, optionally shuffled and split), as a
    /// test of the decoder against the layout it documents.
    pub(crate) fn encode(data: &[u8], typesize: u8, shuffle: bool, split: bool) -> Vec<u8> {
        let ts = usize::from(typesize);
        let mut shuffled = data.to_vec();
        if shuffle {
            let n = data.len() / ts;
            for i in 0..n {
                for j in 0..ts {
                    shuffled[j * n + i] = data[i * ts + j];
                }
            }
        }
        let n_splits = if split { ts } else { 1 };
        let mut flags = 1 << 5;
        if shuffle {
            flags |= FLAG_SHUFFLE;
        }
        if !split {
            flags |= FLAG_DONT_SPLIT;
        }
        let mut body = Vec::new();
        let stream_len = data.len() / n_splits;
        for s in 0..n_splits {
            let part = &shuffled[s * stream_len..(s + 1) * stream_len];
            let packed = lz4_flex::block::compress(part);
            let (size, bytes) = if packed.len() >= stream_len {
                (stream_len, part.to_vec())
            } else {
                (packed.len(), packed)
            };
            body.extend_from_slice(&(size as u32).to_le_bytes());
            body.extend_from_slice(&bytes);
        }
        let mut frame = vec![2, 1, flags, typesize];
        frame.extend_from_slice(&(data.len() as u32).to_le_bytes());
        frame.extend_from_slice(&(data.len() as u32).to_le_bytes());
        frame.extend_from_slice(&((HEADER_LEN + 4 + body.len()) as u32).to_le_bytes());
        frame.extend_from_slice(&((HEADER_LEN + 4) as u32).to_le_bytes());
        frame.extend_from_slice(&body);
        frame
    }

    fn sample_data() -> Vec<u8> {
        (0..2048u32).flat_map(|i| ((i / 7) as f32).to_le_bytes()).collect()
    }

    #[test]
    fn round_trips_shuffled_split_and_plain() {
        let data = sample_data();
        for (shuffle, split) in [(true, true), (true, false), (false, false), (false, true)] {
            let frame = encode(&data, 4, shuffle, split);
            assert_eq!(
                decompress(&frame, data.len()).expect("decodes"),
                data,
                "shuffle {shuffle} split {split}"
            );
        }
    }

    #[test]
    fn memcpyed_frame() {
        let mut frame = vec![2, 1, FLAG_MEMCPYED, 4];
        frame.extend_from_slice(&8u32.to_le_bytes());
        frame.extend_from_slice(&8u32.to_le_bytes());
        frame.extend_from_slice(&24u32.to_le_bytes());
        frame.extend_from_slice(&[1, 2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(decompress(&frame, 8).expect("decodes"), vec![1, 2, 3, 4, 5, 6, 7, 8]);
    }

    #[test]
    fn errors_not_panics() {
        let data = sample_data();
        let mut frame = encode(&data, 4, true, true);
        assert!(decompress(&frame, 100).expect_err("must fail").contains("expected at most"));
        frame[2] = (frame[2] & 0x1f) | (4 << 5);
        assert!(decompress(&frame, data.len()).expect_err("must fail").contains("zstd"));
        let frame = encode(&data, 4, true, true);
        for cut in [0, 5, 16, 19, 40, frame.len() - 1] {
            assert!(decompress(&frame[..cut], data.len()).is_err(), "cut at {cut}");
        }
        for i in 16..frame.len().min(64) {
            let mut bad = frame.clone();
            bad[i] ^= 0xff;
            let _ = decompress(&bad, data.len());
        }
    }
}
