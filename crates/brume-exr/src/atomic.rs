//! The pieces of replacing a file without ever leaving it half-written (used by
//! [`crate::output`]): a temporary sibling, written and flushed to disk, then renamed over
//! the destination (atomic on POSIX file systems), then the folder flushed.

use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::ExrError;

/// Distinguishes temporary files of concurrent writes within one process.
static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// `dir/.name.PID-N.tmp`: hidden, in the destination's folder (so the rename stays on
/// one file system), unique per process and call.
pub(crate) fn temp_sibling(path: &Path) -> Result<PathBuf, ExrError> {
    let file_name = path.file_name().ok_or_else(|| ExrError::InvalidInput {
        path: path.to_path_buf(),
        reason: "the path has no file name".to_owned(),
    })?;
    let count = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    let mut temp_name = std::ffi::OsString::from(".");
    temp_name.push(file_name);
    temp_name.push(format!(".{}-{count}.tmp", std::process::id()));
    Ok(path.with_file_name(temp_name))
}

/// Creates `path` (which must not exist), writes `bytes` and flushes them to disk.
pub(crate) fn write_synced(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut file = OpenOptions::new().write(true).create_new(true).open(path)?;
    file.write_all(bytes)?;
    file.sync_all()
}

/// Flushes the folder holding `path` to disk, so a rename into it survives a crash. A file
/// system that cannot flush folders (`EINVAL`, unsupported) is not an error.
pub(crate) fn sync_folder(path: &Path) -> std::io::Result<()> {
    let folder = match path.parent() {
        Some(parent) if !parent.as_os_str().is_empty() => parent,
        _ => Path::new("."),
    };
    match File::open(folder).and_then(|dir| dir.sync_all()) {
        Err(error) if matches!(error.kind(), std::io::ErrorKind::InvalidInput | std::io::ErrorKind::Unsupported) => Ok(()),
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temp_sibling_is_hidden_in_the_same_folder() -> Result<(), ExrError> {
        let temp = temp_sibling(Path::new("out/image.exr"))?;
        assert_eq!(temp.parent(), Some(Path::new("out")));
        let name = temp.file_name().and_then(|name| name.to_str()).unwrap_or_default();
        assert!(name.starts_with(".image.exr.") && name.ends_with(".tmp"), "{name}");
        Ok(())
    }

    #[test]
    fn no_file_name_is_an_error() {
        assert!(temp_sibling(Path::new("/")).is_err());
    }
}
