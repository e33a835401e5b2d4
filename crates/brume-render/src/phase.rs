//! The Henyey–Greenstein phase function.
//!
//! Directions are travel directions: `d_in` is the direction the light was travelling
//! before the scattering event and `d_out` after it, so `g > 0` scatters forward
//! (`d_out` close to `d_in`). `p(d_in, d_out)` integrates to one over `d_out`.

use std::f64::consts::PI;

use glam::DVec3;

use crate::frame::Frame;

/// A Henyey–Greenstein lobe with asymmetry `g` in (-1, 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HenyeyGreenstein {
    /// Mean cosine of the scattering angle.
    pub g: f64,
}

/// A sampled scattering direction with its density (equal to the phase value).
#[derive(Clone, Copy, Debug)]
pub struct PhaseSample {
    /// The new travel direction.
    pub d_out: DVec3,
    /// Solid-angle density of `d_out`, which equals `p(d_in, d_out)` for HG.
    pub pdf: f64,
}

impl HenyeyGreenstein {
    /// The phase function for the cosine between the two travel directions.
    #[inline]
    pub fn eval_cos(&self, cos_theta: f64) -> f64 {
        let g = self.g;
        let denom = 1.0 + g * g - 2.0 * g * cos_theta;
        (1.0 - g * g) / (4.0 * PI * denom * denom.max(1e-300).sqrt())
    }

    /// `p(d_in, d_out)`.
    #[inline]
    pub fn eval(&self, d_in: DVec3, d_out: DVec3) -> f64 {
        self.eval_cos(d_in.dot(d_out).clamp(-1.0, 1.0))
    }

    /// Samples `d_out` proportionally to `p(d_in, ·)` from two uniform numbers.
    pub fn sample(&self, d_in: DVec3, u1: f64, u2: f64) -> PhaseSample {
        let g = self.g;
        let cos_theta = if g.abs() < 1e-3 {
            1.0 - 2.0 * u1
        } else {
            let s = (1.0 - g * g) / (1.0 - g + 2.0 * g * u1);
            ((1.0 + g * g - s * s) / (2.0 * g)).clamp(-1.0, 1.0)
        };
        let sin_theta = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
        let phi = 2.0 * PI * u2;
        let frame = Frame::from_z(d_in);
        let d_out = frame
            .to_world(DVec3::new(sin_theta * phi.cos(), sin_theta * phi.sin(), cos_theta))
            .normalize();
        PhaseSample {
            d_out,
            pdf: self.eval_cos(cos_theta),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Integrates p over the sphere by a midpoint rule in cos(theta).
    fn integral(g: f64) -> f64 {
        let hg = HenyeyGreenstein { g };
        let n = 200_000;
        (0..n)
            .map(|i| {
                let c = -1.0 + 2.0 * (i as f64 + 0.5) / n as f64;
                hg.eval_cos(c) * 2.0 * PI * (2.0 / n as f64)
            })
            .sum()
    }

    #[test]
    fn normalised() {
        for g in [-0.9, -0.3, 0.0, 0.5, 0.9] {
            assert!((integral(g) - 1.0).abs() < 1e-4, "g = {g}: {}", integral(g));
        }
    }

    #[test]
    fn mean_cosine_is_g() {
        let mut s = crate::Sampler::new(3, 0, 0);
        for g in [-0.9, 0.0, 0.3, 0.9] {
            let hg = HenyeyGreenstein { g };
            let d_in = DVec3::new(0.3, -0.5, 0.8).normalize();
            let n = 200_000;
            let mut sum = 0.0;
            let mut sum2 = 0.0;
            for _ in 0..n {
                let smp = hg.sample(d_in, s.next_f64(), s.next_f64());
                let c = smp.d_out.dot(d_in);
                sum += c;
                sum2 += c * c;
            }
            let mean = sum / n as f64;
            let se = ((sum2 / n as f64 - mean * mean) / n as f64).sqrt();
            assert!((mean - g).abs() < 4.0 * se + 1e-9, "g = {g}: mean {mean} se {se}");
        }
    }

    /// Sampling matches evaluation: a chi-square test of the sampled cos(theta) histogram
    /// against the bin probabilities integrated from `eval_cos`, and of phi uniformity.
    #[test]
    fn sampling_matches_evaluation_chi_square() {
        let bins = 40;
        let n = 400_000;
        // chi-square critical value for 39 degrees of freedom at p = 0.001.
        let chi2_crit = 72.05;
        for g in [-0.9, -0.5, 0.0, 0.3, 0.9] {
            let hg = HenyeyGreenstein { g };
            let d_in = DVec3::new(-0.2, 0.9, 0.1).normalize();
            let frame = Frame::from_z(d_in);
            let mut hist_cos = vec![0u32; bins];
            let mut hist_phi = vec![0u32; bins];
            let mut s = crate::Sampler::new(11, g.to_bits(), 0);
            for _ in 0..n {
                let smp = hg.sample(d_in, s.next_f64(), s.next_f64());
                let c = smp.d_out.dot(d_in).clamp(-1.0, 1.0);
                assert!((smp.pdf - hg.eval(d_in, smp.d_out)).abs() <= 1e-9 * smp.pdf.max(1.0));
                hist_cos[(((c + 1.0) * 0.5 * bins as f64) as usize).min(bins - 1)] += 1;
                let phi = smp.d_out.dot(frame.y).atan2(smp.d_out.dot(frame.x)) + PI;
                hist_phi[((phi / (2.0 * PI) * bins as f64) as usize).min(bins - 1)] += 1;
            }
            let mut chi2_cos = 0.0;
            for (b, count) in hist_cos.iter().enumerate() {
                let sub = 200;
                let width = 2.0 / bins as f64;
                let prob: f64 = (0..sub)
                    .map(|k| {
                        let c = -1.0 + width * (b as f64 + (k as f64 + 0.5) / sub as f64);
                        2.0 * PI * hg.eval_cos(c) * width / sub as f64
                    })
                    .sum();
                let expected = prob * n as f64;
                chi2_cos += (f64::from(*count) - expected).powi(2) / expected;
            }
            let expected = n as f64 / bins as f64;
            let chi2_phi: f64 = hist_phi.iter().map(|c| (f64::from(*c) - expected).powi(2) / expected).sum();
            assert!(chi2_cos < chi2_crit, "g = {g}: chi2(cos) = {chi2_cos}");
            assert!(chi2_phi < chi2_crit, "g = {g}: chi2(phi) = {chi2_phi}");
        }
    }

    /// g > 0 scatters forward, along the travel direction.
    #[test]
    fn orientation() {
        let d = DVec3::new(0.0, 0.0, 1.0);
        let fwd = HenyeyGreenstein { g: 0.9 };
        assert!(fwd.eval(d, d) > 100.0 * fwd.eval(d, -d));
        let back = HenyeyGreenstein { g: -0.9 };
        assert!(back.eval(d, -d) > 100.0 * back.eval(d, d));
    }
}
