//! Buffers and accessors, resolved and bounds-checked by hand: every offset, stride and
//! length from the file is checked against the bytes actually present before it is used.

use std::path::Path;

use gltf::accessor::{DataType, Dimensions};

use super::{Context, GltfError, read_uri};

/// The bytes of every buffer the loader has needed so far (loaded on first use).
pub(super) struct Buffers<'a> {
    doc: &'a gltf::Document,
    blob: Option<&'a [u8]>,
    folder: &'a Path,
    loaded: Vec<Option<Vec<u8>>>,
}

impl<'a> Buffers<'a> {
    pub(super) fn new(doc: &'a gltf::Document, blob: Option<&'a [u8]>, folder: &'a Path) -> Self {
        Self {
            doc,
            blob,
            folder,
            loaded: vec![None; doc.buffers().len()],
        }
    }

    /// The bytes of buffer `index` (exactly `byteLength` of them).
    pub(super) fn get(&mut self, cx: &Context, index: usize, user: &str) -> Result<&[u8], GltfError> {
        let Some(buffer) = self.doc.buffers().nth(index) else {
            return Err(cx.invalid(user, format!("buffer {index} does not exist")));
        };
        if self.loaded.get(index).is_some_and(Option::is_none) {
            let length = buffer.length();
            let mut data = match buffer.source() {
                gltf::buffer::Source::Bin => match self.blob {
                    Some(blob) => blob.to_vec(),
                    None => return Err(cx.invalid(&format!("buffer {index}"), "refers to the GLB binary chunk, which is absent".into())),
                },
                gltf::buffer::Source::Uri(uri) => read_uri(cx, self.folder, uri, &format!("buffer {index}"))?,
            };
            if data.len() < length {
                return Err(cx.invalid(
                    &format!("buffer {index}"),
                    format!("byteLength is {length} but only {} bytes are present", data.len()),
                ));
            }
            data.truncate(length);
            self.loaded[index] = Some(data);
        }
        Ok(self.loaded.get(index).and_then(Option::as_deref).unwrap_or(&[]))
    }

    /// The bytes of buffer view `view`, checked against its buffer.
    pub(super) fn view(&mut self, cx: &Context, view: &gltf::buffer::View, user: &str) -> Result<&[u8], GltfError> {
        let (offset, length) = (view.offset(), view.length());
        let data = self.get(cx, view.buffer().index(), user)?;
        let end = offset.checked_add(length).filter(|&end| end <= data.len());
        match end {
            Some(end) => Ok(&data[offset..end]),
            None => Err(cx.invalid(
                user,
                format!(
                    "buffer view {} (bytes {offset}..+{length}) runs past the end of buffer {} ({} bytes)",
                    view.index(),
                    view.buffer().index(),
                    data.len()
                ),
            )),
        }
    }
}

fn component_size(data_type: DataType) -> usize {
    match data_type {
        DataType::I8 | DataType::U8 => 1,
        DataType::I16 | DataType::U16 => 2,
        DataType::U32 | DataType::F32 => 4,
    }
}

fn component_count(dimensions: Dimensions) -> Option<usize> {
    match dimensions {
        Dimensions::Scalar => Some(1),
        Dimensions::Vec2 => Some(2),
        Dimensions::Vec3 => Some(3),
        Dimensions::Vec4 => Some(4),
        Dimensions::Mat2 | Dimensions::Mat3 | Dimensions::Mat4 => None,
    }
}

/// One component at `bytes[..size]`, as f32 (normalised integers mapped as glTF says).
fn decode_component(bytes: &[u8], data_type: DataType, normalized: bool) -> f32 {
    let byte = |i: usize| bytes.get(i).copied().unwrap_or(0);
    match data_type {
        DataType::F32 => f32::from_le_bytes([byte(0), byte(1), byte(2), byte(3)]),
        DataType::U8 => {
            let v = f32::from(byte(0));
            if normalized { v / 255.0 } else { v }
        }
        DataType::I8 => {
            let v = f32::from(byte(0) as i8);
            if normalized { (v / 127.0).max(-1.0) } else { v }
        }
        DataType::U16 => {
            let v = f32::from(u16::from_le_bytes([byte(0), byte(1)]));
            if normalized { v / 65535.0 } else { v }
        }
        DataType::I16 => {
            let v = f32::from(i16::from_le_bytes([byte(0), byte(1)]));
            if normalized { (v / 32767.0).max(-1.0) } else { v }
        }
        DataType::U32 => {
            let v = u32::from_le_bytes([byte(0), byte(1), byte(2), byte(3)]);
            if normalized {
                (f64::from(v) / f64::from(u32::MAX)) as f32
            } else {
                v as f32
            }
        }
    }
}

#[allow(clippy::too_many_arguments)]
/// Checks that `count` elements of `element_size` bytes at `offset`, `stride` apart, fit
/// in `available` bytes.
fn check_extent(
    cx: &Context,
    user: &str,
    what: &str,
    count: usize,
    offset: usize,
    stride: usize,
    element_size: usize,
    available: usize,
) -> Result<(), GltfError> {
    if count == 0 {
        return Ok(());
    }
    let end = (count - 1)
        .checked_mul(stride)
        .and_then(|x| x.checked_add(offset))
        .and_then(|x| x.checked_add(element_size));
    match end {
        Some(end) if end <= available => Ok(()),
        _ => Err(cx.invalid(
            user,
            format!("{what}: {count} elements of {element_size} bytes, stride {stride}, from byte {offset} need more than the {available} bytes of its buffer view"),
        )),
    }
}

/// What an attribute may hold.
pub(super) struct Expect {
    /// Components per element.
    pub(super) components: usize,
    /// Whether normalised integer components are acceptable (KHR_mesh_quantization style).
    pub(super) allow_integer: bool,
}

/// Reads accessor `accessor` as `count x components` f32 values (sparse substitution
/// applied). `user` says who reads it, for messages (`mesh 0 primitive 1 POSITION`).
pub(super) fn read_floats(
    cx: &Context,
    buffers: &mut Buffers,
    accessor: &gltf::Accessor,
    expect: Expect,
    user: &str,
) -> Result<Vec<f32>, GltfError> {
    let user = format!("{user} (accessor {})", accessor.index());
    let data_type = accessor.data_type();
    let Some(components) = component_count(accessor.dimensions()) else {
        return Err(cx.invalid(
            &user,
            format!(
                "has type {:?}; expected a {}-component vector",
                accessor.dimensions(),
                expect.components
            ),
        ));
    };
    if components != expect.components {
        return Err(cx.invalid(&user, format!("has {components} components; expected {}", expect.components)));
    }
    let integer_ok = expect.allow_integer && accessor.normalized() && data_type != DataType::U32;
    if data_type != DataType::F32 && !integer_ok {
        return Err(cx.invalid(
            &user,
            format!("has component type {data_type:?}; expected FLOAT (or a normalised 8/16-bit integer)"),
        ));
    }
    let count = accessor.count();
    let size = component_size(data_type);
    let element_size = size * components;
    let total = count
        .checked_mul(components)
        .ok_or_else(|| cx.invalid(&user, format!("count {count} is too large")))?;
    let mut values = Vec::new();
    match accessor.view() {
        Some(view) => {
            let stride = view.stride().unwrap_or(element_size);
            if stride < element_size {
                return Err(cx.invalid(
                    &user,
                    format!("byteStride {stride} is smaller than an element ({element_size} bytes)"),
                ));
            }
            let bytes = buffers.view(cx, &view, &user)?;
            check_extent(cx, &user, "data", count, accessor.offset(), stride, element_size, bytes.len())?;
            values
                .try_reserve_exact(total)
                .map_err(|_| cx.invalid(&user, format!("count {count} is too large")))?;
            for element in 0..count {
                let start = accessor.offset() + element * stride;
                for component in 0..components {
                    let at = start + component * size;
                    values.push(decode_component(
                        bytes.get(at..at + size).unwrap_or(&[]),
                        data_type,
                        accessor.normalized(),
                    ));
                }
            }
        }
        None => {
            // No buffer view: zeros (then sparse values), as the glTF spec says; the
            // count is bounded by the sparse data's size or by a sane maximum.
            if accessor.sparse().is_none() {
                return Err(cx.invalid(&user, "has neither a bufferView nor sparse values".into()));
            }
            if total > 1 << 28 {
                return Err(cx.invalid(&user, format!("count {count} is too large for an accessor without data")));
            }
            values = vec![0.0; total];
        }
    }
    if let Some(sparse) = accessor.sparse() {
        apply_sparse(
            cx,
            buffers,
            &sparse,
            &mut values,
            count,
            components,
            data_type,
            accessor.normalized(),
            &user,
        )?;
    }
    Ok(values)
}

#[allow(clippy::too_many_arguments)]
fn apply_sparse(
    cx: &Context,
    buffers: &mut Buffers,
    sparse: &gltf::accessor::sparse::Sparse,
    values: &mut [f32],
    count: usize,
    components: usize,
    data_type: DataType,
    normalized: bool,
    user: &str,
) -> Result<(), GltfError> {
    let n = sparse.count();
    let indices = sparse.indices();
    let index_size = match indices.index_type() {
        gltf::accessor::sparse::IndexType::U8 => 1,
        gltf::accessor::sparse::IndexType::U16 => 2,
        gltf::accessor::sparse::IndexType::U32 => 4,
    };
    let index_bytes = buffers.view(cx, &indices.view(), user)?.to_vec();
    check_extent(
        cx,
        user,
        "sparse indices",
        n,
        indices.offset(),
        index_size,
        index_size,
        index_bytes.len(),
    )?;
    let value_view = sparse.values().view();
    let value_offset = sparse.values().offset();
    let size = component_size(data_type);
    let value_bytes = buffers.view(cx, &value_view, user)?;
    check_extent(
        cx,
        user,
        "sparse values",
        n,
        value_offset,
        size * components,
        size * components,
        value_bytes.len(),
    )?;
    for k in 0..n {
        let at = indices.offset() + k * index_size;
        let b = |i: usize| index_bytes.get(at + i).copied().unwrap_or(0);
        let target = match index_size {
            1 => usize::from(b(0)),
            2 => usize::from(u16::from_le_bytes([b(0), b(1)])),
            _ => u32::from_le_bytes([b(0), b(1), b(2), b(3)]) as usize,
        };
        if target >= count {
            return Err(cx.invalid(
                user,
                format!("sparse index {target} (entry {k}) is out of range; the accessor has {count} elements"),
            ));
        }
        for component in 0..components {
            let at = value_offset + (k * components + component) * size;
            values[target * components + component] =
                decode_component(value_bytes.get(at..at + size).unwrap_or(&[]), data_type, normalized);
        }
    }
    Ok(())
}

/// Reads an index accessor (unsigned 8/16/32-bit scalars), each checked `< vertex_count`.
pub(super) fn read_indices(
    cx: &Context,
    buffers: &mut Buffers,
    accessor: &gltf::Accessor,
    vertex_count: usize,
    user: &str,
) -> Result<Vec<u32>, GltfError> {
    let user = format!("{user} indices (accessor {})", accessor.index());
    let data_type = accessor.data_type();
    if accessor.dimensions() != Dimensions::Scalar || !matches!(data_type, DataType::U8 | DataType::U16 | DataType::U32) {
        return Err(cx.invalid(
            &user,
            format!(
                "is {:?} {data_type:?}; expected SCALAR UNSIGNED_BYTE, UNSIGNED_SHORT or UNSIGNED_INT",
                accessor.dimensions()
            ),
        ));
    }
    if accessor.sparse().is_some() {
        return Err(cx.unsupported(&user, "sparse index accessors are not supported".into()));
    }
    let Some(view) = accessor.view() else {
        return Err(cx.invalid(&user, "has no bufferView".into()));
    };
    let size = component_size(data_type);
    let stride = view.stride().unwrap_or(size);
    let count = accessor.count();
    let bytes = buffers.view(cx, &view, &user)?;
    check_extent(cx, &user, "indices", count, accessor.offset(), stride.max(size), size, bytes.len())?;
    let mut indices = Vec::new();
    indices
        .try_reserve_exact(count)
        .map_err(|_| cx.invalid(&user, format!("count {count} is too large")))?;
    for element in 0..count {
        let at = accessor.offset() + element * stride.max(size);
        let b = |i: usize| bytes.get(at + i).copied().unwrap_or(0);
        let index = match size {
            1 => u32::from(b(0)),
            2 => u32::from(u16::from_le_bytes([b(0), b(1)])),
            _ => u32::from_le_bytes([b(0), b(1), b(2), b(3)]),
        };
        if index as usize >= vertex_count {
            return Err(cx.invalid(
                &user,
                format!("index {index} (element {element}) is out of range; expected < {vertex_count}, the vertex count"),
            ));
        }
        indices.push(index);
    }
    Ok(indices)
}
