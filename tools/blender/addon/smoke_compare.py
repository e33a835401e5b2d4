#!/usr/bin/env python3
"""Brume's render of the add-on-exported smoke scene against Cycles' render of the same .blend
(tools/blender/addon/smoke_vs_cycles.sh runs it, with tools/.venv's Python for EXR reading):

    tools/.venv/bin/python tools/blender/addon/smoke_compare.py WORK [BRUME.exr SUMMARY.json] [--advection-bias NPZ]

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
With `--advection-bias WORK/advection_bias.npz` (the motion-blurred variant; advection_bias.py:
Cycles' advection scheme minus the contract's, per pixel, measured with Brume on time slices)
both tests compare Brume + D with Cycles, D's variance added to Brume's. Without step-bias
renders (BIAS_SEEDS=0) the step-bias bound is 0.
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
    argv = list(argv)
    adv = None
    if "--advection-bias" in argv:
        i = argv.index("--advection-bias")
        adv = Path(argv[i + 1])
        del argv[i:i + 2]
    work = Path(argv[0])
    brume_exr = work / (argv[1] if len(argv) > 1 else "brume.exr")
    summary_json = work / (argv[2] if len(argv) > 2 else "summary.json")
    brume = read_layers(brume_exr)
    b, vb = brume[""][..., :3], brume["variance"][..., :3]
    c = compare_exr.read_exr(str(work / "cycles.exr"))
    vc = compare_exr.read_exr(str(work / "cycles.var.exr"))
    info = json.loads((work / "cycles.json").read_text())
    k = int(info["chunks"])
    if "cycles_step_bias" in info:
        bias = compare_exr.read_exr(str(work / "cycles.bias.exr"))
        sb = info["cycles_step_bias"]
    else:
        # BIAS_SEEDS=0: the step bias was not measured (no bound).
        print("step bias: not measured (BIAS_SEEDS=0): no step-bias bound")
        bias = np.zeros_like(c)
        sb = {"reference_rate": 0.1, "fit": [{"bias_abs": 0.0, "bias_se": 0.0}] * 3, "measured": False}
    n = b.shape[0] * b.shape[1]
    chunks = sorted(work.glob(f"cycles/r{sb['reference_rate']:g}_s*.exr"))
    seed_means = np.array([compare_exr.read_exr(str(p)).reshape(-1, 3).mean(0) for p in chunks])
    assert len(seed_means) == k, (len(seed_means), k)
    se_b = np.sqrt(vb.reshape(-1, 3).sum(0)) / n
    adv_info = None
    if adv is not None:
        # Cycles' advection bias (advection_bias.py): Brume + D is what Cycles' scheme gives.
        d = np.load(adv)
        adv_json = json.loads(adv.with_suffix(".json").read_text())
        se_d = np.array([adv_json["image_mean_bias"][ch]["se"] for ch in "RGB"])
        print("advection bias D (Cycles' scheme - Brume's): " + ", ".join(
            f"{ch} {adv_json['image_mean_bias'][ch]['bias']:+.2e} +- {se_d[i]:.1e}" for i, ch in enumerate("RGB"))
            + ": comparing Brume + D with Cycles")
        raw_mean = b.reshape(-1, 3).mean(0)
        b = b + d["bias"]
        vb = vb + d["var"]
        se_b = np.sqrt(se_b ** 2 + se_d ** 2)
        adv_info = {"file": str(adv), "image_mean_bias": adv_json["image_mean_bias"], "brume_mean_unadjusted": raw_mean.tolist()}
    mb, mc = b.reshape(-1, 3).mean(0), c.reshape(-1, 3).mean(0)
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
        "advection_bias": adv_info,
        "per_pixel_plain": plain,
        "per_pixel_with_bias_floor": floored,
        "pass": bool(mean_ok.all() and floored["ztest_pass"]),
    }
    summary_json.write_text(json.dumps(summary, indent=1, default=float) + "\n")
    print(f"smoke vs Cycles: {'PASS' if summary['pass'] else 'FAIL'} -> {summary_json}")
    return 0 if summary["pass"] else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
