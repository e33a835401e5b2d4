//! Frame sequences through the `brume` binary (issue 14): `--frame`, `--frames A-B`,
//! `--keep-going`, `#` patterns in volume, mesh and output paths, one statistics line per
//! frame and a total, meshes reused between frames, and the failures: a missing frame's
//! file (naming the frame), two `#` runs, an output without a run.

use std::path::{Path, PathBuf};

mod common;
use common::{CAMERA, run, s, stderr};

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes/assets")
}

/// A fresh folder holding box.vdb as frames `box_0001.vdb ..= box_000{frames}.vdb`, the
/// floor glTF, and `scene.toml` (8x6, 1 spp) reading `box_####.vdb`; `rest` is appended.
fn case(name: &str, frames: u32, rest: &str) -> (PathBuf, PathBuf) {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("frames_cli").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create the case folder");
    for frame in 1..=frames {
        std::fs::copy(assets().join("box.vdb"), dir.join(format!("box_{frame:04}.vdb"))).expect("copy a frame");
    }
    for file in ["floor.gltf", "floor.bin"] {
        std::fs::copy(assets().join(file), dir.join(file)).expect("copy an asset");
    }
    let text = format!(
        r#"[film]
width  = 8
height = 6
spp    = 1

{CAMERA}

[environment]
radiance = [0.9, 0.8, 0.6]

[[volumes]]
file          = "box_####.vdb"
density_scale = 3.0
albedo        = [0.5, 0.5, 0.5]

[[meshes]]
file = "floor.gltf"

{rest}
"#
    );
    let scene = dir.join("scene.toml");
    std::fs::write(&scene, text).expect("write the scene");
    (dir, scene)
}

/// The frames' statistics lines of a run's stderr.
fn frame_lines(err: &str) -> Vec<&str> {
    err.lines()
        .filter(|l| l.starts_with("brume: frame ") && l.contains("Msamples/s"))
        .collect()
}

#[test]
fn frames_render_in_turn_with_one_line_each_and_a_total() {
    let (dir, scene) = case("sequence", 3, "[animation]\nframe = 1");
    let out = run(&["render", s(&scene), "--frames", "1-3", "-o", s(&dir.join("out_####.exr"))]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{err}");
    for frame in 1..=3 {
        assert!(
            dir.join(format!("out_{frame:04}.exr")).is_file(),
            "frame {frame} not written: {err}"
        );
    }
    let lines = frame_lines(&err);
    assert_eq!(lines.len(), 3, "{err}");
    for (line, frame) in lines.iter().zip(1..) {
        assert!(line.starts_with(&format!("brume: frame {frame}: ")), "{line}");
    }
    // The floor and its BVH are built once: frames 2 and 3 reuse them.
    assert!(
        !lines[0].contains("meshes reused") && lines[1].contains("meshes reused") && lines[2].contains("meshes reused"),
        "{err}"
    );
    assert!(err.contains("brume: frames 1-3: 3 rendered, 0 failed"), "{err}");
    // A static scene's line has no motion-blur counters.
    assert!(lines.iter().all(|l| !l.contains("motion blur")), "{err}");
}

#[test]
fn one_frame_from_the_command_line_wins() {
    let (dir, scene) = case("one_frame", 3, "[animation]\nframe = 1");
    let out = run(&["render", s(&scene), "--frame", "2", "-o", s(&dir.join("f_##.exr"))]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(dir.join("f_02.exr").is_file());
    // Without -o a frame from the command line names its own output.
    let out = run(&["render", s(&scene), "--frame", "3"]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    assert!(dir.join("scene_0003.exr").is_file());
}

#[test]
fn a_missing_frame_stops_the_sequence_naming_the_frame() {
    let (dir, scene) = case("missing", 3, "");
    let out = run(&["render", s(&scene), "--frames", "2-5", "-o", s(&dir.join("out_####.exr"))]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    for part in ["frame 4", "box_0004.vdb", "volumes[0].file", "frames present: 1-3"] {
        assert!(err.contains(part), "expected {part:?} in: {err}");
    }
    assert!(dir.join("out_0003.exr").is_file() && !dir.join("out_0005.exr").exists(), "{err}");
    assert_eq!(frame_lines(&err).len(), 2, "{err}");
}

#[test]
fn keep_going_renders_every_frame_and_reports_the_failed_ones() {
    let (dir, scene) = case("keep_going", 3, "");
    std::fs::remove_file(dir.join("box_0002.vdb")).expect("remove frame 2");
    let out = run(&[
        "render",
        s(&scene),
        "--frames",
        "1-5",
        "--keep-going",
        "-o",
        s(&dir.join("out_####.exr")),
    ]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(dir.join("out_0001.exr").is_file() && dir.join("out_0003.exr").is_file(), "{err}");
    assert!(err.contains("frames 1-5: 2 rendered, 3 failed"), "{err}");
    assert!(err.contains("3 of 5 frames failed: 2, 4, 5"), "{err}");
    assert!(err.contains("frame 2:") && err.contains("frames present: 1, 3"), "{err}");
}

#[test]
fn bad_patterns_and_outputs_are_refused() {
    let (dir, scene) = case("bad", 2, "");
    // -o without a run in a sequence.
    let out = run(&["render", s(&scene), "--frames", "1-2", "-o", s(&dir.join("out.exr"))]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("-o") && err.contains("#") && !err.contains("Msamples/s"), "{err}");
    // Two runs in -o.
    let out = run(&["render", s(&scene), "--frame", "1", "-o", s(&dir.join("o_##_##.exr"))]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("-o") && err.contains("one run"), "{err}");
    // Two runs in a mesh path, named by its key.
    let text = std::fs::read_to_string(&scene).expect("read").replace("floor.gltf", "fl##r#.gltf");
    std::fs::write(&scene, text).expect("write");
    let out = run(&["render", s(&scene), "--frame", "1", "-o", s(&dir.join("o.exr"))]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("meshes[0].file") && err.contains("has 2"), "{err}");
    // A film.output without a run: the second frame would replace the first.
    let (dir, scene) = case("film_output", 2, "");
    let text = std::fs::read_to_string(&scene)
        .expect("read")
        .replace("spp    = 1", "spp    = 1\noutput = \"same.exr\"");
    std::fs::write(&scene, text).expect("write");
    let out = run(&["render", s(&scene), "--frames", "1-2"]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("frame 2 would replace the output of frame 1"), "{err}");
    assert!(dir.join("same.exr").is_file());
    // Flags: a bad range, --keep-going alone, both --frame and --frames.
    for args in [
        vec!["--frames", "5-2"],
        vec!["--frames", "x"],
        vec!["--keep-going"],
        vec!["--frame", "1", "--frames", "1-2"],
    ] {
        let mut all = vec!["render", s(&scene)];
        all.extend(args.iter().copied());
        let out = run(&all);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {}", stderr(&out));
    }
}
