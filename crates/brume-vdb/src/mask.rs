//! OpenVDB node bit masks: bit `n` lives in 64-bit word `n >> 6`, bit `n & 63`.

use crate::cursor::Cursor;
use crate::error::VdbError;

/// A node mask of `64 * words.len()` bits.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct NodeMask {
    words: Vec<u64>,
}

impl NodeMask {
    /// An all-off mask of `bits` bits (a multiple of 64).
    pub fn empty(bits: usize) -> Self {
        NodeMask { words: vec![0; bits / 64] }
    }

    /// Reads a mask of `bits` bits (raw little-endian words, never compressed).
    pub fn read(cur: &mut Cursor<'_>, bits: usize, what: &str) -> Result<Self, VdbError> {
        let bytes = cur.bytes(bits / 8, what)?;
        let words = bytes
            .chunks_exact(8)
            .map(|chunk| {
                let mut a = [0u8; 8];
                a.copy_from_slice(chunk);
                u64::from_le_bytes(a)
            })
            .collect();
        Ok(NodeMask { words })
    }

    /// A mask from words (tests).
    #[cfg(test)]
    pub fn from_words(words: Vec<u64>) -> Self {
        NodeMask { words }
    }

    /// Number of bits.
    pub fn len(&self) -> usize {
        self.words.len() * 64
    }

    /// Whether bit `n` is on (false past the end).
    pub fn is_on(&self, n: usize) -> bool {
        self.words.get(n >> 6).is_some_and(|w| (w >> (n & 63)) & 1 == 1)
    }

    /// Number of bits on.
    pub fn count_on(&self) -> usize {
        self.words.iter().map(|w| w.count_ones() as usize).sum()
    }

    /// The indices of the bits on, increasing.
    pub fn iter_on(&self) -> impl Iterator<Item = usize> + '_ {
        self.words.iter().enumerate().flat_map(|(word_idx, &word)| {
            let mut rest = word;
            std::iter::from_fn(move || {
                if rest == 0 {
                    return None;
                }
                let bit = rest.trailing_zeros() as usize;
                rest &= rest - 1;
                Some(word_idx * 64 + bit)
            })
        })
    }

    /// The raw words.
    pub fn words(&self) -> &[u64] {
        &self.words
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bit_order_and_iteration() {
        let mask = NodeMask::from_words(vec![0b101, 1 << 63]);
        assert!(mask.is_on(0) && !mask.is_on(1) && mask.is_on(2) && mask.is_on(127));
        assert!(!mask.is_on(1000));
        assert_eq!(mask.count_on(), 3);
        assert_eq!(mask.iter_on().collect::<Vec<_>>(), vec![0, 2, 127]);
        assert_eq!(NodeMask::empty(512).len(), 512);
    }
}
