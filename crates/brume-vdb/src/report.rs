//! The `brume info` report: what a file holds, grid by grid, as a serde structure (the CLI
//! prints it as text or JSON; the truth test compares it with OpenVDB's own report).

use serde::Serialize;
use std::path::Path;

use crate::{Grid, GridHeader, SparseGrid, VdbError, VdbFile, value::GridValue};

/// The report on one file.
#[derive(Clone, Debug, Serialize)]
pub struct FileReport {
    /// The file path as given.
    pub file: String,
    /// File format version.
    pub version: u32,
    /// Every grid in file order.
    pub grids: Vec<GridReport>,
}

/// A background value: a number or a vector.
#[derive(Clone, Debug, Serialize, PartialEq)]
#[serde(untagged)]
pub enum ReportValue {
    /// Scalar grids.
    Scalar(f64),
    /// Vector grids.
    Vec3([f64; 3]),
}

/// The report on one grid.
#[derive(Clone, Debug, Serialize)]
pub struct GridReport {
    /// Grid name.
    pub name: String,
    /// `float` (also for half), `double`, `vec3s`, `vec3d`.
    pub value_type: String,
    /// OpenVDB class string (`fog volume`, `level set`, `staggered`, `unknown`, ...).
    pub class: String,
    /// Active voxels (tiles by extent).
    pub active_voxels: u64,
    /// Inclusive index bounds of the active voxels, `null` when empty.
    pub index_bbox: Option<[[i32; 3]; 2]>,
    /// World AABB of the index bbox's corner voxel centres, `null` when empty.
    pub world_bbox: Option<[[f64; 3]; 2]>,
    /// World size of a voxel step per index axis.
    pub voxel_size: [f64; 3],
    /// The background value.
    pub background: ReportValue,
    /// Whether the values were stored as half floats.
    pub stored_as_half: bool,
    /// Compression, OpenVDB's wording (`blosc + active values`, `zip`, `none`, ...).
    pub compression: String,
    /// Stored voxels holding NaN or ±inf.
    pub nonfinite_voxels: u64,
    /// Stored voxels holding a finite value below zero (rendered as zero density).
    pub negative_voxels: u64,
    /// Number of 8³ leaves.
    pub leaf_count: usize,
    /// Number of active tiles.
    pub tile_count: usize,
    /// Memory held by the decoded grid.
    pub memory_bytes: usize,
    /// Index to world, 4x4 row-major, column vectors (`world = M @ [i, j, k, 1]`).
    pub index_to_world: [[f64; 4]; 4],
    /// The transform map type as stored.
    pub map: String,
}

/// Opens `path`, decodes every grid and reports on them; the first bad grid fails the
/// whole report (its error names the grid).
pub fn file_report(path: &Path) -> Result<FileReport, VdbError> {
    let file = VdbFile::open(path)?;
    let grids = file
        .grids()
        .iter()
        .enumerate()
        .map(|(index, header)| {
            // By index: grids of one name are each reported, not an ambiguity.
            Ok(match file.read_grid_at(index)? {
                Grid::Float(grid) => grid_report(header, &grid, ReportValue::Scalar(f64::from(grid.background()))),
                Grid::Vec3(grid) => {
                    let bg = grid.background().map(f64::from);
                    grid_report(header, &grid, ReportValue::Vec3(bg))
                }
            })
        })
        .collect::<Result<Vec<_>, VdbError>>()?;
    Ok(FileReport {
        file: path.display().to_string(),
        version: file.version(),
        grids,
    })
}

fn grid_report<T: GridValue>(header: &GridHeader, grid: &SparseGrid<T>, background: ReportValue) -> GridReport {
    let m = grid.index_to_world();
    let rows = [m.row(0), m.row(1), m.row(2), m.row(3)].map(|r| r.to_array());
    GridReport {
        name: header.name.clone(),
        value_type: header.value_type.as_str().to_owned(),
        class: grid.class().as_str().to_owned(),
        active_voxels: grid.active_voxel_count(),
        index_bbox: grid.active_index_bbox().map(|(lo, hi)| [lo.to_array(), hi.to_array()]),
        world_bbox: grid.active_world_bbox().map(|(lo, hi)| [lo.to_array(), hi.to_array()]),
        voxel_size: grid.voxel_size().to_array(),
        background,
        stored_as_half: header.half,
        compression: header.compression.describe(),
        nonfinite_voxels: grid.nonfinite_count(),
        negative_voxels: grid.negative_count(),
        leaf_count: grid.leaf_count(),
        tile_count: grid.tile_count(),
        memory_bytes: grid.memory_bytes(),
        index_to_world: rows,
        map: header.transform.map_type.clone(),
    }
}

impl FileReport {
    /// The human-readable form printed by `brume info`.
    pub fn to_text(&self) -> String {
        let mut out = format!("{} (VDB file version {}, {} grids)\n", self.file, self.version, self.grids.len());
        for g in &self.grids {
            let bbox = |b: &Option<[[i32; 3]; 2]>| match b {
                Some([lo, hi]) => format!("{lo:?} .. {hi:?} (inclusive)"),
                None => "empty".to_owned(),
            };
            let world = match &g.world_bbox {
                Some([lo, hi]) => format!(
                    "[{:.6}, {:.6}, {:.6}] .. [{:.6}, {:.6}, {:.6}]",
                    lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]
                ),
                None => "empty".to_owned(),
            };
            let background = match g.background {
                ReportValue::Scalar(v) => format!("{v}"),
                ReportValue::Vec3(v) => format!("{v:?}"),
            };
            out.push_str(&format!(
                "grid '{}'\n  value type:     {}{}\n  class:          {}\n  compression:    {}\n  active voxels:  {}\n  index bbox:     {}\n  world bbox:     {}\n  voxel size:     [{:.6}, {:.6}, {:.6}] ({})\n  background:     {}\n  leaves / tiles: {} / {}\n  non-finite:     {}\n  negative:       {}\n  memory:         {:.2} MiB\n",
                g.name,
                g.value_type,
                if g.stored_as_half { " (stored as half)" } else { "" },
                g.class,
                g.compression,
                g.active_voxels,
                bbox(&g.index_bbox),
                world,
                g.voxel_size[0],
                g.voxel_size[1],
                g.voxel_size[2],
                g.map,
                background,
                g.leaf_count,
                g.tile_count,
                g.nonfinite_voxels,
                g.negative_voxels,
                g.memory_bytes as f64 / (1024.0 * 1024.0),
            ));
        }
        out
    }
}
