//! The crate's one error type: every variant names the file, the grid when known, and what
//! was expected, so a bad asset can be found and fixed from the message alone.

use std::fmt;
use std::path::PathBuf;

/// Everything that can go wrong while reading a VDB file.
///
/// Byte offsets are absolute offsets into the file (for data inside a compressed chunk, the
/// offset of that chunk).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VdbError {
    /// The file could not be read from disk.
    #[error("{}: cannot read the file: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The file does not start with the VDB magic number.
    #[error("{}: not a VDB file (magic number {found:#018x} at byte 0, expected 0x0000000056444220)", .path.display())]
    NotVdb {
        /// The file.
        path: PathBuf,
        /// The first eight bytes, little-endian (0 if the file is shorter).
        found: u64,
    },
    /// The path is not a readable regular file (a directory, a FIFO, a link loop, ...):
    /// refused before opening, so a FIFO never blocks the reader.
    #[error("{}: cannot read the file: it {problem}", .path.display())]
    NotAFile {
        /// The path.
        path: PathBuf,
        /// What the path is instead.
        problem: crate::input::FileProblem,
    },
    /// The file format version is outside the range this reader handles.
    #[error(
        "{}: VDB file format version {version} is not supported (this reader handles versions {}..={}, written by OpenVDB 3.0 to 12)",
        .path.display(),
        crate::descriptor::MIN_VERSION,
        crate::descriptor::MAX_VERSION
    )]
    UnsupportedVersion {
        /// The file.
        path: PathBuf,
        /// The version found in the header.
        version: u32,
    },
    /// The data ended before a structure was complete (a truncated file, or a size field
    /// that points past the end of the data).
    #[error("{}{}: truncated at byte {offset}: expected {expected} ({needed} bytes) but only {available} bytes remain", .path.display(), GridLabel(.grid.as_deref()))]
    Truncated {
        /// The file.
        path: PathBuf,
        /// The grid being read, if any.
        grid: Option<String>,
        /// Where the structure starts.
        offset: u64,
        /// What was being read.
        expected: String,
        /// How many bytes it needs.
        needed: u64,
        /// How many bytes were left.
        available: u64,
    },
    /// The data is inconsistent (bad offsets, impossible sizes, corrupt compressed data).
    #[error("{}{}: corrupt data at byte {offset}: {message}", .path.display(), GridLabel(.grid.as_deref()))]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// The grid being read, if any.
        grid: Option<String>,
        /// Where the problem was found.
        offset: u64,
        /// What was expected and what was found.
        message: String,
    },
    /// Valid OpenVDB data that this reader does not handle (frustum maps, bit-shuffled or
    /// non-LZ4 blosc, unknown tree types, ...).
    #[error("{}{}: unsupported at byte {offset}: {message}", .path.display(), GridLabel(.grid.as_deref()))]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// The grid being read, if any.
        grid: Option<String>,
        /// Where the unsupported feature was found.
        offset: u64,
        /// What it is.
        message: String,
    },
    /// No grid of that name is in the file.
    #[error("{}: no grid named '{grid}' (the file has: {available})", .path.display())]
    GridNotFound {
        /// The file.
        path: PathBuf,
        /// The requested name.
        grid: String,
        /// The grid names present, comma-separated (the first few, then "and N more").
        available: String,
    },
    /// Several grids carry the requested name and nothing says which one is meant.
    #[error(
        "{}: {count} grids are named '{grid}' (grid indices {indices} in file order); select one as '{grid}[N]', N = 0..{last} (OpenVDB's convention)",
        .path.display(),
        last = .count.saturating_sub(1)
    )]
    AmbiguousGrid {
        /// The file.
        path: PathBuf,
        /// The requested name.
        grid: String,
        /// How many grids carry it.
        count: usize,
        /// Their indices among all the file's grids, comma-separated (the first few).
        indices: String,
    },
    /// The grid exists but holds another value type than the caller asked for.
    #[error("{}: grid '{grid}' is {found}, expected {expected}", .path.display())]
    WrongValueType {
        /// The file.
        path: PathBuf,
        /// The grid.
        grid: String,
        /// The value type stored ("vec3s", ...).
        found: String,
        /// What the caller wanted.
        expected: String,
    },
}

/// Formats `: grid 'NAME'` when a grid is known, nothing otherwise.
struct GridLabel<'a>(Option<&'a str>);

impl fmt::Display for GridLabel<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(name) => write!(f, ": grid '{name}'"),
            None => Ok(()),
        }
    }
}

impl VdbError {
    /// The file the error is about.
    pub fn path(&self) -> &std::path::Path {
        match self {
            VdbError::Io { path, .. }
            | VdbError::NotVdb { path, .. }
            | VdbError::NotAFile { path, .. }
            | VdbError::UnsupportedVersion { path, .. }
            | VdbError::AmbiguousGrid { path, .. }
            | VdbError::Truncated { path, .. }
            | VdbError::Corrupt { path, .. }
            | VdbError::Unsupported { path, .. }
            | VdbError::GridNotFound { path, .. }
            | VdbError::WrongValueType { path, .. } => path,
        }
    }
}
