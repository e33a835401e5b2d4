//! What the CLI tests share: running the `brume` binary Cargo built for them.

// Each test file uses its own subset.
#![allow(dead_code)]

use std::path::Path;
use std::process::{Command, Output};

/// The `brume` binary of this build.
pub const BRUME: &str = env!("CARGO_BIN_EXE_brume");

/// Runs `brume ARGS`, echoing the command line and its output to the test's stderr.
pub fn run(args: &[&str]) -> Output {
    let out = Command::new(BRUME).args(args).output().expect("run brume");
    eprintln!(
        "$ brume {}\n{}{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A path as an argument.
pub fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// The process's stderr as text.
pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// The image data of an EXR (every channel's name and sample bits), without its header:
/// two renders of the same image compare equal although their provenance attributes (render
/// time, scene path) differ. `None` if the file is missing or unreadable.
#[allow(dead_code)]
pub fn pixels(path: &Path) -> Option<Vec<(String, Vec<u32>)>> {
    let image = brume_exr::read_exr(path).ok()?;
    Some(
        image
            .channels
            .iter()
            .map(|c| (c.name.clone(), c.data.iter().map(|v| v.to_bits()).collect()))
            .collect(),
    )
}
