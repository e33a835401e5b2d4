//! Blender's Principled Volume shader, as Cycles 3.4 evaluates it per point
//! (`svm_node_principled_volume` in `intern/cycles/kernel/svm/closure.h`, the blackbody fit
//! `svm_math_blackbody_color_rec709` in `kernel/svm/math_util.h` with its coefficient tables
//! in `kernel/tables.h`). Facts taken from there, code written here:
//!
//! - density `d = max(density, 0) · max(density_grid(x), 0)`;
//! - scatter colour `c = color · color_grid(x)`; `sigma_s = d · c`;
//!   `sigma_a = d · max(1 − c, 0) · max(1 − sqrt(absorption_color), 0)`;
//! - emission per metre (not multiplied by density) `emission_strength · emission_color`
//!   (if the strength exceeds the closure cutoff 1e-5) plus, if `blackbody_intensity`
//!   exceeds it, the blackbody term of `T = max(temperature · max(temperature_grid(x), 0), 0)`:
//!   `tint · σ · mix(1, T⁴, blackbody_intensity) · rgb(T)` with `σ = 5.670373e-8 · 1e-6 / π`
//!   (Stefan–Boltzmann, as Cycles scales it), skipped where that intensity is at most 1e-5,
//!   and `rgb(T)` Blender's piecewise rational/cubic fit in linear Rec.709 (luminance about
//!   1; below about 1900 K its blue, below 1000 K its green, are negative, out of gamut —
//!   Cycles does not clamp them here, so neither does Brume).
//!
//! Brume differs from Cycles in one point only: Cycles also drops points whose density
//! `d` is at most 1e-5; Brume keeps them (the extinction there is below 1e-5 per metre, and
//! the cut would break the minorants the trackers rely on).

use glam::Vec3;

/// Cycles' `CLOSURE_WEIGHT_CUTOFF`: closures weighing no more than this are not added.
pub const CLOSURE_WEIGHT_CUTOFF: f32 = 1e-5;

/// The Stefan–Boltzmann constant scaled as Cycles' principled volume writes it:
/// `5.670373e-8 · 1e-6 / π` (per kelvin⁴).
pub const STEFAN_BOLTZMANN: f32 = 5.670373e-8 * 1e-6 / std::f32::consts::PI;

/// Per channel, an upper bound of `|rgb(T)|` over every temperature (the largest values are
/// 5.4139 in red at 800 K, 0.9950 in green and 1.5668 in blue above 12000 K).
pub const BLACKBODY_ABS_MAX: Vec3 = Vec3::new(5.42, 1.0, 1.57);

const TABLE_R: [[f32; 3]; 7] = [
    [1.61919106e+03, -2.05010916e-03, 5.02995757e+00],
    [2.48845471e+03, -1.11330907e-03, 3.22621544e+00],
    [3.34143193e+03, -4.86551192e-04, 1.76486769e+00],
    [4.09461742e+03, -1.27446582e-04, 7.25731635e-01],
    [4.67028036e+03, 2.91258199e-05, 1.26703442e-01],
    [4.59509185e+03, 2.87495649e-05, 1.50345020e-01],
    [3.78717450e+03, 9.35907826e-06, 3.99075871e-01],
];

const TABLE_G: [[f32; 3]; 7] = [
    [-4.88999748e+02, 6.04330754e-04, -7.55807526e-02],
    [-7.55994277e+02, 3.16730098e-04, 4.78306139e-01],
    [-1.02363977e+03, 1.20223470e-04, 9.36662319e-01],
    [-1.26571316e+03, 4.87340896e-06, 1.27054498e+00],
    [-1.42529332e+03, -4.01150431e-05, 1.43972784e+00],
    [-1.17554822e+03, -2.16378048e-05, 1.30408023e+00],
    [-5.00799571e+02, -4.59832026e-06, 1.09098763e+00],
];

const TABLE_B: [[f32; 4]; 7] = [
    [5.96945309e-11, -4.85742887e-08, -9.70622247e-05, -4.07936148e-03],
    [2.40430366e-11, 5.55021075e-08, -1.98503712e-04, 2.89312858e-02],
    [-1.40949732e-11, 1.89878968e-07, -3.56632824e-04, 9.10767778e-02],
    [-3.61460868e-11, 2.84822009e-07, -4.93211319e-04, 1.56723440e-01],
    [-1.97075738e-11, 1.75359352e-07, -2.50542825e-04, -2.22783266e-02],
    [-1.61997957e-13, -1.64216008e-08, 3.86216271e-04, -7.38077418e-01],
    [6.72650283e-13, -2.73078809e-08, 4.24098264e-04, -7.52335691e-01],
];

/// Blender's blackbody colour of temperature `t` kelvin in linear Rec.709 (Cycles'
/// `svm_math_blackbody_color_rec709`, in f32 as Cycles computes it; not clamped).
pub fn blackbody_rec709(t: f32) -> Vec3 {
    if t >= 12000.0 {
        return Vec3::new(0.826_295_5, 0.994_508_05, 1.566_307_7);
    }
    // Below 800 K (and NaN): Cycles' constant for the very dim end.
    if !(t >= 800.0) {
        return Vec3::new(5.413_294_5, -0.203_193_9, -0.082_253_52);
    }
    let i = if t >= 6365.0 {
        6
    } else if t >= 3315.0 {
        5
    } else if t >= 1902.0 {
        4
    } else if t >= 1449.0 {
        3
    } else if t >= 1167.0 {
        2
    } else if t >= 965.0 {
        1
    } else {
        0
    };
    let (r, g, b) = (TABLE_R[i], TABLE_G[i], TABLE_B[i]);
    let t_inv = 1.0 / t;
    Vec3::new(
        r[0] * t_inv + r[1] * t + r[2],
        g[0] * t_inv + g[1] * t + g[2],
        ((b[0] * t + b[1]) * t + b[2]) * t + b[3],
    )
}

/// `max(1 − sqrt(absorption_color), 0)` per channel: the share of `1 − c` that absorbs.
pub fn absorption_factor(absorption_color: Vec3) -> Vec3 {
    (Vec3::ONE - Vec3::from(absorption_color.max(Vec3::ZERO).to_array().map(f32::sqrt))).max(Vec3::ZERO)
}

/// Extinction per unit density for scatter colour `c` (>= 0) and absorption factor `a`
/// ([`absorption_factor`]): `c + max(1 − c, 0) · a`, non-decreasing in `c`.
#[inline]
pub fn extinction_factor(c: Vec3, a: Vec3) -> Vec3 {
    c + (Vec3::ONE - c).max(Vec3::ZERO) * a
}

/// The blackbody term of a principled shader: `blackbody_intensity` and `blackbody_tint`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Blackbody {
    /// `blackbody_intensity` (> the closure cutoff, else the term is absent).
    pub intensity: f32,
    /// `blackbody_tint`.
    pub tint: Vec3,
}

impl Blackbody {
    /// `σ · mix(1, T⁴, intensity)` for temperature `t` (already clamped to >= 0), saturated
    /// at `f32::MAX`.
    #[inline]
    fn power(&self, t: f32) -> f32 {
        let t4 = (t * t) * (t * t);
        (STEFAN_BOLTZMANN * (1.0 + self.intensity * (t4 - 1.0))).min(f32::MAX)
    }

    /// Emitted radiance per metre at temperature `t` kelvin (negative and NaN count as 0 K,
    /// as Cycles' `fmaxf` does).
    #[inline]
    pub fn radiance(&self, t: f32) -> Vec3 {
        let t = t.max(0.0);
        let power = self.power(t);
        if power > CLOSURE_WEIGHT_CUTOFF {
            (self.tint * power * blackbody_rec709(t)).clamp(Vec3::splat(-f32::MAX), Vec3::splat(f32::MAX))
        } else {
            Vec3::ZERO
        }
    }

    /// Per channel, an upper bound of `|radiance(T)|` over temperatures `T <= t_max`
    /// (zero where no such temperature emits).
    pub fn bound(&self, t_max: f32) -> Vec3 {
        let power = self.power(t_max.max(0.0));
        if power > CLOSURE_WEIGHT_CUTOFF {
            (self.tint * power * BLACKBODY_ABS_MAX * 1.0001).min(Vec3::splat(f32::MAX))
        } else {
            Vec3::ZERO
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_is_bounded_and_continuous_enough() {
        let mut max = Vec3::ZERO;
        for k in 0..(13_000 * 8) {
            let c = blackbody_rec709(k as f32 / 8.0);
            max = max.max(c.abs());
        }
        assert!(max.cmple(BLACKBODY_ABS_MAX).all(), "{max:?}");
        // Luminance about 1 (the fit is normalised), from 1000 K up.
        for t in [1000.0f32, 1500.0, 2000.0, 4000.0, 6500.0, 10000.0] {
            let c = blackbody_rec709(t);
            let y = 0.2126 * c.x + 0.7152 * c.y + 0.0722 * c.z;
            assert!((y - 1.0).abs() < 0.05, "{t}: {c:?} Y {y}");
        }
    }

    #[test]
    fn power_is_monotone_and_cut() {
        let bb = Blackbody {
            intensity: 1.0,
            tint: Vec3::ONE,
        };
        assert_eq!(bb.radiance(100.0), Vec3::ZERO);
        assert_eq!(bb.radiance(f32::NAN), Vec3::ZERO);
        assert_eq!(bb.radiance(-5000.0), Vec3::ZERO);
        let r = bb.radiance(1500.0);
        assert!((r.x / (STEFAN_BOLTZMANN * 1500f32.powi(4)) - blackbody_rec709(1500.0).x).abs() < 1e-4);
        for t in [200.0f32, 900.0, 1500.0, 3000.0, 20000.0] {
            let b = bb.bound(t);
            for k in 0..100 {
                let r = bb.radiance(t * k as f32 / 100.0);
                assert!(r.abs().cmple(b).all(), "{t} {k}: {r:?} > {b:?}");
            }
        }
    }
}
