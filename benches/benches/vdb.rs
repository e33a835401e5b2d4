//! VDB ingestion: load time of cloud.vdb (ours and vdb-rs's) and trilinear lookups per
//! second, with and without the caching accessor. See README.md for figures.

use std::fs::File;
use std::hint::black_box;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use brume_vdb::{VdbFile, Vec3};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

fn cloud() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/assets/cloud.vdb")
}

/// Fixed-seed points: uniform in the active bbox (random access), and a ray-march-like walk
/// (coherent access, half-voxel steps).
fn points(lo: Vec3, hi: Vec3, n: usize) -> (Vec<Vec3>, Vec<Vec3>) {
    let mut state = 0x1234_5678_9ABC_DEF0u64;
    let mut unit = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 40) as f32 / (1u64 << 24) as f32
    };
    let size = hi - lo;
    let random = (0..n).map(|_| lo + Vec3::new(unit(), unit(), unit()) * size).collect();
    let mut march = Vec::with_capacity(n);
    while march.len() < n {
        let start = lo + Vec3::new(unit(), unit(), 0.0) * size;
        let dir = Vec3::new(unit() - 0.5, unit() - 0.5, 1.0).normalize() * 0.5;
        let mut p = start;
        while march.len() < n && p.z <= hi.z {
            march.push(p);
            p += dir;
        }
    }
    (random, march)
}

fn load(c: &mut Criterion) {
    let path = cloud();
    let mut group = c.benchmark_group("vdb_load");
    group.sample_size(20);
    group.bench_function("brume_open_and_read_density", |b| {
        b.iter(|| {
            let file = VdbFile::open(&path).expect("opens");
            black_box(file.read_float_grid("density").expect("density"))
        })
    });
    group.bench_function("vdb_rs_open_and_read_density", |b| {
        b.iter(|| {
            let mut reader = vdb_rs::VdbReader::new(BufReader::new(File::open(&path).expect("file"))).expect("opens");
            black_box(reader.read_grid::<f32>("density").expect("density"))
        })
    });
    group.finish();
}

fn lookups(c: &mut Criterion) {
    let grid = VdbFile::open(&cloud()).expect("opens").read_float_grid("density").expect("density");
    let (lo, hi) = grid.active_index_bbox().expect("bbox");
    let (random, march) = points(lo.as_vec3(), hi.as_vec3(), 1 << 16);
    let mut group = c.benchmark_group("vdb_trilinear");
    group.throughput(Throughput::Elements(random.len() as u64));
    group.bench_function("random_no_accessor", |b| {
        b.iter(|| random.iter().map(|&p| grid.sample_trilinear(p)).sum::<f32>())
    });
    group.bench_function("random_accessor", |b| {
        b.iter(|| {
            let mut accessor = grid.accessor();
            random.iter().map(|&p| accessor.sample_trilinear(p)).sum::<f32>()
        })
    });
    group.bench_function("march_no_accessor", |b| {
        b.iter(|| march.iter().map(|&p| grid.sample_trilinear(p)).sum::<f32>())
    });
    group.bench_function("march_accessor", |b| {
        b.iter(|| {
            let mut accessor = grid.accessor();
            march.iter().map(|&p| accessor.sample_trilinear(p)).sum::<f32>()
        })
    });
    group.bench_function("random_point_lookup", |b| {
        b.iter(|| random.iter().map(|&p| grid.value(p.as_ivec3())).sum::<f32>())
    });
    group.finish();
}

criterion_group!(benches, load, lookups);
criterion_main!(benches);
