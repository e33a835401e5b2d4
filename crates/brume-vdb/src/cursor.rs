//! A bounds-checked little-endian reader over the file bytes.
//!
//! Every read checks the remaining length first and fails with [`VdbError::Truncated`]; sizes
//! read from the file are checked before anything is allocated from them.

use std::path::Path;

use crate::error::VdbError;

/// Where an error happened: the file and, once known, the grid.
#[derive(Clone, Copy)]
pub(crate) struct Ctx<'a> {
    /// The file being read.
    pub path: &'a Path,
    /// The grid being read, if any.
    pub grid: Option<&'a str>,
}

impl<'a> Ctx<'a> {
    /// A context for the file header.
    pub fn file(path: &'a Path) -> Self {
        Ctx { path, grid: None }
    }

    /// A context for one grid of the file.
    pub fn grid(path: &'a Path, grid: &'a str) -> Self {
        Ctx { path, grid: Some(grid) }
    }

    /// A [`VdbError::Corrupt`] at `offset`.
    pub fn corrupt(&self, offset: usize, message: impl Into<String>) -> VdbError {
        VdbError::Corrupt {
            path: self.path.to_path_buf(),
            grid: self.grid.map(str::to_owned),
            offset: offset as u64,
            message: message.into(),
        }
    }

    /// A [`VdbError::Unsupported`] at `offset`.
    pub fn unsupported(&self, offset: usize, message: impl Into<String>) -> VdbError {
        VdbError::Unsupported {
            path: self.path.to_path_buf(),
            grid: self.grid.map(str::to_owned),
            offset: offset as u64,
            message: message.into(),
        }
    }

    /// A [`VdbError::Truncated`] at `offset`.
    pub fn truncated(&self, offset: usize, expected: &str, needed: usize, available: usize) -> VdbError {
        VdbError::Truncated {
            path: self.path.to_path_buf(),
            grid: self.grid.map(str::to_owned),
            offset: offset as u64,
            expected: expected.to_owned(),
            needed: needed as u64,
            available: available as u64,
        }
    }
}

/// A position in a byte slice that only moves forward through checked reads.
pub(crate) struct Cursor<'a> {
    data: &'a [u8],
    pos: usize,
    /// The error context.
    pub ctx: Ctx<'a>,
}

impl<'a> Cursor<'a> {
    /// A cursor at byte `pos` of `data`.
    pub fn new(data: &'a [u8], pos: usize, ctx: Ctx<'a>) -> Self {
        Cursor { data, pos, ctx }
    }

    /// The current absolute offset.
    pub fn pos(&self) -> usize {
        self.pos
    }

    /// Bytes left after the current position.
    pub fn remaining(&self) -> usize {
        self.data.len().saturating_sub(self.pos)
    }

    /// The next `n` bytes, failing if fewer remain.
    pub fn bytes(&mut self, n: usize, what: &str) -> Result<&'a [u8], VdbError> {
        let end = self.pos.checked_add(n);
        match end.and_then(|end| self.data.get(self.pos..end)) {
            Some(slice) => {
                self.pos += n;
                Ok(slice)
            }
            None => Err(self.ctx.truncated(self.pos, what, n, self.remaining())),
        }
    }

    /// A fixed-size array of the next `N` bytes.
    pub fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], VdbError> {
        let mut out = [0u8; N];
        out.copy_from_slice(self.bytes(N, what)?);
        Ok(out)
    }

    /// One unsigned byte.
    pub fn u8(&mut self, what: &str) -> Result<u8, VdbError> {
        Ok(self.array::<1>(what)?[0])
    }

    /// One signed byte.
    pub fn i8(&mut self, what: &str) -> Result<i8, VdbError> {
        Ok(i8::from_le_bytes(self.array::<1>(what)?))
    }

    /// A little-endian `u32`.
    pub fn u32(&mut self, what: &str) -> Result<u32, VdbError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    /// A little-endian `i32`.
    pub fn i32(&mut self, what: &str) -> Result<i32, VdbError> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }

    /// A little-endian `i64`.
    pub fn i64(&mut self, what: &str) -> Result<i64, VdbError> {
        Ok(i64::from_le_bytes(self.array(what)?))
    }

    /// A little-endian `u64`.
    pub fn u64(&mut self, what: &str) -> Result<u64, VdbError> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }

    /// A little-endian `f64`.
    pub fn f64(&mut self, what: &str) -> Result<f64, VdbError> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }

    /// Three little-endian `f64`s.
    pub fn vec3d(&mut self, what: &str) -> Result<[f64; 3], VdbError> {
        Ok([self.f64(what)?, self.f64(what)?, self.f64(what)?])
    }

    /// Three little-endian `i32`s.
    pub fn vec3i(&mut self, what: &str) -> Result<[i32; 3], VdbError> {
        Ok([self.i32(what)?, self.i32(what)?, self.i32(what)?])
    }

    /// An OpenVDB string: `u32` length, then that many bytes (decoded lossily as UTF-8).
    pub fn string(&mut self, what: &str) -> Result<String, VdbError> {
        let start = self.pos;
        let len = self.u32(what)? as usize;
        if len > self.remaining() {
            return Err(self.ctx.truncated(start, what, len + 4, self.remaining() + 4));
        }
        let bytes = self.bytes(len, what)?;
        Ok(String::from_utf8_lossy(bytes).into_owned())
    }
}

/// Reads a little-endian `f32` at `at` of `bytes`, 0 if out of range (callers size `bytes`).
pub(crate) fn le_f32(bytes: &[u8], at: usize) -> f32 {
    let mut a = [0u8; 4];
    if let Some(src) = bytes.get(at..at + 4) {
        a.copy_from_slice(src);
    }
    f32::from_le_bytes(a)
}

/// Reads a little-endian `f64` at `at` of `bytes`, 0 if out of range.
pub(crate) fn le_f64(bytes: &[u8], at: usize) -> f64 {
    let mut a = [0u8; 8];
    if let Some(src) = bytes.get(at..at + 8) {
        a.copy_from_slice(src);
    }
    f64::from_le_bytes(a)
}

/// Reads a little-endian IEEE half at `at` of `bytes` as `f32`, 0 if out of range.
pub(crate) fn le_f16(bytes: &[u8], at: usize) -> f32 {
    let mut a = [0u8; 2];
    if let Some(src) = bytes.get(at..at + 2) {
        a.copy_from_slice(src);
    }
    half::f16::from_le_bytes(a).to_f32()
}

/// Reads a little-endian `i32` at `at`, 0 if out of range.
pub(crate) fn le_i32(bytes: &[u8], at: usize) -> i32 {
    let mut a = [0u8; 4];
    if let Some(src) = bytes.get(at..at + 4) {
        a.copy_from_slice(src);
    }
    i32::from_le_bytes(a)
}
