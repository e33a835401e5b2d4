#!/usr/bin/env python3
"""The analytic image of /work/shared/scenes/box_absorb.toml, for checking references.

    tools/.venv/bin/python tools/analytic/box_absorb_truth.py OUT.exr [--sub 16]

box.vdb holds density 1 on index (-28..35)^3 (voxel 1/64 m, background 0). Trilinear
interpolation between voxel centres makes the density separable, d = fx(x) fy(y) fz(z), each a
1-D trapezoid: 1 between the outermost voxel centres, falling linearly to 0 at the centres of
the background voxels beyond them. Along a ray the product is a cubic between breakpoints, so
3-point Gauss-Legendre per piece integrates it exactly. Each pixel is the mean over a
sub x sub stratified grid of rays through it of env * exp(-density_scale * integral), with the
camera of the scene file (pinhole, vertical fov, box filter).
"""

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "common"))
import brume_scene as bs  # noqa: E402

VOXEL = 1.0 / 64.0
OFFSET = np.array([-0.0546875, 0.4453125, -0.0546875])   # index_to_world translation of box.vdb
LO, HI = -28, 35


def trapezoid_edges():
    """Per axis: world coordinates a0 < a1 <= b1 < b0 (0 at a0 and b0, 1 on [a1, b1])."""
    a1 = LO * VOXEL + OFFSET
    b1 = HI * VOXEL + OFFSET
    return a1 - VOXEL, a1, b1, b1 + VOXEL


def f_axis(x, a0, a1, b1, b0):
    return np.clip(np.minimum((x - a0) / (a1 - a0), (b0 - x) / (b0 - b1)), 0.0, 1.0)


def density_integral(o, d):
    """Integral of the trilinear box density along rays o + t d (d unit), t >= 0; o: (3,), d: (n, 3)."""
    a0, a1, b1, b0 = trapezoid_edges()
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = [(e[axis] - o[axis]) / d[:, axis] for e in (a0, a1, b1, b0) for axis in range(3)]
    t = np.stack(ts, 1)
    t = np.where(np.isfinite(t) & (t > 0), t, 0.0)
    t = np.sort(np.concatenate([np.zeros((len(d), 1)), t], 1), 1)
    gx, gw = np.polynomial.legendre.leggauss(3)
    total = np.zeros(len(d))
    for k in range(t.shape[1] - 1):
        t0, t1 = t[:, k], t[:, k + 1]
        half, mid = 0.5 * (t1 - t0), 0.5 * (t1 + t0)
        for x, w in zip(gx, gw):
            tt = mid + half * x
            p = o[None, :] + tt[:, None] * d
            val = f_axis(p[:, 0], a0[0], a1[0], b1[0], b0[0]) * f_axis(p[:, 1], a0[1], a1[1], b1[1], b0[1]) \
                * f_axis(p[:, 2], a0[2], a1[2], b1[2], b0[2])
            total += w * half * val
    return total


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("output")
    ap.add_argument("--scene", default=str(Path(__file__).resolve().parents[3] / "shared/scenes/box_absorb.toml"))
    ap.add_argument("--sub", type=int, default=16, help="sub x sub rays per pixel")
    args = ap.parse_args()
    scene = bs.load_scene(args.scene)
    w, h = int(scene.film["width"]), int(scene.film["height"])
    cam = scene.camera
    o = np.array(cam["position"], float)
    f = np.array(cam["look_at"], float) - o
    f /= np.linalg.norm(f)
    r = np.cross(f, np.array(cam.get("up", [0, 1, 0]), float))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    tan_y = math.tan(math.radians(float(cam["fov_y"])) / 2)
    tan_x = tan_y * w / h
    k = float(scene.volumes[0]["density_scale"])
    env = np.array(scene.environment, float)
    s = (np.arange(args.sub) + 0.5) / args.sub
    img = np.zeros((h, w, 3))
    for py in range(h):
        yy = (py + s[:, None] + 0 * s[None, :]).reshape(-1)
        xx_off = (0 * s[:, None] + s[None, :]).reshape(-1)
        rows = []
        for px in range(w):
            xx = px + xx_off
            cx = (2 * xx / w - 1) * tan_x
            cy = (1 - 2 * yy / h) * tan_y
            dirs = f[None, :] + cx[:, None] * r[None, :] + cy[:, None] * u[None, :]
            dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
            rows.append(dirs)
        dirs = np.concatenate(rows)
        tau = density_integral(o, dirs).reshape(w, -1)
        img[py] = np.exp(-k * tau).mean(1)[:, None] * env[None, :]
    import mitsuba as mi

    mi.set_variant("scalar_rgb")
    mi.Bitmap(img.astype(np.float32), mi.Bitmap.PixelFormat.RGB).write(args.output)
    print(f"{args.output}: mean {img.reshape(-1, 3).mean(0)}, centre pixel {img[h // 2, w // 2]} "
          f"(exp(-{k:g}) env = {np.exp(-k) * env})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
