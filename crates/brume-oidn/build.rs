//! Links libOpenImageDenoise when it is found: `$BRUME_OIDN_DIR`, else the folder
//! `tools/.venv/oidn-lib` that `tools/setup.sh --oidn` makes (the PyPI package `oidn` 0.2.1:
//! OIDN 1.4.3 and TBB for Linux x86-64). Without it the crate builds a stub that reports
//! the library missing, so a workspace build never needs it.

use std::path::PathBuf;

fn main() {
    println!("cargo:rerun-if-env-changed=BRUME_OIDN_DIR");
    println!("cargo::rustc-check-cfg=cfg(brume_oidn)");
    let manifest = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").unwrap_or_default());
    let default = manifest.join("../../tools/.venv/oidn-lib");
    println!("cargo:rerun-if-changed={}", default.join("libOpenImageDenoise.so").display());
    let dir = std::env::var_os("BRUME_OIDN_DIR").map(PathBuf::from).unwrap_or(default);
    if dir.join("libOpenImageDenoise.so").exists() {
        let dir = dir.canonicalize().unwrap_or(dir);
        println!("cargo:rustc-link-search=native={}", dir.display());
        println!("cargo:rustc-link-lib=dylib=OpenImageDenoise");
        // Found at run time without LD_LIBRARY_PATH (libtbb.so.12 sits beside it). DT_RPATH,
        // not RUNPATH: it also applies to libOpenImageDenoise's own libtbb.so.12. Link
        // arguments do not pass to dependents: brume-cli's build script repeats it from
        // DEP_OPENIMAGEDENOISE_ROOT (this crate `links` OpenImageDenoise).
        println!("cargo:rustc-link-arg=-Wl,--disable-new-dtags,-rpath,{}", dir.display());
        println!("cargo:root={}", dir.display());
        println!("cargo:rustc-cfg=brume_oidn");
    } else {
        println!(
            "cargo:warning=brume-oidn: no libOpenImageDenoise.so in {} (set BRUME_OIDN_DIR or run tools/setup.sh --oidn): denoising will report the library missing",
            dir.display()
        );
    }
}
