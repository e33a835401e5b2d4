//! Surface data: triangle meshes in world space, Lambertian materials, textures.
//!
//! Built by `brume-scene` from glTF files; the integrators read them through
//! [`crate::scene::Scene`]. Colours are linear Rec.709.

use std::sync::Arc;

use glam::{Mat3, Vec2, Vec3};

/// How texture coordinates outside [0, 1] wrap (glTF sampler modes).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Wrap {
    /// Tile.
    #[default]
    Repeat,
    /// Clamp to the edge texel.
    ClampToEdge,
    /// Tile, mirroring every other copy.
    MirroredRepeat,
}

/// A texture of linear RGB texels, sampled bilinearly.
#[derive(Clone, Debug)]
pub struct Texture {
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// Row-major texels, row 0 at the top (v = 0, glTF's convention).
    pub texels: Vec<Vec3>,
    /// Wrap mode along u.
    pub wrap_u: Wrap,
    /// Wrap mode along v.
    pub wrap_v: Wrap,
    /// `KHR_texture_transform` as a matrix: `uv' = transform * [u, v, 1]`.
    pub transform: Mat3,
}

fn wrap_index(i: i64, n: u32, mode: Wrap) -> usize {
    let n = i64::from(n.max(1));
    let j = match mode {
        Wrap::Repeat => i.rem_euclid(n),
        Wrap::ClampToEdge => i.clamp(0, n - 1),
        Wrap::MirroredRepeat => {
            let period = 2 * n;
            let k = i.rem_euclid(period);
            if k < n { k } else { period - 1 - k }
        }
    };
    j as usize
}

impl Texture {
    /// Bilinear lookup at texture coordinate `uv` (texel centres at half-integers).
    pub fn sample(&self, uv: Vec2) -> Vec3 {
        if self.texels.is_empty() || self.width == 0 || self.height == 0 {
            return Vec3::ZERO;
        }
        let t = self.transform * uv.extend(1.0);
        let x = t.x * self.width as f32 - 0.5;
        let y = t.y * self.height as f32 - 0.5;
        if !(x.is_finite() && y.is_finite()) {
            return Vec3::ZERO;
        }
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (x0, y0) = (x0 as i64, y0 as i64);
        let texel = |xi: i64, yi: i64| {
            let (u, v) = (wrap_index(xi, self.width, self.wrap_u), wrap_index(yi, self.height, self.wrap_v));
            self.texels.get(v * self.width as usize + u).copied().unwrap_or(Vec3::ZERO)
        };
        let top = texel(x0, y0) * (1.0 - fx) + texel(x0 + 1, y0) * fx;
        let bottom = texel(x0, y0 + 1) * (1.0 - fx) + texel(x0 + 1, y0 + 1) * fx;
        top * (1.0 - fy) + bottom * fy
    }
}

/// A Lambertian surface material, optionally emissive (an area light).
#[derive(Clone, Debug)]
pub struct Material {
    /// Diffuse albedo factor (glTF `baseColorFactor` RGB).
    pub base_color: Vec3,
    /// Multiplies `base_color` where present (glTF base colour texture, sRGB-decoded).
    pub base_color_texture: Option<Arc<Texture>>,
    /// Emitted radiance (glTF `emissiveFactor` x `KHR_materials_emissive_strength`).
    pub emission: Vec3,
    /// Multiplies `emission` where present.
    pub emissive_texture: Option<Arc<Texture>>,
    /// Two-sided surfaces reflect (and emit) on both sides; one-sided ones only on the
    /// side their geometric normal faces.
    pub double_sided: bool,
}

impl Material {
    /// Albedo at texture coordinate `uv`.
    pub fn albedo(&self, uv: Vec2) -> Vec3 {
        match &self.base_color_texture {
            Some(t) => self.base_color * t.sample(uv),
            None => self.base_color,
        }
    }

    /// Emitted radiance at `uv` (before the one-sidedness check).
    pub fn emitted(&self, uv: Vec2) -> Vec3 {
        match &self.emissive_texture {
            Some(t) => self.emission * t.sample(uv),
            None => self.emission,
        }
    }

    /// Whether the material can emit at all.
    pub fn is_emissive(&self) -> bool {
        self.emission != Vec3::ZERO
    }
}

/// A triangle mesh in world space.
#[derive(Clone, Debug)]
pub struct Mesh {
    /// Vertex positions, world space.
    pub positions: Vec<Vec3>,
    /// Per-vertex shading normals (unit, world space), if the file has them.
    pub normals: Option<Vec<Vec3>>,
    /// Per-vertex texture coordinates (uv0), if the file has them.
    pub uvs: Option<Vec<Vec2>>,
    /// Triangles as vertex indices (validated in range).
    pub indices: Vec<[u32; 3]>,
    /// Index into the scene's materials.
    pub material: u32,
    /// Where it came from, for messages: `meshes[0] (floor.gltf) mesh 0 primitive 0`.
    pub label: String,
}
