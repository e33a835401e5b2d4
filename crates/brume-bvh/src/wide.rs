//! Conversion of the binary tree into obvhs's compressed wide layout (CWBVH8), in parallel.
//!
//! This replaces obvhs's `bvh2_to_cwbvh` (Ylitie, Karras and Laine, "Efficient Incoherent
//! Ray Traversal on GPUs Through Compressed Wide BVHs", 2017: a cost table choosing which
//! binary nodes become wide nodes, leaves of up to three primitives, children ordered by
//! octant) with the **same output, node for node and index for index** (the tests compare
//! the two on clustered, reinserted and balanced trees), computed differently:
//!
//! * obvhs's conversion is sequential and recursive on both passes, and keeps a 56-byte
//!   cost/decision table per binary node (112 MB for 1M triangles, zeroed first). It was
//!   26% of a 1-thread build of the bench's 1M-triangle mesh and all of it sequential, so
//!   two threads could not get the build under its goal (`benches/README.md`).
//! * Here the cost pass runs bottom-up on rayon's pool (subtrees in parallel near the root,
//!   an explicit-stack post-order below), and keeps costs only on the way up: what the
//!   layout pass needs per binary node is 7 bytes of decisions, the number of wide nodes
//!   and of primitives under it (16 bytes side by side, in relaxed atomics so that parallel
//!   subtrees can fill one table without `unsafe`). Knowing those counts, the layout pass places
//!   every subtree at its final position directly, so subtrees are written in parallel
//!   into disjoint slices of the output (obvhs's depth-first layout: a wide node's interior
//!   children contiguous, then their subtrees in slot order; its leaves' primitives, then
//!   its children's).
//!
//! The arithmetic (costs, quantisation, child order) is obvhs's, operation for operation,
//! so the nodes are bit-identical. Two differences, both on input where obvhs panics or
//! reads another node's decisions: when every cost sum overflows to infinity (boxes near
//! the f32 range), the split is the first one (`0 + 6`), and a child whose octant costs
//! are all infinite takes the first free slot.

use std::sync::atomic::{AtomicU64, Ordering::Relaxed};

use glam::{UVec3, Vec3A};
use obvhs::{
    aabb::Aabb,
    bvh2::Bvh2,
    cwbvh::{CwBvh, node::CwBvhNode},
};
use rayon::prelude::*;

use crate::huge::HugeBuf;

/// obvhs's cost of a primitive in a leaf, relative to a node's (its `PRIM_COST`).
const PRIM_COST: f32 = 0.3;
/// obvhs's quantisation step: 1 / 255.
const DENOM: f32 = 1.0 / 255.0;
/// At most three primitives per leaf (the unary count in a child's meta byte).
const MAX_LEAF: u32 = 3;

const LEAF: u8 = 0;
const INTERNAL: u8 = 1;
const DISTRIBUTE: u8 = 2;

/// Subtrees of the cost pass run in parallel down to this binary depth.
const PARALLEL_DEPTH: u32 = 12;
/// A wide subtree with at least this many nodes lays its children out in parallel.
const PARALLEL_NODES: u32 = 2048;

/// One slot of a node's decision table, packed: kind (bits 6-7), then the slots of the
/// left (bits 3-5) and the right child (bits 0-2) that it distributes to.
#[inline(always)]
fn pack(kind: u8, left: usize, right: usize) -> u8 {
    kind << 6 | (left as u8) << 3 | right as u8
}

#[inline(always)]
fn kind(decision: u8) -> u8 {
    decision >> 6
}

#[inline(always)]
fn left(decision: u8) -> usize {
    usize::from(decision >> 3 & 7)
}

#[inline(always)]
fn right(decision: u8) -> usize {
    usize::from(decision & 7)
}

/// What the cost pass hands a node's parent.
#[derive(Clone, Copy)]
struct Record {
    /// Cost of the subtree as slot counts 1..=7 (obvhs's table).
    cost: [f32; 7],
    decision: [u8; 7],
    /// Wide nodes (with their subtrees) made from the children that slot `i` gives.
    wide: [u32; 7],
    /// Primitives under the node.
    leaves: u32,
}

/// Per binary node, what the layout pass reads: the 7 decisions, and the wide nodes and
/// primitives under it, side by side (one cache line per node visited).
struct Tables {
    entries: Vec<[AtomicU64; 2]>,
}

impl Tables {
    fn decision(&self, node: u32, slot: usize) -> u8 {
        (self.entries[node as usize][0].load(Relaxed) >> (8 * slot)) as u8
    }

    /// `(wide nodes below, primitives below)` of `node` as a wide node.
    fn counts(&self, node: u32) -> (u32, u32) {
        let packed = self.entries[node as usize][1].load(Relaxed);
        (packed as u32, (packed >> 32) as u32)
    }

    fn store(&self, node: u32, record: &Record) {
        let decisions = record
            .decision
            .iter()
            .enumerate()
            .fold(0u64, |packed, (slot, &d)| packed | u64::from(d) << (8 * slot));
        let entry = &self.entries[node as usize];
        entry[0].store(decisions, Relaxed);
        entry[1].store(u64::from(record.wide[0]) | u64::from(record.leaves) << 32, Relaxed);
    }
}

/// `bvh2_to_cwbvh(bvh2, 3, true, false)`: leaves of up to 3 primitives, children ordered
/// by octant, no exact node boxes. Every leaf of `bvh2` holds one primitive.
#[cfg(test)]
pub(crate) fn to_cwbvh(bvh2: &Bvh2) -> CwBvh {
    let (nodes, mut cwbvh) = convert(bvh2);
    cwbvh.nodes = nodes.to_vec();
    cwbvh
}

/// obvhs's `bvh2_to_cwbvh(bvh2, 3, true, false)` (as `to_cwbvh`) with the nodes apart, in
/// a [`HugeBuf`] (the returned `CwBvh` has none).
pub(crate) fn convert(bvh2: &Bvh2) -> (HugeBuf<CwBvhNode>, CwBvh) {
    if bvh2.nodes.is_empty() {
        return (HugeBuf::default(), CwBvh::default());
    }
    let n = bvh2.nodes.len();
    // Zeroed (`calloc`, no fill): the cost pass stores every entry before any is read.
    let tables = Tables {
        entries: bytemuck::zeroed_vec(n),
    };
    let root = cost_parallel(bvh2, &tables, 0, 0);
    // Zeroed memory is `CwBvhNode::default()`; every node is written below anyway.
    let mut nodes = HugeBuf::<CwBvhNode>::zeroed(1 + root.wide[0] as usize);
    let mut primitive_indices = vec![0u32; root.leaves as usize];
    let (root_node, descendants) = nodes.split_at_mut(1);
    let layout = Layout { bvh2, tables: &tables };
    layout.subtree(
        Task {
            binary: 0,
            index: 0,
            child_base: 1,
            prim_base: 0,
        },
        &mut root_node[0],
        descendants,
        &mut primitive_indices,
    );
    let cwbvh = CwBvh {
        nodes: Vec::new(),
        primitive_indices,
        total_aabb: *bvh2.nodes[0].aabb(),
        exact_node_aabbs: None,
        uses_spatial_splits: bvh2.uses_spatial_splits,
    };
    (nodes, cwbvh)
}

fn leaf_record(aabb: &Aabb) -> Record {
    Record {
        cost: [aabb.half_area() * 1.0 * PRIM_COST; 7],
        decision: [pack(LEAF, 0, 0); 7],
        wide: [0; 7],
        leaves: 1,
    }
}

/// obvhs's `calculate_cost_impl` for an interior node from its children's records.
fn combine(aabb: &Aabb, l: &Record, r: &Record) -> Record {
    let half_area = aabb.half_area();
    let leaves = l.leaves + r.leaves;
    let mut cost = [0f32; 7];
    let mut decision = [0u8; 7];

    let cost_leaf = if leaves <= MAX_LEAF {
        (leaves as f32) * half_area * PRIM_COST
    } else {
        f32::INFINITY
    };
    let mut best = f32::INFINITY;
    let mut split = None;
    for k in 0..7 {
        let c = l.cost[k] + r.cost[6 - k];
        if c < best {
            best = c;
            split = Some(k);
        }
    }
    let k = split.unwrap_or(0);
    let cost_internal = best + half_area;
    if cost_leaf < cost_internal {
        (cost[0], decision[0]) = (cost_leaf, pack(LEAF, k, 6 - k));
    } else {
        (cost[0], decision[0]) = (cost_internal, pack(INTERNAL, k, 6 - k));
    }
    for i in 1..7 {
        let mut best = cost[i - 1];
        let mut split = None;
        for k in 0..i {
            let c = l.cost[k] + r.cost[i - k - 1];
            if c < best {
                best = c;
                split = Some(k);
            }
        }
        (cost[i], decision[i]) = match split {
            Some(k) => (best, pack(DISTRIBUTE, k, i - k - 1)),
            None => (cost[i - 1], decision[i - 1]),
        };
    }
    // The wide nodes that the children of each slot bring: a distributing child's own
    // count at its slot, an interior child itself and its subtree, a leaf nothing.
    let part = |child: &Record, slot: usize| {
        if kind(child.decision[slot]) == DISTRIBUTE {
            child.wide[slot]
        } else if kind(child.decision[0]) == INTERNAL {
            1 + child.wide[0]
        } else {
            0
        }
    };
    let wide = std::array::from_fn(|i| part(l, left(decision[i])) + part(r, right(decision[i])));
    Record {
        cost,
        decision,
        wide,
        leaves,
    }
}

/// The cost pass over the subtree of `node` (at binary depth `depth`), subtrees in parallel.
fn cost_parallel(bvh2: &Bvh2, tables: &Tables, node: u32, depth: u32) -> Record {
    let binary = &bvh2.nodes[node as usize];
    if depth >= PARALLEL_DEPTH || binary.is_leaf() {
        return cost_sequential(bvh2, tables, node);
    }
    let first = binary.first_index;
    let (l, r) = rayon::join(
        || cost_parallel(bvh2, tables, first, depth + 1),
        || cost_parallel(bvh2, tables, first + 1, depth + 1),
    );
    let record = combine(binary.aabb(), &l, &r);
    tables.store(node, &record);
    record
}

/// The cost pass over the subtree of `node`: post-order on an explicit stack (a binary
/// tree may be deep).
fn cost_sequential(bvh2: &Bvh2, tables: &Tables, node: u32) -> Record {
    let mut todo = vec![(node, false)];
    let mut done: Vec<Record> = Vec::new();
    while let Some((index, expanded)) = todo.pop() {
        let binary = &bvh2.nodes[index as usize];
        let record = if binary.is_leaf() {
            leaf_record(binary.aabb())
        } else if !expanded {
            todo.push((index, true));
            todo.push((binary.first_index + 1, false));
            todo.push((binary.first_index, false));
            continue;
        } else {
            let (Some(r), Some(l)) = (done.pop(), done.pop()) else {
                unreachable!("both children are done before their parent")
            };
            combine(binary.aabb(), &l, &r)
        };
        tables.store(index, &record);
        done.push(record);
    }
    done.pop().unwrap_or_else(|| unreachable!("the subtree's root is done"))
}

/// A wide node to write: its binary node, its own index, where its interior children and
/// its primitives begin (global indices).
#[derive(Clone, Copy)]
struct Task {
    binary: u32,
    index: u32,
    child_base: u32,
    prim_base: u32,
}

struct Layout<'a> {
    bvh2: &'a Bvh2,
    tables: &'a Tables,
}

impl Layout<'_> {
    /// obvhs's `get_children`: the binary nodes that become the children of a wide node
    /// made from `node` when it is expanded at `slot`.
    fn children(&self, node: u32, slot: usize, out: &mut [u32; 8], count: &mut usize) {
        let binary = &self.bvh2.nodes[node as usize];
        if binary.is_leaf() {
            out[*count] = node;
            *count += 1;
            return;
        }
        let decision = self.tables.decision(node, slot);
        for (child, child_slot) in [(binary.first_index, left(decision)), (binary.first_index + 1, right(decision))] {
            if kind(self.tables.decision(child, child_slot)) == DISTRIBUTE {
                self.children(child, child_slot, out, count);
            } else {
                out[*count] = child;
                *count += 1;
            }
        }
    }

    /// obvhs's `order_children`: children into the slots whose octant direction they lie
    /// farthest against (greedy assignment of the cheapest pair first).
    fn order(&self, node: u32, children: &mut [u32; 8], count: usize) {
        let p = self.bvh2.nodes[node as usize].aabb().center();
        // The costs of child `c` at slot `s` at `8 c + s`, each computed once; a pair taken
        // out of the search (its child assigned or its slot filled) is NaN, never below the
        // minimum. The search is obvhs's: the first strictly smallest cost below `f32::MAX`
        // in (child, slot) order.
        let mut cost = [f32::NAN; 64];
        for c in 0..count {
            let v = self.bvh2.nodes[children[c] as usize].aabb().center() - p;
            for s in 0..8 {
                cost[8 * c + s] = octant_direction(s).dot(v);
            }
        }
        let mut assignment = [usize::MAX; 8];
        let mut filled = [false; 8];
        loop {
            // The smallest cost (`f32::min` skips NaN), lane by lane first, then its first
            // position: ties and zeros of either sign go to the first, as with `<`.
            let mut lanes = [f32::MAX; 8];
            for row in cost[..8 * count].chunks_exact(8) {
                for (lane, &x) in lanes.iter_mut().zip(row) {
                    *lane = lane.min(x);
                }
            }
            let min_cost = lanes.iter().copied().fold(f32::MAX, f32::min);
            // Never NaN: `f32::min` returns the other operand.
            if min_cost >= f32::MAX {
                break;
            }
            let Some(min) = cost.iter().position(|&x| x == min_cost) else {
                unreachable!("the minimum is one of the costs")
            };
            let (min_child, min_slot) = (min / 8, min % 8);
            filled[min_slot] = true;
            assignment[min_child] = min_slot;
            cost[8 * min_child..8 * min_child + 8].fill(f32::NAN);
            for c in 0..count {
                cost[8 * c + min_slot] = f32::NAN;
            }
        }
        // Children whose costs are all infinite or NaN (obvhs panics): first free slots.
        for slot in assignment.iter_mut().take(count) {
            if *slot == usize::MAX {
                let free = filled.iter().position(|&f| !f).unwrap_or(0);
                filled[free] = true;
                *slot = free;
            }
        }
        let original = std::mem::replace(children, [u32::MAX; 8]);
        for c in 0..count {
            children[assignment[c]] = original[c];
        }
    }

    /// Fills the wide node of `task` (obvhs's `convert_to_cwbvh_impl` without the
    /// recursion) and its leaves' primitives (`prims` from the node's `prim_base`); returns
    /// its interior children as tasks, in slot order.
    fn node(&self, task: Task, out: &mut CwBvhNode, prims: &mut [u32]) -> ([Task; 8], usize) {
        let aabb = self.bvh2.nodes[task.binary as usize].aabb();
        let mut node = CwBvhNode::default();
        let node_p = aabb.min;
        node.p = node_p.into();
        let e = ((aabb.max - aabb.min).max(Vec3A::splat(1e-20)) * DENOM).log2().ceil().exp2();
        let rcp_e = 1.0 / e;
        let e = UVec3::new(e.x.to_bits() >> 23, e.y.to_bits() >> 23, e.z.to_bits() >> 23);
        node.e = [e.x as u8, e.y as u8, e.z as u8];

        let mut children = [u32::MAX; 8];
        let mut count = 0;
        self.children(task.binary, 0, &mut children, &mut count);
        self.order(task.binary, &mut children, count);

        node.primitive_base_idx = task.prim_base;
        node.child_base_idx = task.child_base;
        let mut interior = [task; 8];
        let mut n_interior = 0;
        let mut prim = 0u32;
        for (i, &child) in children.iter().enumerate() {
            if child == u32::MAX {
                continue;
            }
            let child_aabb = self.bvh2.nodes[child as usize].aabb();
            let child_min = ((child_aabb.min - node_p) * rcp_e).floor().clamp(Vec3A::ZERO, Vec3A::splat(255.0));
            let child_max = ((child_aabb.max - node_p) * rcp_e).ceil().clamp(Vec3A::ZERO, Vec3A::splat(255.0));
            node.child_min_x[i] = child_min.x as u8;
            node.child_min_y[i] = child_min.y as u8;
            node.child_min_z[i] = child_min.z as u8;
            node.child_max_x[i] = child_max.x as u8;
            node.child_max_y[i] = child_max.y as u8;
            node.child_max_z[i] = child_max.z as u8;
            if kind(self.tables.decision(child, 0)) == INTERNAL && !self.bvh2.nodes[child as usize].is_leaf() {
                node.imask |= 1 << i;
                node.child_meta[i] = (24 + i as u8) | 0b0010_0000;
                interior[n_interior] = Task {
                    binary: child,
                    index: task.child_base + n_interior as u32,
                    child_base: 0,
                    prim_base: 0,
                };
                n_interior += 1;
            } else {
                let first = prim;
                self.primitives(child, prims, &mut prim);
                let count = prim - first;
                debug_assert!((1..=MAX_LEAF).contains(&count));
                node.child_meta[i] = first as u8 | (((1u8 << count) - 1) << 5);
            }
        }
        // Interior children's subtrees follow them, in slot order; their primitives follow
        // this node's own.
        let mut child_base = task.child_base + n_interior as u32;
        let mut prim_base = task.prim_base + prim;
        for child in &mut interior[..n_interior] {
            let (wide, leaves) = self.tables.counts(child.binary);
            child.child_base = child_base;
            child.prim_base = prim_base;
            child_base += wide;
            prim_base += leaves;
        }
        *out = node;
        (interior, n_interior)
    }

    /// The primitives under binary node `node` (at most three), left to right, from
    /// `prims[*next]` on.
    fn primitives(&self, node: u32, prims: &mut [u32], next: &mut u32) {
        let mut stack = [0u32; 4];
        let mut depth = 1;
        stack[0] = node;
        while depth > 0 {
            depth -= 1;
            let binary = &self.bvh2.nodes[stack[depth] as usize];
            if binary.is_leaf() {
                debug_assert_eq!(binary.prim_count, 1);
                prims[*next as usize] = self.bvh2.primitive_indices[binary.first_index as usize];
                *next += 1;
            } else if depth + 2 <= stack.len() {
                stack[depth] = binary.first_index + 1;
                stack[depth + 1] = binary.first_index;
                depth += 2;
            }
        }
    }

    /// Writes the subtree of `task`: its node into `out`, its descendants into
    /// `descendants` (from `task.child_base` on), its primitives into `prims` (from
    /// `task.prim_base` on).
    fn subtree(&self, task: Task, out: &mut CwBvhNode, descendants: &mut [CwBvhNode], prims: &mut [u32]) {
        if (descendants.len() as u32) < PARALLEL_NODES {
            return self.subtree_sequential(task, out, descendants, prims);
        }
        let (interior, n) = self.node(task, out, prims);
        let own: u32 = interior[..n]
            .first()
            .map_or(prims.len() as u32, |child| child.prim_base - task.prim_base);
        let (children_out, mut rest) = descendants.split_at_mut(n);
        let (_, mut rest_prims) = prims.split_at_mut(own as usize);
        let mut jobs = Vec::with_capacity(n);
        for (child, child_out) in interior[..n].iter().zip(children_out) {
            let (wide, leaves) = self.tables.counts(child.binary);
            let (mine, others) = rest.split_at_mut(wide as usize);
            let (mine_prims, other_prims) = rest_prims.split_at_mut(leaves as usize);
            jobs.push((*child, child_out, mine, mine_prims));
            (rest, rest_prims) = (others, other_prims);
        }
        jobs.into_par_iter()
            .for_each(|(child, child_out, mine, mine_prims)| self.subtree(child, child_out, mine, mine_prims));
    }

    /// [`Self::subtree`] on an explicit stack, in place.
    fn subtree_sequential(&self, task: Task, out: &mut CwBvhNode, descendants: &mut [CwBvhNode], prims: &mut [u32]) {
        let (node_base, prim_base) = (task.child_base, task.prim_base);
        let mut todo = vec![task];
        while let Some(task) = todo.pop() {
            // The subtree's root is the only node before `node_base` (its parent placed it).
            let target = if task.index < node_base {
                &mut *out
            } else {
                &mut descendants[(task.index - node_base) as usize]
            };
            let (interior, n) = self.node(task, target, &mut prims[(task.prim_base - prim_base) as usize..]);
            todo.extend_from_slice(&interior[..n]);
        }
    }
}

/// obvhs's octant directions: slot `s` has `-1` on x, y, z for bits 2, 1, 0 of `s`.
fn octant_direction(s: usize) -> Vec3A {
    let sign = |bit: usize| if s & bit != 0 { -1.0 } else { 1.0 };
    Vec3A::new(sign(0b100), sign(0b010), sign(0b001))
}

#[cfg(test)]
mod tests {
    use super::*;
    use obvhs::bvh2::reinsertion::ReinsertionOptimizer;
    use obvhs::cwbvh::bvh2_to_cwbvh::bvh2_to_cwbvh;

    fn same(bvh2: &Bvh2, what: &str) {
        let ours = to_cwbvh(bvh2);
        let theirs = bvh2_to_cwbvh(bvh2, 3, true, false);
        assert_eq!(ours.nodes.len(), theirs.nodes.len(), "{what}");
        for (i, (a, b)) in ours.nodes.iter().zip(&theirs.nodes).enumerate() {
            assert!(a == b, "{what}: node {i}\n{a:?}\n{b:?}");
        }
        assert_eq!(ours.primitive_indices, theirs.primitive_indices, "{what}");
        assert_eq!(ours.total_aabb, theirs.total_aabb, "{what}");
    }

    /// The conversion gives obvhs's CWBVH exactly, on clustered trees before and after
    /// reinsertion and on balanced trees, small (root a leaf; leaves of 1-3) and large
    /// (subtrees laid out in parallel).
    #[test]
    fn equals_obvhs_conversion() {
        // Nested boxes make a deep, lopsided tree.
        let nested: Vec<Aabb> = (0..5000).map(|i| Aabb::new(Vec3A::ZERO, Vec3A::splat(i as f32 + 1.0))).collect();
        for n in [1usize, 2, 3, 4, 5, 9, 100, 1000, 20_000, 0] {
            let boxes = if n == 0 { nested.clone() } else { crate::build::tests::boxes(n) };
            let order = crate::build::morton_order(&boxes);
            let mut stats = crate::build::BuildStats::default();
            let mut clustered = crate::build::cluster(&boxes, &order, &mut stats);
            same(&clustered, &format!("clustered {n}"));
            same(&crate::build::balanced(&boxes, &order), &format!("balanced {n}"));
            ReinsertionOptimizer::default().run(&mut clustered, 0.05, None);
            same(&clustered, &format!("reinserted {n}"));
        }
    }
}
