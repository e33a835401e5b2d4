//! `bench-error`: run time against error. Renders a scene over a grid of settings —
//! volpath at several spp, raymarch at several steps and spp — and records render time,
//! total time (load + render) and error (RMSE, relMSE, relMSE × seconds) against a
//! reference EXR into a CSV, plus a log-log plot of relMSE against time, one curve per
//! method. External renderers' curves (e.g. Mitsuba 3 through tools/mitsuba/bench.py)
//! join the plot with `--external NAME=FILE.csv` (columns spp,render_s,rel_mse).
//!
//! ```sh
//! cargo run --release -p brume-benches --bin bench-error -- ../shared/scenes/cloud_sky.toml \
//!     --ref ../shared/refs/cloud_sky.exr --out target/bench-error/cloud_sky
//! ```

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use brume_benches::{ErrorRecord, plot_error_vs_time};
use brume_render::{Integrator, RayMarch, VolPath, render};
use clap::Parser;

#[derive(Debug, Parser)]
#[command(about = "Render time against error, for volpath and raymarch (and external renderers).")]
struct Args {
    /// The scene.
    scene: PathBuf,
    /// The reference image (a converged render of the same scene and max_depth).
    #[arg(long = "ref")]
    reference: PathBuf,
    /// Output folder for errors.csv and errors.png.
    #[arg(long, default_value = "target/bench-error")]
    out: PathBuf,
    /// volpath spp values.
    #[arg(long, value_delimiter = ',', default_value = "4,16,64,256")]
    volpath_spp: Vec<u32>,
    /// raymarch steps (voxels).
    #[arg(long, value_delimiter = ',', default_value = "4,2,1")]
    raymarch_steps: Vec<f64>,
    /// raymarch spp values.
    #[arg(long, value_delimiter = ',', default_value = "1,4,16")]
    raymarch_spp: Vec<u32>,
    /// Override the scene's max_depth (e.g. 2 to compare raymarch with single scattering).
    #[arg(long)]
    max_depth: Option<u32>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Extra curves: NAME=FILE.csv with columns spp,render_s,rel_mse (header line first).
    #[arg(long)]
    external: Vec<String>,
}

fn main() -> Result<()> {
    let args = Args::parse();
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let reference = brume_exr::read_exr(&args.reference)?.rgb()?;
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(n) = args.threads {
        pool = pool.num_threads(n);
    }
    let pool = pool.build()?;

    let t_load = Instant::now();
    let desc = brume_scene::load_scene(&args.scene)?;
    let built = brume_scene::build::build_scene(&desc)?;
    let load_s = t_load.elapsed().as_secs_f64();
    let max_depth = args.max_depth.unwrap_or(built.integrator.max_depth);
    let size = (built.settings.width as usize, built.settings.height as usize);
    if reference.len() != size.0 * size.1 {
        bail!("{} is not {}x{}", args.reference.display(), size.0, size.1);
    }

    let mut runs: Vec<(String, u32, f64, Box<dyn Integrator>)> = Vec::new();
    for &spp in &args.volpath_spp {
        runs.push(("volpath".into(), spp, 0.0, Box::new(VolPath::new(max_depth))));
    }
    for &step in &args.raymarch_steps {
        for &spp in &args.raymarch_spp {
            runs.push((
                format!("raymarch step {step}"),
                spp,
                step,
                Box::new(RayMarch {
                    step,
                    max_depth: max_depth.min(2),
                }),
            ));
        }
    }
    let mut records = Vec::new();
    println!("{}", ErrorRecord::CSV_HEADER);
    for (method, spp, step, integrator) in runs {
        let mut settings = built.settings;
        settings.spp = spp;
        let t = Instant::now();
        let out = pool.install(|| render(&built.scene, integrator.as_ref(), &settings, &|_| {}));
        let render_s = t.elapsed().as_secs_f64();
        let rgb: Vec<[f32; 3]> = out.rgba.iter().map(|p| [p[0], p[1], p[2]]).collect();
        let cmp = brume_compare::compare_images(size, &rgb, &reference, None, None, 0.01);
        let rec = ErrorRecord {
            method,
            spp,
            step,
            render_s,
            total_s: render_s + load_s,
            rmse: cmp.overall.rmse,
            rel_mse: cmp.overall.rel_mse,
        };
        println!("{}", rec.csv_row());
        records.push(rec);
    }
    for ext in &args.external {
        let (name, file) = ext
            .split_once('=')
            .with_context(|| format!("--external {ext}: expected NAME=FILE.csv"))?;
        let text = std::fs::read_to_string(file).with_context(|| format!("reading {file}"))?;
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap_or("").split(',').map(str::trim).collect();
        let col = |n: &str| {
            header
                .iter()
                .position(|h| *h == n)
                .with_context(|| format!("{file}: no column {n}"))
        };
        let (c_spp, c_s, c_e) = (col("spp")?, col("render_s")?, col("rel_mse")?);
        for line in lines.filter(|l| !l.trim().is_empty()) {
            let f: Vec<&str> = line.split(',').map(str::trim).collect();
            let get = |i: usize| f.get(i).with_context(|| format!("{file}: short row {line}"));
            let rec = ErrorRecord {
                method: name.to_string(),
                spp: get(c_spp)?.parse()?,
                step: 0.0,
                render_s: get(c_s)?.parse()?,
                total_s: f64::NAN,
                rmse: f64::NAN,
                rel_mse: get(c_e)?.parse()?,
            };
            println!("{}", rec.csv_row());
            records.push(rec);
        }
    }
    let csv: String = std::iter::once(ErrorRecord::CSV_HEADER.to_string())
        .chain(records.iter().map(ErrorRecord::csv_row))
        .collect::<Vec<_>>()
        .join("\n")
        + "\n";
    let csv_path = args.out.join("errors.csv");
    std::fs::write(&csv_path, csv).with_context(|| format!("writing {}", csv_path.display()))?;
    let png = args.out.join("errors.png");
    let title = format!(
        "{}: relMSE vs render time",
        args.scene.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default()
    );
    plot_error_vs_time(&png, &title, &records).map_err(|e| anyhow::anyhow!("plotting {}: {e}", png.display()))?;
    eprintln!("wrote {} and {}", csv_path.display(), png.display());
    Ok(())
}
