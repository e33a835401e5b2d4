#!/usr/bin/env python3
"""Opt-in checks of the pbrt-v4 tooling (not part of `cargo test`):

    BRUME_PBRT_TESTS=1 tools/.venv/bin/python tools/pbrt/test_brume2pbrt.py

Without pbrt-v4: the exported file's conventions (maxdepth = max_depth - 1, fov on the
shorter axis, `Scale -1 1 1`, media after Camera, constant spectra for grey media), the
NanoVDB grid (converted back with nanovdb_convert: the original values plus one zero voxel
at lo - 1) and the refusal of an environment map. With pbrt-v4 built (tools/pbrt/setup.sh)
also a 64-spp cloud_sky render whose image mean is within 1% of the Mitsuba reference's per
channel. Exit status 0 = all passed; without BRUME_PBRT_TESTS=1 it skips (exit 0).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))
import brume2pbrt as b2p  # noqa: E402

SHARED = Path(os.environ.get("BRUME_SHARED", HERE.parents[2] / "shared"))
FAILED = []


def check(cond: bool, what: str) -> None:
    print(("ok   " if cond else "FAIL ") + what, flush=True)
    if not cond:
        FAILED.append(what)


def main() -> int:
    if os.environ.get("BRUME_PBRT_TESTS") != "1":
        print("skipped: set BRUME_PBRT_TESTS=1 to run the pbrt-v4 tooling checks")
        return 0
    tmp = Path(tempfile.mkdtemp(prefix="test-brume2pbrt-"))
    try:
        scene_path = SHARED / "scenes" / "cloud_sun.toml"
        scene = b2p.bs.load_scene(scene_path)
        out = tmp / "cloud_sun.pbrt"
        b2p.export(scene, out, 64, 0, scene.max_depth())
        text = out.read_text()
        check('"integer maxdepth" 63' in text, "maxdepth is max_depth - 1 (64 -> 63)")
        check('"float fov" 40' in text, "fov_y 40 on the shorter (vertical) axis of 160x120")
        check(text.index("Scale -1 1 1") < text.index("LookAt"), "Scale -1 1 1 before LookAt")
        check(text.index("Camera") < text.index("MakeNamedMedium") < text.index("WorldBegin"),
              "media declared after Camera, before WorldBegin")
        check('"spectrum sigma_a" [ 300 0.1 900 0.1 ]' in text and '"spectrum sigma_s" [ 300 0.9 900 0.9 ]' in text,
              "grey albedo 0.9 as constant spectra sigma_a 0.1, sigma_s 0.9")
        check('"float scale" 15' in text and '"float g" 0.3' in text, "density_scale and anisotropy")
        check('"point3 to" [ -0.4 -1 -0.3 ] "rgb L" [ 3 3 3 ]' in text, "sun direction and irradiance")

        # A portrait film: pbrt's fov is then horizontal.
        tall = tmp / "tall.toml"
        tall.write_text(scene_path.read_text().replace("width  = 160", "width  = 90")
                        .replace('file          = "../assets/cloud.vdb"', f'file          = "{SHARED / "assets/cloud.vdb"}"')
                        .replace('file = "../assets/floor.gltf"', f'file = "{SHARED / "assets/floor.gltf"}"'))
        ts = b2p.bs.load_scene(tall)
        b2p.export(ts, tmp / "tall.pbrt", 4, 0, ts.max_depth())
        fov = float(re.search(r'"float fov" ([0-9.]+)', (tmp / "tall.pbrt").read_text()).group(1))
        want = math.degrees(2 * math.atan(math.tan(math.radians(20.0)) * 90 / 120))
        check(abs(fov - want) < 1e-6, f"90x120 film: fov {fov:.6f} = horizontal {want:.6f}")

        # The NanoVDB grid: the original voxels plus an active zero at lo - 1.
        import pyopenvdb as vdb

        back = tmp / "back.vdb"
        proc = subprocess.run([shutil.which("nanovdb_convert") or "nanovdb_convert", "-f",
                               str(tmp / "cloud_sun.vol0.nvdb"), str(back)], capture_output=True, text=True)
        check(proc.returncode == 0, "nanovdb_convert reads the .nvdb back")
        if proc.returncode == 0:
            orig = vdb.read(str(SHARED / "assets/cloud.vdb"), "density")
            got = vdb.read(str(back), "density")
            lo, hi = orig.evalActiveVoxelBoundingBox()
            glo, ghi = got.evalActiveVoxelBoundingBox()
            check(tuple(glo) == tuple(c - 1 for c in lo) and tuple(ghi) == tuple(hi),
                  f"padded active box {glo}..{ghi} = original {lo}..{hi} with lo - 1")
            shape = tuple(h - l + 3 for l, h in zip(lo, hi))
            a = np.zeros(shape, dtype=np.float32)
            b = np.zeros(shape, dtype=np.float32)
            start = tuple(c - 1 for c in lo)
            orig.copyToArray(a, ijk=start)
            got.copyToArray(b, ijk=start)
            check(np.array_equal(a, b), "NanoVDB values equal the original grid's (the pad is 0)")
            # pbrt's medium bounds are the grid's worldBBox (GridData: 296-byte name block,
            # 264-byte Map, then 6 doubles): it must be index [lo - 1, hi + 1].
            import struct

            data = (tmp / "cloud_sun.vol0.nvdb").read_bytes()
            g = data.find(b"NanoVDB0", 8)
            box = np.array(struct.unpack_from("<6d", data, g + 560))
            o = np.array(orig.transform.indexToWorld((0.0, 0.0, 0.0)))
            vox = np.array(orig.transform.indexToWorld((1.0, 1.0, 1.0))) - o
            want = np.r_[o + vox * (np.array(lo) - 1), o + vox * (np.array(hi) + 1)]
            check(g > 0 and np.allclose(box, want, atol=1e-9), f"NanoVDB world box {box} = index [lo - 1, hi + 1]")

        # What pbrt cannot express is refused with the key named.
        hdri = HERE.parents[1] / "scenes" / "golden" / "cloud_hdri_small.toml"
        if hdri.is_file():
            try:
                b2p.export(b2p.bs.load_scene(hdri), tmp / "hdri.pbrt", 4, 0, 8)
                check(False, "an environment map is refused")
            except b2p.bs.SceneError as e:
                check("[environment].map" in str(e), f"an environment map is refused: {e}")

        pbrt = next((p for p in (os.environ.get("PBRT"), b2p.DEFAULT_PBRT, shutil.which("pbrt"))
                     if p and Path(p).is_file()), None)
        if pbrt is None:
            print("note: pbrt-v4 not built (tools/pbrt/setup.sh): render check skipped")
        else:
            import compare_exr

            sky = b2p.bs.load_scene(SHARED / "scenes" / "cloud_sky.toml")
            image = b2p.export(sky, tmp / "cloud_sky.pbrt", 64, 0, sky.max_depth())
            b2p.render(Path(pbrt), tmp / "cloud_sky.pbrt", 0, 2)
            img = compare_exr.read_exr(str(image))
            ref = compare_exr.read_exr(str(SHARED / "refs" / "cloud_sky.exr"))
            ratio = img.reshape(-1, 3).mean(0) / ref.reshape(-1, 3).mean(0)
            check(bool(np.all(np.abs(ratio - 1) < 0.01)), f"pbrt-v4 cloud_sky 64 spp mean ratio {ratio} within 1%")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print("all passed" if not FAILED else f"{len(FAILED)} failed")
    return 1 if FAILED else 0


if __name__ == "__main__":
    sys.exit(main())
