//! `bvh_throughput`: single-thread closest-hit and occlusion throughput of `TriangleBvh`
//! on the BVH bench's 1M-triangle displaced sphere and 200k rays (see README.md, "BVH
//! against Embree"). Rays are rounded to f32 first so that Embree (f32 only) traces exactly
//! the same rays; `--dump DIR` writes the mesh, the rays and our answers for
//! `benches/embree_bvh.py`.
//!
//! ```sh
//! cargo build --release -p brume-benches --bin bvh_throughput
//! taskset -c 1 target/release/bvh_throughput --repeats 5 --dump /tmp/bvh_dump
//! ```

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context as _;
use brume_benches::bvh_workload::{displaced_sphere, random_rays};
use brume_bvh::{TraversalStats, TriangleBvh};
use glam::DVec3;

fn round_f32(v: DVec3) -> DVec3 {
    v.as_vec3().as_dvec3()
}

/// CPU time of the whole process so far (user + system, all threads; `/proc/self/stat`,
/// clock ticks of 10 ms), or 0 where that is not available.
fn process_cpu_s() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the command name (which may hold spaces) in parentheses.
    let Some(rest) = stat.rsplit(')').next() else { return 0.0 };
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok()).unwrap_or(0.0);
    // utime and stime are fields 14 and 15 of the line, 12 and 13 after the name.
    (ticks(11) + ticks(12)) / 100.0
}

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let (mut repeats, mut dump, mut n_rays, mut builds_only) = (5usize, None::<PathBuf>, 200_000usize, false);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--repeats" => repeats = args.next().context("--repeats N")?.parse()?,
            "--rays" => n_rays = args.next().context("--rays N")?.parse()?,
            "--dump" => dump = Some(args.next().context("--dump DIR")?.into()),
            "--builds-only" => builds_only = true,
            other => anyhow::bail!("unknown argument {other} (expected --repeats N, --rays N, --dump DIR, --builds-only)"),
        }
    }
    let triangles = displaced_sphere(1000, 500);
    // Builds run on a one-thread pool: the figure is per core, like the traversal's.
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let mut build_s = Vec::new();
    let mut bvh = None;
    let mut build_cpu = Vec::new();
    for _ in 0..if builds_only { repeats.max(1) } else { repeats.clamp(1, 3) } {
        let input = triangles.clone();
        let (start, cpu) = (Instant::now(), process_cpu_s());
        let built = pool.install(|| TriangleBvh::build(input));
        build_s.push(start.elapsed().as_secs_f64());
        build_cpu.push(process_cpu_s() - cpu);
        bvh = Some(built);
    }
    let bvh = bvh.context("built")?;
    // The issue's build goal is on two threads: time that too (same tree: the build is
    // deterministic on any thread count).
    let pool2 = rayon::ThreadPoolBuilder::new().num_threads(2).build()?;
    let mut build2_s = Vec::new();
    let mut build2_cpu = Vec::new();
    for _ in 0..if builds_only { repeats.max(1) } else { repeats.clamp(1, 3) } {
        let input = triangles.clone();
        let (start, cpu) = (Instant::now(), process_cpu_s());
        let built = pool2.install(|| TriangleBvh::build(input));
        build2_s.push(start.elapsed().as_secs_f64());
        build2_cpu.push(process_cpu_s() - cpu);
        drop(built);
    }
    if builds_only {
        for (threads, wall, cpu) in [(1, &build_s, &build_cpu), (2, &build2_s, &build2_cpu)] {
            println!(
                "build      median {:.3} s, best {:.3} s, CPU median {:.2} s ({threads} thread(s), {} runs)",
                median(wall.clone()),
                wall.iter().copied().fold(f64::INFINITY, f64::min),
                median(cpu.clone()),
                wall.len()
            );
        }
        return Ok(());
    }
    let (closest, shadow) = random_rays(n_rays);
    let closest: Vec<(DVec3, DVec3)> = closest.iter().map(|&(o, d)| (round_f32(o), round_f32(d))).collect();
    let shadow: Vec<(DVec3, DVec3)> = shadow.iter().map(|&(o, d)| (round_f32(o), round_f32(d))).collect();

    let mut closest_s = Vec::new();
    let mut occluded_s = Vec::new();
    let (mut hits, mut blocked) = (0, 0);
    for _ in 0..repeats.max(1) {
        let start = Instant::now();
        hits = closest
            .iter()
            .filter(|(o, d)| bvh.intersect(*o, *d, 0.0, f64::INFINITY).is_some())
            .count();
        closest_s.push(start.elapsed().as_secs_f64());
        let start = Instant::now();
        blocked = shadow.iter().filter(|(o, d)| bvh.occluded(*o, *d, 0.0, 1.0)).count();
        occluded_s.push(start.elapsed().as_secs_f64());
    }
    let sum = |stats: &mut TraversalStats, s: TraversalStats| {
        stats.nodes += s.nodes;
        stats.triangles += s.triangles;
        stats.hits += s.hits;
    };
    let (mut closest_work, mut occluded_work) = (TraversalStats::default(), TraversalStats::default());
    for (o, d) in &closest {
        sum(&mut closest_work, bvh.intersect_with_stats(*o, *d, 0.0, f64::INFINITY).1);
    }
    for (o, d) in &shadow {
        sum(&mut occluded_work, bvh.occluded_with_stats(*o, *d, 0.0, 1.0).1);
    }
    let per_ray = |count: u32| f64::from(count) / n_rays as f64;
    let rate = |s: f64| n_rays as f64 / s / 1e6;
    println!("triangles {}  rays {n_rays}  hits {hits}  blocked {blocked}", triangles.len());
    println!("tree       {:?}", bvh.build_stats());
    println!(
        "build      median {:.3} s (1 thread, {} runs)",
        median(build_s.clone()),
        build_s.len()
    );
    println!(
        "build      median {:.3} s (2 threads, {} runs)",
        median(build2_s.clone()),
        build2_s.len()
    );
    for (name, times, work) in [("closest", &closest_s, closest_work), ("occluded", &occluded_s, occluded_work)] {
        println!(
            "{name:<10} median {:.2} Mrays/s  best {:.2} Mrays/s  ({:.1} nodes, {:.1} triangle tests per ray)",
            rate(median(times.clone())),
            rate(times.iter().copied().fold(f64::INFINITY, f64::min)),
            per_ray(work.nodes),
            per_ray(work.triangles),
        );
    }

    if let Some(dir) = dump {
        std::fs::create_dir_all(&dir).with_context(|| dir.display().to_string())?;
        let write = |name: &str, bytes: Vec<u8>| -> anyhow::Result<()> {
            let path = dir.join(name);
            std::fs::File::create(&path)
                .and_then(|mut f| f.write_all(&bytes))
                .with_context(|| path.display().to_string())
        };
        // Little-endian f32 vertices (9 per triangle), f32 rays (origin, direction), our
        // closest hits (i32 prim or -1, f64 t) and occlusion answers (u8).
        write(
            "triangles.f32",
            triangles
                .iter()
                .flatten()
                .flat_map(|v| v.to_array())
                .flat_map(f32::to_le_bytes)
                .collect(),
        )?;
        let rays = |rays: &[(DVec3, DVec3)]| -> Vec<u8> {
            rays.iter()
                .flat_map(|(o, d)| [o.as_vec3().to_array(), d.as_vec3().to_array()])
                .flatten()
                .flat_map(f32::to_le_bytes)
                .collect()
        };
        write("closest_rays.f32", rays(&closest))?;
        write("shadow_rays.f32", rays(&shadow))?;
        let mut answers = Vec::new();
        for (o, d) in &closest {
            let hit = bvh.intersect(*o, *d, 0.0, f64::INFINITY);
            answers.extend(hit.map_or(-1, |h| h.prim as i32).to_le_bytes());
            answers.extend(hit.map_or(f64::INFINITY, |h| h.t).to_le_bytes());
        }
        write("closest_hits.bin", answers)?;
        write(
            "occluded.u8",
            shadow.iter().map(|(o, d)| u8::from(bvh.occluded(*o, *d, 0.0, 1.0))).collect(),
        )?;
        println!("dumped to {}", dir.display());
    }
    Ok(())
}
