use brume_tests::{build_file, shared};
use glam::DVec3;
fn main() {
    let built = build_file(&shared("scenes/cloud_sky.toml"));
    let m = &built.scene.media[0];
    let g = m.density();
    let (lo, hi) = g.active_index_bbox().unwrap();
    let mut s = brume_render::Sampler::new(5, 5, 5);
    let mut viol = 0; let mut maxr: f32 = 0.0;
    let mut acc = m.accessor();
    for _ in 0..5_000_000 {
        let p = DVec3::new(
            lo.x as f64 - 1.0 + s.next_f64() * (hi.x - lo.x + 2) as f64,
            lo.y as f64 - 1.0 + s.next_f64() * (hi.y - lo.y + 2) as f64,
            lo.z as f64 - 1.0 + s.next_f64() * (hi.z - lo.z + 2) as f64);
        let st = m.sigma_t(&mut acc, p.as_vec3());
        let mj = m.majorant().sigma_at(p);
        if st > mj { viol += 1; if viol < 5 { println!("viol at {p:?}: sigma_t {st} maj {mj}"); } }
        if mj > 0.0 { maxr = maxr.max(st / mj); }
    }
    println!("violations {viol}, max ratio {maxr}, cell {} dims {:?} max {}", m.majorant().cell_size(), m.majorant().dims(), m.majorant().max_sigma());
}
