//! The one error type of scene loading.

use std::fmt;
use std::path::{Path, PathBuf};

/// Why a scene could not be loaded. Every variant names the scene file; all but
/// [`SceneError::Read`], [`SceneError::NotAFile`] and [`SceneError::UnsupportedFormat`] also name the key path
/// (such as `volumes[0].albedo`) and say what was expected.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The scene file could not be read (missing, unreadable or not UTF-8).
    #[error("{}: cannot read the scene file: {source}", path.display())]
    Read {
        /// The scene file.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },

    /// The scene path is not a readable regular file: it does not exist, is a directory,
    /// a FIFO, a symbolic-link loop, ... (checked before opening: a FIFO never blocks).
    #[error("{}: cannot read the scene file: it {problem}", path.display())]
    NotAFile {
        /// The scene path.
        path: PathBuf,
        /// What the path is instead.
        problem: brume_vdb::input::FileProblem,
    },

    /// The file name does not end in a scene extension.
    #[error(
        "{}: unsupported scene file extension; expected a `.toml` or `.json` file",
        path.display()
    )]
    UnsupportedFormat {
        /// The scene file.
        path: PathBuf,
    },

    /// The text is not valid TOML or JSON, or does not fit the schema: unknown key, wrong
    /// type, wrong array length. `message` says what was expected.
    #[error("{}{}: {}: {message}", path.display(), Location(*line, *column), KeyName(key))]
    Parse {
        /// The scene file.
        path: PathBuf,
        /// The key path where parsing stopped (`film.width`); empty for a syntax error
        /// outside any key, `.` for the top level.
        key: String,
        /// 1-based line of the offending text, when the parser knows it.
        line: Option<usize>,
        /// 1-based column of the offending text, when the parser knows it.
        column: Option<usize>,
        /// What the parser found and expected.
        message: String,
    },

    /// A required key is absent.
    #[error("{}: `{key}` is missing: expected {expected}", path.display())]
    Missing {
        /// The scene file.
        path: PathBuf,
        /// The key path of the absent key.
        key: String,
        /// What the key should hold.
        expected: String,
    },

    /// A key is present with a well-typed but unacceptable value.
    #[error("{}: `{key}` = {found}: expected {expected}", path.display())]
    Invalid {
        /// The scene file.
        path: PathBuf,
        /// The key path of the value.
        key: String,
        /// The value as found, formatted.
        found: String,
        /// What an acceptable value is.
        expected: String,
    },

    /// A file the scene refers to is not a readable regular file: it does not exist, is a
    /// directory, a FIFO, a symbolic-link loop, ... (`problem` says which).
    #[error(
        "{}: `{key}`: {} {problem}: expected an existing file (paths are relative to the scene's folder)",
        path.display(),
        file.display()
    )]
    MissingFile {
        /// The scene file.
        path: PathBuf,
        /// The key path that names the file.
        key: String,
        /// The referenced file, resolved against the scene's folder.
        file: PathBuf,
        /// What the path is instead of a readable regular file.
        problem: brume_vdb::input::FileProblem,
    },

    /// A frame's file of a `#` frame pattern is not a readable regular file (issue 14).
    #[error(
        "{}: `{key}`: frame {frame}: {} {problem}: expected the frame's file of the pattern {pattern:?} ({present})",
        path.display(),
        file.display()
    )]
    MissingFrame {
        /// The scene file.
        path: PathBuf,
        /// The key path that names the pattern.
        key: String,
        /// The frame asked for.
        frame: u64,
        /// The pattern as written in the scene.
        pattern: String,
        /// The frame's file, resolved against the scene's folder.
        file: PathBuf,
        /// What the path is instead of a readable regular file.
        problem: brume_vdb::input::FileProblem,
        /// The frames whose files are present, e.g. "frames present: 1-12".
        present: String,
    },
}

impl SceneError {
    /// The scene file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            Self::Read { path, .. }
            | Self::NotAFile { path, .. }
            | Self::UnsupportedFormat { path }
            | Self::Parse { path, .. }
            | Self::Missing { path, .. }
            | Self::Invalid { path, .. }
            | Self::MissingFile { path, .. }
            | Self::MissingFrame { path, .. } => path,
        }
    }

    /// The key path the error is about, when there is one.
    pub fn key(&self) -> Option<&str> {
        match self {
            Self::Read { .. } | Self::NotAFile { .. } | Self::UnsupportedFormat { .. } => None,
            Self::Parse { key, .. } if key.is_empty() => None,
            Self::Parse { key, .. }
            | Self::Missing { key, .. }
            | Self::Invalid { key, .. }
            | Self::MissingFile { key, .. }
            | Self::MissingFrame { key, .. } => Some(key),
        }
    }
}

/// Formats `:line:column` when the position is known.
struct Location(Option<usize>, Option<usize>);

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.0, self.1) {
            (Some(line), Some(column)) => write!(f, ":{line}:{column}"),
            (Some(line), None) => write!(f, ":{line}"),
            _ => Ok(()),
        }
    }
}

/// Formats a key path for a parse error: a syntax error has none, the root is "top level".
struct KeyName<'a>(&'a str);

impl fmt::Display for KeyName<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            "" => f.write_str("syntax error"),
            "." => f.write_str("top level"),
            key => write!(f, "`{key}`"),
        }
    }
}
