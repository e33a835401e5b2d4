//! Intel Open Image Denoise (1.4 C API) behind a safe function: [`denoise`] runs the `RT`
//! filter (HDR beauty, optional albedo and normal auxiliary images) on the CPU.
//!
//! `unsafe` lives in the private `ffi` module only: calling a C library cannot be anything
//! else. Its invariants (buffer sizes and lifetimes, release of every handle) are upheld
//! there and nowhere else; the rest of Brume forbids `unsafe`.

#[cfg(brume_oidn)]
mod ffi;

use std::fmt;

/// Images handed to the denoiser, row-major RGB `f32`, `width * height` pixels each.
#[derive(Clone, Copy, Debug)]
pub struct Images<'a> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// The noisy HDR beauty.
    pub color: &'a [[f32; 3]],
    /// First-hit albedo, in [0, 1] (optional).
    pub albedo: Option<&'a [[f32; 3]]>,
    /// First-hit normal, world space, in [-1, 1] (optional; OIDN needs `albedo` with it).
    pub normal: Option<&'a [[f32; 3]]>,
}

/// What went wrong.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum OidnError {
    /// The build did not find libOpenImageDenoise.
    NotLinked,
    /// Sizes that do not match, or a normal without an albedo.
    InvalidInput(String),
    /// OIDN reported an error.
    Library(String),
}

impl fmt::Display for OidnError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            OidnError::NotLinked => write!(
                f,
                "this build has no Open Image Denoise (run tools/setup.sh --oidn, or set BRUME_OIDN_DIR to a folder with libOpenImageDenoise.so, and rebuild)"
            ),
            OidnError::InvalidInput(why) => write!(f, "denoiser input: {why}"),
            OidnError::Library(why) => write!(f, "Open Image Denoise: {why}"),
        }
    }
}

impl std::error::Error for OidnError {}

/// Whether the library is linked into this build.
pub fn available() -> bool {
    cfg!(brume_oidn)
}

/// Denoises `images.color` with OIDN's `RT` filter (`hdr` on), using the auxiliary images
/// given. Non-finite inputs are replaced by 0 first (OIDN's output would be undefined).
///
/// # Errors
/// [`OidnError::NotLinked`] without the library, [`OidnError::InvalidInput`] for bad sizes,
/// [`OidnError::Library`] when OIDN fails.
pub fn denoise(images: &Images<'_>) -> Result<Vec<[f32; 3]>, OidnError> {
    let n = images
        .width
        .checked_mul(images.height)
        .filter(|&n| n > 0)
        .ok_or_else(|| OidnError::InvalidInput(format!("an empty or huge {} x {} image", images.width, images.height)))?;
    let check = |what: &str, len: usize| {
        if len == n {
            Ok(())
        } else {
            Err(OidnError::InvalidInput(format!("{what} has {len} pixels, {n} expected")))
        }
    };
    check("the colour image", images.color.len())?;
    if let Some(a) = images.albedo {
        check("the albedo image", a.len())?;
    }
    if let Some(nrm) = images.normal {
        check("the normal image", nrm.len())?;
        if images.albedo.is_none() {
            return Err(OidnError::InvalidInput("a normal image needs an albedo image too".into()));
        }
    }
    let clean = |img: &[[f32; 3]]| -> Vec<[f32; 3]> { img.iter().map(|p| p.map(|v| if v.is_finite() { v } else { 0.0 })).collect() };
    let color = clean(images.color);
    let albedo = images
        .albedo
        .map(|a| clean(a).into_iter().map(|p| p.map(|v| v.clamp(0.0, 1.0))).collect::<Vec<_>>());
    let normal = images
        .normal
        .map(|nrm| clean(nrm).into_iter().map(|p| p.map(|v| v.clamp(-1.0, 1.0))).collect::<Vec<_>>());
    run(images.width, images.height, &color, albedo.as_deref(), normal.as_deref())
}

#[cfg(brume_oidn)]
fn run(
    w: usize,
    h: usize,
    color: &[[f32; 3]],
    albedo: Option<&[[f32; 3]]>,
    normal: Option<&[[f32; 3]]>,
) -> Result<Vec<[f32; 3]>, OidnError> {
    let mut output = vec![[0.0f32; 3]; color.len()];
    ffi::denoise_rt(w, h, color, albedo, normal, &mut output).map_err(OidnError::Library)?;
    Ok(output)
}

#[cfg(not(brume_oidn))]
fn run(
    w: usize,
    h: usize,
    color: &[[f32; 3]],
    albedo: Option<&[[f32; 3]]>,
    normal: Option<&[[f32; 3]]>,
) -> Result<Vec<[f32; 3]>, OidnError> {
    let _ = (w, h, color, albedo, normal);
    Err(OidnError::NotLinked)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_sizes_are_refused_before_the_library() {
        let c = vec![[0.5f32; 3]; 6];
        let e = denoise(&Images {
            width: 3,
            height: 3,
            color: &c,
            albedo: None,
            normal: None,
        })
        .unwrap_err();
        assert!(
            matches!(e, OidnError::InvalidInput(ref s) if s.contains("6 pixels, 9 expected")),
            "{e}"
        );
        let e = denoise(&Images {
            width: 3,
            height: 2,
            color: &c,
            albedo: None,
            normal: Some(&c),
        })
        .unwrap_err();
        assert!(e.to_string().contains("needs an albedo"), "{e}");
    }

    /// A flat image with noise comes back flatter (only where the library is linked).
    #[test]
    fn denoising_reduces_noise() {
        if !available() {
            eprintln!("brume-oidn: library not linked, skipped");
            return;
        }
        let (w, h) = (64usize, 64usize);
        let mut state = 12345u32;
        let mut next = || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 8) as f32 / 16_777_216.0
        };
        let noisy: Vec<[f32; 3]> = (0..w * h).map(|_| [0.5 + 0.4 * (next() - 0.5); 3]).collect();
        let out = denoise(&Images {
            width: w,
            height: h,
            color: &noisy,
            albedo: None,
            normal: None,
        })
        .expect("denoise");
        let mse = |img: &[[f32; 3]]| img.iter().map(|p| f64::from(p[0] - 0.5).powi(2)).sum::<f64>() / img.len() as f64;
        let (before, after) = (mse(&noisy), mse(&out));
        eprintln!("mse before {before:.3e}, after {after:.3e}");
        assert!(after < 0.25 * before, "mse before {before}, after {after}");
    }
}
