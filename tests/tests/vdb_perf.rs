//! A quick timing probe (ignored by default; the real figures come from
//! `cargo bench -p brume-benches --bench vdb`):
//! `cargo test --release -p brume-tests --test vdb_perf -- --ignored --nocapture`.

use std::path::Path;
use std::time::Instant;

use brume_vdb::VdbFile;

#[test]
#[ignore = "timing probe, run by hand"]
fn load_timing() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/assets/cloud.vdb");
    let bytes = std::fs::read(&path).expect("asset");
    for _ in 0..3 {
        let start = Instant::now();
        let n = 50;
        for _ in 0..n {
            let file = VdbFile::from_bytes(&path, bytes.clone()).expect("opens");
            std::hint::black_box(file.read_float_grid("density").expect("density"));
        }
        println!(
            "cloud.vdb parse + decode (in memory): {:.3} ms",
            start.elapsed().as_secs_f64() * 1e3 / n as f64
        );
    }
}
