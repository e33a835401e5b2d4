//! Grid transforms: every linear map OpenVDB writes, turned into one index-to-world affine
//! matrix in `f64` (column-vector convention: `world = M * [i, j, k, 1]`).

use glam::{DMat4, DVec3, DVec4};

use crate::cursor::Cursor;
use crate::error::VdbError;

/// A grid's index-to-world transform.
#[derive(Clone, Debug, PartialEq)]
pub struct Transform {
    /// The OpenVDB map type name as stored (e.g. `UniformScaleTranslateMap`).
    pub map_type: String,
    /// Index to world, column-vector convention.
    pub index_to_world: DMat4,
}

impl Transform {
    /// Reads a transform: the map type name, then the map's data.
    pub(crate) fn read(cur: &mut Cursor<'_>) -> Result<Transform, VdbError> {
        let start = cur.pos();
        let map_type = cur.string("transform map type")?;
        let index_to_world = match map_type.as_str() {
            "TranslationMap" => {
                let t = DVec3::from_array(cur.vec3d("translation")?);
                DMat4::from_translation(t)
            }
            "ScaleMap" | "UniformScaleMap" => {
                let scale = read_scale_block(cur)?;
                DMat4::from_scale(scale)
            }
            "ScaleTranslateMap" | "UniformScaleTranslateMap" => {
                let t = DVec3::from_array(cur.vec3d("translation")?);
                let scale = read_scale_block(cur)?;
                DMat4::from_translation(t) * DMat4::from_scale(scale)
            }
            "AffineMap" | "UnitaryMap" => {
                // 16 doubles, row-major, in OpenVDB's row-vector convention
                // (world_row = [i j k 1] * M, translation in the last row). Reading them as
                // the columns of a glam matrix is exactly the transpose we need.
                let mut m = [0.0f64; 16];
                for value in &mut m {
                    *value = cur.f64("affine matrix")?;
                }
                DMat4::from_cols_array(&m)
            }
            "NonlinearFrustumMap" => {
                return Err(cur.ctx.unsupported(
                    start,
                    "frustum transforms (NonlinearFrustumMap) are not supported; resample the grid to a linear transform",
                ));
            }
            other => {
                return Err(cur.ctx.unsupported(start, format!("unknown transform map type '{other}'")));
            }
        };
        validate(cur, start, &map_type, &index_to_world)?;
        Ok(Transform { map_type, index_to_world })
    }

    /// The world-space size of one voxel step along each index axis.
    pub fn voxel_size(&self) -> DVec3 {
        let m = &self.index_to_world;
        DVec3::new(
            m.x_axis.truncate().length(),
            m.y_axis.truncate().length(),
            m.z_axis.truncate().length(),
        )
    }
}

/// Reads the five `Vec3d` of a scale map and returns the scale.
fn read_scale_block(cur: &mut Cursor<'_>) -> Result<DVec3, VdbError> {
    let scale = DVec3::from_array(cur.vec3d("scale")?);
    // voxelSize, scaleInverse, invScaleSqr, invTwiceScale: derived values, not needed.
    cur.bytes(4 * 24, "scale map derived values")?;
    Ok(scale)
}

/// Rejects non-finite, singular or projective matrices.
fn validate(cur: &Cursor<'_>, start: usize, map_type: &str, m: &DMat4) -> Result<(), VdbError> {
    let finite = m.to_cols_array().iter().all(|v| v.is_finite());
    let det = m.determinant();
    if !finite || det == 0.0 || !det.is_finite() {
        return Err(cur
            .ctx
            .corrupt(start, format!("{map_type} has a non-finite or singular matrix (determinant {det})")));
    }
    if m.row(3) != DVec4::new(0.0, 0.0, 0.0, 1.0) {
        return Err(cur
            .ctx
            .unsupported(start, format!("{map_type} is projective (last row {:?})", m.row(3))));
    }
    Ok(())
}
