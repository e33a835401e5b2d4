//! Split renders, merges, checkpoints and time limits, end to end through the `brume`
//! binary: a render split over uneven sample ranges or over regions merges to the bits of one
//! render; `brume merge` refuses every mismatch, overlap and gap, naming it, and damaged or
//! foreign partial files; a render killed with SIGINT or SIGKILL and resumed gives the bits of
//! an uninterrupted one and leaves no temporary file; a time-limited render equals a
//! fixed-spp render of the spp its header records.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;
use common::{BRUME, run, s, stderr};

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes/assets")
}

/// A fresh folder holding box.vdb and a scene: the box scattering (albedo 0.8) under a sun
/// and a sky, `width` x `height` at `spp`, density scale `density`.
fn case(name: &str, width: u32, height: u32, spp: u32, density: f64) -> (PathBuf, PathBuf) {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("farm").join(name);
    let scene = common::box_scene(&dir, width, height, spp, 7, density, "anisotropy    = 0.3\n");
    (dir, scene)
}

fn ok(out: &Output) {
    assert!(out.status.success(), "brume failed: {}", stderr(out));
}

/// The image's channels, as bits (so NaN compares, and -0 differs from 0).
fn pixels(path: &Path) -> Vec<(String, Vec<u32>)> {
    let image = brume_exr::read_exr(path).expect("read the EXR");
    image
        .channels
        .iter()
        .map(|c| (c.name.clone(), c.data.iter().map(|v| v.to_bits()).collect()))
        .collect()
}

fn assert_same_image(a: &Path, b: &Path) {
    let (pa, pb) = (pixels(a), pixels(b));
    assert_eq!(pa.len(), pb.len(), "channels of {} and {}", a.display(), b.display());
    for ((na, da), (nb, db)) in pa.iter().zip(&pb) {
        assert_eq!(na, nb);
        let differ = da.iter().zip(db).filter(|(x, y)| x != y).count();
        assert_eq!(
            differ,
            0,
            "{differ} samples of channel {na} differ between {} and {}",
            a.display(),
            b.display()
        );
    }
}

/// The message of a refused merge (exit 1), checked to hold every one of `parts`.
fn refused(out: &Output, parts: &[&str]) {
    let message = stderr(out);
    assert_eq!(out.status.code(), Some(1), "{message}");
    for part in parts {
        assert!(message.contains(part), "expected {part:?} in: {message}");
    }
}

fn render_partial(scene: &Path, out: &Path, extra: &[&str]) {
    let mut args = vec!["render", s(scene), "-o", s(out), "--variance"];
    args.extend_from_slice(extra);
    ok(&run(&args));
}

#[test]
fn sample_splits_at_uneven_boundaries_merge_bit_identically() {
    let (dir, scene) = case("samples", 12, 9, 13, 3.0);
    let whole = dir.join("whole.exr");
    ok(&run(&["render", s(&scene), "-o", s(&whole), "--variance"]));
    let mut parts = Vec::new();
    for (k, range) in ["0..1", "1..6", "6..7", "7..13"].iter().enumerate() {
        let p = dir.join(format!("p{k}.bpart"));
        render_partial(&scene, &p, &["--samples", range]);
        parts.push(p);
    }
    let merged = dir.join("merged.exr");
    // Any order.
    ok(&run(&[
        "merge",
        s(&parts[2]),
        s(&parts[0]),
        s(&parts[3]),
        s(&parts[1]),
        "-o",
        s(&merged),
        "--variance",
    ]));
    assert_same_image(&whole, &merged);
    // Another split of the same samples.
    let mut other = Vec::new();
    for (k, range) in ["0..9", "9..13"].iter().enumerate() {
        let p = dir.join(format!("q{k}.bpart"));
        render_partial(&scene, &p, &["--samples", range, "--threads", "1"]);
        other.push(p);
    }
    let merged2 = dir.join("merged2.exr");
    ok(&run(&["merge", s(&other[0]), s(&other[1]), "-o", s(&merged2), "--variance"]));
    assert_same_image(&whole, &merged2);
    let provenance = brume_exr::read_exr_provenance(&merged2)
        .expect("read")
        .expect("provenance attributes");
    assert_eq!((provenance.spp, provenance.seed), (13, 7));
}

#[test]
fn region_splits_and_mixed_splits_merge_bit_identically() {
    let (dir, scene) = case("regions", 13, 10, 6, 3.0);
    let whole = dir.join("whole.exr");
    ok(&run(&["render", s(&scene), "-o", s(&whole), "--variance"]));
    let jobs: [&[&str]; 4] = [
        &["--region", "0,0,5,10"],
        &["--region", "5,0,13,3"],
        &["--region", "5,3,13,10", "--samples", "0..2"],
        &["--region", "5,3,13,10", "--samples", "2..6"],
    ];
    let mut parts = Vec::new();
    for (k, job) in jobs.iter().enumerate() {
        let p = dir.join(format!("r{k}.bpart"));
        render_partial(&scene, &p, job);
        parts.push(p);
    }
    let merged = dir.join("merged.exr");
    let mut args = vec!["merge"];
    args.extend(parts.iter().map(|p| s(p)));
    args.extend(["-o", s(&merged), "--variance"]);
    ok(&run(&args));
    assert_same_image(&whole, &merged);

    // A gap: the last piece left out, named by its samples and pixels.
    let out = run(&["merge", s(&parts[0]), s(&parts[1]), s(&parts[2]), "-o", s(&dir.join("gap.exr"))]);
    refused(&out, &["samples 2..6 of pixels 5,3..13,10", "no partial"]);
    // A region missing altogether.
    let out = run(&["merge", s(&parts[0]), s(&parts[2]), s(&parts[3]), "-o", s(&dir.join("gap.exr"))]);
    refused(&out, &["samples 0..6 of pixels 5,0..13,3", "no partial"]);
    // Overlapping regions.
    let extra = dir.join("overlap.bpart");
    render_partial(&scene, &extra, &["--region", "4,0,6,2"]);
    let overlap_out = dir.join("overlap.exr");
    let mut args = vec!["merge"];
    args.extend(parts.iter().map(|p| s(p)));
    args.extend([s(&extra), "-o", s(&overlap_out)]);
    refused(&run(&args), &["overlap", "r0.bpart", "overlap.bpart", "pixels 4,0..5,2"]);
    assert!(!dir.join("gap.exr").exists() && !dir.join("overlap.exr").exists());
}

#[test]
fn merge_refuses_mismatches_and_damaged_files() {
    let (dir, scene) = case("refusals", 8, 6, 4, 3.0);
    let a = dir.join("a.bpart");
    let b = dir.join("b.bpart");
    render_partial(&scene, &a, &["--samples", "0..2"]);
    render_partial(&scene, &b, &["--samples", "2..4"]);
    let merged = dir.join("merged.exr");
    std::fs::write(&merged, b"an older file").expect("write");
    let unchanged = || {
        assert_eq!(
            std::fs::read(&merged).expect("read"),
            b"an older file",
            "a refused merge wrote its output"
        )
    };

    // Overlapping sample ranges.
    let c = dir.join("c.bpart");
    render_partial(&scene, &c, &["--samples", "1..4"]);
    refused(
        &run(&["merge", s(&a), s(&c), "-o", s(&merged)]),
        &["a.bpart and", "c.bpart overlap", "samples 1..2"],
    );
    // Missing samples.
    refused(&run(&["merge", s(&a), "-o", s(&merged)]), &["samples 2..4", "no partial", "4 spp"]);
    // Another seed.
    let seed = dir.join("seed.bpart");
    render_partial(&scene, &seed, &["--samples", "2..4", "--seed", "8"]);
    refused(
        &run(&["merge", s(&a), s(&seed), "-o", s(&merged)]),
        &["seed.bpart and", "a.bpart", "different seeds (8 and 7)"],
    );
    // Another total spp.
    let spp = dir.join("spp.bpart");
    render_partial(&scene, &spp, &["--samples", "2..4", "--spp", "5"]);
    refused(
        &run(&["merge", s(&a), s(&spp), "-o", s(&merged)]),
        &["different total spp (5 and 4)"],
    );
    // Another scene (a different density in a copy of the folder).
    let (_, other_scene) = case("refusals_other", 8, 6, 4, 2.0);
    let other = dir.join("other.bpart");
    render_partial(&other_scene, &other, &["--samples", "2..4"]);
    refused(
        &run(&["merge", s(&a), s(&other), "-o", s(&merged)]),
        &["other.bpart and", "different scenes"],
    );

    let bytes = std::fs::read(&b).expect("read");
    // Truncated.
    let truncated = dir.join("truncated.bpart");
    std::fs::write(&truncated, &bytes[..bytes.len() - 9]).expect("write");
    refused(
        &run(&["merge", s(&a), s(&truncated), "-o", s(&merged)]),
        &["truncated.bpart", "truncated"],
    );
    // One byte changed in the sums.
    let corrupted = dir.join("corrupted.bpart");
    let mut flipped = bytes.clone();
    let k = bytes.len() - 20;
    flipped[k] ^= 0x10;
    std::fs::write(&corrupted, &flipped).expect("write");
    refused(
        &run(&["merge", s(&a), s(&corrupted), "-o", s(&merged)]),
        &["corrupted.bpart", "checksum"],
    );
    // Not a partial file.
    refused(
        &run(&["merge", s(&a), s(&scene), "-o", s(&merged)]),
        &["scene.toml", "not a Brume partial file"],
    );
    // Another build: the header's build id changed, the checksum made right again.
    let foreign = dir.join("foreign.bpart");
    std::fs::write(&foreign, with_header(&bytes, |h| h["build_id"] = "0.0.0-deadbeef".into())).expect("write");
    refused(
        &run(&["merge", s(&a), s(&foreign), "-o", s(&merged)]),
        &["foreign.bpart", "another build", "0.0.0-deadbeef"],
    );
    // A header that lies about the region: refused before the sums are decoded.
    let lying = dir.join("lying.bpart");
    std::fs::write(&lying, with_header(&bytes, |h| h["region"] = serde_json::json!([0, 0, 8, 5]))).expect("write");
    refused(
        &run(&["merge", s(&a), s(&lying), "-o", s(&merged)]),
        &["lying.bpart", "corrupted", "for 40 pixels"],
    );
    unchanged();
    // And the good pair still merges over the older file.
    ok(&run(&["merge", s(&a), s(&b), "-o", s(&merged)]));
    assert!(pixels(&merged).len() == 4);
}

/// `bytes` of a partial file with its JSON header edited and the checksum recomputed.
fn with_header(bytes: &[u8], edit: impl Fn(&mut serde_json::Value)) -> Vec<u8> {
    let len = u32::from_le_bytes(bytes[12..16].try_into().expect("4 bytes")) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[16..16 + len]).expect("the header is JSON");
    edit(&mut header);
    let json = serde_json::to_vec(&header).expect("encode");
    let mut out = bytes[..12].to_vec();
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(&bytes[16 + len..bytes.len() - 4]);
    let crc = crc32fast::hash(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// Files in `dir` whose names end in `.tmp`.
fn temporaries(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .expect("list")
        .filter_map(Result::ok)
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect()
}

#[test]
fn killed_and_resumed_renders_are_bit_identical() {
    // About a second of rendering on one thread: long enough to be killed mid-way.
    let (dir, scene) = case("resume", 32, 24, 96, 6.0);
    let whole = dir.join("whole.exr");
    ok(&run(&["render", s(&scene), "-o", s(&whole), "--variance", "--threads", "1"]));
    let out = dir.join("out.exr");
    let ck = dir.join("ck.bpart");
    // Delays (ms) before the signal; the checks hold whether the signal came early, late
    // or after the render finished.
    let cases: [(&str, u64); 6] = [("INT", 30), ("INT", 300), ("KILL", 50), ("INT", 700), ("KILL", 400), ("KILL", 900)];
    for (signal, delay) in cases {
        let _ = std::fs::remove_file(&out);
        let _ = std::fs::remove_file(&ck);
        let mut child = Command::new(BRUME)
            .args([
                "render",
                s(&scene),
                "-o",
                s(&out),
                "--variance",
                "--threads",
                "1",
                "--checkpoint",
                s(&ck),
                "--checkpoint-every",
                "0.05",
            ])
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("start brume");
        std::thread::sleep(std::time::Duration::from_millis(delay));
        let status = Command::new("kill")
            .args([format!("-{signal}"), child.id().to_string()])
            .status()
            .expect("kill");
        assert!(status.success() || child.try_wait().ok().flatten().is_some());
        let output = child.wait_with_output().expect("wait");
        let message = String::from_utf8_lossy(&output.stderr).into_owned();
        eprintln!("-{signal} after {delay} ms: {:?}\n{message}", output.status);
        if output.status.success() {
            // Finished before the signal: no checkpoint left behind.
            assert!(!ck.exists(), "the finished render left its checkpoint");
        } else if output.status.code() == Some(130) {
            // A first SIGINT once the handlers were up: saved, with the command to go on.
            assert!(message.contains("--resume"), "{message}");
            assert!(ck.exists(), "SIGINT did not save the checkpoint");
        } else {
            // SIGKILL, or SIGINT while the scene was still loading: the default action.
            assert_eq!(output.status.code(), None, "{message}");
        }
        if ck.exists() {
            ok(&run(&["render", "--resume", s(&ck), "--threads", "2"]));
        } else if !out.exists() {
            // Killed before the first checkpoint: start again.
            ok(&run(&["render", s(&scene), "-o", s(&out), "--variance", "--checkpoint", s(&ck)]));
        }
        assert_same_image(&whole, &out);
        assert!(!ck.exists(), "the finished render left its checkpoint");
        assert_eq!(temporaries(&dir), Vec::<String>::new(), "temporary files left");
    }
}

#[test]
fn resume_refuses_another_scene_and_damaged_checkpoints() {
    let (dir, scene) = case("resume_refusals", 8, 6, 4, 3.0);
    // A finished partial is no checkpoint.
    let part = dir.join("part.bpart");
    render_partial(&scene, &part, &["--samples", "0..2"]);
    refused(&run(&["render", "--resume", s(&part)]), &["part.bpart", "not a checkpoint"]);
    // A checkpoint (forged from the partial) of a scene that changed since.
    let bytes = std::fs::read(&part).expect("read");
    let ck = dir.join("ck.bpart");
    let forged = with_header(&bytes, |h| {
        h["samples"] = serde_json::json!([0, 4]);
        h["resume"] = serde_json::json!({"output": dir.join("out.exr"), "preview": null, "exposure": 0.0, "variance": false, "checkpoint_every": 60.0});
    });
    std::fs::write(&ck, &forged).expect("write");
    std::fs::write(
        &scene,
        std::fs::read_to_string(&scene)
            .expect("read")
            .replace("density_scale = 3", "density_scale = 4"),
    )
    .expect("write");
    refused(&run(&["render", "--resume", s(&ck)]), &["ck.bpart", "another scene"]);
    let mut damaged = forged.clone();
    let k = damaged.len() / 2;
    damaged[k] ^= 1;
    std::fs::write(&ck, &damaged).expect("write");
    refused(&run(&["render", "--resume", s(&ck)]), &["ck.bpart", "corrupted"]);
    refused(&run(&["render", "--resume", s(&ck), "--spp", "9"]), &["--resume", "--spp"]);
}

#[test]
fn time_limited_render_equals_the_fixed_spp_render_it_reached() {
    let (dir, scene) = case("time_limit", 16, 12, 100_000, 3.0);
    let limited = dir.join("limited.exr");
    ok(&run(&["render", s(&scene), "-o", s(&limited), "--variance", "--time-limit", "0.5"]));
    let provenance = brume_exr::read_exr_provenance(&limited)
        .expect("read")
        .expect("provenance attributes");
    assert!(provenance.spp >= 1 && provenance.spp < 100_000, "{provenance:?}");
    assert_eq!(provenance.seed, 7);
    assert!(provenance.scene.ends_with("scene.toml"), "{provenance:?}");
    assert_eq!(provenance.version, env!("CARGO_PKG_VERSION"));
    let fixed = dir.join("fixed.exr");
    let spp = provenance.spp.to_string();
    ok(&run(&["render", s(&scene), "-o", s(&fixed), "--variance", "--spp", &spp]));
    assert_same_image(&limited, &fixed);
    let fixed_provenance = brume_exr::read_exr_provenance(&fixed)
        .expect("read")
        .expect("provenance attributes");
    assert_eq!(fixed_provenance.spp, provenance.spp);
}

/// Every AOV: a sphere light beside the box gives depth, emission and (on its far side
/// from the box) transmittance 1, the box albedo and transmittance below 1.
const ALL_AOVS: &str = "depth,normal,albedo,transmittance,emission,variance";

fn with_sphere_light(scene: &Path) {
    let text = std::fs::read_to_string(scene).expect("read the scene");
    let light = "\n[[lights]]\nkind     = \"sphere\"\nposition = [-0.9, 0.5, 0.0]\nradius   = 0.35\nradiance = [2.0, 1.5, 1.0]\n";
    std::fs::write(scene, format!("{text}{light}")).expect("write the scene");
}

/// The channel names of an EXR.
fn channel_names(path: &Path) -> Vec<String> {
    pixels(path).into_iter().map(|(n, _)| n).collect()
}

#[test]
fn aov_layers_of_sample_and_region_splits_merge_bit_identically() {
    let (dir, scene) = case("aovs", 12, 9, 11, 3.0);
    with_sphere_light(&scene);
    let whole = dir.join("whole.exr");
    ok(&run(&["render", s(&scene), "-o", s(&whole), "--aovs", ALL_AOVS]));
    let names = channel_names(&whole);
    for layer in ["depth.Z", "normal.X", "albedo.G", "transmittance.B", "emission.R", "variance.R"] {
        assert!(names.iter().any(|n| n == layer), "{layer} missing from {names:?}");
    }
    // The layers hold something: finite and infinite depths, emission where the light is.
    let image = brume_exr::read_exr(&whole).expect("read");
    let plane = |name: &str| &image.channels.iter().find(|c| c.name == name).expect("channel").data;
    assert!(plane("depth.Z").iter().any(|z| z.is_finite()) && plane("depth.Z").iter().any(|z| z.is_infinite()));
    assert!(plane("emission.R").iter().any(|&e| e > 0.0));
    assert!(plane("albedo.R").iter().any(|&a| a > 0.0));

    // Samples at uneven boundaries, then regions mixed with samples, merged in any order.
    let splits: [&[&[&str]]; 2] = [
        &[&["--samples", "0..1"], &["--samples", "1..6"], &["--samples", "6..11"]],
        &[
            &["--region", "0,0,5,9"],
            &["--region", "5,0,12,4", "--samples", "0..3"],
            &["--region", "5,0,12,4", "--samples", "3..11"],
            &["--region", "5,4,12,9"],
        ],
    ];
    for (n, jobs) in splits.iter().enumerate() {
        let mut args = vec!["merge".to_owned()];
        for (k, job) in jobs.iter().enumerate().rev() {
            let p = dir.join(format!("s{n}_{k}.bpart"));
            let mut render = vec!["render", s(&scene), "-o", s(&p), "--aovs", ALL_AOVS];
            render.extend_from_slice(job);
            ok(&run(&render));
            args.push(s(&p).to_owned());
        }
        let merged = dir.join(format!("merged{n}.exr"));
        args.extend(["-o".to_owned(), s(&merged).to_owned()]);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        ok(&run(&args));
        assert_same_image(&whole, &merged);
    }

    // A checkpointed render and a resumed one write the same layers.
    let checkpointed = dir.join("checkpointed.exr");
    let ck = dir.join("ck.bpart");
    ok(&run(&[
        "render",
        s(&scene),
        "-o",
        s(&checkpointed),
        "--aovs",
        ALL_AOVS,
        "--checkpoint",
        s(&ck),
    ]));
    assert_same_image(&whole, &checkpointed);
}

#[test]
fn merge_refuses_partials_with_different_aov_lists() {
    let (dir, scene) = case("aov_refusals", 8, 6, 4, 3.0);
    let a = dir.join("a.bpart");
    let b = dir.join("b.bpart");
    let c = dir.join("c.bpart");
    render_partial(&scene, &a, &["--samples", "0..2", "--aovs", "depth,albedo"]);
    render_partial(&scene, &b, &["--samples", "2..4"]);
    render_partial(&scene, &c, &["--samples", "2..4", "--aovs", "depth"]);
    let merged = dir.join("merged.exr");
    refused(
        &run(&["merge", s(&a), s(&b), "-o", s(&merged)]),
        &["b.bpart and", "a.bpart", "different AOV lists (none and depth,albedo)"],
    );
    refused(
        &run(&["merge", s(&c), s(&a), "-o", s(&merged)]),
        &["a.bpart and", "c.bpart", "different AOV lists (depth,albedo and depth)"],
    );
    assert!(!merged.exists(), "a refused merge wrote its output");
    // A header whose AOV list names an unknown AOV is refused, naming it.
    let bytes = std::fs::read(&a).expect("read");
    let lying = dir.join("lying.bpart");
    std::fs::write(&lying, with_header(&bytes, |h| h["aovs"] = serde_json::json!(["depth", "glow"]))).expect("write");
    refused(
        &run(&["merge", s(&lying), "-o", s(&merged)]),
        &["lying.bpart", "unknown AOV", "glow"],
    );
    // A header claiming fewer AOVs than its sums hold: the payload's size gives it away.
    let fewer = dir.join("fewer.bpart");
    std::fs::write(&fewer, with_header(&bytes, |h| h["aovs"] = serde_json::json!(["depth"]))).expect("write");
    refused(&run(&["merge", s(&fewer), s(&c), "-o", s(&merged)]), &["fewer.bpart", "corrupted"]);
    // Adaptive sampling does not split.
    let out = run(&[
        "render",
        s(&scene),
        "-o",
        s(&dir.join("adaptive.bpart")),
        "--samples",
        "0..2",
        "--noise-threshold",
        "0.1",
        "--min-spp",
        "2",
    ]);
    refused(&out, &["--noise-threshold", "--samples"]);
}

/// Runs `tools/slurm/brume-slurm ARGS`, echoing it.
fn brume_slurm(args: &[&str]) -> Output {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tools/slurm/brume-slurm");
    let out = Command::new("python3").arg(&script).args(args).output().expect("run brume-slurm");
    eprintln!(
        "$ brume-slurm {}\n{}{}",
        args.join(" "),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Polls `brume-slurm status JOB` (at most `polls` times, a second apart) until `done`
/// holds for its output (text, exit status); returns the last output.
fn wait_for(job: &str, polls: u32, done: impl Fn(&str, Option<i32>) -> bool) -> Output {
    let mut last = brume_slurm(&["status", job]);
    for _ in 0..polls {
        if done(&String::from_utf8_lossy(&last.stdout), last.status.code()) {
            return last;
        }
        std::thread::sleep(std::time::Duration::from_secs(1));
        last = brume_slurm(&["status", job]);
    }
    panic!(
        "job {job} did not get there in {polls} polls:\n{}",
        String::from_utf8_lossy(&last.stdout)
    );
}

/// The Slurm tier (`BRUME_SLURM_TESTS=1`, after `tools/slurm/setup-single-node.sh`): a
/// 3-frame job of 4 sample-range tasks a frame, whose frame 3 fails at first (its volume file
/// is missing), is retried by job id once the file is there; every merged frame is
/// bit-identical to a local single-process render.
#[test]
fn slurm_tier_three_frames_of_four_tasks_merge_bit_identically() {
    if std::env::var_os("BRUME_SLURM_TESTS").is_none() {
        eprintln!("skipped: the Slurm tier runs with BRUME_SLURM_TESTS=1 (after tools/slurm/setup-single-node.sh)");
        return;
    }
    let (dir, scene) = case("slurm", 16, 12, 10, 3.0);
    // A frame pattern: frames 1 and 3 hold the box, frame 2 the cloud; frame 3's file
    // comes only after the first submission has failed.
    let text = std::fs::read_to_string(&scene)
        .expect("read")
        .replace("\"box.vdb\"", "\"box_####.vdb\"");
    std::fs::write(&scene, text).expect("write");
    std::fs::copy(dir.join("box.vdb"), dir.join("box_0001.vdb")).expect("copy");
    std::fs::copy(assets().join("cloud.vdb"), dir.join("box_0002.vdb")).expect("copy");
    let jobdir = dir.join("job");
    let out = brume_slurm(&[
        "submit",
        s(&scene),
        "--frames",
        "1-3",
        "--tasks-per-frame",
        "4",
        "--brume",
        BRUME,
        "--jobdir",
        s(&jobdir),
    ]);
    assert!(out.status.success(), "submit failed");
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(jobdir.join("state.json")).expect("state.json")).expect("JSON");
    let array = state["arrays"][0]["job"].as_str().expect("the array job id").to_owned();
    let tasks = state["tasks"].as_array().expect("tasks");
    assert_eq!(tasks.len(), 12);
    let ranges: Vec<String> = tasks
        .iter()
        .take(4)
        .map(|t| format!("{}..{}", t["samples"][0], t["samples"][1]))
        .collect();
    assert_eq!(ranges, ["0..2", "2..5", "5..7", "7..10"]);

    // Frames 1 and 2 merge; frame 3's tasks fail and its merge waits.
    let settled = |text: &str, _: Option<i32>| {
        let tasks: Vec<&str> = text.lines().filter(|l| l.starts_with("task ")).collect();
        tasks.len() == 12
            && tasks.iter().all(|l| l.contains("COMPLETED") || l.contains("FAILED"))
            && text.lines().filter(|l| l.starts_with("merge") && l.contains("COMPLETED")).count() == 2
    };
    let status = wait_for(&array, 600, settled);
    let text = String::from_utf8_lossy(&status.stdout).into_owned();
    assert_eq!(status.status.code(), Some(2), "{text}");
    assert_eq!(text.matches("frame 0003 samples").count(), 4, "{text}");
    for line in text.lines().filter(|l| l.starts_with("task")) {
        let want = if line.contains("frame 0003") { "FAILED" } else { "COMPLETED" };
        assert!(line.contains(want), "expected {want}: {line}");
    }
    let log = std::fs::read_to_string(jobdir.join("logs/task_8.log")).expect("task 8's log");
    assert!(log.contains("box_0003.vdb"), "the failed task's log names the missing file: {log}");

    // Fixed: the file is there; retry by the array's job id.
    std::fs::copy(dir.join("box.vdb"), dir.join("box_0003.vdb")).expect("copy");
    let out = brume_slurm(&["retry", &array]);
    assert!(out.status.success(), "retry failed");
    assert!(String::from_utf8_lossy(&out.stdout).contains("resubmitted 4 tasks and 1 merges"));
    let status = wait_for(&array, 600, |_, code| code == Some(0));
    let text = String::from_utf8_lossy(&status.stdout).into_owned();
    assert!(text.contains("tasks: 12 COMPLETED"), "{text}");

    for frame in ["1", "2", "3"] {
        let local = dir.join(format!("local_{frame}.exr"));
        ok(&run(&["render", s(&scene), "--frame", frame, "-o", s(&local)]));
        let merged = jobdir.join(format!("frames/scene_{:04}.exr", frame.parse::<u32>().expect("frame")));
        assert_same_image(&local, &merged);
    }
    // Frames 1 and 3 (the same volume) agree, frame 2 (another one) does not.
    assert_eq!(pixels(&dir.join("local_1.exr")), pixels(&dir.join("local_3.exr")));
    assert_ne!(pixels(&dir.join("local_1.exr")), pixels(&dir.join("local_2.exr")));
}
