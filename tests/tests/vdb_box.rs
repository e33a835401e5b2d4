//! box.vdb (tiles) and box_leaves.vdb (leaves) hold the same values, so every lookup,
//! sample and range must agree; plus the per-block ranges used for majorants.

use std::path::{Path, PathBuf};

use brume_vdb::{FloatGrid, IVec3, VdbFile, Vec3};

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/assets")
}

fn load(name: &str) -> FloatGrid {
    VdbFile::open(&assets().join(name))
        .expect("opens")
        .read_float_grid("density")
        .expect("density")
}

#[test]
fn tiles_and_leaves_sample_identically() {
    let tiles = load("box.vdb");
    let leaves = load("box_leaves.vdb");
    assert_eq!((tiles.leaf_count(), tiles.tile_count()), (386, 343));
    assert_eq!((leaves.leaf_count(), leaves.tile_count()), (729, 0));
    assert_eq!(tiles.active_index_bbox(), Some((IVec3::splat(-28), IVec3::splat(35))));
    assert_eq!(tiles.active_index_bbox(), leaves.active_index_bbox());
    let mut acc_t = tiles.accessor();
    let mut acc_l = leaves.accessor();
    for i in -40..48 {
        for j in -40..48 {
            for k in -40..48 {
                let ijk = IVec3::new(i, j, k);
                let inside = ijk.cmpge(IVec3::splat(-28)).all() && ijk.cmple(IVec3::splat(35)).all();
                let want = if inside { 1.0 } else { 0.0 };
                assert_eq!(tiles.value(ijk), want, "{ijk}");
                assert_eq!(leaves.value(ijk), want, "{ijk}");
                assert_eq!(acc_t.value(ijk), want, "{ijk}");
                assert_eq!(acc_l.value(ijk), want, "{ijk}");
            }
        }
    }
    // Trilinear on a fine lattice of offsets that hits block edges and interiors.
    for step in 0..120_000u32 {
        let h = step.wrapping_mul(2_654_435_761);
        let p = Vec3::new((h % 97) as f32, ((h >> 8) % 89) as f32, ((h >> 16) % 83) as f32) * 0.93 - Vec3::splat(38.0);
        let a = tiles.sample_trilinear(p);
        assert_eq!(a, leaves.sample_trilinear(p), "{p}");
        assert_eq!(a, acc_t.sample_trilinear(p), "{p}");
        assert_eq!(a, acc_l.sample_trilinear(p), "{p}");
    }
    for (lo, hi) in [
        (IVec3::splat(-28), IVec3::splat(35)),
        (IVec3::splat(-29), IVec3::splat(0)),
        (IVec3::splat(0), IVec3::splat(7)),
    ] {
        assert_eq!(tiles.value_range(lo, hi), leaves.value_range(lo, hi), "{lo}..{hi}");
    }
}

#[test]
fn value_ranges_include_background_and_stored_values() {
    let grid = load("box.vdb");
    let r = grid.value_range(IVec3::splat(0), IVec3::splat(20));
    assert_eq!((r.min, r.max), (1.0, 1.0));
    let r = grid.value_range(IVec3::splat(30), IVec3::splat(40));
    assert_eq!((r.min, r.max), (0.0, 1.0));
    let r = grid.value_range(IVec3::splat(100_000), IVec3::splat(100_010));
    assert_eq!((r.min, r.max), (0.0, 0.0));
    let r = grid.value_range(IVec3::splat(i32::MIN), IVec3::splat(i32::MAX));
    assert_eq!((r.min, r.max), (0.0, 1.0));
    assert!(grid.value_range(IVec3::splat(1), IVec3::splat(0)).is_empty());
}

#[test]
fn block_ranges_bound_every_trilinear_sample() {
    let grid = load("cloud.vdb");
    let blocks: Vec<_> = grid.blocks().collect();
    let n_leaf_blocks = blocks.iter().filter(|b| b.is_leaf).count();
    assert_eq!(n_leaf_blocks, grid.leaf_count());
    let mut accessor = grid.accessor();
    let mut n_samples = 0;
    for block in blocks.iter().filter(|b| b.dim == 8) {
        // A brute-force footprint range must equal the reported one.
        let mut lo_v = f32::INFINITY;
        let mut hi_v = f32::NEG_INFINITY;
        for i in -1..=8 {
            for j in -1..=8 {
                for k in -1..=8 {
                    let v = accessor.value(block.origin + IVec3::new(i, j, k));
                    lo_v = lo_v.min(v);
                    hi_v = hi_v.max(v);
                }
            }
        }
        assert_eq!((block.range.min, block.range.max), (lo_v, hi_v), "block at {}", block.origin);
        for t in 0..4 {
            let p = block.origin.as_vec3() + Vec3::new(0.37 + 2.1 * t as f32, 7.9 - 1.3 * t as f32, 3.3 * t as f32 % 8.0);
            let v = accessor.sample_trilinear(p);
            assert!(v >= block.range.min - 1e-6 && v <= block.range.max + 1e-6);
            n_samples += 1;
        }
    }
    assert!(n_samples > 1000);
}

/// A vec3 grid's per-component box ranges equal the ranges of its voxel values over the box
/// (Blender's velocity grid: leaves, tiles and background; boxes inside, across and outside
/// the tree).
#[test]
fn component_ranges_equal_the_voxel_values_of_the_box() {
    let file = VdbFile::open(&assets().join("blender_smoke_dev.vdb")).expect("opens");
    let grid = file.read_vec3_grid_at(file.find_grid("velocity").expect("velocity")).expect("vec3");
    let (lo, hi) = grid.active_index_bbox().expect("active voxels");
    let mut h = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = |n: i32| {
        h ^= h << 13;
        h ^= h >> 7;
        h ^= h << 17;
        (h % n as u64) as i32
    };
    let span = hi - lo + IVec3::splat(8);
    for _ in 0..300 {
        let a = lo - IVec3::splat(4) + IVec3::new(next(span.x), next(span.y), next(span.z));
        let b = a + IVec3::new(next(12), next(12), next(12));
        let got = grid.component_ranges(a, b);
        let mut want = [brume_vdb::ValueRange::EMPTY; 3];
        for x in a.x..=b.x {
            for y in a.y..=b.y {
                for z in a.z..=b.z {
                    let v = grid.value(IVec3::new(x, y, z));
                    for c in 0..3 {
                        want[c].include(v[c]);
                    }
                }
            }
        }
        assert_eq!(got, want, "{a}..{b}");
    }
    let far = grid.component_ranges(IVec3::splat(100_000), IVec3::splat(100_004));
    assert_eq!(far.map(|r| (r.min, r.max)), [(0.0, 0.0); 3], "the background");
    assert!(grid.component_ranges(IVec3::ONE, IVec3::ZERO).iter().all(|r| r.is_empty()));
}
