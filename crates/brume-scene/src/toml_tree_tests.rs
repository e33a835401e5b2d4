//! The fast TOML reader against the toml crate: every scene of the repository and of
//! ../shared, the TOML examples of the docs, documents that exercise each of the toml
//! crate's table rules, hostile documents, and random documents. A document is read the
//! same way when the scene reading (`parse_toml`: the fast reader, then the toml crate for
//! what it leaves) gives what the toml crate alone gave before (its untracked pass, then its
//! tracked pass for the error): the same raw scene, or the same error (message, key path,
//! line, column).

use std::path::{Path, PathBuf};

use serde::Deserialize as _;

use super::from_str;
use crate::error::SceneError;
use crate::load::parse_toml_reference;
use crate::raw::{MapOnly, RawScene};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Scene reading before the fast reader (load.rs at 79aaca4): the toml crate untracked, then
/// tracked for the error.
fn toml_crate_reading(text: &str, path: &Path) -> Result<RawScene, SceneError> {
    if let Some(scene) = parse_toml_reference(text) {
        return Ok(scene);
    }
    let deserializer = toml::Deserializer::parse(text).map_err(|error| crate::load::toml_error(text, path, String::new(), &error))?;
    serde_path_to_error::deserialize(deserializer)
        .map(|scene: MapOnly<RawScene>| scene.0)
        .map_err(|error| crate::load::toml_error(text, path, error.path().to_string(), error.inner()))
}

/// Asserts that `text` reads the same way as before; returns whether it is a valid scene
/// schema and whether the fast reader took it.
fn assert_same_reading(text: &str, what: &str) -> (bool, bool) {
    let path = Path::new("/scenes/case.toml");
    let now = crate::load::parse_toml(text, path);
    let before = toml_crate_reading(text, path);
    assert_eq!(format!("{now:?}"), format!("{before:?}"), "{what} reads differently:\n{text}");
    let fast = from_str::<MapOnly<RawScene>>(text).map(|scene| scene.0);
    if let Some(fast) = &fast {
        assert_eq!(
            format!("{:?}", Some(fast)),
            format!("{:?}", before.as_ref().ok()),
            "{what}:\n{text}"
        );
    }
    (before.is_ok(), fast.is_some())
}

/// The toml crate's value of `text` and the fast reader's, as a generic `toml::Value`: the
/// reader must accept exactly the documents the toml crate accepts (none of these has a
/// datetime or a table of more than 64 keys), with the same values.
fn assert_same_value(text: &str) -> bool {
    let reference = toml::Table::deserialize(match toml::Deserializer::parse(text) {
        Ok(deserializer) => deserializer,
        Err(_) => {
            assert!(
                from_str::<toml::Table>(text).is_none(),
                "accepted, but the toml crate refuses it:\n{text}"
            );
            return false;
        }
    })
    .ok();
    let fast = from_str::<toml::Table>(text);
    assert_eq!(format!("{fast:?}"), format!("{reference:?}"), "the readers disagree on:\n{text}");
    fast.is_some()
}

fn toml_files(dir: &Path, found: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.is_dir() {
            toml_files(&path, found);
        } else if path.extension().is_some_and(|extension| extension == "toml") {
            found.push(path);
        }
    }
}

#[test]
fn every_scene_of_the_repository_and_shared_reads_as_with_the_toml_crate() {
    let root = workspace();
    let mut files = Vec::new();
    for dir in ["scenes", "tools/blender/addon/scenes", "../shared/scenes"] {
        toml_files(&root.join(dir), &mut files);
    }
    assert!(files.len() >= 20, "scenes found: {files:?}");
    let mut shared = 0;
    for file in &files {
        let text = std::fs::read_to_string(file).expect("a scene file");
        let (valid, fast) = assert_same_reading(&text, &file.display().to_string());
        assert!(valid && fast, "{} is a valid scene read by the fast reader", file.display());
        assert!(assert_same_value(&text));
        shared += usize::from(file.to_string_lossy().contains("shared"));
    }
    assert!(shared >= 3, "the shared scenes were read: {files:?}");
}

#[test]
fn the_toml_examples_of_the_docs_read_as_with_the_toml_crate() {
    let mut blocks = 0;
    for doc in ["docs/scene-format.md", "../shared/SCENE_FORMAT.md", "README.md"] {
        let Ok(text) = std::fs::read_to_string(workspace().join(doc)) else {
            continue;
        };
        for block in text.split("```toml\n").skip(1) {
            let block = block.split("```").next().unwrap_or_default();
            assert_same_reading(block, doc);
            assert_same_value(block);
            blocks += 1;
        }
    }
    assert!(blocks >= 8, "TOML blocks found in the docs: {blocks}");
}

/// Documents that exercise each rule of the toml crate's tables (`document.rs`,
/// `inline_table.rs`): (document, accepted by the toml crate).
const RULES: &[(&str, bool)] = &[
    ("a = 1\nb = 'x'\nc = \"y\\n\"", true),
    ("a = 1\na = 2", false),
    ("a = 1\n\"a\" = 2", false),
    ("[t]\n[t]", false),
    ("[t.u]\n[t]\nx = 1", true),
    ("[t]\nx = 1\n[t.u]\ny = 2", true),
    ("[t]\nu.x = 1\n[t.u]", false),
    ("[t.u.v]\n[t]\nu.w = 1", true),
    ("[t.u.v]\n[t]\nu.w = 1\n[t.u]", false),
    ("[t.u]\n[t]\nu.x = 1", false),
    ("a.b = 1\na.c = 2", true),
    ("a.b = 1\na = 2", false),
    ("a = 2\na.b = 1", false),
    ("a = {}\na.b = 1", false),
    ("a = {b = 1}\n[a.c]", false),
    ("a = {b = 1}\n[a]", false),
    ("a = [1]\n[[a]]", false),
    ("a = [{b = 1}]\n[[a]]", false),
    ("a = [1]\n[a.b]", false),
    ("[[a]]\nx = 1\n[[a]]\nx = 2\n[a.b]\ny = 3\n[[a.c]]\n[[a]]", true),
    ("[a]\n[[a]]", false),
    ("[[a]]\n[a]", false),
    ("[[a.b]]\n[a]\nc = 1", true),
    ("[[a.b]]\n[a]\nb = 1", false),
    ("[a]\nb.c = 1\n[[a.b]]", false),
    ("t = {a.b = 1, a.c = 2}", true),
    ("t = {a.b = 1, a = 2}", false),
    ("t = {a = {b = 1}, a.c = 2}", false),
    ("t = {a.b = 1, a.b.c = 2}", false),
    ("t = {a = 1, a = 1}", false),
    ("t = {a.b.c = 1, a.b.d = [1, {e = 2}]}", true),
    ("x.y.z = 1\n[x]", false),
    ("x.y.z = 1\n[x.y]", false),
    ("x.y.z = 1\n[x.w]", true),
    ("[x]\n[x.y]\n[x.y.z]\n[x.w]\nv.u = 1", true),
    ("[\"a.b\"]\nc = 1\n[a]\nb = 2", true),
    ("'a b' = 1\n\"\\u00e9\" = 2\n\"\" = 3", true),
    ("a = [[1, 2], [3.5, 'x'], [], [{}]]", true),
    ("a = 0x10\nb = 0o17\nc = 0b101\nd = +7\ne = -0\nf = 1_000", true),
    ("a = 9223372036854775807\nb = -9223372036854775808", true),
    ("a = 9223372036854775808", false),
    ("a = 1e400", false),
    ("a = -1e400", false),
    (
        "a = inf\nb = -inf\nc = +inf\nd = nan\ne = -nan\nf = -0.0\ng = 1e-400\nh = 6.02e+23",
        true,
    ),
    ("a = 1.\nb = 2", false),
    ("a = 01", false),
    ("a = 1__0", false),
    ("a = \"\"\"\nmulti\\\n  line\"\"\"\nb = '''\nraw\\n'''", true),
    ("a = \"\\q\"", false),
    ("a = \"\\e\\x41\"", true),
    ("a = 'x' # comment\n# only a comment\n\n\t b = 2 ", true),
    ("a = 1 b = 2", false),
    ("a = {x = 1,}", true),
    ("a = {\n x = 1,\n y = 2\n}", true),
    ("[a]]", false),
    ("[]", false),
    ("a =", false),
    ("= 1", false),
    ("a = true\nb = false\nc = True", false),
    ("\u{feff}a = 1", true),
    ("a = \"\u{0}\"", false),
    ("a = 1 # \u{7f}", false),
    ("a = 1\r\nb = 2\r\n", true),
    ("a = 1\rb = 2", false),
    ("[a.b]\n[a.b.c]\n[a]\nd.e = 1\n[a.d.f]", true),
    ("[[a]]\n[[a.b]]\nc = 1\n[[a]]\n[[a.b]]\nc = 2\n[a.b.d]", true),
];

#[test]
fn the_table_rules_of_the_toml_crate_are_kept() {
    for &(text, accepted) in RULES {
        assert_eq!(assert_same_value(text), accepted, "{text}");
        assert_same_reading(text, "a rule document");
    }
    // The nesting limit and the comment and newline checks at their boundaries, accepted or
    // refused as by the toml crate.
    let mut accepted = 0;
    for depth in [79, 80, 81, 82] {
        let keys = vec!["k"; depth].join(".");
        for text in [
            format!("a = {}1{}", "[".repeat(depth), "]".repeat(depth)),
            format!("a = {}{}", "{b = ".repeat(depth).trim_end_matches("b = "), "}".repeat(depth)),
            format!("{keys} = 1"),
            format!("[{keys}]"),
            format!("[[{keys}]]"),
            format!("t = {{ {keys} = 1 }}"),
        ] {
            accepted += usize::from(assert_same_value(&text));
        }
    }
    assert!(accepted > 0, "some documents at the limit are accepted");
    for comment in ["\t tab", "\u{1}", "\u{7f}", "\u{80}", "é", "\r"] {
        assert_same_value(&format!("a = 1 # {comment}\nb = 2"));
    }
    // A datetime is left to the toml crate (no scene key takes one).
    assert!(from_str::<toml::Table>("a = 1979-05-27").is_none());
    assert!(toml::from_str::<toml::Table>("a = 1979-05-27").is_ok());
}

/// A scene of `volumes` instances of one volume, as `benches/src/bin/instances.rs` writes.
fn instances(volumes: usize) -> String {
    let mut text = String::from(
        "version = 2\n[film]\nwidth = 96\nheight = 64\nspp = 8\nseed = 17\n[camera]\nposition = [0.0, 4.0, 18.0]\nlook_at = [0.0, 2.0, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 45.0\n",
    );
    for i in 0..volumes {
        let x = i as f64 * 0.37 - 1.0;
        text += &format!(
            "[[volumes]]\nfile = \"/assets/cloud.vdb\"\ndensity_scale = 20.0\nalbedo = [0.9, 0.9, 0.9]\ntransform = {{ matrix = [{:e}, 0e0, -1.25e-1, {x:e}, 0e0, 1e0, 0e0, 2.5e0, 1.25e-1, 0e0, {:e}, -3e0, 0e0, 0e0, 0e0, 1e0] }}\n",
            0.1 + x * x,
            1.0 / (1.0 + x * x)
        );
    }
    text
}

#[test]
fn hostile_documents_are_refused_as_before() {
    let valid_scene = instances(3);
    assert_eq!(assert_same_reading(&valid_scene, "instances"), (true, true));
    let cases: Vec<(String, &str, bool)> = vec![
        (format!("{valid_scene}[film]\nwidth = 5\n"), "a table defined twice", false),
        (valid_scene.replacen("spp = 8\n", "spp = 8\nspp = 9\n", 1), "a duplicate key", false),
        (
            valid_scene.replacen("{ matrix", "{ matrix = [], matrix", 1),
            "a duplicate inline key",
            false,
        ),
        (
            valid_scene.replacen("seed = 17", "seed = 99999999999999999999", 1),
            "an integer beyond 64 bits",
            false,
        ),
        (
            valid_scene.replacen("seed = 17", "seed = 340282366920938463463374607431768211456", 1),
            "an integer beyond 128 bits",
            false,
        ),
        (
            valid_scene.replacen("seed = 17", "seed = 18446744073709551615", 1),
            "the largest u64",
            true,
        ),
        (valid_scene.replacen("fov_y = 45.0", "fov_y = 1e309", 1), "a float overflow", false),
        (
            valid_scene.replacen("fov_y = 45.0", &format!("fov_y = 1{}.0", "0".repeat(400)), 1),
            "a 400-digit float",
            false,
        ),
        (
            valid_scene.replacen("fov_y = 45.0", &format!("fov_y = 0.{}1", "0".repeat(400)), 1),
            "a 400-digit tiny float",
            true,
        ),
        (
            valid_scene.replacen("density_scale = 20.0", "density_scale = nan", 1),
            "nan (refused by validation, not here)",
            true,
        ),
        (
            format!("{valid_scene}[film.filter]\nkind = \"{}\"\n", "x".repeat(100_000)),
            "a 100 kB string",
            true,
        ),
        (
            format!("[film]\noutput = \"{}\\u00e9\"\n", "é".repeat(50_000)),
            "a 100 kB string with an escape",
            true,
        ),
        (
            format!("[film]\noutput = \"{}\n", "x".repeat(100_000)),
            "an unterminated 100 kB string",
            false,
        ),
        (format!("a = {}1{}", "[".repeat(79), "]".repeat(79)), "arrays 79 deep", false),
        (format!("a = {}1{}", "[".repeat(200), "]".repeat(200)), "arrays 200 deep", false),
        (
            format!("a = {}{}", "{b = ".repeat(200), "}".repeat(200)),
            "inline tables 200 deep",
            false,
        ),
        (format!("{} = 1", vec!["k"; 200].join(".")), "a dotted key of 200 parts", false),
        (format!("[{}]", vec!["k"; 200].join(".")), "a header of 200 parts", false),
        ((0..1000).map(|i| format!("k{i} = {i}\n")).collect(), "a table of 1,000 keys", false),
        (
            format!("[camera]\nposition = [{}]\n", vec!["1.0"; 100_000].join(", ")),
            "an array of 100,000 numbers for a point (refused: three numbers exactly)",
            false,
        ),
        (
            "[camera]\nposition = [0.0, 1.1, 3.3, 9.0]\n".to_owned(),
            "four numbers for a point",
            false,
        ),
        (
            "[[volumes]]\nfile = 'a.vdb'\nalbedo = [0.5, 0.5, 0.5, 0.5]\n".to_owned(),
            "four albedo numbers",
            false,
        ),
        (
            "[animation]\nshutter = [0.0, 0.5, 1.0]\n".to_owned(),
            "three numbers for a shutter interval",
            false,
        ),
        (
            "[[volumes]]\nfile = 'a.vdb'\nalbedo = [0.5, 0.5]\n".to_owned(),
            "two albedo numbers",
            false,
        ),
        ("[[volumes]]\nfile = 1979-05-27\n".to_owned(), "a datetime", false),
        ("[[volumes]]\nfile = 'a.vdb'\ncolour = 1\n".to_owned(), "an unknown key", false),
        (
            "[[volumes]]\nfile = 'a.vdb'\n[volumes.transform]\nscale = [1, 2, 3]\n[volumes.transform.x]\n".to_owned(),
            "an unknown sub-table",
            false,
        ),
        ("film = [1, 2]\n".to_owned(), "an array for a table", false),
        ("[film]\nwidth = 4.5\n".to_owned(), "a fractional count", false),
        (
            "[film]\nwidth = 4.0\nheight = 0x20\nspp = 0b11\nseed = 0o17\n".to_owned(),
            "counts in every radix",
            true,
        ),
        ("[film]\nwidth = -9223372036854775808\n".to_owned(), "the smallest i64", true),
        ("[film]\nsampler = \"\\u0000\"\n".to_owned(), "an escaped NUL", true),
    ];
    for (text, what, valid) in &cases {
        let (is_valid, fast) = assert_same_reading(text, what);
        assert_eq!(is_valid, *valid, "{what}");
        // What the toml crate refuses, the fast reader leaves to it.
        assert!(is_valid || !fast, "{what}");
    }
}

#[test]
fn invalid_utf8_is_refused_when_read_as_before() {
    let dir = std::env::temp_dir().join(format!("brume-toml-tree-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a temp dir");
    let path = dir.join("bad.toml");
    std::fs::write(&path, b"[film]\noutput = \"\xff\xfe\"\n").expect("write");
    let error = crate::load::load_scene(&path).expect_err("not UTF-8");
    assert!(matches!(&error, SceneError::Read { .. }), "{error:?}");
    assert!(
        error.to_string().contains("bad.toml") && error.to_string().contains("UTF-8"),
        "{error}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// xorshift64*: deterministic, so a failure reproduces.
struct Rng(u64);

impl Rng {
    fn below(&mut self, n: usize) -> usize {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 33) as usize % n
    }
    fn pick<'a>(&mut self, items: &[&'a str]) -> &'a str {
        items[self.below(items.len())]
    }
}

/// A key of up to three parts from three names (so that tables and keys collide often).
fn random_key(rng: &mut Rng) -> String {
    let parts = 1 + rng.below(3) * rng.below(2);
    (0..parts)
        .map(|_| rng.pick(&["a", "b", "'c'", "\"a\""]))
        .collect::<Vec<_>>()
        .join(".")
}

fn random_value(rng: &mut Rng, depth: usize) -> String {
    match rng.below(if depth > 2 { 4 } else { 6 }) {
        0 => rng
            .pick(&["1", "-0", "0x1F", "1_000", "9223372036854775808", "1e400", "01"])
            .to_owned(),
        1 => rng.pick(&["1.5", "-0.0", "6.02e+23", "inf", "nan", "1e-400", "1."]).to_owned(),
        2 => rng.pick(&["'x'", "\"y\\n\"", "\"\\u00e9\"", "true", "'''z'''"]).to_owned(),
        3 => "[]".to_owned(),
        4 => {
            let items: Vec<String> = (0..rng.below(4)).map(|_| random_value(rng, depth + 1)).collect();
            format!("[{}]", items.join(", "))
        }
        _ => {
            let pairs: Vec<String> = (0..rng.below(4))
                .map(|_| format!("{} = {}", random_key(rng), random_value(rng, depth + 1)))
                .collect();
            format!("{{{}}}", pairs.join(", "))
        }
    }
}

#[test]
fn random_documents_read_as_with_the_toml_crate() {
    let mut rng = Rng(0x70_6d_1e);
    let (mut accepted, mut documents) = (0, 0);
    for _ in 0..3000 {
        let mut text = String::new();
        for _ in 0..1 + rng.below(6) {
            match rng.below(5) {
                0 => text += &format!("[{}]\n", random_key(&mut rng)),
                1 => text += &format!("[[{}]]\n", random_key(&mut rng)),
                _ => text += &format!("{} = {}\n", random_key(&mut rng), random_value(&mut rng, 0)),
            }
        }
        accepted += usize::from(assert_same_value(&text));
        documents += 1;
    }
    // Both outcomes are common: the comparison is not only of refusals.
    assert!(
        accepted > documents / 5 && accepted < documents * 4 / 5,
        "{accepted} of {documents} accepted"
    );
}

#[test]
fn mutated_scenes_read_as_before() {
    let text = std::fs::read_to_string(workspace().join("../shared/scenes/cloud_sun.toml")).expect("cloud_sun.toml");
    let fragments = [
        "[",
        "]",
        "{",
        "}",
        "=",
        ",",
        ".",
        "\"",
        "'",
        "\n",
        "#",
        "1e400",
        "[[volumes]]",
        "[film]",
        "a.b",
        "-",
        "0x",
        "é",
    ];
    let mut rng = Rng(0x5ce4e);
    let (mut valid, mut total) = (0, 0);
    for _ in 0..400 {
        let mut chars: Vec<char> = text.chars().collect();
        for _ in 0..1 + rng.below(3) {
            let at = rng.below(chars.len() + 1);
            match rng.below(3) {
                0 if at < chars.len() => {
                    chars.remove(at);
                }
                _ => {
                    let fragment = rng.pick(&fragments);
                    chars.splice(at..at, fragment.chars());
                }
            }
        }
        let mutated: String = chars.into_iter().collect();
        valid += usize::from(assert_same_reading(&mutated, "a mutated cloud_sun").0);
        total += 1;
    }
    assert!(valid > 0 && valid < total, "{valid} of {total} mutations valid");
}

#[test]
fn numbers_read_as_with_the_toml_crate() {
    // Every string of up to five of these characters as a value: the plain decimal numbers
    // read without toml_parser's decoder, and all that it must refuse or read itself.
    const ALPHABET: &[u8] = b"01.eE+-_";
    let (mut plain, mut accepted) = (0, 0);
    let mut text = Vec::new();
    for length in 1..=5u32 {
        for index in 0..ALPHABET.len().pow(length) {
            text.clear();
            let mut rest = index;
            for _ in 0..length {
                text.push(ALPHABET[rest % ALPHABET.len()]);
                rest /= ALPHABET.len();
            }
            let value = std::str::from_utf8(&text).expect("ASCII");
            plain += usize::from(super::plain_number(value).is_some());
            accepted += usize::from(assert_same_value(&format!("a = {value}")));
        }
    }
    for value in [
        "12345678901234567890",
        "-9223372036854775809",
        "1.7976931348623157e308",
        "1.8e308",
        "4.9e-324",
        "2e-324",
        "1e+0",
        "0.0e-0",
    ] {
        assert!(super::plain_number(value).is_some(), "{value}");
        accepted += usize::from(assert_same_value(&format!(
            "a = {value}\nb = [{value}, {value}]\nc = {{ d = {value} }}"
        )));
    }
    assert!(plain > 300 && accepted > plain, "{plain} plain numbers, {accepted} accepted");
}

/// The `(file, density_grid)` hints of `text`'s `[[volumes]]` tables, in the order given.
fn volume_hints(text: &str) -> Vec<(String, Option<String>)> {
    let mut hints = Vec::new();
    let table = super::from_str_with_volumes::<toml::Table>(text, &mut |hint| {
        hints.push((hint.file.to_owned(), hint.density_grid.map(str::to_owned)));
    });
    // The hints change nothing read.
    assert_eq!(table, from_str::<toml::Table>(text), "{text}");
    hints
}

#[test]
fn each_complete_volumes_table_is_hinted_once() {
    let hint = |file: &str, grid: Option<&str>| (file.to_owned(), grid.map(str::to_owned));
    // The first volume twice: from the text up to the second, then from the whole text.
    assert_eq!(volume_hints(&instances(3)), vec![hint("/assets/cloud.vdb", None); 4]);
    // Sub-tables of the last volume belong to it: the hint comes after them.
    let text = "[[volumes]]\nfile = \"a.vdb\"\n[volumes.transform]\ntranslate = [1, 2, 3]\n[volumes.phase]\nkind = \"hg\"\n\
                [[volumes]]\ndensity_grid = \"d\"\nfile = \"b\\u0062.vdb\"\n[film]\nwidth = 4\n[[volumes]]\nfile = 'c.vdb'\n";
    let text = &format!("{text}# {}\n", "-".repeat(100));
    assert_eq!(
        volume_hints(text),
        vec![
            hint("a.vdb", None),
            hint("a.vdb", None),
            hint("bb.vdb", Some("d")),
            hint("c.vdb", None)
        ]
    );
    // The prefix read ahead ends at the first header outside the first volume, and only
    // when it is at most half the text.
    let prefix = super::first_volume_prefix(text).expect("a prefix");
    assert!(prefix.ends_with("kind = \"hg\"\n") && prefix.len() < text.len() / 2, "{prefix}");
    assert_eq!(super::first_volume_prefix(&instances(3)), Some(instances(1).as_str()));
    for text in [
        "[[volumes]]\nfile = \"a.vdb\"\n",
        "[[volumes]]\nfile = \"a.vdb\"\n[film]\n",
        "[film]\nwidth = 4\n",
    ] {
        assert_eq!(super::first_volume_prefix(text), None, "{text}");
    }
    let long = format!(
        "[[volumes]]\nfile = \"a.vdb\"\nx = \"{}\"\n[[volumes]]\n{}",
        "x".repeat(70_000),
        " ".repeat(80_000)
    );
    assert_eq!(super::first_volume_prefix(&long), None);
    // No hint for a volume with a shader (its grids are the shader's), without a string
    // `file` or with a `density_grid` that is not a string, nor for other tables.
    for text in [
        "[[volumes]]\nfile = \"a.vdb\"\nshader = { kind = \"principled\" }\n",
        "[[volumes]]\nfile = \"a.vdb\"\n[volumes.shader]\nkind = \"principled\"\n[film]\nwidth = 4\n[lights]\nx = 1\n[camera]\ny = 2\n",
        "[[volumes]]\nfile = 3\n",
        "[[volumes]]\nfile = [\"a.vdb\"]\n",
        "[[volumes]]\nfile = \"a.vdb\"\ndensity_grid = 1\n",
        "[[volumes]]\ndensity_scale = 1.0\n",
        "[volumes]\nfile = \"a.vdb\"\n",
        "volumes = [{ file = \"a.vdb\" }]\n",
        "[[lights]]\nfile = \"a.vdb\"\n",
        "[[scene.volumes]]\nfile = \"a.vdb\"\n",
    ] {
        assert_eq!(volume_hints(text), vec![], "{text}");
    }
    // A document refused before its last volume is complete: no hint for it (the first
    // one was given when complete, from the prefix and from the whole text).
    let hints = RefusedHints::of("[[volumes]]\nfile = \"a.vdb\"\n[[volumes]]\nfile = \"b.vdb\"\nfile = \"c.vdb\"\n");
    assert_eq!(hints, vec!["a.vdb".to_owned(); 2]);
    let hints = RefusedHints::of("[[volumes]]\nfile = \"a.vdb\"\nx = [\n");
    assert!(hints.is_empty());
}

/// The files hinted while reading a document the fast reader refuses.
struct RefusedHints;

impl RefusedHints {
    fn of(text: &str) -> Vec<String> {
        let mut files = Vec::new();
        let table = super::from_str_with_volumes::<toml::Table>(text, &mut |hint| files.push(hint.file.to_owned()));
        assert!(table.is_none() && toml::from_str::<toml::Table>(text).is_err(), "{text}");
        files
    }
}
