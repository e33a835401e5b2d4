//! The validation pass: raw schema in, [`SceneDesc`] out. Fills defaults, resolves paths
//! against the scene's folder, and rejects values the renderer cannot give a meaning to,
//! naming the key path and what was expected.

use brume_render::sampler::SamplerKind;
use std::cell::RefCell;
use std::collections::HashSet;
use std::fmt::{self, Write as _};
use std::path::{Path, PathBuf};

use glam::DVec3;

use crate::desc::{
    AnimationDesc, CameraDesc, EnvMapDesc, EnvironmentDesc, FilmDesc, FilterDesc, IntegratorDesc, IntegratorKind, LightDesc, MeshDesc,
    PhaseDesc, PrincipledDesc, ProjectionDesc, SceneDesc, ThinLensDesc, TransformDesc, VolumeDesc,
};
use crate::error::SceneError;
use crate::raw::{
    RawAnimation, RawCamera, RawEnvironment, RawFilm, RawFilter, RawIntegrator, RawLight, RawMesh, RawPhase, RawScale, RawScene, RawShader,
    RawTransform, RawVolume, Triple,
};

/// The most of a refused value an error message repeats (a hostile scene's 100 kB string
/// would otherwise be printed whole).
const MAX_FOUND_CHARS: usize = 120;

/// `found` cut to [`MAX_FOUND_CHARS`] characters, saying how long it was.
fn shorten(found: String) -> String {
    match found.char_indices().nth(MAX_FOUND_CHARS) {
        None => found,
        Some((end, _)) => format!("{}… ({} bytes)", &found[..end], found.len()),
    }
}

/// The largest film side, in pixels.
pub(crate) const MAX_FILM_SIDE: u32 = 65536;

/// `up` counts as parallel to the view direction when the sine of the angle between them
/// is below this: the camera basis would be numerically meaningless.
const MIN_UP_SINE: f64 = 1e-6;

/// The largest magnitude of a coordinate or direction component: squared distances and
/// lengths of vectors made of such numbers fit an `f64` (1e150² · 12 < 1.8e308).
pub(crate) const MAX_COORDINATE: f64 = 1e150;

/// The largest `f32`, for the message of a value stored in one.
const F32_MAX_TEXT: &str = "3.4e38";

type Result<T> = std::result::Result<T, SceneError>;

/// Validates a parsed scene; `path` is the scene file, whose folder relative paths use.
pub(crate) fn validate_scene(raw: RawScene, path: &Path, frame: Option<u64>) -> Result<SceneDesc> {
    let mut checker = Checker {
        path,
        base: path.parent().unwrap_or(Path::new("")),
        frame: None,
        readable: RefCell::default(),
    };
    // v2 (issue 14): the frame comes first, frame patterns in paths need it.
    let animation = raw.animation.map(|animation| checker.animation(animation)).transpose()?;
    checker.frame = frame.or(animation.and_then(|a| a.frame));
    // A frame from the loader without an [animation] table: a static frame of a sequence.
    let animation = match (animation, checker.frame) {
        (Some(a), frame) => Some(AnimationDesc { frame, ..a }),
        (None, Some(frame)) => Some(AnimationDesc {
            frame: Some(frame),
            fps: 24.0,
            shutter: [0.0, 0.0],
        }),
        (None, None) => None,
    };
    // Version 2 is a superset of version 1, so the number only refuses files from a future
    // format whose keys could mean something this Brume does not know.
    if let Some(version) = raw.version.filter(|v| !(1..=2).contains(v)) {
        return Err(checker.invalid(
            "version",
            version.to_string(),
            "1 or 2 (the scene-format versions this Brume reads)",
        ));
    }
    let film = checker.film(checker.required(raw.film, "film", "a [film] table")?)?;
    let camera = checker.camera(checker.required(raw.camera, "camera", "a [camera] table")?)?;
    let integrator = match raw.integrator {
        Some(integrator) => checker.integrator(integrator)?,
        None => IntegratorDesc::DEFAULT,
    };
    let environment = raw.environment.map(|environment| checker.environment(environment)).transpose()?;
    let lights = enumerate_keyed(raw.lights, "lights")
        .map(|(key, light)| checker.light(light, &key))
        .collect::<Result<Vec<_>>>()?;
    let volumes = enumerate_keyed(raw.volumes, "volumes")
        .map(|(key, volume)| checker.volume(volume, key))
        .collect::<Result<Vec<_>>>()?;
    let meshes = enumerate_keyed(raw.meshes, "meshes")
        .map(|(key, mesh)| checker.mesh(mesh, key))
        .collect::<Result<Vec<_>>>()?;
    Ok(SceneDesc {
        source: path.to_path_buf(),
        film,
        camera,
        integrator,
        environment,
        lights,
        volumes,
        meshes,
        animation,
        prefetch: crate::prefetch::Prefetch::default(),
    })
}

/// Pairs each element of an optional array of tables with its key, `name[index]`.
fn enumerate_keyed<T>(items: Option<Vec<T>>, name: &str) -> impl Iterator<Item = (String, T)> {
    items
        .unwrap_or_default()
        .into_iter()
        .enumerate()
        .map(move |(index, item)| (format!("{name}[{index}]"), item))
}

/// Formats a number the way a user would recognise it in the file.
fn show(value: f64) -> String {
    if value.is_nan() {
        "nan".to_owned()
    } else if value.is_infinite() {
        if value > 0.0 { "inf" } else { "-inf" }.to_owned()
    } else if value != 0.0 && !(1e-6..1e9).contains(&value.abs()) {
        format!("{value:e}")
    } else {
        format!("{value}")
    }
}

fn show_list(values: &[f64]) -> String {
    let items: Vec<String> = values.iter().map(|value| show(*value)).collect();
    format!("[{}]", items.join(", "))
}

fn show_triple(values: Triple) -> String {
    let mut text = String::from("[");
    for (index, value) in values.iter().enumerate() {
        if index > 0 {
            text.push_str(", ");
        }
        let _ = write!(text, "{}", show(*value));
    }
    text.push(']');
    text
}

/// Context of one validation pass: the scene file and its folder.
struct Checker<'a> {
    path: &'a Path,
    base: &'a Path,
    /// The frame `#` patterns are replaced by (issue 14).
    frame: Option<u64>,
    /// Resolved paths already found to be readable regular files: 1,000 instances of one
    /// file check it once (issue 17).
    readable: RefCell<HashSet<PathBuf>>,
}

/// The key `{0}.{1}`, formatted only when an error names it (a scene may hold thousands
/// of volumes; issue 17).
#[derive(Clone, Copy)]
struct Sub<'a>(&'a str, &'a str);

impl fmt::Display for Sub<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{}", self.0, self.1)
    }
}

impl Checker<'_> {
    fn missing(&self, key: &(impl fmt::Display + ?Sized), expected: &str) -> SceneError {
        SceneError::Missing {
            path: self.path.to_path_buf(),
            key: key.to_string(),
            expected: expected.to_owned(),
        }
    }

    fn invalid(&self, key: &(impl fmt::Display + ?Sized), found: String, expected: &str) -> SceneError {
        SceneError::Invalid {
            path: self.path.to_path_buf(),
            key: key.to_string(),
            found: shorten(found),
            expected: expected.to_owned(),
        }
    }

    fn required<T>(&self, value: Option<T>, key: &(impl fmt::Display + ?Sized), expected: &str) -> Result<T> {
        value.ok_or_else(|| self.missing(key, expected))
    }

    // ---- Numbers ----

    fn finite(&self, value: f64, key: &(impl fmt::Display + ?Sized), expected: &str) -> Result<f64> {
        if value.is_finite() {
            Ok(value)
        } else {
            Err(self.invalid(key, show(value), expected))
        }
    }

    /// A finite point in metres, each coordinate at most [`MAX_COORDINATE`] in magnitude
    /// (the renderer squares distances in `f64`).
    fn point(&self, values: Triple, key: &str) -> Result<[f64; 3]> {
        if values.iter().all(|value| value.abs() <= MAX_COORDINATE) {
            Ok(values)
        } else {
            Err(self.invalid(
                key,
                show_triple(values),
                "three finite numbers of magnitude at most 1e150 (a point in metres; squared distances must fit a 64-bit float)",
            ))
        }
    }

    /// A finite, non-zero direction whose length fits an `f64` without overflow or
    /// underflow.
    fn direction(&self, values: Triple, key: &str) -> Result<[f64; 3]> {
        if !values.iter().all(|value| value.is_finite()) {
            return Err(self.invalid(key, show_triple(values), "three finite numbers (a non-zero direction)"));
        }
        let largest = values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let length = DVec3::from_array(values).length();
        if largest == 0.0 {
            Err(self.invalid(key, show_triple(values), "a non-zero direction"))
        } else if largest > MAX_COORDINATE || !length.is_finite() {
            Err(self.invalid(
                key,
                show_triple(values),
                "a direction whose length fits a 64-bit float (this one's length overflows; keep components at most 1e150 in magnitude)",
            ))
        } else if length < 1.0 / MAX_COORDINATE {
            Err(self.invalid(
                key,
                show_triple(values),
                "a direction whose length fits a 64-bit float (this one's length underflows; make the largest component at least 1e-150)",
            ))
        } else {
            Ok(values)
        }
    }

    /// An RGB quantity of light (radiance, irradiance, intensity, emission): finite, >= 0,
    /// and representable as the `f32` it is stored in.
    fn light_rgb(&self, values: Triple, key: &(impl fmt::Display + ?Sized)) -> Result<[f32; 3]> {
        let narrowed = values.map(|value| value as f32);
        if !values.iter().all(|value| *value >= 0.0 && value.is_finite()) {
            Err(self.invalid(key, show_triple(values), "three finite numbers >= 0 (linear RGB)"))
        } else if !narrowed.iter().all(|v| v.is_finite()) {
            Err(self.invalid(
                key,
                show_triple(values),
                &format!("three finite numbers >= 0 that fit a 32-bit float, at most {F32_MAX_TEXT} (linear RGB)"),
            ))
        } else {
            Ok(narrowed)
        }
    }

    /// An RGB reflectance or albedo: each component in [0, 1].
    fn unit_rgb(&self, values: Triple, key: &(impl fmt::Display + ?Sized)) -> Result<[f32; 3]> {
        if values.iter().all(|value| (0.0..=1.0).contains(value)) {
            Ok(values.map(|value| value as f32))
        } else {
            Err(self.invalid(key, show_triple(values), "three numbers in [0, 1] (linear RGB)"))
        }
    }

    // ---- Names and files ----

    fn grid_name(&self, name: Option<String>, key: &(impl fmt::Display + ?Sized)) -> Result<Option<String>> {
        match name {
            Some(name) if name.is_empty() => Err(self.invalid(key, "\"\"".to_owned(), "a non-empty grid name (or leave the key out)")),
            other => Ok(other),
        }
    }

    /// Resolves `relative` against the scene's folder; the path must not be empty.
    fn resolve(&self, relative: &str, key: &(impl fmt::Display + ?Sized)) -> Result<PathBuf> {
        if relative.is_empty() {
            return Err(self.invalid(key, "\"\"".to_owned(), "a non-empty file path"));
        }
        Ok(self.base.join(relative))
    }

    /// Resolves `relative` and checks that it names an existing, readable regular file
    /// (saying what it is otherwise: missing, a directory, a FIFO, a link loop, ...).
    fn existing_file(&self, relative: &str, key: &(impl fmt::Display + ?Sized)) -> Result<PathBuf> {
        let file = self.resolve(relative, key)?;
        match self.check_regular_file(&file) {
            Ok(()) => Ok(file),
            Err(problem) => Err(SceneError::MissingFile {
                path: self.path.to_path_buf(),
                key: key.to_string(),
                file,
                problem,
            }),
        }
    }

    /// [`brume_vdb::input::check_regular_file`], once per resolved path of the scene.
    fn check_regular_file(&self, file: &Path) -> std::result::Result<(), brume_vdb::input::FileProblem> {
        if self.readable.borrow().contains(file) {
            return Ok(());
        }
        brume_vdb::input::check_regular_file(file)?;
        self.readable.borrow_mut().insert(file.to_path_buf());
        Ok(())
    }

    // ---- Tables ----

    fn film(&self, film: RawFilm) -> Result<FilmDesc> {
        let side = |value: Option<i64>, key: &str| -> Result<u32> {
            let expected = "a whole number of pixels in 1 ..= 65536";
            let value = self.required(value, key, expected)?;
            u32::try_from(value)
                .ok()
                .filter(|side| (1..=MAX_FILM_SIDE).contains(side))
                .ok_or_else(|| self.invalid(key, value.to_string(), expected))
        };
        let width = side(film.width, "film.width")?;
        let height = side(film.height, "film.height")?;
        let spp_expected = "a whole number of samples per pixel in 1 ..= 4294967295";
        let spp = self.required(film.spp, "film.spp", spp_expected)?;
        let spp = u32::try_from(spp)
            .ok()
            .filter(|spp| *spp >= 1)
            .ok_or_else(|| self.invalid("film.spp", spp.to_string(), spp_expected))?;
        let output = film
            .output
            .map(|output| self.resolve(&self.frame_path(&output, "film.output")?, "film.output"))
            .transpose()?;
        let filter = match film.filter {
            None => FilterDesc::Box,
            Some(filter) => self.filter(filter)?,
        };
        let aovs = self.aovs(film.aovs.unwrap_or_default())?;
        let sampler = match film.sampler.as_deref() {
            None | Some("sobol") => SamplerKind::Sobol,
            Some("independent") => SamplerKind::Independent,
            Some(other) => return Err(self.invalid("film.sampler", format!("{other:?}"), "\"sobol\" or \"independent\"")),
        };
        Ok(FilmDesc {
            width,
            height,
            spp,
            seed: film.seed.unwrap_or(0),
            output,
            filter,
            aovs,
            sampler,
        })
    }

    /// `film.aovs` (v2, issue 15): known names, each once.
    fn aovs(&self, names: Vec<String>) -> Result<Vec<brume_render::Aov>> {
        let expected =
            "AOV names among \"depth\", \"normal\", \"albedo\", \"transmittance\", \"emission\", \"variance\", each at most once";
        let mut aovs = Vec::with_capacity(names.len());
        for (i, name) in names.iter().enumerate() {
            let key = format!("film.aovs[{i}]");
            let aov = brume_render::Aov::from_name(name).ok_or_else(|| self.invalid(&key, format!("{name:?}"), expected))?;
            if aovs.contains(&aov) {
                return Err(self.invalid(&key, format!("{name:?} a second time"), expected));
            }
            aovs.push(aov);
        }
        Ok(aovs)
    }

    /// `film.filter` (v2): a kind and the one parameter that kind has.
    fn filter(&self, filter: RawFilter) -> Result<FilterDesc> {
        let kind_expected = "the filter's kind: \"box\", \"gaussian\" or \"blackman_harris\"";
        let kind = self.required(filter.kind, "film.filter.kind", kind_expected)?;
        let (own, other): (&str, &[(&str, Option<f64>)]) = match kind.as_str() {
            "box" => ("no parameters", &[("stddev", filter.stddev), ("width", filter.width)]),
            "gaussian" => ("the key `stddev`", &[("width", filter.width)]),
            "blackman_harris" => ("the key `width`", &[("stddev", filter.stddev)]),
            other => return Err(self.invalid("film.filter.kind", format!("{other:?}"), kind_expected)),
        };
        for (name, value) in other {
            if let Some(value) = value {
                return Err(self.invalid(
                    &format!("film.filter.{name}"),
                    show(*value),
                    &format!("no `{name}` key in a {kind} filter (it has {own})"),
                ));
            }
        }
        let parameter = |value: Option<f64>, key: &str, what: &str| -> Result<f64> {
            let range = FilterDesc::PARAMETER_RANGE;
            let expected = format!("{what} in pixels, in [{}, {}]", range.start(), range.end());
            let value = self.required(value, key, &expected)?;
            if range.contains(&value) {
                Ok(value)
            } else {
                Err(self.invalid(key, show(value), &expected))
            }
        };
        Ok(match kind.as_str() {
            "gaussian" => FilterDesc::Gaussian {
                stddev: parameter(filter.stddev, "film.filter.stddev", "the Gaussian's standard deviation")?,
            },
            "blackman_harris" => FilterDesc::BlackmanHarris {
                width: parameter(
                    filter.width,
                    "film.filter.width",
                    "Cycles' filter width (the filter spans twice it)",
                )?,
            },
            _ => FilterDesc::Box,
        })
    }

    fn camera(&self, camera: RawCamera) -> Result<CameraDesc> {
        // v2: with a transform, the look-at keys are in the rig's space and default to a
        // camera at the origin looking down -Z with +Y up (glTF's camera).
        let rig = camera.transform.is_some();
        let transform = self.camera_transform(camera.transform)?;
        let point = "three finite numbers (a point in metres)";
        let position = match (camera.position, rig) {
            (None, true) => [0.0; 3],
            (position, _) => self.required(position, "camera.position", point)?,
        };
        let position = self.point(position, "camera.position")?;
        let look_at = match (camera.look_at, rig) {
            (None, true) => [0.0, 0.0, -1.0],
            (look_at, _) => self.required(look_at, "camera.look_at", point)?,
        };
        let look_at = self.point(look_at, "camera.look_at")?;
        let up = match (camera.up, rig) {
            (None, true) => [0.0, 1.0, 0.0],
            (up, _) => self.required(up, "camera.up", "a non-zero direction")?,
        };
        let up = self.direction(up, "camera.up")?;

        let kind = camera.kind.as_deref().unwrap_or("perspective");
        let projection = match kind {
            "perspective" => {
                if let Some(height) = camera.height {
                    return Err(self.invalid(
                        "camera.height",
                        show(height),
                        "no `height` in a perspective camera (it is the film height of kind = \"orthographic\"; a perspective camera has `fov_y`)",
                    ));
                }
                let fov_expected = "a vertical field of view in degrees, strictly between 0 and 180";
                let fov_y = self.required(camera.fov_y, "camera.fov_y", fov_expected)?;
                if !(fov_y > 0.0 && fov_y < 180.0) {
                    return Err(self.invalid("camera.fov_y", show(fov_y), fov_expected));
                }
                ProjectionDesc::Perspective { fov_y }
            }
            "orthographic" => {
                if let Some(fov_y) = camera.fov_y {
                    return Err(self.invalid(
                        "camera.fov_y",
                        show(fov_y),
                        "no `fov_y` in an orthographic camera (its view is `height` metres tall)",
                    ));
                }
                let height_expected = "the film's height in metres: positive, finite, at most 1e150";
                let height = self.required(camera.height, "camera.height", height_expected)?;
                if !(height > 0.0 && height <= MAX_COORDINATE) {
                    return Err(self.invalid("camera.height", show(height), height_expected));
                }
                ProjectionDesc::Orthographic { height }
            }
            other => {
                return Err(self.invalid("camera.kind", format!("{other:?}"), "\"perspective\" or \"orthographic\""));
            }
        };

        let metres = "a finite number of metres >= 0, at most 1e150";
        let aperture_radius = camera.aperture_radius.unwrap_or(0.0);
        if !(aperture_radius >= 0.0 && aperture_radius <= MAX_COORDINATE) {
            return Err(self.invalid("camera.aperture_radius", show(aperture_radius), metres));
        }
        let lens = if aperture_radius > 0.0 {
            if let ProjectionDesc::Orthographic { .. } = projection {
                return Err(self.invalid(
                    "camera.aperture_radius",
                    show(aperture_radius),
                    "0 for an orthographic camera (a thin lens needs kind = \"perspective\")",
                ));
            }
            let focus_expected = "the distance to the focal plane along the view axis: positive, finite metres, at most 1e150 (required when aperture_radius > 0)";
            let focus_distance = self.required(camera.focus_distance, "camera.focus_distance", focus_expected)?;
            if !(focus_distance > 0.0 && focus_distance <= MAX_COORDINATE) {
                return Err(self.invalid("camera.focus_distance", show(focus_distance), focus_expected));
            }
            Some(ThinLensDesc {
                aperture_radius,
                focus_distance,
            })
        } else {
            if let Some(focus_distance) = camera.focus_distance {
                // Accepted (Blender files carry a focus distance with DOF off) only if valid.
                if !(focus_distance > 0.0 && focus_distance <= MAX_COORDINATE) {
                    return Err(self.invalid(
                        "camera.focus_distance",
                        show(focus_distance),
                        "positive, finite metres, at most 1e150 (unused while aperture_radius = 0)",
                    ));
                }
            }
            None
        };

        let view = DVec3::from_array(look_at) - DVec3::from_array(position);
        let view_length = view.length();
        // Both points are within 1e150 of the origin: the length cannot overflow.
        if !(view_length > 0.0 && view_length.is_finite()) {
            return Err(self.invalid(
                "camera.look_at",
                show_triple(look_at),
                "a point different from `camera.position` (the view direction has zero length)",
            ));
        }
        let up_unit = DVec3::from_array(up).normalize();
        if (view / view_length).cross(up_unit).length() < MIN_UP_SINE {
            return Err(self.invalid(
                "camera.up",
                show_triple(up),
                "a direction not parallel to the view direction `camera.look_at - camera.position`",
            ));
        }
        let desc = CameraDesc {
            position,
            look_at,
            up,
            projection,
            lens,
            transform,
        };
        let (world_position, world_look_at, _) = desc.world_frame();
        if !(world_position.abs().max_element() <= MAX_COORDINATE && world_look_at.abs().max_element() <= MAX_COORDINATE) {
            return Err(self.invalid(
                "camera.transform",
                format!("(moves the camera to {world_position})"),
                "a transform that keeps the camera within 1e150 m of the origin",
            ));
        }
        Ok(desc)
    }

    /// `camera.transform`: a rigid motion (rotation and translation). A scale would stretch
    /// the film and lens, which `fov_y`, `height` and `aperture_radius` already say.
    fn camera_transform(&self, transform: Option<RawTransform>) -> Result<TransformDesc> {
        let rigid = "a rigid motion for a camera (rotate and translate only; zoom with fov_y or height)";
        if let Some(RawTransform { scale: Some(scale), .. }) = &transform {
            let (text, unit) = match *scale {
                RawScale::Uniform(s) => (show(s), s == 1.0),
                RawScale::Axes(axes) => (show_triple(axes), axes == [1.0; 3]),
            };
            if !unit {
                return Err(self.invalid("camera.transform.scale", text, &format!("1 (or leave it out): {rigid}")));
            }
        }
        let transform = self.transform(transform, "camera")?;
        if let TransformDesc::Matrix(rows) = transform {
            let m = glam::DMat3::from_mat4(transform.to_matrix());
            let gram = m.transpose() * m;
            let off = (gram - glam::DMat3::IDENTITY)
                .to_cols_array()
                .iter()
                .fold(0.0f64, |a, v| a.max(v.abs()));
            if !(off <= 1e-9 && m.determinant() > 0.0) {
                return Err(self.invalid(
                    "camera.transform.matrix",
                    show_list(&rows),
                    &format!("{rigid}: an upper 3x3 that is a rotation (orthonormal within 1e-9, determinant +1)"),
                ));
            }
        }
        Ok(transform)
    }

    fn integrator(&self, integrator: RawIntegrator) -> Result<IntegratorDesc> {
        let defaults = IntegratorDesc::DEFAULT;
        let kind = match integrator.kind.as_deref() {
            None => defaults.kind,
            Some("volpath") => IntegratorKind::VolPath,
            Some("raymarch") => IntegratorKind::RayMarch,
            Some(other) => {
                return Err(self.invalid("integrator.kind", format!("{other:?}"), "\"volpath\" or \"raymarch\""));
            }
        };
        let max_depth = match integrator.max_depth {
            None => defaults.max_depth,
            Some(depth) => IntegratorDesc::max_depth_from(depth).ok_or_else(|| {
                self.invalid(
                    "integrator.max_depth",
                    depth.to_string(),
                    "a path depth of at least 1 (1 = emission only, 2 = single scattering), or -1 for unlimited",
                )
            })?,
        };
        let step_expected = "a positive, finite step length in voxels";
        let step = match integrator.step {
            None => defaults.step,
            Some(step) if step > 0.0 && step.is_finite() => step,
            Some(step) => return Err(self.invalid("integrator.step", show(step), step_expected)),
        };
        let emission_nee = integrator.emission_nee.unwrap_or(defaults.emission_nee);
        Ok(IntegratorDesc {
            kind,
            max_depth,
            step,
            emission_nee,
        })
    }

    fn environment(&self, environment: RawEnvironment) -> Result<EnvironmentDesc> {
        let Some(map) = environment.map else {
            let without_map = "no map parameters without `environment.map` (the path of an equirectangular EXR)";
            if let Some(scale) = environment.scale {
                return Err(self.invalid("environment.scale", show(scale), without_map));
            }
            if let Some(rotate_y) = environment.rotate_y {
                return Err(self.invalid("environment.rotate_y", show(rotate_y), without_map));
            }
            let key = "environment.radiance";
            let radiance = self.required(
                environment.radiance,
                key,
                "three finite numbers >= 0 (linear RGB radiance), or `map` (an equirectangular EXR)",
            )?;
            return Ok(EnvironmentDesc {
                radiance: self.light_rgb(radiance, key)?,
                map: None,
            });
        };
        if let Some(radiance) = environment.radiance {
            return Err(self.invalid(
                "environment.radiance",
                show_triple(radiance),
                "no `radiance` with `map` (they exclude each other; use `scale` to scale the map)",
            ));
        }
        if crate::desc::MapFormat::of(Path::new(&map)).is_none() {
            return Err(self.invalid(
                "environment.map",
                format!("{map:?}"),
                "the path of an equirectangular linear OpenEXR file (.exr) or Radiance RGBE file (.hdr)",
            ));
        }
        let file = self.existing_file(&map, "environment.map")?;
        let scale = match environment.scale {
            None => 1.0,
            Some(scale) if scale >= 0.0 && (scale as f32).is_finite() => scale as f32,
            Some(scale) => {
                return Err(self.invalid(
                    "environment.scale",
                    show(scale),
                    &format!("a finite number >= 0 that fits a 32-bit float, at most {F32_MAX_TEXT}"),
                ));
            }
        };
        let rotate_y = match environment.rotate_y {
            None => 0.0,
            Some(rotate_y) => self.finite(rotate_y, "environment.rotate_y", "a finite angle in degrees")?,
        };
        Ok(EnvironmentDesc {
            radiance: [0.0; 3],
            map: Some(EnvMapDesc { file, scale, rotate_y }),
        })
    }

    fn light(&self, light: RawLight, prefix: &str) -> Result<LightDesc> {
        let kind_key = format!("{prefix}.kind");
        let kind_expected = "the light's kind: \"directional\", \"point\", \"sphere\" or \"spot\"";
        let kind = self.required(light.kind.clone(), &kind_key, kind_expected)?;
        let rgb_expected = "three finite numbers >= 0 (linear RGB)";
        let point_expected = "three finite numbers (a point in metres)";
        let key = |name: &str| format!("{prefix}.{name}");
        let allowed: &[&str] = match kind.as_str() {
            "directional" => &["kind", "direction", "irradiance", "angle"],
            "point" => &["kind", "position", "intensity"],
            "sphere" => &["kind", "position", "radius", "radiance"],
            "spot" => &["kind", "position", "look_at", "intensity", "cutoff_angle", "beam_width"],
            other => return Err(self.invalid(&kind_key, format!("{other:?}"), kind_expected)),
        };
        self.foreign_keys(&light, prefix, &kind, allowed)?;
        match kind.as_str() {
            "directional" => {
                let direction = self.required(light.direction, &key("direction"), "a non-zero direction")?;
                let irradiance = self.required(light.irradiance, &key("irradiance"), rgb_expected)?;
                let direction = self.direction(direction, &key("direction"))?;
                let irradiance = self.light_rgb(irradiance, &key("irradiance"))?;
                let angle = light.angle.unwrap_or(0.0);
                if angle == 0.0 {
                    Ok(LightDesc::Directional { direction, irradiance })
                } else if angle > 0.0 && angle < 180.0 {
                    Ok(LightDesc::Sun {
                        direction,
                        irradiance,
                        angle,
                    })
                } else {
                    Err(self.invalid(
                        &key("angle"),
                        show(angle),
                        "the sun's angular diameter in degrees, in [0, 180) (0 = a delta light)",
                    ))
                }
            }
            "point" => {
                let position = self.required(light.position, &key("position"), point_expected)?;
                let intensity = self.required(light.intensity, &key("intensity"), rgb_expected)?;
                Ok(LightDesc::Point {
                    position: self.point(position, &key("position"))?,
                    intensity: self.light_rgb(intensity, &key("intensity"))?,
                })
            }
            "sphere" => {
                let position = self.required(light.position, &key("position"), point_expected)?;
                let position = self.point(position, &key("position"))?;
                let radius_expected = "a positive, finite radius in metres, at most 1e150";
                let radius = self.required(light.radius, &key("radius"), radius_expected)?;
                if !(radius > 0.0 && radius <= MAX_COORDINATE) {
                    return Err(self.invalid(&key("radius"), show(radius), radius_expected));
                }
                let radiance = self.required(light.radiance, &key("radiance"), rgb_expected)?;
                Ok(LightDesc::Sphere {
                    position,
                    radius,
                    radiance: self.light_rgb(radiance, &key("radiance"))?,
                })
            }
            _ => {
                let position = self.required(light.position, &key("position"), point_expected)?;
                let position = self.point(position, &key("position"))?;
                let look_at = self.required(light.look_at, &key("look_at"), point_expected)?;
                let look_at = self.point(look_at, &key("look_at"))?;
                let axis = DVec3::from_array(look_at) - DVec3::from_array(position);
                if !(axis.length() > 0.0 && axis.length().is_finite()) {
                    return Err(self.invalid(
                        &key("look_at"),
                        show_triple(look_at),
                        "a point different from the light's `position` (the spot's axis has zero length)",
                    ));
                }
                let intensity = self.required(light.intensity, &key("intensity"), rgb_expected)?;
                let intensity = self.light_rgb(intensity, &key("intensity"))?;
                let cutoff_expected = "a half-angle in degrees, strictly between 0 and 180";
                let cutoff_angle = self.required(light.cutoff_angle, &key("cutoff_angle"), cutoff_expected)?;
                if !(cutoff_angle > 0.0 && cutoff_angle < 180.0) {
                    return Err(self.invalid(&key("cutoff_angle"), show(cutoff_angle), cutoff_expected));
                }
                // Mitsuba's default: three quarters of the cutoff.
                let beam_width = light.beam_width.unwrap_or(0.75 * cutoff_angle);
                if !(beam_width >= 0.0 && beam_width <= cutoff_angle) {
                    return Err(self.invalid(
                        &key("beam_width"),
                        show(beam_width),
                        &format!("a half-angle in degrees in [0, cutoff_angle = {}]", show(cutoff_angle)),
                    ));
                }
                Ok(LightDesc::Spot {
                    position,
                    look_at,
                    intensity,
                    cutoff_angle,
                    beam_width,
                })
            }
        }
    }

    /// Rejects a key that belongs to another kind of light.
    fn foreign_keys(&self, light: &RawLight, prefix: &str, kind: &str, allowed: &[&str]) -> Result<()> {
        let present: [(&str, Option<String>); 9] = [
            ("direction", light.direction.map(show_triple)),
            ("irradiance", light.irradiance.map(show_triple)),
            ("position", light.position.map(show_triple)),
            ("intensity", light.intensity.map(show_triple)),
            ("angle", light.angle.map(show)),
            ("radius", light.radius.map(show)),
            ("radiance", light.radiance.map(show_triple)),
            ("look_at", light.look_at.map(show_triple)),
            ("cutoff_angle", light.cutoff_angle.map(show)),
        ];
        let beam = ("beam_width", light.beam_width.map(show));
        for (name, value) in present.into_iter().chain(std::iter::once(beam)) {
            if let Some(value) = value {
                if !allowed.contains(&name) {
                    return Err(self.invalid(
                        &format!("{prefix}.{name}"),
                        value,
                        &format!("no `{name}` key in a {kind} light (its keys are {})", allowed.join(", ")),
                    ));
                }
            }
        }
        Ok(())
    }

    fn transform(&self, transform: Option<RawTransform>, prefix: &str) -> Result<TransformDesc> {
        let Some(transform) = transform else {
            return Ok(TransformDesc::IDENTITY);
        };
        let key = |name: &str| format!("{prefix}.transform.{name}");
        if let Some(matrix) = transform.matrix {
            let others = [
                ("translate", transform.translate.is_some()),
                ("rotate", transform.rotate.is_some()),
                ("rotate_y", transform.rotate_y.is_some()),
                ("scale", transform.scale.is_some()),
            ];
            if let Some((name, _)) = others.iter().find(|(_, given)| *given) {
                return Err(self.invalid(
                    &key("matrix"),
                    show_list(&matrix),
                    &format!("a matrix alone: `matrix` excludes the other transform keys (this transform also has `{name}`)"),
                ));
            }
            return self.matrix(&matrix, &Sub(prefix, "transform.matrix")).map(TransformDesc::Matrix);
        }
        let translate = match transform.translate {
            Some(translate) => self.point(translate, &key("translate"))?,
            None => [0.0; 3],
        };
        let angle = "a finite angle in degrees";
        let rotate = match (transform.rotate, transform.rotate_y) {
            (Some(rotate), Some(rotate_y)) => {
                return Err(self.invalid(
                    &key("rotate_y"),
                    show(rotate_y),
                    &format!(
                        "either `rotate` or `rotate_y`, not both (this transform also has rotate = {}; rotate_y = a is rotate = [0, a, 0])",
                        show_triple(rotate)
                    ),
                ));
            }
            (Some(rotate), None) => {
                if !rotate.iter().all(|a| a.is_finite()) {
                    return Err(self.invalid(
                        &key("rotate"),
                        show_triple(rotate),
                        "three finite angles in degrees (about X, Y, Z)",
                    ));
                }
                rotate
            }
            (None, Some(rotate_y)) => [0.0, self.finite(rotate_y, &key("rotate_y"), angle)?, 0.0],
            (None, None) => [0.0; 3],
        };
        // The renderer inverts the transform: each reciprocal must be finite too.
        let usable = |s: f64| s > 0.0 && s.is_finite() && (1.0 / s).is_finite();
        let scale = match transform.scale {
            None => [1.0; 3],
            Some(RawScale::Uniform(scale)) if usable(scale) => [scale; 3],
            Some(RawScale::Uniform(scale)) => {
                return Err(self.invalid(
                    &key("scale"),
                    show(scale),
                    "a positive, finite uniform scale whose reciprocal is finite too (at least 5.6e-309), or three such numbers",
                ));
            }
            Some(RawScale::Axes(axes)) if axes.iter().all(|s| usable(*s)) => axes,
            Some(RawScale::Axes(axes)) => {
                return Err(self.invalid(
                    &key("scale"),
                    show_triple(axes),
                    "three positive, finite scales whose reciprocals are finite too (at least 5.6e-309), or one number",
                ));
            }
        };
        Ok(TransformDesc::Components { translate, rotate, scale })
    }

    /// A `matrix` key: 16 finite numbers, row-major, for column vectors; last row
    /// (0, 0, 0, 1); upper 3x3 invertible (well away from singular) with a finite inverse.
    fn matrix(&self, values: &[f64], key: &(impl fmt::Display + ?Sized)) -> Result<[f64; 16]> {
        // Formatted only for an error (a scene may hold thousands of matrices).
        let found = || show_list(values);
        let rows: [f64; 16] = values.try_into().map_err(|_| {
            self.invalid(
                key,
                found(),
                &format!("16 numbers (a 4x4 matrix, row-major, for column vectors), not {}", values.len()),
            )
        })?;
        if !rows.iter().all(|v| v.abs() <= MAX_COORDINATE) {
            return Err(self.invalid(
                key,
                found(),
                "16 finite numbers of magnitude at most 1e150 (a 4x4 matrix, row-major)",
            ));
        }
        if rows[12..] != [0.0, 0.0, 0.0, 1.0] {
            return Err(self.invalid(
                key,
                found(),
                "an affine matrix: its last row (the 13th to 16th numbers) must be 0, 0, 0, 1 (row-major, column vectors)",
            ));
        }
        let m = glam::DMat3::from_cols_array(&[rows[0], rows[4], rows[8], rows[1], rows[5], rows[9], rows[2], rows[6], rows[10]]);
        // |det| over the product of the column lengths is 1 for orthogonal columns and 0 for
        // a singular matrix, whatever the scale (Hadamard's inequality).
        let columns = m.x_axis.length() * m.y_axis.length() * m.z_axis.length();
        let ratio = m.determinant().abs() / columns;
        let inverse_finite = m.inverse().to_cols_array().iter().all(|v| v.is_finite());
        if !(columns > 0.0 && ratio >= 1e-12 && inverse_finite) {
            return Err(self.invalid(
                key,
                found(),
                "an invertible upper 3x3 (this one is singular or nearly so: |det| / product of column lengths below 1e-12, or an inverse that overflows)",
            ));
        }
        Ok(rows)
    }

    fn volume(&self, volume: RawVolume, key: String) -> Result<VolumeDesc> {
        let sub = |name| Sub(&key, name);

        let file = self.required(volume.file.clone(), &sub("file"), "the path of a .vdb file")?;
        let file = self.existing_frame_file(&file, &sub("file"))?;
        if volume.shader.is_some() {
            return self.principled_volume(volume, file, key.clone());
        }
        let density_grid = self.grid_name(volume.density_grid, &sub("density_grid"))?;

        let scale_expected = "a finite number >= 0 (extinction per unit density, 1/m)";
        let density_scale = self.required(volume.density_scale, &sub("density_scale"), scale_expected)?;
        if !(density_scale >= 0.0 && density_scale.is_finite()) {
            return Err(self.invalid(&sub("density_scale"), show(density_scale), scale_expected));
        }
        // The renderer stores it as an f32.
        if !(density_scale as f32).is_finite() {
            return Err(self.invalid(
                &sub("density_scale"),
                show(density_scale),
                &format!("a finite number >= 0 that fits a 32-bit float, at most {F32_MAX_TEXT} (extinction per unit density, 1/m)"),
            ));
        }

        let albedo = self.required(volume.albedo, &sub("albedo"), "three numbers in [0, 1] (linear RGB)")?;
        let albedo = self.unit_rgb(albedo, &sub("albedo"))?;

        let phase = match (volume.anisotropy, volume.phase) {
            (Some(anisotropy), Some(_)) => {
                return Err(self.invalid(
                    &sub("anisotropy"),
                    show(anisotropy),
                    "no `anisotropy` together with `phase` (`phase = { kind = \"hg\", g = .. }` replaces it)",
                ));
            }
            (anisotropy, None) => PhaseDesc::Hg {
                g: self.asymmetry(anisotropy.unwrap_or(0.0), &sub("anisotropy"))?,
            },
            (None, Some(phase)) => self.phase(phase, &sub("phase").to_string())?,
        };

        let emission_grid = self.grid_name(volume.emission_grid, &sub("emission_grid"))?;
        if emission_grid.is_none() {
            let without_grid = "no emission keys without `emission_grid` (set it to the emission grid's name)";
            if let Some(scale) = volume.emission_scale {
                return Err(self.invalid(&sub("emission_scale"), show(scale), without_grid));
            }
            if let Some(color) = volume.emission_color {
                return Err(self.invalid(&sub("emission_color"), show_triple(color), without_grid));
            }
        }
        let emission_scale = match volume.emission_scale {
            None => 1.0,
            Some(scale) if scale >= 0.0 && (scale as f32).is_finite() => scale as f32,
            Some(scale) if scale >= 0.0 && scale.is_finite() => {
                return Err(self.invalid(
                    &sub("emission_scale"),
                    show(scale),
                    &format!("a finite number >= 0 that fits a 32-bit float, at most {F32_MAX_TEXT}"),
                ));
            }
            Some(scale) => {
                return Err(self.invalid(&sub("emission_scale"), show(scale), "a finite number >= 0"));
            }
        };
        let emission_color = match volume.emission_color {
            None => [1.0; 3],
            Some(color) => self.light_rgb(color, &sub("emission_color"))?,
        };
        // The renderer multiplies them in f32: the product must not overflow (the grid's
        // values are checked against it when the grid is loaded).
        if emission_color.iter().any(|c| !(c * emission_scale).is_finite()) {
            return Err(self.invalid(
                &sub("emission_color"),
                show_triple(volume.emission_color.unwrap_or([1.0; 3])),
                &format!(
                    "a colour whose product with `emission_scale` = {} fits a 32-bit float (at most {F32_MAX_TEXT})",
                    show(volume.emission_scale.unwrap_or(1.0))
                ),
            ));
        }

        // v2: chromatic extinction and the colour grid (issue 12).
        let extinction_color = match volume.extinction_color {
            None => [1.0; 3],
            Some(color) => self.extinction_color(color, density_scale, &sub("extinction_color"))?,
        };
        let color_grid = self.grid_name(volume.color_grid, &sub("color_grid"))?;

        // v2: motion blur (issue 14).
        let (velocity_grid, velocity_scale) = self.velocity(volume.velocity_grid, volume.velocity_scale, &key)?;

        let transform = self.transform(volume.transform, &key)?;
        Ok(VolumeDesc {
            file,
            density_grid,
            density_scale,
            albedo,
            phase,
            emission_grid,
            emission_scale,
            emission_color,
            extinction_color,
            color_grid,
            shader: None,
            velocity_grid,
            velocity_scale,
            transform,
            key,
        })
    }

    /// `velocity_grid` and `velocity_scale` of the volume `key` (motion blur, issue 14).
    fn velocity(&self, grid: Option<String>, scale: Option<f64>, key: &str) -> Result<(Option<String>, f64)> {
        let sub = |name| Sub(key, name);
        let velocity_grid = self.grid_name(grid, &sub("velocity_grid"))?;
        let velocity_scale = match (scale, &velocity_grid) {
            (None, _) => 1.0,
            (Some(scale), None) => {
                return Err(self.invalid(
                    &sub("velocity_scale"),
                    show(scale),
                    "no `velocity_scale` without `velocity_grid` (set it to the velocity grid's name)",
                ));
            }
            (Some(scale), Some(_)) => self.finite(scale, &sub("velocity_scale"), "a finite number (multiplies the velocities)")?,
        };
        Ok((velocity_grid, velocity_scale))
    }

    // ---- Blender's Principled Volume (issue 12) ----

    /// A volume with `shader = { kind = "principled", .. }`: the v1 optical keys are errors
    /// (the shader's keys replace them), every shader key has Blender's default.
    fn principled_volume(&self, mut volume: RawVolume, file: PathBuf, key: String) -> Result<VolumeDesc> {
        let sub = |name: &str| format!("{key}.{name}");
        let Some(shader) = volume.shader.take() else {
            return Err(self.missing(&sub("shader"), "a shader table"));
        };
        let replaced = "no v1 optical key together with `shader` (the principled shader's own keys replace \
                        density_grid, density_scale, albedo, anisotropy, phase, emission_grid, emission_scale, \
                        emission_color, extinction_color and color_grid: set them inside `shader = { .. }`)";
        let v1_keys: [(&str, Option<String>); 10] = [
            ("density_grid", volume.density_grid.as_ref().map(|n| format!("{n:?}"))),
            ("density_scale", volume.density_scale.map(show)),
            ("albedo", volume.albedo.map(show_triple)),
            ("anisotropy", volume.anisotropy.map(show)),
            ("phase", volume.phase.as_ref().map(|_| "a phase table".to_owned())),
            ("emission_grid", volume.emission_grid.as_ref().map(|n| format!("{n:?}"))),
            ("emission_scale", volume.emission_scale.map(show)),
            ("emission_color", volume.emission_color.map(show_triple)),
            ("extinction_color", volume.extinction_color.map(show_triple)),
            ("color_grid", volume.color_grid.as_ref().map(|n| format!("{n:?}"))),
        ];
        if let Some((name, Some(found))) = v1_keys.into_iter().find(|(_, v)| v.is_some()) {
            return Err(self.invalid(&sub(name), found, replaced));
        }
        let shader = self.principled(shader, &sub("shader"))?;
        let (velocity_grid, velocity_scale) = self.velocity(volume.velocity_grid, volume.velocity_scale, &key)?;
        let transform = self.transform(volume.transform, &key)?;
        Ok(VolumeDesc {
            file,
            density_grid: Some(shader.density_grid.clone()),
            density_scale: 1.0,
            albedo: [1.0; 3],
            phase: PhaseDesc::Hg { g: shader.anisotropy },
            emission_grid: None,
            emission_scale: 1.0,
            emission_color: [1.0; 3],
            extinction_color: [1.0; 3],
            color_grid: None,
            shader: Some(shader),
            velocity_grid,
            velocity_scale,
            transform,
            key,
        })
    }

    /// The keys of `shader = { kind = "principled", .. }`, with Blender's defaults.
    fn principled(&self, shader: RawShader, prefix: &str) -> Result<PrincipledDesc> {
        let key = |name: &str| format!("{prefix}.{name}");
        let kind = self.required(shader.kind, &key("kind"), "the shader's kind: \"principled\"")?;
        if kind != "principled" {
            return Err(self.invalid(
                &key("kind"),
                format!("{kind:?}"),
                "the shader's kind: \"principled\" (Blender's Principled Volume)",
            ));
        }
        let rgb = |value: Option<Triple>, name: &str, default: [f32; 3]| -> Result<[f32; 3]> {
            match value {
                None => Ok(default),
                Some(v) => self.light_rgb(v, &key(name)),
            }
        };
        let number = |value: Option<f64>, name: &str, default: f32, expected: &str| -> Result<f32> {
            let Some(v) = value else { return Ok(default) };
            if v >= 0.0 && v.is_finite() && (v as f32).is_finite() {
                Ok(v as f32)
            } else {
                Err(self.invalid(&key(name), show(v), expected))
            }
        };
        let fits = format!("a finite number >= 0 that fits a 32-bit float (at most {F32_MAX_TEXT})");
        let color = rgb(shader.color, "color", [0.5; 3])?;
        let color_grid = self.grid_name(shader.color_grid, &key("color_grid"))?;
        let density = number(shader.density, "density", 1.0, &fits)?;
        let density_grid = self
            .grid_name(shader.density_grid, &key("density_grid"))?
            .unwrap_or_else(|| "density".to_owned());
        let anisotropy = self.asymmetry(shader.anisotropy.unwrap_or(0.0), &key("anisotropy"))?;
        let absorption_color = rgb(shader.absorption_color, "absorption_color", [0.0; 3])?;
        let emission_strength = number(shader.emission_strength, "emission_strength", 0.0, &fits)?;
        let emission_color = rgb(shader.emission_color, "emission_color", [1.0; 3])?;
        if emission_color.iter().any(|c| !(c * emission_strength).is_finite()) {
            return Err(self.invalid(
                &key("emission_strength"),
                show(f64::from(emission_strength)),
                &format!("a strength whose product with `emission_color` fits a 32-bit float (at most {F32_MAX_TEXT})"),
            ));
        }
        let blackbody_intensity = number(shader.blackbody_intensity, "blackbody_intensity", 0.0, &fits)?;
        let blackbody_tint = rgb(shader.blackbody_tint, "blackbody_tint", [1.0; 3])?;
        let temperature = number(
            shader.temperature,
            "temperature",
            1000.0,
            "a temperature in kelvin: a finite number >= 0 (Blender treats negative temperatures as 0 K)",
        )?;
        let temperature_grid = self.grid_name(shader.temperature_grid, &key("temperature_grid"))?;
        Ok(PrincipledDesc {
            color,
            color_grid,
            density,
            density_grid,
            anisotropy,
            absorption_color,
            emission_strength,
            emission_color,
            blackbody_intensity,
            blackbody_tint,
            temperature,
            temperature_grid,
        })
    }

    /// `extinction_color`: three finite numbers >= 0, not all zero (that would be no medium
    /// at all: leave the volume out), whose products with `density_scale` fit an f32.
    fn extinction_color(&self, color: Triple, density_scale: f64, key: &(impl fmt::Display + ?Sized)) -> Result<[f32; 3]> {
        let expected = "three finite numbers >= 0, not all zero (per-channel factors on sigma_t)";
        if !color.iter().all(|c| *c >= 0.0 && c.is_finite()) || !color.iter().any(|c| *c > 0.0) {
            return Err(self.invalid(key, show_triple(color), expected));
        }
        let narrowed = color.map(|c| c as f32);
        if !narrowed.iter().all(|c| (c * density_scale as f32).is_finite()) {
            return Err(self.invalid(
                key,
                show_triple(color),
                &format!(
                    "factors whose products with `density_scale` = {} fit a 32-bit float (at most {F32_MAX_TEXT})",
                    show(density_scale)
                ),
            ));
        }
        Ok(narrowed)
    }

    /// A Henyey-Greenstein-style asymmetry `g`, checked after narrowing to f32
    /// (0.999999999 rounds to 1.0 as an f32).
    fn asymmetry(&self, g: f64, key: &(impl fmt::Display + ?Sized)) -> Result<f32> {
        let g_f32 = g as f32;
        if !(g.abs() < 1.0 && g_f32.abs() < 1.0) {
            return Err(self.invalid(key, show(g), "a Henyey-Greenstein g strictly between -1 and 1"));
        }
        Ok(g_f32)
    }

    /// `phase = { kind = .., .. }`: every key of the kind present, no key of another kind.
    fn phase(&self, phase: RawPhase, prefix: &str) -> Result<PhaseDesc> {
        let key = |name: &str| format!("{prefix}.{name}");
        let kind_expected = "the phase function's kind: \"hg\", \"two_lobe\", \"draine\" or \"cloud\"";
        let kind = self.required(phase.kind, &key("kind"), kind_expected)?;
        let (keys, own): (&str, &[&str]) = match kind.as_str() {
            "hg" => ("kind, g", &["g"]),
            "two_lobe" => ("kind, g1, g2, weight", &["g1", "g2", "weight"]),
            "draine" => ("kind, g, alpha", &["g", "alpha"]),
            "cloud" => ("kind, diameter", &["diameter"]),
            other => return Err(self.invalid(&key("kind"), format!("{other:?}"), kind_expected)),
        };
        let all = [
            ("g", phase.g),
            ("g1", phase.g1),
            ("g2", phase.g2),
            ("weight", phase.weight),
            ("alpha", phase.alpha),
            ("diameter", phase.diameter),
        ];
        for (name, value) in all {
            if let (Some(value), false) = (value, own.contains(&name)) {
                return Err(self.invalid(
                    &key(name),
                    show(value),
                    &format!("no `{name}` key in a {kind:?} phase (its keys are {keys})"),
                ));
            }
        }
        let g_expected = "a Henyey-Greenstein g strictly between -1 and 1";
        let asymmetry = |value: Option<f64>, name: &str| -> Result<f32> {
            let value = self.required(value, &key(name), g_expected)?;
            self.asymmetry(value, &key(name))
        };
        Ok(match kind.as_str() {
            "hg" => PhaseDesc::Hg {
                g: asymmetry(phase.g, "g")?,
            },
            "two_lobe" => {
                let g1 = asymmetry(phase.g1, "g1")?;
                let g2 = asymmetry(phase.g2, "g2")?;
                let weight_expected = "the first lobe's weight, a number in [0, 1]";
                let weight = self.required(phase.weight, &key("weight"), weight_expected)?;
                if !(0.0..=1.0).contains(&weight) {
                    return Err(self.invalid(&key("weight"), show(weight), weight_expected));
                }
                PhaseDesc::TwoLobe {
                    g1,
                    g2,
                    weight: weight as f32,
                }
            }
            "draine" => {
                let g = asymmetry(phase.g, "g")?;
                let alpha_expected = "Draine's alpha, a finite number >= 0 that fits a 32-bit float";
                let alpha = self.required(phase.alpha, &key("alpha"), alpha_expected)?;
                if !(alpha >= 0.0 && (alpha as f32).is_finite()) {
                    return Err(self.invalid(&key("alpha"), show(alpha), alpha_expected));
                }
                PhaseDesc::Draine { g, alpha: alpha as f32 }
            }
            _ => {
                let diameter_expected = "a water droplet diameter in micrometres, in (0, 50] (the range of Jendersie & d'Eon's fit)";
                let diameter = self.required(phase.diameter, &key("diameter"), diameter_expected)?;
                if !(diameter > 0.0 && diameter <= 50.0 && diameter as f32 > 0.0) {
                    return Err(self.invalid(&key("diameter"), show(diameter), diameter_expected));
                }
                PhaseDesc::Cloud { diameter: diameter as f32 }
            }
        })
    }

    fn mesh(&self, mesh: RawMesh, key: String) -> Result<MeshDesc> {
        let file_key = format!("{key}.file");
        let file_expected = "the path of a .gltf or .glb file";
        let file = self.required(mesh.file, &file_key, file_expected)?;
        let is_gltf = Path::new(&file)
            .extension()
            .and_then(|extension| extension.to_str())
            .is_some_and(|extension| extension.eq_ignore_ascii_case("gltf") || extension.eq_ignore_ascii_case("glb"));
        if !is_gltf {
            return Err(self.invalid(&file_key, format!("{file:?}"), file_expected));
        }
        let file = self.existing_frame_file(&file, &file_key)?;
        let transform = self.transform(mesh.transform, &key)?;
        let base_color_override = match mesh.material {
            None => None,
            Some(material) => {
                let color_key = format!("{key}.material.base_color");
                let color = self.required(material.base_color, &color_key, "three numbers in [0, 1] (linear RGB albedo)")?;
                Some(self.unit_rgb(color, &color_key)?)
            }
        };
        Ok(MeshDesc {
            file,
            transform,
            base_color_override,
            key,
        })
    }
}

/// Animation and frame patterns (v2, issue 14).
impl Checker<'_> {
    /// `[animation]`; `frame_override` is the loader's frame (it wins over `frame`).
    fn animation(&self, animation: RawAnimation) -> Result<AnimationDesc> {
        let frame = match animation.frame {
            None => None,
            Some(frame) => Some(
                u64::try_from(frame)
                    .ok()
                    .ok_or_else(|| self.invalid("animation.frame", frame.to_string(), "a whole frame number >= 0"))?,
            ),
        };
        // Bounded on both sides: a tiny fps turns the shutter into aeons of motion (majorants
        // dilated over the whole index range: an unbounded render), a huge one is no frame rate.
        let fps_expected = "frames per second between 0.01 and 1000000";
        let fps = animation.fps.unwrap_or(24.0);
        if !(0.01..=1.0e6).contains(&fps) {
            return Err(self.invalid("animation.fps", show(fps), fps_expected));
        }
        let shutter = animation.shutter.unwrap_or([0.0, 0.0]);
        let [open, close] = shutter;
        let bound = AnimationDesc::MAX_SHUTTER;
        if !(open.abs() <= bound && close.abs() <= bound && open <= close) {
            return Err(self.invalid(
                "animation.shutter",
                show_list(&shutter),
                "[open, close]: two finite numbers of frames relative to `frame`, open <= close, each at most 1000 in magnitude ([0, 0]: no blur)",
            ));
        }
        Ok(AnimationDesc { frame, fps, shutter })
    }

    /// `relative` with its `#` run replaced by the frame; unchanged without one. Two runs,
    /// or a run without a frame, are errors naming `key`.
    fn frame_path(&self, relative: &str, key: &str) -> Result<String> {
        Ok(self
            .frame_pattern(relative, key)?
            .map_or_else(|| relative.to_owned(), |(_, path)| path))
    }

    /// The `#` run of `relative` and the path at the frame, `None` without a run.
    fn frame_pattern(&self, relative: &str, key: &(impl fmt::Display + ?Sized)) -> Result<Option<(crate::frames::FramePattern, String)>> {
        match crate::frames::find_pattern(relative) {
            Ok(None) => Ok(None),
            Err(runs) => Err(self.invalid(
                key,
                format!("{relative:?}"),
                &format!("a path with at most one run of `#` (the frame number's place); this one has {runs}"),
            )),
            Ok(Some(pattern)) => match self.frame {
                Some(frame) => Ok(Some((pattern, pattern.substitute(relative, frame)))),
                None => Err(self.invalid(
                    key,
                    format!("{relative:?}"),
                    "a frame to replace the `#` run with: set `frame` in [animation] or pass --frame",
                )),
            },
        }
    }

    /// [`Self::existing_file`] after the frame pattern: a missing frame's file names the
    /// frame and the frames present.
    fn existing_frame_file(&self, relative: &str, key: &(impl fmt::Display + ?Sized)) -> Result<PathBuf> {
        let Some((pattern, path)) = self.frame_pattern(relative, key)? else {
            return self.existing_file(relative, key);
        };
        let file = self.resolve(&path, key)?;
        match self.check_regular_file(&file) {
            Ok(()) => Ok(file),
            Err(problem) => Err(SceneError::MissingFrame {
                path: self.path.to_path_buf(),
                key: key.to_string(),
                frame: self.frame.unwrap_or_default(),
                pattern: relative.to_owned(),
                file,
                problem,
                present: crate::frames::describe_present(&pattern.present(self.base, relative, 100_000)),
            }),
        }
    }
}
