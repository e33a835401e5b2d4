//! brume-exr: Brume's image files.
//!
//! This crate owns reading and writing OpenEXR images (linear radiance plus extra
//! channels such as variance or albedo, never tone-mapped) and writing 8-bit sRGB PNG
//! previews, and the output policy every file Brume writes goes through ([`OutputFile`]:
//! never an input of the run, a device, a folder or a symbolic link itself; the extension
//! says the format; the folder checked before any work). Every write goes to a temporary
//! file beside the destination, flushed, renamed over it, and the folder flushed, so an
//! existing file is never left half-written. Errors name the file.
//!
//! Radiance RGBE (`.hdr`) images are read too ([`read_rgbe_limited`], for environment maps).
//!
//! Reading is bounded: only regular files are read, never more bytes than their size, and
//! the header is parsed and checked against a memory limit before any sample buffer is
//! allocated ([`read_exr_limited`]; see the `read` module's notes on what the `exr` crate
//! would otherwise do with a header that lies about its size).
//!
//! Conventions: pixels are row-major with pixel (0, 0) at the top left; channel data is
//! `f32`; an image's channels are sorted by name, as EXR stores them.

#![forbid(unsafe_code)]

mod atomic;
mod error;
mod image;
mod output;
mod preview;
mod provenance;
mod read;
mod rgbe;
mod write;

pub use error::ExrError;
pub use image::{Channel, Image};
pub use output::{Inputs, OutputFile, OutputFormat, Staged, remove_stale_temporaries};
pub use preview::{MAGENTA, encode_png_preview, write_png_preview};
pub use provenance::{Provenance, read_exr_provenance};
pub use read::{DEFAULT_MAX_BYTES, ExrHeader, decode_exr, read_exr, read_exr_header, read_exr_limited};
pub use rgbe::{decode_rgbe, read_rgbe_limited};
pub use write::{encode_exr, encode_exr_with, write_exr};
