//! The output policy: every file Brume writes (EXR images, PNG previews, `compare --diff`
//! images, any future partial or checkpoint file) goes through [`OutputFile`], so that no
//! write can destroy an input, a device, a folder or a symbolic link.
//!
//! [`OutputFile::check`] is called before any work (before rendering) and refuses:
//! - a target that is an input of this run ([`Inputs`]): the same canonical path (so
//!   `./x/../scene.toml` and links are caught) or the same file (device and inode, so hard
//!   links are caught);
//! - a target that exists and is not a regular file (a folder, FIFO, device, socket);
//! - a file name whose extension is not the format's (`.exr`, `.png`; any letter case), or
//!   that has no extension: the name always says what the file holds;
//! - a dangling symbolic link or a loop of links; a link to a file is followed, every check
//!   applies to the file it leads to, and that file is replaced (the link stays a link);
//! - a folder that does not exist or where no file can be created (a probe file is created
//!   and removed);
//! - with [`OutputFile::check_within`], for a path a file chose rather than the user, a
//!   target outside a given folder (checked before the probe, so nothing is created there).
//!
//! [`OutputFile::stage`] writes the bytes to a hidden temporary file beside the final target
//! and flushes it to disk; [`Staged::commit`] renames it over the target and flushes the
//! folder. A staged file that is never committed is removed when dropped, so a program
//! writing several outputs stages them all, then commits them all: a failure while
//! writing any of them leaves every target as it was.

use std::fs;
use std::path::{Path, PathBuf};

use crate::ExrError;
use crate::atomic::{sync_folder, temp_sibling, write_synced};

/// What an output file holds; decides the extension its name must have.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum OutputFormat {
    /// An OpenEXR image: `.exr`.
    Exr,
    /// A PNG image: `.png`.
    Png,
    /// A Brume partial render or checkpoint (exact per-pixel sums): `.bpart`.
    Partial,
}

impl OutputFormat {
    /// The extension a file of this format must have (compared ignoring letter case).
    pub fn extension(self) -> &'static str {
        match self {
            Self::Exr => "exr",
            Self::Png => "png",
            Self::Partial => "bpart",
        }
    }

    fn name(self) -> &'static str {
        match self {
            Self::Exr => "an OpenEXR image",
            Self::Png => "a PNG image",
            Self::Partial => "a Brume partial file",
        }
    }
}

/// Device and inode: the identity of a file, shared by all its hard links.
type FileId = (u64, u64);

#[cfg(unix)]
fn file_id(meta: &fs::Metadata) -> Option<FileId> {
    use std::os::unix::fs::MetadataExt as _;
    Some((meta.dev(), meta.ino()))
}

#[cfg(not(unix))]
fn file_id(_meta: &fs::Metadata) -> Option<FileId> {
    None
}

/// The files a run reads, which none of its outputs may replace.
#[derive(Debug, Clone, Default)]
pub struct Inputs {
    files: Vec<Input>,
}

#[derive(Debug, Clone)]
struct Input {
    path: PathBuf,
    canonical: Option<PathBuf>,
    id: Option<FileId>,
}

impl Inputs {
    /// No inputs (a write that reads nothing, e.g. a test's image dump).
    pub fn none() -> Self {
        Self::default()
    }

    /// The files at `paths`, identified now by canonical path and by device and inode.
    pub fn new<P: AsRef<Path>>(paths: impl IntoIterator<Item = P>) -> Self {
        let files = paths
            .into_iter()
            .map(|path| {
                let path = path.as_ref();
                Input {
                    path: path.to_path_buf(),
                    canonical: fs::canonicalize(path).ok(),
                    id: fs::metadata(path).ok().as_ref().and_then(file_id),
                }
            })
            .collect();
        Self { files }
    }

    /// The input that is the file `canonical` (identity `id` when it exists), if any.
    fn find(&self, canonical: &Path, id: Option<FileId>) -> Option<&Path> {
        self.files
            .iter()
            .find(|input| input.canonical.as_deref() == Some(canonical) || (id.is_some() && input.id == id))
            .map(|input| input.path.as_path())
    }
}

/// An output path that passed every check of the policy (see the module documentation).
#[derive(Debug, Clone)]
pub struct OutputFile {
    /// The path as given.
    requested: PathBuf,
    /// The file that gets the bytes: `requested`, or the file its symbolic links lead to.
    target: PathBuf,
    /// The canonical path of `target` (canonical folder + file name).
    canonical: PathBuf,
    format: OutputFormat,
    inputs: Inputs,
    /// The folder the target must stay in ([`OutputFile::check_within`]).
    confine: Option<PathBuf>,
}

impl OutputFile {
    /// Checks that `path` may receive a file of `format` in a run that reads `inputs`.
    ///
    /// # Errors
    /// [`ExrError::Refused`] naming `path` and the reason (input, not a regular file, wrong
    /// extension, dangling link, missing folder), [`ExrError::Io`] when the path cannot be
    /// inspected or the folder is not writable.
    pub fn check(path: &Path, format: OutputFormat, inputs: &Inputs) -> Result<Self, ExrError> {
        Self::check_within(path, format, inputs, None)
    }

    /// [`OutputFile::check`], and with `confine` also refuses a target outside that folder
    /// (after `..` and symbolic links; see [`OutputFile::is_inside`]) before anything is
    /// created there: for paths that come from a file rather than from the user.
    ///
    /// # Errors
    /// As [`OutputFile::check`]; [`ExrError::Outside`] for a target outside `confine`.
    pub fn check_within(path: &Path, format: OutputFormat, inputs: &Inputs, confine: Option<&Path>) -> Result<Self, ExrError> {
        let refuse = |reason: String| ExrError::Refused {
            path: path.to_path_buf(),
            reason,
        };
        let io = |action: &'static str, source| ExrError::Io {
            path: path.to_path_buf(),
            action,
            source,
        };
        if path.file_name().is_none() {
            return Err(refuse("the path names no file".to_owned()));
        }

        // Follow symbolic links to the file they lead to.
        let target = match fs::symlink_metadata(path) {
            Ok(meta) if meta.file_type().is_symlink() => match fs::canonicalize(path) {
                Ok(target) => target,
                Err(error) if error.kind() == std::io::ErrorKind::NotFound => {
                    let to = fs::read_link(path).map_or_else(|_| "?".to_owned(), |to| to.display().to_string());
                    return Err(refuse(format!(
                        "it is a symbolic link to {to}, which does not exist (a dangling link)"
                    )));
                }
                Err(error) => return Err(refuse(format!("cannot follow the symbolic link: {error}"))),
            },
            Ok(_) => path.to_path_buf(),
            Err(error) if error.kind() == std::io::ErrorKind::NotFound => path.to_path_buf(),
            Err(error) => return Err(io("cannot inspect the output path", error)),
        };
        let shown = |p: &Path| {
            if p == path {
                String::from("it")
            } else {
                format!("its link target {}", p.display())
            }
        };
        let Some(file_name) = target.file_name() else {
            return Err(refuse(format!("{} names no file", shown(&target))));
        };
        // An existing target must be a regular file.
        let existing = match fs::metadata(&target) {
            Ok(meta) if meta.is_file() => Some(meta),
            Ok(meta) => {
                return Err(refuse(format!(
                    "{} is {}, not a regular file",
                    shown(&target),
                    kind_of(&meta.file_type())
                )));
            }
            Err(error) if error.kind() == std::io::ErrorKind::NotFound => None,
            Err(error) => return Err(io("cannot inspect the output path", error)),
        };

        // The folder must exist and be a folder.
        let folder = match target.parent() {
            Some(parent) if !parent.as_os_str().is_empty() => parent.to_path_buf(),
            _ => PathBuf::from("."),
        };
        match fs::metadata(&folder) {
            Ok(meta) if meta.is_dir() => {}
            Ok(_) => return Err(refuse(format!("{} is not a folder", folder.display()))),
            Err(error) if error.kind() == std::io::ErrorKind::NotFound => {
                return Err(refuse(format!("the folder {} does not exist", folder.display())));
            }
            Err(error) => return Err(io("cannot inspect the output folder", error)),
        }
        let canonical = fs::canonicalize(&folder)
            .map_err(|error| io("cannot resolve the output folder", error))?
            .join(file_name);

        // Never an input of this run.
        if let Some(input) = inputs.find(&canonical, existing.as_ref().and_then(file_id)) {
            return Err(refuse(format!("{} is the input {} of this run", shown(&target), input.display())));
        }

        // The names say what the file holds: the path as given and the file written.
        check_extension(path, format).map_err(refuse)?;
        if target != path {
            check_extension(&target, format).map_err(|reason| refuse(format!("its link target {}: {reason}", target.display())))?;
        }

        let confined = confine.map(|folder| if folder.as_os_str().is_empty() { Path::new(".") } else { folder });
        if let Some(folder) = confined {
            if !inside(&canonical, folder) {
                return Err(ExrError::Outside {
                    path: path.to_path_buf(),
                    target: canonical,
                    folder: fs::canonicalize(folder).unwrap_or_else(|_| folder.to_path_buf()),
                });
            }
        }

        // The folder must accept a new file: create and remove a probe.
        let probe = temp_sibling(&target)?;
        match fs::OpenOptions::new().write(true).create_new(true).open(&probe) {
            Ok(file) => {
                drop(file);
                let _ = fs::remove_file(&probe);
            }
            Err(source) => {
                return Err(ExrError::Io {
                    path: folder,
                    action: "cannot create a file in the output folder",
                    source,
                });
            }
        }
        Ok(Self {
            requested: path.to_path_buf(),
            target,
            canonical,
            format,
            inputs: inputs.clone(),
            confine: confined.map(Path::to_path_buf),
        })
    }

    /// The path as given to [`OutputFile::check`].
    pub fn path(&self) -> &Path {
        &self.requested
    }

    /// The file that gets the bytes (the end of the symbolic links of [`Self::path`]).
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// The canonical path of [`Self::target`].
    pub fn canonical(&self) -> &Path {
        &self.canonical
    }

    /// The format the file holds.
    pub fn format(&self) -> OutputFormat {
        self.format
    }

    /// Whether the target lies in `folder` or below it (both resolved: `..` and symbolic
    /// links count where they lead). `false` when `folder` cannot be resolved.
    pub fn is_inside(&self, folder: &Path) -> bool {
        inside(&self.canonical, if folder.as_os_str().is_empty() { Path::new(".") } else { folder })
    }

    /// Writes `bytes` to a temporary file beside the target and flushes it to disk; the
    /// target is replaced only by [`Staged::commit`]. The checks are run again first, in
    /// case the path changed since [`OutputFile::check`].
    ///
    /// # Errors
    /// As [`OutputFile::check`], and [`ExrError::Io`] if the temporary file cannot be
    /// written (it is removed).
    pub fn stage(&self, bytes: &[u8]) -> Result<Staged, ExrError> {
        let now = Self::check_within(&self.requested, self.format, &self.inputs, self.confine.as_deref())?;
        if now.target != self.target {
            return Err(ExrError::Refused {
                path: self.requested.clone(),
                reason: format!(
                    "it led to {} when checked and leads to {} now",
                    self.target.display(),
                    now.target.display()
                ),
            });
        }
        let temp = temp_sibling(&self.target)?;
        if let Err(source) = write_synced(&temp, bytes) {
            let _ = fs::remove_file(&temp);
            return Err(ExrError::Io {
                path: temp,
                action: "cannot write the temporary file",
                source,
            });
        }
        Ok(Staged {
            temp,
            target: self.target.clone(),
            committed: false,
        })
    }

    /// [`Self::stage`] then [`Staged::commit`]: replaces the target with `bytes`.
    ///
    /// # Errors
    /// As [`Self::stage`] and [`Staged::commit`].
    pub fn write(&self, bytes: &[u8]) -> Result<(), ExrError> {
        self.stage(bytes)?.commit()
    }
}

/// Removes the temporary siblings of `path` that other processes left behind (a write
/// killed with SIGKILL leaves one: `.NAME.PID-N.tmp`, see [`OutputFile::stage`]); those of
/// this process are kept. Returns how many were removed.
///
/// # Errors
/// [`ExrError::Io`] if the folder cannot be listed or a file removed.
pub fn remove_stale_temporaries(path: &Path) -> Result<usize, ExrError> {
    let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
        return Ok(0);
    };
    let folder = match path.parent() {
        Some(parent) if !parent.as_os_str().is_empty() => parent,
        _ => Path::new("."),
    };
    let io = |action, source| ExrError::Io {
        path: folder.to_path_buf(),
        action,
        source,
    };
    let prefix = format!(".{name}.");
    let ours = format!("{}-", std::process::id());
    let mut removed = 0;
    let entries = match fs::read_dir(folder) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(io("cannot list the folder", e)),
    };
    for entry in entries {
        let entry = entry.map_err(|e| io("cannot list the folder", e))?;
        let file_name = entry.file_name();
        let Some(file) = file_name.to_str() else { continue };
        let Some(middle) = file.strip_prefix(&prefix).and_then(|rest| rest.strip_suffix(".tmp")) else {
            continue;
        };
        let is_temp = middle.split_once('-').is_some_and(|(pid, n)| {
            !pid.is_empty() && !n.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()) && n.bytes().all(|b| b.is_ascii_digit())
        });
        if is_temp && !middle.starts_with(&ours) && entry.file_type().is_ok_and(|t| t.is_file()) {
            fs::remove_file(entry.path()).map_err(|e| io("cannot remove a stale temporary file", e))?;
            removed += 1;
        }
    }
    Ok(removed)
}

/// Bytes written beside their target, not yet renamed over it; removed when dropped
/// uncommitted.
#[derive(Debug)]
pub struct Staged {
    temp: PathBuf,
    target: PathBuf,
    committed: bool,
}

impl Staged {
    /// Renames the temporary file over the target, then flushes the folder to disk so the
    /// rename survives a crash.
    ///
    /// # Errors
    /// [`ExrError::Io`] if the rename fails (the temporary file is removed, the target
    /// left as it was) or the folder cannot be flushed (the target is already replaced).
    pub fn commit(mut self) -> Result<(), ExrError> {
        if let Err(source) = fs::rename(&self.temp, &self.target) {
            return Err(ExrError::Io {
                path: self.target.clone(),
                action: "cannot replace the file with the written temporary file",
                source,
            });
        }
        self.committed = true;
        sync_folder(&self.target).map_err(|source| ExrError::Io {
            path: self.target.clone(),
            action: "replaced, but cannot flush its folder to disk",
            source,
        })
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        if !self.committed {
            let _ = fs::remove_file(&self.temp);
        }
    }
}

/// Whether the canonical path `canonical` lies in `folder` (resolved) or below it.
fn inside(canonical: &Path, folder: &Path) -> bool {
    fs::canonicalize(folder).is_ok_and(|folder| canonical.starts_with(folder))
}

/// `Err(reason)` unless `path`'s extension is the format's.
fn check_extension(path: &Path, format: OutputFormat) -> Result<(), String> {
    let wanted = format.extension();
    match path.extension().and_then(|e| e.to_str()) {
        Some(ext) if ext.eq_ignore_ascii_case(wanted) => Ok(()),
        Some(ext) => Err(format!("the extension .{ext} does not match {} (name it .{wanted})", format.name())),
        None => Err(format!("no extension, but {} is written (name it .{wanted})", format.name())),
    }
}

/// "a folder", "a FIFO (named pipe)", ...
fn kind_of(file_type: &fs::FileType) -> &'static str {
    if file_type.is_dir() {
        return "a folder";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt as _;
        if file_type.is_fifo() {
            return "a FIFO (named pipe)";
        }
        if file_type.is_char_device() {
            return "a character device";
        }
        if file_type.is_block_device() {
            return "a block device";
        }
        if file_type.is_socket() {
            return "a socket";
        }
    }
    "not a regular file"
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_dir() -> Result<PathBuf, std::io::Error> {
        use std::sync::atomic::{AtomicU64, Ordering};
        static N: AtomicU64 = AtomicU64::new(0);
        let dir = std::env::temp_dir().join(format!(
            "brume-exr-output-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir)?;
        Ok(dir)
    }

    type TestResult = Result<(), Box<dyn std::error::Error>>;

    /// The error's message (an accepted path gives a message no assertion matches).
    fn refusal(result: Result<OutputFile, ExrError>) -> String {
        match result {
            Ok(out) => format!("ACCEPTED {}", out.path().display()),
            Err(error) => error.to_string(),
        }
    }

    #[test]
    fn extension_must_match_in_any_case() -> TestResult {
        let dir = temp_dir()?;
        assert!(OutputFile::check(&dir.join("a.EXR"), OutputFormat::Exr, &Inputs::none()).is_ok());
        let message = refusal(OutputFile::check(&dir.join("a.png"), OutputFormat::Exr, &Inputs::none()));
        assert!(message.contains("a.png") && message.contains(".exr"), "{message}");
        let message = refusal(OutputFile::check(&dir.join("a"), OutputFormat::Png, &Inputs::none()));
        assert!(message.contains("no extension"), "{message}");
        let _ = fs::remove_dir_all(&dir);
        Ok(())
    }

    #[test]
    fn inputs_are_found_by_path_and_by_inode() -> TestResult {
        let dir = temp_dir()?;
        let input = dir.join("in.exr");
        fs::write(&input, b"input")?;
        fs::create_dir(dir.join("sub"))?;
        let hard = dir.join("hard.exr");
        fs::hard_link(&input, &hard)?;
        let inputs = Inputs::new([&input]);
        for path in [input.clone(), dir.join("sub/../in.exr"), hard] {
            let message = refusal(OutputFile::check(&path, OutputFormat::Exr, &inputs));
            assert!(message.contains("input") && message.contains("in.exr"), "{message}");
        }
        assert!(OutputFile::check(&dir.join("other.exr"), OutputFormat::Exr, &inputs).is_ok());
        assert_eq!(fs::read(&input).unwrap_or_default(), b"input");
        let _ = fs::remove_dir_all(&dir);
        Ok(())
    }

    #[test]
    fn an_uncommitted_stage_leaves_the_target_and_no_temporary_file() -> TestResult {
        let dir = temp_dir()?;
        let target = dir.join("keep.exr");
        fs::write(&target, b"old")?;
        let out = OutputFile::check(&target, OutputFormat::Exr, &Inputs::none())?;
        let staged = out.stage(b"new")?;
        assert_eq!(fs::read_dir(&dir).map(Iterator::count).unwrap_or(0), 2, "target and temporary file");
        drop(staged);
        assert_eq!(fs::read(&target).unwrap_or_default(), b"old");
        assert_eq!(fs::read_dir(&dir).map(Iterator::count).unwrap_or(0), 1);
        out.write(b"new")?;
        assert_eq!(fs::read(&target).unwrap_or_default(), b"new");
        assert_eq!(fs::read_dir(&dir).map(Iterator::count).unwrap_or(0), 1);
        let _ = fs::remove_dir_all(&dir);
        Ok(())
    }

    #[cfg(unix)]
    #[test]
    fn links_are_followed_and_dangling_links_and_loops_refused() -> TestResult {
        use std::os::unix::fs::symlink;
        let dir = temp_dir()?;
        let real = dir.join("real.exr");
        fs::write(&real, b"old")?;
        let link = dir.join("link.exr");
        symlink(&real, &link)?;
        let out = OutputFile::check(&link, OutputFormat::Exr, &Inputs::none())?;
        out.write(b"new")?;
        assert!(fs::symlink_metadata(&link).is_ok_and(|m| m.file_type().is_symlink()));
        assert_eq!(fs::read(&real).unwrap_or_default(), b"new");
        // A link to an input is the input.
        let message = refusal(OutputFile::check(&link, OutputFormat::Exr, &Inputs::new([&real])));
        assert!(message.contains("real.exr") && message.contains("input"), "{message}");

        let dangling = dir.join("dangling.exr");
        symlink(dir.join("nowhere.exr"), &dangling)?;
        let message = refusal(OutputFile::check(&dangling, OutputFormat::Exr, &Inputs::none()));
        assert!(message.contains("dangling") && message.contains("nowhere.exr"), "{message}");

        let (a, b) = (dir.join("a.exr"), dir.join("b.exr"));
        symlink(&b, &a)?;
        symlink(&a, &b)?;
        let message = refusal(OutputFile::check(&a, OutputFormat::Exr, &Inputs::none()));
        assert!(message.contains("symbolic link"), "{message}");
        let _ = fs::remove_dir_all(&dir);
        Ok(())
    }

    #[test]
    fn folders_and_missing_folders_are_refused() -> TestResult {
        let dir = temp_dir()?;
        let folder = dir.join("folder.exr");
        fs::create_dir(&folder)?;
        let message = refusal(OutputFile::check(&folder, OutputFormat::Exr, &Inputs::none()));
        assert!(message.contains("a folder, not a regular file"), "{message}");
        let message = refusal(OutputFile::check(&dir.join("nodir/x.exr"), OutputFormat::Exr, &Inputs::none()));
        assert!(message.contains("does not exist") && message.contains("nodir"), "{message}");
        let _ = fs::remove_dir_all(&dir);
        Ok(())
    }

    #[test]
    fn is_inside_resolves_dot_dot() -> TestResult {
        let dir = temp_dir()?;
        fs::create_dir(dir.join("scene"))?;
        let inside = OutputFile::check(&dir.join("scene/sub/../x.exr"), OutputFormat::Exr, &Inputs::none());
        // `sub` does not exist: the folder check refuses before anything else.
        assert!(inside.is_err());
        let out = OutputFile::check(&dir.join("scene/x.exr"), OutputFormat::Exr, &Inputs::none())?;
        assert!(out.is_inside(&dir.join("scene")));
        let out = OutputFile::check(&dir.join("scene/../x.exr"), OutputFormat::Exr, &Inputs::none())?;
        assert!(!out.is_inside(&dir.join("scene")));
        let _ = fs::remove_dir_all(&dir);
        Ok(())
    }
}
