use brume_render::integrators::{Integrator, ThreadContext};
use brume_render::{RayMarch, Sampler, VolPath};
use brume_tests::{build_file, shared};
fn est(built: &brume_scene::build::BuiltScene, integ: &dyn Integrator, ray: brume_render::Ray, n: u32, seed: u64) -> (f64, f64) {
    let mut ctx = ThreadContext::new(&built.scene);
    let (mut s, mut s2) = (0.0, 0.0);
    for k in 0..n { let mut smp = Sampler::new(seed, 0, u64::from(k)); let l = integ.radiance(&built.scene, ray, &mut smp, &mut ctx).radiance.x as f64; s += l; s2 += l * l; }
    let m = s / n as f64; (m, ((s2 - s * m) / (n as f64 - 1.0) / n as f64).sqrt())
}
fn main() {
    let built = build_file(&shared("scenes/cloud_sky.toml"));
    let step: f64 = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(2.0);
    for (x, y) in [(60u32, 40u32), (80, 50), (70, 60), (90, 45), (55, 55), (75, 35)] {
        let ray = built.scene.camera.generate_ray(x, y, 0.5, 0.5);
        let (a, ea) = est(&built, &VolPath::new(2), ray, 400_000, 1);
        let (b, eb) = est(&built, &RayMarch { step, max_depth: 2 }, ray, 20_000, 2);
        println!("({x},{y}): volpath {a:.5} ± {ea:.5}  raymarch {b:.5} ± {eb:.5}  z {:.2}", (b - a) / (ea * ea + eb * eb).sqrt());
    }
}
