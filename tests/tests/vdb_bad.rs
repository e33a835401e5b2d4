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

// ---- Issue 18: paths that are not files, versions, grid names, long lists ----

use brume_tests::vdb_repack::{self, PackedGrid};

/// A fresh scratch folder for one test.
fn scratch(name: &str) -> tempfile::TempDir {
    let base = brume_tests::scratch_dir("vdb_bad");
    tempfile::Builder::new().prefix(name).tempdir_in(base).expect("temp dir")
}

/// The error of opening `path`, checked to name the file, and the same through the report
/// (`brume info`).
fn open_error(path: &Path) -> String {
    let text = VdbFile::open(path).expect_err("not a readable file").to_string();
    assert!(text.contains(&path.display().to_string()), "{text}");
    let report = brume_vdb::report::file_report(path).expect_err("report").to_string();
    assert_eq!(report, text);
    text
}

#[test]
fn paths_that_are_not_regular_files_say_what_they_are() {
    let dir = scratch("kinds");
    let text = open_error(dir.path());
    assert!(text.contains("is a directory") && !text.contains("not exist"), "{text}");

    let missing = dir.path().join("missing.vdb");
    assert!(open_error(&missing).contains("does not exist"));

    // A symbolic link loop, and a link to nothing.
    #[cfg(unix)]
    {
        let a = dir.path().join("a.vdb");
        let b = dir.path().join("b.vdb");
        std::os::unix::fs::symlink(&b, &a).expect("link");
        std::os::unix::fs::symlink(&a, &b).expect("link");
        let text = open_error(&a);
        assert!(text.contains("symbolic link loop") && !text.contains("not exist"), "{text}");
        let dangling = dir.path().join("dangling.vdb");
        std::os::unix::fs::symlink(&missing, &dangling).expect("link");
        let text = open_error(&dangling);
        assert!(text.contains("symbolic link to") && text.contains("missing.vdb"), "{text}");
    }

    // A FIFO is refused from its metadata: opening it would block until a writer came.
    let fifo = dir.path().join("fifo.vdb");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    if made.is_ok_and(|status| status.success()) {
        let text = open_error(&fifo);
        assert!(text.contains("is not a regular file (a FIFO)"), "{text}");
    } else {
        println!("mkfifo unavailable: FIFO case skipped");
    }

    // A character device.
    if Path::new("/dev/null").exists() {
        let text = open_error(Path::new("/dev/null"));
        assert!(text.contains("is not a regular file (a character device)"), "{text}");
    }
}

#[test]
fn file_versions_outside_the_supported_range_are_refused() {
    let original = std::fs::read(assets().join("cloud.vdb")).expect("cloud");
    let version = u32::from_le_bytes(original[8..12].try_into().expect("4 bytes"));
    assert_eq!(version, 224, "OpenVDB 6 to 12 write version 224");
    for bad in [u32::MAX, 225, 221, 0] {
        let mut bytes = original.clone();
        bytes[vdb_repack::VERSION_OFFSET..][..4].copy_from_slice(&bad.to_le_bytes());
        let err = VdbFile::from_bytes(Path::new("patched.vdb"), bytes).expect_err("unsupported version");
        assert!(matches!(err, VdbError::UnsupportedVersion { version, .. } if version == bad));
        let text = err.to_string();
        assert!(
            text.contains("patched.vdb") && text.contains(&format!("version {bad} ")) && text.contains("222..=224"),
            "{text}"
        );
    }
    for good in [222u32, 223, 224] {
        let mut bytes = original.clone();
        bytes[8..12].copy_from_slice(&good.to_le_bytes());
        VdbFile::from_bytes(Path::new("patched.vdb"), bytes).expect("supported version");
    }
}

/// `cloud.vdb`'s header and its density grid, and `box.vdb`'s density grid.
fn two_grids() -> (Vec<u8>, PackedGrid, PackedGrid) {
    let cloud = vdb_repack::unpack(&std::fs::read(assets().join("cloud.vdb")).expect("cloud"));
    let boxed = vdb_repack::unpack(&std::fs::read(assets().join("box.vdb")).expect("box"));
    (cloud.header, cloud.grids[0].clone(), boxed.grids[0].clone())
}

#[test]
fn the_repacker_reproduces_a_file() {
    let original = std::fs::read(assets().join("blender_smoke_dev.vdb")).expect("smoke");
    let unpacked = vdb_repack::unpack(&original);
    assert!(unpacked.grids.len() > 1);
    assert_eq!(vdb_repack::pack(&unpacked.header, &unpacked.grids), original);
}

#[test]
fn two_grids_of_one_name_are_an_ambiguity_resolved_by_index() {
    let (header, cloud, boxed) = two_grids();
    let cloud_voxels = VdbFile::open(&assets().join("cloud.vdb"))
        .and_then(|f| f.read_float_grid("density"))
        .expect("cloud")
        .active_voxel_count();
    let box_voxels = VdbFile::open(&assets().join("box.vdb"))
        .and_then(|f| f.read_float_grid("density"))
        .expect("box")
        .active_voxel_count();
    assert_ne!(cloud_voxels, box_voxels);
    // Two unique names alike (not what OpenVDB writes), and OpenVDB's own convention: the
    // later grid of a repeated name is stored as "density\x1e1".
    for second in ["density", "density\u{1e}1"] {
        let bytes = vdb_repack::pack(&header, &[cloud.renamed("density"), boxed.renamed(second)]);
        let file = VdbFile::from_bytes(Path::new("twice.vdb"), bytes).expect("valid");
        let err = file.read_float_grid("density").expect_err("ambiguous");
        assert!(matches!(err, VdbError::AmbiguousGrid { count: 2, .. }), "{err}");
        let text = err.to_string();
        assert!(
            text.contains("twice.vdb") && text.contains("2 grids are named 'density'") && text.contains("indices 0, 1"),
            "{text}"
        );
        assert!(text.contains("'density[N]'"), "{text}");
        let first = file.read_float_grid("density[0]").expect("first");
        let last = file.read_float_grid("density[1]").expect("second");
        assert_eq!(first.active_voxel_count(), cloud_voxels);
        assert_eq!(last.active_voxel_count(), box_voxels);
        let text = file.read_float_grid("density[2]").expect_err("no third").to_string();
        assert!(text.contains("'density[2]'") && text.contains("0..=1"), "{text}");
        if second != "density" {
            // The stored unique name selects it too.
            assert_eq!(file.find_grid("density\u{1e}1").expect("unique name"), 1);
        }
    }
    // A grid whose name really ends in brackets is found by its name first.
    let bytes = vdb_repack::pack(&header, &[cloud.renamed("smoke[1]"), boxed.renamed("smoke")]);
    let file = VdbFile::from_bytes(Path::new("brackets.vdb"), bytes).expect("valid");
    assert_eq!(file.find_grid("smoke[1]").expect("literal name"), 0);
    assert_eq!(file.find_grid("smoke[0]").expect("indexed"), 1);
}

#[test]
fn thousands_of_grids_give_one_short_line() {
    let (header, _, _) = two_grids();
    let names: Vec<PackedGrid> = (0..2000).map(|i| PackedGrid::listed_only(&format!("grid_{i:04}"))).collect();
    let file = VdbFile::from_bytes(Path::new("many.vdb"), vdb_repack::pack(&header, &names)).expect("valid");
    assert_eq!(file.grids().len(), 2000);
    let text = file.read_float_grid("density").expect_err("absent").to_string();
    assert!(text.len() < 400, "{} bytes: {text}", text.len());
    assert!(
        text.contains("grid_0000, grid_0001") && text.contains("grid_0009 and 1990 more") && !text.contains("grid_0010"),
        "{text}"
    );
    let same: Vec<PackedGrid> = (0..2000).map(|_| PackedGrid::listed_only("density")).collect();
    let file = VdbFile::from_bytes(Path::new("same.vdb"), vdb_repack::pack(&header, &same)).expect("valid");
    let text = file.read_float_grid("density").expect_err("ambiguous").to_string();
    assert!(
        text.len() < 400 && text.contains("2000 grids") && text.contains("9 and 1990 more"),
        "{text}"
    );
}

#[test]
fn negative_voxels_are_counted_apart_from_non_finite_ones() {
    let file = VdbFile::open(&assets().join("bad/nan.vdb")).expect("opens");
    let grid = file.read_float_grid("density").expect("readable");
    // Count the stored negative finite values over the leaf-aligned box of the grid.
    let (lo, hi) = grid.active_index_bbox().expect("active");
    let (lo, hi) = (lo & IVec3::splat(!7), (hi & IVec3::splat(!7)) + IVec3::splat(7));
    let mut negative = 0u64;
    for z in lo.z..=hi.z {
        for y in lo.y..=hi.y {
            for x in lo.x..=hi.x {
                let v = grid.value(IVec3::new(x, y, z));
                negative += u64::from(v < 0.0 && v.is_finite());
            }
        }
    }
    assert!(negative > 0, "nan.vdb holds a block of -0.5");
    assert_eq!(grid.negative_count(), negative);
    // -inf is non-finite, not negative; the finite asset has none.
    assert_eq!(grid.nonfinite_count(), 515);
    let cloud = VdbFile::open(&assets().join("cloud.vdb"))
        .and_then(|f| f.read_float_grid("density"))
        .expect("cloud");
    assert_eq!(cloud.negative_count(), 0);
}
