//! `VdbFile::open` streams a grid from the open file through a small window;
//! `VdbFile::from_bytes` reads it from memory. The two paths must decode every grid of every
//! readable asset identically (cloud.vdb is 25 windows long, so chunks straddle window
//! boundaries), and a file cut short after it was opened gives an error, not a panic.

use std::path::PathBuf;

use brume_vdb::{Grid, IVec3, VdbFile};

fn assets() -> PathBuf {
    brume_tests::shared("assets")
}

const READABLE: [&str; 11] = [
    "affine_dev.vdb",
    "blender_smoke_dev.vdb",
    "box.vdb",
    "box_leaves.vdb",
    "cloud.vdb",
    "cloud_blosc.vdb",
    "cloud_half.vdb",
    "cloud_none.vdb",
    "cloud_zip.vdb",
    "fire.vdb",
    "sphere_ls.vdb",
];

#[test]
fn streamed_and_in_memory_grids_are_identical() {
    let mut grids_checked = 0;
    for name in READABLE {
        let path = assets().join(name);
        let streamed = VdbFile::open(&path).expect("opens");
        let bytes = std::fs::read(&path).expect("reads");
        let in_memory = VdbFile::from_bytes(&path, bytes).expect("parses");
        assert_eq!(streamed.grids().len(), in_memory.grids().len(), "{name}");
        for header in streamed.grids() {
            let (a, b) = match (streamed.read_grid(&header.name), in_memory.read_grid(&header.name)) {
                (Ok(a), Ok(b)) => (a, b),
                (Err(a), Err(b)) => {
                    assert_eq!(a.to_string(), b.to_string(), "{name}: {}", header.name);
                    continue;
                }
                (a, b) => panic!("{name}: {}: streamed {:?} vs in memory {:?}", header.name, a.err(), b.err()),
            };
            match (a, b) {
                (Grid::Float(a), Grid::Float(b)) => {
                    assert_eq!(a.active_voxel_count(), b.active_voxel_count(), "{name}");
                    assert_eq!(a.memory_bytes(), b.memory_bytes(), "{name}");
                    let blocks_a: Vec<_> = a.blocks().collect();
                    let blocks_b: Vec<_> = b.blocks().collect();
                    assert_eq!(blocks_a, blocks_b, "{name}: blocks differ");
                    let Some((lo, hi)) = a.active_index_bbox() else { continue };
                    // Every voxel of the active box (and a one-voxel border), bit for bit.
                    let (lo, hi) = (lo - IVec3::ONE, hi + IVec3::ONE);
                    let mut voxels = 0u64;
                    for x in lo.x..=hi.x {
                        for y in lo.y..=hi.y {
                            for z in lo.z..=hi.z {
                                let ijk = IVec3::new(x, y, z);
                                assert_eq!(a.value(ijk).to_bits(), b.value(ijk).to_bits(), "{name} at {ijk}");
                                voxels += 1;
                            }
                        }
                    }
                    assert!(voxels > 0);
                    grids_checked += 1;
                }
                (Grid::Vec3(a), Grid::Vec3(b)) => {
                    assert_eq!(a.active_voxel_count(), b.active_voxel_count(), "{name}");
                    assert_eq!(a.memory_bytes(), b.memory_bytes(), "{name}");
                    grids_checked += 1;
                }
                _ => panic!("{name}: {}: the two paths decoded different value types", header.name),
            }
        }
    }
    assert!(grids_checked >= 11, "only {grids_checked} grids compared");
}

#[test]
fn a_file_cut_short_after_opening_is_an_error() {
    let dir = brume_tests::scratch_dir("vdb_stream");
    let path = dir.join("cut.vdb");
    std::fs::copy(assets().join("cloud.vdb"), &path).expect("copies");
    let file = VdbFile::open(&path).expect("opens");
    let len = std::fs::metadata(&path).expect("stat").len();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&path)
        .and_then(|f| f.set_len(len / 2))
        .expect("truncates");
    let err = file.read_float_grid("density").expect_err("half the file is gone");
    let msg = err.to_string();
    assert!(
        msg.contains("cut.vdb") && msg.contains("density") && msg.contains("shrank"),
        "{msg}"
    );
    eprintln!("{msg}");
}

/// The memory budget of a render (issue: peak at most 1.5× the grid's voxel bytes plus the
/// film) rests on the grid's own overhead staying small: node tables, masks and ranges add
/// 11% to cloud.vdb's 2.37 MB of leaf voxels (33% before upper tables shared their rows).
/// A small grid pays relatively more for its fixed tables (a lower node's dense 16³ table
/// is 16 kB): blender_smoke_dev.vdb, 61 leaves, takes 1.21×.
#[test]
fn grid_memory_stays_near_its_voxel_bytes() {
    for (name, limit) in [("cloud.vdb", 1.15), ("cloud_half.vdb", 1.15), ("blender_smoke_dev.vdb", 1.3)] {
        let grid = VdbFile::open(&assets().join(name))
            .expect("opens")
            .read_float_grid("density")
            .expect("density");
        let voxel_bytes = grid.leaf_value_bytes();
        assert_eq!(voxel_bytes, grid.leaf_count() * 512 * 4);
        let ratio = grid.memory_bytes() as f64 / voxel_bytes as f64;
        eprintln!(
            "{name}: {} bytes for {voxel_bytes} bytes of leaf voxels ({ratio:.3}x)",
            grid.memory_bytes()
        );
        assert!(ratio < limit, "{name}: the grid takes {ratio:.3}x its voxel bytes (limit {limit})");
    }
}

/// Leaf buffers decode in parallel (batches of ~512 kB, so cloud.vdb's 1.6 MB take several,
/// the next read while the last expands): every grid, its statistics and ranges, and the
/// first error of a damaged file are those of a one-thread decode.
#[test]
fn parallel_decode_equals_one_thread() {
    let pool = |threads| rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
    let (one, two) = (pool(1), pool(2));
    let describe = |grid: Result<Grid, brume_vdb::VdbError>| match grid {
        Err(e) => format!("error: {e}"),
        Ok(Grid::Vec3(g)) => format!("vec3 {} {} {}", g.active_voxel_count(), g.memory_bytes(), g.negative_count()),
        Ok(Grid::Float(g)) => {
            let range = g.active_index_bbox().map(|(lo, hi)| g.value_range(lo, hi));
            // Every voxel of the active box, bit for bit (as a position-weighted sum).
            let mut voxels = 0u64;
            if let Some((lo, hi)) = g.active_index_bbox() {
                for x in lo.x..=hi.x {
                    for y in lo.y..=hi.y {
                        for z in lo.z..=hi.z {
                            let bits = u64::from(g.value(IVec3::new(x, y, z)).to_bits());
                            voxels = voxels.wrapping_mul(0x100_0000_01b3).wrapping_add(bits);
                        }
                    }
                }
            }
            format!(
                "float {voxels:x} {} {} {} {} {:?} {range:?} {:?}",
                g.active_voxel_count(),
                g.memory_bytes(),
                g.nonfinite_count(),
                g.negative_count(),
                g.active_index_bbox(),
                g.blocks().collect::<Vec<_>>()
            )
        }
    };
    let mut compared = 0;
    for name in READABLE {
        let path = assets().join(name);
        let bytes = std::fs::read(&path).expect("reads");
        // The file as it is, and with bytes of its second half (leaf buffers) damaged.
        let mut damaged = bytes.clone();
        for at in [damaged.len() * 3 / 4, damaged.len() * 5 / 8] {
            damaged[at] ^= 0x5a;
            damaged[at + 1] = 0xff;
        }
        for data in [bytes, damaged] {
            // A damaged later grid's descriptor can make the header itself fail: skip those.
            let Ok(file) = VdbFile::from_bytes(&path, data) else { continue };
            for header in file.grids() {
                let a = one.install(|| describe(file.read_grid(&header.name)));
                let b = two.install(|| describe(file.read_grid(&header.name)));
                assert_eq!(a, b, "{name}: {}", header.name);
                compared += 1;
            }
        }
    }
    assert!(compared >= 22, "{compared}");
}
