//! brume-bvh: build time and ray throughput (closest hit and occlusion, incoherent random
//! rays, on 1 and 2 threads) on a ~1M-triangle displaced sphere generated here. See
//! README.md ("BVH") for figures.

use std::hint::black_box;
use std::time::Duration;

use brume_bvh::TriangleBvh;
use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use glam::{DVec3, Vec3};
use rayon::prelude::*;

/// A sphere of radius ~1 as a latitude-longitude grid of `n_lon` x `n_lat` quads (two
/// triangles each), radially displaced by a few octaves of sines (bumpy, not convex).
fn displaced_sphere(n_lon: usize, n_lat: usize) -> Vec<[Vec3; 3]> {
    let point = |i: usize, j: usize| {
        let phi = i as f32 / n_lon as f32 * std::f32::consts::TAU;
        let theta = j as f32 / n_lat as f32 * std::f32::consts::PI;
        let dir = Vec3::new(theta.sin() * phi.cos(), theta.cos(), theta.sin() * phi.sin());
        let bump = 0.08 * (7.0 * phi).sin() * (5.0 * theta).sin()
            + 0.03 * (31.0 * phi + 3.0 * theta).sin()
            + 0.01 * (97.0 * theta).sin() * (53.0 * phi).cos();
        dir * (1.0 + bump)
    };
    let mut triangles = Vec::with_capacity(2 * n_lon * n_lat);
    for j in 0..n_lat {
        for i in 0..n_lon {
            let (a, b) = (point(i, j), point(i + 1, j));
            let (c, d) = (point(i + 1, j + 1), point(i, j + 1));
            triangles.push([a, b, c]);
            triangles.push([a, c, d]);
        }
    }
    triangles
}

/// Fixed-seed incoherent rays: origins in the cube [-2, 2]^3, directions uniform.
/// Occlusion rays are segments between two such points (`t_max` = 1).
fn random_rays(n: usize) -> (Vec<(DVec3, DVec3)>, Vec<(DVec3, DVec3)>) {
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut unit = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut point = || DVec3::new(unit(), unit(), unit()) * 4.0 - 2.0;
    let mut closest = Vec::with_capacity(n);
    let mut shadow = Vec::with_capacity(n);
    for _ in 0..n {
        let (o, target) = (point(), point());
        closest.push((o, (target - o).normalize_or(DVec3::Y)));
        shadow.push((o, target - o));
    }
    (closest, shadow)
}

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
