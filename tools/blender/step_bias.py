#!/usr/bin/env python3
"""Measures Cycles 3.4's volume step bias from paired renders at several step rates, and
writes it into a golden reference's JSON (tools/blender/golden.sh runs it):

    tools/.venv/bin/python tools/blender/step_bias.py REF.json WORKDIR --rates R 2R 4R 8R \\
        --seeds S1 S2 ... [--scene SCENE.toml] [--spp-per-chunk N]

WORKDIR holds WORKDIR/r{rate}_s{seed}.exr for every rate and seed (the same seeds at every
rate: common random numbers, so the differences between rates are much less noisy than the
images). Cycles 3.4 ray-marches heterogeneous volumes with steps of rate x voxel size; its
bias b(r) = c r^p vanishes with the rate. From the paired image-mean differences
D(k) = mean(k R) - mean(R) = c R^p (k^p - 1) (k = 2, 4, 8) the order p is fitted
(2^p = (D(8) - D(4)) / (D(4) - D(2))) and the bias at the reference rate R is
b(R) = D(2) / (2^p - 1). A fit that noise makes meaningless (D not monotone, or p outside
[0.5, 3]) falls back to p = 1, the conservative choice for p >= 1 (b(R) <= D(2)).

Per pixel, the paired difference d = I(2R) - I(R) bounds the bias at R for any order p >= 1;
its z-scores against the across-seed standard error say whether any pixel's bias is
detectable at all. Written into REF.json under "cycles_step_bias": the per-rate means, the
fit, the relative bias of the reference's mean per channel with its standard error, a
conservative bound (|b| + 3 se, per channel) and the per-pixel figures; REF.bias.exr (beside
REF.json) holds the per-pixel bias bound |I(2R) - I(R)| + 3 se, which tests/tests/golden.rs adds
in quadrature to the reference's standard deviation.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE.parent / "common"))
import compare_exr  # noqa: E402


def fmt_rate(r: float) -> str:
    return f"{r:g}"


def main(argv) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("json")
    ap.add_argument("workdir")
    ap.add_argument("--rates", type=float, nargs="+", required=True, help="R first, then 2R, 4R, 8R")
    ap.add_argument("--seeds", type=int, nargs="+", required=True)
    ap.add_argument("--scene", help="the scene, for the sha256 of its files")
    ap.add_argument("--spp-per-chunk", type=int)
    ap.add_argument("--bias-from", help="copy cycles_step_bias from this reference JSON instead of measuring")
    args = ap.parse_args(argv)
    work = Path(args.workdir)
    if args.bias_from:
        return copy_bias(args)
    rates = args.rates
    # Each rate uses the seeds of --seeds whose render exists (at least 2), paired with the
    # reference rate's render of the same seed.
    seeds = {r: [s for s in args.seeds if (work / f"r{fmt_rate(r)}_s{s}.exr").is_file()] for r in rates}
    for r in rates[1:]:
        seeds[r] = [s for s in seeds[r] if s in seeds[rates[0]]]
        if len(seeds[r]) < 2:
            raise SystemExit(f"{work}: rate {r:g} has {len(seeds[r])} paired render(s); 2 or more needed")
    read = {(r, s): compare_exr.read_exr(str(work / f"r{fmt_rate(r)}_s{s}.exr")) for r in rates for s in seeds[r]}
    img_mean = {k: v.reshape(-1, 3).mean(0) for k, v in read.items()}
    mean_r = np.mean([img_mean[(rates[0], s)] for s in seeds[rates[0]]], 0)
    diffs = {r: np.array([img_mean[(r, s)] - img_mean[(rates[0], s)] for s in seeds[r]]) for r in rates[1:]}
    d = {r: diffs[r].mean(0) for r in rates[1:]}
    se = {r: diffs[r].std(0, ddof=1) / math.sqrt(len(seeds[r])) for r in rates[1:]}
    means = {r: np.array([img_mean[(r, s)] for s in seeds[r]]) for r in rates}
    ks = [r / rates[0] for r in rates[1:]]
    fit = []
    for c in range(3):
        d2, d4, d8 = (d[r][c] for r in rates[1:4])
        p = None
        if (d4 - d2) != 0 and (d8 - d4) / (d4 - d2) > 0:
            p = math.log2((d8 - d4) / (d4 - d2))
        ok = p is not None and 0.5 <= p <= 3.0 and np.sign(d2) == np.sign(d4) == np.sign(d8) and abs(d2) < abs(d4) < abs(d8)
        p_used = p if ok else 1.0
        b = d2 / (2.0 ** p_used - 1.0)
        b_se = se[rates[1]][c] / (2.0 ** p_used - 1.0)
        fit.append({"channel": "RGB"[c], "order_fitted": p, "order_used": p_used, "fit_ok": bool(ok),
                    "bias_abs": b, "bias_se": b_se, "bias_rel": b / mean_r[c], "bias_rel_se": b_se / mean_r[c],
                    "bias_rel_bound": (abs(b) + 3.0 * b_se) / mean_r[c],
                    "extrapolated_mean": mean_r[c] - b})
    # Per pixel: the paired difference between 2R and R.
    r2 = rates[1]
    pd = np.stack([read[(r2, s)] - read[(rates[0], s)] for s in seeds[r2]])   # (seed, h, w, 3)
    pd_mean = pd.mean(0)
    pd_se = pd.std(0, ddof=1) / math.sqrt(len(seeds[r2]))
    ref = np.mean([read[(rates[0], s)] for s in seeds[rates[0]]], 0)
    # Pixels whose paired difference is exactly 0 on every seed (the sky, unchanged by the step)
    # have no z; the others are tested against their across-seed standard error.
    moving = pd_se > 0
    z = np.where(moving, pd_mean / np.where(moving, pd_se, 1.0), 0.0)
    bright = ref > 0.05 * ref.mean()
    rel = np.abs(pd_mean) / np.maximum(ref, 1e-12)
    out = {
        "method": "paired renders (same seeds) at step rates R, 2R, 4R, 8R; image-mean differences fitted by "
                  "b(r) = c r^p, bias at R = D(2R) / (2^p - 1) (p = 1 where the fit is noise); per pixel the "
                  "paired difference I(2R) - I(R), which bounds the bias at R for p >= 1",
        "reference_rate": rates[0], "rates": rates, "seeds": {fmt_rate(r): seeds[r] for r in rates}, "spp_per_chunk": args.spp_per_chunk,
        "image_mean_per_rate": {fmt_rate(r): means[r].mean(0).tolist() for r in rates},
        "paired_mean_difference_to_R": {fmt_rate(r): {"d": d[r].tolist(), "se": se[r].tolist()} for r in rates[1:]},
        "rate_factors": ks,
        "fit": fit,
        "bias_rel_bound_max": max(f["bias_rel_bound"] for f in fit),
        "per_pixel_2R_minus_R": {
            "max_abs_z": float(np.abs(z).max()), "beyond_4_sigma": int((np.abs(z) > 4).sum()),
            "n": int(moving.sum()), "mean_z2": float((z[moving] ** 2).mean()),
            "rel_p99_bright": float(np.quantile(rel[bright], 0.99)), "rel_p50_bright": float(np.quantile(rel[bright], 0.5)),
        },
    }
    path = Path(args.json)
    # Per-pixel bias bound image beside the reference: |I(2R) - I(R)| + 3 se (>= the bias at R
    # for any order p >= 1, the paired noise included), read by tests/tests/golden.rs.
    bias_img = np.abs(pd_mean) + 3.0 * pd_se
    import mitsuba as mi

    if mi.variant() is None:
        mi.set_variant("scalar_rgb")
    bias_path = path.with_suffix(".bias.exr")
    mi.Bitmap(np.ascontiguousarray(bias_img.astype(np.float32)), mi.Bitmap.PixelFormat.RGB).write(str(bias_path))
    out["per_pixel_bias_image"] = {"file": bias_path.name, "definition": "|I(2R) - I(R)| + 3 se per pixel-channel",
                                   "mean_rel_to_ref": float((bias_img / np.maximum(ref, 1e-6))[bright].mean())}
    info = json.loads(path.read_text()) if path.is_file() else {}
    info["renderer"] = "Blender 3.4.1 Cycles (CPU), tools/blender/golden.sh"
    info["step_rate"] = rates[0]
    if args.spp_per_chunk:
        info["spp_per_chunk"] = args.spp_per_chunk
        info["spp_total"] = args.spp_per_chunk * info.get("chunks", 0)
    if args.scene:
        import brume_scene as bs

        scene = bs.load_scene(args.scene)
        info["sha256"] = {k: v for k, v in scene.sha256_map().items()}
    info["cycles_step_bias"] = out
    path.write_text(json.dumps(info, indent=1) + "\n")
    for f in fit:
        print(f"{f['channel']}: order {f['order_fitted']} (used {f['order_used']:g}), bias at rate {rates[0]:g}: "
              f"{f['bias_rel']:+.2e} +- {f['bias_rel_se']:.1e} relative (bound {f['bias_rel_bound']:.2e})")
    pp = out["per_pixel_2R_minus_R"]
    print(f"per pixel I({fmt_rate(rates[1])}) - I({fmt_rate(rates[0])}): max |z| {pp['max_abs_z']:.2f}, "
          f"{pp['beyond_4_sigma']} of {pp['n']} beyond 4 sigma, mean z^2 {pp['mean_z2']:.3f}")
    print(f"-> {path}")
    return 0


def copy_bias(args) -> int:
    path = Path(args.json)
    info = json.loads(path.read_text())
    src = json.loads(Path(args.bias_from).read_text())
    info["renderer"] = "Blender 3.4.1 Cycles (CPU), tools/blender/golden.sh"
    info["step_rate"] = args.rates[0]
    if args.spp_per_chunk:
        info["spp_per_chunk"] = args.spp_per_chunk
        info["spp_total"] = args.spp_per_chunk * info.get("chunks", 0)
    if args.scene:
        import brume_scene as bs

        info["sha256"] = bs.load_scene(args.scene).sha256_map()
    if src.get("step_rate") != args.rates[0]:
        raise SystemExit(f"{args.bias_from}: step rate {src.get('step_rate')}, not {args.rates[0]}")
    info["cycles_step_bias"] = {**src["cycles_step_bias"], "copied_from": str(args.bias_from)}
    path.write_text(json.dumps(info, indent=1) + "\n")
    print(f"cycles_step_bias copied from {args.bias_from} -> {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
