//! The output policy and the render command's argument checks, end to end through the
//! `brume` binary: outputs that would replace an input, a device, a FIFO or a link; wrong
//! extensions; folders that do not exist (refused before rendering, an existing output left
//! as it was); a scene's `film.output` leaving its folder; flags out of range; a film over
//! the memory budget. Every case runs in its own generated folder (an 8x6 render of
//! box.vdb, 2 spp) and checks that every input is byte-identical afterwards.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;
use common::{CAMERA, pixels, run, s, stderr};

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes/assets")
}

/// A fresh folder for one test, holding a copy of box.vdb (and the floor glTF with its
/// buffer when `gltf`).
fn case(name: &str, gltf: bool) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("output_policy").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create the case folder");
    let mut files = vec!["box.vdb"];
    if gltf {
        files.extend(["floor.gltf", "floor.bin"]);
    }
    for file in files {
        std::fs::copy(assets().join(file), dir.join(file)).expect("copy an asset");
    }
    dir
}

/// Writes `dir/scene.toml`: box.vdb as an absorber before an environment, 8x6 at 2 spp;
/// `film` is added to `[film]`, `rest` at the end.
fn scene(dir: &Path, film: &str, rest: &str) -> PathBuf {
    let text = format!(
        r#"[film]
width  = 8
height = 6
spp    = 2
{film}

{CAMERA}

[environment]
radiance = [0.9, 0.8, 0.6]

[[volumes]]
file          = "box.vdb"
density_scale = 3.0
albedo        = [0.0, 0.0, 0.0]
transform     = {{ scale = 0.9, rotate_y = 30.0 }}
{rest}
"#
    );
    let path = dir.join("scene.toml");
    std::fs::write(&path, text).expect("write the scene");
    path
}

const FLOOR: &str = r#"
[[meshes]]
file = "floor.gltf"
"#;

/// The bytes of every regular file in `dir` now.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut files: Vec<(PathBuf, Vec<u8>)> = std::fs::read_dir(dir)
        .expect("list the case folder")
        .filter_map(Result::ok)
        .map(|entry| entry.path())
        .filter(|path| std::fs::symlink_metadata(path).is_ok_and(|m| m.is_file()))
        .map(|path| {
            let bytes = std::fs::read(&path).expect("read an input");
            (path, bytes)
        })
        .collect();
    files.sort();
    files
}

fn assert_unchanged(before: &[(PathBuf, Vec<u8>)]) {
    for (path, bytes) in before {
        let now = std::fs::read(path);
        assert!(
            now.as_ref().is_ok_and(|now| now == bytes),
            "{} changed ({:?} bytes now)",
            path.display(),
            now.as_ref().map(Vec::len)
        );
    }
}

/// A refused run: exit 1, nothing rendered, the message holding every one of `parts`.
fn assert_refused(out: &Output, parts: &[&str]) {
    let message = stderr(out);
    assert_eq!(out.status.code(), Some(1), "{message}");
    assert!(!message.contains("Msamples/s"), "the render ran: {message}");
    for part in parts {
        assert!(message.contains(part), "expected {part:?} in: {message}");
    }
}

#[test]
fn o_at_the_scene_itself_is_refused() {
    let dir = case("o_scene", false);
    let scene = scene(&dir, "", "");
    let before = snapshot(&dir);
    let out = run(&["render", s(&scene), "-o", s(&scene)]);
    assert_refused(&out, &["-o", "scene.toml", "input"]);
    // The same file by another spelling.
    std::fs::create_dir(dir.join("x")).expect("mkdir");
    let out = run(&["render", s(&scene), "-o", s(&dir.join("x/../scene.toml"))]);
    assert_refused(&out, &["input"]);
    assert_unchanged(&before);
}

#[test]
fn o_at_a_vdb_the_scene_reads_is_refused() {
    let dir = case("o_vdb", false);
    let scene = scene(&dir, "", "");
    let before = snapshot(&dir);
    let out = run(&["render", s(&scene), "-o", s(&dir.join("box.vdb"))]);
    assert_refused(&out, &["box.vdb", "input"]);
    assert_unchanged(&before);
}

#[test]
fn o_at_a_hard_link_to_the_scene_is_refused() {
    let dir = case("o_hard_link", false);
    let scene = scene(&dir, "", "");
    // Named .exr, in another folder: only the file identity (device and inode) gives it away.
    std::fs::create_dir(dir.join("elsewhere")).expect("mkdir");
    let link = dir.join("elsewhere/render.exr");
    std::fs::hard_link(&scene, &link).expect("hard link");
    let before = snapshot(&dir);
    let out = run(&["render", s(&scene), "-o", s(&link)]);
    assert_refused(&out, &["render.exr", "input", "scene.toml"]);
    assert_unchanged(&before);
    assert_eq!(std::fs::read(&link).ok(), std::fs::read(&scene).ok());
}

#[test]
fn outputs_at_a_gltf_buffer_the_scene_reads_are_refused() {
    let dir = case("o_gltf_bin", true);
    let scene = scene(&dir, "", FLOOR);
    let bin = dir.join("floor.bin");
    // Named for their formats, the buffer's hard links pass every check but the inputs
    // read while building the scene (the glTF's buffers are known only then).
    let (as_exr, as_png) = (dir.join("buffer.exr"), dir.join("buffer.png"));
    std::fs::hard_link(&bin, &as_exr).expect("hard link");
    std::fs::hard_link(&bin, &as_png).expect("hard link");
    let before = snapshot(&dir);
    let out = run(&["render", s(&scene), "-o", s(&bin)]);
    assert_refused(&out, &["-o", "floor.bin"]);
    let out = run(&["render", s(&scene), "-o", s(&as_exr)]);
    assert_refused(&out, &["-o", "buffer.exr", "input", "floor.bin"]);
    let ok = dir.join("ok.exr");
    let out = run(&["render", s(&scene), "-o", s(&ok), "--preview", s(&as_png)]);
    assert_refused(&out, &["--preview", "buffer.png", "input", "floor.bin"]);
    assert!(!ok.exists(), "the EXR was written before the preview was refused");
    assert_unchanged(&before);
    // The scene itself renders (the buffer really is read).
    let out = run(&["render", s(&scene), "-o", s(&ok)]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_unchanged(&before);
}

#[test]
fn film_output_at_the_scene_itself_is_refused() {
    let dir = case("film_output_scene", false);
    let scene = scene(&dir, r#"output = "scene.toml""#, "");
    let before = snapshot(&dir);
    let out = run(&["render", s(&scene)]);
    assert_refused(&out, &["scene.toml: film.output", "input"]);
    assert_unchanged(&before);
}

#[test]
fn film_output_outside_the_scene_folder_needs_the_flag() {
    let dir = case("film_output_outside", false);
    let other = dir.join("other");
    std::fs::create_dir(&other).expect("mkdir");
    let target = other.join("out.exr");
    // The scene is in dir/sub; dir/other is outside its folder.
    let scene = scene_in_sub(&dir, &format!("output = {:?}", s(&target)));
    let before = [snapshot(&dir), snapshot(&dir.join("sub"))].concat();
    let out = run(&["render", s(&scene)]);
    assert_refused(&out, &["sub/scene.toml", "film.output", "--allow-output-outside", "out.exr"]);
    assert_eq!(
        std::fs::read_dir(&other).map(Iterator::count).ok(),
        Some(0),
        "nothing created outside"
    );

    let out = run(&["render", s(&scene), "--allow-output-outside"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(brume_exr::read_exr(&target).is_ok_and(|image| (image.width, image.height) == (8, 6)));
    // -o is the user's own choice: no flag needed.
    let chosen = other.join("chosen.exr");
    let out = run(&["render", s(&scene), "-o", s(&chosen)]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(chosen.is_file());
    assert_unchanged(&before);

    // `..` leaving the folder is the same case; `..` that stays inside is not.
    let scene = scene_in_sub(&dir, r#"output = "../escape.exr""#);
    let out = run(&["render", s(&scene)]);
    assert_refused(&out, &["film.output", "--allow-output-outside"]);
    assert!(!dir.join("escape.exr").exists());
    std::fs::create_dir(dir.join("sub/deeper")).expect("mkdir");
    let scene = scene_in_sub(&dir, r#"output = "deeper/../inside.exr""#);
    let out = run(&["render", s(&scene)]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(dir.join("sub/inside.exr").is_file());
    assert_unchanged(&before[..1]);
}

/// `dir/sub/scene.toml`, reading `../box.vdb`.
fn scene_in_sub(dir: &Path, film: &str) -> PathBuf {
    let sub = dir.join("sub");
    std::fs::create_dir_all(&sub).expect("mkdir");
    let text = std::fs::read_to_string(scene(&sub, film, "")).expect("read");
    let path = sub.join("scene.toml");
    std::fs::write(&path, text.replace(r#""box.vdb""#, r#""../box.vdb""#)).expect("write");
    path
}

#[cfg(unix)]
#[test]
fn o_through_a_symlink_writes_its_target() {
    let dir = case("o_symlink", false);
    let scene = scene(&dir, "", "");
    let real = dir.join("real.exr");
    std::fs::write(&real, b"old").expect("write");
    let link = dir.join("link.exr");
    std::os::unix::fs::symlink(&real, &link).expect("symlink");
    let inputs: Vec<_> = snapshot(&dir).into_iter().filter(|(p, _)| p != &real).collect();
    let out = run(&["render", s(&scene), "-o", s(&link)]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        std::fs::symlink_metadata(&link).is_ok_and(|m| m.file_type().is_symlink()),
        "the link stays a link"
    );
    assert!(brume_exr::read_exr(&real).is_ok_and(|image| (image.width, image.height) == (8, 6)));
    // A dangling link is an error that says so.
    let dangling = dir.join("dangling.exr");
    std::os::unix::fs::symlink(dir.join("nowhere.exr"), &dangling).expect("symlink");
    let out = run(&["render", s(&scene), "-o", s(&dangling)]);
    assert_refused(&out, &["dangling", "nowhere.exr"]);
    assert!(!dir.join("nowhere.exr").exists());
    assert_unchanged(&inputs);
}

#[cfg(unix)]
#[test]
fn a_fifo_as_o_is_refused_and_kept() {
    use std::os::unix::fs::FileTypeExt as _;
    let dir = case("o_fifo", false);
    let scene = scene(&dir, "", "");
    let fifo = dir.join("pipe.exr");
    let made = Command::new("mkfifo").arg(&fifo).status().expect("run mkfifo");
    assert!(made.success());
    let before = snapshot(&dir);
    let out = run(&["render", s(&scene), "-o", s(&fifo)]);
    assert_refused(&out, &["pipe.exr", "FIFO", "not a regular file"]);
    assert!(
        std::fs::symlink_metadata(&fifo).is_ok_and(|m| m.file_type().is_fifo()),
        "the FIFO was replaced"
    );
    assert_unchanged(&before);
}

#[cfg(unix)]
#[test]
fn dev_null_as_o_is_refused_and_stays_a_device() {
    use std::os::unix::fs::FileTypeExt as _;
    let is_char_device = || std::fs::metadata("/dev/null").is_ok_and(|m| m.file_type().is_char_device());
    if !is_char_device() {
        eprintln!("skipped: /dev/null is not a character device here");
        return;
    }
    let dir = case("o_dev_null", false);
    let scene = scene(&dir, "", "");
    let before = snapshot(&dir);
    let out = run(&["render", s(&scene), "-o", "/dev/null"]);
    assert_refused(&out, &["/dev/null", "character device"]);
    // As root the old code replaced the device with a regular file; without root the
    // rename would fail anyway, and the refusal is the same.
    assert!(is_char_device(), "/dev/null is no longer a character device");
    assert_unchanged(&before);
}

#[test]
fn an_extension_that_contradicts_the_format_is_refused() {
    let dir = case("o_extension", false);
    let scene = scene(&dir, "", "");
    let before = snapshot(&dir);
    let png = dir.join("x.png");
    let out = run(&["render", s(&scene), "-o", s(&png)]);
    assert_refused(&out, &["x.png", ".exr"]);
    assert!(!png.exists());
    let out = run(&["render", s(&scene), "-o", s(&dir.join("a.exr")), "--preview", s(&dir.join("p.exr"))]);
    assert_refused(&out, &["--preview", "p.exr", ".png"]);
    let out = run(&["render", s(&scene), "-o", s(&dir.join("noext"))]);
    assert_refused(&out, &["noext", "no extension"]);
    // Any letter case.
    let out = run(&["render", s(&scene), "-o", s(&dir.join("UPPER.EXR"))]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_unchanged(&before);
}

#[test]
fn compare_diff_at_the_test_image_is_refused() {
    let dir = case("compare_diff", false);
    let scene = scene(&dir, "", "");
    let test = dir.join("t.exr");
    let out = run(&["render", s(&scene), "-o", s(&test)]);
    assert!(out.status.success(), "{}", stderr(&out));
    // Named .png, linked to the test image: caught by its identity.
    let alias = dir.join("t_alias.png");
    std::fs::hard_link(&test, &alias).expect("hard link");
    let before = snapshot(&dir);
    for diff in [&test, &alias] {
        let out = run(&["compare", s(&test), s(&test), "--diff", s(diff)]);
        assert_refused(&out, &["--diff", "input", "t.exr"]);
    }
    let out = run(&["compare", s(&test), s(&test), "--diff", s(&dir.join("d.exr"))]);
    assert_refused(&out, &["d.exr", ".png"]);
    assert_unchanged(&before);
}

#[test]
fn missing_output_folders_fail_before_rendering() {
    let dir = case("missing_folders", false);
    let scene = scene(&dir, "", "");
    let exr = dir.join("keep.exr");
    let out = run(&["render", s(&scene), "-o", s(&exr)]);
    assert!(out.status.success(), "{}", stderr(&out));
    let before = snapshot(&dir);
    let out = run(&["render", s(&scene), "-o", s(&dir.join("nodir/x.exr"))]);
    assert_refused(&out, &["-o", "nodir", "does not exist"]);
    let out = run(&["render", s(&scene), "-o", s(&exr), "--preview", s(&dir.join("nodir/p.png"))]);
    assert_refused(&out, &["--preview", "nodir", "does not exist"]);
    // keep.exr is byte for byte the first render's.
    assert_unchanged(&before);
    assert_eq!(
        std::fs::read_dir(&dir).map(Iterator::count).ok(),
        Some(before.len()),
        "no file left behind"
    );
}

#[test]
fn a_non_finite_exposure_is_refused() {
    let dir = case("exposure", false);
    let scene = scene(&dir, "", "");
    let before = snapshot(&dir);
    for value in ["--exposure=nan", "--exposure=inf", "--exposure=-inf"] {
        let out = run(&[
            "render",
            s(&scene),
            "-o",
            s(&dir.join("x.exr")),
            "--preview",
            s(&dir.join("x.png")),
            value,
        ]);
        assert_refused(&out, &["--exposure", "finite"]);
    }
    assert!(!dir.join("x.exr").exists());
    assert_unchanged(&before);
}

#[test]
fn max_depth_minus_one_means_what_it_means_in_the_scene() {
    let dir = case("max_depth", false);
    // A dense, white, lit box: paths scatter many times, so the depth shows in the image.
    let scattering = |depth: &str| {
        let path = scene(
            &dir,
            "",
            &format!(
                "[integrator]\nmax_depth = {depth}\n\n[[lights]]\nkind = \"directional\"\ndirection = [0.0, -1.0, -0.3]\nirradiance = [3.0, 3.0, 3.0]"
            ),
        );
        let text = std::fs::read_to_string(&path).expect("read");
        let text = text
            .replace("albedo        = [0.0, 0.0, 0.0]", "albedo        = [0.95, 0.95, 0.95]")
            .replace("density_scale = 3.0", "density_scale = 30.0");
        std::fs::write(&path, text).expect("write");
        path
    };
    let render = |scene: &Path, out: &Path, flags: &[&str]| {
        let o = run(&[&["render", s(scene), "-o", s(out)], flags].concat());
        assert!(o.status.success(), "{}", stderr(&o));
        pixels(out).expect("read the render")
    };
    let flag_scene = scattering("2");
    let before = snapshot(&dir);
    let by_flag = render(&flag_scene, &dir.join("flag.exr"), &["--max-depth", "-1"]);
    let depth_2 = render(&flag_scene, &dir.join("depth2.exr"), &[]);
    assert_unchanged(&before);
    let file_scene = scattering("-1");
    let by_file = render(&file_scene, &dir.join("file.exr"), &[]);
    assert!(by_flag == by_file, "--max-depth -1 and max_depth = -1 differ");
    assert!(by_flag != depth_2, "the depth does not show in this scene: the test proves nothing");
    for bad in ["0", "-2"] {
        let out = run(&["render", s(&file_scene), "-o", s(&dir.join("flag.exr")), "--max-depth", bad]);
        assert_refused(&out, &["--max-depth", "-1 for unlimited", bad]);
    }
    assert!(pixels(&dir.join("flag.exr")).expect("read") == by_flag);
}

#[test]
fn a_huge_thread_count_is_capped_with_a_warning() {
    let dir = case("threads", false);
    let scene = scene(&dir, "", "");
    let before = snapshot(&dir);
    let (many, one) = (dir.join("many.exr"), dir.join("one.exr"));
    let out = run(&["render", s(&scene), "-o", s(&many), "--threads", "100000000"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stderr(&out).contains("warning: --threads 100000000"), "{}", stderr(&out));
    let out = run(&["render", s(&scene), "-o", s(&one), "--threads", "1"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        pixels(&many).is_some() && pixels(&many) == pixels(&one),
        "the image depends on the thread count"
    );
    let out = run(&["render", s(&scene), "-o", s(&one), "--threads", "0"]);
    assert_refused(&out, &["--threads must be at least 1"]);
    assert_unchanged(&before);
}

#[test]
fn a_film_over_the_memory_budget_is_refused() {
    let dir = case("film_budget", false);
    let big = scene(&dir, "", "").with_file_name("big.toml");
    let text = std::fs::read_to_string(dir.join("scene.toml")).expect("read");
    std::fs::write(
        &big,
        text.replace("width  = 8", "width  = 20000").replace("height = 6", "height = 20000"),
    )
    .expect("write");
    let before = snapshot(&dir);
    let out = run(&["render", s(&big), "-o", s(&dir.join("big.exr")), "--max-memory", "1G"]);
    assert_refused(
        &out,
        &["big.toml", "20000 x 20000 film", "needs", "--max-memory allows", "1073741824 bytes"],
    );
    assert_unchanged(&before);
    // The largest film a scene may ask for is over any default budget (half of physical
    // memory): refused, not an abort.
    std::fs::write(
        &big,
        text.replace("width  = 8", "width  = 65536").replace("height = 6", "height = 65536"),
    )
    .expect("write");
    let before_default = snapshot(&dir);
    let out = run(&["render", s(&big), "-o", s(&dir.join("big.exr"))]);
    assert_refused(&out, &["65536 x 65536 film", "needs", "default --max-memory"]);
    assert!(!dir.join("big.exr").exists());
    assert_unchanged(&before_default);
}
