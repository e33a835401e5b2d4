//! The volume hierarchy: a CWBVH over the world-space bounds of oriented boxes (one per
//! volume: an affine image of its index-space bounding box), answering "which boxes does
//! this ray cross, over which parameter intervals".

// `!(a < b)` is deliberate throughout: it is true for NaN, which must be rejected.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use glam::{DMat4, DVec3, UVec2, Vec3A};
use obvhs::{aabb::Aabb, cwbvh::CwBvh};

use crate::traversal::{NodeRay, f32_down, f32_up, intersect_node};

/// A box in its own frame, placed in the world by an affine map.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrientedBox {
    /// Maps world points to the box's frame (for a volume: world -> index space). Must be
    /// affine and invertible; the bottom row is taken as `(0, 0, 0, 1)`.
    pub world_to_box: DMat4,
    /// Lower corner in the box's frame.
    pub lo: DVec3,
    /// Upper corner in the box's frame (`hi >= lo` on every axis).
    pub hi: DVec3,
}

impl OrientedBox {
    /// The parameter interval `(t_in, t_out)` over which `o + t d`, `t` in `[0, t_max]`,
    /// lies inside the box (a slab test in the box's frame, f64), or `None` when it
    /// misses or only touches it (`t_in >= t_out`).
    pub fn interval(&self, o: DVec3, d: DVec3, t_max: f64) -> Option<(f64, f64)> {
        let local_origin = self.world_to_box.transform_point3(o);
        let local_direction = self.world_to_box.transform_vector3(d);
        let mut t_in = 0.0f64;
        let mut t_out = t_max;
        for axis in 0..3 {
            let (origin, direction) = (local_origin[axis], local_direction[axis]);
            let (lo, hi) = (self.lo[axis], self.hi[axis]);
            if direction == 0.0 {
                // Parallel to this slab: inside it for every t, or for none.
                if !(lo <= origin && origin <= hi) {
                    return None;
                }
                continue;
            }
            let (t0, t1) = ((lo - origin) / direction, (hi - origin) / direction);
            let (near, far) = if t0 <= t1 { (t0, t1) } else { (t1, t0) };
            t_in = t_in.max(near);
            t_out = t_out.min(far);
        }
        (t_in < t_out).then_some((t_in, t_out))
    }

    /// The world-space axis-aligned bounds (the eight transformed corners), or `None` if
    /// the box is empty, non-finite or its map is not invertible.
    pub fn world_bounds(&self) -> Option<(DVec3, DVec3)> {
        let valid = self.lo.is_finite() && self.hi.is_finite() && self.lo.cmple(self.hi).all();
        let determinant = self.world_to_box.determinant();
        if !valid || !self.world_to_box.is_finite() || determinant == 0.0 || !determinant.is_finite() {
            return None;
        }
        let box_to_world = self.world_to_box.inverse();
        let mut lo = DVec3::INFINITY;
        let mut hi = DVec3::NEG_INFINITY;
        for corner in 0..8 {
            let local = DVec3::new(
                if corner & 1 == 0 { self.lo.x } else { self.hi.x },
                if corner & 2 == 0 { self.lo.y } else { self.hi.y },
                if corner & 4 == 0 { self.lo.z } else { self.hi.z },
            );
            let world = box_to_world.transform_point3(local);
            lo = lo.min(world);
            hi = hi.max(world);
        }
        (lo.is_finite() && hi.is_finite()).then_some((lo, hi))
    }
}

/// A hierarchy over oriented boxes (volume bounds). Immutable once built; `Send + Sync`.
#[derive(Clone, Debug)]
pub struct VolumeBvh {
    bvh: CwBvh,
    /// Boxes in the hierarchy's leaf order.
    boxes: Vec<OrientedBox>,
    /// For each entry of `boxes`, its index in the caller's `Vec`.
    ids: Vec<u32>,
    len: usize,
}

impl VolumeBvh {
    /// Builds the hierarchy; box ids are indices into `boxes`. Empty, non-finite and
    /// non-invertible boxes are left out (never crossed) but keep their ids. Not
    /// pre-split: each box sits in exactly one leaf, so no interval is reported twice.
    pub fn build(boxes: Vec<OrientedBox>) -> Self {
        let len = boxes.len();
        let mut kept = Vec::with_capacity(len);
        let mut bounds = Vec::with_capacity(len);
        for (id, oriented) in boxes.iter().enumerate() {
            let Ok(id) = u32::try_from(id) else { break };
            let Some((lo, hi)) = oriented.world_bounds() else { continue };
            // Round outwards to f32 and widen by a few ulps for the inverse's rounding.
            let pad = (hi - lo).max_element().max(lo.abs().max(hi.abs()).max_element()) * 1e-9;
            let lo = lo - DVec3::splat(pad);
            let hi = hi + DVec3::splat(pad);
            bounds.push(Aabb::new(
                Vec3A::new(f32_down(lo.x), f32_down(lo.y), f32_down(lo.z)),
                Vec3A::new(f32_up(hi.x), f32_up(hi.y), f32_up(hi.z)),
            ));
            kept.push(id);
        }
        let (bvh, _) = crate::build::build(&bounds);
        let mut ordered = Vec::with_capacity(kept.len());
        let mut ids = Vec::with_capacity(kept.len());
        for &index in &bvh.primitive_indices {
            let id = kept[index as usize];
            ordered.push(boxes[id as usize]);
            ids.push(id);
        }
        Self {
            bvh,
            boxes: ordered,
            ids,
            len,
        }
    }

    /// Number of boxes given to [`Self::build`] (skipped ones included).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether [`Self::build`] was given no boxes.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Replaces `out` with every box that `o + t d`, `t` in `[0, t_max]`, crosses, as
    /// `(box id, t_in, t_out)` sorted by `t_in` (then id); each interval is
    /// [`OrientedBox::interval`], computed in the box's own frame in f64.
    pub fn intervals(&self, o: DVec3, d: DVec3, t_max: f64, out: &mut Vec<(u32, f64, f64)>) {
        out.clear();
        if !o.is_finite() || !d.is_finite() || d == DVec3::ZERO || !(t_max >= 0.0) {
            return;
        }
        let node_ray = NodeRay::new(o, d, 0.0, t_max);
        let mut state = self.bvh.new_traversal(node_ray.direction);
        let mut node;
        obvhs::traverse!(self.bvh, node, state, intersect_node(node, &node_ray, state.oct_inv4), {
            let position = state.primitive_id as usize;
            if let Some((t_in, t_out)) = self.boxes[position].interval(o, d, t_max) {
                out.push((self.ids[position], t_in, t_out));
            }
        });
        out.sort_unstable_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_box_interval() {
        let unit = OrientedBox {
            world_to_box: DMat4::IDENTITY,
            lo: DVec3::ZERO,
            hi: DVec3::ONE,
        };
        let bvh = VolumeBvh::build(vec![unit]);
        let mut out = Vec::new();
        bvh.intervals(DVec3::new(-1.0, 0.5, 0.5), DVec3::X, 10.0, &mut out);
        assert_eq!(out, vec![(0, 1.0, 2.0)]);
        bvh.intervals(DVec3::new(-1.0, 0.5, 0.5), DVec3::X, 1.5, &mut out);
        assert_eq!(out, vec![(0, 1.0, 1.5)]);
        bvh.intervals(DVec3::new(-1.0, 1.5, 0.5), DVec3::X, 10.0, &mut out);
        assert!(out.is_empty());
        bvh.intervals(DVec3::new(0.5, 0.5, 0.5), DVec3::NEG_Z, 10.0, &mut out);
        assert_eq!(out, vec![(0, 0.0, 0.5)]);
    }

    #[test]
    fn degenerate_boxes_are_skipped() {
        let singular = OrientedBox {
            world_to_box: DMat4::ZERO,
            lo: DVec3::ZERO,
            hi: DVec3::ONE,
        };
        let inverted = OrientedBox {
            world_to_box: DMat4::IDENTITY,
            lo: DVec3::ONE,
            hi: DVec3::ZERO,
        };
        let fine = OrientedBox {
            world_to_box: DMat4::IDENTITY,
            lo: DVec3::ZERO,
            hi: DVec3::ONE,
        };
        let bvh = VolumeBvh::build(vec![singular, inverted, fine]);
        let mut out = Vec::new();
        bvh.intervals(DVec3::new(0.5, -1.0, 0.5), DVec3::Y, 10.0, &mut out);
        assert_eq!(out, vec![(2, 1.0, 2.0)]);
        let empty = VolumeBvh::build(Vec::new());
        empty.intervals(DVec3::ZERO, DVec3::Y, 1.0, &mut out);
        assert!(out.is_empty() && empty.is_empty());
    }
}
