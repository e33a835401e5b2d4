//! File and grid metadata (OpenVDB `MetaMap`s).
//!
//! Each entry is a name, a type name, a `u32` byte size and the raw value. Known types are
//! decoded; unknown ones (Houdini's, Blender's, `__delayedload`, ...) are kept as raw bytes:
//! metadata is never a reason to refuse a file.

use serde::Serialize;

use crate::cursor::{Cursor, le_f32, le_f64, le_i32};
use crate::error::VdbError;

/// One metadata value.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum MetaValue {
    /// `bool`.
    Bool(bool),
    /// `int32`.
    Int32(i32),
    /// `int64`.
    Int64(i64),
    /// `float`.
    Float(f32),
    /// `double`.
    Double(f64),
    /// `string`.
    String(String),
    /// `vec3i`.
    Vec3i([i32; 3]),
    /// `vec3s`.
    Vec3s([f32; 3]),
    /// `vec3d`.
    Vec3d([f64; 3]),
    /// `mat4s` (16 values as stored, row-major).
    Mat4s(Vec<f32>),
    /// `mat4d` (16 values as stored, row-major).
    Mat4d(Vec<f64>),
    /// A type this reader does not decode, or a known type with an unexpected size.
    Raw {
        /// The type name from the file.
        type_name: String,
        /// The value bytes.
        bytes: Vec<u8>,
    },
}

/// An ordered list of named metadata values, as stored.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MetaMap {
    /// The entries in file order.
    pub entries: Vec<(String, MetaValue)>,
}

impl MetaMap {
    /// The value named `name`, if present.
    pub fn get(&self, name: &str) -> Option<&MetaValue> {
        self.entries.iter().find(|(key, _)| key == name).map(|(_, value)| value)
    }

    /// The string value named `name`, if present and a string.
    pub fn get_str(&self, name: &str) -> Option<&str> {
        match self.get(name) {
            Some(MetaValue::String(text)) => Some(text),
            _ => None,
        }
    }

    /// Reads a `MetaMap`: `u32` count, then the entries.
    pub(crate) fn read(cur: &mut Cursor<'_>) -> Result<MetaMap, VdbError> {
        let start = cur.pos();
        let count = cur.u32("metadata entry count")? as usize;
        // Each entry takes at least 12 bytes (two empty strings and a size).
        if count.saturating_mul(12) > cur.remaining() {
            return Err(cur.ctx.corrupt(
                start,
                format!("metadata count {count} cannot fit in the {} bytes left", cur.remaining()),
            ));
        }
        let mut entries = Vec::with_capacity(count);
        for _ in 0..count {
            let name = cur.string("metadata name")?;
            let type_name = cur.string("metadata type name")?;
            let size_at = cur.pos();
            let size = cur.u32("metadata value size")? as usize;
            if size > cur.remaining() {
                return Err(cur
                    .ctx
                    .truncated(size_at, &format!("metadata '{name}' value ({type_name})"), size, cur.remaining()));
            }
            let bytes = cur.bytes(size, "metadata value")?;
            entries.push((name, decode_value(&type_name, bytes)));
        }
        Ok(MetaMap { entries })
    }
}

/// Decodes one value by its type name; unknown types or odd sizes stay raw.
fn decode_value(type_name: &str, bytes: &[u8]) -> MetaValue {
    let n = bytes.len();
    match (type_name, n) {
        ("bool", 1) => MetaValue::Bool(bytes.first().is_some_and(|b| *b != 0)),
        ("int32", 4) => MetaValue::Int32(le_i32(bytes, 0)),
        ("int64", 8) => {
            let mut a = [0u8; 8];
            a.copy_from_slice(bytes);
            MetaValue::Int64(i64::from_le_bytes(a))
        }
        ("float", 4) => MetaValue::Float(le_f32(bytes, 0)),
        ("double", 8) => MetaValue::Double(le_f64(bytes, 0)),
        ("string", _) => MetaValue::String(String::from_utf8_lossy(bytes).into_owned()),
        ("vec3i", 12) => MetaValue::Vec3i([le_i32(bytes, 0), le_i32(bytes, 4), le_i32(bytes, 8)]),
        ("vec3s", 12) => MetaValue::Vec3s([le_f32(bytes, 0), le_f32(bytes, 4), le_f32(bytes, 8)]),
        ("vec3d", 24) => MetaValue::Vec3d([le_f64(bytes, 0), le_f64(bytes, 8), le_f64(bytes, 16)]),
        ("mat4s", 64) => MetaValue::Mat4s((0..16).map(|i| le_f32(bytes, 4 * i)).collect()),
        ("mat4d", 128) => MetaValue::Mat4d((0..16).map(|i| le_f64(bytes, 8 * i)).collect()),
        _ => MetaValue::Raw {
            type_name: type_name.to_owned(),
            bytes: bytes.to_vec(),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cursor::Ctx;
    use std::path::Path;

    fn entry(name: &str, ty: &str, value: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        for text in [name, ty] {
            out.extend_from_slice(&(text.len() as u32).to_le_bytes());
            out.extend_from_slice(text.as_bytes());
        }
        out.extend_from_slice(&(value.len() as u32).to_le_bytes());
        out.extend_from_slice(value);
        out
    }

    #[test]
    fn known_and_unknown_types() {
        let mut data = 3u32.to_le_bytes().to_vec();
        data.extend(entry("a", "int32", &7i32.to_le_bytes()));
        data.extend(entry("b", "__weird", &[1, 2, 3]));
        data.extend(entry("c", "string", b"fog volume"));
        let mut cur = Cursor::new(&data, 0, Ctx::file(Path::new("t.vdb")));
        let map = MetaMap::read(&mut cur).expect("valid metadata");
        assert_eq!(map.get("a"), Some(&MetaValue::Int32(7)));
        assert!(matches!(map.get("b"), Some(MetaValue::Raw { .. })));
        assert_eq!(map.get_str("c"), Some("fog volume"));
    }

    #[test]
    fn hostile_count_is_an_error() {
        let data = u32::MAX.to_le_bytes();
        let mut cur = Cursor::new(&data, 0, Ctx::file(Path::new("t.vdb")));
        assert!(MetaMap::read(&mut cur).is_err());
    }
}
