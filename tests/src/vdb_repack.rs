//! Re-packs the grids of existing VDB files into new files (no voxel is written here):
//! each grid's byte range is copied as is and a new descriptor with adjusted absolute
//! offsets is written before it. Used to make files with duplicate grid names, thousands
//! of grids or another header from the shared assets.
//!
//! Layout (see `crates/brume-vdb/src/descriptor.rs`): magic `u64`, version `u32`, library
//! version `u32 u32`, has-grid-offsets `u8`, UUID (36 bytes), file metadata, grid count
//! `i32`; then per grid: unique name, tree type, instance parent (each `u32` length +
//! bytes), grid start, buffers start, grid end (`i64` absolute offsets), and the grid's
//! bytes, which end where the next descriptor starts.

/// One grid of a file: its descriptor strings and its bytes.
#[derive(Clone, Debug)]
pub struct PackedGrid {
    /// The stored unique name (`density`, `density\x1e1`).
    pub unique_name: String,
    /// The stored tree type (`Tree_float_5_4_3`, ...).
    pub tree_type: String,
    /// The instance parent's unique name, or empty.
    pub parent: String,
    /// The grid's bytes, from its start to its end.
    pub data: Vec<u8>,
    /// Where the leaf buffers start, relative to the grid's start.
    pub block_offset: u64,
}

impl PackedGrid {
    /// A grid of an unsupported tree type without data: listed by the reader, never
    /// decoded (a cheap way to fill a file with names).
    pub fn listed_only(unique_name: &str) -> Self {
        PackedGrid {
            unique_name: unique_name.to_owned(),
            tree_type: "Tree_bool_5_4_3".to_owned(),
            parent: String::new(),
            data: Vec::new(),
            block_offset: 0,
        }
    }

    /// The same grid under another unique name.
    pub fn renamed(&self, unique_name: &str) -> Self {
        PackedGrid {
            unique_name: unique_name.to_owned(),
            ..self.clone()
        }
    }
}

/// A VDB file split into its header (everything before the grid count) and its grids.
#[derive(Clone, Debug)]
pub struct UnpackedVdb {
    /// Magic, version, library version, flag, UUID and file metadata, as stored.
    pub header: Vec<u8>,
    /// The grids in file order.
    pub grids: Vec<PackedGrid>,
}

struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> &[u8] {
        let bytes = &self.data[self.pos..self.pos + n];
        self.pos += n;
        bytes
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take(4).try_into().expect("4 bytes"))
    }
    fn i64(&mut self) -> i64 {
        i64::from_le_bytes(self.take(8).try_into().expect("8 bytes"))
    }
    fn string(&mut self) -> String {
        let n = self.u32() as usize;
        String::from_utf8_lossy(self.take(n)).into_owned()
    }
}

/// Splits a valid VDB file (panics on a malformed one: inputs are the shared assets).
pub fn unpack(data: &[u8]) -> UnpackedVdb {
    let mut r = Reader {
        data,
        pos: 8 + 4 + 8 + 1 + 36,
    };
    let meta_count = r.u32();
    for _ in 0..meta_count {
        let _name = r.string();
        let _type = r.string();
        let size = r.u32() as usize;
        r.take(size);
    }
    let header = data[..r.pos].to_vec();
    let count = r.u32() as usize;
    let mut grids = Vec::with_capacity(count);
    for _ in 0..count {
        let unique_name = r.string();
        let tree_type = r.string();
        let parent = r.string();
        let (start, block, end) = (r.i64() as usize, r.i64() as usize, r.i64() as usize);
        grids.push(PackedGrid {
            unique_name,
            tree_type,
            parent,
            data: data[start..end].to_vec(),
            block_offset: (block - start) as u64,
        });
        r.pos = end;
    }
    UnpackedVdb { header, grids }
}

/// Writes `header` then `grids`, each with a descriptor pointing at its copied bytes.
pub fn pack(header: &[u8], grids: &[PackedGrid]) -> Vec<u8> {
    let mut out = header.to_vec();
    out.extend_from_slice(&(grids.len() as i32).to_le_bytes());
    for grid in grids {
        for text in [&grid.unique_name, &grid.tree_type, &grid.parent] {
            out.extend_from_slice(&(text.len() as u32).to_le_bytes());
            out.extend_from_slice(text.as_bytes());
        }
        let start = (out.len() + 24) as i64;
        let end = start + grid.data.len() as i64;
        for offset in [start, start + grid.block_offset as i64, end] {
            out.extend_from_slice(&offset.to_le_bytes());
        }
        out.extend_from_slice(&grid.data);
    }
    out
}

/// The byte offset of the file-version field.
pub const VERSION_OFFSET: usize = 8;
