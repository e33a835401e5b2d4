#!/usr/bin/env python3
"""Embree 4 (through the `embreex` package, robust mode) on the rays of `bvh_throughput`.

Reads the dump of `bvh_throughput --dump DIR` (the bench's 1M-triangle displaced sphere,
200k closest-hit rays and 200k shadow segments, all f32), builds an Embree scene, times
closest hit and occlusion (one call over all rays each, so the binding's per-ray loop
counts in Embree's favour only by its overhead), and checks that the answers are those of
TriangleBvh. Run it on one core, like `bvh_throughput`:

    python3 -m venv /tmp/embree_venv && /tmp/embree_venv/bin/pip install embreex numpy
    taskset -c 1 /tmp/embree_venv/bin/python benches/embree_bvh.py /tmp/bvh_dump --repeats 5
"""

import argparse
import os
import statistics
import time

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dump", help="directory written by bvh_throughput --dump")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    load = lambda name, dtype: np.fromfile(os.path.join(args.dump, name), dtype=dtype)

    vertices = load("triangles.f32", "<f4").reshape(-1, 3, 3)
    closest = load("closest_rays.f32", "<f4").reshape(-1, 2, 3)
    shadow = load("shadow_rays.f32", "<f4").reshape(-1, 2, 3)
    ours = np.fromfile(os.path.join(args.dump, "closest_hits.bin"), dtype=[("prim", "<i4"), ("t", "<f8")])
    ours_blocked = load("occluded.u8", "u1").astype(bool)

    builds = []
    for _ in range(min(max(args.repeats, 1), 3)):
        start = time.perf_counter()
        scene = rtcore_scene.EmbreeScene(robust=True)
        TriangleMesh(scene, vertices)
        # Embree builds on commit, which embreex does at the first query: time an empty one.
        scene.run(closest[:1, 0].copy(), closest[:1, 1].copy())
        builds.append(time.perf_counter() - start)

    o, d = np.ascontiguousarray(closest[:, 0]), np.ascontiguousarray(closest[:, 1])
    so, sd = np.ascontiguousarray(shadow[:, 0]), np.ascontiguousarray(shadow[:, 1])
    ones = np.ones(len(shadow), dtype=np.float32)
    closest_s, occluded_s = [], []
    for _ in range(max(args.repeats, 1)):
        start = time.perf_counter()
        result = scene.run(o, d, output=1)
        closest_s.append(time.perf_counter() - start)
        start = time.perf_counter()
        blocked = scene.run(so, sd, dists=ones.copy(), query="OCCLUDED")
        occluded_s.append(time.perf_counter() - start)

    n = len(closest)
    prim = np.asarray(result["primID"]).astype(np.int64)
    prim[np.asarray(result["geomID"]) == -1] = -1
    prim[prim == 0xFFFFFFFF] = -1
    same_prim = prim == ours["prim"]
    hit_both = (prim >= 0) & (ours["prim"] >= 0)
    t_embree = np.asarray(result["tfar"]).astype(np.float64)
    rel = np.abs(t_embree[hit_both] - ours["t"][hit_both]) / np.maximum(ours["t"][hit_both], 1e-30)
    blocked = np.asarray(blocked)
    blocked = (blocked != -1) if blocked.dtype != bool else blocked
    rate = lambda s: n / s / 1e6
    print(f"embree: triangles {len(vertices)}  rays {n}  hits {int((prim >= 0).sum())}  blocked {int(blocked.sum())}")
    print(f"build      median {statistics.median(builds):.3f} s ({len(builds)} runs, incl. the binding's copy)")
    for name, times in (("closest", closest_s), ("occluded", occluded_s)):
        print(f"{name:<10} median {rate(statistics.median(times)):.2f} Mrays/s  best {rate(min(times)):.2f} Mrays/s")
    print(
        f"closest: same primitive on {int(same_prim.sum())}/{n} rays, "
        f"t max relative difference {rel.max() if rel.size else 0.0:.2e}; "
        f"occluded: same answer on {int((blocked == ours_blocked).sum())}/{n}"
    )
    mismatched = np.nonzero(~same_prim)[0][:5]
    for i in mismatched:
        print(f"  ray {i}: ours prim {ours['prim'][i]} t {ours['t'][i]:.9g}, embree prim {prim[i]} t {t_embree[i]:.9g}")


if __name__ == "__main__":
    main()
