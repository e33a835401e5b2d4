"""Headless round trip of the Brume add-on: scene file -> Blender (tools/blender/brume2blender.py)
-> scene file (io_scene_brume.export_scene), then the two scene files are compared key by key
(camera frame and fov, film, depth, lights, environment, volume transforms as matrices,
principled shader keys, mesh bounding boxes and triangle counts) within 1e-5.

    blender -b --factory-startup --python-exit-code 1 -P tools/blender/addon/roundtrip.py -- \\
        SCENE.toml [SCENE2.toml ...] [--out DIR]

Exit status 1 on any difference (each printed). With --render, also renders both files with
the built brume binary (target/release/brume) at the scene's spp and compares them with
`brume compare` (a z-test; the files are not bit-identical: meshes come back as non-indexed
triangles and transforms as matrices).
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import bpy
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE.parent.parent / "common"))
import brume2blender as b2b  # noqa: E402
import brume_scene as bs  # noqa: E402
import io_scene_brume  # noqa: E402

TOL = 1e-5


class Diff:
    def __init__(self, name):
        self.name, self.errors = name, []

    def close(self, what, a, b, tol=TOL):
        a, b = np.asarray(a, float), np.asarray(b, float)
        if a.shape != b.shape or not np.allclose(a, b, rtol=tol, atol=tol):
            self.errors.append(f"{what}: {a.tolist()} != {b.tolist()}")

    def equal(self, what, a, b):
        if a != b:
            self.errors.append(f"{what}: {a!r} != {b!r}")


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def compare_camera(d: Diff, a: dict, b: dict):
    pa, la, ua = bs.camera_frame(a)
    pb, lb, ub = bs.camera_frame(b)
    d.close("camera.position", pa, pb)
    fa, fb = unit(la - pa), unit(lb - pb)
    d.close("camera view direction", fa, fb)
    # Up only matters orthogonalised against the view direction.
    d.close("camera up", unit(ua - fa * np.dot(ua, fa)), unit(ub - fb * np.dot(ub, fb)))
    for k in ("fov_y", "height", "aperture_radius", "focus_distance"):
        if k in a or k in b:
            d.close(f"camera.{k}", a.get(k, 0.0), b.get(k, 0.0))
    d.equal("camera.kind", a.get("kind", "perspective"), b.get("kind", "perspective"))


def compare_lights(d: Diff, a: list, b: list):
    d.equal("number of lights", len(a), len(b))
    for i, (x, y) in enumerate(zip(a, b)):
        d.equal(f"lights[{i}].kind", x["kind"], y["kind"])
        for k in ("position", "irradiance", "intensity", "radiance", "radius", "angle", "cutoff_angle", "beam_width"):
            if k in x or k in y:
                d.close(f"lights[{i}].{k}", x.get(k, 0.0), y.get(k, 0.0))
        for k in ("direction",):
            if k in x:
                d.close(f"lights[{i}].{k}", unit(x[k]), unit(y[k]))
        if "look_at" in x:
            d.close(f"lights[{i}] axis", unit(np.subtract(x["look_at"], x["position"])),
                    unit(np.subtract(y["look_at"], y["position"])))


def compare_env(d: Diff, a, b):
    if a is None or b is None:
        d.equal("environment present", a is None, b is None)
        return
    if "map" in a:
        d.equal("environment.map", str(Path(a["map"]).name), str(Path(b.get("map", "")).name))
        d.close("environment.scale", a.get("scale", 1.0), b.get("scale", 1.0))
        ra, rb = a.get("rotate_y", 0.0), b.get("rotate_y", 0.0)
        d.close("environment.rotate_y (mod 360)", ((ra - rb + 180) % 360) - 180, 0.0, tol=1e-4)
    else:
        d.close("environment.radiance", a["radiance"], b.get("radiance", [0, 0, 0]))


def compare_volumes(d: Diff, sa: bs.Scene, a: list, b: list):
    d.equal("number of volumes", len(a), len(b))
    for i, (x, y) in enumerate(zip(a, b)):
        d.equal(f"volumes[{i}].file", str(sa.resolve(x["file"])), str(Path(y["file"]).resolve()))
        d.close(f"volumes[{i}].transform", bs.scene_transform(x.get("transform")), bs.scene_transform(y.get("transform")))
        if "shader" in x:
            sx = {**io_scene_brume_defaults(), **x["shader"]}
            sy = {**io_scene_brume_defaults(), **y["shader"]}
            for k in sorted(set(sx) | set(sy)):
                if isinstance(sx.get(k), str) or isinstance(sy.get(k), str):
                    d.equal(f"volumes[{i}].shader.{k}", sx.get(k), sy.get(k))
                else:
                    d.close(f"volumes[{i}].shader.{k}", sx.get(k), sy.get(k))
        if "density_scale" in x:
            # sigma_t per channel and the albedo are what the v1 keys mean.
            ex, ey = np.asarray(x.get("extinction_color", [1.0] * 3)), np.asarray(y.get("extinction_color", [1.0] * 3))
            d.close(f"volumes[{i}] sigma_t per channel", x["density_scale"] * ex, y.get("density_scale", 0.0) * ey)
        if "phase" in x or "phase" in y:
            px, py_ = x.get("phase", {}), y.get("phase", {})
            d.equal(f"volumes[{i}].phase.kind", px.get("kind"), py_.get("kind"))
            for k in ("g", "g1", "g2", "weight"):
                if k in px or k in py_:
                    d.close(f"volumes[{i}].phase.{k}", px.get(k, 0.0), py_.get(k, 0.0))
        for k in ("albedo", "anisotropy", "emission_scale", "emission_color"):
            if k in x or k in y:
                d.close(f"volumes[{i}].{k}", x.get(k, 0.0), y.get(k, 0.0))
        for k in ("velocity_grid", "emission_grid"):
            d.equal(f"volumes[{i}].{k}", x.get(k), y.get(k))
        if "velocity_scale" in x or "velocity_scale" in y:
            d.close(f"volumes[{i}].velocity_scale", x.get("velocity_scale", 1.0), y.get("velocity_scale", 1.0))


def io_scene_brume_defaults():
    return {**b2b.PRINCIPLED_DEFAULTS, "kind": "principled", "density_grid": "density"}


def mesh_stats(scene: bs.Scene, meshes: list):
    tris, lo, hi = 0, np.full(3, np.inf), np.full(3, -np.inf)
    for m in meshes:
        for p in bs.mesh_primitives(scene, m):
            tris += len(p.indices)
            blo, bhi = bs.primitive_bbox(p)
            lo, hi = np.minimum(lo, blo), np.maximum(hi, bhi)
    return tris, lo, hi


def roundtrip(path: Path, out_dir: Path, render: bool) -> list:
    d = Diff(path.name)
    args = b2b.parse_args([str(path), "-o", str(out_dir / (path.stem + ".blender.exr"))])
    original, _ = b2b.build(args)
    exported = out_dir / path.name
    report = io_scene_brume.export_scene(bpy.context.scene, exported)
    for r in report:
        print(f"  {path.name}: cannot express: {r}")
    back = bs.load_scene(exported)
    a, b = original.data, back.data
    for k in ("width", "height", "spp", "seed"):
        d.equal(f"film.{k}", int(a["film"].get(k, {"spp": 64, "seed": 0}.get(k, 0))), int(b["film"].get(k, 0)))
    fa, fb = a["film"].get("filter", {"kind": "box"}), b["film"].get("filter", {"kind": "box"})
    d.equal("film.filter.kind", fa.get("kind"), fb.get("kind"))
    d.equal("integrator.max_depth", original.max_depth(), back.max_depth())
    compare_camera(d, a["camera"], b["camera"])
    compare_lights(d, [l for l in original.lights if l["kind"] != "sphere"],
                   [l for l in back.lights if l["kind"] != "sphere"])
    env_a = a.get("environment")
    env_a = None if env_a is None else ({**env_a, "map": str(original.resolve(env_a["map"]))} if "map" in env_a else env_a)
    compare_env(d, env_a, b.get("environment"))
    compare_volumes(d, original, original.volumes, back.volumes)
    # Sphere lights go to Blender as emissive UV spheres and come back as emissive meshes.
    ta, lo_a, hi_a = mesh_stats(original, original.meshes)
    tb, lo_b, hi_b = mesh_stats(back, [m for m in back.meshes if not m["file"].split("/")[-1].startswith("light_")])
    d.equal("mesh triangles", ta, tb)
    if ta:
        d.close("mesh bounding box min", lo_a, lo_b, tol=1e-4)
        d.close("mesh bounding box max", hi_a, hi_b, tol=1e-4)
    if render:
        exe = bs.brume_binary()
        if exe is None:
            d.errors.append("--render: no brume binary (cargo build --release -p brume-cli)")
        else:
            ia, ib = out_dir / (path.stem + ".orig.exr"), out_dir / (path.stem + ".back.exr")
            for s, o in ((path, ia), (exported, ib)):
                proc = subprocess.run([str(exe), "render", str(s), "-o", str(o), "--variance"], capture_output=True, text=True)
                if proc.returncode != 0:
                    d.errors.append(f"brume render {s}: {proc.stderr.strip()[-300:]}")
            if not d.errors:
                proc = subprocess.run([str(exe), "compare", str(ib), str(ia)], capture_output=True, text=True)
                print(proc.stdout + proc.stderr)
                if proc.returncode != 0:
                    d.errors.append("brume compare: the round-tripped scene renders differently")
    for e in d.errors:
        print(f"  {path.name}: DIFFERS: {e}")
    print(f"{path.name}: {'round trip OK' if not d.errors else f'{len(d.errors)} difference(s)'} "
          f"({len(report)} item(s) reported as not expressible)")
    return d.errors


def main() -> int:
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser(prog="roundtrip.py")
    ap.add_argument("scenes", nargs="+")
    ap.add_argument("--out", default="target/addon-roundtrip")
    ap.add_argument("--render", action="store_true")
    args = ap.parse_args(argv)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    failures = 0
    for s in args.scenes:
        try:
            failures += bool(roundtrip(Path(s).resolve(), out, args.render))
        except (bs.SceneError, ValueError) as e:
            print(f"{s}: error: {e}")
            failures += 1
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
