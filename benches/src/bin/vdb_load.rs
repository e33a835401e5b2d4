//! `vdb_load`: the time to open a VDB file and decode one float grid on a given number of
//! threads (issue 17, parallel decoding), best and median of several loads, with a digest
//! of the decoded grid (every active voxel's bits, the blocks' value ranges and the
//! statistics) so that loads on different thread counts can be compared for equality, and
//! the process's peak memory (`VmHWM`, `RssAnon` after the last load). See README.md, "VDB
//! ingestion".
//!
//! ```sh
//! /usr/bin/python3 benches/assets/make_big_vdb.py
//! cargo build --release -p brume-benches --bin vdb_load
//! flock /tmp/bench.lock target/release/vdb_load benches/assets/big.vdb --threads 1
//! flock /tmp/bench.lock target/release/vdb_load benches/assets/big.vdb --threads 2
//! ```

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use clap::Parser;

#[derive(Parser)]
#[command(about = "Time VdbFile::open + read_float_grid on N threads")]
struct Args {
    /// The VDB file.
    file: PathBuf,
    /// The float grid.
    #[arg(long, default_value = "density")]
    grid: String,
    /// Decoding threads (a rayon pool of this size).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Timed loads.
    #[arg(long, default_value_t = 5)]
    repeats: usize,
    /// Skip the digest (it reads every active voxel once more).
    #[arg(long)]
    no_digest: bool,
}

/// The inverse of FNV-1a's 64-bit prime modulo 2^64.
const FNV_PRIME_INVERSE: u64 = 0xce96_5057_aff6_957b;

fn status_kb(key: &str) -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = text.lines().find(|l| l.starts_with(key))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn main() -> Result<()> {
    let args = Args::parse();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(args.threads).build()?;
    let mut times = Vec::new();
    let mut grid = None;
    for _ in 0..args.repeats.max(1) {
        // The last load's grid is freed before the next load.
        drop(grid.take());
        let t = Instant::now();
        let g = pool.install(|| brume_vdb::VdbFile::open(&args.file).and_then(|f| f.read_float_grid(&args.grid)))?;
        times.push(t.elapsed().as_secs_f64());
        grid = Some(g);
    }
    let Some(g) = grid else { return Ok(()) };
    times.sort_by(f64::total_cmp);
    // `digest` covers the grid's `memory_bytes` (capacities included); `content` covers
    // everything else (voxels, block ranges, counts), for comparing builds whose buffers
    // are sized differently.
    let digest = if args.no_digest {
        String::from("-")
    } else {
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        let mut eat = |v: u64| h = (h ^ v).wrapping_mul(0x100_0000_01b3);
        for (ijk, v) in g.active_leaf_voxels() {
            eat((u64::from(ijk.x as u32) << 32) | u64::from(ijk.y as u32));
            eat((u64::from(ijk.z as u32) << 32) | u64::from(v.to_bits()));
        }
        for b in g.blocks() {
            eat((u64::from(b.range.min.to_bits()) << 32) | u64::from(b.range.max.to_bits()));
        }
        for v in [g.active_voxel_count(), g.nonfinite_count(), g.negative_count()] {
            eat(v);
        }
        eat(g.memory_bytes() as u64);
        // FNV's step is invertible: undo the last one for the content digest.
        let content = h.wrapping_mul(FNV_PRIME_INVERSE) ^ g.memory_bytes() as u64;
        format!("{h:016x} (content {content:016x})")
    };
    println!(
        "{}: grid {:?}, {} threads: load best {:.1} ms, median {:.1} ms ({} loads); {} active voxels, {} leaves, leaf voxel bytes {}, grid bytes {}; digest {digest}; VmHWM {} kB, RssAnon {} kB",
        args.file.display(),
        args.grid,
        args.threads,
        times[0] * 1e3,
        times[times.len() / 2] * 1e3,
        times.len(),
        g.active_voxel_count(),
        g.leaf_count(),
        g.leaf_value_bytes(),
        g.memory_bytes(),
        status_kb("VmHWM:").unwrap_or(0),
        status_kb("RssAnon:").unwrap_or(0),
    );
    Ok(())
}
