//! The test VDB writer (`brume_tests::vdb_write`) produces files that brume-vdb (and
//! vdb-rs, on what it reads) reads back voxel for voxel: the adversarial tests are built
//! on it.

use std::fs::File;
use std::io::BufReader;
use std::path::Path;

use brume_tests::TestRng;
use brume_tests::vdb_write::{VdbSpec, VdbTile, vdb_bytes, write_vdb};
use brume_vdb::{IVec3, VdbFile};

fn random_voxels(rng: &mut TestRng, n: usize, spread: i32) -> Vec<([i32; 3], f32)> {
    let mut seen = std::collections::HashSet::new();
    let mut out = Vec::new();
    while out.len() < n {
        let c = [0; 3].map(|_| (rng.next_u64() % (2 * spread as u64)) as i32 - spread);
        if seen.insert(c) {
            out.push((c, (rng.next_u64() % 1000) as f32 * 0.01 + 0.01));
        }
    }
    out
}

#[test]
fn round_trip_voxels_and_tiles() {
    let mut rng = TestRng(18);
    let mut voxels = random_voxels(&mut rng, 3000, 300);
    // The ends of the i32 range, and a leaf straddling nothing but the maximum.
    voxels.extend([
        ([i32::MIN, 0, 5], 2.0),
        ([i32::MAX, i32::MAX, i32::MAX], 3.0),
        ([i32::MAX - 7, -1, i32::MIN + 1], 4.0),
    ]);
    let tiles = vec![
        VdbTile {
            level: 1,
            origin: [1000, 1000, 1000],
            value: 5.0,
            active: true,
        },
        VdbTile {
            level: 2,
            origin: [2048, 0, 0],
            value: 6.0,
            active: true,
        },
        VdbTile {
            level: 3,
            origin: [-8192, 8192, 0],
            value: 7.0,
            active: false,
        },
        VdbTile {
            level: 3,
            origin: [i32::MIN, i32::MIN, i32::MIN],
            value: 8.0,
            active: true,
        },
    ];
    let spec = VdbSpec {
        voxels: voxels.clone(),
        tiles: tiles.clone(),
        voxel_size: 0.25,
        translation: [1.0, -2.0, 3.0],
        ..VdbSpec::default()
    };
    let file = VdbFile::from_bytes(Path::new("written.vdb"), vdb_bytes(&spec)).expect("reads");
    let grid = file.read_float_grid("density").expect("density grid");
    for &(c, value) in &voxels {
        let ijk = IVec3::from_array(c);
        assert_eq!(grid.value(ijk).to_bits(), value.to_bits(), "at {ijk}");
        assert!(grid.is_leaf_voxel_active(ijk), "{ijk} active");
    }
    // Tile interiors and corners.
    for tile in &tiles {
        let span = [8, 128, 4096][usize::from(tile.level) - 1];
        for corner in [IVec3::ZERO, IVec3::splat(span - 1), IVec3::new(span / 2, 1, span - 1)] {
            let ijk = IVec3::from_array(tile.origin) + corner;
            assert_eq!(grid.value(ijk), tile.value, "tile {tile:?} at {ijk}");
        }
    }
    let active_tiles: u64 = tiles
        .iter()
        .filter(|t| t.active)
        .map(|t| [512u64, 128 * 128 * 128, 4096 * 4096 * 4096][usize::from(t.level) - 1])
        .sum();
    assert_eq!(grid.active_voxel_count(), voxels.len() as u64 + active_tiles);
    assert_eq!(grid.value(IVec3::new(301, 301, 301)), 0.0, "background");
    let voxel = grid.voxel_size();
    assert_eq!(voxel.x, 0.25);
    assert_eq!(
        grid.index_to_world().transform_point3(glam::DVec3::ZERO),
        glam::DVec3::new(1.0, -2.0, 3.0)
    );
}

/// vdb-rs reads the same voxels (it drops root tiles, so the file holds voxels only).
#[test]
fn vdb_rs_reads_the_writer_output() {
    let mut rng = TestRng(7);
    let voxels = random_voxels(&mut rng, 2000, 200);
    let spec = VdbSpec {
        voxels: voxels.clone(),
        voxel_size: 0.5,
        ..VdbSpec::default()
    };
    let path = brume_tests::scratch_dir("vdb_write").join("random.vdb");
    write_vdb(&path, &spec);
    let mut reader = vdb_rs::VdbReader::new(BufReader::new(File::open(&path).expect("file"))).expect("vdb-rs opens");
    let theirs = reader.read_grid::<f32>("density").expect("vdb-rs reads");
    let expected: std::collections::HashMap<[i32; 3], f32> = voxels.into_iter().collect();
    let mut n = 0;
    for (pos, value, _) in theirs.iter() {
        let c = [pos.x as i32, pos.y as i32, pos.z as i32];
        assert_eq!(expected.get(&c).map(|v| v.to_bits()), Some(value.to_bits()), "vdb-rs at {c:?}");
        n += 1;
    }
    assert_eq!(n, expected.len());
}
