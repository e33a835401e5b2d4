#!/usr/bin/env python3
"""Mitsuba 3.9.1 baseline: render time at equal spp and relMSE against the shared references.

    tools/.venv/bin/python tools/mitsuba/bench.py [--spp 256] [--repeats 3]
        [--scenes cloud_sky cloud_sun] [--variants llvm_ad_rgb scalar_rgb] [--brume [BINARY]]
        [--json OUT.json] [--pbrt [BINARY]] [--threads 2]

For each scene and variant: the scene is loaded once, then rendered --repeats times with
seeds 0, 1, 2, ...; the table gives the median render time (scene loading excluded, the
first LLVM render includes its JIT compilation; the kernel cache in ~/.drjit makes later
processes faster), the mean relMSE of those renders against /work/shared/refs/SCENE.exr
(relMSE = mean over pixels and RGB of (a - b)^2 / (b^2 + 1e-2), the refs' own definition),
that minus the reference's own noise_relmse, and relMSE x seconds (inverse efficiency). The
process CPU time (all threads) is printed too: on a machine shared with compilers the wall
time swells with the load average, the CPU time much less; both are printed with the load.
--brume times Brume's own `render` at the same spp in the same run (a speed claim needs both
figures from one run).
A scene named golden/NAME is scenes/golden/NAME.toml against its Mitsuba reference
tests/golden/NAME.exr (issue 17: the golden scenes Mitsuba can render; Cycles references
are refused). --max-depth D renders every scene with max depth D (e.g. cloud_sun with
--max-depth 2 against the refs' cloud_sun_ss: name it cloud_sun_ss).
--pbrt (issue 17) times pbrt-v4 the same way (tools/pbrt/pbrt_bench.py: whole process,
--threads threads, the scene exported once by tools/pbrt/brume2pbrt.py) and prints the
Brume / pbrt-v4 ratio too.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import brume2mitsuba as b2m  # noqa: E402
import compare_exr  # noqa: E402

SHARED = Path(os.environ.get("BRUME_SHARED", Path(__file__).resolve().parents[3] / "shared"))
ROOT = Path(__file__).resolve().parents[2]
# Reference names whose scene is another one at a lower max depth.
DEPTH_VARIANTS = {"cloud_sun_ss": ("cloud_sun", 2)}


def scene_files(shared: Path, name: str):
    """(scene file, reference EXR, reference JSON, max depth override) of bench scene `name`."""
    if name.startswith("golden/"):
        base = name.split("/", 1)[1]
        ref_json = ROOT / "tests" / "golden" / f"{base}.json"
        info = json.loads(ref_json.read_text())
        if "Blender" in str(info.get("renderer", "")):
            raise SystemExit(f"{name}: its reference is a Cycles render, not Mitsuba's")
        return ROOT / "scenes" / "golden" / f"{base}.toml", ROOT / "tests" / "golden" / f"{base}.exr", ref_json, None
    scene, depth = DEPTH_VARIANTS.get(name, (name, None))
    return shared / "scenes" / f"{scene}.toml", shared / "refs" / f"{name}.exr", shared / "refs" / f"{name}.json", depth


def bench_brume(args, shared: Path, name: str):
    """Brume at the same spp, in the same run: wall time of the whole process (load included)."""
    scene_path, ref_path, ref_json, depth = scene_files(shared, name)
    ref = compare_exr.read_exr(str(ref_path))
    ref_info = json.loads(ref_json.read_text())
    times, cpu, errs = [], [], []
    with tempfile.TemporaryDirectory(prefix="bench-brume-") as tmp:
        for seed in range(args.repeats):
            out = Path(tmp) / f"{name.replace('/', '_')}_{seed}.exr"
            cmd = [args.brume, "render", str(scene_path), "-o", str(out), "--spp", str(args.spp), "--seed", str(seed)]
            if depth is not None:
                cmd += ["--max-depth", str(depth)]
            r0 = os.times()
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, capture_output=True, text=True)
            sec = time.perf_counter() - t0
            r1 = os.times()
            if proc.returncode != 0 or not out.is_file():
                print(f"brume: `{' '.join(cmd)}` failed ({proc.returncode}): {(proc.stderr or proc.stdout).strip()[:300]}")
                return None
            times.append(sec)
            cpu.append((r1.children_user - r0.children_user) + (r1.children_system - r0.children_system))
            errs.append(compare_exr.compare(compare_exr.read_exr(str(out)), ref)["relmse"])
            print(f"{name} brume seed {seed}: {sec:.2f} s ({cpu[-1]:.2f} s CPU), relMSE {errs[-1]:.3e}, "
                  f"load average {os.getloadavg()[0]:.2f}", flush=True)
    med = statistics.median(times)
    rel = float(np.mean(errs))
    return {"scene": name, "variant": "brume (process, load incl.)", "spp": args.spp, "render_s": times,
            "render_s_median": med, "cpu_s": cpu, "cpu_s_median": statistics.median(cpu), "relmse": errs,
            "relmse_mean": rel, "ref_noise_relmse": ref_info["noise_relmse"], "relmse_x_s": rel * med,
            "loadavg": os.getloadavg()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spp", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scenes", nargs="+", default=["cloud_sky", "cloud_sun"])
    ap.add_argument("--variants", nargs="+", default=["llvm_ad_rgb", "scalar_rgb"])
    ap.add_argument("--shared", default=str(SHARED), help="the shared folder (scenes/, refs/)")
    ap.add_argument("--brume", nargs="?", const="target/release/brume", metavar="BINARY",
                    help="also time `BINARY render SCENE --spp N --seed S` in the same run (process wall "
                         "time, scene loading included; default binary target/release/brume)")
    ap.add_argument("--json", help="also write the rows here")
    # issue 17: pbrt-v4 in the same run
    ap.add_argument("--pbrt", nargs="?", const="tools/pbrt/build/bin/pbrt", metavar="BINARY",
                    help="also time pbrt-v4 (whole process; default binary tools/pbrt/build/bin/pbrt)")
    ap.add_argument("--threads", type=int, default=2, help="pbrt-v4 --nthreads (with --pbrt)")
    args = ap.parse_args()
    shared = Path(args.shared)
    if args.pbrt:  # issue 17: fail before any render when pbrt-v4 is missing
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "pbrt"))
        import pbrt_bench

        pbrt_bench.b2p.pbrt_binary(args.pbrt)

    rows = []
    for variant in args.variants:
        mi = b2m.setup_mitsuba(variant)
        for name in args.scenes:
            scene_path, ref_path, ref_json, depth = scene_files(shared, name)
            ref = compare_exr.read_exr(str(ref_path))
            ref_info = json.loads(ref_json.read_text())
            scene = b2m.bs.load_scene(scene_path)
            ns = argparse.Namespace(max_depth=depth, alpha=False)
            scene_obj, load_s = b2m.load(mi, scene, ns, args.spp, 0)
            times, cpu, errs = [], [], []
            for seed in range(args.repeats):
                c0 = time.process_time()
                img, sec = b2m.render_array(mi, scene_obj, seed, args.spp)
                cpu.append(time.process_time() - c0)
                times.append(sec)
                errs.append(compare_exr.compare(img[..., :3], ref)["relmse"])
                print(f"{name} {variant} seed {seed}: {sec:.2f} s ({cpu[-1]:.2f} s CPU), relMSE {errs[-1]:.3e}, "
                      f"load average {os.getloadavg()[0]:.2f}", flush=True)
            med = statistics.median(times)
            rel = float(np.mean(errs))
            rows.append({
                "scene": name, "variant": variant, "spp": args.spp, "width": int(scene.film["width"]),
                "height": int(scene.film["height"]), "max_depth": depth or scene.max_depth(), "load_s": load_s,
                "render_s": times, "render_s_median": med,
                "cpu_s": cpu, "cpu_s_median": statistics.median(cpu), "relmse": errs, "relmse_mean": rel,
                "ref_noise_relmse": ref_info["noise_relmse"], "relmse_x_s": rel * med,
                "loadavg": os.getloadavg(),
            })

    if args.brume:
        for name in args.scenes:
            row = bench_brume(args, shared, name)
            if row:
                rows.append(row)

    if args.pbrt:  # issue 17
        for name in args.scenes:
            if name.startswith("golden/") or name in DEPTH_VARIANTS:
                print(f"{name}: pbrt-v4 skipped (pbrt_bench takes the shared scenes)")
                continue
            rows.append(pbrt_bench.bench_pbrt(args.pbrt, shared, name, args.spp, args.repeats, args.threads))

    print()
    print(f"Mitsuba {mi.__version__}, {args.spp} spp, median of {args.repeats} (render only), "
          f"relMSE eps 1e-2 vs shared/refs; cpus {os.cpu_count()}")
    print(f"| scene | variant | render s (median) | all runs s | CPU s (median) | relMSE | relMSE - ref noise | relMSE x s |")
    print("|---|---|---:|---|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['scene']} | {r['variant']} | {r['render_s_median']:.2f} | "
              f"{', '.join(f'{t:.2f}' for t in r['render_s'])} | {r['cpu_s_median']:.2f} | {r['relmse_mean']:.3e} | "
              f"{r['relmse_mean'] - r['ref_noise_relmse']:.3e} | {r['relmse_x_s']:.4f} |")
    # The figure of merit: Brume's relMSE x seconds over each Mitsuba variant's, per scene.
    for name in args.scenes:
        brume = [r for r in rows if r["scene"] == name and r["variant"].startswith("brume")]
        for r in rows:
            if brume and r["scene"] == name and not r["variant"].startswith("brume") and r["relmse_x_s"] > 0:
                who = "" if r["variant"].startswith("pbrt") else "Mitsuba "
                print(f"{name}: Brume / {who}{r['variant']} relMSE x s = "
                      f"{brume[0]['relmse_x_s']:.4f} / {r['relmse_x_s']:.4f} = {brume[0]['relmse_x_s'] / r['relmse_x_s']:.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
