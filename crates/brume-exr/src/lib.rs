//! brume-exr: Brume's image files.
//!
//! This crate owns reading and writing OpenEXR images (linear radiance plus extra
//! channels such as variance or albedo, never tone-mapped) and writing 8-bit sRGB PNG
//! previews. Every write goes to a temporary file in the destination folder and is then
//! renamed over the destination, so an existing file is never left half-written.
//! Errors name the file.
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
mod preview;
mod read;
mod write;

pub use error::ExrError;
pub use image::{Channel, Image};
pub use preview::{MAGENTA, write_png_preview};
pub use read::{DEFAULT_MAX_BYTES, ExrHeader, decode_exr, read_exr, read_exr_header, read_exr_limited};
pub use write::write_exr;
