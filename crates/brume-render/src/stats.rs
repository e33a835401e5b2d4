//! Render statistics: the counts that matter, summed over threads deterministically.

use std::ops::AddAssign;

/// Counters gathered while rendering.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RenderStats {
    /// Camera samples traced.
    pub camera_samples: u64,
    /// Real (scattering or absorbing) collisions of delta tracking.
    pub real_collisions: u64,
    /// Null collisions of delta tracking.
    pub null_collisions: u64,
    /// Real collisions accepted below the minorant, without a density lookup.
    pub minorant_accepts: u64,
    /// Shadow rays traced.
    pub shadow_rays: u64,
    /// Tentative collisions of ratio tracking on shadow rays.
    pub shadow_collisions: u64,
    /// Samples whose radiance was NaN or infinite (zeroed, never written to the image).
    pub nonfinite_samples: u64,
    /// Non-finite voxels the scene's density grids held, treated as zero density (each
    /// distinct grid once, however many volumes share it).
    pub nonfinite_voxels: u64,
    /// Majorant segments walked by delta and ratio tracking (the DDA's work: empty space
    /// and huge densities must keep it bounded by the image, not by the numbers).
    pub majorant_segments: u64,
    /// Next-event-estimation samples of the emissive media (`crate::volume_light`).
    pub emission_nee_samples: u64,
    /// Motion blur: camera samples given a time in the shutter (0 without blur).
    pub time_samples: u64,
    /// Motion blur: lookup points advected by a velocity field (0 without blur).
    pub advected_lookups: u64,
}

impl AddAssign for RenderStats {
    fn add_assign(&mut self, o: Self) {
        self.camera_samples += o.camera_samples;
        self.real_collisions += o.real_collisions;
        self.null_collisions += o.null_collisions;
        self.minorant_accepts += o.minorant_accepts;
        self.shadow_rays += o.shadow_rays;
        self.shadow_collisions += o.shadow_collisions;
        self.nonfinite_samples += o.nonfinite_samples;
        self.nonfinite_voxels += o.nonfinite_voxels;
        self.majorant_segments += o.majorant_segments;
        self.emission_nee_samples += o.emission_nee_samples;
        self.time_samples += o.time_samples;
        self.advected_lookups += o.advected_lookups;
    }
}

impl RenderStats {
    /// Density lookups of delta tracking (tentative collisions not accepted by the minorant).
    pub fn delta_lookups(&self) -> u64 {
        self.real_collisions + self.null_collisions - self.minorant_accepts
    }

    /// Null collisions per real collision of delta tracking.
    pub fn null_per_real(&self) -> f64 {
        self.null_collisions as f64 / (self.real_collisions.max(1)) as f64
    }
}
