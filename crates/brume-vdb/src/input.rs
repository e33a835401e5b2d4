//! Input paths must name regular files: what a path is when it is not one.
//!
//! The check looks at the file's metadata before anything opens it, so a FIFO (or a
//! device) is refused instead of blocking the reader, and a directory, a dangling link or
//! a symbolic-link loop is named as what it is rather than reported as "does not exist".

use std::fmt;
use std::fs::{self, File, Metadata};
use std::io::ErrorKind;
use std::path::{Path, PathBuf};

/// Why a path cannot be read as an input file. Its `Display` is a predicate completing
/// "`<path>` ...": "does not exist", "is a directory", ...
#[derive(Debug)]
pub enum FileProblem {
    /// Nothing is at the path.
    DoesNotExist,
    /// The path is a symbolic link whose target does not exist.
    DanglingLink(PathBuf),
    /// Resolving the path runs in circles (or through too many links).
    LinkLoop,
    /// The user may not read the file (or search one of its folders).
    PermissionDenied,
    /// The path is a directory.
    Directory,
    /// The path exists but is not a regular file: "a FIFO", "a socket", "a character
    /// device", "a block device" or "a special file".
    Special(&'static str),
    /// Any other failure of the operating system.
    Other(std::io::Error),
}

impl fmt::Display for FileProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FileProblem::DoesNotExist => f.write_str("does not exist"),
            FileProblem::DanglingLink(target) => {
                write!(f, "is a symbolic link to {}, which does not exist", target.display())
            }
            FileProblem::LinkLoop => f.write_str("is a symbolic link loop (too many levels of symbolic links)"),
            FileProblem::PermissionDenied => f.write_str("cannot be read: permission denied"),
            FileProblem::Directory => f.write_str("is a directory, not a file"),
            FileProblem::Special(kind) => write!(f, "is not a regular file ({kind})"),
            FileProblem::Other(error) => write!(f, "cannot be examined: {error}"),
        }
    }
}

impl std::error::Error for FileProblem {}

/// What a non-regular file is, for messages.
fn special_kind(metadata: &Metadata) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt as _;
        let kind = metadata.file_type();
        if kind.is_fifo() {
            return "a FIFO";
        }
        if kind.is_socket() {
            return "a socket";
        }
        if kind.is_char_device() {
            return "a character device";
        }
        if kind.is_block_device() {
            return "a block device";
        }
    }
    let _ = metadata;
    "a special file"
}

/// Checks that `path` names a regular file the user may read, following symbolic links,
/// without opening anything that is not a regular file; returns its metadata.
///
/// # Errors
/// The [`FileProblem`] that says what the path is instead.
pub fn check_regular_file(path: &Path) -> Result<Metadata, FileProblem> {
    let metadata = match fs::metadata(path) {
        Ok(metadata) => metadata,
        Err(error) => {
            let link = fs::symlink_metadata(path).ok().filter(|m| m.file_type().is_symlink());
            return Err(match (error.kind(), link) {
                (ErrorKind::NotFound, Some(_)) => FileProblem::DanglingLink(fs::read_link(path).unwrap_or_default()),
                (ErrorKind::NotFound, None) => FileProblem::DoesNotExist,
                (ErrorKind::PermissionDenied, _) => FileProblem::PermissionDenied,
                // The path itself is a link and cannot be resolved: a loop (ELOOP).
                (_, Some(_)) => FileProblem::LinkLoop,
                _ => FileProblem::Other(error),
            });
        }
    };
    if metadata.is_dir() {
        return Err(FileProblem::Directory);
    }
    if !metadata.is_file() {
        return Err(FileProblem::Special(special_kind(&metadata)));
    }
    // Opening a regular file does not block; it tells whether it may be read.
    match File::open(path) {
        Ok(_) => Ok(metadata),
        Err(error) if error.kind() == ErrorKind::PermissionDenied => Err(FileProblem::PermissionDenied),
        Err(error) => Err(FileProblem::Other(error)),
    }
}

/// Opens `path` for reading after [`check_regular_file`], and checks again on the open
/// handle (the path may have been replaced in between).
///
/// # Errors
/// The [`FileProblem`] that says what the path is instead of a readable regular file.
pub fn open_regular_file(path: &Path) -> Result<(File, Metadata), FileProblem> {
    check_regular_file(path)?;
    let file = File::open(path).map_err(|error| match error.kind() {
        ErrorKind::NotFound => FileProblem::DoesNotExist,
        ErrorKind::PermissionDenied => FileProblem::PermissionDenied,
        _ => FileProblem::Other(error),
    })?;
    let metadata = file.metadata().map_err(FileProblem::Other)?;
    if metadata.is_dir() {
        return Err(FileProblem::Directory);
    }
    if !metadata.is_file() {
        return Err(FileProblem::Special(special_kind(&metadata)));
    }
    Ok((file, metadata))
}

/// Formats at most `shown` items of a list, comma-separated, then "and N more": messages
/// stay one readable line whatever a file holds.
pub fn capped_list<I, T>(items: I, shown: usize) -> String
where
    I: IntoIterator<Item = T>,
    T: fmt::Display,
{
    let mut text = String::new();
    let mut count = 0usize;
    for item in items {
        if count < shown {
            if count > 0 {
                text.push_str(", ");
            }
            text.push_str(&item.to_string());
        }
        count += 1;
    }
    if count > shown {
        text.push_str(&format!(" and {} more", count - shown));
    }
    text
}

/// How many items messages list before "and N more".
pub const LIST_CAP: usize = 10;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_are_capped() {
        assert_eq!(capped_list(1..=3, 10), "1, 2, 3");
        assert_eq!(capped_list(1..=2000, 10), "1, 2, 3, 4, 5, 6, 7, 8, 9, 10 and 1990 more");
        assert_eq!(capped_list(Vec::<u8>::new(), 10), "");
    }
}
