//! The validated scene description: what a scene file says, with every default filled in,
//! every path resolved against the scene's folder and every value checked.
//!
//! These types carry no behaviour beyond [`TransformDesc::to_matrix`]; turning them into
//! render objects (opening VDB and glTF files, building media) is the job of `build`.

use std::path::{Path, PathBuf};

use glam::{DMat4, DQuat, DVec3};

/// A whole scene, as loaded by [`crate::load_scene`] or [`crate::parse_scene_str`].
#[derive(Debug, Clone, PartialEq)]
pub struct SceneDesc {
    /// The scene file this description came from (as given to the loader, not canonicalised).
    pub source: PathBuf,
    /// Image size, sample count, seed and output file (`[film]`).
    pub film: FilmDesc,
    /// The camera (`[camera]`).
    pub camera: CameraDesc,
    /// Which estimator renders the image (`[integrator]`; defaults when the table is absent).
    pub integrator: IntegratorDesc,
    /// Constant radiance from every direction (`[environment]`); `None` means black.
    pub environment: Option<EnvironmentDesc>,
    /// Delta lights (`[[lights]]`), in file order.
    pub lights: Vec<LightDesc>,
    /// Participating media (`[[volumes]]`), in file order.
    pub volumes: Vec<VolumeDesc>,
    /// Surfaces from glTF files (`[[meshes]]`), in file order.
    pub meshes: Vec<MeshDesc>,
    /// v2: `[animation]` (issue 14); `None` when the table is absent and the loader was
    /// given no frame (with a frame and no table: that frame, 24 fps, a closed shutter).
    pub animation: Option<AnimationDesc>,
    /// The grids being decoded ahead of the build (issue 17; `crate::prefetch`): equal in
    /// every description, so it does not change what a scene is.
    pub(crate) prefetch: crate::prefetch::Prefetch,
}

/// The frame, frame rate and shutter (`[animation]`, v2, issue 14).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnimationDesc {
    /// The frame rendered: the loader's frame (the command line's `--frame`) if given, else
    /// `animation.frame`; `None` when neither is (then no path may hold a `#` pattern).
    pub frame: Option<u64>,
    /// Frames per second, positive and finite; default 24.
    pub fps: f64,
    /// Shutter open and close in frames relative to `frame`, `open <= close`, each at most
    /// [`AnimationDesc::MAX_SHUTTER`] in magnitude; default `[0, 0]` (no blur).
    pub shutter: [f64; 2],
}

impl AnimationDesc {
    /// The largest shutter bound, in frames.
    pub const MAX_SHUTTER: f64 = 1000.0;

    /// The shutter in seconds relative to the frame, `None` when it is closed (`[0, 0]`,
    /// or any open == close: no blur).
    pub fn shutter_seconds(&self) -> Option<(f64, f64)> {
        let [open, close] = self.shutter;
        (open < close).then(|| (open / self.fps, close / self.fps))
    }
}

/// The image to produce (`[film]`).
#[derive(Debug, Clone, PartialEq)]
pub struct FilmDesc {
    /// Width in pixels, 1 ..= 65536.
    pub width: u32,
    /// Height in pixels, 1 ..= 65536.
    pub height: u32,
    /// Samples per pixel, at least 1.
    pub spp: u32,
    /// Seed of the random sequence; default 0. Same scene, seed and spp give the same image.
    pub seed: u64,
    /// Output EXR path, resolved against the scene's folder; the command line's `-o` wins.
    pub output: Option<PathBuf>,
    /// The pixel filter; default [`FilterDesc::Box`].
    pub filter: FilterDesc,
    /// Extra EXR layers (`film.aovs`, v2), each at most once, in the file's order.
    pub aovs: Vec<brume_render::Aov>,
    /// Which numbers the samples use (`film.sampler`, an extension): stratified Sobol
    /// dimensions (default) or the independent stream of every earlier release.
    pub sampler: brume_render::sampler::SamplerKind,
}

/// The camera (`[camera]`). The view direction `look_at - position` is non-zero and not
/// parallel to `up`. `position`, `look_at` and `up` are in the camera rig's space, which
/// `transform` (a rigid motion) maps to the world; without a transform they are world-space.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraDesc {
    /// Eye (lens centre) position (metres). Default with a transform: the origin.
    pub position: [f64; 3],
    /// A point the camera looks at; the image centre. Default with a transform: `[0, 0, -1]`.
    pub look_at: [f64; 3],
    /// Approximate up direction (need not be unit length or orthogonal to the view).
    /// Default with a transform: `[0, 1, 0]`.
    pub up: [f64; 3],
    /// Perspective (`fov_y`) or orthographic (`height`).
    pub projection: ProjectionDesc,
    /// `aperture_radius` > 0 with its `focus_distance`; `None` for a pinhole.
    pub lens: Option<ThinLensDesc>,
    /// Rig to world: rotation and translation only (a uniform scale of 1).
    pub transform: TransformDesc,
}

impl CameraDesc {
    /// World-space `(position, look_at, up)`: the rig's look-at frame moved by `transform`.
    pub fn world_frame(&self) -> (DVec3, DVec3, DVec3) {
        let (position, look_at, up) = (DVec3::from(self.position), DVec3::from(self.look_at), DVec3::from(self.up));
        if self.transform == TransformDesc::IDENTITY {
            return (position, look_at, up);
        }
        let m = self.transform.to_matrix();
        (m.transform_point3(position), m.transform_point3(look_at), m.transform_vector3(up))
    }
}

/// How the camera projects (`camera.kind`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ProjectionDesc {
    /// `kind = "perspective"` (the default, v1).
    Perspective {
        /// Vertical field of view in degrees, in the open interval (0, 180).
        fov_y: f64,
    },
    /// `kind = "orthographic"` (v2).
    Orthographic {
        /// The film's height in metres, positive and finite.
        height: f64,
    },
}

/// A thin lens (`aperture_radius` > 0, perspective cameras only).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThinLensDesc {
    /// Lens radius in metres, positive and finite.
    pub aperture_radius: f64,
    /// Distance to the focal plane along the view axis, metres, positive and finite.
    pub focus_distance: f64,
}

/// The pixel filter (`film.filter`, v2); each parameter in [`FilterDesc::PARAMETER_RANGE`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FilterDesc {
    /// `kind = "box"`: one pixel wide (the default, v1).
    Box,
    /// `kind = "gaussian"`: Mitsuba 3's, radius `4 stddev`, separable.
    Gaussian {
        /// Standard deviation in pixels.
        stddev: f64,
    },
    /// `kind = "blackman_harris"`: Cycles', spanning `2 width` pixels, separable.
    BlackmanHarris {
        /// Cycles' filter width in pixels.
        width: f64,
    },
}

impl FilterDesc {
    /// The accepted range of `stddev` and `width`, in pixels.
    pub const PARAMETER_RANGE: std::ops::RangeInclusive<f64> = 0.001..=1000.0;
}

/// Which light-transport estimator renders the image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum IntegratorKind {
    /// `"volpath"`: unbiased delta tracking + ratio tracking with next-event estimation.
    VolPath,
    /// `"raymarch"`: fixed-step ray marching, single scattering only (biased by the step).
    RayMarch,
}

/// The integrator and its parameters (`[integrator]`).
#[derive(Debug, Clone, PartialEq)]
pub struct IntegratorDesc {
    /// The estimator.
    pub kind: IntegratorKind,
    /// Longest path, counted as in Mitsuba 3 (1 = emission seen directly, 2 = single
    /// scattering). At least 1; `u32::MAX` means unlimited (`-1` in the file).
    pub max_depth: u32,
    /// Ray-march step in voxels of the volume being marched; positive and finite.
    /// Default 0.5. Parsed for every kind, used only by [`IntegratorKind::RayMarch`].
    pub step: f64,
    /// Extension `emission_nee`: whether volpath samples emissive media as lights for
    /// next-event estimation (MIS-weighted with delta tracking's gathering). Default true;
    /// without emission it changes nothing. Ignored by [`IntegratorKind::RayMarch`].
    pub emission_nee: bool,
}

impl IntegratorDesc {
    /// The value of `max_depth` that means "no limit" (`-1` in a scene file).
    pub const UNLIMITED_DEPTH: u32 = u32::MAX;

    /// A `max_depth` as written in a scene file or given on the command line: at least 1,
    /// or `-1` for [`Self::UNLIMITED_DEPTH`]; `None` for anything else.
    pub fn max_depth_from(value: i64) -> Option<u32> {
        match value {
            -1 => Some(Self::UNLIMITED_DEPTH),
            depth => u32::try_from(depth).ok().filter(|depth| *depth >= 1),
        }
    }

    /// The integrator used when a scene has no `[integrator]` table: volpath, depth 64.
    pub const DEFAULT: Self = Self {
        kind: IntegratorKind::VolPath,
        max_depth: 64,
        step: 0.5,
        emission_nee: true,
    };
}

impl Default for IntegratorDesc {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// The environment (`[environment]`): a constant radiance or (v2) a map.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvironmentDesc {
    /// Linear RGB radiance arriving from every direction; each component finite and >= 0.
    /// Zero when `map` is given (the two exclude each other).
    pub radiance: [f32; 3],
    /// v2: an equirectangular radiance map replacing `radiance`.
    pub map: Option<EnvMapDesc>,
}

/// An equirectangular environment map (`[environment] map = ...`).
#[derive(Debug, Clone, PartialEq)]
pub struct EnvMapDesc {
    /// The linear EXR or Radiance `.hdr` file, resolved against the scene's folder; it
    /// existed when the scene loaded.
    pub file: PathBuf,
    /// Multiplies the map's radiance; finite and >= 0 (default 1).
    pub scale: f32,
    /// Rotation about +Y in degrees, right-handed (default 0).
    pub rotate_y: f64,
}

/// The file formats an environment map may have, told by the file's extension (any case).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MapFormat {
    /// OpenEXR (`.exr`), linear.
    Exr,
    /// Radiance RGBE (`.hdr`, `.pic`), linear.
    Radiance,
}

impl MapFormat {
    /// The format of `path` by its extension, if it is one a map may have.
    pub fn of(path: &Path) -> Option<Self> {
        let extension = path.extension()?.to_str()?.to_ascii_lowercase();
        match extension.as_str() {
            "exr" => Some(Self::Exr),
            "hdr" | "pic" => Some(Self::Radiance),
            _ => None,
        }
    }
}

/// A delta light (`[[lights]]`).
#[derive(Debug, Clone, PartialEq)]
pub enum LightDesc {
    /// `kind = "directional"`: a sun at infinity.
    Directional {
        /// The direction the light travels, from the light into the scene; non-zero, not
        /// normalised (normalise before use).
        direction: [f64; 3],
        /// Irradiance (W/m^2) on a plane facing the light; each component finite and >= 0.
        irradiance: [f32; 3],
    },
    /// `kind = "point"`: an isotropic point light.
    Point {
        /// World-space position (metres).
        position: [f64; 3],
        /// Radiant intensity (W/sr); each component finite and >= 0.
        intensity: [f32; 3],
    },
    /// v2: `kind = "directional"` with `angle > 0`: a sun with an angular diameter.
    Sun {
        /// As [`LightDesc::Directional`]'s.
        direction: [f64; 3],
        /// Irradiance (W/m^2) on a plane facing the sun, spread uniformly over its disc.
        irradiance: [f32; 3],
        /// Angular diameter in degrees, in (0, 180).
        angle: f64,
    },
    /// v2: `kind = "sphere"`: a spherical area light, opaque, reflecting nothing.
    Sphere {
        /// Centre (metres).
        position: [f64; 3],
        /// Radius (metres), positive and finite.
        radius: f64,
        /// Uniform emitted radiance (W/(m^2 sr)); each component finite and >= 0.
        radiance: [f32; 3],
    },
    /// v2: `kind = "spot"`: Mitsuba 3's spot light.
    Spot {
        /// Position (metres).
        position: [f64; 3],
        /// The point the axis aims at (distinct from `position`).
        look_at: [f64; 3],
        /// Intensity on the axis (W/sr); each component finite and >= 0.
        intensity: [f32; 3],
        /// Half-angle in degrees beyond which nothing is emitted, in (0, 180).
        cutoff_angle: f64,
        /// Half-angle in degrees of full intensity, in [0, cutoff_angle].
        beam_width: f64,
    },
}

/// An affine transform from an object's space to the world (`transform = { .. }`). The
/// identity when a scene gives no `transform`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TransformDesc {
    /// `translate`, `rotate` / `rotate_y`, `scale`: scale first, then rotate (X, then Y,
    /// then Z, each right-handed about the world axis), then translate.
    Components {
        /// Translation in metres.
        translate: [f64; 3],
        /// Euler angles in degrees about X, Y, Z, applied in that order; `rotate_y = a` (v1)
        /// is `[0, a, 0]`. Right-handed: +90 about +Y takes +X to -Z.
        rotate: [f64; 3],
        /// Scale per axis, each positive and finite with a finite reciprocal; a uniform
        /// `scale = s` (v1) is `[s, s, s]`.
        scale: [f64; 3],
    },
    /// `matrix`: a 4x4 matrix for column vectors, row-major as written (`m[4 * row + col]`);
    /// finite, last row (0, 0, 0, 1), upper 3x3 invertible.
    Matrix([f64; 16]),
}

impl TransformDesc {
    /// The identity transform.
    pub const IDENTITY: Self = Self::Components {
        translate: [0.0; 3],
        rotate: [0.0; 3],
        scale: [1.0; 3],
    };

    /// A v1 transform: uniform `scale`, then `rotate_y` degrees about +Y, then `translate`.
    pub const fn v1(translate: [f64; 3], rotate_y: f64, scale: f64) -> Self {
        Self::Components {
            translate,
            rotate: [0.0, rotate_y, 0.0],
            scale: [scale; 3],
        }
    }

    /// The object-to-world matrix `T * R * S` for column vectors (`world = M * object`),
    /// `R = R_z * R_y * R_x`. A rotation about Y alone is built exactly as v1 built it, so
    /// v1 scenes keep their bits.
    pub fn to_matrix(&self) -> DMat4 {
        match *self {
            TransformDesc::Components { translate, rotate, scale } => {
                let [rx, ry, rz] = rotate;
                let rotation = if rx == 0.0 && rz == 0.0 {
                    DQuat::from_rotation_y(ry.to_radians())
                } else {
                    DQuat::from_rotation_z(rz.to_radians())
                        * DQuat::from_rotation_y(ry.to_radians())
                        * DQuat::from_rotation_x(rx.to_radians())
                };
                DMat4::from_scale_rotation_translation(DVec3::from_array(scale), rotation, DVec3::from_array(translate))
            }
            TransformDesc::Matrix(rows) => DMat4::from_cols_array(&rows).transpose(),
        }
    }
}

impl Default for TransformDesc {
    fn default() -> Self {
        Self::IDENTITY
    }
}

/// A participating medium read from a VDB file (`[[volumes]]`).
///
/// `sigma_t(x) = density_scale * max(density(x), 0)`, `sigma_s = albedo * sigma_t`,
/// `Le(x) = emission_scale * emission_color * max(emission(x), 0)` per metre.
#[derive(Debug, Clone, PartialEq)]
pub struct VolumeDesc {
    /// The VDB file, resolved against the scene's folder; it existed when the scene loaded.
    pub file: PathBuf,
    /// Name of the density grid. `None`: the grid named `density`, or else the file's only
    /// float grid (resolved when the file is opened, not here).
    pub density_grid: Option<String>,
    /// Multiplier from grid value to extinction (1/m); finite and >= 0.
    pub density_scale: f64,
    /// Single-scattering albedo per channel, each in [0, 1].
    pub albedo: [f32; 3],
    /// The phase function: `phase = { .. }`, or v1's `anisotropy = g` as [`PhaseDesc::Hg`]
    /// (default: isotropic, `Hg { g: 0 }`).
    pub phase: PhaseDesc,
    /// Name of the emission grid; `None` means the volume does not emit.
    pub emission_grid: Option<String>,
    /// Emission multiplier, finite and >= 0; default 1 (only with `emission_grid`).
    pub emission_scale: f32,
    /// Emission colour, each component finite and >= 0; default [1, 1, 1].
    pub emission_color: [f32; 3],
    /// v2: per-channel factor on sigma_t (chromatic extinction), each component finite and
    /// >= 0, not all zero; default [1, 1, 1] (grey). `sigma_t,c = density_scale * density *
    /// extinction_color[c]`; the product with `density_scale` fits an f32.
    pub extinction_color: [f32; 3],
    /// v2: name of a vec3 grid multiplying `albedo` voxel by voxel (clamped to [0, 1]).
    pub color_grid: Option<String>,
    /// v2: Blender's Principled Volume (`shader = { kind = "principled", .. }`). With it the
    /// v1 optical keys above are unused (they hold their defaults: the file may not set them).
    pub shader: Option<PrincipledDesc>,
    /// v2 (issue 14): name of the vec3 velocity grid that motion-blurs the volume.
    pub velocity_grid: Option<String>,
    /// v2 (issue 14): multiplier on the velocities, finite; default 1.
    pub velocity_scale: f64,
    /// Volume space (the grid's own VDB transform applied) to world.
    pub transform: TransformDesc,
    /// Where this volume sits in the scene file, e.g. `volumes[0]`, for error messages.
    pub key: String,
}

/// `shader = { kind = "principled", .. }`: Blender's Principled Volume, every input with
/// Blender's default (see docs/scene-format.md). Colours are linear RGB, each component
/// finite and >= 0; numbers finite.
#[derive(Debug, Clone, PartialEq)]
pub struct PrincipledDesc {
    /// `color` (default [0.5, 0.5, 0.5]): the scattering colour.
    pub color: [f32; 3],
    /// `color_grid`: a vec3 grid multiplying `color` (none: the factor 1).
    pub color_grid: Option<String>,
    /// `density` (default 1), >= 0.
    pub density: f32,
    /// `density_grid` (default "density").
    pub density_grid: String,
    /// `anisotropy` (default 0): Henyey-Greenstein g in (-1, 1).
    pub anisotropy: f32,
    /// `absorption_color` (default [0, 0, 0]).
    pub absorption_color: [f32; 3],
    /// `emission_strength` (default 0), >= 0.
    pub emission_strength: f32,
    /// `emission_color` (default [1, 1, 1]).
    pub emission_color: [f32; 3],
    /// `blackbody_intensity` (default 0), >= 0.
    pub blackbody_intensity: f32,
    /// `blackbody_tint` (default [1, 1, 1]).
    pub blackbody_tint: [f32; 3],
    /// `temperature` (default 1000), kelvin, >= 0.
    pub temperature: f32,
    /// `temperature_grid`: a float grid multiplying `temperature` (none: the factor 1).
    pub temperature_grid: Option<String>,
}

/// A volume's phase function (`phase = { kind = .. }`). Every `g` is in (-1, 1) after
/// narrowing to `f32` (as v1's `anisotropy`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PhaseDesc {
    /// Henyey-Greenstein with asymmetry `g`.
    Hg {
        /// Asymmetry.
        g: f32,
    },
    /// `weight * HG(g1) + (1 - weight) * HG(g2)`, `weight` in [0, 1].
    TwoLobe {
        /// The first lobe's asymmetry.
        g1: f32,
        /// The second lobe's asymmetry.
        g2: f32,
        /// The first lobe's weight.
        weight: f32,
    },
    /// Draine (2003) with asymmetry `g` and `alpha` >= 0.
    Draine {
        /// Asymmetry of the HG factor.
        g: f32,
        /// Weight of the cos² term, finite and >= 0.
        alpha: f32,
    },
    /// Jendersie & d'Eon (2023): the HG + Draine fit to Mie scattering by water droplets of
    /// `diameter` micrometres, in (0, 50].
    Cloud {
        /// Droplet diameter, micrometres.
        diameter: f32,
    },
}

/// Surfaces from a glTF file (`[[meshes]]`).
#[derive(Debug, Clone, PartialEq)]
pub struct MeshDesc {
    /// The `.gltf` or `.glb` file, resolved against the scene's folder; it existed when
    /// the scene loaded.
    pub file: PathBuf,
    /// Applied after the file's own node transforms.
    pub transform: TransformDesc,
    /// `material.base_color`: replaces every material's base colour (Lambertian albedo,
    /// each component in [0, 1]) when given.
    pub base_color_override: Option<[f32; 3]>,
    /// Where this mesh sits in the scene file, e.g. `meshes[0]`, for error messages.
    pub key: String,
}
