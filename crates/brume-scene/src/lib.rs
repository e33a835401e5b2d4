//! brume-scene: reads Brume scene files (TOML or JSON, one schema) and validates them.
//!
//! This crate owns the scene-file contract (`docs/scene-format.md`): parsing with key
//! paths, defaults, resolving paths against the scene's folder, and rejecting every value
//! the renderer could not give a meaning to — with an error naming the file, the key and
//! what was expected. It does no rendering and reads no asset files (it only checks they
//! are readable regular files, saying what a path is otherwise); turning a [`SceneDesc`]
//! into render objects is `build`'s job, which decodes each distinct (file, grid) once.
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
