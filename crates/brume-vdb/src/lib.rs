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
//! File versions 222 to 224 (OpenVDB 3.0 to 12; other versions are refused, naming the
//! range); file and grid metadata of every type (unknown types kept as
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
//!
//! # Parallel decoding
//! The calling thread reads the leaf buffers in batches of ~256 kB of file (their framing
//! and bytes, in file order) and spawns each batch onto the rayon pool of the caller, which
//! decompresses and expands it straight into its part of the grid's value, mask and range
//! arrays (allocated whole before the first batch) and sums its statistics; there is no
//! barrier between batches. When three batches wait for a thread, the reader decodes the
//! batch it just read itself, so at most four batches are held (~1 MB) and the reader's
//! thread works whenever it is ahead. What stays serial is the topology before the
//! buffers and the fold of the batches' statistics after them (~0.4% of a one-thread load
//! of a 21M-voxel file; benches/README.md, "VDB ingestion"). The grid, its statistics and
//! the first error of a damaged file (in file order) do not depend on the number of
//! threads (`tests/tests/vdb_stream.rs`).

#![forbid(unsafe_code)]
#![warn(missing_docs)]

mod blosc;
mod compression;
mod cursor;
mod descriptor;
mod error;
mod grid;
pub mod input;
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
        // Metadata first: a directory, FIFO or link loop is named as such, and never opened.
        let (file, metadata) = input::open_regular_file(path).map_err(|problem| VdbError::NotAFile {
            path: path.to_path_buf(),
            problem,
        })?;
        let len = metadata.len();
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

    /// The index (in file order) of the grid `name` selects:
    /// 1. the one grid whose name is `name`; several grids of that name are an
    ///    [`VdbError::AmbiguousGrid`] error, never a silent choice;
    /// 2. else the grid whose stored unique name is `name` (`density\x1e1`);
    /// 3. else, for `base[N]`, the N-th (0-based, file order) grid named `base`. This is
    ///    OpenVDB's convention (`GridDescriptor::stringAsUniqueName`): OpenVDB writes the
    ///    first grid of a repeated name as is and the later ones as `base\x1e1`,
    ///    `base\x1e2`, ..., which `File::readGrid("base[1]")` selects.
    ///
    /// # Errors
    /// [`VdbError::AmbiguousGrid`] or [`VdbError::GridNotFound`] (which lists the names).
    pub fn find_grid(&self, name: &str) -> Result<usize, VdbError> {
        let named = |wanted: &str| -> Vec<usize> {
            self.grids
                .iter()
                .enumerate()
                .filter(|(_, g)| g.name == wanted)
                .map(|(index, _)| index)
                .collect()
        };
        let exact = named(name);
        match exact.as_slice() {
            [one] => return Ok(*one),
            [] => {}
            several => {
                return Err(VdbError::AmbiguousGrid {
                    path: self.path.clone(),
                    grid: name.to_owned(),
                    count: several.len(),
                    indices: input::capped_list(several, input::LIST_CAP),
                });
            }
        }
        let unique: Vec<usize> = (0..self.grids.len()).filter(|&i| self.grids[i].unique_name == name).collect();
        if let [one] = unique.as_slice() {
            return Ok(*one);
        }
        let not_found = |detail: String| VdbError::GridNotFound {
            path: self.path.clone(),
            grid: name.to_owned(),
            available: format!(
                "{}{detail}",
                input::capped_list(self.grids.iter().map(|g| g.name.as_str()), input::LIST_CAP)
            ),
        };
        if let Some((base, n)) = indexed_name(name) {
            let of_base = named(base);
            return match of_base.get(n) {
                Some(index) => Ok(*index),
                None if !of_base.is_empty() => Err(not_found(format!(
                    "; '{base}' names {} grids, so N in '{base}[N]' is 0..={}",
                    of_base.len(),
                    of_base.len() - 1
                ))),
                None => Err(not_found(String::new())),
            };
        }
        Err(not_found(String::new()))
    }

    /// The header of the grid `name` selects ([`VdbFile::find_grid`]).
    pub fn grid_header(&self, name: &str) -> Result<&GridHeader, VdbError> {
        let index = self.find_grid(name)?;
        Ok(&self.grids[index])
    }

    /// Decodes the tree of the grid named `name` (and no other).
    pub fn read_grid(&self, name: &str) -> Result<Grid, VdbError> {
        self.read_grid_at(self.find_grid(name)?)
    }

    /// Decodes the tree of the grid at `index` in [`VdbFile::grids`].
    pub fn read_grid_at(&self, index: usize) -> Result<Grid, VdbError> {
        self.decode(self.header_at(index)?)
    }

    /// The header at `index`; out of range is a [`VdbError::GridNotFound`].
    fn header_at(&self, index: usize) -> Result<&GridHeader, VdbError> {
        self.grids.get(index).ok_or_else(|| VdbError::GridNotFound {
            path: self.path.clone(),
            grid: format!("#{index}"),
            available: format!("{} grids", self.grids.len()),
        })
    }

    /// Decodes a float, half or double grid as `f32`; a vec3 grid is an error
    /// (`grid 'x' is vec3s, expected a scalar grid`).
    pub fn read_float_grid(&self, name: &str) -> Result<FloatGrid, VdbError> {
        self.read_float_grid_at(self.find_grid(name)?)
    }

    /// As [`VdbFile::read_float_grid`], for the grid at `index` in [`VdbFile::grids`]
    /// (an index out of range is a [`VdbError::GridNotFound`]).
    pub fn read_float_grid_at(&self, index: usize) -> Result<FloatGrid, VdbError> {
        let header = self.header_at(index)?;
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

    /// Decodes the vec3 grid at `index` (vec3s, float or half, or vec3d narrowed to f32; any
    /// class: fog, staggered, unknown). A scalar grid is a [`VdbError::WrongValueType`].
    pub fn read_vec3_grid_at(&self, index: usize) -> Result<Vec3Grid, VdbError> {
        let header = self.header_at(index)?;
        let wrong = || VdbError::WrongValueType {
            path: self.path.clone(),
            grid: header.name.clone(),
            found: header.value_type.as_str().to_owned(),
            expected: "a vec3 grid".to_owned(),
        };
        if header.value_type.is_scalar() {
            return Err(wrong());
        }
        match self.decode(header)? {
            Grid::Vec3(grid) => Ok(grid),
            Grid::Float(_) => Err(wrong()),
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

/// Splits `base[N]` into `base` and `N` (a decimal index).
fn indexed_name(name: &str) -> Option<(&str, usize)> {
    let inner = name.strip_suffix(']')?;
    let open = inner.rfind('[')?;
    let digits = &inner[open + 1..];
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    Some((&inner[..open], digits.parse().ok()?))
}
