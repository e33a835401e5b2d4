#!/usr/bin/env python3
"""Cycles 3.4's advection bias on the motion-blurred smoke scene, measured with Brume (issue 14;
tools/blender/addon/smoke_vs_cycles.sh runs it with BLUR set; tools/.venv's Python):

    tools/.venv/bin/python tools/blender/addon/advection_bias.py WORK SLICES --brume BRUME \\
        [--spp 128] [--chunks 2] [--threads 1]

Brume advects by the contract's first-order scheme, x - v(x) t (v read face-centred from
Blender's staggered grid); Cycles 3.4 by x - v(x - v(x) t) t with v read cell-centred
(volume_shader_motion_blur; staggered class ignored). Both are estimates of the same
physical blur; their images differ where the velocity varies over a displacement. This
measures that difference with Brume alone: SLICES is the folder of `smoke_velocity.py
cycles-scheme` (slice_k.vdb: the velocity w_k(P) = v(P - v(P) t_k) at slice time t_k, cell
-centred, and slices.json). For every slice k and chunk c, WORK/smoke.toml is rendered twice
with the same seed (1000 c + k) and SPP samples at the shutter [t_k, t_k + 1e-6] frames:

  A_kc: the volume file replaced by slice_k.vdb (Cycles' scheme at time t_k),
  B_kc: the scene's own file (Brume's scheme at time t_k).

D = mean over k, c of (A_kc - B_kc) is Cycles' advection bias of the blurred image (time
average by the midpoint rule over the K slices; the renders of a pair share their random
numbers, so D is far less noisy than either image). Its per-pixel variance comes from the
spread of the C chunks: var(D) = var_c(mean_k(A - B)) / C. Writes WORK/advection_bias.npz
(`bias`, `var`: per pixel RGB; `a`, `b`: the two time averages) and WORK/advection_bias.json
(the image-mean bias per channel with its standard error, the slices, the commands).
smoke_compare.py then compares Brume + D with Cycles (`--advection-bias`).
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))
import compare_exr  # noqa: E402


def scene_at(text: str, shutter, vdb: str | None) -> str:
    out, n = re.subn(r"^shutter = \[.*\]$", f"shutter = [{shutter[0]!r}, {shutter[1]!r}]", text, flags=re.M)
    assert n == 1, "expected one `shutter = [...]` line in the scene"
    if vdb is not None:
        out, n = re.subn(r'^file = "(.*\.vdb)"$', f'file = "{vdb}"', out, count=1, flags=re.M)
        assert n == 1, "expected a volume `file = \"...vdb\"` line"
    return out


def main(argv) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("work")
    ap.add_argument("slices")
    ap.add_argument("--brume", required=True)
    ap.add_argument("--spp", type=int, default=128)
    ap.add_argument("--chunks", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    work, slices = Path(args.work).resolve(), Path(args.slices).resolve()
    info = json.loads((slices / "slices.json").read_text())
    text = (work / "smoke.toml").read_text()
    out = work / "advection_bias"
    out.mkdir(exist_ok=True)
    diffs, avg_a, avg_b = [], [], []
    for c in range(args.chunks):
        per_k = []
        for k, sl in enumerate(info["slices"]):
            seed = 1000 * c + k
            imgs = {}
            for label, vdb in (("a", sl["file"]), ("b", None)):
                scene = work / f"advection_{label}_k{k}.toml"   # beside smoke.toml: its relative mesh paths
                scene.write_text(scene_at(text, sl["shutter"], vdb))
                exr = out / f"{label}_k{k}_c{c}.exr"
                if not exr.is_file():
                    subprocess.run(["nice", "-n", "19", args.brume, "render", str(scene), "-o", str(exr), "--spp", str(args.spp),
                                    "--seed", str(seed), "--threads", str(args.threads)], check=True,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                imgs[label] = compare_exr.read_exr(str(exr))[..., :3].astype(np.float64)
            per_k.append(imgs["a"] - imgs["b"])
            avg_a.append(imgs["a"])
            avg_b.append(imgs["b"])
            print(f"advection_bias: chunk {c} slice {k} (t = {sl['frames']:+.5f} frames): image-mean A - B "
                  f"{(imgs['a'] - imgs['b']).reshape(-1, 3).mean(0)}")
        diffs.append(np.mean(per_k, axis=0))
    diffs = np.array(diffs)                                  # (C, H, W, 3)
    bias = diffs.mean(0)
    var = diffs.var(0, ddof=1) / args.chunks
    mean_chunks = diffs.reshape(args.chunks, -1, 3).mean(1)  # (C, 3)
    mean = mean_chunks.mean(0)
    se = mean_chunks.std(0, ddof=1) / np.sqrt(args.chunks)
    a, b = np.mean(avg_a, axis=0), np.mean(avg_b, axis=0)
    np.savez(work / "advection_bias.npz", bias=bias, var=var, a=a, b=b)
    summary = {
        "slices": info, "spp_per_render": args.spp, "chunks": args.chunks,
        "image_mean_bias": {ch: {"bias": mean[i], "se": se[i], "relative": mean[i] / b.reshape(-1, 3).mean(0)[i]}
                            for i, ch in enumerate("RGB")},
        "image_mean_cycles_scheme": a.reshape(-1, 3).mean(0).tolist(),
        "image_mean_brume_scheme": b.reshape(-1, 3).mean(0).tolist(),
        "per_pixel": {"max_abs_bias": float(np.abs(bias).max()),
                      "detectable_4sigma": int((np.abs(bias) > 4 * np.sqrt(var + 1e-30)).sum()), "n": int(bias.size)},
    }
    (work / "advection_bias.json").write_text(json.dumps(summary, indent=1, default=float) + "\n")
    for i, ch in enumerate("RGB"):
        print(f"advection bias {ch}: Cycles' scheme - Brume's = {mean[i]:+.3e} +- {se[i]:.1e} "
              f"({mean[i] / b.reshape(-1, 3).mean(0)[i]:+.2%} of the image mean)")
    print(f"advection_bias: per pixel max |D| {np.abs(bias).max():.2e}, detectable (> 4 sigma) on "
          f"{summary['per_pixel']['detectable_4sigma']} of {bias.size} pixel-channels -> {work / 'advection_bias.npz'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
