//! `brume`: render Brume scenes to EXR, inspect VDB files.
//!
//! Exit codes: 0 on success, 1 with a one-line message on stderr on any error.

mod budget;
mod compare;
mod controls;
mod denoise;
mod farm;
mod frames;
mod info;
mod memory;
mod merge_cmd;
mod partial;
mod render_cmd;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Brume, a volume renderer for OpenVDB smoke, fire and clouds.
#[derive(Debug, Parser)]
#[command(name = "brume", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Render a scene file (TOML or JSON) to an OpenEXR image.
    Render(render_cmd::RenderArgs),
    /// Compare an image with a reference: RMSE, relMSE, MAE, mean ratio and, with a
    /// variance image, the per-pixel z-test. Exit 0 when compared (3 with --require-pass
    /// and a failed comparison), 2 on a size mismatch, 1 on unreadable or refused input.
    Compare(compare::CompareArgs),
    /// Merge partial files of one frame (from `brume render --samples/--region`) into its
    /// EXR, bit-identical to a single render; refuses partials of different scenes, seeds or
    /// builds, and overlapping or missing samples or pixels.
    Merge(merge_cmd::MergeArgs),
    /// Denoise a render with Intel Open Image Denoise (albedo and normal layers as
    /// auxiliary images where present); needs a build with `--features oidn`.
    Denoise(denoise::DenoiseArgs),
    /// Print what a VDB file holds, per grid.
    Info {
        /// The .vdb file.
        file: PathBuf,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    if let Some(missing) = missing_cpu_features() {
        eprintln!(
            "brume: error: this build needs an x86-64-v3 CPU, and this one lacks {missing}; rebuild with RUSTFLAGS=\"-C target-cpu=x86-64\" (see .cargo/config.toml)"
        );
        return ExitCode::FAILURE;
    }
    // A refused argument exits 1 like any other refused input (clap's own status, 2, is
    // `compare`'s size mismatch); --help and --version exit 0.
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() { ExitCode::FAILURE } else { ExitCode::SUCCESS };
        }
    };
    let result = match cli.command {
        Command::Render(args) => render_cmd::run(&args).map(|()| ExitCode::SUCCESS),
        Command::Compare(args) => compare::run(&args),
        Command::Merge(args) => merge_cmd::run(&args).map(|()| ExitCode::SUCCESS),
        Command::Denoise(args) => denoise::run_denoise(&args).map(|()| ExitCode::SUCCESS),
        Command::Info { file, json } => info::run(&file, json).map(|()| ExitCode::SUCCESS),
    };
    match result {
        Ok(code) => code,
        Err(e) if e.downcast_ref::<farm::Interrupted>().is_some() => {
            // A first SIGINT/SIGTERM: the checkpoint is saved.
            eprintln!("brume: {e}");
            ExitCode::from(farm::INTERRUPTED_STATUS)
        }
        Err(e) => {
            eprintln!("brume: error: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// An error on one line: the context chain, leaving out causes a message already quotes.
fn one_line(e: &anyhow::Error) -> String {
    let mut msg = e.to_string();
    for cause in e.chain().skip(1) {
        let text = cause.to_string();
        if !msg.contains(&text) {
            msg.push_str(": ");
            msg.push_str(&text);
        }
    }
    msg
}

/// The instruction-set extensions this build was compiled for that the CPU lacks.
fn missing_cpu_features() -> Option<String> {
    #[cfg(all(target_arch = "x86_64", target_feature = "avx2"))]
    {
        let have = [
            ("AVX2", std::is_x86_feature_detected!("avx2")),
            ("FMA", std::is_x86_feature_detected!("fma")),
            ("BMI2", std::is_x86_feature_detected!("bmi2")),
        ];
        let missing: Vec<&str> = have.iter().filter(|(_, ok)| !ok).map(|(name, _)| *name).collect();
        if !missing.is_empty() {
            return Some(missing.join(", "));
        }
    }
    None
}
