//! brume-vdb: a robust pure-Rust OpenVDB reader and a render-ready sparse grid.
//!
//! # Why our own reader
//! The `vdb-rs` crate (0.6) panics on half-float grids (Blender's default), returns empty
//! trees for vec3 and double grids, panics on scale and affine maps, drops root tiles, loses
//! level-set backgrounds and sizes allocations from the file unchecked, so one bad file can
//! kill the renderer. This crate is written from the OpenVDB file format (no code copied);
//! `vdb-rs` stays a test-only oracle on the files it reads correctly.
//!
//! # What it reads
//! File versions 222 and later; file and grid metadata of every type (unknown types kept as
//! raw bytes); several grids per file, selected by name; instanced grids; trees
//! `Tree_float_5_4_3`, `Tree_double_5_4_3`, `Tree_vec3s_5_4_3` (and `_HalfFloat` variants),
//! with root tiles, internal-node tiles, leaves, inactive values and backgrounds; no, zip and
//! blosc (LZ4) compression, with and without active-mask compaction; every linear transform
//! map, as one `f64` affine matrix. Frustum maps, other blosc codecs and other tree types
//! give clear errors.
//!
//! # Robustness
//! **Invariant:** nothing read from a file can panic, abort, hang or allocate much more than
//! the file's size: every size is checked against the bytes left before use, and every
//! error names the file, the grid and what was wrong ([`VdbError`]).
//!
//! # Layout
//! Trees are converted at load into flat arrays (see [`SparseGrid`]): a sorted root table,
//! upper-node slot tables stored by shared 32-slot rows, dense lower-node slot tables and a
//! flat array of 8³ leaf blocks; tiles stay tiles. On `cloud.vdb` the grid takes 1.11× its
//! leaf voxels' bytes. Only the grids asked for are decoded.
//!
//! # Streaming
//! [`VdbFile::open`] keeps the file open and decodes a grid through a 64 kB window of it
//! (the cursor module), so loading never holds the whole file: the peak is the decoded grid
//! plus the window and one chunk. A file that shrinks after it was opened is an error.

#![forbid(unsafe_code)]
#![warn(missing_docs)]

mod blosc;
mod compression;
mod cursor;
mod descriptor;
mod error;
mod grid;
mod mask;
mod metadata;
pub mod report;
mod sampling;
mod transform;
mod tree;
mod value;

use std::path::{Path, PathBuf};

pub use compression::Compression;
pub use descriptor::{FileHeader, GridHeader, ValueType};
pub use error::VdbError;
pub use glam::{DMat4, DVec3, IVec3, Vec3};
pub use grid::{GridClass, SparseGrid, ValueRange};
pub use metadata::{MetaMap, MetaValue};
pub use sampling::{Block, FloatAccessor, FloatGrid};
pub use transform::Transform;
pub use value::GridValue;

use compression::Codec;
use cursor::Ctx;
use tree::GridInfo;
use value::Scalar;

/// A grid of 3-component vectors (velocity).
pub type Vec3Grid = SparseGrid<[f32; 3]>;

/// A decoded grid of either value kind.
#[derive(Clone, Debug)]
pub enum Grid {
    /// A float, half or double grid.
    Float(FloatGrid),
    /// A vec3s (or vec3d) grid.
    Vec3(Vec3Grid),
}

impl Grid {
    /// The grid's name.
    pub fn name(&self) -> &str {
        match self {
            Grid::Float(grid) => grid.name(),
            Grid::Vec3(grid) => grid.name(),
        }
    }
}

/// An opened VDB file: header, metadata and grid descriptors; trees are decoded on request.
#[derive(Debug)]
pub struct VdbFile {
    path: PathBuf,
    origin: cursor::Origin,
    header: FileHeader,
    grids: Vec<GridHeader>,
}

impl VdbFile {
    /// Opens the file and parses its header and grid descriptors (and each grid's metadata
    /// and transform); no tree is decoded. The file stays open: trees are streamed from it
    /// on request, never read into memory whole.
    pub fn open(path: &Path) -> Result<VdbFile, VdbError> {
        let io = |source| VdbError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        let len = usize::try_from(len).unwrap_or(usize::MAX);
        Self::from_origin(
            path,
            cursor::Origin::File {
                file: std::sync::Mutex::new(file),
                len,
            },
        )
    }

    /// Parses a VDB file already in memory; `path` names it in errors.
    pub fn from_bytes(path: &Path, data: Vec<u8>) -> Result<VdbFile, VdbError> {
        Self::from_origin(path, cursor::Origin::Memory(data))
    }

    fn from_origin(path: &Path, origin: cursor::Origin) -> Result<VdbFile, VdbError> {
        let (header, grids) = descriptor::read_file_header(&origin, Ctx::file(path))?;
        Ok(VdbFile {
            path: path.to_path_buf(),
            origin,
            header,
            grids,
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The file format version.
    pub fn version(&self) -> u32 {
        self.header.version
    }

    /// The archive header (library version, UUID, file metadata).
    pub fn header(&self) -> &FileHeader {
        &self.header
    }

    /// The grids in file order.
    pub fn grids(&self) -> &[GridHeader] {
        &self.grids
    }

    /// The grid named `name` (or whose unique name is `name`).
    pub fn grid_header(&self, name: &str) -> Result<&GridHeader, VdbError> {
        self.grids
            .iter()
            .find(|g| g.name == name)
            .or_else(|| self.grids.iter().find(|g| g.unique_name == name))
            .ok_or_else(|| VdbError::GridNotFound {
                path: self.path.clone(),
                grid: name.to_owned(),
                available: self.grids.iter().map(|g| g.name.as_str()).collect::<Vec<_>>().join(", "),
            })
    }

    /// Decodes the tree of the grid named `name` (and no other).
    pub fn read_grid(&self, name: &str) -> Result<Grid, VdbError> {
        let header = self.grid_header(name)?;
        self.decode(header)
    }

    /// Decodes a float, half or double grid as `f32`; a vec3 grid is an error
    /// (`grid 'x' is vec3s, expected a scalar grid`).
    pub fn read_float_grid(&self, name: &str) -> Result<FloatGrid, VdbError> {
        let header = self.grid_header(name)?;
        if !header.value_type.is_scalar() && !matches!(header.value_type, ValueType::Unsupported(_)) {
            return Err(VdbError::WrongValueType {
                path: self.path.clone(),
                grid: header.name.clone(),
                found: header.value_type.as_str().to_owned(),
                expected: "a scalar grid".to_owned(),
            });
        }
        match self.decode(header)? {
            Grid::Float(grid) => Ok(grid),
            Grid::Vec3(_) => Err(VdbError::WrongValueType {
                path: self.path.clone(),
                grid: header.name.clone(),
                found: header.value_type.as_str().to_owned(),
                expected: "a scalar grid".to_owned(),
            }),
        }
    }

    /// Decodes `header`'s tree.
    fn decode(&self, header: &GridHeader) -> Result<Grid, VdbError> {
        let ctx = Ctx::grid(&self.path, &header.name);
        let at = header.grid_pos as usize;
        let scalar = match &header.value_type {
            ValueType::Float | ValueType::Vec3s => Scalar::F32,
            ValueType::Double | ValueType::Vec3d => Scalar::F64,
            ValueType::Unsupported(tree_type) => {
                return Err(ctx.unsupported(
                    at,
                    format!(
                        "grid type '{}' is not supported (expected Tree_float_5_4_3, Tree_double_5_4_3 or Tree_vec3s_5_4_3)",
                        tree_type
                    ),
                ));
            }
        };
        // Instanced grids share their parent's tree (and its compression).
        let tree_source = match &header.instance_parent {
            None => header,
            Some(parent_name) => {
                let parent = self
                    .grids
                    .iter()
                    .find(|g| &g.unique_name == parent_name)
                    .ok_or_else(|| ctx.corrupt(at, format!("instanced grid's parent '{parent_name}' is not in the file")))?;
                if parent.instance_parent.is_some() || parent.value_type != header.value_type || parent.half != header.half {
                    return Err(ctx.unsupported(
                        at,
                        format!("instance parent '{parent_name}' is itself an instance or of another type"),
                    ));
                }
                parent
            }
        };
        let codec = Codec {
            full: scalar,
            stored: if tree_source.half { Scalar::F16 } else { scalar },
            compression: tree_source.compression,
        };
        let info = GridInfo {
            name: header.name.clone(),
            class: header.class.clone(),
            index_to_world: header.transform.index_to_world,
            voxel_size: header.transform.voxel_size(),
        };
        let end = usize::try_from(tree_source.end_pos).unwrap_or(usize::MAX);
        let mut cur = self.origin.cursor(tree_source.topology_pos, end, ctx);
        if matches!(header.value_type, ValueType::Float | ValueType::Double) {
            let mut grid: FloatGrid = tree::read_tree(&mut cur, codec, info)?;
            grid.compute_ranges();
            Ok(Grid::Float(grid))
        } else {
            Ok(Grid::Vec3(tree::read_tree(&mut cur, codec, info)?))
        }
    }
}
