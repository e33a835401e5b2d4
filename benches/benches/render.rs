//! Render benchmarks: end-to-end cloud_sky at fixed spp, and the majorant traversal and
//! tracking primitives per ray.

use std::hint::black_box;
use std::path::PathBuf;

use brume_render::integrators::ThreadContext;
use brume_render::ray_media::RayMedia;
use brume_render::{RayMarch, Sampler, VolPath, render};
use criterion::{Criterion, criterion_group, criterion_main};

fn shared(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared").join(rel)
}

fn built(scene: &str) -> brume_scene::build::BuiltScene {
    let desc = brume_scene::load_scene(&shared(scene)).expect("scene");
    brume_scene::build::build_scene(&desc).expect("build")
}

fn end_to_end(c: &mut Criterion) {
    let b = built("scenes/cloud_sky.toml");
    let mut settings = b.settings;
    settings.spp = 16;
    let mut group = c.benchmark_group("cloud_sky 160x120");
    group.sample_size(10);
    group.bench_function("volpath 16 spp", |bench| {
        bench.iter(|| black_box(render(&b.scene, &VolPath::new(64), &settings, &|_| {})))
    });
    let mut s1 = settings;
    s1.spp = 1;
    group.bench_function("raymarch step 2, 1 spp", |bench| {
        bench.iter(|| black_box(render(&b.scene, &RayMarch { step: 2.0, max_depth: 2 }, &s1, &|_| {})))
    });
    group.finish();
}

fn per_ray(c: &mut Criterion) {
    let b = built("scenes/cloud_sky.toml");
    let scene = &b.scene;
    // Camera rays through the cloud's image region.
    let rays: Vec<_> = (0..4096u32)
        .map(|i| scene.camera.generate_ray(40 + i % 80, 20 + (i / 80) % 80, 0.5, 0.5))
        .collect();
    let mut group = c.benchmark_group("per ray");
    group.bench_function("majorant DDA segments (4096 rays)", |bench| {
        bench.iter(|| {
            let mut n = 0usize;
            for r in &rays {
                let media = RayMedia::new(scene, r, f64::INFINITY);
                if !media.is_empty() {
                    n += media.segments(scene).count();
                }
            }
            black_box(n)
        })
    });
    group.bench_function("ratio-tracked transmittance (4096 rays)", |bench| {
        let mut ctx = ThreadContext::new(scene);
        let mut sampler = Sampler::new(1, 2, 3);
        bench.iter(|| {
            let mut t = 0.0f32;
            for r in &rays {
                t += brume_render::integrators::volpath::transmittance(scene, r, f64::INFINITY, &mut sampler, &mut ctx);
            }
            black_box(t)
        })
    });
    group.finish();
}

criterion_group!(benches, end_to_end, per_ray);
criterion_main!(benches);
