//! `brume.read_grid`: one VDB grid, as a dense numpy box or a sparse list of active voxels.

use std::path::PathBuf;

use brume_vdb::{GridValue, IVec3, SparseGrid, VdbFile};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use crate::{BrumeError, brume_err};

/// Most bytes `Grid.dense` allocates unless `max_bytes` says more (1 GiB).
const DENSE_MAX_BYTES: u64 = 1 << 30;

/// A grid value's components, for numpy.
trait Components: GridValue {
    fn push_to(self, out: &mut Vec<f32>);
    fn to_py<'py>(self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>>;
}

impl Components for f32 {
    fn push_to(self, out: &mut Vec<f32>) {
        out.push(self);
    }
    fn to_py<'py>(self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        use pyo3::IntoPyObjectExt;
        self.into_bound_py_any(py)
    }
}

impl Components for [f32; 3] {
    fn push_to(self, out: &mut Vec<f32>) {
        out.extend_from_slice(&self);
    }
    fn to_py<'py>(self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        Ok(PyTuple::new(py, self)?.into_any())
    }
}

/// A decoded VDB grid (float, half or double as float32; vec3s or vec3d as 3 x float32).
#[pyclass(frozen, module = "brume")]
pub struct Grid {
    file: PathBuf,
    grid: brume_vdb::Grid,
}

/// Reads grid `name` of the VDB file at `path`.
#[pyfunction]
pub fn read_grid(py: Python<'_>, path: PathBuf, name: String) -> PyResult<Grid> {
    let grid = py
        .detach(|| VdbFile::open(&path).and_then(|file| file.read_grid(&name)))
        .map_err(|e| brume_err(&e))?;
    Ok(Grid { file: path, grid })
}

/// Calls `$body` with the grid as a `&SparseGrid<T>` of either value type.
macro_rules! with_grid {
    ($self:expr, $g:ident => $body:expr) => {
        match &$self.grid {
            brume_vdb::Grid::Float($g) => $body,
            brume_vdb::Grid::Vec3($g) => $body,
        }
    };
}

fn dense_box<'py, T: Components>(
    py: Python<'py>,
    grid: &SparseGrid<T>,
    lo: IVec3,
    hi: IVec3,
    max_bytes: u64,
) -> PyResult<Bound<'py, PyAny>> {
    let extent = |a: i32, b: i32| u64::try_from(i64::from(b) - i64::from(a) + 1).unwrap_or(0);
    let (nx, ny, nz) = (extent(lo.x, hi.x), extent(lo.y, hi.y), extent(lo.z, hi.z));
    let values = nx
        .checked_mul(ny)
        .and_then(|n| n.checked_mul(nz))
        .and_then(|n| n.checked_mul(T::COMPONENTS as u64));
    let bytes = values.and_then(|n| n.checked_mul(4));
    match bytes {
        Some(b) if b <= max_bytes => {}
        _ => {
            return Err(BrumeError::new_err(format!(
                "grid '{}': the dense box [{}, {}, {}]..[{}, {}, {}] ({nx} x {ny} x {nz} voxels) takes more than max_bytes = {max_bytes} bytes: pass a smaller bbox or a larger max_bytes",
                grid.name(),
                lo.x,
                lo.y,
                lo.z,
                hi.x,
                hi.y,
                hi.z
            )));
        }
    }
    let mut out = Vec::with_capacity(values.unwrap_or(0) as usize);
    py.detach(|| {
        if nx > 0 && ny > 0 && nz > 0 {
            for i in lo.x..=hi.x {
                for j in lo.y..=hi.y {
                    for k in lo.z..=hi.z {
                        grid.value(IVec3::new(i, j, k)).push_to(&mut out);
                    }
                }
            }
        }
    });
    let shape = [nx as usize, ny as usize, nz as usize];
    let array = PyArray1::from_vec(py, out);
    Ok(if T::COMPONENTS == 1 {
        array.reshape(shape)?.into_any()
    } else {
        array.reshape([shape[0], shape[1], shape[2], T::COMPONENTS])?.into_any()
    })
}

fn sparse<'py, T: Components>(py: Python<'py>, grid: &SparseGrid<T>) -> PyResult<Bound<'py, PyTuple>> {
    let (ijk, values) = py.detach(|| {
        let mut ijk: Vec<i32> = Vec::new();
        let mut values: Vec<f32> = Vec::new();
        for (p, v) in grid.active_leaf_voxels() {
            ijk.extend_from_slice(&p.to_array());
            v.push_to(&mut values);
        }
        (ijk, values)
    });
    let n = ijk.len() / 3;
    let ijk = PyArray1::from_vec(py, ijk).reshape([n, 3])?.into_any();
    let values = PyArray1::from_vec(py, values);
    let values = if T::COMPONENTS == 1 {
        values.into_any()
    } else {
        values.reshape([n, T::COMPONENTS])?.into_any()
    };
    PyTuple::new(py, [ijk, values])
}

#[pymethods]
impl Grid {
    /// The grid's name.
    #[getter]
    fn name(&self) -> &str {
        self.grid.name()
    }

    /// The VDB file it was read from.
    #[getter]
    fn file(&self) -> PathBuf {
        self.file.clone()
    }

    /// `float` or `vec3` (the decoded value type).
    #[getter]
    fn value_type(&self) -> &'static str {
        match &self.grid {
            brume_vdb::Grid::Float(_) => "float",
            brume_vdb::Grid::Vec3(_) => "vec3",
        }
    }

    /// The OpenVDB class (`fog volume`, `level set`, ...).
    #[getter]
    fn grid_class(&self) -> String {
        with_grid!(self, g => g.class().as_str().to_owned())
    }

    /// The background value (a float, or a 3-tuple for a vec3 grid).
    #[getter]
    fn background<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        with_grid!(self, g => g.background().to_py(py))
    }

    /// Active voxels, tiles counted by their extent (as `brume info`).
    #[getter]
    fn active_voxels(&self) -> u64 {
        with_grid!(self, g => g.active_voxel_count())
    }

    /// Inclusive index bounds of the active voxels, `((i0, j0, k0), (i1, j1, k1))`, or None.
    #[getter]
    fn index_bbox(&self) -> Option<([i32; 3], [i32; 3])> {
        with_grid!(self, g => g.active_index_bbox().map(|(lo, hi)| (lo.to_array(), hi.to_array())))
    }

    /// World size of a voxel step per index axis.
    #[getter]
    fn voxel_size(&self) -> [f64; 3] {
        with_grid!(self, g => g.voxel_size().to_array())
    }

    /// Index to world as 4 rows of 4 (column vectors: `world = M @ [i, j, k, 1]`).
    #[getter]
    fn index_to_world(&self) -> [[f64; 4]; 4] {
        let m = with_grid!(self, g => g.index_to_world());
        [m.row(0), m.row(1), m.row(2), m.row(3)].map(|r| r.to_array())
    }

    /// The values in the inclusive index box `bbox = ((i0, j0, k0), (i1, j1, k1))` (default:
    /// the active bounds) as a float32 array indexed `[i - i0, j - j0, k - k0]` (a fourth
    /// axis of 3 for a vec3 grid); inactive voxels hold their stored value or the background.
    /// A box over `max_bytes` is refused before anything is allocated.
    #[pyo3(signature = (bbox = None, *, max_bytes = DENSE_MAX_BYTES))]
    fn dense<'py>(&self, py: Python<'py>, bbox: Option<([i32; 3], [i32; 3])>, max_bytes: u64) -> PyResult<Bound<'py, PyAny>> {
        let bounds = match bbox {
            Some((lo, hi)) => {
                let (lo, hi) = (IVec3::from_array(lo), IVec3::from_array(hi));
                if lo.cmpgt(hi).any() {
                    return Err(PyValueError::new_err(format!(
                        "bbox {:?}..{:?}: each lower bound must be at most its upper bound",
                        lo.to_array(),
                        hi.to_array()
                    )));
                }
                Some((lo, hi))
            }
            None => with_grid!(self, g => g.active_index_bbox()),
        };
        // An empty grid: an empty box.
        let (lo, hi) = bounds.unwrap_or((IVec3::ZERO, IVec3::splat(-1)));
        with_grid!(self, g => dense_box(py, g, lo, hi, max_bytes))
    }

    /// The active leaf voxels as two arrays: `ijk` (N x 3 int32) and their values (N
    /// float32, or N x 3 for a vec3 grid), leaf by leaf. Active tiles are not expanded
    /// (`brume info` counts them as `tile_count`; `dense` includes them).
    fn sparse<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        with_grid!(self, g => sparse(py, g))
    }

    /// An iterator of `((i, j, k), value)` over the active leaf voxels (as `sparse`).
    fn voxels(slf: Bound<'_, Self>) -> VoxelIter {
        VoxelIter {
            grid: slf.unbind(),
            next: 0,
            items: None,
        }
    }

    fn __iter__(slf: Bound<'_, Self>) -> VoxelIter {
        Self::voxels(slf)
    }

    fn __repr__(&self) -> String {
        format!(
            "<brume.Grid '{}' ({}) of {}: {} active voxels>",
            self.grid.name(),
            self.value_type(),
            self.file.display(),
            self.active_voxels()
        )
    }
}

/// The values of one leaf voxel list, taken lazily leaf by leaf would need a borrow of the
/// grid across Python calls; the positions are gathered once, on the first `next`.
#[pyclass(module = "brume")]
pub struct VoxelIter {
    grid: Py<Grid>,
    next: usize,
    items: Option<Vec<([i32; 3], [f32; 3])>>,
}

#[pymethods]
impl VoxelIter {
    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__<'py>(&mut self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyTuple>>> {
        let grid = self.grid.get();
        let items = self.items.get_or_insert_with(|| match &grid.grid {
            brume_vdb::Grid::Float(g) => g.active_leaf_voxels().map(|(p, v)| (p.to_array(), [v, 0.0, 0.0])).collect(),
            brume_vdb::Grid::Vec3(g) => g.active_leaf_voxels().map(|(p, v)| (p.to_array(), v)).collect(),
        });
        let Some((ijk, v)) = items.get(self.next) else { return Ok(None) };
        self.next += 1;
        let value = match &grid.grid {
            brume_vdb::Grid::Float(_) => v[0].to_py(py)?,
            brume_vdb::Grid::Vec3(_) => v.to_py(py)?,
        };
        Ok(Some(PyTuple::new(py, [PyTuple::new(py, ijk)?.into_any(), value])?))
    }
}
