//! `instances`: load and render cost against the number of instances of one VDB file
//! (issue 17, instancing). For each count N it writes a scene of N instances of
//! `shared/assets/cloud.vdb` (deterministic positions, rotations and scales in a fixed
//! region: each instance scaled by N^(-1/3), so that the clouds fill about the same volume
//! at every N and a ray meets about the same optical depth), then times loading it
//! (`load_scene` + `build_scene`, best and median of `--repeats`) and rendering it with
//! volpath (time per camera sample), and prints what was shared (see README.md,
//! "Instancing (issue 17)").
//!
//! ```sh
//! cargo build --release -p brume-benches --bin instances
//! flock /tmp/bench.lock target/release/instances --spp 8 1 10 100 1000
//! ```

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use brume_render::{RenderSettings, VolPath, render};
use clap::Parser;
use glam::{DMat4, DQuat, DVec3, EulerRot};

#[derive(Parser)]
#[command(about = "Load and render time against the number of instances of cloud.vdb")]
struct Args {
    /// Instance counts.
    #[arg(default_values_t = [1usize, 10, 100, 1000])]
    counts: Vec<usize>,
    /// Samples per pixel of the timed render (0: load only).
    #[arg(long, default_value_t = 8)]
    spp: u32,
    /// Film width.
    #[arg(long, default_value_t = 96)]
    width: u32,
    /// Film height.
    #[arg(long, default_value_t = 64)]
    height: u32,
    /// Render threads (scene loading runs on rayon's global pool: set RAYON_NUM_THREADS).
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Timed loads per count.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// The VDB file to instance.
    #[arg(long)]
    vdb: Option<PathBuf>,
    /// Where the scenes are written (default: a folder in the system's temp dir).
    #[arg(long)]
    dir: Option<PathBuf>,
    /// Write the scenes as JSON instead of TOML (the same schema and numbers).
    #[arg(long)]
    json: bool,
}

/// A SplitMix64 stream: deterministic positions and rotations.
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The region the clouds fill (metres), and one cloud's scale at N = 1.
const REGION_LO: DVec3 = DVec3::new(-6.0, 0.0, -6.0);
const REGION_HI: DVec3 = DVec3::new(6.0, 4.0, 6.0);
const SCALE_ONE: f64 = 4.0;

/// The scene text of `n` instances of `vdb` whose object-space centre is `centre`.
fn scene_text(vdb: &Path, centre: DVec3, n: usize, args: &Args) -> String {
    if args.json {
        return scene_json(vdb, centre, n, args);
    }
    let mut text = format!(
        "version = 2\n[film]\nwidth = {}\nheight = {}\nspp = {}\nseed = 17\n\
         [camera]\nposition = [0.0, 4.0, 18.0]\nlook_at = [0.0, 2.0, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 45.0\n\
         [environment]\nradiance = [0.25, 0.35, 0.5]\n\
         [[lights]]\nkind = \"directional\"\ndirection = [-0.4, -1.0, -0.3]\nirradiance = [3.0, 3.0, 3.0]\n",
        args.width,
        args.height,
        args.spp.max(1)
    );
    for m in instance_matrices(centre, n) {
        let rows: Vec<String> = (0..4)
            .flat_map(|r| (0..4).map(move |c| (r, c)))
            .map(|(r, c)| format!("{:e}", m.col(c)[r]))
            .collect();
        text += &format!(
            "[[volumes]]\nfile = {:?}\ndensity_scale = 20.0\nalbedo = [0.9, 0.9, 0.9]\ntransform = {{ matrix = [{}] }}\n",
            vdb.display().to_string(),
            rows.join(", ")
        );
    }
    text
}

/// [`scene_text`] as JSON.
fn scene_json(vdb: &Path, centre: DVec3, n: usize, args: &Args) -> String {
    let volumes: Vec<serde_json::Value> = instance_matrices(centre, n)
        .map(|m| {
            let rows: Vec<f64> = (0..4).flat_map(|r| (0..4).map(move |c| m.col(c)[r])).collect();
            serde_json::json!({
                "file": vdb.display().to_string(),
                "density_scale": 20.0,
                "albedo": [0.9, 0.9, 0.9],
                "transform": { "matrix": rows },
            })
        })
        .collect();
    serde_json::json!({
        "version": 2,
        "film": { "width": args.width, "height": args.height, "spp": args.spp.max(1), "seed": 17 },
        "camera": { "position": [0.0, 4.0, 18.0], "look_at": [0.0, 2.0, 0.0], "up": [0.0, 1.0, 0.0], "fov_y": 45.0 },
        "environment": { "radiance": [0.25, 0.35, 0.5] },
        "lights": [{ "kind": "directional", "direction": [-0.4, -1.0, -0.3], "irradiance": [3.0, 3.0, 3.0] }],
        "volumes": volumes,
    })
    .to_string()
}

/// The object-to-world matrices of `n` instances whose object-space centre is `centre`.
fn instance_matrices(centre: DVec3, n: usize) -> impl Iterator<Item = DMat4> {
    let mut rng = Rng(0x1717);
    let shrink = (n as f64).powf(-1.0 / 3.0);
    let mid = (REGION_LO + REGION_HI) * 0.5;
    // The spread grows from 0 (one cloud in the middle) to nearly the region.
    let spread = (REGION_HI - REGION_LO) * (1.0 - shrink);
    (0..n).map(move |_| {
        let p = mid + (DVec3::new(rng.uniform(), rng.uniform(), rng.uniform()) - 0.5) * spread;
        let yaw = rng.uniform() * std::f64::consts::TAU;
        let (tilt_x, tilt_z) = ((rng.uniform() - 0.5) * 0.4, (rng.uniform() - 0.5) * 0.4);
        let scale = SCALE_ONE * shrink * (0.8 + 0.4 * rng.uniform());
        let rotation = DQuat::from_euler(EulerRot::ZYX, tilt_z, yaw, tilt_x);
        DMat4::from_translation(p) * DMat4::from_quat(rotation) * DMat4::from_scale(DVec3::splat(scale)) * DMat4::from_translation(-centre)
    })
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<()> {
    let args = Args::parse();
    let vdb = match &args.vdb {
        Some(p) => p.clone(),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/assets/cloud.vdb"),
    };
    let vdb = vdb.canonicalize().with_context(|| format!("{}", vdb.display()))?;
    let grid = brume_vdb::VdbFile::open(&vdb)?.read_float_grid("density")?;
    let (lo, hi) = grid.active_index_bbox().context("the density grid is empty")?;
    let centre = grid.index_to_world().transform_point3((lo.as_dvec3() + hi.as_dvec3() + 1.0) * 0.5);
    drop(grid);
    let dir = args
        .dir
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join(format!("brume-instances-{}", std::process::id())));
    std::fs::create_dir_all(&dir)?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(args.threads).build()?;
    println!(
        "{:>6} {:>10} {:>10} {:>7} {:>10} {:>10} {:>7} {:>9} {:>10} {:>11} {:>13} {:>11} {:>8}",
        "N",
        "load best",
        "load med",
        "x first",
        "parse best",
        "build best",
        "decodes",
        "majorants",
        "grid MB",
        "majorant kB",
        "us/sample",
        "null/sample",
        "mean"
    );
    let mut first_load = None;
    for &n in &args.counts {
        let path = dir.join(format!("instances_{n}.{}", if args.json { "json" } else { "toml" }));
        std::fs::write(&path, scene_text(&vdb, centre, n, &args))?;
        let mut loads = Vec::new();
        // The two parts of the load: parsing and validation, and the build. The grid decode
        // starts while a TOML scene is read (brume-scene's prefetch.rs), so it is in the
        // build part only where it outlasts the parse; their sum is the load.
        let (mut parse_best, mut build_best) = (f64::INFINITY, f64::INFINITY);
        let mut built = None;
        for _ in 0..args.repeats.max(1) {
            drop(built.take());
            let t = Instant::now();
            let desc = brume_scene::load_scene(&path)?;
            let parsed = t.elapsed().as_secs_f64();
            let b = brume_scene::build::build_scene(&desc)?;
            let total = t.elapsed().as_secs_f64();
            loads.push(total);
            parse_best = parse_best.min(parsed);
            build_best = build_best.min(total - parsed);
            built = Some(b);
        }
        let built = built.context("no load")?;
        let best = loads.iter().copied().fold(f64::INFINITY, f64::min);
        let med = median(&mut loads);
        let ratio = best / *first_load.get_or_insert(best);
        let g = built.grids;
        let (mut us, mut null, mut mean) = (f64::NAN, f64::NAN, f64::NAN);
        if args.spp > 0 {
            let settings: RenderSettings = built.settings;
            let integrator = VolPath::new(built.integrator.max_depth);
            let t = Instant::now();
            let out = pool.install(|| render(&built.scene, &integrator, &settings, &|_| {}));
            let seconds = t.elapsed().as_secs_f64();
            let samples = f64::from(settings.width) * f64::from(settings.height) * f64::from(settings.spp);
            us = seconds / samples * 1e6;
            null = out.stats.null_collisions as f64 / samples;
            mean = out.rgba.iter().map(|p| f64::from(p[0] + p[1] + p[2]) / 3.0).sum::<f64>() / out.rgba.len() as f64;
        }
        println!(
            "{n:>6} {:>8.2}ms {:>8.2}ms {ratio:>7.2} {:>8.2}ms {:>8.2}ms {:>7} {:>9} {:>10.2} {:>11.1} {us:>13.3} {null:>11.2} {mean:>8.4}{}",
            best * 1e3,
            med * 1e3,
            parse_best * 1e3,
            build_best * 1e3,
            g.grids_decoded,
            g.majorants_built,
            g.grid_bytes as f64 / 1e6,
            g.majorant_bytes as f64 / 1e3,
            if built.scene.volume_bvh.is_some() { "  (volume BVH)" } else { "" }
        );
    }
    Ok(())
}
