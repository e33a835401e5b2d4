//! A small OpenVDB writer for tests: one uncompressed float grid (`Tree_float_5_4_3`,
//! file version 224) from a list of active voxels and tiles (or several float and vec3s
//! grids in one file, [`multi_grid_bytes`]), with a uniform-scale (and
//! optionally translated) linear transform. The adversarial tests build their inputs
//! with it (huge values, voxels at the ends of the `i32` range) instead of checking in
//! binary blobs.
//!
//! The layout is the one OpenVDB writes: the root's tiles then its children (sorted by
//! origin), each upper (32³) internal node with its child and value masks and all 32,768
//! tile values (metadata byte 6, "all values stored"), then its lower (16³) nodes in mask
//! order, each followed by its leaves' value masks (the topology); then, in the same
//! order, each leaf's buffer (mask again, byte 6, 512 values).

use std::collections::BTreeMap;
use std::path::Path;

/// Voxel span of an upper node, a lower node and a leaf.
const UPPER: i64 = 4096;
const LOWER: i64 = 128;
const LEAF: i64 = 8;

/// A tile: a constant region of `level`'s extent (1: 8³ in a lower node, 2: 128³ in an
/// upper node, 3: 4096³ at the root), at its aligned `origin`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VdbTile {
    /// 1, 2 or 3 (see the type docs).
    pub level: u8,
    /// The tile's origin (a multiple of its extent).
    pub origin: [i32; 3],
    /// Its value.
    pub value: f32,
    /// Whether it is active.
    pub active: bool,
}

/// A float grid to write.
#[derive(Clone, Debug)]
pub struct VdbSpec {
    /// The grid name (`density` by default).
    pub name: String,
    /// Active voxels and their values (later duplicates win).
    pub voxels: Vec<([i32; 3], f32)>,
    /// Tiles; a tile must not overlap a voxel or another tile.
    pub tiles: Vec<VdbTile>,
    /// Voxel edge length in metres.
    pub voxel_size: f64,
    /// World position of index (0, 0, 0) (a `UniformScaleTranslateMap` when non-zero).
    pub translation: [f64; 3],
    /// The background value.
    pub background: f32,
}

impl Default for VdbSpec {
    fn default() -> Self {
        VdbSpec {
            name: "density".to_owned(),
            voxels: Vec::new(),
            tiles: Vec::new(),
            voxel_size: 1.0,
            translation: [0.0; 3],
            background: 0.0,
        }
    }
}

/// Origin of the node of span `span` containing `c` (floor to a multiple; exact on the
/// whole `i32` range in `i64`).
fn node_origin(c: [i32; 3], span: i64) -> [i64; 3] {
    c.map(|v| i64::from(v).div_euclid(span) * span)
}

/// Slot of `c` (relative to `origin`) in a node of `1 << log2` children per axis, each
/// `child` voxels wide.
fn slot(c: [i64; 3], origin: [i64; 3], child: i64, log2: u32) -> usize {
    let l = [0, 1, 2].map(|a| ((c[a] - origin[a]) / child) as usize);
    (l[0] << (2 * log2)) | (l[1] << log2) | l[2]
}

#[derive(Default)]
struct Lower {
    /// Leaf slot → (mask, values).
    leaves: BTreeMap<usize, ([u64; 8], Vec<[f32; 3]>)>,
    /// Tile slot → (value, active).
    tiles: BTreeMap<usize, (f32, bool)>,
}

#[derive(Default)]
struct Upper {
    lowers: BTreeMap<usize, Lower>,
    tiles: BTreeMap<usize, (f32, bool)>,
}

fn put_string(out: &mut Vec<u8>, s: &str) {
    out.extend((s.len() as u32).to_le_bytes());
    out.extend(s.as_bytes());
}

fn put_mask(out: &mut Vec<u8>, bits: usize, on: impl Iterator<Item = usize>) {
    let mut words = vec![0u64; bits / 64];
    for n in on {
        words[n >> 6] |= 1 << (n & 63);
    }
    for w in words {
        out.extend(w.to_le_bytes());
    }
}

/// The values of one grid of a multi-grid file ([`multi_grid_bytes`]).
#[derive(Clone, Debug)]
pub enum GridValues {
    /// A float grid's active voxels (`Tree_float_5_4_3`).
    Float(Vec<([i32; 3], f32)>),
    /// A vec3s grid's active voxels (`Tree_vec3s_5_4_3`, class "unknown").
    Vec3(Vec<([i32; 3], [f32; 3])>),
    /// A vec3s grid of class "staggered" (face-centred components, as Blender's velocity).
    Vec3Staggered(Vec<([i32; 3], [f32; 3])>),
}

/// One grid of a multi-grid file: voxels only (no tiles), zero background.
#[derive(Clone, Debug)]
pub struct GridSpec {
    /// The grid name.
    pub name: String,
    /// Its active voxels.
    pub values: GridValues,
    /// Voxel edge length in metres.
    pub voxel_size: f64,
    /// World position of index (0, 0, 0).
    pub translation: [f64; 3],
}

/// Serialises `spec` as an OpenVDB file.
pub fn vdb_bytes(spec: &VdbSpec) -> Vec<u8> {
    let mut f = file_header(1);
    let voxels: Vec<([i32; 3], [f32; 3])> = spec.voxels.iter().map(|&(c, v)| (c, [v; 3])).collect();
    let grid = Grid {
        name: &spec.name,
        class: "fog volume",
        components: 1,
        voxels: &voxels,
        tiles: &spec.tiles,
        voxel_size: spec.voxel_size,
        translation: spec.translation,
        background: spec.background,
    };
    put_grid(&mut f, &grid);
    f
}

/// Serialises several grids (float and vec3s) as one OpenVDB file, in order.
pub fn multi_grid_bytes(grids: &[GridSpec]) -> Vec<u8> {
    let mut f = file_header(grids.len() as i32);
    for g in grids {
        let (components, voxels): (usize, Vec<([i32; 3], [f32; 3])>) = match &g.values {
            GridValues::Float(v) => (1, v.iter().map(|&(c, x)| (c, [x; 3])).collect()),
            GridValues::Vec3(v) | GridValues::Vec3Staggered(v) => (3, v.clone()),
        };
        let grid = Grid {
            name: &g.name,
            class: match &g.values {
                GridValues::Float(_) => "fog volume",
                GridValues::Vec3(_) => "unknown",
                GridValues::Vec3Staggered(_) => "staggered",
            },
            components,
            voxels: &voxels,
            tiles: &[],
            voxel_size: g.voxel_size,
            translation: g.translation,
            background: 0.0,
        };
        put_grid(&mut f, &grid);
    }
    f
}

/// Writes `grids` to `path` (panicking with the path on an I/O error: tests only).
pub fn write_multi_grid_vdb(path: &Path, grids: &[GridSpec]) {
    std::fs::write(path, multi_grid_bytes(grids)).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}

/// The file header, up to the grid count.
fn file_header(grid_count: i32) -> Vec<u8> {
    let mut f = Vec::new();
    f.extend(0x5644_4220_i64.to_le_bytes());
    f.extend(224u32.to_le_bytes());
    f.extend(10u32.to_le_bytes()); // library 10.0
    f.extend(0u32.to_le_bytes());
    f.push(1); // has grid offsets
    f.extend(b"01234567-89ab-cdef-0123-456789abcdef");
    f.extend(0u32.to_le_bytes()); // no file metadata
    f.extend(grid_count.to_le_bytes());
    f
}

/// One grid to write: `components` 1 (float: the first of each triple) or 3 (vec3s).
struct Grid<'a> {
    name: &'a str,
    /// The `class` metadata.
    class: &'a str,
    components: usize,
    voxels: &'a [([i32; 3], [f32; 3])],
    tiles: &'a [VdbTile],
    voxel_size: f64,
    translation: [f64; 3],
    background: f32,
}

/// Appends a grid descriptor and the grid (OpenVDB's layout, see the module docs).
fn put_grid(f: &mut Vec<u8>, spec: &Grid<'_>) {
    let origin_of = |o: [i64; 3]| o.map(|v| v as i32);
    let comp = spec.components;
    let put_value = |f: &mut Vec<u8>, v: &[f32; 3]| v[..comp].iter().for_each(|x| f.extend(x.to_le_bytes()));
    let bg = [spec.background; 3];
    // Group voxels into upper → lower → leaf nodes, and tiles into their parents.
    let mut uppers: BTreeMap<[i64; 3], Upper> = BTreeMap::new();
    let mut root_tiles: Vec<VdbTile> = Vec::new();
    for &(c, value) in spec.voxels {
        let c64 = c.map(i64::from);
        let (uo, lo, fo) = (node_origin(c, UPPER), node_origin(c, LOWER), node_origin(c, LEAF));
        let lower = uppers.entry(uo).or_default().lowers.entry(slot(lo, uo, LOWER, 5)).or_default();
        let leaf = lower.leaves.entry(slot(fo, lo, LEAF, 4)).or_insert_with(|| ([0; 8], vec![bg; 512]));
        let n = slot(c64, fo, 1, 3);
        leaf.0[n >> 6] |= 1 << (n & 63);
        leaf.1[n] = value;
    }
    for tile in spec.tiles {
        let o = tile.origin.map(i64::from);
        match tile.level {
            3 => root_tiles.push(*tile),
            2 => {
                let uo = node_origin(tile.origin, UPPER);
                uppers
                    .entry(uo)
                    .or_default()
                    .tiles
                    .insert(slot(o, uo, LOWER, 5), (tile.value, tile.active));
            }
            _ => {
                let (uo, lo) = (node_origin(tile.origin, UPPER), node_origin(tile.origin, LOWER));
                let lower = uppers.entry(uo).or_default().lowers.entry(slot(lo, uo, LOWER, 5)).or_default();
                lower.tiles.insert(slot(o, lo, LEAF, 4), (tile.value, tile.active));
            }
        }
    }
    root_tiles.sort_by_key(|t| t.origin);

    put_string(f, spec.name);
    put_string(f, if comp == 1 { "Tree_float_5_4_3" } else { "Tree_vec3s_5_4_3" });
    put_string(f, ""); // no instance parent
    let offsets_at = f.len();
    f.extend([0u8; 24]); // grid, block and end positions, patched below
    let grid_pos = f.len() as i64;
    f.extend(0u32.to_le_bytes()); // no compression
    f.extend(1u32.to_le_bytes()); // grid metadata: the class
    put_string(f, "class");
    put_string(f, "string");
    put_string(f, spec.class);
    let v = spec.voxel_size;
    if spec.translation == [0.0; 3] {
        put_string(f, "UniformScaleMap");
    } else {
        put_string(f, "UniformScaleTranslateMap");
        for t in spec.translation {
            f.extend(t.to_le_bytes());
        }
    }
    // scale, voxel size, inverse scale, inverse scale squared, inverse twice scale.
    for x in [v, v, 1.0 / v, 1.0 / (v * v), 0.5 / v] {
        for _ in 0..3 {
            f.extend(x.to_le_bytes());
        }
    }
    f.extend(1i32.to_le_bytes()); // buffer count
    put_value(f, &bg);
    f.extend((root_tiles.len() as u32).to_le_bytes());
    f.extend((uppers.len() as u32).to_le_bytes());
    for tile in &root_tiles {
        for c in tile.origin {
            f.extend(c.to_le_bytes());
        }
        put_value(f, &[tile.value; 3]);
        f.push(u8::from(tile.active));
    }
    let mut leaf_buffers: Vec<&([u64; 8], Vec<[f32; 3]>)> = Vec::new();
    for (uo, upper) in &uppers {
        for c in origin_of(*uo) {
            f.extend(c.to_le_bytes());
        }
        put_mask(f, 32768, upper.lowers.keys().copied());
        put_mask(f, 32768, upper.tiles.iter().filter(|(_, t)| t.1).map(|(n, _)| *n));
        f.push(6); // all values stored
        let mut values = vec![bg; 32768];
        for (&n, &(value, _)) in &upper.tiles {
            values[n] = [value; 3];
        }
        values.iter().for_each(|x| put_value(f, x));
        for lower in upper.lowers.values() {
            put_mask(f, 4096, lower.leaves.keys().copied());
            put_mask(f, 4096, lower.tiles.iter().filter(|(_, t)| t.1).map(|(n, _)| *n));
            f.push(6);
            let mut values = vec![bg; 4096];
            for (&n, &(value, _)) in &lower.tiles {
                values[n] = [value; 3];
            }
            values.iter().for_each(|x| put_value(f, x));
            for leaf in lower.leaves.values() {
                leaf.0.iter().for_each(|w| f.extend(w.to_le_bytes()));
                leaf_buffers.push(leaf);
            }
        }
    }
    let block_pos = f.len() as i64;
    for (mask, values) in leaf_buffers {
        mask.iter().for_each(|w| f.extend(w.to_le_bytes()));
        f.push(6);
        values.iter().for_each(|x| put_value(f, x));
    }
    let end_pos = f.len() as i64;
    f[offsets_at..offsets_at + 8].copy_from_slice(&grid_pos.to_le_bytes());
    f[offsets_at + 8..offsets_at + 16].copy_from_slice(&block_pos.to_le_bytes());
    f[offsets_at + 16..offsets_at + 24].copy_from_slice(&end_pos.to_le_bytes());
}

/// Writes `spec` to `path` (panicking with the path on an I/O error: tests only).
pub fn write_vdb(path: &Path, spec: &VdbSpec) {
    std::fs::write(path, vdb_bytes(spec)).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}

/// The active voxels of a ball of `radius` voxels centred on `centre`, with density
/// falling linearly from `peak` at the centre to 0 at the surface (a smooth test cloud).
pub fn ball_voxels(centre: [i32; 3], radius: i32, peak: f32) -> Vec<([i32; 3], f32)> {
    let mut out = Vec::new();
    let r = f64::from(radius);
    for x in -radius..=radius {
        for y in -radius..=radius {
            for z in -radius..=radius {
                let d = f64::from(x * x + y * y + z * z).sqrt();
                if d < r {
                    let value = peak * (1.0 - d / r) as f32;
                    out.push(([centre[0] + x, centre[1] + y, centre[2] + z], value));
                }
            }
        }
    }
    out
}
