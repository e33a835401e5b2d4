//! The media a ray crosses: per-ray index-space rays, majorant segments and coefficients.
//!
//! A ray that misses every medium's bounds does no medium work at all. With one medium the
//! segments come straight from its DDA; with several overlapping media the segment
//! streams are merged and their majorants (and coefficients) add.

use brume_vdb::FloatAccessor;
use glam::Vec3;
use smallvec::SmallVec;

use crate::Ray;
use crate::majorant::Dda;
use crate::medium::LocalRay;
use crate::phase::Phase;
use crate::scene::Scene;
use crate::tracking::{MajorantSegment, MergedSegments};

/// Per-thread state: one cached density accessor per medium, and one emission accessor per
/// emitting medium.
pub struct MediaAccessors<'s> {
    accessors: Vec<FloatAccessor<'s>>,
    emission: Vec<Option<FloatAccessor<'s>>>,
    /// Motion blur: the current camera sample's time, seconds from the frame (0 without
    /// blur); every ray of the path (shadow rays too) is looked up at it.
    pub time: f32,
    /// Motion blur: lookup points advected so far (moved to the stats per tile).
    pub advected: u64,
}

impl<'s> MediaAccessors<'s> {
    /// Accessors for every medium of `scene`.
    pub fn new(scene: &'s Scene) -> Self {
        MediaAccessors {
            accessors: scene.media.iter().map(|m| m.accessor()).collect(),
            emission: scene.media.iter().map(|m| m.emission_accessor()).collect(),
            time: 0.0,
            advected: 0,
        }
    }

    /// The density-index-space point medium `m` is looked up at for parameter `t` of
    /// its local ray `lr`: the ray's point advected to the sample's time (itself for a
    /// static medium, [`crate::GridMedium::advect`]).
    #[inline(always)]
    fn point(&mut self, m: &crate::GridMedium, lr: &LocalRay, t: f64) -> Vec3 {
        let p = lr.at(t);
        if m.has_velocity() {
            self.advected += 1;
            m.advect(p, self.time)
        } else {
            p
        }
    }

    /// Medium `i`'s emission accessor (`None` if it does not emit).
    pub fn emission_mut(&mut self, i: usize) -> Option<&mut FloatAccessor<'s>> {
        self.emission.get_mut(i).and_then(Option::as_mut)
    }
}

thread_local! {
    /// Reused buffer for volume-BVH candidates (no allocation per ray).
    static CANDIDATES: std::cell::RefCell<Vec<(u32, f64, f64)>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// The crossings of one ray with the scene's media, sorted by medium index.
pub struct RayMedia {
    hits: SmallVec<[(usize, LocalRay); 2]>,
}

/// The optical state at a real collision.
#[derive(Clone, Debug)]
pub struct Scatter {
    /// sigma_s / sigma_t per channel (the path throughput factor of a real collision).
    pub albedo: Vec3,
    /// The phase lobes at the point.
    pub phase: PhaseMix,
}

/// The phase function at a point: one medium's, or a mixture where media overlap.
#[derive(Clone, Debug)]
pub enum PhaseMix {
    /// A single medium's phase function.
    One(Phase),
    /// Lobes of overlapping media with per-channel weights `sigma_s,i / sigma_s` and
    /// scalar selection probabilities.
    Many(SmallVec<[(Vec3, f64, Phase); 2]>),
}

/// Phase evaluation: the per-channel value and the density with which `sample` draws it.
#[derive(Clone, Copy, Debug)]
pub struct PhaseEval {
    /// Per-channel phase value.
    pub value: Vec3,
    /// Sampling density (solid angle).
    pub pdf: f64,
}

impl PhaseMix {
    /// Evaluates the mixture for travel directions `d_in` → `d_out`.
    pub fn eval(&self, d_in: glam::DVec3, d_out: glam::DVec3) -> PhaseEval {
        match self {
            PhaseMix::One(hg) => {
                let p = hg.eval(d_in, d_out);
                PhaseEval {
                    value: Vec3::splat(p as f32),
                    pdf: p,
                }
            }
            PhaseMix::Many(lobes) => {
                let mut value = Vec3::ZERO;
                let mut pdf = 0.0;
                for (w, pick, hg) in lobes {
                    let p = hg.eval(d_in, d_out);
                    value += *w * p as f32;
                    pdf += pick * p;
                }
                PhaseEval { value, pdf }
            }
        }
    }

    /// How many lobes `sample` chooses between (its first number is unused with one).
    pub fn lobes(&self) -> usize {
        match self {
            PhaseMix::One(_) => 1,
            PhaseMix::Many(lobes) => lobes.len(),
        }
    }

    /// Samples a new travel direction; returns it with the throughput weight value / pdf
    /// and the pdf (for MIS).
    pub fn sample(&self, d_in: glam::DVec3, u0: f64, u1: f64, u2: f64) -> (glam::DVec3, Vec3, f64) {
        match self {
            PhaseMix::One(hg) => {
                let s = hg.sample(d_in, u1, u2);
                (s.d_out, Vec3::ONE, s.pdf)
            }
            PhaseMix::Many(lobes) => {
                let mut acc = 0.0;
                let mut chosen = lobes.len() - 1;
                for (i, (_, pick, _)) in lobes.iter().enumerate() {
                    acc += pick;
                    if u0 < acc {
                        chosen = i;
                        break;
                    }
                }
                let s = lobes[chosen].2.sample(d_in, u1, u2);
                let e = self.eval(d_in, s.d_out);
                let weight = if e.pdf > 0.0 { e.value / e.pdf as f32 } else { Vec3::ZERO };
                (s.d_out, weight, e.pdf)
            }
        }
    }
}

/// The coefficients at a tentative collision.
#[derive(Clone, Copy, Debug, Default)]
pub struct PointCoefficients {
    /// Total extinction.
    pub sigma_t: f32,
    /// Total emitted radiance per metre.
    pub emission: Vec3,
}

/// Majorant segments of a ray through the scene's media.
pub enum Segments<'s> {
    /// One medium: its DDA.
    One(Dda<'s>),
    /// Several media: merged DDAs.
    Many(MergedSegments<Dda<'s>>),
}

impl Iterator for Segments<'_> {
    type Item = MajorantSegment;

    #[inline(always)]
    fn next(&mut self) -> Option<MajorantSegment> {
        match self {
            Segments::One(d) => d.next(),
            Segments::Many(m) => m.next(),
        }
    }
}

impl RayMedia {
    /// The media `ray` crosses over `[0, t_max]`.
    #[inline]
    pub fn new(scene: &Scene, ray: &Ray, t_max: f64) -> Self {
        let mut hits = SmallVec::new();
        if let Some(bvh) = &scene.volume_bvh {
            // Candidates from the BVH, then each medium's own exact interval, in medium order.
            CANDIDATES.with(|cell| {
                let mut candidates = cell.borrow_mut();
                candidates.clear();
                bvh.intervals(ray.o, ray.d, t_max, &mut candidates);
                candidates.sort_by_key(|c| c.0);
                for &(id, _, _) in candidates.iter() {
                    if let Some(lr) = scene.media.get(id as usize).and_then(|m| m.intersect(ray, t_max)) {
                        hits.push((id as usize, lr));
                    }
                }
            });
            return RayMedia { hits };
        }
        for (i, m) in scene.media.iter().enumerate() {
            if let Some(lr) = m.intersect(ray, t_max) {
                hits.push((i, lr));
            }
        }
        RayMedia { hits }
    }

    /// Whether the ray crosses exactly one medium.
    #[inline]
    pub fn is_single(&self) -> bool {
        self.hits.len() == 1
    }

    /// Whether the ray crosses no medium.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.hits.is_empty()
    }

    /// The majorant segments along the ray.
    pub fn segments<'s>(&self, scene: &'s Scene) -> Segments<'s> {
        if self.hits.len() == 1 {
            let (i, lr) = &self.hits[0];
            Segments::One(scene.media[*i].segments(lr))
        } else {
            Segments::Many(MergedSegments::new(
                self.hits.iter().map(|(i, lr)| scene.media[*i].segments(lr)).collect(),
            ))
        }
    }

    /// World-space length of `voxels` voxels along the ray: the smallest over the media
    /// the ray crosses (index units per metre is the length of the index-space direction).
    pub fn voxel_step(&self, voxels: f64) -> f64 {
        self.hits.iter().map(|(_, lr)| voxels / lr.d.length()).fold(f64::INFINITY, f64::min)
    }

    /// Total extinction at parameter `t`.
    #[inline(always)]
    pub fn sigma_t(&self, scene: &Scene, acc: &mut MediaAccessors<'_>, t: f64) -> f32 {
        let mut sigma_t = 0.0;
        for (i, lr) in &self.hits {
            if t >= lr.t_min && t <= lr.t_max {
                let m = &scene.media[*i];
                let p = acc.point(m, lr, t);
                sigma_t += m.sigma_t(&mut acc.accessors[*i], p);
            }
        }
        sigma_t
    }

    /// Extinction and emission at parameter `t` (emission only looked up in emitting media).
    #[inline]
    pub fn coefficients(&self, scene: &Scene, acc: &mut MediaAccessors<'_>, t: f64) -> PointCoefficients {
        let mut c = PointCoefficients::default();
        for (i, lr) in &self.hits {
            if t >= lr.t_min && t <= lr.t_max {
                let m = &scene.media[*i];
                let p = acc.point(m, lr, t);
                c.sigma_t += m.sigma_t(&mut acc.accessors[*i], p);
                // Emitting media (only they) have an emission accessor.
                if let Some(Some(em_acc)) = acc.emission.get_mut(*i) {
                    c.emission += m.emission_at(em_acc, p);
                }
            }
        }
        c
    }

    /// The scattering state at a real collision at `t` (with total extinction `sigma_t` > 0).
    pub fn scatter(&self, scene: &Scene, acc: &mut MediaAccessors<'_>, t: f64, sigma_t: f32) -> Scatter {
        if self.hits.len() == 1 {
            let (i, lr) = &self.hits[0];
            let m = &scene.media[*i];
            return Scatter {
                albedo: if m.has_color_grid() {
                    m.albedo_at(acc.point(m, lr, t))
                } else {
                    m.albedo()
                },
                phase: PhaseMix::One(m.phase()),
            };
        }
        let mut sigma_s = Vec3::ZERO;
        let mut lobes: SmallVec<[(Vec3, f64, Phase); 2]> = SmallVec::new();
        for (i, lr) in &self.hits {
            if t >= lr.t_min && t <= lr.t_max {
                let m = &scene.media[*i];
                let p = acc.point(m, lr, t);
                let s = m.sigma_t(&mut acc.accessors[*i], p);
                if s > 0.0 {
                    let ss = m.albedo_at(p) * s;
                    sigma_s += ss;
                    lobes.push((ss, 0.0, m.phase()));
                }
            }
        }
        let albedo = if sigma_t > 0.0 { sigma_s / sigma_t } else { Vec3::ZERO };
        mix_lobes(lobes, sigma_s, albedo)
    }
}

/// Chromatic media (spectral MIS, `crate::spectral`): per-channel coefficients.
impl RayMedia {
    /// Whether any medium the ray crosses is chromatic.
    #[inline]
    pub fn is_chromatic(&self, scene: &Scene) -> bool {
        self.hits.iter().any(|(i, _)| scene.media[*i].is_chromatic())
    }

    /// The channel ratios for a per-channel control in ratio tracking: those of the one
    /// medium crossed, `None` where media overlap or its ratios vary per point.
    pub fn control_ratio(&self, scene: &Scene) -> Option<Vec3> {
        match self.hits.as_slice() {
            [(i, _)] => scene.media[*i].control_ratio(),
            _ => None,
        }
    }

    /// Total extinction per channel at parameter `t`.
    #[inline]
    pub fn sigma_t_rgb(&self, scene: &Scene, acc: &mut MediaAccessors<'_>, t: f64) -> Vec3 {
        let mut sigma_t = Vec3::ZERO;
        for (i, lr) in &self.hits {
            if t >= lr.t_min && t <= lr.t_max {
                let m = &scene.media[*i];
                let p = acc.point(m, lr, t);
                sigma_t += m.sigma_t_rgb(&mut acc.accessors[*i], p);
            }
        }
        sigma_t
    }

    /// Per-channel extinction and emission at parameter `t`.
    #[inline]
    pub fn coefficients_rgb(&self, scene: &Scene, acc: &mut MediaAccessors<'_>, t: f64) -> (Vec3, Vec3) {
        let (mut sigma_t, mut emission) = (Vec3::ZERO, Vec3::ZERO);
        for (i, lr) in &self.hits {
            if t >= lr.t_min && t <= lr.t_max {
                let m = &scene.media[*i];
                let p = acc.point(m, lr, t);
                sigma_t += m.sigma_t_rgb(&mut acc.accessors[*i], p);
                if let Some(Some(em_acc)) = acc.emission.get_mut(*i) {
                    emission += m.emission_at(em_acc, p);
                }
            }
        }
        (sigma_t, emission)
    }

    /// The scattering state at a real collision at `t` with per-channel extinction
    /// `sigma_t`: albedo `sigma_s,c / sigma_t,c` per channel, lobes weighted per channel.
    pub fn scatter_rgb(&self, scene: &Scene, acc: &mut MediaAccessors<'_>, t: f64, sigma_t: Vec3) -> Scatter {
        if self.hits.len() == 1 {
            return self.scatter(scene, acc, t, sigma_t.max_element());
        }
        let mut sigma_s = Vec3::ZERO;
        let mut lobes: SmallVec<[(Vec3, f64, Phase); 2]> = SmallVec::new();
        for (i, lr) in &self.hits {
            if t >= lr.t_min && t <= lr.t_max {
                let m = &scene.media[*i];
                let p = acc.point(m, lr, t);
                let s = m.sigma_t_rgb(&mut acc.accessors[*i], p);
                if s.max_element() > 0.0 {
                    let ss = m.albedo_at(p) * s;
                    sigma_s += ss;
                    lobes.push((ss, 0.0, m.phase()));
                }
            }
        }
        mix_lobes(lobes, sigma_s, sigma_s * reciprocal_or_zero(sigma_t))
    }
}

/// `1 / v` per channel, 0 where `v` is not positive.
#[inline]
fn reciprocal_or_zero(v: Vec3) -> Vec3 {
    Vec3::select(v.cmpgt(Vec3::ZERO), Vec3::ONE / v, Vec3::ZERO)
}

/// The scattering state of overlapping media at one point from their lobes `(sigma_s per
/// channel, _, phase)`: each lobe picked by its share of the summed `sigma_s` and weighted
/// per channel by its share of that channel.
fn mix_lobes(mut lobes: SmallVec<[(Vec3, f64, Phase); 2]>, sigma_s: Vec3, albedo: Vec3) -> Scatter {
    let inv = reciprocal_or_zero(sigma_s);
    let total: f64 = lobes.iter().map(|(ss, _, _)| f64::from(ss.element_sum())).sum();
    for lobe in lobes.iter_mut() {
        lobe.1 = if total > 0.0 {
            f64::from(lobe.0.element_sum()) / total
        } else {
            0.0
        };
        lobe.0 *= inv;
    }
    match lobes.len() {
        0 => Scatter {
            albedo: Vec3::ZERO,
            phase: PhaseMix::One(Phase::ISOTROPIC),
        },
        1 => Scatter {
            albedo,
            phase: PhaseMix::One(lobes[0].2),
        },
        _ => Scatter {
            albedo,
            phase: PhaseMix::Many(lobes),
        },
    }
}
