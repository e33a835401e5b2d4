#!/usr/bin/env python3
"""Brume's render of the add-on-exported smoke scene against Cycles' render of the same .blend
(tools/blender/addon/smoke_vs_cycles.sh runs it, with tools/.venv's Python for EXR reading):

    tools/.venv/bin/python tools/blender/addon/smoke_compare.py WORK [BRUME.exr SUMMARY.json]

WORK holds brume.exr (`brume render --variance`: RGB and the variance of each pixel's mean),
cycles.exr / cycles.var.exr / cycles.json (tools/mean_var_exr.py over K seeds: the mean and
the variance of that mean) and cycles.bias.exr + the "cycles_step_bias" of cycles.json
(tools/blender/step_bias.py: the step bias of Cycles' ray marching, measured from paired
seeds at 2, 4 and 8 times the step rate).

1. Image mean per channel: |mean(Brume) - mean(Cycles)| <= 4 sigma + the step-bias bound,
   sigma^2 = se(Brume)^2 + se(Cycles)^2 (Brume: the pixel variances summed / N^2; Cycles: the
   spread of its K per-seed image means / sqrt K), the bound = step_bias.py's |b| + 3 se of
   Cycles' image mean at its rate.
2. Per pixel (documented, and asserted): tools/compare_exr.py's z-test, Sidak family-wise 1%,
   Student's t with Welch degrees of freedom for Cycles' K-seed variance, with each pixel's
   step-bias bound |I(2R) - I(R)| + 3 se (cycles.bias.exr) added in quadrature to Cycles'
   standard deviation (as tests/tests/golden.rs does for the Cycles golden).
Writes WORK/summary.json (or SUMMARY.json, comparing BRUME.exr: the negative controls of
the motion-blurred variant) with every figure; exit status 1 if either test fails.
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))
import compare_exr  # noqa: E402


def read_layers(path: Path) -> dict:
    """An EXR's layers by name ('' for R, G, B(, A); 'variance' for variance.R/G/B)."""
    os.environ.setdefault("DRJIT_NO_LLVM", "1")
    import mitsuba as mi

    if mi.variant() is None:
        mi.set_variant("scalar_rgb")
    out = {}
    for name, bmp in mi.Bitmap(str(path)).split():
        key = "" if name in ("", "<root>") else name
        out[key] = np.array(bmp, dtype=np.float64)
    return out


def main(argv) -> int:
    work = Path(argv[0])
    brume_exr = work / (argv[1] if len(argv) > 1 else "brume.exr")
    summary_json = work / (argv[2] if len(argv) > 2 else "summary.json")
    brume = read_layers(brume_exr)
    b, vb = brume[""][..., :3], brume["variance"][..., :3]
    c = compare_exr.read_exr(str(work / "cycles.exr"))
    vc = compare_exr.read_exr(str(work / "cycles.var.exr"))
    bias = compare_exr.read_exr(str(work / "cycles.bias.exr"))
    info = json.loads((work / "cycles.json").read_text())
    k = int(info["chunks"])
    sb = info["cycles_step_bias"]
    n = b.shape[0] * b.shape[1]
    chunks = sorted(work.glob(f"cycles/r{sb['reference_rate']:g}_s*.exr"))
    seed_means = np.array([compare_exr.read_exr(str(p)).reshape(-1, 3).mean(0) for p in chunks])
    assert len(seed_means) == k, (len(seed_means), k)
    mb, mc = b.reshape(-1, 3).mean(0), c.reshape(-1, 3).mean(0)
    se_b = np.sqrt(vb.reshape(-1, 3).sum(0)) / n
    se_c = seed_means.std(0, ddof=1) / math.sqrt(k)
    bound = np.array([abs(f["bias_abs"]) + 3.0 * f["bias_se"] for f in sb["fit"]])
    sigma = np.sqrt(se_b ** 2 + se_c ** 2)
    mean_ok = np.abs(mb - mc) <= 4.0 * sigma + bound
    channels = {}
    for i, ch in enumerate("RGB"):
        channels[ch] = {"brume": mb[i], "cycles": mc[i], "ratio": mb[i] / mc[i], "se_brume": se_b[i], "se_cycles": se_c[i],
                        "step_bias_bound": bound[i], "z": (mb[i] - mc[i]) / sigma[i],
                        "limit": 4.0 * sigma[i] + bound[i], "pass": bool(mean_ok[i])}
        print(f"image mean {ch}: Brume {mb[i]:.5f} +- {se_b[i]:.1e}, Cycles {mc[i]:.5f} +- {se_c[i]:.1e} "
              f"(step-bias bound {bound[i]:.1e}): ratio {mb[i] / mc[i]:.4f}, z {(mb[i] - mc[i]) / sigma[i]:+.2f}, "
              f"|diff| {abs(mb[i] - mc[i]):.1e} <= {4 * sigma[i] + bound[i]:.1e}: {'PASS' if mean_ok[i] else 'FAIL'}")
    plain = compare_exr.compare(b, c, var_a=vb, var_b=vc, chunks_b=k)
    floored = compare_exr.compare(b, c, var_a=vb, var_b=vc + bias ** 2, chunks_b=k)
    for label, r in (("without the step-bias floor", plain), ("with the step-bias floor", floored)):
        print(f"per pixel ({label}): {r['ztest_failures']} of {r['ztest_n']} pixel-channels fail "
              f"(Sidak 1%, {r['ztest_distribution']}), max |z| {r['ztest_max_abs_z']:.2f}, mean z^2 "
              f"{r['ztest_chi2_mean']:.3f}; relMSE {r['relmse']:.2e} (from noise {r['expected_relmse_from_noise']:.2e})")
    summary = {
        "scene": str(work / "smoke.toml"), "brume": str(brume_exr), "blend": str(work / "smoke.blend"),
        "cycles": {"chunks": k, "spp_per_chunk": info.get("spp_per_chunk"), "step_rate": sb["reference_rate"],
                   "step_bias": sb},
        "image_mean": channels,
        "per_pixel_plain": plain,
        "per_pixel_with_bias_floor": floored,
        "pass": bool(mean_ok.all() and floored["ztest_pass"]),
    }
    summary_json.write_text(json.dumps(summary, indent=1, default=float) + "\n")
    print(f"smoke vs Cycles: {'PASS' if summary['pass'] else 'FAIL'} -> {summary_json}")
    return 0 if summary["pass"] else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
