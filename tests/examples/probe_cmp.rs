use brume_tests::stats::*;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let a = brume_exr::read_exr(std::path::Path::new(&args[1])).unwrap().rgb().unwrap();
    let b = brume_exr::read_exr(std::path::Path::new(&args[2])).unwrap().rgb().unwrap();
    let vb = brume_exr::read_exr(std::path::Path::new(&args[3])).unwrap().rgb().unwrap();
    let fa: Vec<f64> = a.iter().flat_map(|p| p.map(f64::from)).collect();
    let fb: Vec<f64> = b.iter().flat_map(|p| p.map(f64::from)).collect();
    let fvb: Vec<f64> = vb.iter().flat_map(|p| p.map(f64::from)).collect();
    let ma = fa.iter().sum::<f64>() / fa.len() as f64; let mb = fb.iter().sum::<f64>() / fb.len() as f64;
    println!("mean a {ma:.6} b {mb:.6} ratio {:.5} relmse {:.3e}", ma / mb, rel_mse(&fa, &fb));
    // per-region ratio: rows bands
    let w = 160; let h = 120;
    for band in 0..6 { let (mut sa, mut sb) = (0.0, 0.0); for y in band*20..(band+1)*20 { for x in 0..w { let i = (y*w+x)*3; sa += fa[i]; sb += fb[i]; } } println!("band {band}: ratio {:.5}", sa/sb); }
    let _ = h;
    // noise_relmse-like: mean(var/(b^2+eps)) for eps candidates
    for eps in [1e-4, 1e-3, 1e-2] { let v: f64 = fvb.iter().zip(&fb).map(|(v, b)| v / (b*b + eps)).sum::<f64>() / fb.len() as f64; println!("eps {eps}: mean var/(b^2+eps) = {v:.4e}"); }
    let mse: f64 = fvb.iter().sum::<f64>() / fvb.len() as f64; println!("mean var {mse:.4e}");
}
