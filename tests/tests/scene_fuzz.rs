//! brume-scene never panics on garbage: random strings and mutations of the shared scenes,
//! in TOML and JSON, either load or fail with an error naming the file.

// In a test a panic is how a failure is reported.
#![allow(clippy::panic)]

use std::path::{Path, PathBuf};

use brume_scene::{SceneFormat, parse_scene_str};

fn shared(relative: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared").join(relative)
}

/// xorshift64*: deterministic, so a failure reproduces.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        if n == 0 { 0 } else { (self.next_u64() % n as u64) as usize }
    }
}

/// Fragments that make syntactically interesting mutations more likely than random bytes.
const FRAGMENTS: &[&str] = &[
    "[",
    "]",
    "{",
    "}",
    "=",
    ",",
    "\"",
    "'",
    ".",
    "-",
    "+",
    "e",
    "E",
    "0",
    "1",
    "9",
    "\n",
    " ",
    "#",
    "nan",
    "inf",
    "-inf",
    "1e400",
    "-1",
    "0.0",
    "true",
    "null",
    "[[lights]]",
    "[[volumes]]",
    "[film]",
    "kind",
    "\"point\"",
    "[]",
    "{}",
    "\\u0000",
    "\u{0}",
    "é",
    "\u{feff}",
    "99999999999999999999",
    "[0.0, 0.0, 0.0]",
    "\"../assets/box.vdb\"",
    ":",
    "0x10",
    "1979-05-27",
    "'''",
];

fn mutate(rng: &mut Rng, text: &str) -> String {
    let mut chars: Vec<char> = text.chars().collect();
    for _ in 0..1 + rng.below(4) {
        let at = rng.below(chars.len() + 1);
        match rng.below(5) {
            0 => {
                let end = (at + 1 + rng.below(12)).min(chars.len());
                chars.drain(at.min(end)..end);
            }
            1 | 2 => {
                let fragment = FRAGMENTS[rng.below(FRAGMENTS.len())];
                chars.splice(at..at, fragment.chars());
            }
            3 => {
                if at < chars.len() {
                    chars[at] = char::from_u32((rng.next_u64() % 0x80) as u32).unwrap_or('?');
                }
            }
            _ => chars.truncate(at),
        }
    }
    chars.into_iter().collect()
}

fn garbage(rng: &mut Rng) -> String {
    (0..rng.below(80))
        .map(|_| {
            if rng.below(3) == 0 {
                FRAGMENTS[rng.below(FRAGMENTS.len())].to_owned()
            } else {
                char::from_u32(rng.below(0x250) as u32).unwrap_or(' ').to_string()
            }
        })
        .collect()
}

/// Parses `text`; an error must name the file. A panic fails the test with the input.
fn check(text: &str, format: SceneFormat, path: &Path) {
    let outcome = std::panic::catch_unwind(|| parse_scene_str(text, format, path));
    match outcome {
        Err(_) => panic!("parse_scene_str panicked on {format:?} input:\n{text:?}"),
        Ok(Err(error)) => {
            let message = error.to_string();
            assert!(message.contains("fuzz."), "error without the file name: {message}");
        }
        Ok(Ok(_)) => {}
    }
}

#[test]
fn mutated_and_random_inputs_never_panic() {
    let toml_path = shared("scenes/fuzz.toml");
    let json_path = shared("scenes/fuzz.json");
    let mut rng = Rng(0x00c0_ffee_1234_5678);
    let mut n_inputs = 0;
    for name in ["box_absorb", "cloud_sky", "cloud_sun"] {
        let toml_text = std::fs::read_to_string(shared(&format!("scenes/{name}.toml"))).unwrap_or_else(|e| panic!("{e}"));
        let value: toml::Value = toml::from_str(&toml_text).unwrap_or_else(|e| panic!("{e}"));
        let json_text = serde_json::to_string_pretty(&value).unwrap_or_else(|e| panic!("{e}"));
        for _ in 0..150 {
            check(&mutate(&mut rng, &toml_text), SceneFormat::Toml, &toml_path);
            check(&mutate(&mut rng, &json_text), SceneFormat::Json, &json_path);
            n_inputs += 2;
        }
    }
    for _ in 0..200 {
        let text = garbage(&mut rng);
        check(&text, SceneFormat::Toml, &toml_path);
        check(&text, SceneFormat::Json, &json_path);
        n_inputs += 2;
    }
    assert!(n_inputs >= 1000);
}
