//! With `--features oidn`: the run-time search path of libOpenImageDenoise (and its
//! libtbb), which brume-oidn's build script found (link arguments do not pass from a
//! library to the binaries that use it).

fn main() {
    println!("cargo:rerun-if-env-changed=DEP_OPENIMAGEDENOISE_ROOT");
    if let Some(dir) = std::env::var_os("DEP_OPENIMAGEDENOISE_ROOT") {
        println!("cargo:rustc-link-arg=-Wl,--disable-new-dtags,-rpath,{}", dir.to_string_lossy());
    }
}
