//! A bounds-checked little-endian reader over the file bytes.
//!
//! Every read checks the remaining length first and fails with [`VdbError::Truncated`]; sizes
//! read from the file are checked before anything is allocated from them.
//!
//! The bytes come from memory ([`VdbFile::from_bytes`](crate::VdbFile::from_bytes)) or are
//! streamed from the open file through a window of [`WINDOW`] bytes, so decoding a grid never
//! holds the whole file: the peak while loading is the decoded grid plus the window and the
//! chunk being decompressed.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;
use std::sync::Mutex;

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

/// Bytes read from the file at a time (more when one read asks for more).
pub(crate) const WINDOW: usize = 1 << 16;

/// Where a file's bytes are: in memory, or in an open file of known length.
#[derive(Debug)]
pub(crate) enum Origin {
    /// The whole file in memory.
    Memory(Vec<u8>),
    /// An open file, read on demand (the lock serialises seeks between cursors).
    File {
        /// The open file.
        file: Mutex<File>,
        /// Its length when opened.
        len: usize,
    },
}

impl Origin {
    /// The file's length.
    pub fn len(&self) -> usize {
        match self {
            Origin::Memory(data) => data.len(),
            Origin::File { len, .. } => *len,
        }
    }

    /// A cursor at `pos` that may read up to `end` (clamped to the file's length).
    pub fn cursor<'a>(&'a self, pos: usize, end: usize, ctx: Ctx<'a>) -> Cursor<'a> {
        let end = end.min(self.len());
        let src = match self {
            Origin::Memory(data) => Source::Slice(data),
            Origin::File { file, .. } => Source::File(FileWindow {
                file,
                buf: Vec::new(),
                start: 0,
            }),
        };
        Cursor { src, pos, end, ctx }
    }
}

/// The bytes behind a cursor.
enum Source<'a> {
    Slice(&'a [u8]),
    File(FileWindow<'a>),
}

/// A window of an open file: `buf` holds the bytes from offset `start`.
struct FileWindow<'a> {
    file: &'a Mutex<File>,
    buf: Vec<u8>,
    start: usize,
}

impl FileWindow<'_> {
    /// Bytes `pos..pos + n` (the caller has checked them against the file's length),
    /// reading `max(n, WINDOW)` bytes up to `end` when they are not in the window.
    fn get(&mut self, pos: usize, n: usize, end: usize) -> std::io::Result<&[u8]> {
        let in_window = pos >= self.start && pos + n <= self.start + self.buf.len();
        if !in_window {
            let len = n.max(WINDOW).min(end.saturating_sub(pos)).max(n);
            // Keep what is allocated; only bytes beyond the previous length get zeroed
            // before `read_exact` overwrites them all.
            self.buf.truncate(len);
            self.buf.resize(len, 0);
            self.start = pos;
            let mut file = self.file.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            file.seek(SeekFrom::Start(pos as u64))?;
            if let Err(e) = file.read_exact(&mut self.buf) {
                self.buf.clear();
                return Err(e);
            }
        }
        let at = pos - self.start;
        Ok(&self.buf[at..at + n])
    }
}

/// A position in the file that only moves forward through checked reads.
pub(crate) struct Cursor<'a> {
    src: Source<'a>,
    pos: usize,
    /// Reads may not pass this offset.
    end: usize,
    /// The error context.
    pub ctx: Ctx<'a>,
}

impl<'a> Cursor<'a> {
    /// A cursor at byte `pos` of `data` (unit tests).
    #[cfg(test)]
    pub fn new(data: &'a [u8], pos: usize, ctx: Ctx<'a>) -> Self {
        Cursor {
            src: Source::Slice(data),
            pos,
            end: data.len(),
            ctx,
        }
    }

    /// The current absolute offset.
    pub fn pos(&self) -> usize {
        self.pos
    }

    /// Bytes left after the current position.
    pub fn remaining(&self) -> usize {
        self.end.saturating_sub(self.pos)
    }

    /// The next `n` bytes, failing if fewer remain.
    pub fn bytes(&mut self, n: usize, what: &str) -> Result<&[u8], VdbError> {
        let pos = self.pos;
        let Some(stop) = pos.checked_add(n).filter(|&stop| stop <= self.end) else {
            return Err(self.ctx.truncated(pos, what, n, self.remaining()));
        };
        self.pos = stop;
        let ctx = self.ctx;
        let end = self.end;
        match &mut self.src {
            Source::Slice(data) => data.get(pos..stop).ok_or_else(|| ctx.truncated(pos, what, n, 0)),
            Source::File(window) => window.get(pos, n, end).map_err(|source| {
                if source.kind() == std::io::ErrorKind::UnexpectedEof {
                    ctx.corrupt(
                        pos,
                        format!("the file ended inside the {what} ({n} bytes): it shrank after it was opened"),
                    )
                } else {
                    VdbError::Io {
                        path: ctx.path.to_path_buf(),
                        source,
                    }
                }
            }),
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
