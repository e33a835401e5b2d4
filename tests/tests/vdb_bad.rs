//! Every file in bad/ gives a clear error naming the file, the grid and what is wrong, or
//! (nan.vdb, empty.vdb) loads with its non-finite count or empty bbox; level sets keep the
//! sign of their inactive values.

#![allow(clippy::panic)] // Tests report failures by panicking.

use std::path::{Path, PathBuf};

use brume_vdb::{GridClass, IVec3, VdbError, VdbFile};

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/assets")
}

fn report_error(name: &str) -> String {
    let path = assets().join(name);
    let err = brume_vdb::report::file_report(&path).expect_err(name);
    let text = err.to_string();
    assert!(
        text.contains(&path.display().to_string()),
        "{name}: the message must name the file: {text}"
    );
    assert_eq!(err.path(), path.as_path());
    text
}

#[test]
fn garbage_is_not_a_vdb_file() {
    let text = report_error("bad/garbage.vdb");
    assert!(text.contains("not a VDB file") && text.contains("magic"), "{text}");
}

#[test]
fn truncated_names_grid_and_truncation() {
    let text = report_error("bad/truncated.vdb");
    assert!(text.contains("grid 'density'") && text.contains("truncated"), "{text}");
    assert!(
        text.contains("1623809") && text.contains("811904") || text.contains("remain"),
        "{text}"
    );
}

#[test]
fn garbage_magic_names_the_unknown_grid_type() {
    let text = report_error("bad/garbage_magic.vdb");
    assert!(
        text.contains("grid 'density'") && text.contains("Tree_bogus_5_4_3") && text.contains("not supported"),
        "{text}"
    );
}

#[test]
fn wrong_type_loads_as_vec3_but_not_as_density() {
    let file = VdbFile::open(&assets().join("bad/wrong_type.vdb")).expect("opens");
    let err = file.read_float_grid("density").expect_err("vec3s is not scalar");
    assert!(matches!(err, VdbError::WrongValueType { .. }));
    let text = err.to_string();
    assert!(
        text.contains("wrong_type.vdb") && text.contains("grid 'density' is vec3s, expected a scalar grid"),
        "{text}"
    );
    let Ok(brume_vdb::Grid::Vec3(grid)) = file.read_grid("density") else {
        panic!("vec3 grid")
    };
    assert_eq!(grid.value(IVec3::new(3, 4, 5)), [0.5, 0.25, 1.0]);
    assert_eq!(grid.value(IVec3::new(16, 4, 5)), [0.0, 0.0, 0.0]);
    assert_eq!(grid.active_voxel_count(), 4096);
}

#[test]
fn missing_grid_lists_the_grids() {
    let file = VdbFile::open(&assets().join("blender_smoke_dev.vdb")).expect("opens");
    let text = file.read_grid("smoke").expect_err("no such grid").to_string();
    assert!(
        text.contains("blender_smoke_dev.vdb") && text.contains("'smoke'") && text.contains("density"),
        "{text}"
    );
    let text = file.read_float_grid("velocity").expect_err("vec3").to_string();
    assert!(text.contains("grid 'velocity' is vec3s, expected a scalar grid"), "{text}");
}

#[test]
fn nan_file_loads_and_counts_nonfinite_values() {
    let file = VdbFile::open(&assets().join("bad/nan.vdb")).expect("opens");
    let grid = file.read_float_grid("density").expect("readable");
    assert!(grid.value(IVec3::new(15, 15, 15)).is_nan());
    assert_eq!(grid.value(IVec3::new(16, 15, 15)), f32::INFINITY);
    assert_eq!(grid.value(IVec3::new(10, 16, 16)), f32::NEG_INFINITY);
    assert!(grid.value(IVec3::new(43, 3, 5)).is_nan(), "the NaN tile");
    // Three single voxels and one 8³ tile.
    assert_eq!(grid.nonfinite_count(), 3 + 512);
    let report = brume_vdb::report::file_report(&assets().join("bad/nan.vdb")).expect("report");
    assert_eq!(report.grids[0].nonfinite_voxels, 515);
    // Ranges ignore non-finite values; the negative block is kept as it is.
    let range = grid.value_range(IVec3::new(0, 0, 0), IVec3::new(47, 29, 29));
    assert!(range.min.is_finite() && range.max.is_finite() && range.min <= -0.5, "{range:?}");
}

#[test]
fn empty_file_has_no_bbox() {
    let file = VdbFile::open(&assets().join("bad/empty.vdb")).expect("opens");
    let grid = file.read_float_grid("density").expect("readable");
    assert_eq!(grid.active_index_bbox(), None);
    assert_eq!(grid.active_voxel_count(), 0);
    assert_eq!(grid.sample_trilinear(brume_vdb::Vec3::new(1.5, 2.5, 3.5)), 0.0);
    assert_eq!(grid.blocks().count(), 0);
}

#[test]
fn level_set_is_flagged_and_keeps_its_inside_sign() {
    let file = VdbFile::open(&assets().join("sphere_ls.vdb")).expect("opens");
    let grid = file.read_float_grid("surface").expect("readable");
    assert_eq!(grid.class(), &GridClass::LevelSet);
    let bg = grid.background();
    assert!((bg - 0.06).abs() < 1e-6);
    // Centre (0, 0.6, 0) m / 0.02 m = index (0, 30, 0): deep inside, inactive, -background.
    assert_eq!(grid.value(IVec3::new(0, 30, 0)), -bg);
    assert_eq!(grid.value(IVec3::new(0, 30, 40)), bg);
    assert_eq!(grid.value(IVec3::new(0, 300, 0)), bg);
}

#[test]
fn unsupported_version_and_tiny_files() {
    let dir = std::env::temp_dir().join(format!("brume_vdb_bad_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let mut bytes = std::fs::read(assets().join("box.vdb")).expect("box");
    bytes[8..12].copy_from_slice(&220u32.to_le_bytes());
    let path = dir.join("old.vdb");
    std::fs::write(&path, &bytes).expect("write");
    let text = VdbFile::open(&path).expect_err("old version").to_string();
    assert!(text.contains("old.vdb") && text.contains("version 220"), "{text}");
    for len in [0, 3, 8, 12, 60, 200] {
        let path = dir.join(format!("cut{len}.vdb"));
        std::fs::write(&path, &std::fs::read(assets().join("box.vdb")).expect("box")[..len]).expect("write");
        let text = VdbFile::open(&path).expect_err("too short").to_string();
        assert!(text.contains(&format!("cut{len}.vdb")), "{text}");
    }
    let text = VdbFile::open(&dir.join("missing.vdb")).expect_err("missing").to_string();
    assert!(text.contains("missing.vdb") && text.contains("cannot read"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn one_bad_grid_fails_only_that_grid() {
    // Corrupt the first leaf buffer of `velocity` (the first grid of the Blender file): the
    // other grids still load, since only the grids asked for are decoded; the report fails
    // naming `velocity`.
    let original = std::fs::read(assets().join("blender_smoke_dev.vdb")).expect("asset");
    let file = VdbFile::from_bytes(Path::new("x.vdb"), original.clone()).expect("valid");
    let velocity = file.grids().iter().find(|g| g.name == "velocity").expect("velocity");
    let mut data = original;
    data[velocity.block_pos as usize + 64] = 0x7f;
    let dir = std::env::temp_dir().join(format!("brume_vdb_onebad_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("smoke_bad_velocity.vdb");
    std::fs::write(&path, &data).expect("write");
    let file = VdbFile::open(&path).expect("header intact");
    let density = file.read_float_grid("density").expect("density is intact");
    assert_eq!(density.active_voxel_count(), 12536);
    let text = file.read_grid("velocity").expect_err("velocity is corrupt").to_string();
    assert!(text.contains("grid 'velocity'") && text.contains("metadata byte"), "{text}");
    let text = brume_vdb::report::file_report(&path).expect_err("report fails").to_string();
    assert!(
        text.contains("smoke_bad_velocity.vdb") && text.contains("grid 'velocity'"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
