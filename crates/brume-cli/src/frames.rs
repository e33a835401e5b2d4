//! Frame sequences (issue 14): `--frame N`, `--frames A-B` and `--keep-going` of
//! `brume render`, `#` frame patterns in `-o`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Result, anyhow, bail};
use brume_render::RenderStats;
use brume_scene::SceneDesc;
use brume_scene::frames::find_pattern;
use clap::Args;

use crate::render_cmd::{Flags, RenderArgs, render_frame};

/// The animation flags of `brume render`.
#[derive(Clone, Debug, Args)]
pub struct FrameArgs {
    /// Render frame N (replaces each `#` run of the scene's paths and of -o by N,
    /// zero-padded; wins over animation.frame).
    #[arg(long, value_name = "N", conflicts_with = "frames")]
    pub frame: Option<u64>,
    /// Render frames A to B (inclusive) in turn, reusing the meshes and their BVH; -o (or
    /// film.output) must hold a `#` run. Stops at the first failed frame unless
    /// --keep-going.
    #[arg(long, value_name = "A-B")]
    pub frames: Option<String>,
    /// With --frames: render every frame even when some fail, report the failed ones at
    /// the end and exit 1.
    #[arg(long, requires = "frames")]
    pub keep_going: bool,
}

/// Most frames one `--frames` may ask for.
const MAX_FRAMES: u64 = 1_000_000;

/// `A-B` as an inclusive range, `A <= B`.
fn parse_range(text: &str) -> Result<(u64, u64)> {
    let expected = || anyhow!("--frames must be a range A-B of frame numbers >= 0 with A <= B (e.g. 1-240), got {text:?}");
    let (a, b) = text.split_once('-').ok_or_else(expected)?;
    let (a, b): (u64, u64) = (a.trim().parse().map_err(|_| expected())?, b.trim().parse().map_err(|_| expected())?);
    if a > b {
        return Err(expected());
    }
    if b - a >= MAX_FRAMES {
        bail!("--frames {text}: at most {MAX_FRAMES} frames at once");
    }
    Ok((a, b))
}

/// `-o` at `frame`: its `#` run replaced (two runs are an error naming -o).
pub(crate) fn frame_output(output: Option<&Path>, frame: Option<u64>) -> Result<Option<PathBuf>> {
    let Some(output) = output else { return Ok(None) };
    let Some(text) = output.to_str() else {
        return Ok(Some(output.to_path_buf()));
    };
    match find_pattern(text) {
        Ok(None) => Ok(Some(output.to_path_buf())),
        Err(runs) => bail!("-o {text:?}: expected a path with at most one run of `#` (the frame number's place); this one has {runs}"),
        Ok(Some(pattern)) => match frame {
            Some(frame) => Ok(Some(PathBuf::from(pattern.substitute(text, frame)))),
            None => bail!("-o {text:?} holds a frame pattern: expected a frame to replace it with (--frame, --frames or animation.frame)"),
        },
    }
}

/// The default output of a frame given on the command line: `<scene>_<frame, 4 digits>.exr`
/// (`None` without one: the scene's name with `.exr`).
pub(crate) fn default_output(args: &RenderArgs, desc: &SceneDesc) -> Option<PathBuf> {
    if args.animation.frame.is_none() && args.animation.frames.is_none() {
        return None;
    }
    let frame = desc.animation.and_then(|a| a.frame)?;
    let scene = args.scene.as_deref()?;
    let stem = scene.file_stem()?.to_string_lossy();
    Some(scene.with_file_name(format!("{stem}_{frame:04}.exr")))
}

/// `frame N: ` before a frame's statistics line (nothing without a frame).
pub(crate) fn frame_prefix(desc: &SceneDesc) -> String {
    desc.animation
        .and_then(|a| a.frame)
        .map(|f| format!("frame {f}: "))
        .unwrap_or_default()
}

/// The motion-blur counters after a statistics line (nothing for a static render: its
/// counters are zero and its line as before).
pub(crate) fn stats_suffix(s: &RenderStats, surfaces_reused: bool) -> String {
    let mut text = String::new();
    if s.time_samples > 0 || s.advected_lookups > 0 {
        text.push_str(&format!(
            ", motion blur: time samples {}, advected lookups {}",
            s.time_samples, s.advected_lookups
        ));
    }
    if surfaces_reused {
        text.push_str(", meshes reused");
    }
    text
}

/// `--frames A-B`: each frame in turn (its own statistics line), then a total line.
pub(crate) fn run(args: &RenderArgs, flags: &Flags) -> Result<()> {
    let text = args.animation.frames.as_deref().unwrap_or_default();
    let (first, last) = parse_range(text)?;
    // Every frame must write its own file.
    check_sequence_output(args)?;
    let started = Instant::now();
    let mut reuse = None;
    let mut written: Vec<(u64, PathBuf)> = Vec::new();
    let mut total = RenderStats::default();
    let (mut rendered, mut load_seconds, mut render_seconds) = (0u64, 0.0f64, 0.0f64);
    let mut failed: Vec<(u64, String)> = Vec::new();
    for frame in first..=last {
        match render_frame(args, flags, Some(frame), &mut reuse, &mut written) {
            Ok(summary) => {
                rendered += 1;
                load_seconds += summary.load_seconds;
                render_seconds += summary.render_seconds;
                total += summary.stats;
            }
            Err(error) => {
                // A failed frame's reuse is gone; the next frame builds its meshes again.
                reuse = None;
                let message = crate::one_line(&error);
                if !args.animation.keep_going {
                    bail!("frame {frame}: {message}");
                }
                eprintln!("brume: error: frame {frame}: {message}");
                failed.push((frame, message));
            }
        }
    }
    eprintln!(
        "brume: frames {first}-{last}: {rendered} rendered, {} failed; total {:.2} s ({:.2} s loading, {:.2} s rendering); real collisions {}, null {}, shadow rays {}, time samples {}, advected lookups {}",
        failed.len(),
        started.elapsed().as_secs_f64(),
        load_seconds,
        render_seconds,
        total.real_collisions,
        total.null_collisions,
        total.shadow_rays,
        total.time_samples,
        total.advected_lookups,
    );
    if !failed.is_empty() {
        let list: Vec<String> = failed.iter().map(|(f, _)| f.to_string()).collect();
        bail!("{} of {} frames failed: {}", failed.len(), last - first + 1, list.join(", "));
    }
    Ok(())
}

/// A sequence's `-o` must change with the frame: it holds a `#` run (a `film.output`
/// without one is caught at the second frame, [`check_new_output`]).
fn check_sequence_output(args: &RenderArgs) -> Result<()> {
    if let Some(output) = &args.output {
        if !matches!(output.to_str().map(find_pattern), Some(Ok(Some(_)))) {
            bail!(
                "-o {}: with --frames, expected a path holding a run of `#` for the frame number (e.g. out_####.exr), or every frame would replace the last",
                output.display()
            );
        }
    }
    Ok(())
}

/// Refuses a frame's output that an earlier frame of the sequence wrote (a `film.output`
/// without a `#` run), before the frame is rendered.
pub(crate) fn check_new_output(written: &[(u64, PathBuf)], frame: u64, output: &Path) -> Result<()> {
    if let Some((earlier, _)) = written.iter().find(|(_, path)| path == output) {
        bail!(
            "{}: frame {frame} would replace the output of frame {earlier}: with --frames, film.output must hold a run of `#` for the frame number (e.g. out_####.exr), or choose the output with -o out_####.exr",
            output.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_parse() {
        assert_eq!(parse_range("1-240").unwrap(), (1, 240));
        assert_eq!(parse_range("7-7").unwrap(), (7, 7));
        assert!(parse_range("9-3").is_err());
        assert!(parse_range("1").is_err());
        assert!(parse_range("-3-4").is_err());
    }
}
