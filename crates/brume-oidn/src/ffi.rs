//! The FFI to libOpenImageDenoise 1.4 (C API, `OpenImageDenoise/oidn.h`): the only module
//! of Brume with `unsafe`, because calling C is unsafe by definition. Invariants upheld here:
//! every buffer handed to OIDN is a live Rust slice of exactly `width * height` RGB `f32`
//! pixels for the whole filter execution (the function borrows them until it returns); every
//! handle is released on every path (the `Drop` guards); strings are NUL-terminated literals.
#![allow(unsafe_code)]

use std::ffi::{CStr, c_char, c_void};

type Device = *mut c_void;
type Filter = *mut c_void;

const DEVICE_TYPE_CPU: i32 = 1;
const FORMAT_FLOAT3: i32 = 3;
const ERROR_NONE: i32 = 0;

#[link(name = "OpenImageDenoise")]
unsafe extern "C" {
    fn oidnNewDevice(kind: i32) -> Device;
    fn oidnCommitDevice(device: Device);
    fn oidnGetDeviceError(device: Device, message: *mut *const c_char) -> i32;
    fn oidnReleaseDevice(device: Device);
    fn oidnNewFilter(device: Device, kind: *const c_char) -> Filter;
    #[allow(clippy::too_many_arguments)]
    fn oidnSetSharedFilterImage(
        filter: Filter,
        name: *const c_char,
        ptr: *mut c_void,
        format: i32,
        width: usize,
        height: usize,
        byte_offset: usize,
        byte_pixel_stride: usize,
        byte_row_stride: usize,
    );
    fn oidnSetFilter1b(filter: Filter, name: *const c_char, value: bool);
    fn oidnCommitFilter(filter: Filter);
    fn oidnExecuteFilter(filter: Filter);
    fn oidnReleaseFilter(filter: Filter);
}

struct DeviceGuard(Device);

impl Drop for DeviceGuard {
    fn drop(&mut self) {
        // SAFETY: a device from oidnNewDevice, released once.
        unsafe { oidnReleaseDevice(self.0) }
    }
}

struct FilterGuard(Filter);

impl Drop for FilterGuard {
    fn drop(&mut self) {
        // SAFETY: a filter from oidnNewFilter, released once (before its device: declared after it).
        unsafe { oidnReleaseFilter(self.0) }
    }
}

fn error(device: Device) -> Result<(), String> {
    let mut message: *const c_char = std::ptr::null();
    // SAFETY: a live device; OIDN writes a pointer to its own NUL-terminated string (or null).
    let code = unsafe { oidnGetDeviceError(device, &mut message) };
    if code == ERROR_NONE {
        return Ok(());
    }
    let text = if message.is_null() {
        String::new()
    } else {
        // SAFETY: OIDN's message string, valid until the next call on this device.
        unsafe { CStr::from_ptr(message) }.to_string_lossy().into_owned()
    };
    Err(format!("error {code}: {text}"))
}

/// Runs the `RT` filter; all slices hold `w * h` pixels (checked by the caller).
pub(crate) fn denoise_rt(
    w: usize,
    h: usize,
    color: &[[f32; 3]],
    albedo: Option<&[[f32; 3]]>,
    normal: Option<&[[f32; 3]]>,
    output: &mut [[f32; 3]],
) -> Result<(), String> {
    let n = w * h;
    if color.len() != n || output.len() != n || albedo.is_some_and(|a| a.len() != n) || normal.is_some_and(|a| a.len() != n) {
        return Err("image sizes differ".into());
    }
    // SAFETY: plain constructor; a null device is reported below.
    let device = DeviceGuard(unsafe { oidnNewDevice(DEVICE_TYPE_CPU) });
    if device.0.is_null() {
        return Err("could not create a CPU device".into());
    }
    // SAFETY: a live device.
    unsafe { oidnCommitDevice(device.0) };
    error(device.0)?;
    // SAFETY: a live, committed device; a NUL-terminated name.
    let filter = FilterGuard(unsafe { oidnNewFilter(device.0, c"RT".as_ptr()) });
    error(device.0)?;
    if filter.0.is_null() {
        return Err("could not create the RT filter".into());
    }
    let stride = std::mem::size_of::<[f32; 3]>();
    let set = |name: &CStr, ptr: *mut c_void| {
        // SAFETY: `ptr` points at `n` contiguous [f32; 3] pixels that outlive the filter's
        // execution below (borrowed for this whole function); OIDN only reads inputs.
        unsafe { oidnSetSharedFilterImage(filter.0, name.as_ptr(), ptr, FORMAT_FLOAT3, w, h, 0, stride, stride * w) }
    };
    set(c"color", color.as_ptr().cast_mut().cast());
    if let Some(a) = albedo {
        set(c"albedo", a.as_ptr().cast_mut().cast());
    }
    if let Some(nrm) = normal {
        set(c"normal", nrm.as_ptr().cast_mut().cast());
    }
    set(c"output", output.as_mut_ptr().cast());
    // SAFETY: a live filter; NUL-terminated names; then commit and run on the images above.
    unsafe {
        oidnSetFilter1b(filter.0, c"hdr".as_ptr(), true);
        oidnCommitFilter(filter.0);
    }
    error(device.0)?;
    // SAFETY: a committed filter whose images are all live (see above).
    unsafe { oidnExecuteFilter(filter.0) };
    error(device.0)?;
    drop(filter);
    Ok(())
}
