"""pbrt-v4 rows for tools/mitsuba/bench.py (`--pbrt BINARY`): the same scene, spp and seeds,
whole process (parse, NanoVDB load, majorant grid, render, EXR write), `--nthreads` threads.
The export (brume2pbrt.py, incl. the NanoVDB conversion) happens once per scene, untimed."""

from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))
import brume2pbrt as b2p  # noqa: E402
import compare_exr  # noqa: E402


def bench_pbrt(pbrt, shared: Path, name: str, spp: int, repeats: int, threads: int):
    pbrt = b2p.pbrt_binary(pbrt)
    ref = compare_exr.read_exr(str(shared / "refs" / f"{name}.exr"))
    ref_info = json.loads((shared / "refs" / f"{name}.json").read_text())
    times, cpu, errs = [], [], []
    with tempfile.TemporaryDirectory(prefix="bench-pbrt-") as tmp:
        scene = b2p.bs.load_scene(shared / "scenes" / f"{name}.toml")
        out = Path(tmp) / f"{name}.pbrt"
        image = b2p.export(scene, out, spp, 0, scene.max_depth())
        for seed in range(repeats):
            image.unlink(missing_ok=True)
            sec, c = b2p.render(pbrt, out, seed, threads)
            times.append(sec)
            cpu.append(c)
            errs.append(compare_exr.compare(compare_exr.read_exr(str(image)), ref)["relmse"])
            print(f"{name} pbrt-v4 seed {seed}: {sec:.2f} s ({c:.2f} s CPU), relMSE {errs[-1]:.3e}, "
                  f"load average {os.getloadavg()[0]:.2f}", flush=True)
    med = statistics.median(times)
    rel = float(np.mean(errs))
    return {"scene": name, "variant": f"pbrt-v4 (process, {threads} threads)", "spp": spp, "render_s": times,
            "render_s_median": med, "cpu_s": cpu, "cpu_s_median": statistics.median(cpu), "relmse": errs,
            "relmse_mean": rel, "ref_noise_relmse": ref_info["noise_relmse"], "relmse_x_s": rel * med,
            "loadavg": os.getloadavg()}
