use brume_render::integrators::{Integrator, ThreadContext};
use brume_render::{Sampler, VolPath};
use brume_tests::{build_file, density_integral, shared};
fn main() {
    let built = build_file(&shared("scenes/box_absorb.toml"));
    let scene = &built.scene;
    let m = &scene.media[0];
    let (x, y) = (111u32, 93u32);
    let pixel = u64::from(y * 160 + x);
    let vp = VolPath::new(64);
    let mut ctx = ThreadContext::new(scene);
    for s in 0..32u64 {
        let mut smp = Sampler::new(0, pixel, s);
        let ray = scene.camera.generate_ray(x, y, smp.next_f64(), smp.next_f64());
        let tau = 2.0 * density_integral(m, &ray, 0.0, f64::INFINITY);
        let l = vp.radiance(scene, ray, &mut smp, &mut ctx).radiance;
        // Many independent runs of the same ray.
        let n = 20000;
        let mut esc = 0;
        for k in 0..n { let mut s2 = Sampler::new(99, k, s); if vp.radiance(scene, ray, &mut s2, &mut ctx).radiance.x > 0.0 { esc += 1; } }
        let lr = m.intersect(&ray, f64::INFINITY);
        println!("s {s}: T exact {:.5}, MC {:.5}, this sample {:.3}  lr {:?}", (-tau).exp(), esc as f64 / n as f64, l.x, lr.map(|l| (l.t_min, l.t_max, l.o + l.d * l.t_min)));
    }
}
