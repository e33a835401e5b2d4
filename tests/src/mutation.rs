//! The generic byte mutation of the fuzzers (VDB and EXR): bit flips, byte sets,
//! truncations, chunk duplication and deletion, and size fields overwritten with values
//! that lie (`huge`, written as 4 or 8 little-endian bytes).

use crate::TestRng;

/// Applies one random mutation to `data`; duplicated and deleted chunks are at most
/// `max_chunk` bytes long.
pub fn mutate_bytes(rng: &mut TestRng, data: &mut Vec<u8>, max_chunk: usize, huge: &[u64]) {
    if data.is_empty() {
        data.push(rng.next_u64() as u8);
        return;
    }
    let at = rng.below(data.len());
    match rng.below(7) {
        0 | 1 => data[at] ^= 1 << rng.below(8),
        2 => data[at] = [0, 0xFF, 0x7F, 0x80, 1, rng.next_u64() as u8][rng.below(6)],
        3 => data.truncate(at),
        4 => {
            let len = rng.below(max_chunk.min(data.len() - at)) + 1;
            let chunk = data[at..at + len].to_vec();
            let dest = rng.below(data.len());
            data.splice(dest..dest, chunk);
        }
        5 => {
            let len = rng.below(max_chunk.min(data.len() - at)) + 1;
            data.drain(at..at + len);
        }
        _ => {
            let value = huge[rng.below(huge.len())];
            let width = if rng.below(2) == 0 { 4 } else { 8 };
            for (i, byte) in value.to_le_bytes().iter().take(width).enumerate() {
                if let Some(slot) = data.get_mut(at + i) {
                    *slot = *byte;
                }
            }
        }
    }
}
