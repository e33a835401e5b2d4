//! Chromatic extinction: spectral MIS over the three channels (hero channel) and
//! per-channel ratio tracking, against the scalar majorant of the largest channel.
//!
//! A chromatic medium has `sigma_t,c(x) = ratio_c · sigma(x)` with `sigma` the scalar
//! extinction its majorant bounds and `ratio` in [0, 1] (largest 1), so one majorant
//! `sigma_maj` bounds every channel and the majorant transmittance `T_maj` is the same in
//! every channel. Following pbrt-v4's volpath (§14.3.3, after Miller et al. 2019, "A
//! null-scattering path integral formulation of light transport"):
//!
//! - **Free flights** (delta tracking) draw tentative collisions from `sigma_maj` and
//!   decide real vs. null with the probabilities of one **hero channel** `h`, chosen
//!   uniformly per camera path: real with `sigma_t,h / sigma_maj`. (Absorption is by
//!   weighting, as in the grey path: a real collision scatters, weighted by the albedo.)
//! - The path's contribution in channel `c` is `f_c / p_h`; the pdf of the same path had
//!   channel `c` been the hero is `p_c`. The **one-sample balance heuristic** over the hero
//!   choice weighs it `p_h / mean_c' p_c'`, giving `f_c / mean_c' p_c'`, i.e.
//!   `beta_c / mean(r_u)` with `beta = f / p_h` and `r_u = p / p_h` (pbrt's rescaled
//!   unidirectional probabilities). Each weight is at most 3x that channel's own
//!   estimator's, so no channel's variance blows up however different the channels are.
//!   Per event, with `T_maj` and `sigma_maj` common to all channels (they cancel):
//!   null collision `f_c ∝ p_c ∝ sigma_n,c = sigma_maj - sigma_t,c`; real collision
//!   `f_c ∝ sigma_s,c`, `p_c ∝ sigma_t,c`.
//! - `beta` and `r_u` are rescaled together after every event so that `mean(r_u) = 1`
//!   (the estimate `beta / mean(r_u)` is invariant under a common factor): `beta` then *is*
//!   the path throughput, and everything downstream (emission `beta · Le / sigma_maj`,
//!   next-event estimation, Russian roulette) is the grey path's code unchanged.
//! - **Shadow rays** estimate all three transmittances at once by ratio tracking against
//!   the common majorant (`T_c = Π (1 − sigma_t,c / sigma_maj)`, residual form with the
//!   per-channel control `ratio_c · sigma_min` where one medium is crossed). No channel is
//!   sampled, so no hero is involved; the next-event MIS weights stay the directional
//!   power heuristic (both techniques estimate every channel's transmittance without
//!   bias), which keeps the combination unbiased.
//!
//! Grey media never come here: a scene without chromatic media runs the scalar code,
//! bit for bit as before.

use glam::{DVec3, Vec3};

use crate::Sampler;
use crate::tracking::MajorantSegment;

/// The spectral-MIS state of a path: its hero channel and `r_u` (normalised to mean 1).
#[derive(Clone, Copy, Debug)]
pub struct SpectralMis {
    hero: usize,
    r_u: DVec3,
}

impl SpectralMis {
    /// A path whose hero channel is chosen by `u` in [0, 1).
    pub fn new(u: f64) -> Self {
        SpectralMis {
            hero: ((u * 3.0) as usize).min(2),
            r_u: DVec3::ONE,
        }
    }

    /// The hero channel (0, 1 or 2).
    pub fn hero(&self) -> usize {
        self.hero
    }

    /// The hero channel's component of `v`.
    #[inline]
    pub fn of_hero(&self, v: Vec3) -> f32 {
        v[self.hero]
    }

    /// Multiplies the path by an event with contribution `f` and per-channel pdfs `p`
    /// (up to a common factor), renormalising `r_u`. Returns `false` (and zeroes `beta`)
    /// if no channel could have sampled it.
    fn event(&mut self, beta: &mut Vec3, f: DVec3, p: DVec3) -> bool {
        let r_u = self.r_u * p;
        let m = r_u.element_sum() / 3.0;
        if !(m > 0.0 && m.is_finite()) {
            *beta = Vec3::ZERO;
            return false;
        }
        self.r_u = r_u / m;
        *beta = (beta.as_dvec3() * f / m).as_vec3();
        true
    }

    /// A null collision under majorant `sigma_maj` at a point of extinction `sigma_t`.
    pub fn null(&mut self, beta: &mut Vec3, sigma_maj: f64, sigma_t: Vec3) -> bool {
        let sigma_n = (DVec3::splat(sigma_maj) - sigma_t.as_dvec3()).max(DVec3::ZERO);
        self.event(beta, sigma_n, sigma_n)
    }

    /// A real collision (scattering, absorption by weighting) at a point of extinction
    /// `sigma_t` and albedo `albedo` (`sigma_s = albedo · sigma_t`).
    pub fn real(&mut self, beta: &mut Vec3, sigma_t: Vec3, albedo: Vec3) -> bool {
        let st = sigma_t.as_dvec3();
        self.event(beta, albedo.as_dvec3() * st, st)
    }
}

/// Below this running estimate (its largest channel), ratio tracking plays Russian
/// roulette (survival 1/2), as the scalar `tracking::ratio_tracking`.
const RATIO_RR_THRESHOLD: f64 = 0.2;

/// Per-channel residual ratio tracking: unbiased estimates of `exp(-∫ sigma_t,c)` for the
/// three channels along `segments`, with `sigma_t(t)` the per-channel extinction.
///
/// `control_ratio`: where the segments come from one medium whose channels are
/// `ratio · sigma` with `sigma >= sigma_min` (its channel ratios), the control extinction
/// of channel `c` is `ratio_c · sigma_min` and the residual rate `sigma_maj - sigma_min`
/// bounds every channel's residual; `None` (overlapping media) uses no control.
pub fn ratio_tracking_rgb<I, F>(segments: I, sampler: &mut Sampler, control_ratio: Option<Vec3>, sigma_t: F) -> Vec3
where
    I: Iterator<Item = MajorantSegment>,
    F: FnMut(f64) -> Vec3,
{
    let tau = sampler.optical_depth();
    ratio_tracking_rgb_from(segments, tau, sampler, control_ratio, sigma_t)
}

/// [`ratio_tracking_rgb`] with the first unit-rate optical depth `tau` given.
pub fn ratio_tracking_rgb_from<I, F>(segments: I, mut tau: f64, sampler: &mut Sampler, control_ratio: Option<Vec3>, mut sigma_t: F) -> Vec3
where
    I: Iterator<Item = MajorantSegment>,
    F: FnMut(f64) -> Vec3,
{
    let mut tr = DVec3::ONE;
    for seg in segments {
        if !(seg.sigma_maj > 0.0) {
            continue;
        }
        let (floor, control) = match control_ratio {
            Some(ratio) => {
                let floor = seg.sigma_min.clamp(0.0, seg.sigma_maj);
                (floor, ratio.as_dvec3() * floor)
            }
            None => (0.0, DVec3::ZERO),
        };
        if floor > 0.0 {
            tr *= (-control * (seg.t_max - seg.t_min)).exp();
            if !roulette(&mut tr, sampler) {
                return Vec3::ZERO;
            }
        }
        let residual = seg.sigma_maj - floor;
        if !(residual > 0.0) {
            continue;
        }
        let mut t = seg.t_min;
        loop {
            let t_next = t + tau / residual;
            if !(t_next < seg.t_max) {
                tau = (tau - (seg.t_max - t) * residual).max(0.0);
                break;
            }
            t = t_next;
            let s = sigma_t(t).as_dvec3();
            tr *= (DVec3::ONE - (s - control) / residual).max(DVec3::ZERO);
            if !roulette(&mut tr, sampler) {
                return Vec3::ZERO;
            }
            tau = sampler.optical_depth();
        }
    }
    tr.as_vec3()
}

/// Russian roulette on a running per-channel estimate, decided on its largest channel.
#[inline]
fn roulette(tr: &mut DVec3, sampler: &mut Sampler) -> bool {
    let max = tr.max_element();
    if max < RATIO_RR_THRESHOLD {
        if !(max > 0.0) || sampler.next_f64() < 0.5 {
            return false;
        }
        *tr *= 2.0;
    }
    true
}

#[cfg(test)]
mod tests {
    use std::ops::ControlFlow;

    use super::*;
    use crate::tracking::sample_t_maj;

    fn segs() -> Vec<MajorantSegment> {
        // A ramp sigma(t) = 1 + 2t over [0, 1] in two segments (exact minorants, loose
        // majorants); channels ratio (1, 0.3, 0.01).
        vec![
            MajorantSegment {
                t_min: 0.0,
                t_max: 0.5,
                sigma_maj: 2.5,
                sigma_min: 1.0,
            },
            MajorantSegment {
                t_min: 0.5,
                t_max: 1.0,
                sigma_maj: 3.5,
                sigma_min: 2.0,
            },
        ]
    }

    const RATIO: Vec3 = Vec3::new(1.0, 0.3, 0.01);

    /// Ratio tracking per channel, with and without the control, against exp(-2 ratio_c).
    #[test]
    fn rgb_ratio_tracking_is_unbiased_per_channel() {
        let exact = (-2.0 * RATIO.as_dvec3()).exp();
        let mut s = Sampler::new(4, 5, 6);
        let n = 200_000;
        for control in [Some(RATIO), None] {
            let (mut sum, mut sum2) = (DVec3::ZERO, DVec3::ZERO);
            for _ in 0..n {
                let tr = ratio_tracking_rgb(segs().into_iter(), &mut s, control, |t| RATIO * (1.0 + 2.0 * t) as f32).as_dvec3();
                sum += tr;
                sum2 += tr * tr;
            }
            let mean = sum / n as f64;
            let var = (sum2 / n as f64 - mean * mean) / n as f64;
            let z = (mean - exact) / var.max(DVec3::splat(1e-300)).sqrt();
            eprintln!("control {control:?}: mean {mean:?} exact {exact:?} z {z:?}");
            assert!(z.abs().max_element() < 4.5, "{z:?}");
        }
    }

    /// Delta tracking with a hero channel and spectral MIS: the estimate of the
    /// transmittance (a path that escapes contributes `beta`) is unbiased in every channel,
    /// and its per-channel relative variance stays bounded (no blow-up from the 100x
    /// channel difference).
    #[test]
    fn hero_delta_tracking_is_unbiased_per_channel() {
        let exact = (-2.0 * RATIO.as_dvec3()).exp();
        let mut s = Sampler::new(7, 8, 9);
        let n = 300_000;
        let (mut sum, mut sum2) = (DVec3::ZERO, DVec3::ZERO);
        for _ in 0..n {
            let mut mis = SpectralMis::new(s.next_f64());
            let mut beta = Vec3::ONE;
            let collided = sample_t_maj(segs().into_iter(), &mut s, |t, seg, smp| {
                let sigma = RATIO * (1.0 + 2.0 * t) as f32;
                if smp.next_f64() * seg.sigma_maj < f64::from(mis.of_hero(sigma)) {
                    ControlFlow::Break(())
                } else {
                    mis.null(&mut beta, seg.sigma_maj, sigma);
                    ControlFlow::Continue(())
                }
            });
            let est = if collided { DVec3::ZERO } else { beta.as_dvec3() };
            sum += est;
            sum2 += est * est;
        }
        let mean = sum / n as f64;
        let var = sum2 / n as f64 - mean * mean;
        let z = (mean - exact) / (var / n as f64).sqrt();
        let rel_var = var / (exact * exact);
        eprintln!("mean {mean:?} exact {exact:?} z {z:?} relative variance {rel_var:?}");
        assert!(z.abs().max_element() < 4.5, "{z:?}");
        // A single-channel delta tracker has relative variance (1 - T) / T <= 6.4 here; the
        // mixture is within a few times that in every channel.
        assert!(rel_var.max_element() < 20.0, "{rel_var:?}");
    }
}
