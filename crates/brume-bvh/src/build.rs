//! Building both hierarchies: PLOC clustering with guaranteed progress, then obvhs's
//! reinsertion optimiser and the CWBVH conversion (`crate::wide`, obvhs's output computed in
//! parallel).
//!
//! obvhs's own PLOC builder is quadratic on degenerate input: with equal merge costs (10k
//! coincident triangles; nested boxes sharing a corner) every cluster's nearest neighbour
//! is the next one along the Morton order, almost no pair of clusters agrees, and a pass
//! merges one pair — n passes of O(n) each (3.3 s for 10k, > 30 s for 100k). The binary
//! tree is then a chain of depth ~n, deeper than the 32 entries of obvhs's CWBVH traversal
//! stack, which silently drops node groups once full.
//!
//! This builder is the same algorithm (Meister & Bittner, "Parallel Locally-Ordered
//! Clustering for Bounding Volume Hierarchy Construction", 2018) with two changes:
//!
//! * **A strict total order on candidate pairs**: cost (surface area of the union), then
//!   index distance, then pairs `(2k, 2k + 1)` first, then the lower index. It is
//!   symmetric, so the globally cheapest pair always agrees (every pass merges), and a run
//!   of equal clusters pairs up `(0,1), (2,3), ...` in one pass.
//! * **A progress guarantee**: a pass that would merge fewer than `1 / MIN_MERGE_FRACTION` of
//!   the clusters also pairs the clusters left over, in order. Every pass then removes at least
//!   an eighth of the clusters, so there are at most `log(n) / log(8/7)` passes, the total
//!   work is bounded by `2 W · 8 n` cost evaluations (`W` = search radius), and the tree's
//!   depth by the number of passes.
//!
//! Should the converted CWBVH still be deeper than obvhs's traversal stack allows (the
//! reinsertion optimiser may deepen a tree), it is rebuilt as a balanced tree over the
//! Morton order (binary depth `ceil(log2 n)`), which always fits.
//!
//! The tree's shape never changes an answer (hits are exact and ties broken by primitive
//! id), only the speed; the build is deterministic on any thread count.

use glam::{DVec3, Vec3A};
use obvhs::aabb::Aabb;
use obvhs::bvh2::{Bvh2, node::Bvh2Node, reinsertion::ReinsertionOptimizer};
use obvhs::cwbvh::CwBvh;
use obvhs::ploc::morton::morton_encode_u64_unorm;
use rayon::prelude::*;

/// Search radius of the clustering passes (obvhs's `PlocSearchDistance::Medium`).
const SEARCH_RADIUS: usize = 14;
/// The first passes search only the immediate neighbours (obvhs's `search_depth_threshold`
/// of its medium preset): most pairs found there are obvious.
const NARROW_PASSES: u32 = 3;
/// A pass merging fewer than `count / MIN_MERGE_FRACTION` pairs also pairs its leftovers.
pub(crate) const MIN_MERGE_FRACTION: usize = 8;
/// obvhs's reinsertion batch ratio (medium preset).
const REINSERTION_RATIO: f32 = 0.05;
/// obvhs's CWBVH traversal stack holds 32 node groups (`TRAVERSAL_STACK_SIZE`): the wide
/// tree's depth must stay below it.
pub(crate) const MAX_WIDE_DEPTH: u32 = 31;
/// From this many clusters on, the neighbour search of a pass runs on rayon's pool.
const PARALLEL_MIN: usize = 4096;

/// What a build did, for tests and benchmarks (work counters, not times).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BuildStats {
    /// Primitives in the hierarchy.
    pub primitives: usize,
    /// Clustering passes.
    pub passes: u32,
    /// Passes that paired their leftovers to guarantee progress.
    pub forced_passes: u32,
    /// Cluster-pair cost evaluations over all passes.
    pub cost_evaluations: u64,
    /// Depth of the binary tree out of clustering (a single leaf has depth 0).
    pub binary_depth: u32,
    /// Depth of the final wide tree (root: 0).
    pub wide_depth: u32,
    /// Whether the clustered tree was replaced by the balanced one (too deep).
    pub balanced_fallback: bool,
}

/// Builds a CWBVH over `boxes` (finite); leaf primitive indices are indices into `boxes`.
pub(crate) fn build(boxes: &[Aabb]) -> (CwBvh, BuildStats) {
    let mut stats = BuildStats {
        primitives: boxes.len(),
        ..BuildStats::default()
    };
    if boxes.is_empty() {
        return (CwBvh::default(), stats);
    }
    let order = morton_order(boxes);
    let mut bvh2 = cluster(boxes, &order, &mut stats);
    // The optimiser panics on a NaN area (possible only with an infinite extent).
    if bvh2.nodes[0].aabb().half_area().is_finite() {
        ReinsertionOptimizer::default().run(&mut bvh2, REINSERTION_RATIO, None);
    }
    let mut cwbvh = crate::wide::to_cwbvh(&bvh2);
    stats.wide_depth = wide_depth(&cwbvh);
    if stats.wide_depth > MAX_WIDE_DEPTH {
        cwbvh = crate::wide::to_cwbvh(&balanced(boxes, &order));
        stats.wide_depth = wide_depth(&cwbvh);
        stats.balanced_fallback = true;
    }
    (cwbvh, stats)
}

/// Primitive indices sorted by the Morton code of their box centres (ties by index).
pub(crate) fn morton_order(boxes: &[Aabb]) -> Vec<u32> {
    // min and max are exact, so the parallel reduction is the sequential one.
    let total = boxes
        .par_iter()
        .fold(Aabb::empty, |total, b| total.union(b))
        .reduce(Aabb::empty, |a, b| a.union(&b));
    let lo = total.min.as_dvec3();
    let extent = (total.max - total.min).as_dvec3();
    let scale = DVec3::select(extent.cmpgt(DVec3::ZERO), extent.recip(), DVec3::ZERO);
    let mut keys: Vec<(u64, u32)> = boxes
        .par_iter()
        .enumerate()
        .map(|(i, b)| {
            let centre = (b.center().as_dvec3() - lo) * scale;
            (morton_encode_u64_unorm(centre.clamp(DVec3::ZERO, DVec3::ONE)), i as u32)
        })
        .collect();
    // Keys are unique (the index), so the unstable sort is deterministic.
    keys.par_sort_unstable();
    keys.into_iter().map(|(_, i)| i).collect()
}

/// The union's half surface area: the clustering cost of merging `a` and `b`.
#[inline]
fn merge_cost(a: &Aabb, b: &Aabb) -> f32 {
    a.union(b).half_area()
}

/// The strict total order on the pair `{i, j}` after cost (see the module docs): smaller
/// wins. Symmetric in `i` and `j`.
#[inline]
fn pair_rank(i: usize, j: usize) -> (usize, usize, usize) {
    let (lo, hi) = if i < j { (i, j) } else { (j, i) };
    (hi - lo, lo & 1, lo)
}

/// Clusters per chunk of the neighbour search.
const CHUNK: usize = 4096;

/// The cheapest partner of every cluster within `radius` (by cost, then [`pair_rank`]),
/// into `best`; returns the number of pair costs computed.
///
/// Each pair's cost is computed once and offered to both clusters (the search of a
/// cluster and of its neighbour share it). Chunks of [`CHUNK`] clusters run in parallel;
/// a chunk also computes the pairs that reach into it from the `radius` clusters before
/// it. Every cluster sees its candidates in increasing index order, as a search of its
/// own window would, so the result is the same for any chunking or thread count.
fn best_partners(clusters: &[Bvh2Node], radius: usize, best: &mut Vec<usize>) -> u64 {
    let count = clusters.len();
    best.clear();
    best.resize(count, usize::MAX);
    let chunk = |(c, out): (usize, &mut [usize])| -> u64 {
        let (a, b) = (c * CHUNK, c * CHUNK + out.len());
        let mut best_cost = vec![f32::INFINITY; out.len()];
        // Costs are finite for finite boxes, so `<` and `==` make a total order (a NaN cost
        // is never preferred; the progress guarantee does not depend on the order).
        let mut offer = |x: usize, y: usize, cost: f32| {
            let k = x - a;
            let current = out[k];
            if current == usize::MAX || cost < best_cost[k] || (cost == best_cost[k] && pair_rank(x, y) < pair_rank(x, current)) {
                out[k] = y;
                best_cost[k] = cost;
            }
        };
        let mut evaluations = 0;
        for i in a.saturating_sub(radius)..b {
            let aabb = clusters[i].aabb();
            for (j, other) in clusters.iter().enumerate().take((i + radius + 1).min(count)).skip((i + 1).max(a)) {
                let cost = merge_cost(aabb, other.aabb());
                evaluations += 1;
                if i >= a {
                    offer(i, j, cost);
                }
                if j < b {
                    offer(j, i, cost);
                }
            }
        }
        evaluations
    };
    if count >= PARALLEL_MIN {
        best.par_chunks_mut(CHUNK).enumerate().map(chunk).sum()
    } else {
        best.chunks_mut(CHUNK).enumerate().map(chunk).sum()
    }
}

/// Bottom-up clustering into obvhs's binary layout: root at 0, the two children of an inner
/// node at `first_index` and `first_index + 1`, leaves pointing into `primitive_indices`
/// (the identity).
pub(crate) fn cluster(boxes: &[Aabb], order: &[u32], stats: &mut BuildStats) -> Bvh2 {
    let n = boxes.len();
    let mut nodes = vec![Bvh2Node::default(); 2 * n - 1];
    let mut clusters: Vec<Bvh2Node> = order.iter().map(|&i| Bvh2Node::new(boxes[i as usize], 1, i)).collect();
    let mut depths: Vec<u32> = vec![0; n];
    let mut next: Vec<Bvh2Node> = Vec::with_capacity(n);
    let mut next_depths: Vec<u32> = Vec::with_capacity(n);
    let mut best: Vec<usize> = Vec::with_capacity(n);
    let mut insert = nodes.len();
    while clusters.len() > 1 {
        let count = clusters.len();
        let radius = if stats.passes < NARROW_PASSES { 1 } else { SEARCH_RADIUS };
        stats.cost_evaluations += best_partners(&clusters, radius, &mut best);
        let mutual = |i: usize| best[best[i]] == i;
        let merges = (0..count).filter(|&i| best[i] > i && mutual(i)).count();
        let forced = merges * MIN_MERGE_FRACTION < count;
        stats.passes += 1;
        stats.forced_passes += u32::from(forced);

        next.clear();
        next_depths.clear();
        let mut merge = |a: usize, b: usize, next: &mut Vec<Bvh2Node>, next_depths: &mut Vec<u32>| {
            insert -= 2;
            nodes[insert] = clusters[a];
            nodes[insert + 1] = clusters[b];
            next.push(Bvh2Node::new(clusters[a].aabb().union(clusters[b].aabb()), 0, insert as u32));
            next_depths.push(depths[a].max(depths[b]) + 1);
        };
        let mut pending: Option<usize> = None;
        for i in 0..count {
            if mutual(i) {
                if best[i] > i {
                    merge(i, best[i], &mut next, &mut next_depths);
                }
            } else if forced {
                match pending.take() {
                    Some(k) => merge(k, i, &mut next, &mut next_depths),
                    None => pending = Some(i),
                }
            } else {
                next.push(clusters[i]);
                next_depths.push(depths[i]);
            }
        }
        if let Some(k) = pending {
            next.push(clusters[k]);
            next_depths.push(depths[k]);
        }
        std::mem::swap(&mut clusters, &mut next);
        std::mem::swap(&mut depths, &mut next_depths);
    }
    debug_assert_eq!(insert, 1);
    nodes[0] = clusters[0];
    stats.binary_depth = depths[0];
    finish(nodes, n, stats.binary_depth)
}

/// A balanced binary tree over the Morton order: median splits, depth `ceil(log2 n)`.
pub(crate) fn balanced(boxes: &[Aabb], order: &[u32]) -> Bvh2 {
    let n = order.len();
    let mut nodes = vec![Bvh2Node::default(); 2 * n - 1];
    // (node slot, range of `order`); children are allocated in pairs after their parent.
    let mut stack = vec![(0usize, 0usize, n)];
    let mut next_free = 1;
    let mut depth = 0u32;
    let mut slot_depth = vec![0u32; 2 * n - 1];
    while let Some((slot, begin, end)) = stack.pop() {
        depth = depth.max(slot_depth[slot]);
        if end - begin == 1 {
            let i = order[begin];
            nodes[slot] = Bvh2Node::new(boxes[i as usize], 1, i);
            continue;
        }
        let mut aabb = Aabb::empty();
        for &i in &order[begin..end] {
            aabb = aabb.union(&boxes[i as usize]);
        }
        let first = next_free;
        next_free += 2;
        nodes[slot] = Bvh2Node::new(aabb, 0, first as u32);
        slot_depth[first] = slot_depth[slot] + 1;
        slot_depth[first + 1] = slot_depth[slot] + 1;
        let middle = begin + (end - begin) / 2;
        stack.push((first, begin, middle));
        stack.push((first + 1, middle, end));
    }
    finish(nodes, n, depth)
}

fn finish(nodes: Vec<Bvh2Node>, n: usize, depth: u32) -> Bvh2 {
    Bvh2 {
        nodes,
        primitive_indices: (0..n as u32).collect(),
        max_depth: obvhs::bvh2::DEFAULT_MAX_STACK_DEPTH.max(depth as usize + 1),
        children_are_ordered_after_parents: true,
        ..Bvh2::default()
    }
}

/// Depth of a CWBVH (the root alone: 0): the traversal stack needs one entry per level.
fn wide_depth(bvh: &CwBvh) -> u32 {
    if bvh.nodes.is_empty() {
        return 0;
    }
    let mut deepest = 0;
    let mut stack = vec![(0usize, 0u32)];
    while let Some((index, depth)) = stack.pop() {
        deepest = deepest.max(depth);
        let Some(node) = bvh.nodes.get(index) else { continue };
        for child in 0..node.imask.count_ones() as usize {
            stack.push((node.child_base_idx as usize + child, depth + 1));
        }
    }
    deepest
}

/// The box of a triangle (f32 vertices).
pub(crate) fn triangle_box(triangle: &[glam::Vec3; 3]) -> Aabb {
    let [a, b, c] = triangle.map(Vec3A::from);
    Aabb::new(a.min(b).min(c), a.max(b).max(c))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use glam::Vec3A;

    /// Deterministic pseudo-random boxes (SplitMix64), some coincident.
    pub(crate) fn boxes(n: usize) -> Vec<Aabb> {
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut unit = move || {
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
        };
        (0..n)
            .map(|i| {
                if i % 3 == 0 {
                    return Aabb::new(Vec3A::ZERO, Vec3A::ONE);
                }
                let lo = Vec3A::new(unit(), unit(), unit()) * 10.0;
                Aabb::new(lo, lo + Vec3A::new(unit(), unit(), unit()))
            })
            .collect()
    }

    #[test]
    fn clustered_and_balanced_trees_are_valid_obvhs_layouts() {
        for n in [1usize, 2, 3, 7, 1000, 5000] {
            let boxes = boxes(n);
            let order = morton_order(&boxes);
            let mut stats = BuildStats::default();
            let clustered = cluster(&boxes, &order, &mut stats);
            clustered.validate(&boxes, false, true);
            assert!(stats.binary_depth <= stats.passes, "{n}: {stats:?}");
            let balanced = balanced(&boxes, &order);
            balanced.validate(&boxes, false, true);
            let cwbvh = crate::wide::to_cwbvh(&balanced);
            cwbvh.validate(&boxes, false);
            // A balanced tree: binary depth ceil(log2 n), never a deeper wide tree.
            let log2 = usize::BITS - (n - 1).leading_zeros();
            assert!(wide_depth(&cwbvh) <= log2, "{n}");
            let (built, stats) = build(&boxes);
            built.validate(&boxes, false);
            assert_eq!(stats.wide_depth, wide_depth(&built));
            assert!(!stats.balanced_fallback);
        }
    }
}
