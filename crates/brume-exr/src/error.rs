//! The one error type of image I/O.

use std::path::PathBuf;

/// Why an image could not be read or written. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum ExrError {
    /// An operating-system I/O error; `action` says what was being done.
    #[error("{}: {action}: {source}", path.display())]
    Io {
        /// The image file (or its temporary sibling, for a failed write).
        path: PathBuf,
        /// What was being done, e.g. "cannot read the file".
        action: &'static str,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },

    /// The path names a directory, a FIFO, a device or a socket: refused before it is
    /// opened (opening a FIFO blocks; a device such as `/dev/zero` never ends).
    #[error("{}: {kind}; expected an EXR file", path.display())]
    NotAFile {
        /// The path.
        path: PathBuf,
        /// "a directory" or "not a regular file (a FIFO, a device or a socket)".
        kind: &'static str,
    },

    /// Decoding the file would take more memory than the caller allows; nothing was
    /// allocated. `needed` is computed from the header ([`crate::ExrHeader::decode_bytes`]).
    #[error(
        "{}: {what} needs {} to decode, over the memory limit of {}",
        path.display(),
        crate::error::human_bytes(*needed),
        crate::error::human_bytes(*limit)
    )]
    TooLarge {
        /// The EXR file.
        path: PathBuf,
        /// What asks for the memory, e.g. "the header's 60000 x 60000 data window with 4
        /// channels".
        what: String,
        /// Bytes the decode needs (an upper bound).
        needed: u64,
        /// The limit given by the caller.
        limit: u64,
    },

    /// The file is not a readable EXR (bad magic number, truncated, corrupt, unsupported
    /// compression), or the `exr` crate refused to encode the image.
    #[error("{}: {action}: {source}", path.display())]
    Exr {
        /// The EXR file.
        path: PathBuf,
        /// "cannot decode the EXR file" or "cannot encode the EXR image".
        action: &'static str,
        /// The `exr` crate's error.
        #[source]
        source: exr::error::Error,
    },

    /// The output policy ([`crate::OutputFile`]) refuses the path: an input of the run, not
    /// a regular file, a wrong extension, a dangling link, a missing folder. Nothing was
    /// written.
    #[error("{}: refusing to write: {reason}", path.display())]
    Refused {
        /// The output path as given.
        path: PathBuf,
        /// Why.
        reason: String,
    },

    /// The path leads outside the folder its writer is confined to
    /// ([`crate::OutputFile::check_within`]). Nothing was written.
    #[error("{}: refusing to write outside the folder {}{}", path.display(), folder.display(),
        if target == path { String::new() } else { format!(" (it leads to {})", target.display()) })]
    Outside {
        /// The output path as given.
        path: PathBuf,
        /// Where it leads (canonical).
        target: PathBuf,
        /// The folder it must stay in.
        folder: PathBuf,
    },

    /// The PNG encoder failed.
    #[error("{}: cannot encode the PNG image: {source}", path.display())]
    Png {
        /// The PNG file.
        path: PathBuf,
        /// The `png` crate's error.
        #[source]
        source: png::EncodingError,
    },

    /// The EXR is valid but holds something this crate does not represent (deep data,
    /// subsampled channels, parts of different sizes, duplicate channel names).
    #[error("{}: unsupported EXR content: {reason}", path.display())]
    Unsupported {
        /// The EXR file.
        path: PathBuf,
        /// What is unsupported.
        reason: String,
    },

    /// The caller's arguments cannot make an image (zero size, buffer length not
    /// `width * height`, bad channel name, non-finite exposure). Nothing was written.
    #[error("{}: invalid image: {reason}", path.display())]
    InvalidInput {
        /// The file that was to be written.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },

    /// The file is not a readable Radiance RGBE image (bad signature, header or scanline,
    /// truncated); `offset` is the byte where the problem starts.
    #[error("{}: not a readable Radiance RGBE (.hdr) file: at byte {offset}: {reason}", path.display())]
    Rgbe {
        /// The `.hdr` file.
        path: PathBuf,
        /// Byte offset of the line or scanline at fault.
        offset: usize,
        /// What is wrong.
        reason: String,
    },

    /// The image has no colour channels `rgb()` can use.
    #[error(
        "{}: no colour channels: expected R, G and B (or one layer's L.R, L.G, L.B, or Y); found [{}]",
        path.display(),
        available.join(", ")
    )]
    MissingChannels {
        /// The image's file ([`crate::Image::source`]).
        path: PathBuf,
        /// The channel names the image does have.
        available: Vec<String>,
    },
}

/// A byte count for messages: `14.4 GB (14400000000 bytes)`.
pub(crate) fn human_bytes(bytes: u64) -> String {
    let value = bytes as f64;
    let (scaled, unit) = if value >= 1e12 {
        (value / 1e12, "TB")
    } else if value >= 1e9 {
        (value / 1e9, "GB")
    } else if value >= 1e6 {
        (value / 1e6, "MB")
    } else {
        (value / 1e3, "kB")
    };
    format!("{scaled:.1} {unit} ({bytes} bytes)")
}
