"""Closed-form check of the motion-blur export (issue 14): a box absorber moving at a uniform
velocity, seen orthographically against a constant sky, rendered by Cycles 3.4 through
tools/blender/brume2blender.py, against the time average of exp(-tau(x - v t)) over the
shutter, per pixel.

    blender -b --factory-startup --python-exit-code 1 -P tools/blender/motion_check.py -- \\
        [--spp 128] [--seeds 4] [--out DIR] [--shutter-start]

Writes DIR/moving_box.vdb (pyopenvdb, Blender's own): `density` = 1 on index [0, 15]^3 (voxel
0.05 m) and a plain (cell-centred) vec3 `velocity` = (v, 0, 0) m/s over a region wider than the
box's sweep; the scene DIR/moving_box.toml (sigma_t = 4 x density, albedo 0, sky 1, fps 24,
shutter [-0.5, 0.5] frames, or [0, 1] with --shutter-start; v = 12 m/s: the box moves
+-0.25 m). With trilinear density, tau along z through (x, y) is 4 * 0.8 m * h(x) h(y),
h = 1 on the voxel centres' span and linear to 0 over one more voxel. Exit status 1 if a pixel's
|z| exceeds the Sidak-corrected critical value at family-wise 1%, or the image mean's |z| > 4.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import bpy
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import brume2blender as b2b  # noqa: E402

VOXEL, N, V, SIGMA, FPS = 0.05, 16, 12.0, 4.0, 24.0
W, H, ORTHO_H = 64, 24, 0.9


def write_vdb(path: Path):
    import pyopenvdb as vdb

    dens = vdb.FloatGrid()
    dens.name = "density"
    dens.fill((0, 0, 0), (N - 1, N - 1, N - 1), 1.0)
    vel = vdb.Vec3SGrid()
    vel.name = "velocity"
    vel.fill((-12, -2, -2), (N + 11, N + 1, N + 1), (V, 0.0, 0.0))
    for g in (dens, vel):
        g.transform = vdb.createLinearTransform(voxelSize=VOXEL)
    vdb.write(str(path), grids=[dens, vel])


def write_scene(path: Path, vdb_path: Path, shutter, spp: int):
    half = (N - 1) * VOXEL / 2.0
    path.write_text(f"""version = 2
[film]
width = {W}
height = {H}
spp = {spp}
[camera]
kind = "orthographic"
position = [0.0, 0.0, 3.0]
look_at = [0.0, 0.0, 0.0]
height = {ORTHO_H}
[integrator]
max_depth = 4
[environment]
radiance = [1.0, 1.0, 1.0]
[animation]
frame = 1
fps = {FPS}
shutter = [{shutter[0]}, {shutter[1]}]
[[volumes]]
file = "{vdb_path}"
density_scale = {SIGMA}
albedo = [0.0, 0.0, 0.0]
velocity_grid = "velocity"
velocity_scale = 1.0
transform = {{ translate = [{-half}, {-half}, {-half}] }}
""")


def hat(u):
    """Trilinear density profile along one axis, u in voxel units (centres 0..N-1)."""
    return np.clip(np.minimum(u + 1.0, N - u), 0.0, 1.0)


def expected(shutter) -> np.ndarray:
    half = (N - 1) * VOXEL / 2.0
    width = ORTHO_H * W / H
    # Pixel (i, j): x in [-width/2 + i dx, ...]; 16 x 16 points per pixel, 256 times.
    k = (np.arange(16) + 0.5) / 16
    dx = width / W
    xs = -width / 2 + (np.arange(W)[:, None] + k[None, :]) * dx            # (W, 16)
    ys = ORTHO_H / 2 - (np.arange(H)[:, None] + k[None, :]) * dx           # (H, 16)
    ts = (shutter[0] + (shutter[1] - shutter[0]) * (np.arange(256) + 0.5) / 256) / FPS
    tau_len = SIGMA * N * VOXEL                                            # h along z integrates to N voxels
    out = np.zeros((H, W))
    hy = hat((ys + half) / VOXEL)                                          # (H, 16)
    for i in range(W):
        hxt = hat((xs[i][:, None] - V * ts[None, :] + half) / VOXEL)      # (16, T)
        tau = tau_len * hy[:, :, None, None] * hxt[None, None, :, :]      # (H, 16, 16, T)
        out[:, i] = np.exp(-tau).mean(axis=(1, 2, 3))
    return out


def render(scene_path: Path, out: Path, seed: int, spp: int) -> np.ndarray:
    args = b2b.parse_args([str(scene_path), "-o", str(out), "--seed", str(seed), "--spp", str(spp), "--threads", "1"])
    b2b.build(args)
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(str(out), check_existing=False)
    px = np.array(img.pixels[:], dtype=np.float64).reshape(img.size[1], img.size[0], img.channels)
    bpy.data.images.remove(img)
    return px[::-1, :, :3].mean(-1)   # Blender's pixels are bottom-up; the sky is grey


def main() -> int:
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser(prog="motion_check.py")
    ap.add_argument("--spp", type=int, default=128)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--out", default="target/blender-motion")
    ap.add_argument("--shutter-start", action="store_true", help="shutter [0, 1] (motion position START)")
    ap.add_argument("--no-blur", action="store_true", help="negative control: shutter [0, 0] must fail")
    args = ap.parse_args(argv)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    shutter = (0.0, 1.0) if args.shutter_start else (-0.5, 0.5)
    vdb_path = out / "moving_box.vdb"
    write_vdb(vdb_path)
    scene = out / "moving_box.toml"
    write_scene(scene, vdb_path, (0.0, 0.0) if args.no_blur else shutter, args.spp)
    imgs = np.stack([render(scene, out / f"moving_box_s{s}.exr", s, args.spp) for s in range(args.seeds)])
    mean = imgs.mean(0)
    # Variance of the mean: across seeds, each value raised to its 3x3 neighbourhood's mean (a
    # few seeds give a noisy estimate; the neighbourhood mean keeps a chance small one from
    # making a false failure), plus float32 rounding.
    ref = expected((0.0, 0.0) if args.no_blur else shutter)
    v = imgs.var(0, ddof=1) / args.seeds
    pad = np.pad(v, 1, mode="edge")
    neigh = sum(pad[1 + dy:1 + dy + H, 1 + dx:1 + dx + W] for dy in (-1, 0, 1) for dx in (-1, 0, 1)) / 9.0
    var = np.maximum(v, neigh) + (1e-6 * ref) ** 2 + 1e-14
    z = (mean - ref) / np.sqrt(var)
    n = z.size
    zc = math.sqrt(2) * erfinv_approx(1 - (1 - (1 - 0.01) ** (1 / n)))
    mean_z = (mean - ref).sum() / math.sqrt(var.sum())
    print(f"moving box, shutter {(0.0, 0.0) if args.no_blur else shutter}: max |z| {np.abs(z).max():.2f} (critical {zc:.2f}), "
          f"mean |diff| {np.abs(mean - ref).mean():.2e}, image-mean z {mean_z:.2f}, "
          f"mean {mean.mean():.5f} vs closed form {ref.mean():.5f}")
    np.set_printoptions(precision=3, linewidth=250)
    print("row", H // 2, "Cycles     :", mean[H // 2, ::4])
    print("row", H // 2, "closed form:", ref[H // 2, ::4])
    ok = np.abs(z).max() < zc and abs(mean_z) < 4
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


def erfinv_approx(p: float) -> float:
    """Inverse error function by bisection (p in (0, 1))."""
    lo, hi = 0.0, 10.0
    for _ in range(200):
        mid = (lo + hi) / 2
        if math.erf(mid) < p:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2


if __name__ == "__main__":
    sys.exit(main())
