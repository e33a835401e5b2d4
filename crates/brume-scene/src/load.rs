//! Reading a scene file: choosing the format, parsing with key paths, then validating.

use std::path::Path;

use crate::desc::SceneDesc;
use crate::error::SceneError;
use crate::prefetch::Prefetch;
use crate::raw::{MapOnly, RawScene};
use crate::toml_tree::VolumeHint;
use crate::validate::validate_scene;
use serde::Deserialize as _;

/// The two encodings of the scene schema; both load to the same [`SceneDesc`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SceneFormat {
    /// TOML 1.0 (`.toml`).
    Toml,
    /// JSON (`.json`).
    Json,
}

impl SceneFormat {
    /// The format a file name's extension selects (`.toml` or `.json`, any letter case).
    pub fn from_path(path: &Path) -> Option<Self> {
        let extension = path.extension()?.to_str()?;
        if extension.eq_ignore_ascii_case("toml") {
            Some(Self::Toml)
        } else if extension.eq_ignore_ascii_case("json") {
            Some(Self::Json)
        } else {
            None
        }
    }
}

/// Loads, parses and validates the scene file at `path`; the format follows the
/// extension (`.toml` or `.json`). Relative paths in the scene are resolved against the
/// folder of `path`.
///
/// For a TOML scene, the density grid of each distinct VDB file its volumes name starts
/// decoding on rayon's pool while the rest of the file is read, for
/// [`crate::build::build_scene`] to take (issue 17; a scene that is refused, or never
/// built, has spent that decode for nothing).
///
/// # Errors
/// A [`SceneError`] naming the file, the key path and what was expected, for an
/// unsupported extension, an unreadable file, bad syntax, an unknown key, a wrong type, a
/// missing or unacceptable value, or a referenced file that does not exist.
pub fn load_scene(path: &Path) -> Result<SceneDesc, SceneError> {
    load_scene_frame(path, None)
}

/// [`load_scene`] at frame `frame` (the command line's `--frame`, which wins over
/// `animation.frame`): `#` frame patterns in paths are replaced by it (issue 14).
///
/// # Errors
/// As [`load_scene`]; a missing frame file is a [`SceneError::MissingFrame`].
pub fn load_scene_frame(path: &Path, frame: Option<u64>) -> Result<SceneDesc, SceneError> {
    let format = SceneFormat::from_path(path).ok_or_else(|| SceneError::UnsupportedFormat { path: path.to_path_buf() })?;
    // Metadata first: a directory, FIFO or link loop is named as such, and never opened.
    brume_vdb::input::check_regular_file(path).map_err(|problem| SceneError::NotAFile {
        path: path.to_path_buf(),
        problem,
    })?;
    let text = std::fs::read_to_string(path).map_err(|source| SceneError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_scene_str_frame(&text, format, path, frame)
}

/// Parses and validates scene text. `path_for_errors` is the file the text stands for: it
/// is named in errors, stored as [`SceneDesc::source`], and its folder is the base of the
/// scene's relative paths (whose files must exist).
///
/// # Errors
/// As [`load_scene`], except for reading the file.
pub fn parse_scene_str(text: &str, format: SceneFormat, path_for_errors: &Path) -> Result<SceneDesc, SceneError> {
    parse_scene_str_frame(text, format, path_for_errors, None)
}

/// [`parse_scene_str`] at frame `frame` (see [`load_scene_frame`]).
///
/// # Errors
/// As [`load_scene_frame`], except for reading the file.
pub fn parse_scene_str_frame(text: &str, format: SceneFormat, path_for_errors: &Path, frame: Option<u64>) -> Result<SceneDesc, SceneError> {
    let mut prefetch = Prefetch::default();
    let raw = match format {
        SceneFormat::Toml => {
            // Each volume's file is resolved as validation resolves it (a path with a frame
            // pattern is left to the build), and its density grid decoded on rayon's pool
            // while the rest of the file is read (issue 17; `crate::prefetch`).
            let base = path_for_errors.parent().unwrap_or(Path::new(""));
            parse_toml_with(text, path_for_errors, &mut |hint| {
                if !hint.file.is_empty() && !hint.file.contains('#') {
                    prefetch.hint(base, hint.file, hint.density_grid);
                }
            })?
        }
        SceneFormat::Json => parse_json(text, path_for_errors)?,
    };
    let mut desc = validate_scene(raw, path_for_errors, frame)?;
    desc.prefetch = prefetch;
    Ok(desc)
}

/// Validates a scene given as a TOML value tree (e.g. built from a Python dict by the
/// `brume` module) exactly as the text of a scene file: the same raw schema, validation
/// and messages; only the line and column of a parse error are unknown. `path_for_errors`
/// is the file the value stands for, as in [`parse_scene_str`].
///
/// # Errors
/// As [`parse_scene_str`].
pub fn parse_scene_value(value: toml::Value, path_for_errors: &Path) -> Result<SceneDesc, SceneError> {
    let raw = serde_path_to_error::deserialize(value)
        .map(|scene: MapOnly<RawScene>| scene.0)
        .map_err(|error| {
            let key = error.path().to_string();
            toml_error("", path_for_errors, key, error.inner())
        })?;
    validate_scene(raw, path_for_errors, None)
}

/// Parses TOML into the raw schema, keeping the key path and line of the first problem.
///
/// A valid file is read by [`crate::toml_tree`]: the toml crate's own lexer and parser,
/// without its spanned tree and owned tables (a 1,000-instance scene spent 63% of its
/// per-instance load building them, issue 17). A file that reader does not accept is read
/// again by the toml crate with key paths tracked, so that the error (message, key path,
/// line and column) is the toml crate's exactly. Debug builds also read every accepted file
/// through the toml crate and assert the same raw scene, so every scene a test loads checks
/// the two readers against each other.
#[cfg(test)]
pub(crate) fn parse_toml(text: &str, path: &Path) -> Result<RawScene, SceneError> {
    parse_toml_with(text, path, &mut |_| {})
}

/// [`parse_toml`], telling `volume` of each `[[volumes]]` table as soon as the fast reader
/// has read it ([`crate::toml_tree::from_str_with_volumes`]).
pub(crate) fn parse_toml_with(text: &str, path: &Path, volume: &mut dyn FnMut(VolumeHint<'_>)) -> Result<RawScene, SceneError> {
    if let Some(scene) = crate::toml_tree::from_str_with_volumes::<MapOnly<RawScene>>(text, volume) {
        debug_assert_eq!(
            format!("{:?}", parse_toml_reference(text)),
            format!("{:?}", Some(&scene.0)),
            "the fast TOML reader and the toml crate disagree on {}",
            path.display()
        );
        return Ok(scene.0);
    }
    let deserializer = toml::Deserializer::parse(text).map_err(|error| toml_error(text, path, String::new(), &error))?;
    serde_path_to_error::deserialize(deserializer)
        .map(|scene: MapOnly<RawScene>| scene.0)
        .map_err(|error| {
            let key = error.path().to_string();
            toml_error(text, path, key, error.inner())
        })
}

/// The toml crate's reading of `text` into the raw schema (its tree, then serde), without
/// key paths: what [`crate::toml_tree`] must agree with; `None` where it refuses the text.
pub(crate) fn parse_toml_reference(text: &str) -> Option<RawScene> {
    let deserializer = toml::Deserializer::parse(text).ok()?;
    MapOnly::<RawScene>::deserialize(deserializer).ok().map(|scene| scene.0)
}

/// Parses JSON into the raw schema, keeping the key path, line and column of the first
/// problem. Trailing non-whitespace after the document is an error. As in [`parse_toml`],
/// a valid file is read once without tracking key paths.
fn parse_json(text: &str, path: &Path) -> Result<RawScene, SceneError> {
    let mut deserializer = serde_json::Deserializer::from_str(text);
    if let Ok(raw) = MapOnly::<RawScene>::deserialize(&mut deserializer) {
        if deserializer.end().is_ok() {
            return Ok(raw.0);
        }
    }
    let mut deserializer = serde_json::Deserializer::from_str(text);
    // A top-level array or scalar is refused as "expected a scene: a table ...".
    let raw: MapOnly<RawScene> = serde_path_to_error::deserialize(&mut deserializer).map_err(|error| {
        let key = error.path().to_string();
        json_error(path, key, error.inner())
    })?;
    deserializer.end().map_err(|error| json_error(path, String::new(), &error))?;
    Ok(raw.0)
}

pub(crate) fn toml_error(text: &str, path: &Path, key: String, error: &toml::de::Error) -> SceneError {
    let (line, column) = match error.span() {
        Some(span) => {
            let (line, column) = line_and_column(text, span.start);
            (Some(line), Some(column))
        }
        None => (None, None),
    };
    SceneError::Parse {
        path: path.to_path_buf(),
        key,
        line,
        column,
        message: explain_wide_integer(error.message().trim_end()),
    }
}

/// TOML integers are 64-bit: the `toml` crate reads a wider one as `i128`, which a number
/// key refuses as "invalid type: integer `N` as i128, expected f64". Say what to write
/// instead (the key and line are named by the caller).
fn explain_wide_integer(message: &str) -> String {
    let explained = message.strip_prefix("invalid type: integer `").and_then(|rest| {
        let (digits, tail) = rest.split_once('`')?;
        (tail.contains("128") && tail.ends_with("expected f64")).then(|| {
            format!("the integer {digits} does not fit in 64 bits: write it as a float, e.g. `{digits}.0` or in exponent form (`1e20`)")
        })
    });
    explained.unwrap_or_else(|| message.to_owned())
}

fn json_error(path: &Path, key: String, error: &serde_json::Error) -> SceneError {
    // serde_json's Display appends " at line L column C"; the position is kept separately.
    let mut message = error.to_string();
    let position = (error.line() > 0).then(|| (error.line(), error.column()));
    if let Some((line, column)) = position {
        let suffix = format!(" at line {line} column {column}");
        if let Some(stripped) = message.strip_suffix(&suffix) {
            message = stripped.to_owned();
        }
    }
    SceneError::Parse {
        path: path.to_path_buf(),
        key,
        line: position.map(|(line, _)| line),
        column: position.map(|(_, column)| column),
        message,
    }
}

/// The 1-based line and column (in characters) of byte offset `offset` in `text`.
fn line_and_column(text: &str, offset: usize) -> (usize, usize) {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |newline| newline + 1);
    let column = before[line_start..].chars().count() + 1;
    (line, column)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_and_column_counts_from_one() {
        let text = "a = 1\nbé = 2\n";
        assert_eq!(line_and_column(text, 0), (1, 1));
        assert_eq!(line_and_column(text, 6), (2, 1));
        assert_eq!(line_and_column(text, 9), (2, 3));
        assert_eq!(line_and_column(text, 1000), (3, 1));
    }

    /// A scene of three volumes of this crate's Cargo.toml (a readable file; validation
    /// does not open it as a VDB), the last with `last`.
    fn three_volumes(last: &str) -> String {
        let volume = "[[volumes]]\nfile = \"Cargo.toml\"\ndensity_scale = 1.0\nalbedo = [0.5, 0.5, 0.5]\n";
        format!(
            "[film]\nwidth = 4\nheight = 4\nspp = 1\n[camera]\nposition = [0, 0, 5]\nlook_at = [0, 0, 0]\nup = [0, 1, 0]\nfov_y = 40\n{volume}{volume}{volume}{last}\n"
        )
    }

    #[test]
    fn errors_after_the_untracked_pass_keep_key_path_and_line() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scene.toml");
        let valid = parse_scene_str(&three_volumes(""), SceneFormat::Toml, &path).expect("a valid scene");
        assert_eq!(valid.volumes.len(), 3);
        assert!(valid.volumes.iter().all(|v| v.file == path.with_file_name("Cargo.toml")));
        // A wrong type in the third volume: found by the untracked pass, named by the tracked one.
        let error = parse_scene_str(&three_volumes("emission_scale = \"x\""), SceneFormat::Toml, &path).expect_err("a string");
        match &error {
            SceneError::Parse { key, line, .. } => {
                assert_eq!(key, "volumes[2].emission_scale");
                assert_eq!(*line, Some(22));
            }
            other => panic!("{other:?}"),
        }
        let json = r#"{"film": {"width": 4, "height": 4, "spp": 1}, "volumes": [{"file": "Cargo.toml"}, {"density_scale": "x"}]}"#;
        let error = parse_scene_str(json, SceneFormat::Json, &path.with_extension("json")).expect_err("a string");
        assert!(
            matches!(&error, SceneError::Parse { key, line: Some(1), .. } if key == "volumes[1].density_scale"),
            "{error:?}"
        );
        let error = parse_scene_str("{\"film\": {}} x", SceneFormat::Json, &path.with_extension("json")).expect_err("trailing text");
        assert!(matches!(&error, SceneError::Parse { line: Some(1), .. }), "{error:?}");
        // The third volume names a file that is missing: the readable files checked once are
        // no excuse to skip a path not yet checked.
        let text = three_volumes("")
            .replacen("Cargo.toml", "Cargo.toml.missing", 3)
            .replacen("Cargo.toml.missing", "Cargo.toml", 2);
        let error = parse_scene_str(&text, SceneFormat::Toml, &path).expect_err("a missing file");
        assert!(
            matches!(&error, SceneError::MissingFile { key, .. } if key == "volumes[2].file"),
            "{error:?}"
        );
    }

    #[test]
    fn format_follows_extension_in_any_case() {
        assert_eq!(SceneFormat::from_path(Path::new("a.TOML")), Some(SceneFormat::Toml));
        assert_eq!(SceneFormat::from_path(Path::new("a.json")), Some(SceneFormat::Json));
        assert_eq!(SceneFormat::from_path(Path::new("a.yaml")), None);
        assert_eq!(SceneFormat::from_path(Path::new("toml")), None);
    }
}
