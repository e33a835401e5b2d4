use brume_vdb::{VdbFile, Vec3};
fn main() {
    let f = VdbFile::open(std::path::Path::new("/work/shared/assets/box.vdb")).unwrap();
    let g = f.read_float_grid("density").unwrap();
    let mut acc = g.accessor();
    let mut s = brume_render::Sampler::new(1, 2, 3);
    let mut bad = 0;
    for i in 0..2_000_000 {
        let p = Vec3::new(s.next_f32() * 80.0 - 40.0, s.next_f32() * 80.0 - 40.0, s.next_f32() * 80.0 - 40.0);
        let a = acc.sample_trilinear(p);
        let b = g.sample_trilinear(p);
        if a != b { bad += 1; if bad < 10 { println!("{i} {p:?} acc {a} grid {b}"); } }
    }
    println!("bad {bad}");
}
