//! The environment: a constant radiance or an importance-sampled equirectangular map.
//!
//! **Map convention** (`docs/scene-format.md`, Mitsuba's u, v): a direction `d` (world,
//! after undoing `rotate_y`) looks up the map at `u = atan2(d.x, -d.z) / 2π` wrapped into
//! `[0, 1)`, `v = acos(d.y) / π`; pixel (0, 0) is the top left, `u` runs along a row. The
//! radiance is bilinear between pixel centres: column `k` at `u = (k + ½) / W` (wrapping
//! around), row `j` at `v = (j + ½) / H` (clamped at the poles).
//!
//! **Importance sampling** (issue 17: piecewise bilinear, as Mitsuba's hierarchical warp
//! is): the radiance is bilinear on the *patches* between pixel centres — patch `(j, k)`
//! spans columns `k` to `k + 1` (wrapping) and rows `j − 1` to `j`, with half-height strips
//! at the poles (rows 0 and `H − 1` clamped: linear in `u` only), `H + 1` patch rows. A
//! patch is chosen with probability proportional to the mean of its corners' channel sums
//! times its `(u, v)` area times `sin θ` at its centre (a marginal CDF over the patch rows
//! and one conditional CDF per row, `f32`), and the point inside it from the bilinear
//! interpolant of the channel sums itself (the two fractions of the CDF cells drawn, by
//! inverting a linear marginal and a linear conditional). So the density follows the
//! reconstruction exactly: a one-pixel sun is sampled as its bilinear tent, and radiance
//! over density varies only with colour and `sin θ` inside a patch. (The earlier piecewise-
//! constant density over pixel cells let it vary 4× inside the sun's cell and from 0 to 5×
//! in its neighbours: 1.8× the variance of Mitsuba's single scattering on cloud_hdri_small.)
//! The interpolant is positive wherever the radiance is, so every direction with radiance
//! has a positive density (no bias). `(H + 1)(W + 1) + H + 2` floats are stored: about a
//! third of the RGB map's own size.
//!
//! **Invariant (exact pdf):** the density [`EnvMap::pdf`] returns is the one
//! [`EnvMap::sample`] draws from: both read the probability of a patch from the same stored
//! CDF entries (differences of the `f32` values in `f64`) and the same corner sums, and the
//! solid-angle density is that over the `(u, v)` square divided by `2π² sin θ` at the
//! direction itself. Patches of zero probability are never chosen.

// `!(a > b)` is deliberate: it is true for NaN, which must be rejected.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use std::f64::consts::PI;

use glam::{DVec3, Vec3};

use crate::lights::{UNIFORM_SPHERE_PDF, uniform_sphere};

/// An equirectangular radiance map with its sampling distribution (see the module docs).
#[derive(Clone, Debug)]
pub struct EnvMap {
    width: usize,
    height: usize,
    /// Radiance per pixel (the scale applied), row-major, pixel (0, 0) at the top left.
    texels: Vec<[f32; 3]>,
    /// `cos` and `sin` of the rotation about +Y (map to world).
    rotation: (f64, f64),
    /// Per patch row (`H + 1` of them), the `W + 1` values of its conditional CDF (`0`
    /// first, `1` last).
    conditional: Vec<f32>,
    /// The `H + 2` values of the marginal CDF over the patch rows.
    marginal: Vec<f32>,
    /// Channel sums of the texels (the patches' corner values), row-major.
    sums: Vec<f32>,
    /// The mean over the sphere of the radiance's channel sum (the selection weight).
    mean_radiance: f64,
}

/// A direction drawn from the environment.
#[derive(Clone, Copy, Debug)]
pub struct EnvSample {
    /// Unit world direction toward the environment.
    pub wi: DVec3,
    /// Radiance arriving from it.
    pub radiance: Vec3,
    /// Solid-angle density.
    pub pdf: f64,
}

impl EnvMap {
    /// A map of `width × height` pixels (row-major, top row first; values that are not
    /// finite and positive count as zero), multiplied by `scale`, rotated by
    /// `rotate_y_degrees` about +Y. `None` for an empty map or one of the wrong length.
    pub fn new(width: usize, height: usize, texels: Vec<[f32; 3]>, scale: f32, rotate_y_degrees: f64) -> Option<Self> {
        if width == 0 || height == 0 || texels.len() != width.checked_mul(height)? {
            return None;
        }
        let texels: Vec<[f32; 3]> = texels
            .into_iter()
            .map(|t| t.map(|c| if c.is_finite() && c > 0.0 { (c * scale).min(f32::MAX) } else { 0.0 }))
            .collect();
        // (Clamped: three texels at f32::MAX would sum to infinity.)
        let sums: Vec<f32> = texels
            .iter()
            .map(|t| (f64::from(t[0]) + f64::from(t[1]) + f64::from(t[2])).min(f64::from(f32::MAX)) as f32)
            .collect();
        let (w, h) = (width, height);
        let mut conditional = Vec::with_capacity((h + 1) * (w + 1));
        let mut row_weights = Vec::with_capacity(h + 1);
        let mut mean_radiance = 0.0;
        for j in 0..=h {
            let (top, bottom) = patch_rows(j, h);
            let (v0, v1) = patch_v(j, h);
            let sin_theta = (PI * 0.5 * (v0 + v1)).sin();
            let area = (v1 - v0) / w as f64;
            let f: Vec<f64> = (0..w)
                .map(|k| mean4(corner_sums(&sums, w, top, bottom, k)) * area * sin_theta)
                .collect();
            let total: f64 = f.iter().sum();
            row_weights.push(total);
            // The (u, v) area element is 2π² sin θ of solid angle, over 4π.
            mean_radiance += total * 2.0 * PI * PI / (4.0 * PI);
            conditional.extend(cdf(&f));
        }
        let marginal = cdf(&row_weights);
        if !(mean_radiance.is_finite()) {
            return None;
        }
        let angle = rotate_y_degrees.to_radians();
        Some(EnvMap {
            width,
            height,
            texels,
            rotation: (angle.cos(), angle.sin()),
            conditional,
            marginal,
            sums,
            mean_radiance,
        })
    }

    /// Width and height in pixels.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Bytes held by the sampling distribution (for the memory bound: at most twice the map's).
    pub fn distribution_bytes(&self) -> usize {
        (self.conditional.len() + self.marginal.len() + self.sums.len()) * std::mem::size_of::<f32>()
    }

    /// Bytes held by the map's pixels.
    pub fn texel_bytes(&self) -> usize {
        self.texels.len() * std::mem::size_of::<[f32; 3]>()
    }

    /// The mean over the sphere of the radiance's channel sum.
    pub fn mean_radiance(&self) -> f64 {
        self.mean_radiance
    }

    /// World direction to the map's frame (undoing `rotate_y`).
    fn to_map(&self, d: DVec3) -> DVec3 {
        let (c, s) = self.rotation;
        // R_y(-a): x' = c x - s z, z' = s x + c z.
        DVec3::new(c * d.x - s * d.z, d.y, s * d.x + c * d.z)
    }

    /// The map's frame to world (`rotate_y`).
    fn to_world(&self, d: DVec3) -> DVec3 {
        let (c, s) = self.rotation;
        DVec3::new(c * d.x + s * d.z, d.y, -s * d.x + c * d.z)
    }

    /// `(u, v)` of a unit map-frame direction, `u` in `[0, 1)`, `v` in `[0, 1]`.
    fn uv(d: DVec3) -> (f64, f64) {
        let mut u = d.x.atan2(-d.z) / (2.0 * PI);
        if u < 0.0 {
            u += 1.0;
        }
        if u >= 1.0 {
            u = 0.0;
        }
        (u, d.y.clamp(-1.0, 1.0).acos() / PI)
    }

    /// The bilinear radiance at `(u, v)`.
    fn lookup(&self, u: f64, v: f64) -> Vec3 {
        let (w, h) = (self.width, self.height);
        let x = u * w as f64 - 0.5;
        let y = v * h as f64 - 0.5;
        let x0 = x.floor();
        let fx = (x - x0) as f32;
        let k0 = (x0 as i64).rem_euclid(w as i64) as usize;
        let k1 = (k0 + 1) % w;
        let y0 = y.floor();
        let (j0, j1, fy) = if y0 < 0.0 {
            (0, 0, 0.0)
        } else if y0 >= (h - 1) as f64 {
            (h - 1, h - 1, 0.0)
        } else {
            (y0 as usize, y0 as usize + 1, (y - y0) as f32)
        };
        let t = |j: usize, k: usize| Vec3::from(self.texels[j * w + k]);
        let top = t(j0, k0) * (1.0 - fx) + t(j0, k1) * fx;
        let bottom = t(j1, k0) * (1.0 - fx) + t(j1, k1) * fx;
        top * (1.0 - fy) + bottom * fy
    }

    /// Radiance arriving from unit world direction `d`.
    pub fn eval(&self, d: DVec3) -> Vec3 {
        let (u, v) = Self::uv(self.to_map(d));
        self.lookup(u, v)
    }

    /// Probability of patch `(j, k)` (from the stored CDFs).
    fn patch_probability(&self, j: usize, k: usize) -> f64 {
        let row = &self.conditional[j * (self.width + 1)..][..self.width + 1];
        let p_row = f64::from(self.marginal[j + 1]) - f64::from(self.marginal[j]);
        let p_col = f64::from(row[k + 1]) - f64::from(row[k]);
        p_row * p_col
    }

    /// The corner sums of patch `(j, k)`: (top left, top right, bottom left, bottom right).
    fn corners(&self, j: usize, k: usize) -> [f64; 4] {
        let (top, bottom) = patch_rows(j, self.height);
        corner_sums(&self.sums, self.width, top, bottom, k)
    }

    /// The `(u, v)` density at fraction `(s, t)` of patch `(j, k)`, whose corner sums are
    /// `corners`.
    fn density_in_patch(&self, j: usize, k: usize, corners: [f64; 4], s: f64, t: f64) -> f64 {
        let [a, b, c, d] = corners;
        let mean = mean4(corners);
        if !(mean > 0.0) {
            return 0.0;
        }
        let f = (1.0 - t) * ((1.0 - s) * a + s * b) + t * ((1.0 - s) * c + s * d);
        let (v0, v1) = patch_v(j, self.height);
        // Probability over the patch's (u, v) area, times the interpolant over its mean.
        self.patch_probability(j, k) * (f / mean) * self.width as f64 / (v1 - v0)
    }

    /// The patch of `(u, v)` and the fractions in it.
    fn patch_of(&self, u: f64, v: f64) -> (usize, usize, f64, f64) {
        let (w, h) = (self.width, self.height);
        let x = u * w as f64 - 0.5;
        let x0 = x.floor();
        let k = (x0 as i64).rem_euclid(w as i64) as usize;
        let s = (x - x0).clamp(0.0, 1.0);
        let y = v * h as f64 - 0.5;
        let (j, t) = if y < 0.0 {
            (0, (v * h as f64 * 2.0).clamp(0.0, 1.0))
        } else if y >= (h - 1) as f64 {
            (h, ((y - (h - 1) as f64) * 2.0).clamp(0.0, 1.0))
        } else {
            let y0 = y.floor();
            (y0 as usize + 1, y - y0)
        };
        (j, k, s, t)
    }

    /// Solid-angle density of [`Self::sample`] drawing unit world direction `d`.
    pub fn pdf(&self, d: DVec3) -> f64 {
        let m = self.to_map(d);
        let sin_theta = (m.x * m.x + m.z * m.z).sqrt();
        if !(sin_theta > 0.0) {
            return 0.0;
        }
        let (u, v) = Self::uv(m);
        let (j, k, s, t) = self.patch_of(u, v);
        self.density_in_patch(j, k, self.corners(j, k), s, t) / (2.0 * PI * PI * sin_theta)
    }

    /// Draws a direction from `(u1, u2)` in `[0, 1)²`; `None` where the map is black or the
    /// direction falls on a pole.
    pub fn sample(&self, u1: f64, u2: f64) -> Option<EnvSample> {
        let (j, fv) = sample_cdf(&self.marginal, u1)?;
        let row = &self.conditional[j * (self.width + 1)..][..self.width + 1];
        let (k, fu) = sample_cdf(row, u2)?;
        // Inside the patch: t from the linear marginal, then s from the linear conditional.
        let corners = self.corners(j, k);
        let [a, b, c, d] = corners;
        let t = sample_linear(a + b, c + d, fv);
        let s = sample_linear((1.0 - t) * a + t * c, (1.0 - t) * b + t * d, fu);
        let (v0, v1) = patch_v(j, self.height);
        let mut u = (k as f64 + 0.5 + s) / self.width as f64;
        if u >= 1.0 {
            u -= 1.0;
        }
        let v = v0 + (v1 - v0) * t;
        let (theta, phi) = (PI * v, 2.0 * PI * u);
        let sin_theta = theta.sin();
        if !(sin_theta > 0.0) {
            return None;
        }
        let m = DVec3::new(sin_theta * phi.sin(), theta.cos(), -sin_theta * phi.cos());
        let pdf = self.density_in_patch(j, k, corners, s, t) / (2.0 * PI * PI * sin_theta);
        if !(pdf > 0.0 && pdf.is_finite()) {
            return None;
        }
        Some(EnvSample {
            wi: self.to_world(m),
            radiance: self.lookup(u, v),
            pdf,
        })
    }
}

/// The texel rows at the top and bottom of patch row `j` of a map `h` rows high (the polar
/// strips repeat their row).
fn patch_rows(j: usize, h: usize) -> (usize, usize) {
    (j.saturating_sub(1).min(h - 1), j.min(h - 1))
}

/// The `v` range of patch row `j`: half a row at each pole, whole rows between centres.
fn patch_v(j: usize, h: usize) -> (f64, f64) {
    let hf = h as f64;
    let lo = if j == 0 { 0.0 } else { (j as f64 - 0.5) / hf };
    let hi = if j == h { 1.0 } else { (j as f64 + 0.5) / hf };
    (lo, hi)
}

/// The channel sums at the corners of the patch from `(top row, column k)` to `(bottom row,
/// column k + 1)` (wrapping) of a map `w` wide: (top left, top right, bottom left, bottom
/// right).
fn corner_sums(sums: &[f32], w: usize, top: usize, bottom: usize, k: usize) -> [f64; 4] {
    let k1 = (k + 1) % w;
    let at = |r: usize, c: usize| f64::from(sums[r * w + c]);
    [at(top, k), at(top, k1), at(bottom, k), at(bottom, k1)]
}

/// The mean of four corner values.
fn mean4([a, b, c, d]: [f64; 4]) -> f64 {
    0.25 * (a + b + c + d)
}

/// The point in `[0, 1)` with CDF `u` under the density proportional to `(1 − x) p + x q`
/// (`p, q >= 0`, not both zero), in the cancellation-free form.
fn sample_linear(p: f64, q: f64, u: f64) -> f64 {
    if !(p + q > 0.0) {
        return u;
    }
    // CDF(x) (p + q) / 2 = p x + (q − p) x² / 2 = r.
    let r = u * 0.5 * (p + q);
    let disc = (p * p + 2.0 * (q - p) * r).max(0.0);
    let den = p + disc.sqrt();
    let x = if den > 0.0 { 2.0 * r / den } else { u };
    x.clamp(0.0, 1.0 - f64::EPSILON / 2.0)
}

/// The normalised CDF of non-negative weights `f` (`f.len() + 1` values, `0` first and `1`
/// last); uniform when they sum to zero.
fn cdf(f: &[f64]) -> Vec<f32> {
    let total: f64 = f.iter().sum();
    let n = f.len();
    let mut out = Vec::with_capacity(n + 1);
    out.push(0.0f32);
    let mut acc = 0.0;
    for (i, &x) in f.iter().enumerate() {
        acc += x;
        let value = if total > 0.0 { acc / total } else { (i + 1) as f64 / n as f64 };
        out.push(value as f32);
    }
    if let Some(last) = out.last_mut() {
        *last = 1.0;
    }
    out
}

/// The cell `i` with `c[i] <= u < c[i + 1]` of positive width and the fraction of `u` in it.
fn sample_cdf(c: &[f32], u: f64) -> Option<(usize, f64)> {
    let n = c.len().checked_sub(1)?;
    // The first entry above u, minus one: c[i] <= u < c[i + 1] (ties skip zero-width cells).
    let above = c.partition_point(|&x| f64::from(x) <= u);
    let mut i = above.saturating_sub(1).min(n.checked_sub(1)?);
    // Rounding (u beyond the last positive cell): take the last cell of positive width.
    while i > 0 && !(c[i + 1] > c[i]) {
        i -= 1;
    }
    let (lo, hi) = (f64::from(c[i]), f64::from(c[i + 1]));
    if !(hi > lo) {
        return None;
    }
    Some((i, ((u - lo) / (hi - lo)).clamp(0.0, 1.0 - f64::EPSILON / 2.0)))
}

/// The environment as the integrators see it.
#[derive(Clone, Copy, Debug)]
pub enum Environment<'a> {
    /// Constant radiance, sampled uniformly over the sphere (version 1).
    Constant(Vec3),
    /// An importance-sampled map.
    Map(&'a EnvMap),
}

impl Environment<'_> {
    /// Radiance arriving from unit direction `d`.
    #[inline]
    pub fn eval(&self, d: DVec3) -> Vec3 {
        match self {
            Environment::Constant(l) => *l,
            Environment::Map(map) => map.eval(d),
        }
    }

    /// Solid-angle density of [`Self::sample`] at `d`.
    #[inline]
    pub fn pdf(&self, d: DVec3) -> f64 {
        match self {
            Environment::Constant(_) => UNIFORM_SPHERE_PDF,
            Environment::Map(map) => map.pdf(d),
        }
    }

    /// Draws a direction toward the environment.
    #[inline]
    pub fn sample(&self, u1: f64, u2: f64) -> Option<EnvSample> {
        match self {
            Environment::Constant(l) => Some(EnvSample {
                wi: uniform_sphere(u1, u2),
                radiance: *l,
                pdf: UNIFORM_SPHERE_PDF,
            }),
            Environment::Map(map) => map.sample(u1, u2),
        }
    }

    /// Next-event estimation's selection weight: the radiance's channel sum (its mean over
    /// the sphere for a map).
    #[inline]
    pub fn weight(&self) -> f64 {
        match self {
            Environment::Constant(l) => f64::from(l.element_sum()),
            Environment::Map(map) => map.mean_radiance(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn test_map() -> EnvMap {
        let (w, h) = (16, 8);
        let texels = (0..w * h)
            .map(|i| {
                let (j, k) = (i / w, i % w);
                let sun = if j == 2 && k == 5 { 500.0 } else { 0.0 };
                [
                    0.1 + 0.05 * k as f32 + sun,
                    0.2 + 0.1 * j as f32,
                    if k % 3 == 0 { 0.0 } else { 0.3 },
                ]
            })
            .collect();
        EnvMap::new(w, h, texels, 1.5, 30.0).expect("map")
    }

    /// The integral of `f` over the sphere by the midpoint rule on `nt` × `2 nt` cells of
    /// (θ, φ).
    fn sphere_integral(nt: usize, f: impl Fn(DVec3) -> f64) -> f64 {
        let np = 2 * nt;
        let mut total = 0.0;
        for a in 0..nt {
            let theta = PI * (a as f64 + 0.5) / nt as f64;
            for b in 0..np {
                let phi = 2.0 * PI * (b as f64 + 0.5) / np as f64;
                let d = DVec3::new(theta.sin() * phi.cos(), theta.cos(), theta.sin() * phi.sin());
                total += f(d) * theta.sin() * (PI / nt as f64) * (2.0 * PI / np as f64);
            }
        }
        total
    }

    #[test]
    fn uv_convention() {
        // -Z is u = 0, +X is u = 1/4, +Y is v = 0.
        let (u, v) = EnvMap::uv(DVec3::new(0.0, 0.0, -1.0));
        assert!((u - 0.0).abs() < 1e-12 && (v - 0.5).abs() < 1e-12);
        let (u, _) = EnvMap::uv(DVec3::new(1.0, 0.0, 0.0));
        assert!((u - 0.25).abs() < 1e-12);
        let (_, v) = EnvMap::uv(DVec3::new(0.0, 1.0, 0.0));
        assert!(v.abs() < 1e-12);
    }

    #[test]
    fn pixel_centres_return_their_pixel() {
        let map = test_map();
        for (j, k) in [(0usize, 0usize), (2, 5), (7, 15), (4, 9)] {
            let u = (k as f64 + 0.5) / 16.0;
            let v = (j as f64 + 0.5) / 8.0;
            let got = map.lookup(u, v);
            let want = Vec3::from(map.texels[j * 16 + k]);
            assert!(
                (got - want).abs().max_element() < 1e-4 * want.max_element().max(1.0),
                "{got} {want}"
            );
        }
    }

    #[test]
    fn sampled_directions_carry_their_pdf() {
        let map = test_map();
        let mut rng = crate::sampler::Sampler::new(1, 2, 3);
        for _ in 0..10_000 {
            let Some(s) = map.sample(rng.next_f64(), rng.next_f64()) else {
                continue;
            };
            let pdf = map.pdf(s.wi);
            assert!((pdf - s.pdf).abs() <= 1e-6 * s.pdf, "{pdf} vs {}", s.pdf);
            assert!((map.eval(s.wi) - s.radiance).abs().max_element() <= 1e-3 * s.radiance.max_element().max(1.0));
        }
    }

    /// The samples are distributed as `pdf` says: the Monte Carlo estimate of the radiance's
    /// integral over the sphere, E[L(d) / pdf(d)], matches a quadrature of it (to 4 standard
    /// errors), for the test map and for one with a one-pixel sun.
    #[test]
    fn samples_estimate_the_radiance_integral() {
        let sun_map = {
            let (w, h) = (32, 16);
            let texels = (0..w * h)
                .map(|i| if i == 5 * w + 9 { [4000.0; 3] } else { [0.2, 0.3, 0.4] })
                .collect();
            EnvMap::new(w, h, texels, 1.0, 0.0).expect("map")
        };
        for map in [test_map(), sun_map] {
            let quad = sphere_integral(800, |d| f64::from(map.eval(d).element_sum()));
            let mut rng = crate::sampler::Sampler::new(4, 5, 6);
            let n = 200_000;
            let (mut sum, mut sum2) = (0.0, 0.0);
            for _ in 0..n {
                let x = map
                    .sample(rng.next_f64(), rng.next_f64())
                    .map_or(0.0, |s| f64::from(s.radiance.element_sum()) / s.pdf);
                sum += x;
                sum2 += x * x;
            }
            let mean = sum / n as f64;
            let se = ((sum2 / n as f64 - mean * mean) / n as f64).sqrt();
            assert!(
                (mean - quad).abs() < 4.0 * se + 1e-4 * quad,
                "estimate {mean} ± {se} against {quad}"
            );
        }
    }

    /// The density follows the bilinear reconstruction: for a grey map with a one-pixel sun,
    /// radiance over density varies near the sun only as sin θ does across a patch (here
    /// 0.93–1.06 of the patch centre's: under 1.2× in all). Piecewise-constant cells let it
    /// vary from 0 to 5×.
    #[test]
    fn a_one_pixel_sun_is_sampled_as_its_bilinear_tent() {
        let (w, h) = (32, 16);
        let texels = (0..w * h).map(|i| if i == 5 * w + 9 { [4000.0; 3] } else { [0.001; 3] }).collect();
        let map = EnvMap::new(w, h, texels, 1.0, 0.0).expect("map");
        let mut rng = crate::sampler::Sampler::new(7, 8, 9);
        let (mut lo, mut hi, mut n) = (f64::INFINITY, 0.0f64, 0);
        for _ in 0..20_000 {
            let Some(s) = map.sample(rng.next_f64(), rng.next_f64()) else {
                continue;
            };
            let (u, v) = EnvMap::uv(map.to_map(s.wi));
            let (k, j) = (u * w as f64, v * h as f64);
            // Within a pixel of the sun's centre (9.5, 5.5), where the sun dominates.
            if (k - 9.5).abs() < 0.9 && (j - 5.5).abs() < 0.9 {
                let r = f64::from(s.radiance.element_sum()) / s.pdf;
                lo = lo.min(r);
                hi = hi.max(r);
                n += 1;
            }
        }
        assert!(n > 10_000, "{n} samples near the sun");
        assert!(hi / lo < 1.2, "radiance / pdf varies {lo} .. {hi} near the sun");
    }

    /// Texels at the edge of f32 (and a black map around them) still give a map whose
    /// densities are finite and agree between `sample` and `pdf` (unclamped, their channel
    /// sums were infinite and the map was refused).
    #[test]
    fn texels_at_f32_max_sample_finitely() {
        let (w, h) = (8, 4);
        let texels = (0..w * h).map(|i| if i % 5 == 0 { [f32::MAX; 3] } else { [0.0; 3] }).collect();
        let map = EnvMap::new(w, h, texels, 1.0, 0.0).expect("map");
        let mut rng = crate::sampler::Sampler::new(2, 3, 4);
        let mut drawn = 0;
        for _ in 0..2000 {
            if let Some(s) = map.sample(rng.next_f64(), rng.next_f64()) {
                assert!(s.pdf.is_finite() && s.pdf > 0.0 && s.radiance.is_finite());
                assert!((map.pdf(s.wi) - s.pdf).abs() <= 1e-6 * s.pdf);
                drawn += 1;
            }
        }
        assert!(drawn > 1000);
    }

    #[test]
    fn distribution_is_small() {
        let map = test_map();
        assert!(map.distribution_bytes() <= 2 * map.texel_bytes());
    }

    #[test]
    fn pdf_integrates_to_one() {
        let map = test_map();
        let total = sphere_integral(400, |d| map.pdf(d));
        assert!((total - 1.0).abs() < 1e-3, "{total}");
    }
}
