"""Velocity variants of the smoke asset for the motion-blurred Cycles comparison (issue 14;
tools/blender/addon/smoke_vs_cycles.sh, tools/blender/README.md), written with Blender's own
pyopenvdb:

    blender -b --factory-startup --python-exit-code 1 -P smoke_velocity.py -- uniform OUT.vdb [--velocity VX VY VZ]
    blender -b --factory-startup --python-exit-code 1 -P smoke_velocity.py -- cycles-scheme OUTDIR \\
        --scale S --shutter FRAMES --fps F --slices K [--fine N] [--vdb FILE]

`uniform`: every grid of ../shared/assets/blender_smoke_dev.vdb as it is, except `velocity`,
replaced by the constant VELOCITY (default (6, -4, 20) units/s, VDB axes: the mean speed of the
plume, +Z up, with some sideways motion) over the grids' bounding box grown by 16 voxels on
every side (leaf voxels; more than the comparison's displacements, 5.6 voxels at most), class `staggered` as Blender writes
it. Every lookup of either renderer then reads exactly VELOCITY, so Cycles' two lookups and
Brume's one agree and the blurred images may differ only by the time/scale mapping or
Cycles' bounding mesh.

`cycles-scheme`: Cycles 3.4's advection of the real velocity, expressed as inputs Brume can
render (a test tool only; Brume's estimator is the contract's first-order scheme). Cycles
shades at P' = P - d u(P - d u(P)) (kernel/integrator/volume_shader.h,
volume_shader_motion_blur: d = (tau - 1/2) * velocity_scale * shutter / fps, tau the ray time)
with u the velocity grid read cell-centred (Cycles 3.4 ignores the `staggered` class). For K
time slices t_k (the midpoints of K equal parts of the shutter, in seconds) this writes
OUTDIR/slice_k.vdb, whose `velocity` is the cell-centred vec3 grid
w_k(P) = u(P - d_k u(P)) sampled N times finer than the density (so that Brume's trilinear
reconstruction of w_k follows the composition closely), and OUTDIR/slices.json with the
slices' shutters: a Brume render of slice k with `shutter = [t_k, t_k + 1e-6]` frames then
looks the grids up at P - d_k w_k(P), Cycles' point at time t_k. The average over the slices
is Cycles' scheme's image (midpoint rule in time); the same slices of the original file give
Brume's own scheme at the same times, and the paired difference of the two is Cycles'
advection bias, measured. `--vdb` names the source (default the asset).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pyopenvdb as vdb

ROOT = Path(__file__).resolve().parents[3]
DEFAULT_VDB = ROOT.parent / "shared" / "assets" / "blender_smoke_dev.vdb"
PAD = 16


def bbox(grids):
    lo = np.min([g.evalActiveVoxelBoundingBox()[0] for g in grids], axis=0)
    hi = np.max([g.evalActiveVoxelBoundingBox()[1] for g in grids], axis=0)
    return lo, hi


def linear_map(g):
    """(origin, voxel) of a grid's index-to-world map, checked to be a scale and translation."""
    o = np.array(g.transform.indexToWorld((0, 0, 0)))
    vs = np.array(g.transform.voxelSize())
    for ijk in ((1, 2, 3), (-4, 5, 7)):
        w = np.array(g.transform.indexToWorld(ijk))
        assert np.allclose(w, o + vs * np.array(ijk), atol=1e-9), "expected an axis-aligned scale + translation"
    return o, vs


def uniform(out: Path, src: Path, velocity):
    grids, meta = vdb.readAll(str(src))
    vel = next(g for g in grids if g.name == "velocity")
    lo, hi = bbox(grids)
    new = vdb.Vec3SGrid((0.0, 0.0, 0.0))
    new.name = "velocity"
    new.transform = vel.transform
    new.gridClass = vel.gridClass
    # Leaf voxels, not a fill's tiles (Cycles' volume bounds may ignore tiles: README).
    dense = np.empty(tuple(int(x) for x in hi - lo + 2 * PAD + 1) + (3,), np.float32)
    dense[...] = np.asarray(velocity, np.float32)
    new.copyFromArray(dense, ijk=tuple(int(x) for x in lo - PAD), tolerance=(0.0, 0.0, 0.0))
    grids = [g for g in grids if g.name != "velocity"] + [new]
    vdb.write(str(out), grids=grids, metadata=meta)
    print(f"smoke_velocity: wrote {out}: velocity {tuple(velocity)} on index {tuple(lo - PAD)}..{tuple(hi + PAD)}, class {new.gridClass}")


def trilinear(a, lo, p):
    """Cell-centred trilinear lookup of the dense array `a` (voxel lo + ijk at index lo + ijk,
    zero outside, as the background) at index points p (..., 3)."""
    q = p - lo
    base = np.floor(q).astype(np.int64)
    f = q - base
    shape = np.array(a.shape[:3])
    out = np.zeros(p.shape[:-1] + a.shape[3:], np.float64)
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                c = base + np.array([dx, dy, dz])
                inside = np.all((c >= 0) & (c < shape), axis=-1)
                cc = np.where(inside[..., None], c, 0)
                v = a[cc[..., 0], cc[..., 1], cc[..., 2]]
                v = np.where(inside[(...,) + (None,) * (a.ndim - 3)], v, 0.0)
                w = (f[..., 0] if dx else 1 - f[..., 0]) * (f[..., 1] if dy else 1 - f[..., 1]) * (f[..., 2] if dz else 1 - f[..., 2])
                out += w[(...,) + (None,) * (a.ndim - 3)] * v
    return out


def cycles_scheme(folder: Path, src: Path, scale: float, shutter: float, fps: float, slices: int, fine: int):
    grids, meta = vdb.readAll(str(src))
    vel = next(g for g in grids if g.name == "velocity")
    origin, vs = linear_map(vel)
    lo, hi = bbox(grids)
    lo, hi = lo - 2, hi + 2
    u = np.zeros(tuple(int(x) for x in hi - lo + 1) + (3,), np.float32)
    vel.copyToArray(u, ijk=tuple(int(x) for x in lo))   # every stored value (active or not), background 0 elsewhere
    u = u.astype(np.float64)
    # The fine lattice: fine index n <-> coarse index n / fine, over the velocity's stored
    # region (grown by 2): outside it u(P) = 0, so w_k(P) = u(P) = 0 there too.
    flo = lo * fine
    fhi = hi * fine
    axes = [np.arange(flo[a], fhi[a] + 1) / fine for a in range(3)]
    P = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    uP = trilinear(u, lo, P)
    folder.mkdir(parents=True, exist_ok=True)
    info = {"source": str(src), "scale": scale, "shutter": shutter, "fps": fps, "fine": fine, "slices": []}
    fine_map = vdb.createLinearTransform(
        matrix=[[vs[0] / fine, 0, 0, 0], [0, vs[1] / fine, 0, 0], [0, 0, vs[2] / fine, 0], [origin[0], origin[1], origin[2], 1]]
    )
    others = [g for g in grids if g.name != "velocity"]
    for k in range(slices):
        frames = -shutter / 2 + (k + 0.5) * shutter / slices     # the slice's time, frames from the frame
        d = frames / fps * scale / vs                              # index voxels per (unit/s) of velocity
        w = trilinear(u, lo, P - d * uP)
        g = vdb.Vec3SGrid((0.0, 0.0, 0.0))
        g.name = "velocity"
        g.transform = fine_map
        g.copyFromArray(w.astype(np.float32), ijk=tuple(int(x) for x in flo), tolerance=(0.0, 0.0, 0.0))
        path = folder / f"slice_{k}.vdb"
        vdb.write(str(path), grids=others + [g], metadata=meta)
        info["slices"].append({"file": str(path), "frames": frames, "shutter": [frames, frames + 1e-6]})
        print(f"smoke_velocity: slice {k}: t = {frames:+.5f} frames, d = {d[0]:+.4f} voxels per unit/s -> {path}")
    (folder / "slices.json").write_text(json.dumps(info, indent=1))


def main():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    u = sub.add_parser("uniform")
    u.add_argument("out")
    u.add_argument("--velocity", type=float, nargs=3, default=[6.0, -4.0, 20.0])
    u.add_argument("--vdb", default=str(DEFAULT_VDB))
    c = sub.add_parser("cycles-scheme")
    c.add_argument("folder")
    c.add_argument("--scale", type=float, default=1.0)
    c.add_argument("--shutter", type=float, default=0.5)
    c.add_argument("--fps", type=float, default=24.0)
    c.add_argument("--slices", type=int, default=8)
    c.add_argument("--fine", type=int, default=2)
    c.add_argument("--vdb", default=str(DEFAULT_VDB))
    args = ap.parse_args(argv)
    if args.cmd == "uniform":
        uniform(Path(args.out).resolve(), Path(args.vdb).resolve(), args.velocity)
    else:
        cycles_scheme(Path(args.folder).resolve(), Path(args.vdb).resolve(), args.scale, args.shutter, args.fps, args.slices, args.fine)


if __name__ == "__main__":
    main()
