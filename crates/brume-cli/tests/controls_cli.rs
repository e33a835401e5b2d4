//! Render controls (issue 15) end to end through the `brume` binary: one render interrupted
//! again and again (SIGINT and SIGKILL at pseudo-random points, resumed each time) gives the
//! bits of an uninterrupted one and leaves no temporary file; `--stats-json` reports the
//! spp reached, the time of each pass and an adaptive render's spp distribution.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{BRUME, pixels, run, s, stderr};

/// A fresh folder holding box.vdb and a scene: the box scattering under a sun and a sky.
fn case(name: &str, width: u32, height: u32, spp: u32, density: f64) -> (PathBuf, PathBuf) {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("controls").join(name);
    let scene = common::box_scene(&dir, width, height, spp, 11, density, "");
    (dir, scene)
}

fn ok(out: &Output) {
    assert!(out.status.success(), "brume failed: {}", stderr(out));
}

fn json(out: &Output) -> serde_json::Value {
    ok(out);
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("--stats-json: {e}: {}", String::from_utf8_lossy(&out.stdout)))
}

/// Files in `dir` that are not the scene's, the renders' or the checkpoint's.
fn leftovers(dir: &Path) -> Vec<String> {
    let keep = ["scene.toml", "box.vdb", "whole.exr", "out.exr"];
    std::fs::read_dir(dir)
        .expect("list")
        .filter_map(Result::ok)
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !keep.contains(&n.as_str()))
        .collect()
}

/// One render, interrupted up to eight times: each leg (the first render, then `--resume`)
/// gets SIGINT or SIGKILL (from a fixed-seed generator) a pseudo-random 0-40 ms after it
/// saved a checkpoint, so it has work to lose; the leg after the eighth runs to the end. The
/// image is the uninterrupted render's bit for bit, the checkpoint is gone and no temporary
/// file is left. At least two SIGINTs and two SIGKILLs must have hit a running leg.
#[test]
fn render_interrupted_again_and_again_resumes_to_the_same_bits() {
    let (dir, scene) = case("interrupted", 48, 36, 256, 6.0);
    let whole = dir.join("whole.exr");
    ok(&run(&["render", s(&scene), "-o", s(&whole), "--variance", "--threads", "1"]));
    let out = dir.join("out.exr");
    let ck = dir.join("ck.bpart");
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let (mut ints, mut kills) = (0, 0);
    let mut finished = false;
    for leg in 0..9 {
        let mut cmd = Command::new(BRUME);
        if leg == 0 {
            cmd.args(["render", s(&scene), "-o", s(&out), "--variance", "--checkpoint", s(&ck)]);
        } else {
            assert!(ck.exists(), "leg {leg}: no checkpoint to resume");
            cmd.args(["render", "--resume", s(&ck)]);
        }
        let mut child = cmd
            .args(["--threads", "1", "--checkpoint-every", "0.03"])
            .stderr(Stdio::piped())
            .spawn()
            .expect("start brume");
        if leg == 8 {
            let output = child.wait_with_output().expect("wait");
            assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
            finished = true;
            break;
        }
        // Wait (bounded) for the leg's first checkpoint, then a random 0-40 ms.
        let started = Instant::now();
        let before = std::fs::metadata(&ck).and_then(|m| m.modified()).ok();
        while std::fs::metadata(&ck).and_then(|m| m.modified()).ok() == before && started.elapsed() < Duration::from_secs(20) {
            if child.try_wait().ok().flatten().is_some() {
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        std::thread::sleep(Duration::from_millis(next() % 40));
        let signal = if next() % 2 == 0 { "INT" } else { "KILL" };
        let _ = Command::new("kill").args([format!("-{signal}"), child.id().to_string()]).status();
        let output = child.wait_with_output().expect("wait");
        let message = String::from_utf8_lossy(&output.stderr).into_owned();
        eprintln!("leg {leg}: -{signal}: {:?} {message}", output.status);
        if output.status.success() {
            // Finished before its signal: the render is over.
            finished = true;
            break;
        }
        if !ck.exists() && signal == "KILL" {
            // Killed on its way out: the render wrote its image and then removed its
            // checkpoint (in that order, so nothing is lost); the image is checked below.
            assert!(out.exists(), "leg {leg}: the checkpoint is gone and there is no image: {message}");
            finished = true;
            break;
        }
        if signal == "INT" {
            assert_eq!(output.status.code(), Some(130), "{message}");
            assert!(message.contains("--resume"), "{message}");
            ints += 1;
        } else {
            assert_eq!(output.status.code(), None, "{message}");
            kills += 1;
        }
        assert!(ck.exists(), "leg {leg}: the checkpoint is gone");
    }
    assert!(finished, "the last leg did not finish");
    assert!(
        ints >= 2 && kills >= 2,
        "{ints} SIGINT, {kills} SIGKILL hit a running render: make it longer"
    );
    assert_eq!(pixels(&whole), pixels(&out), "the resumed image differs from the uninterrupted one");
    assert!(!ck.exists(), "the finished render left its checkpoint");
    assert_eq!(leftovers(&dir), Vec::<String>::new(), "files left behind");
}

/// `--stats-json` of a pass-wise render (a checkpointed one: passes of 1, 2, 4, 1 samples to
/// 8 spp; a time-limited one), of a progressive one and of an adaptive one.
#[test]
fn stats_json_reports_spp_reached_passes_and_the_adaptive_distribution() {
    let (dir, scene) = case("stats", 12, 8, 8, 3.0);
    let out = dir.join("out.exr");
    let ck = dir.join("ck.bpart");
    let j = json(&run(&["render", s(&scene), "-o", s(&out), "--checkpoint", s(&ck), "--stats-json"]));
    assert_eq!(j["spp_reached"], 8, "{j}");
    let passes = j["pass_seconds"].as_array().expect("pass_seconds");
    assert_eq!(passes.len(), 4, "passes of 1, 2, 4, 1 samples: {j}");
    assert!(passes.iter().all(|t| t.as_f64().is_some_and(|t| t >= 0.0)), "{j}");
    let sum: f64 = passes.iter().filter_map(serde_json::Value::as_f64).sum();
    assert!(sum <= j["render_seconds"].as_f64().expect("render_seconds") + 1e-6, "{j}");

    let limited = json(&run(&[
        "render",
        s(&scene),
        "-o",
        s(&out),
        "--spp",
        "100000",
        "--time-limit",
        "0.3",
        "--stats-json",
    ]));
    let reached = limited["spp_reached"].as_u64().expect("spp_reached");
    let provenance = brume_exr::read_exr_provenance(&out).expect("read").expect("provenance");
    assert_eq!(u64::from(provenance.spp), reached, "{limited}");
    let n = limited["pass_seconds"].as_array().expect("pass_seconds").len() as u64;
    // Pass k renders at most 2^k samples: n passes reach at most 2^n - 1.
    assert!(n >= 1 && reached < (1u64 << n.min(63)), "{n} passes, {reached} spp: {limited}");

    let progressive = json(&run(&[
        "render",
        s(&scene),
        "-o",
        s(&out),
        "--spp",
        "8",
        "--progressive-every",
        "0.001",
        "--stats-json",
    ]));
    assert_eq!(progressive["spp_reached"], 8, "{progressive}");
    assert!(!progressive["snapshot_seconds"].as_array().expect("snapshot_seconds").is_empty());

    let adaptive = json(&run(&[
        "render",
        s(&scene),
        "-o",
        s(&out),
        "--spp",
        "64",
        "--min-spp",
        "4",
        "--noise-threshold",
        "0.05",
        "--stats-json",
    ]));
    let a = &adaptive["adaptive_spp"];
    let (min, mean, max) = (
        a["min"].as_u64().expect("min"),
        a["mean"].as_f64().expect("mean"),
        a["max"].as_u64().expect("max"),
    );
    assert!(4 <= min && min as f64 <= mean && mean <= max as f64 && max <= 64, "{adaptive}");
    assert!(min < max, "a box under a sun has noisier blocks than others: {adaptive}");
    let image = brume_exr::read_exr(&out).expect("read");
    let map = image.channel("spp.Y").expect("spp.Y");
    let total: f64 = map.iter().map(|&v| f64::from(v)).sum();
    assert_eq!(a["image_samples"].as_f64(), Some(total), "{adaptive}");
    assert_eq!(a["pilot_samples"], 12 * 8 * 4, "{adaptive}");
    assert!((mean - total / 96.0).abs() < 1e-9, "{adaptive}");
}
