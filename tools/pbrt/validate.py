#!/usr/bin/env python3
"""pbrt-v4 against the shared Mitsuba 3 references: mean ratio per channel and relMSE.

    tools/.venv/bin/python tools/pbrt/validate.py [--spp 256] [--threads 2] [--pbrt BINARY]
        [--cases cloud_sun cloud_sky cloud_sun_ss] [--tolerance 0.005] [--keep DIR]

Each case exports a shared scene (../shared/scenes/SCENE.toml) with brume2pbrt.py, renders it
with pbrt-v4 (seed 0) and compares the image with ../shared/refs/REF.exr (32,768-spp Mitsuba 3
llvm_ad_rgb references): mean over the image per channel of pbrt / ref, and relMSE (mean over
pixels and RGB of (a - b)^2 / (b^2 + 1e-2), the refs' definition) next to the reference's own
noise. cloud_sun_ss is cloud_sun at max_depth 2 (single scattering). A case passes when every
channel's mean ratio is within --tolerance of 1 (default 0.5%: at 256 spp the image mean's
Monte Carlo noise is ~0.05%, and pbrt uplifts RGB to spectra). Exit status 1 on a failure.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))
import brume2pbrt as b2p  # noqa: E402
import compare_exr  # noqa: E402

SHARED = Path(os.environ.get("BRUME_SHARED", HERE.parents[2] / "shared"))
# case -> (scene, reference, max_depth override)
CASES = {
    "cloud_sun": ("cloud_sun", "cloud_sun", None),
    "cloud_sky": ("cloud_sky", "cloud_sky", None),
    "cloud_sun_ss": ("cloud_sun", "cloud_sun_ss", 2),
}


def run_case(args, pbrt: Path, case: str, workdir: Path) -> dict:
    scene_name, ref_name, depth = CASES[case]
    scene = b2p.bs.load_scene(SHARED / "scenes" / f"{scene_name}.toml")
    out = workdir / f"{case}.pbrt"
    image = b2p.export(scene, out, args.spp, 0, scene.max_depth(depth))
    sec, cpu = b2p.render(pbrt, out, 0, args.threads)
    img = compare_exr.read_exr(str(image))
    ref = compare_exr.read_exr(str(SHARED / "refs" / f"{ref_name}.exr"))
    info = json.loads((SHARED / "refs" / f"{ref_name}.json").read_text())
    c = compare_exr.compare(img, ref)
    ratio = (img.reshape(-1, 3).mean(0) / ref.reshape(-1, 3).mean(0)).tolist()
    ok = all(abs(r - 1.0) <= args.tolerance for r in ratio)
    return {"case": case, "spp": args.spp, "threads": args.threads, "seconds": sec, "cpu_seconds": cpu,
            "mean_ratio_rgb": ratio, "relmse": c["relmse"], "ref_noise_relmse": info["noise_relmse"],
            "warnings": scene.warnings, "pass": ok}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spp", type=int, default=256)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--pbrt", help="pbrt-v4 executable (default: $PBRT, tools/pbrt/build/bin/pbrt, PATH)")
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--tolerance", type=float, default=0.005)
    ap.add_argument("--keep", help="write the exported scenes and images here (default: a temporary folder)")
    ap.add_argument("--json", help="also write the rows here")
    args = ap.parse_args()
    pbrt = b2p.pbrt_binary(args.pbrt)
    rows = []
    with tempfile.TemporaryDirectory(prefix="pbrt-validate-") as tmp:
        workdir = Path(args.keep) if args.keep else Path(tmp)
        workdir.mkdir(parents=True, exist_ok=True)
        for case in args.cases:
            try:
                rows.append(run_case(args, pbrt, case, workdir))
            except (b2p.bs.SceneError, RuntimeError) as e:
                print(f"error: {case}: {e}", file=sys.stderr)
                return 1
            r = rows[-1]
            print(f"{case}: {r['seconds']:.2f} s, mean ratio R/G/B {' / '.join(f'{x:.4f}' for x in r['mean_ratio_rgb'])}, "
                  f"relMSE {r['relmse']:.3e} (ref noise {r['ref_noise_relmse']:.2e}) {'ok' if r['pass'] else 'FAIL'}",
                  flush=True)
    print()
    print(f"pbrt-v4 ({pbrt}) vs shared/refs (Mitsuba 3 llvm_ad_rgb, 32,768 spp), {args.spp} spp, seed 0, "
          f"{args.threads} threads, tolerance {args.tolerance:.1%}")
    print("| case | mean ratio R | G | B | relMSE | ref noise relMSE | pbrt s (process) | result |")
    print("|---|---:|---:|---:|---:|---:|---:|---|")
    for r in rows:
        rr = r["mean_ratio_rgb"]
        print(f"| {r['case']} | {rr[0]:.4f} | {rr[1]:.4f} | {rr[2]:.4f} | {r['relmse']:.3e} | "
              f"{r['ref_noise_relmse']:.2e} | {r['seconds']:.2f} | {'pass' if r['pass'] else 'FAIL'} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    return 0 if all(r["pass"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
