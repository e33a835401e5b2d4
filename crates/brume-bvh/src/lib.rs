//! brume-bvh: ray queries against the scene's triangles and volume bounds.
//!
//! Two hierarchies, both obvhs compressed wide BVHs (CWBVH8), both immutable and
//! `Send + Sync` once built. Both are built by our own PLOC clustering with a guarantee of
//! progress (O(n log n) on any input, coincident or nested boxes included: see
//! [`BuildStats`] and the `build` module), then obvhs's reinsertion optimiser and a
//! parallel conversion of our own into obvhs's CWBVH layout (the `wide` module: obvhs's
//! conversion, node for node, without its sequential passes):
//!
//! * [`TriangleBvh`] over world-space triangles: closest hit ([`TriangleBvh::intersect`])
//!   and any hit ([`TriangleBvh::occluded`]);
//! * [`VolumeBvh`] over [`OrientedBox`]es (a volume's index box under its affine
//!   index-to-world map): every box a ray crosses, with its parameter interval
//!   ([`VolumeBvh::intervals`]).
//!
//! [`offset_ray_origin`] gives secondary rays an origin that neither re-hits the surface
//! they leave nor jumps past a surface in contact.
//!
//! # Precision
//!
//! Rays are f64 (Brume's geometry is f64: **architecture invariant**); triangles are f32
//! vertices, converted exactly to f64 in the test.
//!
//! * **Leaves** use the watertight test of Woop, Benthin and Wald (JCGT 2013) in **f64**
//!   relative to the ray origin. Watertightness does not depend on the precision: a shared
//!   edge's function comes out exactly negated in its two triangles. f64 is chosen for
//!   what it does to everything around the test: the computed point and `t` are accurate
//!   to ~1e-16 of the coordinates independently of how large the triangle is or how far
//!   the ray came, where an f32 test relative to the origin is off by ~1e-7 of the
//!   *vertex distance* — a 1 km ground triangle would be seen 0.1 mm away from where it
//!   is, and no offset scaled to `|p|` could avoid self-intersection on it. With f64 the
//!   offset can be 2^-32 of `|p|` (see [`offset_ray_origin`]), so contacts do not leak.
//!   The cost is a scalar f64 leaf test (~30 flops) per candidate; traversal, in f32, is
//!   unchanged (figures in `benches/README.md`). Edge functions that round to exactly zero are settled by an
//!   exact residual (fused products), as Woop et al. fall back to double precision; hits
//!   not provably beyond `t_min` are rejected with pbrt-v4's bound on `t`.
//! * **Nodes** are tested in f32 (the CWBVH stores 8-bit quantised child boxes) with a
//!   test of our own instead of obvhs's, which clips at t = 1e-4 rather than at the ray's
//!   range and can cull a box a ray grazes: every slab is widened by a bound on its
//!   rounding error (Ize, JCGT 2013), so no child the exact ray touches is ever culled.
//! * **Volume boxes** are tested exactly in f64 in each box's own frame.
//!
//! Determinism: of several hits at the same `t` the lowest primitive id wins, and volume
//! intervals are sorted by `(t_in, id)`, so no answer depends on the tree's shape or on the
//! (parallel) build.

#![forbid(unsafe_code)]

mod build;
mod huge;
mod offset;
mod traversal;
mod triangle;
mod volume;
mod wide;

/// A deterministic stream of uniform numbers in [0, 1) for this crate's tests (xorshift64).
#[cfg(test)]
fn test_unit_stream(mut state: u64) -> impl FnMut() -> f64 {
    move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    }
}

pub use build::BuildStats;
pub use offset::offset_ray_origin;
pub use triangle::{Hit, TraversalStats, TriangleBvh};
pub use volume::{OrientedBox, VolumeBvh};
