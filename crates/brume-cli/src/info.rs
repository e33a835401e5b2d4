//! `brume info [--json] FILE.vdb`: what a VDB file holds, grid by grid.

use std::path::Path;

use anyhow::Context as _;

/// Prints the report on `path` (human-readable, or one JSON object with `json`).
///
/// Every grid is decoded, so a file with one bad grid fails with that grid's error.
pub fn run(path: &Path, json: bool) -> anyhow::Result<()> {
    let report = brume_vdb::report::file_report(path)?;
    if json {
        let text = serde_json::to_string_pretty(&report).context("serialising the report")?;
        println!("{text}");
    } else {
        print!("{}", report.to_text());
    }
    Ok(())
}
