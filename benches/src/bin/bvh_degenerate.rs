//! `bvh_degenerate`: `TriangleBvh::build` time on degenerate input — n copies of one
//! triangle (coincident), n zero-area triangles (three equal vertices / collinear), n
//! coincident near-collinear slivers (non-zero area), and a 100k-triangle mesh with 100k
//! coincident triangles mixed in. One build each, wall time (see README.md, "BVH").
//!
//! ```sh
//! cargo run --release -p brume-benches --bin bvh_degenerate -- 10000 100000
//! ```

use std::time::Instant;

use brume_bvh::TriangleBvh;
use glam::Vec3;

fn grid_mesh(n: usize) -> Vec<[Vec3; 3]> {
    let side = ((n / 2) as f64).sqrt().ceil() as usize;
    let mut triangles = Vec::with_capacity(2 * side * side);
    for j in 0..side {
        for i in 0..side {
            let p = |di: usize, dj: usize| Vec3::new((i + di) as f32, ((i * 7 + j * 13) % 5) as f32 * 0.1, (j + dj) as f32);
            triangles.push([p(0, 0), p(1, 0), p(1, 1)]);
            triangles.push([p(0, 0), p(1, 1), p(0, 1)]);
        }
    }
    triangles
}

fn main() {
    let sizes: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let sizes = if sizes.is_empty() { vec![10_000, 100_000] } else { sizes };
    let triangle = [Vec3::new(0.0, 0.0, 0.0), Vec3::new(1.0, 0.0, 0.0), Vec3::new(0.0, 1.0, 0.0)];
    let sliver = [Vec3::new(0.0, 0.0, 0.0), Vec3::new(1.0, 1.0, 1.0), Vec3::new(2.0, 2.0, 2.000_001)];
    for &n in &sizes {
        let cases: Vec<(&str, Vec<[Vec3; 3]>)> = vec![
            ("coincident", vec![triangle; n]),
            ("zero-area (a = b = c)", vec![[Vec3::ONE; 3]; n]),
            ("zero-area (collinear)", vec![[Vec3::ZERO, Vec3::ONE, Vec3::splat(2.0)]; n]),
            ("coincident slivers", vec![sliver; n]),
            ("mesh + coincident", {
                let mut t = grid_mesh(n);
                t.extend(std::iter::repeat_n(triangle, n));
                t
            }),
        ];
        for (name, triangles) in cases {
            let len = triangles.len();
            let start = Instant::now();
            let bvh = TriangleBvh::build(triangles);
            let seconds = start.elapsed().as_secs_f64();
            println!(
                "n = {n:>7}  {name:<24} {len:>7} tris ({:>7} hittable)  {seconds:>8.3} s",
                bvh.hittable_len()
            );
        }
    }
}
