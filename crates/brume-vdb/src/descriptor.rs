//! The file header and the grid descriptors, with each grid's stream header (compression,
//! metadata, transform): everything [`crate::VdbFile::open`] reads without decoding trees.

use crate::compression::Compression;
use crate::cursor::{Ctx, Origin};
use crate::error::VdbError;
use crate::grid::GridClass;
use crate::metadata::{MetaMap, MetaValue};
use crate::transform::Transform;

/// The VDB magic number (first 8 bytes, little-endian).
const MAGIC: u64 = 0x5644_4220;
/// Oldest file version read: 222 introduced per-grid compression and node-mask compression.
pub(crate) const MIN_VERSION: u32 = 222;
/// Newest file version read: 224 (multi-pass I/O) is what OpenVDB 6 to 12 write; a later
/// version may change the layout, so it is refused rather than misread.
pub(crate) const MAX_VERSION: u32 = 224;
/// Suffix of tree types saved with `saveFloatAsHalf`.
const HALF_SUFFIX: &str = "_HalfFloat";

/// The archive header.
#[derive(Clone, Debug)]
pub struct FileHeader {
    /// File format version (222..=224 for OpenVDB 3 to 12).
    pub version: u32,
    /// The writing library's major and minor version.
    pub library_version: (u32, u32),
    /// The archive UUID.
    pub uuid: String,
    /// File-level metadata.
    pub metadata: MetaMap,
}

/// The value type of a grid's tree.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ValueType {
    /// `Tree_float_5_4_3` (and its `_HalfFloat` variant).
    Float,
    /// `Tree_double_5_4_3` (loaded as `f32`).
    Double,
    /// `Tree_vec3s_5_4_3` (and `_HalfFloat`).
    Vec3s,
    /// `Tree_vec3d_5_4_3` (loaded as `[f32; 3]`).
    Vec3d,
    /// Any other tree type (bool, int, points, other node configurations): listed, not
    /// readable.
    Unsupported(String),
}

impl ValueType {
    /// Parses a tree type name (without the half suffix).
    fn from_tree_type(tree_type: &str) -> ValueType {
        match tree_type {
            "Tree_float_5_4_3" => ValueType::Float,
            "Tree_double_5_4_3" => ValueType::Double,
            "Tree_vec3s_5_4_3" => ValueType::Vec3s,
            "Tree_vec3d_5_4_3" => ValueType::Vec3d,
            other => ValueType::Unsupported(other.to_owned()),
        }
    }

    /// The name reported by `brume info`: `float`, `double`, `vec3s`, `vec3d` or the tree type.
    pub fn as_str(&self) -> &str {
        match self {
            ValueType::Float => "float",
            ValueType::Double => "double",
            ValueType::Vec3s => "vec3s",
            ValueType::Vec3d => "vec3d",
            ValueType::Unsupported(tree_type) => tree_type,
        }
    }

    /// Whether the grid loads as a [`crate::FloatGrid`].
    pub fn is_scalar(&self) -> bool {
        matches!(self, ValueType::Float | ValueType::Double)
    }
}

/// One grid as described by the file, before its tree is decoded.
#[derive(Clone, Debug)]
pub struct GridHeader {
    /// The grid name (the unique name without its `\x1e` suffix).
    pub name: String,
    /// The unique name as stored (duplicated names carry a `\x1e` + number suffix).
    pub unique_name: String,
    /// The stored tree type, e.g. `Tree_float_5_4_3_HalfFloat`.
    pub tree_type: String,
    /// The value type.
    pub value_type: ValueType,
    /// Whether values were saved as half floats.
    pub half: bool,
    /// The unique name of the grid whose tree this one shares (instanced grids).
    pub instance_parent: Option<String>,
    /// The grid class from the metadata.
    pub class: GridClass,
    /// Compression flags from the grid's stream header.
    pub compression: Compression,
    /// The transform (identity for unsupported tree types, whose stream is not parsed).
    pub transform: Transform,
    /// The grid's metadata.
    pub metadata: MetaMap,
    /// File offsets: grid start, leaf buffers start, grid end.
    pub grid_pos: u64,
    /// Start of the leaf buffers.
    pub block_pos: u64,
    /// End of the grid's data.
    pub end_pos: u64,
    /// Where the tree topology starts (0 for instances and unsupported types).
    pub(crate) topology_pos: usize,
}

/// Reads the header and every grid descriptor of `data`.
pub(crate) fn read_file_header(origin: &Origin, ctx: Ctx<'_>) -> Result<(FileHeader, Vec<GridHeader>), VdbError> {
    let mut cur = origin.cursor(0, origin.len(), ctx);
    let magic = if origin.len() >= 8 { cur.u64("magic number")? } else { 0 };
    if magic != MAGIC {
        return Err(VdbError::NotVdb {
            path: ctx.path.to_path_buf(),
            found: magic,
        });
    }
    let version = cur.u32("file version")?;
    if !(MIN_VERSION..=MAX_VERSION).contains(&version) {
        return Err(VdbError::UnsupportedVersion {
            path: ctx.path.to_path_buf(),
            version,
        });
    }
    let library_version = (cur.u32("library major version")?, cur.u32("library minor version")?);
    let offsets_at = cur.pos();
    let has_grid_offsets = cur.u8("has-grid-offsets flag")?;
    if has_grid_offsets != 1 {
        return Err(ctx.unsupported(offsets_at, "files without grid offsets (written to a stream) are not supported"));
    }
    let uuid = String::from_utf8_lossy(cur.bytes(36, "archive UUID")?).into_owned();
    let metadata = MetaMap::read(&mut cur)?;
    let count_at = cur.pos();
    let grid_count = cur.i32("grid count")?;
    // A descriptor takes at least 3 empty strings and 3 offsets.
    let grid_count = usize::try_from(grid_count)
        .ok()
        .filter(|n| n.saturating_mul(36) <= cur.remaining())
        .ok_or_else(|| ctx.corrupt(count_at, format!("grid count {grid_count} is impossible for the bytes left")))?;
    let mut grids: Vec<GridHeader> = Vec::with_capacity(grid_count);
    let mut pos = cur.pos();
    for _ in 0..grid_count {
        let grid = read_descriptor(origin, pos, ctx)?;
        pos = grid.end_pos as usize;
        grids.push(grid);
    }
    Ok((
        FileHeader {
            version,
            library_version,
            uuid,
            metadata,
        },
        grids,
    ))
}

/// Reads the descriptor at `pos` and its grid's stream header.
fn read_descriptor(origin: &Origin, pos: usize, ctx: Ctx<'_>) -> Result<GridHeader, VdbError> {
    let mut cur = origin.cursor(pos, origin.len(), ctx);
    let unique_name = cur.string("grid name")?;
    let name = unique_name.split('\u{1e}').next().unwrap_or_default().to_owned();
    let grid_ctx = Ctx::grid(ctx.path, &name);
    cur.ctx = grid_ctx;
    let stored_type = cur.string("grid type")?;
    let (tree_type, half) = match stored_type.strip_suffix(HALF_SUFFIX) {
        Some(base) => (base.to_owned(), true),
        None => (stored_type.clone(), false),
    };
    let parent = cur.string("instance parent name")?;
    let offsets_at = cur.pos();
    let grid_pos = cur.i64("grid position")?;
    let block_pos = cur.i64("block position")?;
    let end_pos = cur.i64("end position")?;
    let after = cur.pos() as i64;
    let file_len = origin.len() as i64;
    if (after..=file_len).contains(&grid_pos) && end_pos > file_len {
        return Err(grid_ctx.truncated(
            grid_pos as usize,
            &format!("grid data up to byte {end_pos} (from its descriptor)"),
            (end_pos - grid_pos) as usize,
            (file_len - grid_pos) as usize,
        ));
    }
    if !(after <= grid_pos && grid_pos <= end_pos && end_pos <= file_len && (grid_pos..=end_pos).contains(&block_pos)) {
        return Err(grid_ctx.corrupt(
            offsets_at,
            format!(
                "grid offsets (start {grid_pos}, buffers {block_pos}, end {end_pos}) must be ordered within {after}..={file_len} (file size {file_len})"
            ),
        ));
    }
    let (grid_pos, block_pos, end_pos) = (grid_pos as u64, block_pos as u64, end_pos as u64);
    let value_type = ValueType::from_tree_type(&tree_type);
    let mut header = GridHeader {
        name: name.clone(),
        unique_name,
        tree_type: stored_type,
        value_type,
        half,
        instance_parent: (!parent.is_empty()).then_some(parent),
        class: GridClass::Unknown,
        compression: Compression::default(),
        transform: Transform {
            map_type: String::new(),
            index_to_world: glam::DMat4::IDENTITY,
        },
        metadata: MetaMap::default(),
        grid_pos,
        block_pos,
        end_pos,
        topology_pos: 0,
    };
    if let ValueType::Unsupported(_) = header.value_type {
        return Ok(header);
    }
    // The grid's stream header: compression flags, metadata, transform, then the topology.
    let mut cur = origin.cursor(grid_pos as usize, end_pos as usize, grid_ctx);
    let flags_at = cur.pos();
    let flags = cur.u32("compression flags")?;
    if flags & !0x7 != 0 {
        return Err(grid_ctx.corrupt(
            flags_at,
            format!("compression flags {flags:#x} have unknown bits (expected zip 0x1, active mask 0x2, blosc 0x4)"),
        ));
    }
    if flags & 0x5 == 0x5 {
        return Err(grid_ctx.corrupt(flags_at, "compression flags select both zip and blosc"));
    }
    header.compression = Compression(flags);
    header.metadata = MetaMap::read(&mut cur)?;
    header.class = GridClass::from_metadata(header.metadata.get_str("class"));
    header.transform = Transform::read(&mut cur)?;
    if header.instance_parent.is_none() {
        header.topology_pos = cur.pos();
    }
    Ok(header)
}

impl GridHeader {
    /// The `is_saved_as_half_float` metadata, if present.
    pub fn half_metadata(&self) -> Option<bool> {
        match self.metadata.get("is_saved_as_half_float") {
            Some(MetaValue::Bool(flag)) => Some(*flag),
            _ => None,
        }
    }
}
