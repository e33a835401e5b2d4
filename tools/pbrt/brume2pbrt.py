#!/usr/bin/env python3
"""Exports a Brume scene file to pbrt-v4 (and renders it), for comparison images and timings.

    tools/.venv/bin/python tools/pbrt/brume2pbrt.py SCENE.toml -o OUT.pbrt [--spp N] [--seed S]
        [--max-depth N] [--render [--threads T] [--pbrt BINARY]]

Writes OUT.pbrt plus its side files next to it (OUT.vol<i>.nvdb, OUT.mesh<i>_<j>.ply); the
image name in the file is OUT.exr. With --render it also runs pbrt-v4 on it and prints the
whole-process time. The conventions (camera, lights, media, depth, emission, spectra) are
in tools/pbrt/README.md; what pbrt-v4 cannot express is printed as a warning, or refused with
an error when no approximation makes sense. pbrt-v4 itself: tools/pbrt/setup.sh.

Needs numpy, pyopenvdb (Debian python3-openvdb; tools/.venv sees it) and `nanovdb_convert`
(Debian libnanovdb-tools) to write the NanoVDB grids.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "common"))
sys.path.insert(0, str(HERE.parent / "mitsuba"))
import brume_scene as bs  # noqa: E402

DEFAULT_PBRT = HERE / "build" / "bin" / "pbrt"


def pbrt_binary(given=None) -> Path:
    """The pbrt-v4 executable: --pbrt, else $PBRT, else tools/pbrt/build/bin/pbrt, else PATH."""
    for cand in (given, os.environ.get("PBRT"), DEFAULT_PBRT, shutil.which("pbrt")):
        if cand and Path(cand).is_file() and os.access(cand, os.X_OK):
            return Path(cand)
    sys.exit(f"error: pbrt-v4 not found (tried --pbrt, $PBRT, {DEFAULT_PBRT}, PATH): build it with tools/pbrt/setup.sh")


def fmt(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.asarray(v, dtype=float).reshape(-1))


def spectrum(name: str, rgb, kind: str = "rgb") -> str:
    """A spectrum parameter. A grey value (r = g = b) is written as a constant spectrum (exact);
    anything else as "rgb", which pbrt uplifts to a smooth spectrum (RGBUnboundedSpectrum for
    media coefficients, RGBAlbedoSpectrum for reflectances, RGBIlluminantSpectrum for lights)."""
    rgb = [float(c) for c in rgb]
    if kind == "rgb" or len(set(rgb)) > 1:
        return f'"rgb {name}" [ {fmt(rgb)} ]'
    return f'"spectrum {name}" [ 300 {rgb[0]:.9g} 900 {rgb[0]:.9g} ]'


def col_major(m: np.ndarray) -> str:
    """pbrt's `Transform` takes the matrix column by column (it transposes what it reads)."""
    return fmt(np.asarray(m, dtype=float).T.reshape(-1))


# ----------------------------------------------------------------------------- volumes


class PbrtVolume:
    """One [[volumes]] entry as a pbrt-v4 `nanovdb` medium plus its `interface` box.

    The density grid is copied with an active zero voxel at (lo - 1) of its active box: pbrt's
    medium bounds are the NanoVDB world box, index [lo, hi + 1], while the trilinear density
    (voxel centres at integer index, as OpenVDB and the scene format) is nonzero over
    (lo - 1, hi + 1); the pad makes the bounds [lo - 1, hi + 1]. Negative densities are clamped
    per voxel (the scene format clamps after interpolation: a warning says so)."""

    def __init__(self, scene: bs.Scene, vol: dict, index: int, out_stem: Path):
        import brume2mitsuba as b2m  # principled_as_v1 and read_openvdb: no Mitsuba import

        self.index = index
        if "shader" in vol:
            sh = vol["shader"]
            if float(sh.get("emission_strength", 0.0)) > 1e-5 or float(sh.get("blackbody_intensity", 0.0)) > 1e-5:
                scene.warn(f"volume {index}: the principled shader's emission / blackbody is not exported: pbrt-v4's "
                           "emission is sigma_a * Le with Le a blackbody of pbrt's normalisation or a constant "
                           "spectrum times a grid, not Blender's blackbody colour (no reference for its emission)")
                sh = dict(sh, emission_strength=0.0, blackbody_intensity=0.0)
                vol = dict(vol, shader=sh)
            vol = b2m.principled_as_v1(vol, index, scene.warn)
        self.path = scene.resolve(vol["file"])
        report = bs.validate_vdb(self.path, scene)
        name = bs.density_grid_name(vol, report)
        grid = b2m.read_float_grid(scene, self.path, name, index)
        self.empty = grid is None
        if self.empty:
            return
        if grid.background != 0.0:
            raise bs.SceneError(f"{self.path}: grid '{name}' has background {grid.background}: pbrt-v4's "
                                "nanovdb medium is bounded by the active voxels (0 outside); not exported")
        lo, hi = grid.evalActiveVoxelBoundingBox()
        self.lo, self.hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
        vmin, vmax = grid.evalMinMax()
        grid = grid.deepCopy()
        if not (math.isfinite(vmin) and math.isfinite(vmax)) or vmin < 0.0:
            scene.warn(f"{self.path.name}: negative or non-finite densities set to 0 per voxel before interpolation "
                       "(the scene format clamps after interpolation)")
            grid.mapOn(lambda v: v if (math.isfinite(v) and v > 0.0) else 0.0)
        acc = grid.getAccessor()
        pad = tuple(int(c) - 1 for c in lo)
        if not acc.isValueOn(pad):
            acc.setValueOn(pad, 0.0)
        grid.name = "density"
        self.nvdb = Path(f"{out_stem}.vol{index}.nvdb")
        with tempfile.TemporaryDirectory(prefix="brume2pbrt-") as tmp:
            padded = Path(tmp) / "padded.vdb"
            b2m.read_openvdb().write(str(padded), grids=[grid])
            conv = shutil.which("nanovdb_convert")
            if conv is None:
                raise bs.SceneError("nanovdb_convert not found: install Debian's libnanovdb-tools "
                                    "(tools/pbrt/setup.sh does)")
            proc = subprocess.run([conv, "-f", "-g", "density", str(padded), str(self.nvdb)],
                                  capture_output=True, text=True)
            if proc.returncode != 0 or not self.nvdb.is_file():
                raise bs.SceneError(f"{self.path}: nanovdb_convert failed: {(proc.stderr or proc.stdout).strip()}")
        self.index_to_world = b2m.index_to_world_matrix(grid)
        self.object_to_world = bs.scene_transform(vol.get("transform"))
        # The interface box: the padded index box widened by half a voxel, in world space.
        self.box_lo, self.box_hi = self.lo - 1.5, self.hi + 1.5
        self.world_box = bs.transform_box(self.object_to_world @ self.index_to_world, self.box_lo, self.box_hi)
        self.density_scale = float(vol["density_scale"])
        albedo = np.array([float(a) for a in vol.get("albedo", [1.0, 1.0, 1.0])])
        ext = np.array([float(c) for c in vol.get("extinction_color", [1.0, 1.0, 1.0])])
        self.sigma_s = albedo * ext
        self.sigma_a = (1.0 - albedo) * ext
        if len(set(self.sigma_s)) > 1 or len(set(self.sigma_a)) > 1:
            scene.warn(f"volume {index}: coloured sigma_a / sigma_s are uplifted from RGB to smooth spectra by "
                       "pbrt-v4 (RGBUnboundedSpectrum): the rendered RGB differs slightly from an RGB renderer's")
        lobes = bs.phase_lobes(vol, lambda msg: scene.warn(f"volume {index}: {msg}"), "pbrt-v4")
        if len(lobes) > 1:
            g = sum(w * g for w, g in lobes)
            scene.warn(f"volume {index}: two-lobe phase exported as one Henyey-Greenstein lobe with the same mean "
                       f"cosine g = {g:.6f}: pbrt-v4's media have a single HG lobe (not a reference for this phase)")
            lobes = [(1.0, g)]
        self.g = lobes[0][1]
        if "emission_grid" in vol:
            scene.warn(f"volume {index} ({self.path.name}): emission_grid '{vol['emission_grid']}' ignored: the scene "
                       "format adds emission_scale * emission_color * grid to dL/ds, pbrt-v4 adds sigma_a * Le, "
                       "and its nanovdb medium takes Le from a blackbody temperature grid only")
        if "color_grid" in vol:
            raise bs.SceneError(f"{scene.path}: volumes[{index}].color_grid: pbrt-v4's nanovdb medium has one "
                                "sigma_s spectrum for the whole grid (not exported)")
        if "velocity_grid" in vol:
            scene.warn(f"volume {index}: velocity_grid ignored: pbrt-v4 has no volume motion blur")

    @property
    def medium_name(self) -> str:
        return f"vol{self.index}"

    def medium_lines(self) -> list:
        # Options block (AttributeBegin is world-only there): each medium from the identity.
        return [
            "Identity",
            f"ConcatTransform [ {col_major(self.object_to_world)} ]",
            f'MakeNamedMedium "{self.medium_name}" "string type" "nanovdb"',
            f'  "string filename" "{self.nvdb.name}" "string gridname" "density"',
            f"  {spectrum('sigma_a', self.sigma_a, 'auto')}",
            f"  {spectrum('sigma_s', self.sigma_s, 'auto')}",
            f'  "float scale" {self.density_scale:.9g} "float g" {self.g:.9g}',
        ]

    def box_lines(self) -> list:
        """A closed box (outward normals) with MediumInterface inside = this medium; `interface`
        material: invisible. A distant light takes its scene radius from shape bounds, so a
        scene without shapes needs it too (else the sun's shadow rays have length 0)."""
        m = self.object_to_world @ self.index_to_world
        lo, hi = self.box_lo, self.box_hi
        corners = []
        for k in range(8):
            p = [hi[0] if k & 1 else lo[0], hi[1] if k & 2 else lo[1], hi[2] if k & 4 else lo[2], 1.0]
            corners.append((m @ np.array(p))[:3])
        # Faces as corner indices, counter-clockwise seen from outside (index space).
        quads = [(0, 4, 6, 2), (1, 3, 7, 5), (0, 1, 5, 4), (2, 6, 7, 3), (0, 2, 3, 1), (4, 5, 7, 6)]
        flip = np.linalg.det(m[:3, :3]) < 0
        tris = []
        for a, b, c, d in quads:
            for t in ((a, b, c), (a, c, d)):
                tris.append(t[::-1] if flip else t)
        return [
            "AttributeBegin",
            f'  MediumInterface "{self.medium_name}" ""',
            '  Material "interface"',
            f'  Shape "trianglemesh" "point3 P" [ {fmt(corners)} ]',
            f'    "integer indices" [ {" ".join(str(i) for t in tris for i in t)} ]',
            "AttributeEnd",
        ]

    def contains(self, point) -> bool:
        m = self.object_to_world @ self.index_to_world
        local = np.linalg.solve(m, np.r_[np.asarray(point, float), 1.0])[:3]
        return bool(np.all(local > self.box_lo) and np.all(local < self.box_hi))


# ----------------------------------------------------------------------------- scene


def camera_lines(scene: bs.Scene) -> list:
    """pbrt is left-handed: `Scale -1 1 1` before LookAt gives the scene format's orientation.
    Its perspective fov is on the shorter image axis."""
    film, cam = scene.film, scene.camera
    width, height = int(film["width"]), int(film["height"])
    pos, look, up = bs.camera_frame(cam)
    lines = ["Scale -1 1 1", f"LookAt {fmt(pos)}  {fmt(look)}  {fmt(up)}"]
    kind = cam.get("kind", "perspective")
    aspect = width / height
    if kind == "orthographic":
        hh = float(cam["height"]) / 2.0
        lines.append(f'Camera "orthographic" "float screenwindow" [ {fmt([-hh * aspect, hh * aspect, -hh, hh])} ]')
        return lines
    fov_y = float(cam["fov_y"])
    fov = fov_y if width >= height else math.degrees(2.0 * math.atan(math.tan(math.radians(fov_y) / 2.0) * aspect))
    line = f'Camera "perspective" "float fov" {fov:.9g}'
    aperture = float(cam.get("aperture_radius", 0.0))
    if aperture > 0:
        line += f' "float lensradius" {aperture:.9g} "float focaldistance" {float(cam["focus_distance"]):.9g}'
    lines.append(line)
    return lines


def film_lines(scene: bs.Scene, image: str, spp: int, max_depth: int) -> list:
    film = scene.film
    filt = film.get("filter") or {"kind": "box"}
    fkind = filt.get("kind", "box")
    if fkind == "box":
        pfilter = 'PixelFilter "box"'
    elif fkind == "gaussian":
        s = float(filt["stddev"])
        # pbrt's gaussian subtracts its value at the radius, as the scene format's (radius 4 stddev).
        pfilter = f'PixelFilter "gaussian" "float sigma" {s:.9g} "float xradius" {4 * s:.9g} "float yradius" {4 * s:.9g}'
    else:
        raise bs.SceneError(f"{scene.path}: film.filter.kind = '{fkind}': not exported to pbrt-v4 (box and gaussian only)")
    if max_depth < 1:
        raise bs.SceneError(f"{scene.path}: integrator.max_depth = {max_depth}: expected >= 1")
    return [
        f'Film "rgb" "integer xresolution" {int(film["width"])} "integer yresolution" {int(film["height"])}',
        f'  "string filename" "{image}" "bool savefp16" false',
        pfilter,
        f'Sampler "zsobol" "integer pixelsamples" {int(spp)}',
        # pbrt's maxdepth counts scattering events: Mitsuba's (the scene format's) max_depth - 1.
        f'Integrator "volpath" "integer maxdepth" {max_depth - 1} "bool regularize" false',
    ]


def light_lines(scene: bs.Scene) -> list:
    lines = []
    for i, light in enumerate(scene.lights):
        kind = light.get("kind")
        if kind == "directional":
            if float(light.get("angle", 0.0)) > 0.0:
                scene.warn(f"lights[{i}].angle ignored: pbrt-v4's distant light is a delta direction")
            d = np.asarray(light["direction"], dtype=float)
            lines.append(f'LightSource "distant" "point3 from" [ 0 0 0 ] "point3 to" [ {fmt(d)} ] '
                         f'"rgb L" [ {fmt(light["irradiance"])} ]')
        elif kind == "point":
            lines.append(f'LightSource "point" "point3 from" [ {fmt(light["position"])} ] "rgb I" [ {fmt(light["intensity"])} ]')
        elif kind == "sphere":
            lines += ["AttributeBegin", f'  Translate {fmt(light["position"])}',
                      f'  AreaLightSource "diffuse" "rgb L" [ {fmt(light["radiance"])} ]',
                      '  Material "diffuse" "rgb reflectance" [ 0 0 0 ]',
                      f'  Shape "sphere" "float radius" {float(light["radius"]):.9g}', "AttributeEnd"]
        elif kind == "spot":
            cutoff = float(light["cutoff_angle"])
            beam = float(light.get("beam_width", 0.75 * cutoff))
            scene.warn(f"lights[{i}]: spot falloff between beam_width and cutoff_angle is pbrt's smoothstep in "
                       "cos(angle), not Mitsuba 3's (the scene format's): differs in the penumbra only")
            lines.append(f'LightSource "spot" "point3 from" [ {fmt(light["position"])} ] "point3 to" [ {fmt(light["look_at"])} ] '
                         f'"rgb I" [ {fmt(light["intensity"])} ] "float coneangle" {cutoff:.9g} '
                         f'"float conedeltaangle" {cutoff - beam:.9g}')
        else:
            raise bs.SceneError(f"{scene.path}: lights[{i}].kind = '{kind}': expected directional, point, sphere or spot")
    if scene.environment_map is not None:
        raise bs.SceneError(f"{scene.path}: [environment].map: pbrt-v4's image infinite light takes an equal-area "
                            "octahedral map, not the scene format's equirectangular one (not exported)")
    if scene.environment is not None:
        lines.append(f'LightSource "infinite" "rgb L" [ {fmt(scene.environment)} ]')
    return lines


def mesh_lines(scene: bs.Scene, volumes: list, out_stem: Path) -> list:
    lines = []
    warned_sides = False
    for mi_idx, mesh in enumerate(scene.meshes):
        for p_idx, p in enumerate(bs.mesh_primitives(scene, mesh)):
            ply = Path(f"{out_stem}.mesh{mi_idx}_{p_idx}.ply")
            bs.write_ply(ply, p.positions, p.normals, p.indices)
            if not p.double_sided and not warned_sides:
                scene.warn(f"{mesh['file']}: {p.name} is single-sided: pbrt-v4's diffuse material reflects on "
                           "both sides (the same image wherever its back is not seen or lit)")
                warned_sides = True
            body = ["AttributeBegin", f"  ConcatTransform [ {col_major(p.node_matrix)} ]"]
            if max(p.emission) > 0:
                body.append(f'  AreaLightSource "diffuse" "rgb L" [ {fmt(p.emission)} ] '
                            f'"bool twosided" {"true" if p.double_sided else "false"}')
            body.append(f'  Material "diffuse" {spectrum("reflectance", p.base_color, "auto")}')
            box = bs.primitive_bbox(p)
            for v in volumes:
                if bs.boxes_overlap(box, v.world_box):
                    scene.warn(f"{mesh['file']}: {p.name} reaches into volume {v.index}'s interface box: pbrt-v4 "
                               "loses the medium for paths bouncing off it there")
            body += [f'  Shape "plymesh" "string filename" "{ply.name}"', "AttributeEnd"]
            lines += body
    return lines


def export(scene: bs.Scene, out: Path, spp: int, seed: int, max_depth: int) -> Path:
    """Writes OUT.pbrt (+ side files); returns the path of the image pbrt will write."""
    out = out.resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    stem = out.with_suffix("")
    image = Path(f"{stem}.exr")
    volumes = [v for v in (PbrtVolume(scene, vol, i, stem) for i, vol in enumerate(scene.volumes)) if not v.empty]
    for a in range(len(volumes)):
        for b in range(a + 1, len(volumes)):
            if bs.boxes_overlap(volumes[a].world_box, volumes[b].world_box):
                scene.warn(f"volumes {a} and {b} overlap: pbrt-v4 does not sum overlapping media")
    lines = [f"# Exported from {scene.path} by tools/pbrt/brume2pbrt.py (seed on the command line: --seed {seed})"]
    if "animation" in scene.data and (scene.data["animation"].get("shutter") or [0, 0])[1] > 0:
        scene.warn("motion blur / shutter ignored: the export shows the frame")
    cam_pos = bs.camera_frame(scene.camera)[0]
    inside = [v for v in volumes if v.contains(cam_pos)]
    if inside:
        if len(inside) > 1:
            scene.warn("the camera is inside more than one volume: pbrt-v4 uses the first")
        lines.append(f'MediumInterface "" "{inside[0].medium_name}"  # the camera medium (declared below)')
    lines += camera_lines(scene)
    if inside:
        lines.append('MediumInterface "" ""  # back to vacuum for the lights and shapes')
    lines += film_lines(scene, image.name, spp, max_depth)
    # A named medium's transform is fixed when it is read, and render space is known only
    # after Camera: media come after Camera, each from the identity.
    for v in volumes:
        lines += v.medium_lines()
    lines.append("WorldBegin")
    lines += light_lines(scene)
    for v in volumes:
        lines += v.box_lines()
    lines += mesh_lines(scene, volumes, stem)
    out.write_text("\n".join(lines) + "\n")
    return image


def render(pbrt: Path, scene_file: Path, seed: int, threads: int, spp=None, quiet=True):
    """Runs pbrt-v4 on scene_file; returns (seconds of the whole process, CPU seconds)."""
    # pbrt runs in the scene's folder: a relative path to the binary is made absolute first
    # (a bare name is left to PATH).
    pbrt = Path(pbrt)
    if pbrt.parent != Path("."):
        pbrt = pbrt.resolve()
    cmd = [str(pbrt), "--nthreads", str(threads), "--seed", str(seed)]
    if spp is not None:
        cmd += ["--spp", str(spp)]
    if quiet:
        cmd.append("--quiet")
    cmd.append(scene_file.name)
    r0 = os.times()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=scene_file.parent)
    sec = time.perf_counter() - t0
    r1 = os.times()
    if proc.returncode != 0:
        raise RuntimeError(f"`{' '.join(cmd)}` in {scene_file.parent} failed ({proc.returncode}): "
                           f"{(proc.stderr or proc.stdout).strip()[-2000:]}")
    cpu = (r1.children_user - r0.children_user) + (r1.children_system - r0.children_system)
    return sec, cpu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", help="Brume scene file (.toml or .json)")
    ap.add_argument("-o", "--output", required=True, help="the pbrt-v4 scene to write (OUT.pbrt)")
    ap.add_argument("--spp", type=int, help="samples per pixel (default: film.spp)")
    ap.add_argument("--seed", type=int, help="seed passed to pbrt --seed (default: film.seed)")
    ap.add_argument("--max-depth", type=int, help="override integrator.max_depth (scene-format count)")
    ap.add_argument("--render", action="store_true", help="render it with pbrt-v4 too")
    ap.add_argument("--threads", type=int, default=os.cpu_count(), help="pbrt --nthreads (with --render)")
    ap.add_argument("--pbrt", help="pbrt-v4 executable (default: $PBRT, tools/pbrt/build/bin/pbrt, PATH)")
    args = ap.parse_args(argv)
    pbrt = pbrt_binary(args.pbrt) if args.render else None
    try:
        scene = bs.load_scene(args.scene)
        spp = args.spp or int(scene.film.get("spp", 64))
        seed = args.seed if args.seed is not None else int(scene.film.get("seed", 0))
        out = Path(args.output)
        image = export(scene, out, spp, seed, scene.max_depth(args.max_depth))
    except bs.SceneError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"wrote {out} ({len(scene.warnings)} warnings); image: {image}")
    if pbrt is not None:
        try:
            sec, cpu = render(pbrt, out.resolve(), seed, args.threads)
        except RuntimeError as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
        print(f"pbrt-v4: {spp} spp, seed {seed}, {args.threads} threads: {sec:.2f} s ({cpu:.2f} s CPU) -> {image}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
