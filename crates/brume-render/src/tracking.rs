//! The majorant-segment sampler: one free-flight sampler, two uses.
//!
//! [`sample_t_maj`] walks the majorant segments of a ray and samples tentative collisions
//! with the piecewise-constant majorant (the exponential's memorylessness lets it restart
//! at every segment boundary). Delta tracking (the path tracer's free flights) and ratio
//! tracking (shadow rays) are two callbacks to it, as in pbrt-v4 (§14.2, `SampleT_maj`).

use std::ops::ControlFlow;

use crate::Sampler;

/// A piece of a ray over which the majorant is constant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MajorantSegment {
    /// Start of the segment (ray parameter, metres).
    pub t_min: f64,
    /// End of the segment.
    pub t_max: f64,
    /// The majorant over the segment, 1/m.
    pub sigma_maj: f64,
    /// A minorant over the segment (`0 <= sigma_min <= sigma_t <= sigma_maj`), 1/m.
    pub sigma_min: f64,
}

/// Samples tentative collisions along `segments` (one unit-rate optical depth per
/// collision, spent across segments) and calls `at_collision(t, segment)` for
/// each, in order, until it returns `Break`. Returns `true` if the callback stopped the
/// walk, `false` if the ray left the last segment. Zero-majorant segments are skipped
/// without drawing random numbers.
#[inline]
pub fn sample_t_maj<I, F>(segments: I, sampler: &mut Sampler, at_collision: F) -> bool
where
    I: Iterator<Item = MajorantSegment>,
    F: FnMut(f64, &MajorantSegment, &mut Sampler) -> ControlFlow<()>,
{
    let tau = sampler.optical_depth();
    sample_t_maj_from(segments, tau, sampler, at_collision)
}

/// [`sample_t_maj`] with the first unit-rate optical depth `tau` given (a stratified
/// dimension, [`Sampler::ld_optical_depth`]); the later ones come from `sampler`'s stream.
#[inline]
pub fn sample_t_maj_from<I, F>(segments: I, mut tau: f64, sampler: &mut Sampler, mut at_collision: F) -> bool
where
    I: Iterator<Item = MajorantSegment>,
    F: FnMut(f64, &MajorantSegment, &mut Sampler) -> ControlFlow<()>,
{
    // One unit-rate optical depth per tentative collision, carried across segment
    // boundaries (the exponential is memoryless): thin segments cost no logarithm.
    for seg in segments {
        if !(seg.sigma_maj > 0.0) {
            continue;
        }
        let mut t = seg.t_min;
        loop {
            let t_next = t + tau / seg.sigma_maj;
            if !(t_next < seg.t_max) {
                tau = (tau - (seg.t_max - t) * seg.sigma_maj).max(0.0);
                break;
            }
            t = t_next;
            if at_collision(t, &seg, sampler).is_break() {
                return true;
            }
            tau = sampler.optical_depth();
        }
    }
    false
}

/// Below this running estimate, ratio tracking plays Russian roulette (survival 1/2).
const RATIO_RR_THRESHOLD: f64 = 0.2;

/// Residual ratio tracking (Novák et al. 2014): an unbiased estimate of the transmittance
/// `exp(-∫ sigma_t)` along `segments`, with `sigma_t(t)` the extinction at parameter `t`.
///
/// Each segment's minorant is the control extinction: its part `exp(-sigma_min · length)`
/// is exact, and only the residual `sigma_t - sigma_min` (bounded by
/// `sigma_maj - sigma_min`) is ratio-tracked, with tentative collisions at that rate:
/// `T ≈ Π_segments exp(-sigma_min · len) · Π_collisions (1 - (sigma_t - sigma_min) /
/// (sigma_maj - sigma_min))`. With a zero minorant this is plain ratio tracking; where
/// the minorant equals the majorant it needs no lookups at all. Russian roulette with
/// survival 1/2 once the running estimate is below 0.2 keeps it unbiased and short.
pub fn ratio_tracking<I, F>(segments: I, sampler: &mut Sampler, sigma_t: F) -> f64
where
    I: Iterator<Item = MajorantSegment>,
    F: FnMut(f64) -> f64,
{
    let tau = sampler.optical_depth();
    ratio_tracking_from(segments, tau, sampler, sigma_t)
}

/// [`ratio_tracking`] with the first unit-rate optical depth `tau` given (a stratified
/// dimension); the later ones come from `sampler`'s stream.
#[inline(always)]
pub fn ratio_tracking_from<I, F>(segments: I, mut tau: f64, sampler: &mut Sampler, mut sigma_t: F) -> f64
where
    I: Iterator<Item = MajorantSegment>,
    F: FnMut(f64) -> f64,
{
    let mut tr = 1.0f64;
    for seg in segments {
        if !(seg.sigma_maj > 0.0) {
            continue;
        }
        let control = seg.sigma_min.clamp(0.0, seg.sigma_maj);
        if control > 0.0 {
            tr *= (-control * (seg.t_max - seg.t_min)).exp();
            if !roulette(&mut tr, sampler) {
                return 0.0;
            }
        }
        let residual = seg.sigma_maj - control;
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
            tr *= (1.0 - (sigma_t(t) - control) / residual).max(0.0);
            if !roulette(&mut tr, sampler) {
                return 0.0;
            }
            tau = sampler.optical_depth();
        }
    }
    tr
}

/// Russian roulette on a running transmittance estimate: below the threshold it survives
/// with probability 1/2 and doubles. Returns false when the estimate is (or becomes) zero.
#[inline]
fn roulette(tr: &mut f64, sampler: &mut Sampler) -> bool {
    if *tr < RATIO_RR_THRESHOLD {
        if !(*tr > 0.0) || sampler.next_f64() < 0.5 {
            return false;
        }
        *tr *= 2.0;
    }
    true
}

/// Merges the segment streams of several overlapping media into one stream whose majorant
/// is the sum of the majorants covering each piece of the ray.
#[derive(Debug)]
pub struct MergedSegments<I: Iterator<Item = MajorantSegment>> {
    sources: Vec<(I, Option<MajorantSegment>)>,
    t: f64,
}

impl<I: Iterator<Item = MajorantSegment>> MergedSegments<I> {
    /// Merges `sources`, each sorted and contiguous.
    pub fn new(sources: Vec<I>) -> Self {
        let mut sources: Vec<(I, Option<MajorantSegment>)> = sources
            .into_iter()
            .map(|mut it| {
                let first = it.next();
                (it, first)
            })
            .collect();
        sources.retain(|(_, s)| s.is_some());
        let t = sources.iter().filter_map(|(_, s)| s.map(|s| s.t_min)).fold(f64::INFINITY, f64::min);
        MergedSegments { sources, t }
    }
}

impl<I: Iterator<Item = MajorantSegment>> Iterator for MergedSegments<I> {
    type Item = MajorantSegment;

    fn next(&mut self) -> Option<MajorantSegment> {
        // Drop segments that end at or before the sweep position.
        for (it, cur) in self.sources.iter_mut() {
            while let Some(s) = *cur {
                if s.t_max <= self.t {
                    *cur = it.next();
                } else {
                    break;
                }
            }
        }
        self.sources.retain(|(_, s)| s.is_some());
        if self.sources.is_empty() {
            return None;
        }
        let mut t_end = f64::INFINITY;
        let mut sigma = 0.0;
        let mut sigma_min = 0.0;
        for (_, cur) in &self.sources {
            let Some(s) = cur else { continue };
            if s.t_min <= self.t {
                sigma += s.sigma_maj;
                sigma_min += s.sigma_min;
                t_end = t_end.min(s.t_max);
            } else {
                t_end = t_end.min(s.t_min);
            }
        }
        let seg = MajorantSegment {
            t_min: self.t,
            t_max: t_end,
            sigma_maj: sigma,
            sigma_min,
        };
        self.t = t_end;
        Some(seg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merge_sums_overlaps() {
        let a = vec![
            MajorantSegment {
                t_min: 0.0,
                t_max: 1.0,
                sigma_maj: 1.0,
                sigma_min: 0.0,
            },
            MajorantSegment {
                t_min: 1.0,
                t_max: 3.0,
                sigma_maj: 2.0,
                sigma_min: 0.0,
            },
        ];
        let b = vec![MajorantSegment {
            t_min: 0.5,
            t_max: 2.0,
            sigma_maj: 10.0,
            sigma_min: 0.0,
        }];
        let c = vec![MajorantSegment {
            t_min: 4.0,
            t_max: 5.0,
            sigma_maj: 7.0,
            sigma_min: 0.0,
        }];
        let merged: Vec<_> = MergedSegments::new(vec![a.into_iter(), b.into_iter(), c.into_iter()]).collect();
        let expect = [
            (0.0, 0.5, 1.0),
            (0.5, 1.0, 11.0),
            (1.0, 2.0, 12.0),
            (2.0, 3.0, 2.0),
            (3.0, 4.0, 0.0),
            (4.0, 5.0, 7.0),
        ];
        assert_eq!(merged.len(), expect.len(), "{merged:?}");
        for (m, e) in merged.iter().zip(expect) {
            assert_eq!((m.t_min, m.t_max, m.sigma_maj), e);
        }
    }

    #[test]
    fn homogeneous_transmittance_by_ratio_and_delta_tracking() {
        // sigma_t = 1.5 over [0, 1] under majorants between 1.5 and 6 on 12 uneven
        // segments (an optical depth carried across many boundaries): T = exp(-1.5).
        let cuts = [0.0, 0.01, 0.02, 0.1, 0.15, 0.3, 0.31, 0.5, 0.55, 0.7, 0.9, 0.97, 1.0];
        let segs: Vec<MajorantSegment> = cuts
            .windows(2)
            .enumerate()
            .map(|(i, w)| MajorantSegment {
                t_min: w[0],
                t_max: w[1],
                sigma_maj: 1.5 + (i % 4) as f64 * 1.5,
                sigma_min: 0.0,
            })
            .collect();
        let mut s = Sampler::new(0, 0, 0);
        let n = 100_000;
        let (mut ratio_sum, mut delta_hits) = (0.0, 0u32);
        for _ in 0..n {
            let mut tr = 1.0;
            sample_t_maj(segs.iter().copied(), &mut s, |_, seg, _| {
                tr *= 1.0 - 1.5 / seg.sigma_maj;
                ControlFlow::Continue(())
            });
            ratio_sum += tr;
            let absorbed = sample_t_maj(segs.iter().copied(), &mut s, |_, seg, smp| {
                if smp.next_f64() < 1.5 / seg.sigma_maj {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            });
            if !absorbed {
                delta_hits += 1;
            }
        }
        let t = (-1.5f64).exp();
        let se = (t * (1.0 - t) / n as f64).sqrt();
        assert!((f64::from(delta_hits) / n as f64 - t).abs() < 4.0 * se);
        assert!((ratio_sum / n as f64 - t).abs() < 4.0 * se);
    }

    /// Residual ratio tracking against the closed form on a linear ramp
    /// sigma_t(t) = 1 + 2t over [0, 1] (optical depth 2), split into two segments with
    /// exact minorants and loose majorants; and with the minorant equal to a constant
    /// extinction it is exact with no lookups.
    #[test]
    fn residual_ratio_tracking_is_unbiased() {
        let segs = [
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
        ];
        let exact = (-2.0f64).exp();
        let mut s = Sampler::new(1, 2, 3);
        let n = 200_000;
        for control in [true, false] {
            let (mut sum, mut sum2, mut lookups) = (0.0, 0.0, 0u64);
            for _ in 0..n {
                let it = segs.iter().map(|seg| MajorantSegment {
                    sigma_min: if control { seg.sigma_min } else { 0.0 },
                    ..*seg
                });
                let tr = ratio_tracking(it, &mut s, |t| {
                    lookups += 1;
                    1.0 + 2.0 * t
                });
                sum += tr;
                sum2 += tr * tr;
            }
            let mean = sum / n as f64;
            let var = (sum2 / n as f64 - mean * mean) / n as f64;
            let z = (mean - exact) / var.sqrt();
            eprintln!(
                "control {control}: mean {mean:.5} (exact {exact:.5}), z {z:.2}, lookups/ray {:.2}",
                lookups as f64 / n as f64
            );
            assert!(z.abs() < 4.0, "control {control}: z = {z}");
        }
        let homogeneous = [MajorantSegment {
            t_min: 0.0,
            t_max: 2.0,
            sigma_maj: 0.75,
            sigma_min: 0.75,
        }];
        let tr = ratio_tracking(homogeneous.iter().copied(), &mut s, |_| panic!("no lookup expected"));
        assert!((tr - (-1.5f64).exp()).abs() < 1e-12, "{tr}");
    }
}
