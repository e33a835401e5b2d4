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
}

/// Samples tentative collisions along `segments` and calls `at_collision(t, sigma_maj)` for
/// each, in order, until it returns `Break`. Returns `true` if the callback stopped the
/// walk, `false` if the ray left the last segment. Zero-majorant segments are skipped
/// without drawing random numbers.
#[inline]
pub fn sample_t_maj<I, F>(segments: I, sampler: &mut Sampler, mut at_collision: F) -> bool
where
    I: Iterator<Item = MajorantSegment>,
    F: FnMut(f64, f64, &mut Sampler) -> ControlFlow<()>,
{
    for seg in segments {
        if !(seg.sigma_maj > 0.0) {
            continue;
        }
        let mut t = seg.t_min;
        loop {
            t += sampler.exponential(seg.sigma_maj);
            if t >= seg.t_max {
                break;
            }
            if at_collision(t, seg.sigma_maj, sampler).is_break() {
                return true;
            }
        }
    }
    false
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
        for (_, cur) in &self.sources {
            let Some(s) = cur else { continue };
            if s.t_min <= self.t {
                sigma += s.sigma_maj;
                t_end = t_end.min(s.t_max);
            } else {
                t_end = t_end.min(s.t_min);
            }
        }
        let seg = MajorantSegment {
            t_min: self.t,
            t_max: t_end,
            sigma_maj: sigma,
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
            },
            MajorantSegment {
                t_min: 1.0,
                t_max: 3.0,
                sigma_maj: 2.0,
            },
        ];
        let b = vec![MajorantSegment {
            t_min: 0.5,
            t_max: 2.0,
            sigma_maj: 10.0,
        }];
        let c = vec![MajorantSegment {
            t_min: 4.0,
            t_max: 5.0,
            sigma_maj: 7.0,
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
        // sigma_t = 1.5 in a majorant of 4 over [0, 1]: T = exp(-1.5).
        let segs = [MajorantSegment {
            t_min: 0.0,
            t_max: 1.0,
            sigma_maj: 4.0,
        }];
        let mut s = Sampler::new(0, 0, 0);
        let n = 100_000;
        let (mut ratio_sum, mut delta_hits) = (0.0, 0u32);
        for _ in 0..n {
            let mut tr = 1.0;
            sample_t_maj(segs.iter().copied(), &mut s, |_, maj, _| {
                tr *= 1.0 - 1.5 / maj;
                ControlFlow::Continue(())
            });
            ratio_sum += tr;
            let absorbed = sample_t_maj(segs.iter().copied(), &mut s, |_, maj, smp| {
                if smp.next_f64() < 1.5 / maj {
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
}
