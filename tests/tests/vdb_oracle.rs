//! vdb-rs (a test-only oracle) agrees with our reader on the files it reads correctly,
//! voxel for voxel over all active voxels.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use brume_vdb::{IVec3, VdbFile};

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/assets")
}

fn agree(name: &str) {
    let path = assets().join(name);
    let ours = VdbFile::open(&path).expect("opens").read_float_grid("density").expect("density");
    let mut reader = vdb_rs::VdbReader::new(BufReader::new(File::open(&path).expect("file"))).expect("vdb-rs opens");
    let theirs = reader.read_grid::<f32>("density").expect("vdb-rs reads");
    let mut n_voxels = 0u64;
    for (pos, value, level) in theirs.iter() {
        assert!(matches!(level, vdb_rs::VdbLevel::Voxel), "{name}: cloud has no tiles");
        let ijk = IVec3::new(pos.x as i32, pos.y as i32, pos.z as i32);
        assert_eq!(ours.value(ijk).to_bits(), value.to_bits(), "{name} at {ijk}");
        assert!(ours.is_leaf_voxel_active(ijk), "{name}: {ijk} active in vdb-rs");
        n_voxels += 1;
    }
    assert_eq!(n_voxels, ours.active_voxel_count(), "{name}");
}

#[test]
fn vdb_rs_agrees_on_cloud() {
    agree("cloud.vdb");
}

#[test]
fn vdb_rs_agrees_on_cloud_zip() {
    agree("cloud_zip.vdb");
}

#[test]
fn vdb_rs_agrees_on_cloud_blosc() {
    agree("cloud_blosc.vdb");
}

#[test]
fn vdb_rs_agrees_on_cloud_none() {
    agree("cloud_none.vdb");
}
