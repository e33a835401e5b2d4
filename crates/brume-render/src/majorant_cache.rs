//! Instancing (issue 17): media whose majorant grids would be built from the same inputs
//! share one ([`MajorantGrid`]'s cells are an `Arc`), so a scene of 1,000 instances of one
//! cloud builds and holds one majorant (and minorant) grid.
//!
//! The key is every input of [`MajorantGrid::build_dilated`], bit for bit: the density
//! grid (by identity: the decoded grid the scene shares), the scalar extinction scale
//! (`density_scale` times the largest channel of `extinction_color`, or the principled
//! shader's), the index-space bounds and the motion-blur dilation, the emission floor and,
//! when that floor is positive, everything the floor's test reads (the emission grid by
//! identity, the density-to-emission map and the emission model). Nothing else feeds the
//! build, so a shared grid is the grid each medium would have built: images are the same
//! bit for bit with and without sharing. The world transform is not in the key: the cells
//! live in the density grid's index space (an emitting medium's floor and emission bounds
//! do depend on it, through the voxel size and the density-to-emission map, and are keyed
//! as computed).

use std::collections::HashMap;
use std::sync::Arc;

use brume_vdb::FloatGrid;
use glam::{DMat4, I64Vec3};

use crate::majorant::MajorantGrid;

/// Every input of one majorant build (see the module docs), as bits.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub(crate) struct MajorantKey {
    /// The density grid's address (kept alive by the cache, so never reused).
    density: usize,
    density_scale: u32,
    lo: [i64; 3],
    hi: [i64; 3],
    dilation: [i64; 3],
    floor: u32,
    /// What the floor's test reads (empty when the floor is 0: the test is never asked).
    floor_inputs: Vec<u64>,
}

impl MajorantKey {
    pub(crate) fn new(density: &Arc<FloatGrid>, density_scale: f32, lo: I64Vec3, hi: I64Vec3, dilation: I64Vec3, floor: f32) -> Self {
        MajorantKey {
            density: Arc::as_ptr(density) as usize,
            density_scale: density_scale.to_bits(),
            lo: lo.to_array(),
            hi: hi.to_array(),
            dilation: dilation.to_array(),
            floor: floor.to_bits(),
            floor_inputs: Vec::new(),
        }
    }

    /// Adds what the floor's test reads: a grid by identity, a map and numbers as bits.
    pub(crate) fn floor_input_grid(&mut self, grid: &Arc<FloatGrid>) {
        self.floor_inputs.push(Arc::as_ptr(grid) as usize as u64);
    }

    pub(crate) fn floor_input_map(&mut self, m: &DMat4) {
        self.floor_inputs.extend(m.to_cols_array().map(f64::to_bits));
    }

    pub(crate) fn floor_input_f32(&mut self, values: &[f32]) {
        self.floor_inputs.extend(values.iter().map(|v| u64::from(v.to_bits())));
    }
}

/// The majorant grids of one scene build, each distinct one built once.
#[derive(Debug, Default)]
pub struct MajorantCache {
    grids: HashMap<MajorantKey, MajorantGrid>,
    /// The grids whose addresses are in the keys, kept alive so that no address is reused
    /// by another grid while the cache lives.
    keep: Vec<Arc<FloatGrid>>,
    built: usize,
    shared: usize,
    bytes: usize,
}

impl MajorantCache {
    /// An empty cache.
    pub fn new() -> Self {
        Self::default()
    }

    /// The grid for `key`, built by `build` the first time (`keep`: the grids the key names
    /// by address).
    pub(crate) fn get_or_build(
        &mut self,
        key: MajorantKey,
        keep: &[&Arc<FloatGrid>],
        build: impl FnOnce() -> MajorantGrid,
    ) -> MajorantGrid {
        if let Some(grid) = self.grids.get(&key) {
            self.shared += 1;
            return grid.clone();
        }
        let grid = build();
        self.built += 1;
        self.bytes += grid.memory_bytes();
        self.keep.extend(keep.iter().map(|g| Arc::clone(*g)));
        self.grids.insert(key, grid.clone());
        grid
    }

    /// Majorant grids built (distinct inputs).
    pub fn built(&self) -> usize {
        self.built
    }

    /// Media that were handed an already built grid.
    pub fn shared(&self) -> usize {
        self.shared
    }

    /// Heap bytes of the distinct majorant grids' cells (majorants and minorants), each once.
    pub fn bytes(&self) -> usize {
        self.bytes
    }
}
