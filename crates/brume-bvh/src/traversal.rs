//! The conservative node test shared by both hierarchies, and f64 -> f32 rounding helpers.
//!
//! obvhs's own child test (`CwBvhNode::intersect_ray`) starts every child interval at
//! t = 1e-4 instead of the ray's `tmin` and is not conservative under rounding, so a ray
//! starting closer than 0.1 mm to a surface, or grazing a child box at a corner, can skip a
//! leaf it crosses. This test widens every slab by a bound on its own floating-point error
//! instead (Ize, "Robust BVH Ray Traversal", JCGT 2013, adapted to quantised nodes), so it
//! never culls a box the exact ray touches; the exact answer is left to the leaf tests.

use glam::{DVec3, Vec3A};
use obvhs::cwbvh::node::CwBvhNode;

/// Relative error bound of one slab distance, `(p + q e - o) / d` evaluated in f32 as
/// `q (e / d) + (p - o) / d`: rounding of the origin and direction to f32, of `p - o`, of
/// the reciprocal, of both products and of the sum, plus obvhs's quantisation, which can
/// be one half-ulp short of conservative. Seven half-ulps (2^-24 each) are below 2^-21;
/// 2^-20 leaves a factor two of margin.
const SLAB_ERROR: f32 = 1.0 / (1 << 20) as f32;

/// Direction components smaller than this (in f32) are replaced by it, with the sign the
/// octant test sees, so slab distances stay finite and a per-axis error bound exists. The
/// perturbed ray drifts by `1e-30 t`, far below any slab widening.
const MIN_DIRECTION: f32 = 1e-30;

/// The largest f32 not above `x` (`-inf` below the f32 range).
pub(crate) fn f32_down(x: f64) -> f32 {
    let y = x as f32;
    if f64::from(y) > x { next_toward_neg_inf(y) } else { y }
}

/// The smallest f32 not below `x` (`inf` above the f32 range).
pub(crate) fn f32_up(x: f64) -> f32 {
    let y = x as f32;
    if f64::from(y) < x { -next_toward_neg_inf(-y) } else { y }
}

fn next_toward_neg_inf(y: f32) -> f32 {
    if y.is_nan() || y == f32::NEG_INFINITY {
        return y;
    }
    if y == 0.0 {
        return -f32::from_bits(1);
    }
    let bits = y.to_bits();
    if y > 0.0 {
        f32::from_bits(bits - 1)
    } else {
        f32::from_bits(bits + 1)
    }
}

/// A ray prepared for the f32 node tests.
#[derive(Clone, Copy, Debug)]
pub(crate) struct NodeRay {
    origin: Vec3A,
    /// The direction handed to obvhs for the child order (octant); no zero components.
    pub(crate) direction: Vec3A,
    inv_direction: Vec3A,
    /// The slab widening per unit of coordinate magnitude: `SLAB_ERROR |1 / d|`.
    pad_scale: Vec3A,
    /// The origin's share of the widening: `SLAB_ERROR |o| |1 / d|`.
    pad_origin: Vec3A,
    negative: [bool; 3],
    t_min: f32,
    /// Upper end of the parameter range; closest-hit traversal lowers it.
    pub(crate) t_max: f32,
}

impl NodeRay {
    /// Prepares `o + t d`, `t` in `[t_min, t_max]`, rounding the range outwards.
    #[inline]
    pub(crate) fn new(o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> Self {
        let mut direction = [0.0f32; 3];
        let mut negative = [false; 3];
        for axis in 0..3 {
            let mut component = d[axis] as f32;
            if component.abs() < MIN_DIRECTION {
                // -0.0 counts as positive in obvhs's octant test; keep the same sign here.
                component = if component < 0.0 { -MIN_DIRECTION } else { MIN_DIRECTION };
            }
            direction[axis] = component;
            negative[axis] = component < 0.0;
        }
        let direction = Vec3A::from(direction);
        let inv_direction = direction.recip();
        let origin = Vec3A::new(o.x as f32, o.y as f32, o.z as f32);
        let pad_scale = SLAB_ERROR * inv_direction.abs();
        Self {
            origin,
            direction,
            inv_direction,
            pad_scale,
            pad_origin: origin.abs() * pad_scale,
            negative,
            t_min: f32_down(t_min),
            t_max: f32_up(t_max),
        }
    }

    /// Lowers the upper end of the range to (an f32 not below) `t`.
    pub(crate) fn shorten(&mut self, t: f64) {
        self.t_max = self.t_max.min(f32_up(t));
    }
}

/// `max(a, b)` as `maxps` computes it: `b` when either is NaN. Chains of these that end
/// in a non-NaN operand (the ray's `t_min`) skip NaN slabs, which only widens the interval.
#[inline(always)]
fn max_or_second(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}

/// `min(a, b)` as `minps` computes it: `b` when either is NaN.
#[inline(always)]
fn min_or_second(a: f32, b: f32) -> f32 {
    if a < b { a } else { b }
}

/// obvhs's child hit mask for `node`: a bit for every child box the ray may cross within
/// its range. Conservative: every child the exact ray touches is reported.
#[inline(always)]
pub(crate) fn intersect_node(node: &CwBvhNode, ray: &NodeRay, oct_inv4: u32) -> u32 {
    let (t_in, t_out) = child_intervals(node, ray);
    let (child_bits8, bit_index8) = node.get_child_and_index_bits(oct_inv4);
    let (child_bits, bit_index) = (child_bits8.to_le_bytes(), bit_index8.to_le_bytes());
    let mut lanes = [0u32; 8];
    for child in 0..8 {
        let bits = u32::from(child_bits[child]) << (u32::from(bit_index[child]) & 31);
        lanes[child] = if t_in[child] <= t_out[child] { bits } else { 0 };
    }
    lanes.iter().fold(0, |mask, &lane| mask | lane)
}

/// The children of `node` the ray may cross, by slot (bit `s` for child slot `s`; empty
/// slots never), and each child's entry distance (a lower bound of the exact one, never
/// below the ray's `t_min`). Conservative like [`intersect_node`], from the same intervals.
#[inline(always)]
pub(crate) fn intersect_node_slots(node: &CwBvhNode, ray: &NodeRay) -> (u32, [f32; 8]) {
    let (t_in, t_out) = child_intervals(node, ray);
    // One byte per child, 1 where its interval is not empty: a vector compare, packed to
    // bytes. (A fold of `if occupied && t_in <= t_out { 1 << child }` over the lanes was
    // 52 instructions per node, 14% of all the queries' instructions, by callgrind.)
    let crossed = (0..8).fold(0u32, |mask, child| mask | (u32::from(t_in[child] <= t_out[child]) << child));
    // Empty slots have a zero meta byte. 1 in every byte whose meta byte is not zero: bit
    // 7 of `(b & 0x7f) + 0x7f | b` is set exactly when `b != 0`, and no byte carries into
    // the next. Then bit `b` of the mask from the low bit of byte `b`: the product gathers
    // bit 8 b at bit 56 + b, with no carries between the partial products.
    let meta = u64::from_le_bytes(node.child_meta);
    const LOW7: u64 = 0x7f7f_7f7f_7f7f_7f7f;
    let occupied = ((((meta & LOW7) + LOW7) | meta) >> 7) & 0x0101_0101_0101_0101;
    let occupied = (occupied.wrapping_mul(0x0102_0408_1020_4080) >> 56) as u32;
    (crossed & occupied, t_in)
}

/// Entry and exit distances of the ray through each of the eight child boxes of `node`,
/// widened by their rounding error and clipped to the ray's range (`t_in > t_out`: missed).
///
/// Written lane-wise over the eight children (arrays, no early exits) so that it compiles
/// to 8-wide vector code: u8 -> f32 conversions, products, sums, `maxps`/`minps`.
#[inline(always)]
fn child_intervals(node: &CwBvhNode, ray: &NodeRay) -> ([f32; 8], [f32; 8]) {
    let extent = node.compute_extent();
    let corner = Vec3A::from(node.p);
    // Per axis: t = q * scale + offset, with the offset widened by the error bound
    // (lowered for entries, raised for exits). The bound is that of the slab distance
    // `(p + q e - o) / d`: SLAB_ERROR (|p| + 255 e + |o|) / |d|.
    let base = (corner - ray.origin) * ray.inv_direction;
    let pad = ray.pad_scale * (corner.abs() + 255.0 * extent) + ray.pad_origin;
    let scale = extent * ray.inv_direction;
    let offset_in = base - pad;
    let offset_out = base + pad;
    let pick = |negative: bool, min: &[u8; 8], max: &[u8; 8]| if negative { (*max, *min) } else { (*min, *max) };
    let (in_x, out_x) = pick(ray.negative[0], &node.child_min_x, &node.child_max_x);
    let (in_y, out_y) = pick(ray.negative[1], &node.child_min_y, &node.child_max_y);
    let (in_z, out_z) = pick(ray.negative[2], &node.child_min_z, &node.child_max_z);

    let mut t_in = [0f32; 8];
    let mut t_out = [0f32; 8];
    for child in 0..8 {
        // An overflowing slab (0 * inf, inf - inf) is NaN: the chains end in the ray's own
        // range, so NaN slabs drop out and the interval only grows.
        t_in[child] = max_or_second(
            max_or_second(
                max_or_second(
                    f32::from(in_x[child]) * scale.x + offset_in.x,
                    f32::from(in_y[child]) * scale.y + offset_in.y,
                ),
                f32::from(in_z[child]) * scale.z + offset_in.z,
            ),
            ray.t_min,
        );
        t_out[child] = min_or_second(
            min_or_second(
                min_or_second(
                    f32::from(out_x[child]) * scale.x + offset_out.x,
                    f32::from(out_y[child]) * scale.y + offset_out.y,
                ),
                f32::from(out_z[child]) * scale.z + offset_out.z,
            ),
            ray.t_max,
        );
    }
    (t_in, t_out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use obvhs::aabb::Aabb;

    /// The byte tricks of `intersect_node_slots`: occupied bytes for every byte value, in
    /// every position, and the product that gathers the low bits of eight bytes, on every
    /// pattern.
    #[test]
    fn slot_mask_bit_tricks() {
        for byte in 0u8..=255 {
            for (position, filler) in [(0usize, 0xffu8), (3, 0x00), (7, 0x80)] {
                let mut meta = [filler; 8];
                meta[position] = byte;
                let meta = u64::from_le_bytes(meta);
                const LOW7: u64 = 0x7f7f_7f7f_7f7f_7f7f;
                let occupied = ((((meta & LOW7) + LOW7) | meta) >> 7) & 0x0101_0101_0101_0101;
                let occupied = occupied.to_le_bytes();
                assert_eq!(occupied[position], u8::from(byte != 0), "{byte} at {position}");
                for (other, &o) in occupied.iter().enumerate() {
                    if other != position {
                        assert_eq!(o, u8::from(filler != 0));
                    }
                }
            }
        }
        for pattern in 0u32..256 {
            let bytes: [u8; 8] = std::array::from_fn(|b| ((pattern >> b) & 1) as u8);
            let gathered = u64::from_le_bytes(bytes).wrapping_mul(0x0102_0408_1020_4080) >> 56;
            assert_eq!(gathered as u32, pattern);
        }
    }

    #[test]
    fn rounding_brackets_the_value() {
        for x in [0.1f64, -0.1, 1.0 / 3.0, -7.3e-12, 1e300, -1e300, 0.0, 5.0, f64::INFINITY] {
            let (lo, hi) = (f32_down(x), f32_up(x));
            assert!(f64::from(lo) <= x && x <= f64::from(hi), "{x}: {lo} {hi}");
        }
        assert_eq!(f32_down(1.0), 1.0);
        assert_eq!(f32_up(1.0), 1.0);
        assert!(f32_down(0.1) < f32_up(0.1));
    }

    /// Whether the f64 ray `o + t d`, `t` in `[t_min, t_max]`, crosses the box `[lo, hi]`
    /// with a margin of 1e-9 of the coordinates (so that f64 rounding cannot decide it).
    fn crosses(lo: DVec3, hi: DVec3, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> bool {
        let (mut t_in, mut t_out) = (t_min, t_max);
        for axis in 0..3 {
            let margin = 1e-9 * (lo[axis].abs().max(hi[axis].abs()) + o[axis].abs() + 1.0);
            let (lo, hi) = (lo[axis] + margin, hi[axis] - margin);
            if lo > hi {
                return false;
            }
            if d[axis] == 0.0 {
                if o[axis] < lo || o[axis] > hi {
                    return false;
                }
                continue;
            }
            let (a, b) = ((lo - o[axis]) / d[axis], (hi - o[axis]) / d[axis]);
            t_in = t_in.max(a.min(b));
            t_out = t_out.min(a.max(b));
        }
        t_in < t_out
    }

    /// The node test never drops a child that the exact ray crosses, including rays whose
    /// slabs overflow to infinity or NaN in f32 (tiny or zero direction components, origins
    /// far away, infinite ranges).
    #[test]
    fn node_test_keeps_every_crossed_child() {
        let mut unit = crate::test_unit_stream(0x9E37_79B9_7F4A_7C15u64);
        let boxes: Vec<Aabb> = (0..3000)
            .map(|_| {
                let lo = Vec3A::new(unit() as f32, unit() as f32, unit() as f32) * 20.0 - 10.0;
                let size = Vec3A::new(unit() as f32, unit() as f32, unit() as f32) * 0.5;
                Aabb::new(lo, lo + size)
            })
            .collect();
        let (bvh, _) = crate::build::build(&boxes);
        let (mut checked, mut crossed_children) = (0u64, 0u64);
        for ray in 0..3000 {
            let mut o = DVec3::new(unit(), unit(), unit()) * 24.0 - 12.0;
            let mut d = DVec3::new(unit(), unit(), unit()) * 2.0 - 1.0;
            match ray % 6 {
                1 => d.x = 0.0,
                2 => d.y = 1e-35 * d.y.signum(),
                3 => (d.x, d.z) = (-0.0, 1e-38),
                4 => o *= 1e15,
                _ => {}
            }
            let t_max = if ray % 2 == 0 { f64::INFINITY } else { 1.0 + 30.0 * unit() };
            let t_min = if ray % 3 == 0 { unit() } else { 0.0 };
            let node_ray = NodeRay::new(o, d, t_min, t_max);
            let oct_inv4 = bvh.new_traversal(node_ray.direction).oct_inv4;
            for node in &bvh.nodes {
                let mask = intersect_node(node, &node_ray, oct_inv4);
                let (slots, _) = intersect_node_slots(node, &node_ray);
                let (child_bits8, bit_index8) = node.get_child_and_index_bits(oct_inv4);
                let (p, e) = (node.p.as_dvec3(), node.compute_extent().as_dvec3());
                for child in 0..8 {
                    if node.child_meta[child] == 0 {
                        continue;
                    }
                    let q = |v: &[u8; 8]| f64::from(v[child]);
                    let lo = p + e * DVec3::new(q(&node.child_min_x), q(&node.child_min_y), q(&node.child_min_z));
                    let hi = p + e * DVec3::new(q(&node.child_max_x), q(&node.child_max_y), q(&node.child_max_z));
                    checked += 1;
                    // The closest-hit traversal's slot mask reports the same children.
                    let bits = (((child_bits8 >> (8 * child)) & 0xff) as u32) << ((bit_index8 >> (8 * child)) & 0xff);
                    assert_eq!((slots >> child) & 1, u32::from(mask & bits != 0), "ray {ray} child {child}");
                    if crosses(lo, hi, o, d, t_min, t_max) {
                        crossed_children += 1;
                        let bits = (((child_bits8 >> (8 * child)) & 0xff) as u32) << ((bit_index8 >> (8 * child)) & 0xff);
                        assert_eq!(
                            mask & bits,
                            bits,
                            "ray {ray}: o {o} d {d} [{t_min}, {t_max}] child {child} of {node:?}"
                        );
                    }
                }
            }
        }
        for node in &bvh.nodes {
            for child in 0..8 {
                if node.child_meta[child] == 0 {
                    assert_eq!(
                        intersect_node_slots(node, &NodeRay::new(DVec3::ZERO, DVec3::ONE, 0.0, f64::INFINITY)).0 >> child & 1,
                        0
                    );
                }
            }
        }
        assert!(
            crossed_children > 3000 && checked > 10 * crossed_children,
            "{crossed_children} of {checked}"
        );
    }
}
