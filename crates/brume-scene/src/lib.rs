//! brume-scene: reads Brume scene files (TOML or JSON, one schema) and validates them.
//!
//! This crate owns the scene-file contract (`docs/scene-format.md`): parsing with key
//! paths, defaults, resolving paths against the scene's folder, and rejecting every value
//! the renderer could not give a meaning to — with an error naming the file, the key and
//! what was expected. It does no rendering, and validation reads no asset files (it only
//! checks they are readable regular files, saying what a path is otherwise); turning a
//! [`SceneDesc`] into render objects is `build`'s job, which decodes each distinct (file,
//! grid) once. To save the build's wait, loading a TOML scene starts decoding each distinct
//! VDB file's density grid on rayon's pool as soon as a `[[volumes]]` table names it, while
//! the rest of the file is read; the build takes the result, and any failure there is left
//! to the build to report as before (`prefetch.rs`, issue 17).
//!
//! ```no_run
//! let scene = brume_scene::load_scene(std::path::Path::new("scenes/cloud_sky.toml"))?;
//! println!("{} x {}", scene.film.width, scene.film.height);
//! # Ok::<(), brume_scene::SceneError>(())
//! ```

#![forbid(unsafe_code)]

pub mod build;
pub mod desc;
pub mod error;
pub mod frames;
pub mod gltf;
pub mod load;

mod prefetch;
mod raw;
mod toml_tree;
mod validate;

pub use desc::PrincipledDesc;
pub use desc::{
    AnimationDesc, CameraDesc, EnvMapDesc, EnvironmentDesc, FilmDesc, FilterDesc, IntegratorDesc, IntegratorKind, LightDesc, MeshDesc,
    PhaseDesc, ProjectionDesc, SceneDesc, ThinLensDesc, TransformDesc, VolumeDesc,
};
pub use error::SceneError;
pub use load::{SceneFormat, load_scene, load_scene_frame, parse_scene_str, parse_scene_str_frame, parse_scene_value};
