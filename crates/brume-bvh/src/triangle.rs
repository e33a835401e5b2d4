//! The triangle hierarchy: a compressed wide BVH (obvhs's CWBVH8) over world-space
//! triangles, traversed with the conservative node test of [`crate::traversal`] and the
//! watertight ray/triangle test below.

// `!(a < b)` is deliberate throughout: it is true for NaN, which must be rejected.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use glam::{DVec3, Vec3};
use obvhs::{aabb::Aabb, cwbvh::node::CwBvhNode};
use rayon::prelude::*;
use std::sync::atomic::{AtomicU32, Ordering::Relaxed};

use crate::build::{BuildStats, triangle_box};
use crate::huge::HugeBuf;
use crate::traversal::{NodeRay, intersect_node_slots};

/// Coordinates at or beyond this magnitude (metres) are rejected with the non-finite ones:
/// beyond any scene scale, and they would overflow the f32 node arithmetic.
const MAX_COORDINATE: f32 = 1e18;

/// The closest intersection of a ray with a [`TriangleBvh`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter of the hit: the point is `o + t d` (in units of `|d|`).
    pub t: f64,
    /// The triangle: its index in the `Vec` given to [`TriangleBvh::build`].
    pub prim: u32,
    /// Barycentric coordinate of the triangle's vertex 1.
    pub b1: f32,
    /// Barycentric coordinate of the triangle's vertex 2 (vertex 0 has `1 - b1 - b2`).
    pub b2: f32,
}

/// A bounding volume hierarchy over world-space triangles. Immutable once built;
/// `Send + Sync`, so all render threads share one.
#[derive(Clone, Debug)]
pub struct TriangleBvh {
    /// The wide nodes, on huge pages (`crate::huge`: fewer TLB misses per visit).
    nodes: HugeBuf<CwBvhNode>,
    /// Triangles in the hierarchy's leaf order (the CWBVH's `primitive_indices` applied), each
    /// with its index in the caller's `Vec` beside its vertices: a hit reads its id from
    /// the cache lines the test just loaded (a separate id array cost one more cache miss
    /// per hit on a large mesh). On huge pages, like the nodes.
    triangles: HugeBuf<LeafTriangle>,
    /// Entries the traversal stack needs: `7 D + 1` for a wide tree of depth `D` (see
    /// [`stack_bound`]).
    stack_bound: usize,
    /// The caller's triangles by id, degenerate ones included, for [`Self::triangle`].
    len: usize,
    /// Id -> position in `triangles`, `u32::MAX` for skipped triangles.
    position_of_id: Vec<u32>,
    stats: BuildStats,
}

impl TriangleBvh {
    /// Builds the hierarchy. Primitive ids are indices into `triangles`. Triangles with a
    /// non-finite (or absurdly large, `>= 1e18`) coordinate or zero area are left out:
    /// they are never hit, but keep their ids.
    pub fn build(triangles: Vec<[Vec3; 3]>) -> Self {
        let len = triangles.len();
        // Ids are u32: triangles beyond that range are left out. The kept ids by chunks (a
        // filtered parallel `unzip` gathered per-thread pieces and then copied all 36 MB
        // of ids and boxes into place on one thread), then the boxes by an indexed map,
        // written in place in parallel.
        const CHUNK: usize = 1 << 16;
        let kept_ids: Vec<u32> = triangles[..len.min(u32::MAX as usize + 1)]
            .par_chunks(CHUNK)
            .enumerate()
            .map(|(c, chunk)| {
                let hittable = chunk.iter().enumerate().filter(|(_, triangle)| is_hittable(triangle));
                hittable.map(|(i, _)| (c * CHUNK + i) as u32).collect::<Vec<u32>>()
            })
            .collect::<Vec<_>>()
            .concat();
        let boxes: Vec<Aabb> = kept_ids.par_iter().map(|&id| triangle_box(&triangles[id as usize])).collect();
        let (nodes, bvh, stats) = crate::build::build_wide(&boxes);
        // Lay the triangles out in leaf order: a leaf's triangles sit together in memory.
        let mut ordered = HugeBuf::<LeafTriangle>::zeroed(bvh.primitive_indices.len());
        ordered
            .par_iter_mut()
            .zip(bvh.primitive_indices.par_iter())
            .for_each(|(leaf, &index)| {
                let id = kept_ids[index as usize];
                *leaf = LeafTriangle {
                    vertices: triangles[id as usize],
                    id,
                };
            });
        // Scattered in parallel (relaxed atomic stores to distinct entries), then unwrapped.
        let positions: Vec<AtomicU32> = (0..len).into_par_iter().map(|_| AtomicU32::new(u32::MAX)).collect();
        ordered.par_iter().enumerate().for_each(|(position, triangle)| {
            positions[triangle.id as usize].store(position as u32, Relaxed);
        });
        let position_of_id: Vec<u32> = positions.into_par_iter().map(AtomicU32::into_inner).collect();
        Self {
            nodes,
            triangles: ordered,
            stack_bound: stack_bound(stats.wide_depth),
            len,
            position_of_id,
            stats,
        }
    }

    /// What the build did (work counters; see [`BuildStats`]).
    pub fn build_stats(&self) -> BuildStats {
        self.stats
    }

    /// Number of triangles given to [`Self::build`] (skipped ones included).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether [`Self::build`] was given no triangles.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Number of triangles that can be hit (the others were degenerate or non-finite).
    pub fn hittable_len(&self) -> usize {
        self.triangles.len()
    }

    /// The vertices of triangle `prim`, if it is in the hierarchy (not skipped at build).
    pub fn triangle(&self, prim: u32) -> Option<[Vec3; 3]> {
        let position = *self.position_of_id.get(prim as usize)?;
        self.triangles.get(position as usize).map(|triangle| triangle.vertices)
    }

    /// The hit point from the hit's barycentrics, in f64. Its distance from the
    /// triangle's plane is a few f64 ulps of the vertex coordinates whatever the ray's
    /// length, which is what [`crate::offset_ray_origin`]'s offset is sized for (`o + t d`
    /// also works unless the ray origin is ~1e5 times farther away than the point).
    pub fn hit_point(&self, hit: &Hit) -> Option<DVec3> {
        let [a, b, c] = self.triangle(hit.prim)?.map(Vec3::as_dvec3);
        Some(a + f64::from(hit.b1) * (b - a) + f64::from(hit.b2) * (c - a))
    }

    /// The closest hit of `o + t d` with `t_min < t < t_max`, or `None`. `d` need not be
    /// unit length; `t` is in units of `|d|`. Of hits at exactly the same `t` (a ray
    /// through a shared edge) the lowest primitive id wins, so the answer never depends on
    /// the tree's shape.
    pub fn intersect(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> Option<Hit> {
        self.intersect_counting(o, d, t_min, t_max, &mut NoCount)
    }

    /// [`Self::intersect`], also counting the work it did (for tests and benches).
    pub fn intersect_with_stats(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> (Option<Hit>, TraversalStats) {
        let mut stats = TraversalStats::default();
        let hit = self.intersect_counting(o, d, t_min, t_max, &mut stats);
        (hit, stats)
    }

    /// Whether `o + t d` hits any triangle with `t_min < t < t_max`. Traversal stops at
    /// the first hit found.
    pub fn occluded(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> bool {
        self.occluded_counting(o, d, t_min, t_max, &mut NoCount)
    }

    /// [`Self::occluded`], also counting the work it did (for tests and benches).
    pub fn occluded_with_stats(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> (bool, TraversalStats) {
        let mut stats = TraversalStats::default();
        let hit = self.occluded_counting(o, d, t_min, t_max, &mut stats);
        (hit, stats)
    }

    /// The closest-hit loop with a stack of the tree's size: zeroing the stack is part of
    /// every query (no `unsafe`, so no uninitialised array), and the bench's 1M-triangle
    /// tree (depth 11) needs 78 entries of the 218 that the deepest tree allowed needs.
    ///
    /// Queries that count nothing first try a stack of [`TRY_STACK`] entries (zeroed in a
    /// few stores, where the bound's 1 KiB took a `memset` call per query), and only if a
    /// push would overflow it start again with the bound's stack: the same loop, so the
    /// same answer either way.
    fn intersect_counting<C: Counter>(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64, count: &mut C) -> Option<Hit> {
        self.intersect_trying::<C, TRY_STACK>(o, d, t_min, t_max, count)
    }

    #[inline(always)]
    fn intersect_trying<C: Counter, const TRY: usize>(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64, count: &mut C) -> Option<Hit> {
        if C::RESTARTABLE && self.stack_bound > TRY {
            if let Some(hit) = self.closest::<C, TRY>(o, d, t_min, t_max, count) {
                return hit;
            }
        }
        // `None` (an overflow) cannot come from a stack of the bound's size.
        let hit = match self.stack_bound {
            0..=SMALL_STACK => self.closest::<C, SMALL_STACK>(o, d, t_min, t_max, count),
            n if n <= MEDIUM_STACK => self.closest::<C, MEDIUM_STACK>(o, d, t_min, t_max, count),
            _ => self.closest::<C, STACK>(o, d, t_min, t_max, count),
        };
        debug_assert!(hit.is_some(), "the traversal stack outgrew its bound {}", self.stack_bound);
        hit.flatten()
    }

    /// The closest hit (inner `Option`), or `None` if a push would overflow the stack of
    /// `N` entries.
    fn closest<C: Counter, const N: usize>(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64, count: &mut C) -> Option<Option<Hit>> {
        let Some(ray) = WatertightRay::new(o, d) else { return Some(None) };
        if !(t_min <= t_max) || t_max.is_nan() {
            return Some(None);
        }
        let mut node_ray = NodeRay::new(o, d, t_min, t_max);
        let mut best: Option<(f64, u32, f64, f64)> = None;
        let mut best_t = t_max;
        let nodes = self.nodes.as_slice();
        let triangles = self.triangles.as_slice();
        if nodes.is_empty() {
            return Some(None);
        }
        // Our own traversal rather than obvhs's `traverse!` (octant order, node groups on
        // the stack): hit interior children are visited nearest entry first, and a stacked
        // child whose entry lies beyond the closest hit found since is dropped without
        // fetching it. Entries are lower bounds of the exact ones (the conservative node
        // test), so a dropped child holds no closer hit.
        let mut stack = [(0u32, 0f32); N];
        let mut depth = 0usize;
        let mut current = 0u32;
        'traversal: loop {
            let node = &nodes[current as usize];
            let (interior, leaves, t_in) = open_node(nodes, triangles, node, &node_ray, count);
            let mut leaf_slots = leaves;
            while leaf_slots != 0 {
                let slot = leaf_slots.trailing_zeros() as usize;
                leaf_slots &= leaf_slots - 1;
                let (first, n) = leaf_range(node, slot);
                for position in first..first + n {
                    count.triangle();
                    let Some(triangle) = triangles.get(position as usize) else {
                        continue;
                    };
                    if let Some((t, b1, b2)) = ray.intersect(&triangle.vertices, t_min, best_t) {
                        count.hit();
                        let closer = match best {
                            None => true,
                            Some((best_t, best_id, _, _)) => t < best_t || (t == best_t && triangle.id < best_id),
                        };
                        if closer {
                            best = Some((t, triangle.id, b1, b2));
                            // Keep `t` itself admissible: an equal-t hit with a lower id may follow.
                            best_t = t.next_up_f64();
                            node_ray.shorten(t);
                        }
                    }
                }
            }
            depth = push_nearest_last(node, interior, &t_in, &mut stack, depth, |child, entry| (child, entry))?;
            count.stack(depth);
            loop {
                if depth == 0 {
                    break 'traversal;
                }
                depth -= 1;
                let (index, entry) = stack[depth];
                if entry <= node_ray.t_max {
                    current = index;
                    continue 'traversal;
                }
            }
        }
        Some(best.map(|(t, prim, b1, b2)| Hit {
            t,
            prim,
            b1: b1 as f32,
            b2: b2 as f32,
        }))
    }

    /// The occlusion loop with a stack of the tree's size (as [`Self::intersect_counting`]).
    fn occluded_counting<C: Counter>(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64, count: &mut C) -> bool {
        self.occluded_trying::<C, TRY_STACK>(o, d, t_min, t_max, count)
    }

    #[inline(always)]
    fn occluded_trying<C: Counter, const TRY: usize>(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64, count: &mut C) -> bool {
        if C::RESTARTABLE && self.stack_bound > TRY {
            if let Some(blocked) = self.any_hit::<C, TRY>(o, d, t_min, t_max, count) {
                return blocked;
            }
        }
        let blocked = match self.stack_bound {
            0..=SMALL_STACK => self.any_hit::<C, SMALL_STACK>(o, d, t_min, t_max, count),
            n if n <= MEDIUM_STACK => self.any_hit::<C, MEDIUM_STACK>(o, d, t_min, t_max, count),
            _ => self.any_hit::<C, STACK>(o, d, t_min, t_max, count),
        };
        debug_assert!(blocked.is_some(), "the traversal stack outgrew its bound {}", self.stack_bound);
        blocked.unwrap_or(false)
    }

    /// Whether the segment is blocked, or `None` if a push would overflow the stack of `N`
    /// entries.
    fn any_hit<C: Counter, const N: usize>(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64, count: &mut C) -> Option<bool> {
        let Some(ray) = WatertightRay::new(o, d) else { return Some(false) };
        if !(t_min <= t_max) || t_max.is_nan() {
            return Some(false);
        }
        let node_ray = NodeRay::new(o, d, t_min, t_max);
        let nodes = self.nodes.as_slice();
        let triangles = self.triangles.as_slice();
        if nodes.is_empty() {
            return Some(false);
        }
        // The closest-hit traversal's loop (nearest entry first) ending at the first hit:
        // obvhs's octant order visited 5.7 nodes per segment of the bench, this 5.45
        // (`benches/README.md`). The range never shrinks, so no stacked child is dropped.
        let mut stack = [0u32; N];
        let mut depth = 0usize;
        let mut current = 0u32;
        loop {
            let node = &nodes[current as usize];
            let (interior, leaves, t_in) = open_node(nodes, triangles, node, &node_ray, count);
            let mut leaf_slots = leaves;
            while leaf_slots != 0 {
                let slot = leaf_slots.trailing_zeros() as usize;
                leaf_slots &= leaf_slots - 1;
                let (first, n) = leaf_range(node, slot);
                for position in first..first + n {
                    count.triangle();
                    let Some(triangle) = triangles.get(position as usize) else {
                        continue;
                    };
                    if ray.intersect(&triangle.vertices, t_min, t_max).is_some() {
                        count.hit();
                        return Some(true);
                    }
                }
            }
            depth = push_nearest_last(node, interior, &t_in, &mut stack, depth, |child, _| child)?;
            count.stack(depth);
            if depth == 0 {
                return Some(false);
            }
            depth -= 1;
            current = stack[depth];
        }
    }

    /// The closest hit by testing every triangle, for tests: what [`Self::intersect`] must
    /// return.
    pub fn intersect_brute_force(&self, o: DVec3, d: DVec3, t_min: f64, t_max: f64) -> Option<Hit> {
        let ray = WatertightRay::new(o, d)?;
        let mut best: Option<Hit> = None;
        for triangle in self.triangles.iter() {
            let t_limit = best.map_or(t_max, |hit| hit.t.next_up_f64());
            if let Some((t, b1, b2)) = ray.intersect(&triangle.vertices, t_min, t_limit) {
                let prim = triangle.id;
                if best.is_none_or(|hit| t < hit.t || (t == hit.t && prim < hit.prim)) {
                    best = Some(Hit {
                        t,
                        prim,
                        b1: b1 as f32,
                        b2: b2 as f32,
                    });
                }
            }
        }
        best
    }
}

/// A node's visit as both traversals begin it: counted, its interior children read
/// early, its slots tested; returns the hit interior slots, the hit leaf slots (their
/// triangles read early) and the slots' entry distances.
#[inline(always)]
fn open_node<C: Counter>(
    nodes: &[CwBvhNode],
    triangles: &[LeafTriangle],
    node: &CwBvhNode,
    node_ray: &NodeRay,
    count: &mut C,
) -> (u32, u32, [f32; 8]) {
    count.node();
    warm_children(nodes, node);
    let (hits, t_in) = intersect_node_slots(node, node_ray);
    let interior = hits & u32::from(node.imask);
    let leaves = hits & !u32::from(node.imask);
    warm_leaves(triangles, node, leaves);
    (interior, leaves, t_in)
}

/// Starts the memory reads of all interior children of `node`, as soon as `node` itself
/// is there and before its child boxes are tested. On a large mesh traversal waits on
/// memory, not on arithmetic: a node or a triangle is a cache miss per visit, and the
/// nodes of one ray's path come one after the other, each known only once its parent is
/// read. Reading one byte of each cache line of the children here (their 80 bytes are
/// contiguous from `child_base_idx`, two lines each) starts the next miss before the node
/// test, the leaf tests and the stack work instead of after them: +7–14% closest hits
/// and occlusion queries per second on the bench's 1M-triangle mesh over warming only the
/// children that the node test reports, after it (`benches/README.md`, session 8). It reads the lines of children the ray misses as well; warming the
/// block of the first child's children too was slower. The values
/// are discarded (`black_box` keeps the loads), so no answer depends on this.
#[inline(always)]
fn warm_children(nodes: &[CwBvhNode], node: &CwBvhNode) {
    let first = node.child_base_idx as usize;
    let n = node.imask.count_ones() as usize;
    if let Some(children) = nodes.get(first..first + n) {
        for child in children {
            std::hint::black_box(child.imask);
            std::hint::black_box(child.child_max_z[7]);
        }
    }
}

/// Starts the memory reads of the triangles of the leaves `leaves` (a slot mask) of
/// `node` that the node test reports, before the first of them is tested: a byte of the
/// first and of the last triangle of each leaf reaches every cache line of its 40 to 120
/// bytes. Warming the triangles of all leaves before the node test (like the children)
/// was no faster. Values discarded, as in [`warm_children`].
#[inline(always)]
fn warm_leaves(triangles: &[LeafTriangle], node: &CwBvhNode, leaves: u32) {
    let mut slots = leaves;
    while slots != 0 {
        let slot = slots.trailing_zeros() as usize;
        slots &= slots - 1;
        let (first, n) = leaf_range(node, slot);
        for position in [first, first + n - 1] {
            if let Some(triangle) = triangles.get(position as usize) {
                std::hint::black_box(triangle.vertices[0].x);
                std::hint::black_box(triangle.id);
            }
        }
    }
}

/// Entries of the traversal stack for a wide tree of depth `depth` (root: 0). When the
/// loop reaches a node at depth `k`, the stack holds at most 7 entries per level above it
/// (the hit siblings of its ancestors and of itself not yet popped: at most 8 pushed, one
/// popped at each level), `7 k`; a node with interior children is at `k <= D - 1` and
/// pushes at most 8, so `7 (D - 1) + 8 = 7 D + 1` entries are never exceeded.
/// (`stack_bound_holds` checks this bound against the deepest stack of real queries.)
pub(crate) const fn stack_bound(depth: u32) -> usize {
    7 * depth as usize + 1
}

/// Stack sizes of the traversal loops (entries): depths up to 9, up to 18, and the
/// deepest tree the build allows (`MAX_WIDE_DEPTH`, 31: 218 entries).
const SMALL_STACK: usize = 64;
/// The stack a query that counts nothing tries first (384 bytes for closest hit): enough
/// for nearly every ray, whose stack holds a few pending siblings per level, far from the
/// bound's 7 per level.
const TRY_STACK: usize = 48;
const MEDIUM_STACK: usize = 128;
const STACK: usize = 8 * (crate::build::MAX_WIDE_DEPTH as usize + 1);
const _: () = assert!(stack_bound(crate::build::MAX_WIDE_DEPTH) <= STACK);

/// Pushes the interior children `interior` (a slot mask) of `node` onto `stack` above
/// `depth`, farthest entry first, so that the nearest is on top (equal entries in slot
/// order, the higher slot on top); `entry` makes the stack's item from the child's node index and
/// entry distance. Returns the new depth, or `None` (nothing pushed) if they do not fit.
#[inline(always)]
fn push_nearest_last<T: Copy, const N: usize>(
    node: &CwBvhNode,
    interior: u32,
    t_in: &[f32; 8],
    stack: &mut [T; N],
    mut depth: usize,
    entry: impl Fn(u32, f32) -> T,
) -> Option<usize> {
    if depth + interior.count_ones() as usize > N {
        return None;
    }
    let mut children = [(0u32, 0f32); 8];
    let mut n = 0;
    let mut slots = interior;
    while slots != 0 {
        let slot = slots.trailing_zeros() as usize;
        slots &= slots - 1;
        let child = (child_index(node, slot), t_in[slot]);
        // Insertion by decreasing entry distance (ties: slot order).
        let mut k = n;
        while k > 0 && children[k - 1].1 < child.1 {
            children[k] = children[k - 1];
            k -= 1;
        }
        children[k] = child;
        n += 1;
    }
    for &(index, t) in &children[..n] {
        // Within `N` (checked above). At most `stack_bound(D)` entries for a tree of
        // depth `D`, so the bound's stacks never overflow (`TriangleBvh::intersect_counting`).
        stack[depth] = entry(index, t);
        depth += 1;
    }
    Some(depth)
}

/// The node index of interior child `slot` of `node`: obvhs stores interior children
/// contiguously from `child_base_idx`, in slot order.
#[inline(always)]
fn child_index(node: &CwBvhNode, slot: usize) -> u32 {
    let before = (u32::from(node.imask) & ((1u32 << slot) - 1)).count_ones();
    node.child_base_idx.wrapping_add(before)
}

/// The triangles of leaf child `slot` of `node`: first position and count (the low 5 bits
/// of its meta byte are the offset from `primitive_base_idx`, the high 3 the count in
/// unary).
#[inline(always)]
fn leaf_range(node: &CwBvhNode, slot: usize) -> (u32, u32) {
    let meta = node.child_meta[slot];
    (
        node.primitive_base_idx.wrapping_add(u32::from(meta & 0x1f)),
        u32::from(meta >> 5).count_ones(),
    )
}

/// A triangle as the leaves store it: its vertices and its id (40 bytes).
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
struct LeafTriangle {
    vertices: [Vec3; 3],
    id: u32,
}

/// Work counters of one query ([`TriangleBvh::intersect_with_stats`],
/// [`TriangleBvh::occluded_with_stats`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TraversalStats {
    /// Interior nodes whose children were tested against the ray.
    pub nodes: u32,
    /// Ray/triangle tests.
    pub triangles: u32,
    /// Ray/triangle tests that found a hit in the ray's (current) range.
    pub hits: u32,
}

/// What a query counts: nothing in the render path ([`NoCount`]), or [`TraversalStats`].
trait Counter {
    fn node(&mut self);
    fn triangle(&mut self);
    fn hit(&mut self);
    /// The stack's depth after a push (only the tests' counter records it).
    #[inline(always)]
    fn stack(&mut self, _depth: usize) {}
    /// Whether a query may be run again from the start (after a stack overflow) without
    /// changing what is counted: only if nothing is.
    const RESTARTABLE: bool = false;
}

struct NoCount;

impl Counter for NoCount {
    const RESTARTABLE: bool = true;
    #[inline(always)]
    fn node(&mut self) {}
    #[inline(always)]
    fn triangle(&mut self) {}
    #[inline(always)]
    fn hit(&mut self) {}
}

impl Counter for TraversalStats {
    fn node(&mut self) {
        self.nodes += 1;
    }
    fn triangle(&mut self) {
        self.triangles += 1;
    }
    fn hit(&mut self) {
        self.hits += 1;
    }
}

fn is_hittable(triangle: &[Vec3; 3]) -> bool {
    let finite = triangle.iter().all(|v| v.is_finite() && v.abs().max_element() < MAX_COORDINATE);
    if !finite {
        return false;
    }
    let [a, b, c] = triangle.map(Vec3::as_dvec3);
    (b - a).cross(c - a) != DVec3::ZERO
}

/// `f64::next_up` without raising the crate's MSRV.
trait NextUp {
    fn next_up_f64(self) -> f64;
}

impl NextUp for f64 {
    fn next_up_f64(self) -> f64 {
        if self.is_nan() || self == f64::INFINITY {
            return self;
        }
        if self == 0.0 {
            return f64::from_bits(1);
        }
        let bits = self.to_bits();
        if self > 0.0 {
            f64::from_bits(bits + 1)
        } else {
            f64::from_bits(bits - 1)
        }
    }
}

/// `gamma(n) = n u / (1 - n u)` with `u` the f64 unit roundoff (Higham; pbrt-v4 §6.8).
const fn gamma(n: f64) -> f64 {
    let u = f64::EPSILON * 0.5;
    n * u / (1.0 - n * u)
}

/// A ray prepared for the watertight test of Woop, Benthin and Wald, "Watertight
/// Ray/Triangle Intersection" (JCGT 2013), in f64.
#[derive(Clone, Copy, Debug)]
pub(crate) struct WatertightRay {
    /// The origin's coordinates in the permuted order: `(o[kx], o[ky], o[kz])`.
    origin: DVec3,
    /// Axis permutation: `kz` is the direction's largest component.
    kx: usize,
    ky: usize,
    kz: usize,
    /// Shear taking the direction to +z: `(-d_kx / d_kz, -d_ky / d_kz, 1 / d_kz)` as used.
    shear_x: f64,
    shear_y: f64,
    shear_z: f64,
}

impl WatertightRay {
    /// `None` for a zero or non-finite direction or a non-finite origin (such rays hit
    /// nothing).
    #[inline]
    pub(crate) fn new(origin: DVec3, direction: DVec3) -> Option<Self> {
        if !origin.is_finite() || !direction.is_finite() || direction == DVec3::ZERO {
            return None;
        }
        let abs = direction.abs();
        // `(kx, ky, kz)` with `ky = kz + 2`, `kx = kz + 1` (mod 3), as constants: an index
        // into a `DVec3` by a run-time axis is a chain of branches per component.
        let (mut kx, mut ky, kz) = if abs.x >= abs.y && abs.x >= abs.z {
            (1, 2, 0)
        } else if abs.y >= abs.z {
            (2, 0, 1)
        } else {
            (0, 1, 2)
        };
        let (o, d) = (origin.to_array(), direction.to_array());
        // Swapping keeps the winding, so the sign of the edge functions means the same.
        if d[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        Some(Self {
            origin: DVec3::new(o[kx], o[ky], o[kz]),
            kx,
            ky,
            kz,
            shear_x: d[kx] / d[kz],
            shear_y: d[ky] / d[kz],
            shear_z: 1.0 / d[kz],
        })
    }

    /// `(t, b1, b2)` of the hit with `t_min < t < t_max` (both faces), or `None`.
    #[inline(always)]
    pub(crate) fn intersect(&self, triangle: &[Vec3; 3], t_min: f64, t_max: f64) -> Option<(f64, f64, f64)> {
        // Translate to the ray origin, permute, shear (in exact f32 -> f64 inputs; the same
        // vertex gives bit-identical sheared coordinates in every triangle that shares it).
        // The vertex's f32 coordinates are read in the permuted order and the origin is
        // stored permuted: the same differences as translating all three axes, then
        // picking them (a pick from a `DVec3` by a run-time axis compiled to a chain of
        // branches per coordinate).
        let (kx, ky, kz) = (self.kx, self.ky, self.kz);
        let permuted = |v: &Vec3| {
            let v: &[f32; 3] = v.as_ref();
            (
                f64::from(v[kx]) - self.origin.x,
                f64::from(v[ky]) - self.origin.y,
                f64::from(v[kz]) - self.origin.z,
            )
        };
        let (a, b, c) = (permuted(&triangle[0]), permuted(&triangle[1]), permuted(&triangle[2]));
        let (ax, ay, az) = (a.0 - self.shear_x * a.2, a.1 - self.shear_y * a.2, a.2);
        let (bx, by, bz) = (b.0 - self.shear_x * b.2, b.1 - self.shear_y * b.2, b.2);
        let (cx, cy, cz) = (c.0 - self.shear_x * c.2, c.1 - self.shear_y * c.2, c.2);

        // Edge functions. A shared edge gives exactly negated values in its two triangles
        // (IEEE products commute and rounding is symmetric), so a ray is never outside both.
        let mut u = cx * by - cy * bx;
        let mut v = ax * cy - ay * cx;
        let mut w = bx * ay - by * ax;
        // Exactly on an edge in f64: settle the sign exactly (Woop et al. fall back to
        // double precision here; from f64 the exact residual comes from fused products).
        if u == 0.0 {
            u = exact_difference_of_products(cx, by, cy, bx);
        }
        if v == 0.0 {
            v = exact_difference_of_products(ax, cy, ay, cx);
        }
        if w == 0.0 {
            w = exact_difference_of_products(bx, ay, by, ax);
        }
        if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + v + w;
        if det == 0.0 || !det.is_finite() {
            return None;
        }
        let (az, bz, cz) = (self.shear_z * az, self.shear_z * bz, self.shear_z * cz);
        let inv_det = 1.0 / det;
        let t = (u * az + v * bz + w * cz) * inv_det;
        if !(t < t_max) {
            return None;
        }
        // Reject hits not provably beyond t_min (pbrt-v4's error bound on t, §6.8.4): a ray
        // leaving a surface never finds that surface again, however it rounds.
        let max_zt = az.abs().max(bz.abs()).max(cz.abs());
        let max_xt = ax.abs().max(bx.abs()).max(cx.abs());
        let max_yt = ay.abs().max(by.abs()).max(cy.abs());
        let delta_z = gamma(3.0) * max_zt;
        let delta_x = gamma(5.0) * (max_xt + max_zt);
        let delta_y = gamma(5.0) * (max_yt + max_zt);
        let delta_e = 2.0 * (gamma(2.0) * max_xt * max_yt + delta_y * max_xt + delta_x * max_yt);
        let max_e = u.abs().max(v.abs()).max(w.abs());
        let delta_t = 3.0 * (gamma(3.0) * max_e * max_zt + delta_e * max_zt + delta_z * max_e) * inv_det.abs();
        if !(t - delta_t > t_min) {
            return None;
        }
        Some((t, v * inv_det, w * inv_det))
    }
}

/// `a b - c d` when its rounded value is zero: the exact residual of the two products
/// (by fused multiply-add), whose sign is exact. Called only on the rare exact-edge path.
#[cold]
fn exact_difference_of_products(a: f64, b: f64, c: f64, d: f64) -> f64 {
    let ab = a * b;
    let cd = c * d;
    let ab_error = a.mul_add(b, -ab);
    let cd_error = c.mul_add(d, -cd);
    (ab - cd) + (ab_error - cd_error)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quad() -> Vec<[Vec3; 3]> {
        let (a, b, c, d) = (
            Vec3::new(-1.0, 0.0, -1.0),
            Vec3::new(1.0, 0.0, -1.0),
            Vec3::new(1.0, 0.0, 1.0),
            Vec3::new(-1.0, 0.0, 1.0),
        );
        vec![[a, b, c], [a, c, d]]
    }

    #[test]
    fn hits_a_quad_from_both_sides() {
        let bvh = TriangleBvh::build(quad());
        let hit = bvh
            .intersect(DVec3::new(0.5, 2.0, -0.25), DVec3::NEG_Y, 0.0, f64::INFINITY)
            .expect("hit");
        assert_eq!(hit.t, 2.0);
        assert_eq!(hit.prim, 0);
        let hit = bvh
            .intersect(DVec3::new(-0.5, -3.0, 0.25), DVec3::new(0.0, 2.0, 0.0), 0.0, f64::INFINITY)
            .expect("hit");
        assert_eq!(hit.t, 1.5);
        assert_eq!(hit.prim, 1);
        assert!(bvh.intersect(DVec3::new(0.5, 2.0, 0.0), DVec3::NEG_Y, 0.0, 1.9).is_none());
        assert!(bvh.intersect(DVec3::new(1.5, 2.0, 0.0), DVec3::NEG_Y, 0.0, 10.0).is_none());
    }

    #[test]
    fn diagonal_tie_goes_to_the_lower_id() {
        let bvh = TriangleBvh::build(quad());
        let hit = bvh.intersect(DVec3::new(0.25, 1.0, 0.25), DVec3::NEG_Y, 0.0, 5.0).expect("hit");
        assert_eq!((hit.prim, hit.t), (0, 1.0));
    }

    #[test]
    fn barycentrics_reconstruct_the_point() {
        let bvh = TriangleBvh::build(quad());
        let o = DVec3::new(0.3, 1.0, -0.6);
        let hit = bvh.intersect(o, DVec3::NEG_Y, 0.0, 5.0).expect("hit");
        let p = bvh.hit_point(&hit).expect("point");
        assert!((p - DVec3::new(0.3, 0.0, -0.6)).length() < 1e-6, "{p}");
    }

    #[test]
    fn degenerate_and_non_finite_triangles_are_skipped() {
        let mut triangles = quad();
        triangles.insert(0, [Vec3::ZERO, Vec3::X, Vec3::X * 2.0]);
        triangles.insert(1, [Vec3::NAN, Vec3::X, Vec3::Y]);
        let bvh = TriangleBvh::build(triangles);
        assert_eq!((bvh.len(), bvh.hittable_len()), (4, 2));
        assert!(bvh.triangle(0).is_none());
        let hit = bvh.intersect(DVec3::new(0.5, 2.0, -0.25), DVec3::NEG_Y, 0.0, 9.0).expect("hit");
        assert_eq!(hit.prim, 2);
        let empty = TriangleBvh::build(Vec::new());
        assert!(empty.is_empty());
        assert!(empty.intersect(DVec3::ZERO, DVec3::X, 0.0, 1.0).is_none());
        assert!(!empty.occluded(DVec3::ZERO, DVec3::X, 0.0, 1.0));
    }

    /// Over several chunks of the parallel id filter (65,536 triangles each), skipped
    /// triangles keep their ids and every kept one is found under its own.
    #[test]
    fn ids_survive_the_chunked_filter() {
        let n = 150_000;
        let triangles: Vec<[Vec3; 3]> = (0..n)
            .map(|i| {
                let p = Vec3::new((i % 400) as f32, (i / 400) as f32, 0.0);
                match i % 7 {
                    3 => [p, p, p + Vec3::X],
                    5 => [p, Vec3::splat(f32::INFINITY), p + Vec3::Y],
                    _ => [p, p + Vec3::X, p + Vec3::Y],
                }
            })
            .collect();
        let bvh = TriangleBvh::build(triangles.clone());
        assert_eq!(bvh.len(), n);
        assert_eq!(bvh.hittable_len(), n - (0..n).filter(|i| i % 7 == 3 || i % 7 == 5).count());
        for (id, triangle) in triangles.iter().enumerate() {
            let expected = (id % 7 != 3 && id % 7 != 5).then_some(*triangle);
            assert_eq!(bvh.triangle(id as u32), expected, "{id}");
        }
        let hit = bvh.intersect(DVec3::new(131.25, 200.25, 1.0), DVec3::NEG_Z, 0.0, 2.0).expect("hit");
        assert_eq!((hit.prim, hit.t), (200 * 400 + 131, 1.0));
    }

    #[test]
    fn single_triangle_and_bad_rays() {
        let bvh = TriangleBvh::build(vec![quad()[0]]);
        assert!(bvh.occluded(DVec3::new(0.5, 2.0, -0.25), DVec3::NEG_Y, 0.0, 9.0));
        assert!(bvh.intersect(DVec3::new(0.5, 2.0, -0.25), DVec3::ZERO, 0.0, 9.0).is_none());
        assert!(bvh.intersect(DVec3::new(0.5, f64::NAN, -0.25), DVec3::NEG_Y, 0.0, 9.0).is_none());
        assert!(bvh.intersect(DVec3::new(0.5, 2.0, -0.25), DVec3::NEG_Y, f64::NAN, 9.0).is_none());
        assert!(bvh.intersect(DVec3::new(0.5, 2.0, -0.25), DVec3::NEG_Y, 0.0, f64::NAN).is_none());
    }

    /// Records the deepest stack of the queries it counts.
    #[derive(Default)]
    struct DeepestStack(usize);

    impl Counter for DeepestStack {
        fn node(&mut self) {}
        fn triangle(&mut self) {}
        fn hit(&mut self) {}
        fn stack(&mut self, depth: usize) {
            self.0 = self.0.max(depth);
        }
    }

    /// The traversal stack never holds more than `stack_bound` of the tree's depth, on
    /// trees of several depths (small triangles on a lattice filling a cube, so that rays
    /// cross many boxes and push many children), and the stacks chosen are at least that
    /// big.
    #[test]
    fn stack_bound_holds() {
        for n in [1usize, 4, 12, 30] {
            // Small triangles on an n^3 lattice: rays cross many boxes at every level.
            let mut triangles = Vec::new();
            let step = 2.0 / n as f32;
            for i in 0..n * n * n {
                let (x, y, z) = (i % n, i / n % n, i / (n * n));
                let p = Vec3::new(x as f32, y as f32, z as f32) * step - 1.0;
                let e = 0.4 * step;
                triangles.push([p, p + Vec3::new(e, 0.0, 0.3 * e), p + Vec3::new(0.2 * e, e, -0.3 * e)]);
            }
            let bvh = TriangleBvh::build(triangles);
            let bound = stack_bound(bvh.build_stats().wide_depth);
            let mut deepest = DeepestStack::default();
            let mut unit = crate::test_unit_stream(0x9E37_79B9_7F4A_7C15u64);
            for _ in 0..2000 {
                let o = DVec3::new(unit(), unit(), unit()) * 4.0 - 2.0;
                let d = DVec3::new(unit(), unit(), unit()) * 2.0 - 1.0;
                bvh.intersect_counting(o, d, 0.0, f64::INFINITY, &mut deepest);
                bvh.occluded_counting(o, d, 0.0, f64::INFINITY, &mut deepest);
            }
            assert!(deepest.0 <= bound, "{n}: {} > {bound}", deepest.0);
            // The queries do stack siblings at several levels (deeper than one per level).
            let depth = bvh.build_stats().wide_depth as usize;
            assert!(n < 12 || deepest.0 > depth + 1, "{n}: {} at depth {depth}", deepest.0);
        }
        assert!(stack_bound(9) <= SMALL_STACK && stack_bound(18) <= MEDIUM_STACK);
        assert!(stack_bound(crate::build::MAX_WIDE_DEPTH) <= STACK);
    }

    /// A query that counts nothing tries a small stack first and starts again with the
    /// bound's on overflow: forced here with a first stack of 4 entries, on a lattice where
    /// many rays stack more than that, both queries give the answers of the bound's stack.
    #[test]
    fn overflowing_first_stack_gives_the_same_answers() {
        let n = 12;
        let mut triangles = Vec::new();
        let step = 2.0 / n as f32;
        for i in 0..n * n * n {
            let (x, y, z) = (i % n, i / n % n, i / (n * n));
            let p = Vec3::new(x as f32, y as f32, z as f32) * step - 1.0;
            let e = 0.4 * step;
            triangles.push([p, p + Vec3::new(e, 0.0, 0.3 * e), p + Vec3::new(0.2 * e, e, -0.3 * e)]);
        }
        let bvh = TriangleBvh::build(triangles);
        assert!(bvh.stack_bound > 4);
        let mut unit = crate::test_unit_stream(0x1234_5678_9ABC_DEF1u64);
        let (mut overflows, mut hits, mut blocked) = (0, 0, 0);
        let rays = 3000;
        for ray in 0..rays {
            let o = DVec3::new(unit(), unit(), unit()) * 4.0 - 2.0;
            let d = DVec3::new(unit(), unit(), unit()) * 2.0 - 1.0;
            let t_max = if ray % 2 == 0 { f64::INFINITY } else { 2.0 * unit() };
            // The bound's stack: the stats' counter never restarts.
            let (expected, _) = bvh.intersect_with_stats(o, d, 0.0, t_max);
            let (expected_blocked, _) = bvh.occluded_with_stats(o, d, 0.0, t_max);
            assert_eq!(
                bvh.intersect_trying::<NoCount, 4>(o, d, 0.0, t_max, &mut NoCount),
                expected,
                "ray {ray}"
            );
            assert_eq!(
                bvh.occluded_trying::<NoCount, 4>(o, d, 0.0, t_max, &mut NoCount),
                expected_blocked,
                "ray {ray}"
            );
            assert_eq!(bvh.intersect(o, d, 0.0, t_max), expected, "ray {ray}");
            assert_eq!(bvh.occluded(o, d, 0.0, t_max), expected_blocked, "ray {ray}");
            let overflowed = bvh.closest::<NoCount, 4>(o, d, 0.0, t_max, &mut NoCount).is_none();
            overflows += u32::from(overflowed);
            if !overflowed {
                assert_eq!(bvh.closest::<NoCount, 4>(o, d, 0.0, t_max, &mut NoCount), Some(expected));
            }
            hits += u32::from(expected.is_some());
            blocked += u32::from(expected_blocked);
        }
        assert!(overflows > 20 && overflows < rays - 20, "{overflows} of {rays}");
        assert!(hits > 50 && blocked > 50, "{hits} {blocked}");
    }

    #[test]
    fn is_send_and_sync() {
        fn check<T: Send + Sync>() {}
        check::<TriangleBvh>();
    }
}
