#!/usr/bin/env python3
"""External curves for `bench-error` (benches/README.md "Time against error"): pbrt-v4 and
Mitsuba 3 llvm_ad_rgb rendered at several spp, written as CSVs (spp,render_s,rel_mse).

    export DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1
    tools/.venv/bin/python tools/pbrt/error_curves.py --out benches/results \\
        [--spp 16,64,256,1024] [--threads 2] [--lock /tmp/bench.lock] [--cases cloud_sun cloud_sun_ss]

writes OUT/CASE/pbrt.csv and OUT/CASE/mitsuba_llvm.csv for each case: cloud_sun (max_depth 64,
ref ../shared/refs/cloud_sun.exr) and cloud_sun_ss (max_depth 2, ref cloud_sun_ss.exr).
pbrt-v4's render_s is its whole process (parse, NanoVDB load, majorants, render, EXR write:
the first ~0.1 s is not rendering); Mitsuba's is render only (mi.render + evaluation, the
scene loaded once per case, as tools/mitsuba/bench.py). Each timed run holds --lock
(flock, as `flock /tmp/bench.lock`) and releases it before the next. Seed 0 throughout.
"""

from __future__ import annotations

import argparse
import fcntl
import os
import sys
import tempfile
from contextlib import contextmanager
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE.parent / "mitsuba"))
import brume2pbrt as b2p  # noqa: E402
import compare_exr  # noqa: E402

SHARED = Path(os.environ.get("BRUME_SHARED", HERE.parents[2] / "shared"))
CASES = {"cloud_sun": ("cloud_sun", None), "cloud_sun_ss": ("cloud_sun", 2)}


@contextmanager
def locked(path):
    if not path:
        yield
        return
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="benches/results")
    ap.add_argument("--spp", default="16,64,256,1024")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--pbrt", help="pbrt-v4 executable (default: $PBRT, tools/pbrt/build/bin/pbrt, PATH)")
    ap.add_argument("--lock", default="/tmp/bench.lock", help="flock file held during each timed run ('' for none)")
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--renderers", nargs="+", default=["pbrt", "mitsuba_llvm"], choices=["pbrt", "mitsuba_llvm"])
    args = ap.parse_args()
    spps = [int(s) for s in args.spp.split(",")]
    pbrt = b2p.pbrt_binary(args.pbrt) if "pbrt" in args.renderers else None
    for case in args.cases:
        scene_name, depth = CASES[case]
        ref = compare_exr.read_exr(str(SHARED / "refs" / f"{case}.exr"))
        out_dir = Path(args.out) / case
        out_dir.mkdir(parents=True, exist_ok=True)
        if pbrt is not None:
            rows = []
            with tempfile.TemporaryDirectory(prefix="pbrt-curves-") as tmp:
                scene = b2p.bs.load_scene(SHARED / "scenes" / f"{scene_name}.toml")
                for spp in spps:
                    f = Path(tmp) / f"{case}_{spp}.pbrt"
                    image = b2p.export(scene, f, spp, 0, scene.max_depth(depth))
                    with locked(args.lock):
                        load = os.getloadavg()[0]
                        sec, _ = b2p.render(pbrt, f, 0, args.threads)
                    rel = compare_exr.compare(compare_exr.read_exr(str(image)), ref)["relmse"]
                    rows.append((spp, sec, rel))
                    print(f"{case} pbrt-v4 {spp} spp: {sec:.2f} s, relMSE {rel:.3e} (load {load:.2f})", flush=True)
            write_csv(out_dir / "pbrt.csv", rows)
        if "mitsuba_llvm" in args.renderers:
            import argparse as _ap

            import brume2mitsuba as b2m

            mi = b2m.setup_mitsuba("llvm_ad_rgb")
            scene = b2m.bs.load_scene(SHARED / "scenes" / f"{scene_name}.toml")
            ns = _ap.Namespace(max_depth=depth, alpha=False)
            scene_obj, _ = b2m.load(mi, scene, ns, spps[0], 0)
            b2m.render_array(mi, scene_obj, 0, 1)  # JIT warm-up, untimed
            rows = []
            for spp in spps:
                with locked(args.lock):
                    load = os.getloadavg()[0]
                    img, sec = b2m.render_array(mi, scene_obj, 0, spp)
                rel = compare_exr.compare(img[..., :3], ref)["relmse"]
                rows.append((spp, sec, rel))
                print(f"{case} mitsuba llvm_ad_rgb {spp} spp: {sec:.2f} s, relMSE {rel:.3e} (load {load:.2f})", flush=True)
            write_csv(out_dir / "mitsuba_llvm.csv", rows)
    return 0


def write_csv(path: Path, rows) -> None:
    path.write_text("spp,render_s,rel_mse\n" + "".join(f"{s},{t:.4f},{e:.6e}\n" for s, t, e in rows))
    print(f"wrote {path}")


if __name__ == "__main__":
    sys.exit(main())
