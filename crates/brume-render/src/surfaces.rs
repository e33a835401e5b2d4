//! The scene's surfaces: one triangle BVH over every mesh, surface hits with their
//! shading frame, and area-light sampling over the emissive triangles.

use brume_bvh::{TriangleBvh, offset_ray_origin};
use glam::{DVec3, Vec2, Vec3};

use crate::Ray;
use crate::surface::{Material, Mesh};

/// A surface hit, with what shading needs.
#[derive(Clone, Copy, Debug)]
pub struct SurfaceHit {
    /// Ray parameter of the hit.
    pub t: f64,
    /// Hit point (world, f64).
    pub p: DVec3,
    /// Unit geometric normal from the triangle's winding (front side).
    pub n_geo: DVec3,
    /// Unit shading normal (interpolated vertex normals, or the geometric normal), on the
    /// same side as `n_geo`.
    pub n_shade: DVec3,
    /// Texture coordinate.
    pub uv: Vec2,
    /// Material index.
    pub material: u32,
}

/// A point sampled on an emissive triangle.
#[derive(Clone, Copy, Debug)]
pub struct EmitterSample {
    /// The point.
    pub p: DVec3,
    /// Unit geometric normal (front side).
    pub n: DVec3,
    /// Emitted radiance toward the shading point (zero from the back of one-sided emitters).
    pub le: Vec3,
    /// Density with respect to area, selection of the triangle included.
    pub pdf_area: f64,
}

/// Meshes, materials, the BVH and the emitter distribution.
#[derive(Debug)]
pub struct Surfaces {
    meshes: Vec<Mesh>,
    materials: Vec<Material>,
    bvh: TriangleBvh,
    /// BVH primitive id → (mesh, triangle).
    prims: Vec<(u32, u32)>,
    /// Emissive primitives and the CDF of area × mean emitted radiance over them.
    emitters: Vec<u32>,
    emitter_cdf: Vec<f64>,
    emitter_total: f64,
    /// Bounding sphere of the emitters (for light-selection weights).
    emitter_centre: DVec3,
    emitter_radius: f64,
    /// A box around every triangle the BVH can hit, padded (see [`Surfaces::may_hit`]);
    /// `None` when no triangle has finite vertices.
    bounds: Option<(DVec3, DVec3)>,
}

/// Up to this many triangles the queries test each one instead of walking the BVH: the
/// walk's setup (its ray, its stack) costs more than a few triangle tests, and the answer
/// is the same (`TriangleBvh::intersect` must return `intersect_brute_force`'s hit, ties
/// to the lower id: tests/tests/bvh_triangles.rs). A scene's floor is two triangles.
/// (This choice, like the box test, is the renderer's: brume-bvh's queries stay the one
/// traversal its tests and benches count nodes of and compare with Embree.)
const BRUTE_FORCE_TRIANGLES: usize = 4;

/// Relative slack of [`Surfaces::may_hit`]: the box grows by this share of its size and
/// coordinates, and the ray's interval through it by this share of its ends. The slab
/// test's rounding is ~1e-16 relative, so a ray the BVH can hit always passes.
const BOUNDS_SLACK: f64 = 1e-9;

fn triangle_area(v: &[Vec3; 3]) -> f64 {
    let (a, b, c) = (v[0].as_dvec3(), v[1].as_dvec3(), v[2].as_dvec3());
    0.5 * (b - a).cross(c - a).length()
}

impl Surfaces {
    /// Builds the BVH over `meshes` (whose `material` fields index `materials`).
    pub fn new(meshes: Vec<Mesh>, materials: Vec<Material>) -> Self {
        let mut tris = Vec::new();
        let mut prims = Vec::new();
        for (mi, mesh) in meshes.iter().enumerate() {
            for (ti, idx) in mesh.indices.iter().enumerate() {
                let v = idx.map(|i| mesh.positions.get(i as usize).copied().unwrap_or(Vec3::NAN));
                tris.push(v);
                prims.push((mi as u32, ti as u32));
            }
        }
        let mut emitters = Vec::new();
        let mut emitter_cdf = Vec::new();
        let mut total = 0.0;
        let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
        for (prim, v) in tris.iter().enumerate() {
            let (mi, _) = prims[prim];
            let Some(mat) = materials.get(meshes[mi as usize].material as usize) else {
                continue;
            };
            if !mat.is_emissive() {
                continue;
            }
            let area = triangle_area(v);
            let power = area * f64::from(mat.emission.element_sum()) / 3.0;
            if !(power > 0.0 && power.is_finite()) {
                continue;
            }
            total += power;
            emitters.push(prim as u32);
            emitter_cdf.push(total);
            for p in v {
                lo = lo.min(p.as_dvec3());
                hi = hi.max(p.as_dvec3());
            }
        }
        // (Triangles with a non-finite vertex are never hit: the BVH leaves them out.)
        let finite = tris.iter().filter(|v| v.iter().all(|p| p.is_finite()));
        let bounds = finite
            .flat_map(|v| v.map(|p| p.as_dvec3()))
            .fold(None, |b: Option<(DVec3, DVec3)>, p| {
                Some(b.map_or((p, p), |(lo, hi)| (lo.min(p), hi.max(p))))
            });
        let bounds = bounds.map(|(lo, hi)| {
            let pad = BOUNDS_SLACK * ((hi - lo).max_element() + lo.abs().max(hi.abs()).max_element()) + f64::MIN_POSITIVE;
            (lo - DVec3::splat(pad), hi + DVec3::splat(pad))
        });
        let bvh = TriangleBvh::build(tris);
        let emitter_centre = if emitters.is_empty() { DVec3::ZERO } else { 0.5 * (lo + hi) };
        let emitter_radius = if emitters.is_empty() { 0.0 } else { 0.5 * (hi - lo).length() };
        Surfaces {
            meshes,
            materials,
            bvh,
            prims,
            emitters,
            emitter_cdf,
            emitter_total: total,
            emitter_centre,
            emitter_radius,
            bounds,
        }
    }

    /// Whether a query up to `t_max` tests every triangle ([`BRUTE_FORCE_TRIANGLES`]); an
    /// empty or NaN range goes to the BVH, which answers it (no hit).
    #[inline]
    fn brute_force(&self, t_max: f64) -> bool {
        self.bvh.hittable_len() <= BRUTE_FORCE_TRIANGLES && t_max >= 0.0
    }

    /// Whether the segment `o + t d`, `t` in `[0, t_max]`, may meet the surfaces: `false`
    /// only if it misses the box around them (a slab test with slack, far cheaper than the
    /// BVH query's setup; a scene's rays often miss a small mesh altogether). NaN slabs
    /// (a zero direction component on a box face) count as a possible hit.
    #[inline]
    fn may_hit(&self, o: DVec3, d: DVec3, t_max: f64) -> bool {
        let Some((lo, hi)) = self.bounds else { return true };
        let inv = d.recip();
        let (t0, t1) = ((lo - o) * inv, (hi - o) * inv);
        let (mut near, mut far) = (0.0f64, t_max);
        for a in 0..3 {
            let (a0, a1) = (t0[a], t1[a]);
            if a0.is_nan() || a1.is_nan() {
                continue;
            }
            let (enter, exit) = if a0 <= a1 { (a0, a1) } else { (a1, a0) };
            if enter > near {
                near = enter;
            }
            if exit < far {
                far = exit;
            }
        }
        !(near - BOUNDS_SLACK * near.abs() > far + BOUNDS_SLACK * far.abs())
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.prims.len()
    }

    /// The materials.
    pub fn materials(&self) -> &[Material] {
        &self.materials
    }

    /// Whether any triangle emits.
    pub fn has_emitters(&self) -> bool {
        !self.emitters.is_empty()
    }

    /// Closest hit along `ray` in `(0, t_max)`.
    pub fn intersect(&self, ray: &Ray, t_max: f64) -> Option<SurfaceHit> {
        if !self.may_hit(ray.o, ray.d, t_max) {
            return None;
        }
        let hit = if self.brute_force(t_max) {
            self.bvh.intersect_brute_force(ray.o, ray.d, 0.0, t_max)
        } else {
            self.bvh.intersect(ray.o, ray.d, 0.0, t_max)
        }?;
        let (mi, ti) = *self.prims.get(hit.prim as usize)?;
        let mesh = self.meshes.get(mi as usize)?;
        let idx = *mesh.indices.get(ti as usize)?;
        let v = idx.map(|i| mesh.positions[i as usize].as_dvec3());
        let n_geo = (v[1] - v[0]).cross(v[2] - v[0]).normalize_or_zero();
        let (b1, b2) = (hit.b1, hit.b2);
        let b0 = 1.0 - b1 - b2;
        let mut n_shade = match &mesh.normals {
            Some(ns) => (ns[idx[0] as usize] * b0 + ns[idx[1] as usize] * b1 + ns[idx[2] as usize] * b2)
                .as_dvec3()
                .normalize_or_zero(),
            None => n_geo,
        };
        if n_shade == DVec3::ZERO {
            n_shade = n_geo;
        }
        if n_shade.dot(n_geo) < 0.0 {
            n_shade = -n_shade;
        }
        let uv = match &mesh.uvs {
            Some(uvs) => uvs[idx[0] as usize] * b0 + uvs[idx[1] as usize] * b1 + uvs[idx[2] as usize] * b2,
            None => Vec2::ZERO,
        };
        let p = self.bvh.hit_point(&hit).unwrap_or(ray.o + ray.d * hit.t);
        Some(SurfaceHit {
            t: hit.t,
            p,
            n_geo,
            n_shade,
            uv,
            material: mesh.material,
        })
    }

    /// Whether a surface blocks the segment from `o` along unit `d` over `(0, t_max)`.
    pub fn occluded(&self, o: DVec3, d: DVec3, t_max: f64) -> bool {
        self.may_hit(o, d, t_max)
            && if self.brute_force(t_max) {
                self.bvh.intersect_brute_force(o, d, 0.0, t_max).is_some()
            } else {
                self.bvh.occluded(o, d, 0.0, t_max)
            }
    }

    /// The material of a hit.
    pub fn material(&self, hit: &SurfaceHit) -> &Material {
        &self.materials[hit.material as usize]
    }

    /// Emitted radiance of a hit toward direction `wo` (unit, pointing away from the surface).
    pub fn emitted(&self, hit: &SurfaceHit, wo: DVec3) -> Vec3 {
        let m = self.material(hit);
        if !m.is_emissive() || (!m.double_sided && hit.n_geo.dot(wo) <= 0.0) {
            return Vec3::ZERO;
        }
        m.emitted(hit.uv)
    }

    /// A selection weight for the emitters as a whole seen from `p`: their power over
    /// the squared distance to their bounding sphere (any positive value keeps NEE unbiased).
    pub fn emitter_weight(&self, p: DVec3) -> f64 {
        if self.emitters.is_empty() {
            return 0.0;
        }
        let d = ((p - self.emitter_centre).length() - self.emitter_radius).max(self.emitter_radius.max(1e-3));
        self.emitter_total / (d * d)
    }

    /// Samples a point on the emitters by area × emitted radiance, as seen from `from`.
    pub fn sample_emitter(&self, from: DVec3, u0: f64, u1: f64, u2: f64) -> Option<EmitterSample> {
        let target = u0 * self.emitter_total;
        let k = self
            .emitter_cdf
            .partition_point(|c| *c <= target)
            .min(self.emitters.len().checked_sub(1)?);
        let prim = self.emitters[k];
        let prev = if k == 0 { 0.0 } else { self.emitter_cdf[k - 1] };
        let p_select = (self.emitter_cdf[k] - prev) / self.emitter_total;
        let (mi, ti) = self.prims[prim as usize];
        let mesh = &self.meshes[mi as usize];
        let idx = mesh.indices[ti as usize];
        let v = idx.map(|i| mesh.positions[i as usize].as_dvec3());
        // Uniform point on the triangle.
        let su = u1.sqrt();
        let (b1, b2) = (su * (1.0 - u2), su * u2);
        let b0 = 1.0 - b1 - b2;
        let p = v[0] * b0 + v[1] * b1 + v[2] * b2;
        let cross = (v[1] - v[0]).cross(v[2] - v[0]);
        let area = 0.5 * cross.length();
        if !(area > 0.0) {
            return None;
        }
        let n = cross / (2.0 * area);
        let uv = match &mesh.uvs {
            Some(uvs) => uvs[idx[0] as usize] * b0 as f32 + uvs[idx[1] as usize] * b1 as f32 + uvs[idx[2] as usize] * b2 as f32,
            None => Vec2::ZERO,
        };
        let m = &self.materials[mesh.material as usize];
        let facing = n.dot(from - p) > 0.0;
        let le = if facing || m.double_sided { m.emitted(uv) } else { Vec3::ZERO };
        Some(EmitterSample {
            p,
            n,
            le,
            pdf_area: p_select / area,
        })
    }

    /// Area density with which [`Surfaces::sample_emitter`] picks the point of `hit`.
    pub fn emitter_pdf_area(&self, hit: &SurfaceHit) -> f64 {
        let m = self.material(hit);
        if !m.is_emissive() || self.emitter_total <= 0.0 {
            return 0.0;
        }
        // power_tri / total / area_tri = mean(Le) / total.
        f64::from(m.emission.element_sum()) / 3.0 / self.emitter_total
    }

    /// A ray origin just off a surface point on the side `towards` points to.
    pub fn offset(p: DVec3, n_geo: DVec3, towards: DVec3) -> DVec3 {
        offset_ray_origin(p, n_geo, towards)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn surfaces(tris: &[[Vec3; 3]]) -> Surfaces {
        let mesh = Mesh {
            positions: tris.iter().flatten().copied().collect(),
            normals: None,
            uvs: None,
            indices: (0..tris.len() as u32).map(|i| [3 * i, 3 * i + 1, 3 * i + 2]).collect(),
            material: 0,
            label: "test".into(),
        };
        let material = Material {
            base_color: Vec3::splat(0.5),
            base_color_texture: None,
            emission: Vec3::ZERO,
            emissive_texture: None,
            double_sided: true,
        };
        Surfaces::new(vec![mesh], vec![material])
    }

    /// The box test never rejects a segment the BVH hits: flat and tilted quads (a
    /// zero-thickness box), far from the origin and near it, rays aimed at their vertices
    /// and edges, grazing along their planes, from 1e6 away, with zero direction
    /// components; and it does reject most rays that miss.
    #[test]
    fn box_test_never_rejects_a_hit() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let quad = |c: Vec3, u: Vec3, v: Vec3| [[c - u - v, c + u - v, c + u + v], [c - u - v, c + u + v, c - u + v]];
        let scenes: Vec<Vec<[Vec3; 3]>> = vec![
            quad(Vec3::new(0.0, -0.9, 0.0), Vec3::X, Vec3::Z).to_vec(),
            quad(Vec3::new(0.3, 0.2, -0.1), Vec3::new(0.4, 0.08, 0.0), Vec3::new(0.0, 0.05, 0.25)).to_vec(),
            quad(Vec3::new(1e5, -3.0, 2e4), Vec3::X * 7.0, Vec3::Y * 2.0).to_vec(),
            // A non-finite triangle beside a real one: left out of the box and the BVH.
            vec![quad(Vec3::ZERO, Vec3::X, Vec3::Y)[0], [Vec3::NAN, Vec3::ONE, Vec3::ZERO]],
            // A cube (12 triangles: the BVH's path, not the brute-force one).
            [
                quad(Vec3::X, Vec3::Y, Vec3::Z),
                quad(-Vec3::X, Vec3::Y, Vec3::Z),
                quad(Vec3::Y, Vec3::X, Vec3::Z),
                quad(-Vec3::Y, Vec3::X, Vec3::Z),
                quad(Vec3::Z, Vec3::X, Vec3::Y),
                quad(-Vec3::Z, Vec3::X, Vec3::Y),
            ]
            .concat(),
        ];
        let (mut hits, mut rejected, mut misses) = (0, 0, 0);
        for tris in &scenes {
            let s = surfaces(tris);
            let vertices: Vec<DVec3> = tris.iter().flatten().filter(|p| p.is_finite()).map(|p| p.as_dvec3()).collect();
            let (lo, hi) = s.bounds.expect("finite triangles");
            let size = (hi - lo).length().max(1.0);
            let centre = 0.5 * (lo + hi);
            for k in 0..40_000 {
                // A target on the surface (a vertex, an edge point or an interior point) or
                // near it, and an origin near or far, sometimes axis-aligned.
                let a = vertices[(next() * vertices.len() as f64) as usize % vertices.len()];
                let b = vertices[(next() * vertices.len() as f64) as usize % vertices.len()];
                let target = match k % 4 {
                    0 => a,
                    1 => a.lerp(b, next()),
                    2 => a.lerp(b, next()) + DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5) * size * 1e-6,
                    _ => centre + DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5) * size * 3.0,
                };
                let dist = [1e-3, 1.0, 1e3, 1e6][(k / 4) % 4] * size;
                let mut dir = DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5).normalize_or_zero();
                if k % 7 == 0 {
                    dir[k % 3] = 0.0;
                }
                if k % 11 == 0 {
                    dir = [DVec3::X, DVec3::Y, DVec3::Z][k % 3];
                }
                let dir = dir.normalize_or_zero();
                if dir == DVec3::ZERO {
                    continue;
                }
                let o = target - dir * dist * next().max(1e-3);
                let t_max = if k % 5 == 0 { f64::INFINITY } else { 2.0 * dist };
                let may = s.may_hit(o, dir, t_max);
                let hit = s.bvh.intersect(o, dir, 0.0, t_max);
                let occluded = s.bvh.occluded(o, dir, 0.0, t_max);
                assert!(
                    may || (hit.is_none() && !occluded),
                    "rejected a hit: o {o}, d {dir}, t_max {t_max}, {hit:?}"
                );
                // Through the box test and, for up to four triangles, the brute-force
                // path: the BVH's answer (hit distance, triangle and its barycentrics).
                let guarded = s.intersect(&Ray { o, d: dir }, t_max);
                assert_eq!(guarded.map(|h| h.t), hit.map(|h| h.t));
                if s.brute_force(t_max) {
                    assert_eq!(s.bvh.intersect_brute_force(o, dir, 0.0, t_max), hit);
                }
                assert_eq!(s.occluded(o, dir, t_max), occluded);
                hits += usize::from(hit.is_some());
                misses += usize::from(hit.is_none());
                rejected += usize::from(!may);
            }
        }
        assert!(hits > 50_000, "{hits} hits");
        // The box does reject: here 40% of the misses (most of them aim at the surface).
        assert!(rejected * 4 > misses, "{rejected} of {misses} misses rejected");
    }
}
