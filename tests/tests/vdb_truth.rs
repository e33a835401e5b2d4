//! The `brume info` report (built by `brume_vdb::report::file_report`, as the CLI does)
//! matches what OpenVDB 10.0.1 reports for every asset (`vdb_truth.json`).

#![allow(clippy::panic)] // Tests report failures by panicking.

use std::path::{Path, PathBuf};

use serde_json::Value;

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/assets")
}

fn num(v: &Value) -> f64 {
    match v {
        Value::Number(n) => n.as_f64().unwrap_or(f64::NAN),
        Value::String(s) if s == "nan" => f64::NAN,
        Value::String(s) if s == "inf" => f64::INFINITY,
        Value::String(s) if s == "-inf" => f64::NEG_INFINITY,
        _ => f64::NAN,
    }
}

fn nums(v: &Value) -> Vec<f64> {
    match v {
        Value::Array(items) => items.iter().flat_map(nums).collect(),
        other => vec![num(other)],
    }
}

fn assert_close(what: &str, got: &[f64], want: &[f64], rel: f64, scale: f64) {
    assert_eq!(got.len(), want.len(), "{what}: {got:?} vs {want:?}");
    for (g, w) in got.iter().zip(want) {
        let tol = rel * w.abs().max(scale);
        assert!((g - w).abs() <= tol, "{what}: got {got:?}, OpenVDB {want:?}");
    }
}

#[test]
fn info_matches_openvdb_truth() {
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(assets().join("vdb_truth.json")).expect("truth file")).expect("truth json");
    let files = truth["files"].as_object().expect("files");
    let mut n_checked = 0;
    for (name, entry) in files {
        let path = assets().join(name);
        let result = brume_vdb::report::file_report(&path);
        if entry.get("openvdb_error").is_some() {
            let err = result.expect_err(name).to_string();
            assert!(err.contains(name.as_str()), "{name}: error must name the file: {err}");
            continue;
        }
        let report = serde_json::to_value(result.unwrap_or_else(|e| panic!("{name}: {e}"))).expect("serialise");
        assert_eq!(report["version"], entry["file_version"], "{name}");
        let want_grids = entry["grids"].as_array().expect("grids");
        let got_grids = report["grids"].as_array().expect("grids");
        assert_eq!(got_grids.len(), want_grids.len(), "{name}");
        for want in want_grids {
            let grid_name = want["name"].as_str().expect("name");
            let got = got_grids
                .iter()
                .find(|g| g["name"] == want["name"])
                .unwrap_or_else(|| panic!("{name}: {grid_name}"));
            let what = format!("{name} grid '{grid_name}'");
            assert_eq!(got["value_type"], want["value_type"], "{what}");
            assert_eq!(got["class"], want["class"], "{what}");
            assert_eq!(got["active_voxels"], want["active_voxel_count"], "{what}");
            assert_eq!(got["leaf_count"], want["leaf_count"], "{what}");
            assert_eq!(got["stored_as_half"], want["half"], "{what}");
            assert_eq!(got["compression"], want["compression"], "{what}");
            assert_eq!(got["map"], want["map"], "{what}");
            assert_close(
                &format!("{what} background"),
                &nums(&got["background"]),
                &nums(&want["background"]),
                1e-7,
                1e-30,
            );
            assert_close(
                &format!("{what} voxel size"),
                &nums(&got["voxel_size"]),
                &nums(&want["voxel_size"]),
                1e-9,
                0.0,
            );
            assert_close(
                &format!("{what} index_to_world"),
                &nums(&got["index_to_world"]),
                &nums(&want["index_to_world"]),
                1e-9,
                1e-3,
            );
            match (&want["index_bbox"], &want["world_bbox"]) {
                (Value::Null, _) => {
                    assert!(got["index_bbox"].is_null() && got["world_bbox"].is_null(), "{what}: empty bbox");
                }
                (index, world) => {
                    let want_index = [index["min"].clone(), index["max"].clone()];
                    assert_eq!(got["index_bbox"], Value::from(want_index.to_vec()), "{what}: index bbox");
                    let want_world = [nums(&world["min"]), nums(&world["max"])].concat();
                    let extent = (0..3).map(|i| want_world[i + 3] - want_world[i]).fold(0.0, f64::max);
                    assert_close(&format!("{what} world bbox"), &nums(&got["world_bbox"]), &want_world, 1e-6, extent);
                }
            }
            n_checked += 1;
        }
    }
    assert!(n_checked >= 19, "only {n_checked} grids checked");
}

#[test]
fn header_grids_match_stream_headers() {
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(assets().join("vdb_truth.json")).expect("truth file")).expect("truth json");
    for (name, entry) in truth["files"].as_object().expect("files") {
        let Some(headers) = entry["header_grids"].as_array() else {
            continue;
        };
        let Ok(file) = brume_vdb::VdbFile::open(&assets().join(name)) else {
            continue;
        };
        for (want, got) in headers.iter().zip(file.grids()) {
            assert_eq!(want["name"], got.name.as_str(), "{name}");
            assert_eq!(want["stored_type"], got.tree_type.as_str(), "{name}");
            if got.value_type.is_scalar() || got.value_type == brume_vdb::ValueType::Vec3s {
                assert_eq!(want["compression_flags"], got.compression.0, "{name}");
            }
        }
    }
}

#[test]
fn active_value_ranges_match_openvdb() {
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(assets().join("vdb_truth.json")).expect("truth file")).expect("truth json");
    let mut n_checked = 0;
    for (name, entry) in truth["files"].as_object().expect("files") {
        let Some(grids) = entry["grids"].as_array() else { continue };
        let file = brume_vdb::VdbFile::open(&assets().join(name)).expect("opens");
        for want in grids {
            if want["active_leaf_voxel_count"] != want["active_voxel_count"] || want["active_voxel_count"] == 0 {
                continue;
            }
            let grid_name = want["name"].as_str().expect("name");
            let want_range = nums(&want["min_max"]);
            match file.read_grid(grid_name).expect("grid") {
                brume_vdb::Grid::Float(grid) => {
                    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
                    for (_, v) in grid.active_leaf_voxels() {
                        lo = lo.min(f64::from(v));
                        hi = hi.max(f64::from(v));
                    }
                    assert_close(&format!("{name} {grid_name} min/max"), &[lo, hi], &want_range, 1e-7, 1e-30);
                }
                brume_vdb::Grid::Vec3(grid) => {
                    // OpenVDB orders vectors lexicographically for its min/max.
                    let key = |v: &[f32; 3]| (v[0], v[1], v[2]);
                    let values: Vec<[f32; 3]> = grid.active_leaf_voxels().map(|(_, v)| v).collect();
                    let lo = values
                        .iter()
                        .min_by(|a, b| key(a).partial_cmp(&key(b)).expect("finite"))
                        .expect("some");
                    let hi = values
                        .iter()
                        .max_by(|a, b| key(a).partial_cmp(&key(b)).expect("finite"))
                        .expect("some");
                    let got: Vec<f64> = lo.iter().chain(hi.iter()).map(|&c| f64::from(c)).collect();
                    assert_close(&format!("{name} {grid_name} min/max"), &got, &want_range, 1e-7, 1e-30);
                }
            }
            n_checked += 1;
        }
    }
    assert!(n_checked >= 15, "{n_checked}");
}
