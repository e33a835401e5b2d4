#!/usr/bin/env python3
"""Combines K independent renders (chunks) of one scene into a mean and a variance-of-the-mean.

    tools/.venv/bin/python tools/mean_var_exr.py OUT.exr CHUNK1.exr CHUNK2.exr [...]

Writes OUT.exr (per-pixel mean), OUT.var.exr (across-chunk sample variance / K, the variance
of that mean) and OUT.json ({"chunks": K, "inputs": [...], "noise_relmse", "mean_rgb"}), the
layout tools/compare_exr.py reads. Use it for renderers without a --reference mode (Blender:
tools/blender/render.sh with --seed 0..K-1).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import compare_exr  # noqa: E402


def main(argv) -> int:
    if len(argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    out, inputs = Path(argv[0]), argv[1:]
    stack = np.stack([compare_exr.read_exr(p) for p in inputs])
    k = len(inputs)
    mean = stack.mean(0)
    var = stack.var(0, ddof=1) / k
    import mitsuba as mi

    stem = str(out.with_suffix(""))
    for path, img in ((str(out), mean), (stem + ".var.exr", var)):
        mi.Bitmap(np.ascontiguousarray(img.astype(np.float32)), mi.Bitmap.PixelFormat.RGB).write(path)
    info = {"chunks": k, "inputs": inputs,
            "noise_relmse": float(np.mean(var / (mean ** 2 + 1e-2))),
            "mean_rgb": mean.reshape(-1, 3).mean(0).tolist()}
    Path(stem + ".json").write_text(json.dumps(info, indent=1) + "\n")
    print(f"{k} chunks -> {out}, {stem}.var.exr, {stem}.json (noise_relmse {info['noise_relmse']:.3e})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
