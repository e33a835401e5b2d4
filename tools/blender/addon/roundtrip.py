"""Headless round trip of the Brume add-on: scene file -> Blender (tools/blender/brume2blender.py)
-> scene file (io_scene_brume.export_scene), then the two scene files are compared key by key
(camera frame and fov, film, depth, lights, environment, volume transforms as matrices,
principled shader keys, mesh bounding boxes and triangle counts) within 1e-5.

    blender -b --factory-startup --python-exit-code 1 -P tools/blender/addon/roundtrip.py -- \\
        SCENE.toml [SCENE2.toml ...] [--out DIR]

Exit status 1 on any difference (each printed). The comparison runs a second time with
tolerance 0: the file round-trips exactly when every compared number comes back equal and it
has no meshes (they come back as new glTF files of non-indexed triangles).

With --render [--spp N] (default 16), both files are also rendered by the built brume binary
(target/release/brume) at the scene's seed and N spp with --variance, and compared by `brume
compare --var --json`: a file that round-trips exactly must render with bit-identical pixels
(every channel's RMSE exactly 0; the files' bytes differ: EXRs carry provenance); any other
must pass the per-pixel z-test (Sidak, family-wise 1%) with both renders' variances. The two
renders share their seed, so their noise is correlated and mostly cancels: what is left is the
difference the round trip makes (the z-test is conservative for noise, sensitive to bias).
Sphere lights go to Blender as point lights of radius r (brume2blender --sphere-lights point)
and come back as sphere lights; with --sphere-lights mesh they come back as tessellated
emissive meshes, which the key comparison skips (fog_spot_sphere then fails the z-test at the
sphere's silhouette: a check that the z-test has teeth).
"""

from __future__ import annotations

import argparse
import json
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
    """Differences found; `exact`: every compared number must be equal (tolerance 0)."""

    def __init__(self, name, exact=False):
        self.name, self.errors, self.exact = name, [], exact

    def close(self, what, a, b, tol=TOL):
        tol = 0.0 if self.exact else tol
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


def roundtrip(path: Path, out_dir: Path, render: bool, spp: int = 16, sphere_lights: str = "point") -> list:
    d = Diff(path.name)
    args = b2b.parse_args([str(path), "-o", str(out_dir / (path.stem + ".blender.exr")), "--sphere-lights", sphere_lights])
    original, _ = b2b.build(args)
    exported = out_dir / path.name
    report = io_scene_brume.export_scene(bpy.context.scene, exported)
    for r in report:
        print(f"  {path.name}: cannot express: {r}")
    back = bs.load_scene(exported)

    def compare_keys(d: Diff):
        a, b = original.data, back.data
        for k in ("width", "height", "spp", "seed"):
            d.equal(f"film.{k}", int(a["film"].get(k, {"spp": 64, "seed": 0}.get(k, 0))), int(b["film"].get(k, 0)))
        fa, fb = a["film"].get("filter", {"kind": "box"}), b["film"].get("filter", {"kind": "box"})
        d.equal("film.filter.kind", fa.get("kind"), fb.get("kind"))
        d.equal("integrator.max_depth", original.max_depth(), back.max_depth())
        compare_camera(d, a["camera"], b["camera"])
        # Sphere lights as meshes (--sphere-lights mesh) come back as emissive meshes.
        keep = (lambda l: l["kind"] != "sphere") if sphere_lights == "mesh" else (lambda l: True)
        compare_lights(d, [l for l in original.lights if keep(l)], [l for l in back.lights if keep(l)])
        env_a = a.get("environment")
        env_a = None if env_a is None else ({**env_a, "map": str(original.resolve(env_a["map"]))} if "map" in env_a else env_a)
        compare_env(d, env_a, b.get("environment"))
        compare_volumes(d, original, original.volumes, back.volumes)
        ta, lo_a, hi_a = mesh_stats(original, original.meshes)
        tb, lo_b, hi_b = mesh_stats(back, [m for m in back.meshes if not m["file"].split("/")[-1].startswith("light_")])
        d.equal("mesh triangles", ta, tb)
        if ta:
            d.close("mesh bounding box min", lo_a, lo_b, tol=1e-4)
            d.close("mesh bounding box max", hi_a, hi_b, tol=1e-4)

    compare_keys(d)
    # The scene file round-trips exactly when every compared number comes back equal and it has
    # no meshes (they come back as new glTF files of non-indexed triangles: another BVH).
    dx = Diff(path.name, exact=True)
    compare_keys(dx)
    exact = not dx.errors and not original.meshes
    print(f"  {path.name}: the scene file round-trips {'exactly' if exact else 'within 1e-5'}"
          + ("" if exact else f" ({'meshes' if original.meshes else dx.errors[0]})"))
    if render:
        render_both(d, path, exported, out_dir, spp, exact)
    for e in d.errors:
        print(f"  {path.name}: DIFFERS: {e}")
    print(f"{path.name}: {'round trip OK' if not d.errors else f'{len(d.errors)} difference(s)'} "
          f"({len(report)} item(s) reported as not expressible)")
    return d.errors


RESULTS: dict = {}


def render_both(d: Diff, path: Path, exported: Path, out_dir: Path, spp: int, exact: bool):
    """Renders the original and the round-tripped file at the scene's seed and `spp` samples;
    bit-identical pixels (EXRs carry provenance, so not bytes), else a z-test (Sidak 1%) with
    both files' variances that must pass."""
    exe = bs.brume_binary()
    if exe is None:
        d.errors.append("--render: no brume binary (cargo build --release -p brume-cli)")
        return
    ia, ib = out_dir / (path.stem + ".orig.exr"), out_dir / (path.stem + ".back.exr")
    for s, o in ((path, ia), (exported, ib)):
        proc = subprocess.run([str(exe), "render", str(s), "-o", str(o), "--variance", "--spp", str(spp)],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            d.errors.append(f"brume render {s}: {proc.stderr.strip()[-300:]}")
            return
    proc = subprocess.run([str(exe), "compare", str(ib), str(ia), "--var", str(ia), "--json"],
                          capture_output=True, text=True)
    try:
        j = json.loads(proc.stdout)
    except ValueError:
        d.errors.append(f"brume compare: {proc.stderr.strip()[-300:]}")
        return
    # rmse exactly 0 in every channel: every pixel value equal (the files' bytes differ anyway:
    # EXRs carry provenance).
    identical = all(c["rmse"] == 0.0 for c in j["channels"].values()) and j["nonfinite_test"] == 0
    z = j["z_test"]
    RESULTS[path.name] = "bit-identical" if identical else f"z-test {'pass' if z['pass'] else 'FAIL'}"
    print(f"  {path.name}: {spp} spp: {RESULTS[path.name]} (MAE {j['overall']['mae']:.3g}, mean ratio "
          f"{j['overall']['mean_ratio']:.7f}, worst |z| {abs(z['worst'][0]['z']) if z['worst'] else 0:.3g} "
          f"of {z['z_crit']:.3g})")
    if exact and not identical:
        d.errors.append("the scene file round-trips exactly but the renders are not bit-identical")
    if not identical and not z["pass"]:
        d.errors.append(f"brume compare: the round-tripped scene renders differently ({z['failures']} z-test failures)")


def main() -> int:
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser(prog="roundtrip.py")
    ap.add_argument("scenes", nargs="+")
    ap.add_argument("--out", default="target/addon-roundtrip")
    ap.add_argument("--render", action="store_true")
    ap.add_argument("--spp", type=int, default=16, help="--render: samples per pixel of both renders")
    ap.add_argument("--sphere-lights", choices=("point", "mesh"), default="point",
                    help="brume2blender's sphere lights: point lights of radius r (back as sphere lights; "
                         "default) or emissive UV spheres (back as meshes: a tessellated silhouette)")
    args = ap.parse_args(argv)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    failures = 0
    for s in args.scenes:
        try:
            failures += bool(roundtrip(Path(s).resolve(), out, args.render, args.spp, args.sphere_lights))
        except (bs.SceneError, ValueError) as e:
            print(f"{s}: error: {e}")
            failures += 1
    if RESULTS:
        print("renders: " + ", ".join(f"{k} {v}" for k, v in RESULTS.items()))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
