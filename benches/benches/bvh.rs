//! brume-bvh: build time and ray throughput (closest hit and occlusion, incoherent random
//! rays, on 1 and 2 threads) on a ~1M-triangle displaced sphere generated here. See
//! README.md ("BVH") for figures.

use std::hint::black_box;
use std::time::Duration;

use brume_benches::bvh_workload::{displaced_sphere, random_rays};
use brume_bvh::TriangleBvh;
use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use rayon::prelude::*;

fn bench_bvh(c: &mut Criterion) {
    let triangles = displaced_sphere(1000, 500);
    let n_triangles = triangles.len();
    let mut group = c.benchmark_group("bvh");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(12))
        .warm_up_time(Duration::from_secs(2));

    group.throughput(Throughput::Elements(n_triangles as u64));
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
        group.bench_function(format!("build_1m_tris_{threads}t"), |b| {
            b.iter_batched(
                || triangles.clone(),
                |t| pool.install(|| black_box(TriangleBvh::build(t))),
                BatchSize::LargeInput,
            )
        });
    }

    let bvh = TriangleBvh::build(triangles);
    let n_rays = 200_000;
    let (closest, shadow) = random_rays(n_rays);
    let hits = closest
        .iter()
        .filter(|(o, d)| bvh.intersect(*o, *d, 0.0, f64::INFINITY).is_some())
        .count();
    let blocked = shadow.iter().filter(|(o, d)| bvh.occluded(*o, *d, 0.0, 1.0)).count();
    eprintln!("bvh bench: {n_triangles} triangles; {hits}/{n_rays} closest rays hit, {blocked}/{n_rays} shadow rays blocked");

    group.throughput(Throughput::Elements(n_rays as u64));
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
        group.bench_function(format!("closest_{threads}t"), |b| {
            b.iter(|| {
                pool.install(|| {
                    closest
                        .par_chunks(1024)
                        .map(|chunk| {
                            chunk
                                .iter()
                                .filter(|(o, d)| bvh.intersect(*o, *d, 0.0, f64::INFINITY).is_some())
                                .count()
                        })
                        .sum::<usize>()
                })
            })
        });
        group.bench_function(format!("occluded_{threads}t"), |b| {
            b.iter(|| {
                pool.install(|| {
                    shadow
                        .par_chunks(1024)
                        .map(|chunk| chunk.iter().filter(|(o, d)| bvh.occluded(*o, *d, 0.0, 1.0)).count())
                        .sum::<usize>()
                })
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_bvh);
criterion_main!(benches);
