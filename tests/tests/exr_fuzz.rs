//! A quick run of the EXR fuzzer in the default tier (the long run is the `fuzz_compare`
//! binary): mutated EXRs decode within the memory limit or give an error, never a panic
//! or an abort, and the header-lying mutations are refused by the limit before decoding.

use std::process::Command;

use brume_tests::exr_fuzz::{self, LIMIT_BYTES, Outcome};
use brume_tests::scratch_dir;

#[test]
fn three_hundred_mutated_exrs_decode_or_fail_cleanly() {
    let seeds = exr_fuzz::seeds(&scratch_dir("exr_fuzz"));
    // Every seed is valid as made.
    for (i, seed) in seeds.iter().enumerate() {
        let image = brume_exr::decode_exr(std::path::Path::new("seed.exr"), seed.clone(), LIMIT_BYTES);
        assert!(image.is_ok(), "seed {i}: {image:?}");
    }
    let summary = exr_fuzz::run(&seeds, 7, 0, 300, |_| {});
    eprintln!("{summary:?}");
    assert!(summary.panics.is_empty(), "panics: {:?}", summary.panics);
    assert_eq!(summary.cases, 300);
    // The mutations reach the decoder (some cases still decode), the parser refuses some,
    // and the size lies are caught by the memory limit.
    assert!(summary.count(Outcome::Ok) > 10, "{summary:?}");
    assert!(summary.count(Outcome::Exr) > 10, "{summary:?}");
    assert!(summary.count(Outcome::TooLarge) > 5, "{summary:?}");
    assert!(summary.largest_decoded <= LIMIT_BYTES);
}

/// The same loop in the real binary under an address-space limit of 1 GiB: an allocation
/// that escaped the 64 MiB limit (such as the 14.4 GB one a 60000 x 60000 header asked for)
/// would abort the process.
#[test]
fn the_fuzzer_binary_runs_under_an_address_space_limit() {
    let bin = env!("CARGO_BIN_EXE_fuzz_compare");
    let out = Command::new("sh")
        .arg("-c")
        .arg(format!("ulimit -v 1048576 && exec '{bin}' --cases 300 --seed 3"))
        .output()
        .expect("run fuzz_compare");
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprintln!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "fuzz_compare failed: {:?}", out.status);
    assert!(stdout.contains("done: 300 cases") && stdout.contains(", 0 panics"), "{stdout}");
    assert!(stdout.contains("TooLarge"), "{stdout}");
}
