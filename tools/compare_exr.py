#!/usr/bin/env python3
"""Compares two EXR images: mean ratio, relMSE, MSE and a per-pixel z-test.

    tools/.venv/bin/python tools/compare_exr.py TEST.exr REF.exr [--var-a TEST.var.exr]
        [--var-b REF.var.exr] [--chunks-a K] [--chunks-b K] [--alpha 0.01] [--json]

Metrics, over all pixels and the R, G, B channels (alpha ignored):
- mean ratio = mean(A) / mean(B);
- relMSE = mean((A - B)^2 / (B^2 + 1e-2)). The epsilon 1e-2 is the one the references'
  "noise_relmse" uses (/work/shared/refs/*.json: it equals mean(var / (ref^2 + 1e-2)) to 7
  digits), so E[relMSE(test, ref)] = relMSE(test, truth) + noise. relMSE with 1e-4 is printed
  too (--eps sets the main one);
- expected relMSE from noise alone, mean((varA + varB) / (B^2 + eps)), when variances are given;
- z-test: z = (A - B) / sqrt(varA + varB) per pixel-channel, two-sided, Sidak-corrected to a
  family-wise level alpha over all N pixel-channels (per-test level 1 - (1 - alpha)^(1/N)).
  When a variance image comes from K chunks it is itself an estimate with K - 1 degrees of
  freedom: the p-values then use Student's t with Welch-Satterthwaite degrees of freedom
  (chunk counts from --chunks-a/-b or from the .json beside the variance image). Pixel-channels
  agreeing to 1e-5 relative (float32 rounding) pass; those with zero variance on both sides
  must agree so. --downsample-b F averages B
  over FxF blocks first (for a render made at 1/F of the reference's size). --robust-var
  floors each variance at its 3x3 neighbourhood mean (see neighbourhood_floor).
Exit status 0 if the z-test passes (or was not run), 1 if it fails.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

import numpy as np


def read_exr(path: str) -> np.ndarray:
    os.environ.setdefault("DRJIT_NO_LLVM", "1")
    import mitsuba as mi

    if mi.variant() is None:
        mi.set_variant("scalar_rgb")
    arr = np.array(mi.Bitmap(path), dtype=np.float64)
    if arr.ndim == 2:
        arr = arr[..., None]
    return arr[..., :3] if arr.shape[-1] >= 3 else arr


def block_mean(img: np.ndarray, f: int) -> np.ndarray:
    h, w = img.shape[0] // f * f, img.shape[1] // f * f
    return img[:h, :w].reshape(h // f, f, w // f, f, -1).mean(axis=(1, 3))


def _betacf(a, b, x, iters=300):
    """Continued fraction of the regularised incomplete beta (Numerical Recipes' betacf), vectorised."""
    tiny = 1e-300
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c = np.ones_like(x)
    d = 1.0 - qab * x / qap
    d = np.where(np.abs(d) < tiny, tiny, d)
    d = 1.0 / d
    h = d.copy()
    for m in range(1, iters + 1):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = np.where(np.abs(d) < tiny, tiny, d)
        c = 1.0 + aa / c
        c = np.where(np.abs(c) < tiny, tiny, c)
        d = 1.0 / d
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = np.where(np.abs(d) < tiny, tiny, d)
        c = 1.0 + aa / c
        c = np.where(np.abs(c) < tiny, tiny, c)
        d = 1.0 / d
        delta = d * c
        h *= delta
        if np.all(np.abs(delta - 1.0) < 1e-14):
            break
    return h


def betainc(a, b, x):
    """Regularised incomplete beta I_x(a, b) for arrays a, b, x in [0, 1]."""
    a, b, x = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float), np.asarray(x, float))
    lbeta = np.vectorize(math.lgamma)(a + b) - np.vectorize(math.lgamma)(a) - np.vectorize(math.lgamma)(b)
    with np.errstate(divide="ignore"):
        front = np.exp(lbeta + a * np.log(np.where(x > 0, x, 1)) + b * np.log(np.where(x < 1, 1 - x, 1)))
    direct = x < (a + 1) / (a + b + 2)
    xs = np.where(direct, x, 1 - x)
    cf = np.where(direct, _betacf(a, b, xs), _betacf(b, a, xs))
    out = np.where(direct, front * cf / a, 1.0 - front * cf / b)
    out = np.where(x <= 0, 0.0, np.where(x >= 1, 1.0, out))
    return out


def two_sided_p(z: np.ndarray, dof: np.ndarray | None) -> np.ndarray:
    """P(|T| >= |z|): normal when dof is None or infinite, else Student's t with dof."""
    az = np.abs(z)
    normal = np.vectorize(math.erfc)(az / math.sqrt(2.0))
    if dof is None:
        return normal
    # Beyond 1e6 degrees of freedom t is the normal to 1e-6, and the continued fraction of
    # betainc loses all precision (it returned negative p at dof ~1e14).
    finite = np.isfinite(dof) & (dof < 1e6)
    nu = np.where(finite, dof, 1.0)
    t = betainc(nu / 2.0, 0.5, nu / (nu + az * az))
    return np.where(finite, t, normal)


def chunks_for(var_path: str | None, given: int | None) -> int | None:
    if given is not None or var_path is None:
        return given
    stem = var_path[:-len(".var.exr")] if var_path.endswith(".var.exr") else None
    if stem and Path(stem + ".json").is_file():
        try:
            return int(json.loads(Path(stem + ".json").read_text())["chunks"])
        except (ValueError, KeyError):
            return None
    return None


def neighbourhood_floor(var: np.ndarray) -> np.ndarray:
    """max(var, mean of var over the pixel's 3x3 neighbourhood): a chunk variance that came out
    low by chance (which, for skewed per-sample values, happens together with a low mean) is
    raised to its neighbours'. Never lowers a variance, so the test only gets more lenient."""
    padded = np.pad(var, ((1, 1), (1, 1), (0, 0)), mode="edge")
    h, w = var.shape[:2]
    local = sum(padded[dy:dy + h, dx:dx + w] for dy in range(3) for dx in range(3)) / 9.0
    return np.maximum(var, local)


def compare(a, b, var_a=None, var_b=None, chunks_a=None, chunks_b=None, eps=1e-2, alpha=0.01,
            robust_var=False) -> dict:
    if a.shape != b.shape:
        raise SystemExit(f"error: image sizes differ: {a.shape} vs {b.shape}")
    diff = a - b
    out = {
        "pixels": int(a.shape[0] * a.shape[1]),
        "mean_a": a.reshape(-1, a.shape[-1]).mean(0).tolist(),
        "mean_b": b.reshape(-1, b.shape[-1]).mean(0).tolist(),
        "mean_ratio": float(a.mean() / b.mean()),
        "relmse_eps": eps,
        "relmse": float(np.mean(diff ** 2 / (b ** 2 + eps))),
        "relmse_eps1e-4": float(np.mean(diff ** 2 / (b ** 2 + 1e-4))),
        "mse": float(np.mean(diff ** 2)),
        "nonfinite_a": int((~np.isfinite(a)).sum()),
    }
    if var_a is None and var_b is None:
        return out
    va = np.zeros_like(a) if var_a is None else var_a
    vb = np.zeros_like(b) if var_b is None else var_b
    if robust_var:
        va, vb = neighbourhood_floor(va), neighbourhood_floor(vb)
    vsum = va + vb
    out["expected_relmse_from_noise"] = float(np.mean(vsum / (b ** 2 + eps)))
    # Standard error of the mean ratio, taking pixels as independent.
    out["mean_ratio_sigma"] = float(math.sqrt(vsum.sum()) / vsum.size / b.mean())
    n = diff.size
    per_test = 1.0 - (1.0 - alpha) ** (1.0 / n)
    zero = vsum <= 0
    tol = 1e-5 * np.maximum(np.abs(b), 1e-3)
    zero_fail = zero & (np.abs(diff) > tol)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(zero, 0.0, diff / np.sqrt(np.where(zero, 1.0, vsum)))
    dof = None
    if (var_a is not None and chunks_a) or (var_b is not None and chunks_b):
        # Welch-Satterthwaite; a side without a chunk count counts as exact (infinite dof).
        num = vsum ** 2
        den = np.zeros_like(vsum)
        if var_a is not None:
            den += va ** 2 / (chunks_a - 1) if chunks_a else 0.0
        if var_b is not None:
            den += vb ** 2 / (chunks_b - 1) if chunks_b else 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            dof = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.inf)
    p = two_sided_p(z, dof)
    # Differences within float32 accumulation rounding (1e-5 relative) always agree: constant
    # background pixels carry chunk variances of ~1e-19 that would make rounding look significant.
    within_rounding = np.abs(diff) <= tol
    p = np.where(zero | within_rounding, 1.0, p)
    fails = (p < per_test) | zero_fail
    tested = ~(zero | within_rounding)
    out.update({
        "ztest_alpha": alpha,
        "ztest_per_test_level": per_test,
        "ztest_n": int(n),
        "ztest_distribution": "normal" if dof is None else f"student-t (Welch dof, median {float(np.median(dof[np.isfinite(dof)])) if np.isfinite(dof).any() else float('inf'):.1f})",
        "ztest_chi2_mean": float(np.mean(z[tested] ** 2)) if tested.any() else 0.0,
        "ztest_max_abs_z": float(np.max(np.abs(z[tested]))) if tested.any() else 0.0,
        "ztest_min_p": float(np.min(p)),
        "ztest_failures": int(fails.sum()),
        "ztest_zero_variance": int(zero.sum()),
        "ztest_within_rounding": int(within_rounding.sum()),
        "ztest_pass": bool(not fails.any()),
        "ztest_robust_var": robust_var,
    })
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", help="the image under test")
    ap.add_argument("b", help="the reference")
    ap.add_argument("--var-a", help="per-pixel variance of A's mean")
    ap.add_argument("--var-b", help="per-pixel variance of B's mean")
    ap.add_argument("--chunks-a", type=int, help="chunks behind --var-a (default: from its .json)")
    ap.add_argument("--chunks-b", type=int, help="chunks behind --var-b (default: from its .json)")
    ap.add_argument("--eps", type=float, default=1e-2, help="relMSE epsilon (default 1e-2, the refs')")
    ap.add_argument("--alpha", type=float, default=0.01, help="family-wise level of the z-test")
    ap.add_argument("--downsample-b", type=int, default=1, metavar="F",
                    help="average B (and var B / F^2) over FxF pixel blocks first: a box-filtered render at 1/F "
                         "of B's size is compared exactly")
    ap.add_argument("--robust-var", action="store_true",
                    help="floor each variance at its 3x3 neighbourhood mean before the z-test")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)

    a, b = read_exr(args.a), read_exr(args.b)
    var_a = read_exr(args.var_a) if args.var_a else None
    var_b = read_exr(args.var_b) if args.var_b else None
    if args.downsample_b > 1:
        b = block_mean(b, args.downsample_b)
        if var_b is not None:
            # The mean of F^2 independent pixels: variance of the mean / F^2.
            var_b = block_mean(var_b, args.downsample_b) / args.downsample_b ** 2
    res = compare(a, b, var_a, var_b, chunks_for(args.var_a, args.chunks_a), chunks_for(args.var_b, args.chunks_b),
                  eps=args.eps, alpha=args.alpha, robust_var=args.robust_var)
    res["a"], res["b"] = args.a, args.b
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        print(f"A = {args.a}\nB = {args.b}")
        print(f"mean A {np.round(res['mean_a'], 6).tolist()}  mean B {np.round(res['mean_b'], 6).tolist()}  "
              f"ratio {res['mean_ratio']:.6f}")
        print(f"relMSE (eps {res['relmse_eps']:g}) {res['relmse']:.4e}   relMSE (eps 1e-4) {res['relmse_eps1e-4']:.4e}   "
              f"MSE {res['mse']:.4e}")
        if "ztest_pass" in res:
            print(f"expected relMSE from the variances {res['expected_relmse_from_noise']:.4e}   "
                  f"mean ratio sigma {res['mean_ratio_sigma']:.2e}")
            print(f"z-test ({res['ztest_distribution']}{', 3x3 variance floor' if res['ztest_robust_var'] else ''}): mean z^2 {res['ztest_chi2_mean']:.3f}, max |z| "
                  f"{res['ztest_max_abs_z']:.2f}, min p {res['ztest_min_p']:.2e} vs Sidak level "
                  f"{res['ztest_per_test_level']:.2e} (alpha {res['ztest_alpha']}, N {res['ztest_n']}): "
                  f"{res['ztest_failures']} failures -> {'PASS' if res['ztest_pass'] else 'FAIL'}")
    return 0 if res.get("ztest_pass", True) else 1


if __name__ == "__main__":
    sys.exit(main())
