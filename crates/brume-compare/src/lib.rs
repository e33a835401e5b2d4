//! Image comparison statistics for Brume: error metrics against a reference, and the
//! per-pixel z-test (mean + variance-of-the-mean on each side, Sidak-corrected) that the
//! golden tests and `brume compare` share; [`report`] is `brume compare --json`'s object,
//! which the Python module returns too.
#![forbid(unsafe_code)]

pub mod metrics;
pub mod report;
pub mod stats;

pub use metrics::{ChannelMetrics, Comparison, compare_images};
pub use stats::{ZTest, rel_mse, robust_variance, sidak_z, z_test};
