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
//!   work is bounded by `W · 8 n` cost evaluations (`W` = search radius; each pair's cost is
//!   computed once, plus `W²/2` per chunk of 4096 clusters at chunk edges), and the tree's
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
use obvhs::cwbvh::{CwBvh, node::CwBvhNode};
use obvhs::ploc::morton::morton_encode_u64_unorm;
use rayon::prelude::*;

use crate::huge::HugeBuf;

/// Search radius of the clustering passes (obvhs's `PlocSearchDistance::Low`). On the
/// bench's 1M-triangle mesh, after reinsertion, radii 2 to 14 give trees within 2% of each
/// other in nodes visited per ray, and the search's cost grows with the radius
/// (`benches/README.md`, session 7).
const SEARCH_RADIUS: usize = 6;
/// The first passes search only the immediate neighbours (obvhs's `search_depth_threshold`
/// of its medium preset): most pairs found there are obvious.
const NARROW_PASSES: u32 = 3;
/// A pass merging fewer than `count / MIN_MERGE_FRACTION` pairs also pairs its leftovers.
pub(crate) const MIN_MERGE_FRACTION: usize = 8;
/// Reinsertion batch ratio (obvhs's `very_fast_build` preset; its medium preset has 0.05).
/// On the bench's mesh 0.05 visits 1% fewer nodes per ray for five times the reinsertion
/// work; no reinsertion at all visits 38% more (`benches/README.md`, session 7).
const REINSERTION_RATIO: f32 = 0.01;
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
    let (nodes, mut cwbvh, stats) = build_wide(boxes);
    cwbvh.nodes = nodes.to_vec();
    (cwbvh, stats)
}

/// [`build`] with the nodes apart, on huge pages (the returned `CwBvh` has no nodes).
pub(crate) fn build_wide(boxes: &[Aabb]) -> (HugeBuf<CwBvhNode>, CwBvh, BuildStats) {
    let mut stats = BuildStats {
        primitives: boxes.len(),
        ..BuildStats::default()
    };
    if boxes.is_empty() {
        return (HugeBuf::default(), CwBvh::default(), stats);
    }
    let order = morton_order(boxes);
    let mut bvh2 = cluster(boxes, &order, &mut stats);
    // The optimiser panics on a NaN area (possible only with an infinite extent).
    if bvh2.nodes[0].aabb().half_area().is_finite() {
        ReinsertionOptimizer::default().run(&mut bvh2, REINSERTION_RATIO, None);
    }
    let (mut nodes, mut cwbvh) = crate::wide::convert(&bvh2);
    stats.wide_depth = wide_depth(&nodes);
    if stats.wide_depth > MAX_WIDE_DEPTH {
        (nodes, cwbvh) = crate::wide::convert(&balanced(boxes, &order));
        stats.wide_depth = wide_depth(&nodes);
        stats.balanced_fallback = true;
    }
    (nodes, cwbvh, stats)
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
    // The code above the index, in one integer: the order of `(code, index)` pairs, with
    // one comparison instead of two.
    let mut keys: Vec<u128> = boxes
        .par_iter()
        .enumerate()
        .map(|(i, b)| {
            let centre = (b.center().as_dvec3() - lo) * scale;
            u128::from(morton_encode_u64_unorm(centre.clamp(DVec3::ZERO, DVec3::ONE))) << 32 | i as u128
        })
        .collect();
    // Keys are unique (the index), so the unstable sort is deterministic.
    keys.par_sort_unstable();
    keys.par_iter().map(|&key| key as u32).collect()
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
    // Every entry is reset by its chunk (in parallel), not here.
    best.truncate(count);
    best.resize(count, usize::MAX);
    let chunk = |(c, out): (usize, &mut [usize])| -> u64 {
        out.fill(usize::MAX);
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

/// What a cluster does in a pass.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Role {
    /// Merges with its mutual partner, which has a higher index.
    Merges,
    /// Merged by its mutual partner (lower index).
    Merged,
    /// No mutual partner: kept for the next pass, or paired in order if the pass is forced.
    Unpaired,
}

/// Counts of one chunk of a pass, before anything is written.
#[derive(Clone, Copy, Default)]
struct ChunkCounts {
    merges: usize,
    unpaired: usize,
    last_unpaired: Option<usize>,
}

/// One chunk's share of a pass: its clusters, the unpaired cluster pending from the chunks
/// before it, its node slots (from global index `base`) and its outputs.
struct ChunkJob<'a> {
    range: std::ops::Range<usize>,
    pending: Option<usize>,
    slots: &'a mut [Bvh2Node],
    base: usize,
    out: &'a mut [Bvh2Node],
    out_depth: &'a mut [u32],
}

/// One pass's merges: mutual pairs merge (into two slots of `nodes` from its end down, in
/// index order); if fewer than `count / MIN_MERGE_FRACTION` would, the unpaired clusters
/// are paired in order too (the last one kept if their number is odd). The next pass's
/// clusters go to `next` in index order. Returns whether the pass was forced.
///
/// In parallel over chunks of [`CHUNK`] clusters: the chunks' counts give each chunk its
/// place in `next` and in `nodes` (and the unpaired cluster left over from the chunks
/// before it), then each chunk writes its own slices. The result is that of one loop over
/// the clusters in order.
fn merge_pass(
    clusters: &[Bvh2Node],
    depths: &[u32],
    best: &[usize],
    nodes: &mut [Bvh2Node],
    next: &mut Vec<Bvh2Node>,
    next_depths: &mut Vec<u32>,
) -> bool {
    let count = clusters.len();
    let role = |i: usize| {
        if best[best[i]] != i {
            Role::Unpaired
        } else if best[i] > i {
            Role::Merges
        } else {
            Role::Merged
        }
    };
    let chunks = count.div_ceil(CHUNK);
    let range = |c: usize| c * CHUNK..((c + 1) * CHUNK).min(count);
    let tally = |c: usize| {
        let mut counts = ChunkCounts::default();
        for i in range(c) {
            match role(i) {
                Role::Merges => counts.merges += 1,
                Role::Merged => {}
                Role::Unpaired => {
                    counts.unpaired += 1;
                    counts.last_unpaired = Some(i);
                }
            }
        }
        counts
    };
    let counts: Vec<ChunkCounts> = if count >= PARALLEL_MIN {
        (0..chunks).into_par_iter().map(tally).collect()
    } else {
        (0..chunks).map(tally).collect()
    };
    let forced = counts.iter().map(|c| c.merges).sum::<usize>() * MIN_MERGE_FRACTION < count;

    // Each chunk's outputs and merges, and the unpaired cluster pending at its start.
    struct Place {
        pending: Option<usize>,
        outputs: usize,
        merges: usize,
    }
    let mut places = Vec::with_capacity(chunks);
    let (mut unpaired, mut last, mut total_outputs, mut total_merges) = (0usize, None, 0usize, 0usize);
    for c in &counts {
        let pending = if forced && unpaired % 2 == 1 { last } else { None };
        let paired = match (forced, pending) {
            (false, _) => 0,
            (true, Some(_)) => c.unpaired.div_ceil(2),
            (true, None) => c.unpaired / 2,
        };
        let kept = if forced { 0 } else { c.unpaired };
        let place = Place {
            pending,
            outputs: c.merges + paired + kept,
            merges: c.merges + paired,
        };
        total_outputs += place.outputs;
        total_merges += place.merges;
        places.push(place);
        unpaired += c.unpaired;
        last = c.last_unpaired.or(last);
    }
    let left_over = if forced && unpaired % 2 == 1 { last } else { None };

    // Every entry is written below: keep what the buffers hold (the pass before last's
    // clusters) rather than zero them first.
    next.resize(total_outputs + usize::from(left_over.is_some()), Bvh2Node::default());
    next_depths.resize(next.len(), 0);
    let insert = nodes.len();
    let (_, mut slots) = nodes.split_at_mut(insert - 2 * total_merges);
    let (mut outs, mut out_depths) = (&mut next[..total_outputs], &mut next_depths[..total_outputs]);
    let mut jobs = Vec::with_capacity(chunks);
    let mut merges_before = 0;
    for (c, place) in places.iter().enumerate() {
        // The merges of later chunks take lower slots: this chunk's are at the top.
        let (lower, mine) = slots.split_at_mut(slots.len() - 2 * place.merges);
        let (out, rest) = outs.split_at_mut(place.outputs);
        let (out_depth, rest_depths) = out_depths.split_at_mut(place.outputs);
        let base = insert - 2 * (merges_before + place.merges);
        jobs.push(ChunkJob {
            range: range(c),
            pending: place.pending,
            slots: mine,
            base,
            out,
            out_depth,
        });
        (slots, outs, out_depths) = (lower, rest, rest_depths);
        merges_before += place.merges;
    }
    let write = |job: ChunkJob| {
        let ChunkJob {
            range,
            mut pending,
            slots: mine,
            base,
            out,
            out_depth,
        } = job;
        let mut top = mine.len();
        // Merges `a` and `b` into the next two slots from the top: the new cluster.
        let mut pair = |a: usize, b: usize| {
            top -= 2;
            mine[top] = clusters[a];
            mine[top + 1] = clusters[b];
            (
                Bvh2Node::new(clusters[a].aabb().union(clusters[b].aabb()), 0, (base + top) as u32),
                depths[a].max(depths[b]) + 1,
            )
        };
        let mut o = 0;
        for i in range {
            let (cluster, depth) = match role(i) {
                Role::Merges => pair(i, best[i]),
                Role::Merged => continue,
                Role::Unpaired if forced => match pending.take() {
                    Some(k) => pair(k, i),
                    None => {
                        pending = Some(i);
                        continue;
                    }
                },
                Role::Unpaired => (clusters[i], depths[i]),
            };
            out[o] = cluster;
            out_depth[o] = depth;
            o += 1;
        }
        debug_assert_eq!(o, out.len(), "every output of the chunk is written");
    };
    if count >= PARALLEL_MIN {
        jobs.into_par_iter().for_each(write);
    } else {
        jobs.into_iter().for_each(write);
    }
    if let Some(k) = left_over {
        next[total_outputs] = clusters[k];
        next_depths[total_outputs] = depths[k];
    }
    forced
}

/// Bottom-up clustering into obvhs's binary layout: root at 0, the two children of an inner
/// node at `first_index` and `first_index + 1`, leaves pointing into `primitive_indices`
/// (the identity).
pub(crate) fn cluster(boxes: &[Aabb], order: &[u32], stats: &mut BuildStats) -> Bvh2 {
    let n = boxes.len();
    // Zeroed allocations (`calloc`: fresh pages, no sequential fill) rather than
    // `vec![Bvh2Node::default(); ..]`, which wrote 64 MB on one thread for a 1M-triangle
    // build. Every node slot is written by a merge (and the root at the end); `next`,
    // `next_depths` and `best` only ever shrink from here, and every entry of theirs that
    // a pass reads is written first.
    let mut nodes: Vec<Bvh2Node> = bytemuck::zeroed_vec(2 * n - 1);
    let mut clusters: Vec<Bvh2Node> = order.par_iter().map(|&i| Bvh2Node::new(boxes[i as usize], 1, i)).collect();
    let mut depths: Vec<u32> = vec![0; n];
    let mut next: Vec<Bvh2Node> = bytemuck::zeroed_vec(n);
    let mut next_depths: Vec<u32> = vec![0; n];
    let mut best: Vec<usize> = vec![0; n];
    let mut insert = nodes.len();
    while clusters.len() > 1 {
        let count = clusters.len();
        let radius = if stats.passes < NARROW_PASSES { 1 } else { SEARCH_RADIUS };
        stats.cost_evaluations += best_partners(&clusters, radius, &mut best);
        let forced = merge_pass(&clusters, &depths, &best, &mut nodes[..insert], &mut next, &mut next_depths);
        insert -= 2 * (count - next.len());
        stats.passes += 1;
        stats.forced_passes += u32::from(forced);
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
fn wide_depth(nodes: &[CwBvhNode]) -> u32 {
    if nodes.is_empty() {
        return 0;
    }
    let mut deepest = 0;
    let mut stack = vec![(0usize, 0u32)];
    while let Some((index, depth)) = stack.pop() {
        deepest = deepest.max(depth);
        let Some(node) = nodes.get(index) else { continue };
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

    /// The clustering passes as one sequential loop (the code before `merge_pass`): the
    /// parallel passes must build exactly this tree.
    fn cluster_reference(boxes: &[Aabb], order: &[u32]) -> Vec<Bvh2Node> {
        let n = boxes.len();
        let mut nodes = vec![Bvh2Node::default(); 2 * n - 1];
        let mut clusters: Vec<Bvh2Node> = order.iter().map(|&i| Bvh2Node::new(boxes[i as usize], 1, i)).collect();
        let (mut best, mut next, mut insert, mut passes) = (Vec::new(), Vec::new(), nodes.len(), 0);
        while clusters.len() > 1 {
            let count = clusters.len();
            let radius = if passes < NARROW_PASSES { 1 } else { SEARCH_RADIUS };
            passes += 1;
            best_partners(&clusters, radius, &mut best);
            let mutual = |i: usize| best[best[i]] == i;
            let merges = (0..count).filter(|&i| best[i] > i && mutual(i)).count();
            let forced = merges * MIN_MERGE_FRACTION < count;
            next.clear();
            let mut merge = |a: usize, b: usize, next: &mut Vec<Bvh2Node>| {
                insert -= 2;
                nodes[insert] = clusters[a];
                nodes[insert + 1] = clusters[b];
                next.push(Bvh2Node::new(clusters[a].aabb().union(clusters[b].aabb()), 0, insert as u32));
            };
            let mut pending: Option<usize> = None;
            for i in 0..count {
                if mutual(i) {
                    if best[i] > i {
                        merge(i, best[i], &mut next);
                    }
                } else if forced {
                    match pending.take() {
                        Some(k) => merge(k, i, &mut next),
                        None => pending = Some(i),
                    }
                } else {
                    next.push(clusters[i]);
                }
            }
            if let Some(k) = pending {
                next.push(clusters[k]);
            }
            std::mem::swap(&mut clusters, &mut next);
        }
        nodes[0] = clusters[0];
        nodes
    }

    #[test]
    fn parallel_passes_build_the_sequential_tree() {
        // Random boxes (a third coincident), and 30,001 nested ones (every cluster's best
        // partner is the next smaller one, so few pairs agree): forced passes, with an odd
        // number of unpaired clusters, over several chunks.
        let nested: Vec<Aabb> = (0..30_001).map(|i| Aabb::new(Vec3A::ZERO, Vec3A::splat(i as f32 + 1.0))).collect();
        let cases = [1usize, 2, 3, 7, 1000, 5000, 40_000].map(boxes);
        for boxes in cases.iter().chain([&nested]) {
            let n = boxes.len();
            let order = morton_order(boxes);
            let mut stats = BuildStats::default();
            let clustered = cluster(boxes, &order, &mut stats);
            let reference = cluster_reference(boxes, &order);
            assert!(n != 30_001 || stats.forced_passes > 0, "{stats:?}");
            assert_eq!(clustered.nodes.len(), reference.len(), "{n}");
            for (k, (a, b)) in clustered.nodes.iter().zip(&reference).enumerate() {
                assert!(
                    a.aabb() == b.aabb() && (a.prim_count, a.first_index) == (b.prim_count, b.first_index),
                    "{n}: node {k}"
                );
            }
        }
    }

    #[test]
    fn morton_order_sorts_by_code_then_index() {
        let boxes = boxes(5000);
        let order = morton_order(&boxes);
        let total = boxes.iter().fold(Aabb::empty(), |total, b| total.union(b));
        let (lo, extent) = (total.min.as_dvec3(), (total.max - total.min).as_dvec3());
        let code = |i: u32| {
            let centre = (boxes[i as usize].center().as_dvec3() - lo) * extent.recip();
            morton_encode_u64_unorm(centre.clamp(DVec3::ZERO, DVec3::ONE))
        };
        let mut seen = vec![false; boxes.len()];
        for &i in &order {
            assert!(!std::mem::replace(&mut seen[i as usize], true), "{i} twice");
        }
        // A third of the boxes coincide: equal codes, ordered by index.
        for pair in order.windows(2) {
            assert!((code(pair[0]), pair[0]) < (code(pair[1]), pair[1]), "{pair:?}");
        }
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
            assert!(wide_depth(&cwbvh.nodes) <= log2, "{n}");
            let (built, stats) = build(&boxes);
            built.validate(&boxes, false);
            assert_eq!(stats.wide_depth, wide_depth(&built.nodes));
            assert!(!stats.balanced_fallback);
        }
    }
}
