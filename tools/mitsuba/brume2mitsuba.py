#!/usr/bin/env python3
"""Renders a Brume scene file with Mitsuba 3.9.1, for comparison images and references.

    tools/.venv/bin/python tools/mitsuba/brume2mitsuba.py SCENE.toml [-o OUT.exr]
        [--variant llvm_ad_rgb|scalar_rgb] [--spp N] [--seed S] [--max-depth N] [--alpha]
    tools/.venv/bin/python tools/mitsuba/brume2mitsuba.py SCENE.toml -o REF.exr \\
        --reference K --spp-per-chunk N [--seed-base B]

A plain render writes OUT.exr and prints the render time (scene loading excluded). With
--reference K it renders K chunks with seeds B..B+K-1, N spp each, and writes REF.exr (the
mean), REF.var.exr (per-pixel variance of that mean: across-chunk sample variance / K) and
REF.json in the format of /work/shared/refs/*.json.

The conversion follows /work/shared/REFERENCE_NOTES.md; what Mitsuba cannot express is
printed as a warning (and recorded in the reference's JSON). Setup: tools/setup.sh.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "common"))
import brume_scene as bs  # noqa: E402

# The relMSE of the refs' "noise_relmse": mean over pixels and channels of var / (ref^2 + EPS).
RELMSE_EPS = 1e-2
LLVM_DEFAULT = "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"


def setup_mitsuba(variant: str):
    if variant.startswith("llvm") and not os.environ.get("DRJIT_LIBLLVM_PATH"):
        if os.path.exists(LLVM_DEFAULT):
            os.environ["DRJIT_LIBLLVM_PATH"] = LLVM_DEFAULT
            print(f"note: DRJIT_LIBLLVM_PATH unset; using {LLVM_DEFAULT}", flush=True)
        else:
            sys.exit("error: the llvm variants need DRJIT_LIBLLVM_PATH (libLLVM 19); run tools/setup.sh")
    import mitsuba as mi

    mi.set_variant(variant)
    return mi


# ----------------------------------------------------------------------------- volumes


def read_openvdb():
    try:
        import pyopenvdb as vdb
    except ImportError:
        import openvdb as vdb
    return vdb


def index_to_world_matrix(grid) -> np.ndarray:
    """The grid's (affine) index-to-world map as a 4x4 matrix, from four mapped points."""
    o = np.array(grid.transform.indexToWorld((0.0, 0.0, 0.0)))
    m = np.eye(4)
    for axis in range(3):
        e = [0.0, 0.0, 0.0]
        e[axis] = 1.0
        m[:3, axis] = np.array(grid.transform.indexToWorld(tuple(e))) - o
    m[:3, 3] = o
    return m


def principled_as_v1(vol: dict, index: int, warn) -> dict:
    """A volume with Blender's Principled Volume (`shader = { kind = "principled" }`) as the
    equivalent v1 volume: sigma_t = density * k per channel, k = c + max(1 - c, 0) *
    max(1 - sqrt(absorption_color), 0), albedo c / k (exact without a colour grid; with one
    and no absorption colour the grid multiplies the albedo, exact where colour <= 1). Mitsuba
    has no volume emission: emission and blackbody are dropped with a warning."""
    sh = vol["shader"]
    if sh.get("kind") != "principled":
        raise bs.SceneError(f"volumes[{index}].shader.kind: expected \"principled\", got {sh.get('kind')!r}")
    out = {k: v for k, v in vol.items() if k != "shader"}
    color = [max(float(c), 0.0) for c in sh.get("color", [0.5, 0.5, 0.5])]
    absorb = [max(1.0 - max(float(a), 0.0) ** 0.5, 0.0) for a in sh.get("absorption_color", [0.0, 0.0, 0.0])]
    out["density_grid"] = sh.get("density_grid", "density")
    out["anisotropy"] = float(sh.get("anisotropy", 0.0))
    density = float(sh.get("density", 1.0))
    if float(sh.get("emission_strength", 0.0)) > 1e-5 or float(sh.get("blackbody_intensity", 0.0)) > 1e-5:
        warn(f"volume {index}: the principled shader's emission and blackbody are ignored: "
             "Mitsuba 3.9.1 has no volume emission (not a reference for this volume's emission)")
    if "color_grid" in sh:
        if any(a != 1.0 for a in absorb):
            raise bs.SceneError(f"volumes[{index}].shader: color_grid together with absorption_color is not exported "
                                "(its extinction varies with the colour voxel by voxel)")
        out["color_grid"] = sh["color_grid"]
        out["density_scale"] = density
        out["albedo"] = color
        return out
    k = [c + max(1.0 - c, 0.0) * a for c, a in zip(color, absorb)]
    if max(k) <= 0.0:
        out["density_scale"] = 0.0
        out["albedo"] = [0.0, 0.0, 0.0]
        return out
    out["density_scale"] = density
    out["extinction_color"] = k
    out["albedo"] = [c / kk if kk > 0.0 else 0.0 for c, kk in zip(color, k)]
    return out


def read_float_grid(scene: bs.Scene, path: Path, name: str, index: int):
    """The float grid `name` of the VDB at `path` (volume `index`) through pyopenvdb, or None
    when it has no active voxels (warned); a missing grid, another value type or a frustum
    transform is a SceneError naming the file and the grid."""
    vdb = read_openvdb()
    try:
        grid = vdb.read(str(path), name)
    except Exception as e:  # OpenVDB raises its own types (KeyError, RuntimeError, ...)
        raise bs.SceneError(f"{path}: grid '{name}': {e}") from e
    if grid.valueTypeName != "float":
        raise bs.SceneError(f"{path}: grid '{name}' holds {grid.valueTypeName}, expected float")
    if grid.empty() or grid.activeVoxelCount() == 0:
        scene.warn(f"volume {index} ({path.name}): grid '{name}' has no active voxels: skipped")
        return None
    if not grid.transform.isLinear:
        raise bs.SceneError(f"{path}: grid '{name}' has a non-linear (frustum) transform")
    return grid


class DenseVolume:
    """A VDB density grid's active box as a dense array, padded by one background voxel."""

    def __init__(self, scene: bs.Scene, vol: dict, index: int, shift=None):
        if "shader" in vol:
            vol = principled_as_v1(vol, index, scene.warn)
        self.path = scene.resolve(vol["file"])
        report = bs.validate_vdb(self.path, scene)
        name = bs.density_grid_name(vol, report)
        self.index = index
        grid = read_float_grid(scene, self.path, name, index)
        self.empty = grid is None
        if self.empty:
            return
        lo, hi = grid.evalActiveVoxelBoundingBox()
        self.i0 = np.array(lo) - 1                       # padded start
        self.shape = np.array(hi) - np.array(lo) + 3     # padded size per axis
        dense = np.full(tuple(int(n) for n in self.shape), grid.background, dtype=np.float32)
        grid.copyToArray(dense, ijk=tuple(int(i) for i in self.i0))
        bad = ~np.isfinite(dense)
        if bad.any():
            scene.warn(f"{self.path.name}: {int(bad.sum())} non-finite voxels set to 0")
            dense[bad] = 0.0
        if (dense < 0).any():
            scene.warn(f"{self.path.name}: negative densities clamped to 0 per voxel before interpolation "
                       "(the scene format clamps after interpolation)")
            np.maximum(dense, 0.0, out=dense)
        if grid.background != 0.0:
            scene.warn(f"{self.path.name}: background {grid.background} is 0 outside the padded box in Mitsuba")
        self.data_xyz = dense
        self.index_to_world = index_to_world_matrix(grid)
        self.object_to_world = bs.scene_transform(vol.get("transform"))
        if shift is not None:
            # Motion blur (issue 14): the volume moved by a world translation.
            self.object_to_world = bs.translate(shift) @ self.object_to_world
        # Array element k of N sits at u = (k + 0.5) / N: index i0 - 0.5 + u N = i0 + k.
        self.grid_to_world = (self.object_to_world @ self.index_to_world
                              @ bs.translate(self.i0 - 0.5) @ bs.scale(self.shape))
        self.cube_to_world = self.grid_to_world @ bs.translate([0.5, 0.5, 0.5]) @ bs.scale(0.5)
        self.world_box = bs.transform_box(self.grid_to_world, [0, 0, 0], [1, 1, 1])
        self.density_scale = float(vol["density_scale"])
        self.albedo = [float(a) for a in vol.get("albedo", [1.0, 1.0, 1.0])]
        self.lobes = bs.phase_lobes(vol, lambda msg: scene.warn(f"volume {index}: {msg}"), "Mitsuba 3")
        if "emission_grid" in vol:
            scene.warn(f"volume {index} ({self.path.name}): emission_grid '{vol['emission_grid']}' ignored: "
                       "Mitsuba 3.9.1 has no volume emission")
        # v2 (issue 12): chromatic extinction and the colour grid.
        self.extinction_color = [float(c) for c in vol.get("extinction_color", [1.0, 1.0, 1.0])]
        self.chromatic = len(set(self.extinction_color)) > 1
        self.albedo_grid = None
        if "color_grid" in vol:
            self.albedo_grid = self.read_color_grid(scene, vdb, grid, vol["color_grid"], index)

    def read_color_grid(self, scene, vdb, density, name: str, index: int) -> np.ndarray:
        """albedo * clamp(color, 0, 1) on the density's padded lattice, (x, y, z, 3).

        The scene format interpolates the colour trilinearly, then clamps; Mitsuba
        interpolates this (clamped per voxel) albedo grid: the same wherever the colour stays
        in [0, 1] between neighbouring voxels."""
        try:
            grid = vdb.read(str(self.path), name)
        except Exception as e:
            raise bs.SceneError(f"{self.path}: volumes[{index}].color_grid: grid '{name}': {e}") from e
        if not grid.valueTypeName.startswith("vec3"):
            raise bs.SceneError(f"{self.path}: volumes[{index}].color_grid: grid '{name}' holds "
                                f"{grid.valueTypeName}, expected a vec3 grid")
        if not np.allclose(index_to_world_matrix(grid), self.index_to_world):
            raise bs.SceneError(f"{self.path}: volumes[{index}].color_grid: grid '{name}' has another transform "
                                "than the density grid (not exported: resample it onto the density's voxels)")
        color = np.zeros(tuple(int(n) for n in self.shape) + (3,), dtype=np.float32)
        color[...] = np.asarray(grid.background, dtype=np.float32)
        grid.copyToArray(color, ijk=tuple(int(i) for i in self.i0))
        raw = color.copy()
        color = np.where(np.isfinite(color), color, 0.0)
        color = np.clip(color, 0.0, 1.0)
        if not np.array_equal(raw, color):
            scene.warn(f"volume {index} ({self.path.name}): color grid '{name}' has values outside [0, 1]: "
                       "clamped per voxel before interpolation (the scene format clamps after)")
        return (color * np.asarray(self.albedo, dtype=np.float32)).astype(np.float32)

    def contains(self, point) -> bool:
        local = np.linalg.solve(self.grid_to_world, np.r_[np.asarray(point, float), 1.0])[:3]
        return bool(np.all(local > 0) and np.all(local < 1))


# ----------------------------------------------------------------------------- scene dict


def rgb(v):
    return {"type": "rgb", "value": [float(x) for x in v]}


# ----------------------------------------------------------------------------- v2 lights


def bilinear_lookup(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Brume's map lookup (the contract's): bilinear between pixel centres, column k at
    u = (k + 0.5) / W wrapping around, row j at v = (j + 0.5) / H clamped at the poles."""
    h, w = img.shape[:2]
    x, y = u * w - 0.5, v * h - 0.5
    x0 = np.floor(x)
    fx = (x - x0)[..., None]
    k0 = x0.astype(np.int64) % w
    k1 = (k0 + 1) % w
    y0 = np.floor(y)
    j0 = np.clip(y0, 0, h - 1).astype(np.int64)
    j1 = np.clip(y0 + 1, 0, h - 1).astype(np.int64)
    fy = np.where((y0 < 0) | (y0 >= h - 1), 0.0, y - y0)[..., None]
    top = img[j0, k0] * (1 - fx) + img[j0, k1] * fx
    bottom = img[j1, k0] * (1 - fx) + img[j1, k1] * fx
    return top * (1 - fy) + bottom * fy


def envmap_bitmap(img: np.ndarray) -> np.ndarray:
    """The map resampled for Mitsuba 3.9's envmap, which puts column k at u = (k + 0.5) / W
    (as Brume) but row j at v = j / (H - 1): 2H + 1 rows at v = j / 2H hold every row centre
    of Brume's and the pole clamps, so Mitsuba's bilinear reproduces Brume's exactly."""
    h, w = img.shape[:2]
    u = (np.arange(w) + 0.5) / w
    v = np.arange(2 * h + 1) / (2 * h)
    uu, vv = np.meshgrid(u, v)
    return np.ascontiguousarray(bilinear_lookup(img.astype(np.float64), uu, vv).astype(np.float32))


def envmap(mi, path: Path, scale: float, rotate_y: float) -> dict:
    img = np.array(mi.Bitmap(str(path)).convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32, False))
    img = np.where(np.isfinite(img) & (img > 0), img, 0.0)
    return {"type": "envmap", "bitmap": mi.Bitmap(envmap_bitmap(img)), "scale": float(scale),
            "to_world": mi.ScalarTransform4f().rotate([0.0, 1.0, 0.0], float(rotate_y))}


def v2_light(mi, scene: bs.Scene, i: int, light: dict) -> dict:
    """A sphere light (a sphere shape with an area emitter and a black BSDF: it reflects
    nothing) or a spot (Mitsuba's own `spot`, whose falloff is the contract's)."""
    if light["kind"] == "sphere":
        return {"type": "sphere", "center": [float(x) for x in light["position"]], "radius": float(light["radius"]),
                "bsdf": {"type": "diffuse", "reflectance": rgb([0.0, 0.0, 0.0])},
                "emitter": {"type": "area", "radiance": rgb(light["radiance"])}}
    position = np.asarray(light["position"], dtype=np.float64)
    axis = np.asarray(light["look_at"], dtype=np.float64) - position
    up = [0.0, 1.0, 0.0] if abs(axis[1]) < 0.9 * np.linalg.norm(axis) else [1.0, 0.0, 0.0]
    cutoff = float(light["cutoff_angle"])
    return {"type": "spot", "intensity": rgb(light["intensity"]), "cutoff_angle": cutoff,
            "beam_width": float(light.get("beam_width", 0.75 * cutoff)),
            "to_world": mi.ScalarTransform4f().look_at(origin=position.tolist(), target=[float(x) for x in light["look_at"]], up=up)}
def mitsuba_phase(lobes):
    """One `hg` (Mitsuba's g has the scene format's sign: g > 0 scatters forward), or a
    `blendphase` of two: Mitsuba's blendphase with `weight` w is (1 - w) * first + w * second
    (REFERENCE_NOTES), so the scene's weight * HG(g1) + (1 - weight) * HG(g2) is w = 1 - weight."""
    if len(lobes) == 1:
        return {"type": "hg", "g": lobes[0][1]}
    (w1, g1), (_, g2) = lobes
    return {"type": "blendphase", "weight": 1.0 - w1,
            "phase_0": {"type": "hg", "g": g1}, "phase_1": {"type": "hg", "g": g2}}


def build_scene_dict(mi, scene: bs.Scene, spp: int, seed: int, max_depth: int, alpha: bool, tmpdir: Path,
                     shifts=None):
    T = lambda m: mi.ScalarTransform4f(np.asarray(m, dtype=np.float64).tolist())  # noqa: E731
    film, cam = scene.film, scene.camera
    d = {
        "type": "scene",
        "integrator": {"type": "volpath", "max_depth": int(max_depth)},
    }

    shifts = shifts or {}
    volumes = [dv for dv in (DenseVolume(scene, v, i, shifts.get(i)) for i, v in enumerate(scene.volumes))
               if not dv.empty]
    if any(v.chromatic for v in volumes):
        # Chromatic extinction: Mitsuba's spectral-MIS path tracer (volpath would pick one
        # channel per path: unbiased, much noisier).
        d["integrator"] = {"type": "volpathmis", "max_depth": int(max_depth)}
    for a in range(len(volumes)):
        for b in range(a + 1, len(volumes)):
            if bs.boxes_overlap(volumes[a].world_box, volumes[b].world_box):
                scene.warn(f"volumes {a} and {b} overlap: Mitsuba does not sum overlapping media "
                           "(the image is wrong where they overlap)")
    media = {}
    for v in volumes:
        sigma_t = np.ascontiguousarray(v.data_xyz.transpose(2, 1, 0))[..., None]
        if v.chromatic:
            # sigma_t per channel: an RGB grid (density x extinction_color).
            sigma_t = np.ascontiguousarray(sigma_t * np.asarray(v.extinction_color, dtype=np.float32))
        scale = v.density_scale * (1.0 if v.chromatic else v.extinction_color[0])
        albedo = {"type": "constvolume", "value": rgb(v.albedo)}
        if v.albedo_grid is not None:
            albedo = {
                "type": "gridvolume",
                "grid": mi.VolumeGrid(np.ascontiguousarray(v.albedo_grid.transpose(2, 1, 0, 3))),
                "to_world": T(v.grid_to_world),
                "filter_type": "trilinear",
            }
        medium = {
            "type": "heterogeneous",
            "sigma_t": {
                "type": "gridvolume",
                "grid": mi.VolumeGrid(sigma_t),
                "to_world": T(v.grid_to_world),
                "filter_type": "trilinear",
            },
            "albedo": albedo,
            "scale": scale,
            "phase": mitsuba_phase(v.lobes),
        }
        media[v.index] = medium
        d[f"volume_{v.index}"] = {
            "type": "cube",
            "to_world": T(v.cube_to_world),
            "bsdf": {"type": "null"},
            "interior": {"type": "ref", "id": f"medium_{v.index}"},
        }
        d[f"medium_{v.index}"] = medium

    sensor = build_sensor(mi, scene, cam, film, spp, seed, alpha)
    inside = [v for v in volumes if v.contains(bs.camera_frame(cam)[0])]
    if inside:
        if len(inside) > 1:
            scene.warn("the camera is inside more than one volume: Mitsuba uses the first")
        sensor["medium"] = {"type": "ref", "id": f"medium_{inside[0].index}"}
    d["sensor"] = sensor

    for i, light in enumerate(scene.lights):
        kind = light.get("kind")
        if kind == "directional":
            d[f"light_{i}"] = {"type": "directional", "direction": [float(x) for x in light["direction"]],
                               "irradiance": rgb(light["irradiance"])}
        elif kind == "point":
            d[f"light_{i}"] = {"type": "point", "position": [float(x) for x in light["position"]],
                               "intensity": rgb(light["intensity"])}
        elif kind in ("sphere", "spot"):
            d[f"light_{i}"] = v2_light(mi, scene, i, light)
        else:
            raise bs.SceneError(f"{scene.path}: lights[{i}].kind = '{kind}': expected directional, point, sphere or spot")
        if kind == "directional" and float(light.get("angle", 0.0)) > 0.0:
            raise bs.SceneError(f"{scene.path}: lights[{i}].angle: Mitsuba 3's directional emitter has no angular "
                                "diameter (a sun with an angle cannot be exported)")
    if scene.environment_map is not None:
        d["environment"] = envmap(mi, *scene.environment_map)
    elif scene.environment is not None:
        d["environment"] = {"type": "constant", "radiance": rgb(scene.environment)}

    for mi_idx, mesh in enumerate(scene.meshes):
        for p_idx, p in enumerate(bs.mesh_primitives(scene, mesh)):
            ply = tmpdir / f"mesh{mi_idx}_{p_idx}.ply"
            bs.write_ply(ply, p.positions, p.normals, p.indices)
            bsdf = {"type": "diffuse", "reflectance": rgb(p.base_color)}
            if p.double_sided:
                bsdf = {"type": "twosided", "bsdf": bsdf}
            shape = {"type": "ply", "filename": str(ply), "to_world": T(p.node_matrix), "bsdf": bsdf,
                     "face_normals": p.normals is None}
            if max(p.emission) > 0:
                shape["emitter"] = {"type": "area", "radiance": rgb(p.emission)}
                if p.double_sided:
                    scene.warn(f"{mesh['file']}: {p.name} is double-sided and emissive: Mitsuba's area "
                               "emitter emits from the front face (normal side) only")
            box = bs.primitive_bbox(p)
            for v in volumes:
                if bs.boxes_overlap(box, v.world_box):
                    scene.warn(f"{mesh['file']}: {p.name} reaches into volume {v.index}'s bounding cube: "
                               "Mitsuba loses the medium for paths bouncing off it there")
            d[f"mesh_{mi_idx}_{p_idx}"] = shape
    return d


def build_sensor(mi, scene, cam: dict, film: dict, spp: int, seed: int, alpha: bool) -> dict:
    """The sensor: perspective, thinlens or orthographic, with the film's pixel filter.

    - Camera `transform`: the look-at frame moved by it (bs.camera_frame), as a look_at to_world.
    - orthographic: Mitsuba's film spans [-1, 1] across its width (y: [-1/aspect, 1/aspect]),
      so to_world scales x and y by height * aspect / 2; near_clip 1e-4 m (rays start there).
    - thin lens: Mitsuba's `thinlens` (aperture_radius, focus_distance), the same model.
    - filter: box (v1), `gaussian` with `stddev` (Mitsuba's own; separable as Brume's) and
      `sample_border` so border pixels get the part of the filter outside the image.
      Blackman-Harris cannot be expressed: Mitsuba 3 has no such rfilter (box, tent, gaussian,
      mitchell, catmullrom, lanczos), so the export is refused rather than approximated.
    """
    pos, look, up = bs.camera_frame(cam)
    width, height = int(film["width"]), int(film["height"])
    to_world = mi.ScalarTransform4f().look_at(origin=[float(x) for x in pos], target=[float(x) for x in look],
                                              up=[float(x) for x in up])
    kind = cam.get("kind", "perspective")
    aperture = float(cam.get("aperture_radius", 0.0))
    if kind == "orthographic":
        half = float(cam["height"]) * width / height / 2.0
        sensor = {"type": "orthographic", "near_clip": 1e-4,
                  "to_world": to_world @ mi.ScalarTransform4f().scale([half, half, 1.0])}
    elif aperture > 0:
        sensor = {"type": "thinlens", "fov": float(cam["fov_y"]), "fov_axis": "y", "to_world": to_world,
                  "aperture_radius": aperture, "focus_distance": float(cam["focus_distance"])}
    else:
        sensor = {"type": "perspective", "fov": float(cam["fov_y"]), "fov_axis": "y", "to_world": to_world}
    filt = film.get("filter") or {"kind": "box"}
    fkind = filt.get("kind", "box")
    rfilter = {"type": "box"}
    sample_border = False
    if fkind == "gaussian":
        rfilter = {"type": "gaussian", "stddev": float(filt["stddev"])}
        sample_border = True
    elif fkind != "box":
        raise bs.SceneError(f"{scene.path}: film.filter.kind = '{fkind}': Mitsuba 3 has no such pixel filter "
                            "(its rfilters: box, tent, gaussian, mitchell, catmullrom, lanczos); "
                            "render the reference with a box or gaussian filter")
    sensor["film"] = {
        "type": "hdrfilm",
        "width": width,
        "height": height,
        "pixel_format": "rgba" if alpha else "rgb",
        "component_format": "float32",
        "rfilter": rfilter,
        "sample_border": sample_border,
    }
    sensor["sampler"] = {"type": "independent", "sample_count": int(spp), "seed": int(seed)}
    return sensor


# ----------------------------------------------------------------------------- rendering


def render_array(mi, scene_obj, seed: int, spp: int):
    """Renders and returns (image as float64 numpy, seconds); the timing includes evaluation."""
    import drjit as dr

    t0 = time.perf_counter()
    img = mi.render(scene_obj, seed=seed, spp=spp)
    dr.eval(img)
    dr.sync_thread()
    arr = np.array(img, dtype=np.float64)
    return arr, time.perf_counter() - t0


def write_exr(mi, path: Path, arr: np.ndarray):
    path.parent.mkdir(parents=True, exist_ok=True)
    bmp = mi.Bitmap(np.ascontiguousarray(arr.astype(np.float32)),
                    mi.Bitmap.PixelFormat.RGBA if arr.shape[-1] == 4 else mi.Bitmap.PixelFormat.RGB)
    bmp.write(str(path))


def load(mi, scene: bs.Scene, args, spp: int, seed: int, shifts=None):
    """Builds and loads the Mitsuba scene (volume i moved by `shifts[i]`, metres); returns
    (mitsuba scene, seconds)."""
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="brume2mitsuba-") as tmp:
        d = build_scene_dict(mi, scene, spp, seed, scene.max_depth(args.max_depth), args.alpha, Path(tmp), shifts)
        scene_obj = mi.load_dict(d)
    return scene_obj, time.perf_counter() - t0


# ----------------------------------------------------------------------------- motion blur (issue 14)


def motion_blur(scene: bs.Scene):
    """The shutter in seconds and each moving volume's uniform world velocity (m/s), or None.

    Mitsuba 3 has no volume motion blur: a reference averages static renders of the volumes
    translated to times in the shutter, which is exact only for a uniform velocity field,
    so any other velocity grid is refused."""
    anim = scene.data.get("animation") or {}
    fps = float(anim.get("fps", 24.0))
    open_f, close_f = (float(x) for x in anim.get("shutter", [0.0, 0.0]))
    moving = {i: v for i, v in enumerate(scene.volumes) if "velocity_grid" in v}
    if not (open_f < close_f) or not moving:
        return None
    vdb = read_openvdb()
    velocity = {}
    for i, vol in moving.items():
        path, name = scene.resolve(vol["file"]), vol["velocity_grid"]
        try:
            grid = vdb.read(str(path), name)
        except Exception as e:  # OpenVDB raises its own types
            raise bs.SceneError(f"{path}: grid '{name}': {e}") from e
        if not grid.valueTypeName.startswith("vec3"):
            raise bs.SceneError(f"{path}: grid '{name}' holds {grid.valueTypeName}, expected a vec3 velocity grid")
        values = np.array([item.value for item in grid.citerOnValues()], dtype=np.float64)
        if len(values) == 0 or not np.isfinite(values).all() or np.ptp(values, axis=0).max() > 1e-6 * max(1.0, np.abs(values).max()):
            raise bs.SceneError(f"{path}: grid '{name}': the Mitsuba reference needs a uniform, finite velocity "
                                "(every active voxel the same vector)")
        scene.warn(f"volume {i}: velocity grid '{name}' taken as uniform everywhere (its edges are not modelled)")
        linear = bs.scene_transform(vol.get("transform"))[:3, :3]
        velocity[i] = linear @ values[0] * float(vol.get("velocity_scale", 1.0))
    return {"open": open_f / fps, "close": close_f / fps, "velocity": velocity}


def motion_times(motion, k: int, seed: int) -> list:
    """One time per chunk, stratified over the shutter (a uniform sample of each of k strata)."""
    rng = np.random.default_rng(seed)
    width = (motion["close"] - motion["open"]) / k
    return [float(motion["open"] + width * (c + rng.random())) for c in range(k)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", help="Brume scene file (.toml or .json)")
    ap.add_argument("-o", "--output", help="output EXR (default: SCENE_STEM.mitsuba.exr in the current folder)")
    ap.add_argument("--variant", default="llvm_ad_rgb", choices=["llvm_ad_rgb", "scalar_rgb"])
    ap.add_argument("--spp", type=int, help="samples per pixel (default: film.spp)")
    ap.add_argument("--seed", type=int, help="sampler seed (default: film.seed)")
    ap.add_argument("--max-depth", type=int, help="override integrator.max_depth")
    ap.add_argument("--alpha", action="store_true", help="write RGBA instead of RGB")
    ap.add_argument("--reference", type=int, metavar="K", help="render K chunks and write mean, variance, json")
    ap.add_argument("--spp-per-chunk", type=int, default=1024)
    ap.add_argument("--seed-base", type=int, default=1000,
                    help="first chunk seed (default 1000, as the shared refs; use another base, e.g. 5000, "
                         "for a render to be compared with them, so that the two are independent)")
    args = ap.parse_args(argv)

    mi = setup_mitsuba(args.variant)
    out = Path(args.output) if args.output else Path.cwd() / (Path(args.scene).stem + ".mitsuba.exr")

    try:
        if args.reference:
            return reference(mi, args, out)
        scene = bs.load_scene(args.scene)
        if motion_blur(scene) is not None:
            scene.warn("motion blur ignored: a single render shows the frame; --reference averages the shutter")
        spp = args.spp or int(scene.film.get("spp", 64))
        seed = args.seed if args.seed is not None else int(scene.film.get("seed", 0))
        scene_obj, load_s = load(mi, scene, args, spp, seed)
    except bs.SceneError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    arr, render_s = render_array(mi, scene_obj, seed, spp)
    write_exr(mi, out, arr)
    print(f"mitsuba {mi.__version__} {args.variant}: {spp} spp, seed {seed}, max_depth {scene.max_depth(args.max_depth)}: "
          f"load {load_s:.2f} s, render {render_s:.2f} s -> {out}")
    return 0


def reference(mi, args, out: Path) -> int:
    k, n = args.reference, args.spp_per_chunk
    if k < 2:
        sys.exit("error: --reference needs K >= 2 chunks for a variance")
    seeds = list(range(args.seed_base, args.seed_base + k))
    scene = bs.load_scene(args.scene)
    motion = motion_blur(scene)
    chunk_times = motion_times(motion, k, args.seed_base) if motion is not None else None
    scene_obj, load_s = load(mi, scene, args, n, seeds[0])
    chunks, times = [], []
    for c, s in enumerate(seeds):
        if chunk_times is not None:
            # Motion blur: this chunk renders the volumes moved to its time in the shutter.
            t = chunk_times[c]
            scene_obj, _ = load(mi, scene, args, n, s, {i: w * t for i, w in motion["velocity"].items()})
        arr, sec = render_array(mi, scene_obj, s, n)
        chunks.append(arr)
        times.append(sec)
        print(f"chunk seed {s}: {n} spp in {sec:.2f} s", flush=True)
    stack = np.stack(chunks)
    mean = stack.mean(0)
    var_of_mean = stack.var(0, ddof=1) / k
    rgb_mean, rgb_var = mean[..., :3], var_of_mean[..., :3]
    finite = np.isfinite(stack).all(0)
    stem = out.with_suffix("")
    write_exr(mi, out, mean)
    write_exr(mi, Path(str(stem) + ".var.exr"), var_of_mean)
    info = {
        "scene": os.path.relpath(scene.path, out.parent.resolve()),
        "variant": args.variant,
        "max_depth": scene.max_depth(args.max_depth),
        "chunks": k,
        "spp_per_chunk": n,
        "spp_total": k * n,
        "seeds": seeds,
        "width": int(scene.film["width"]),
        "height": int(scene.film["height"]),
        "sha256": scene.sha256_map(),
        "mitsuba": mi.__version__,
        "load_s": load_s,
        "render_s_new_chunks": times,
        "noise_relmse": float(np.mean(rgb_var / (rgb_mean ** 2 + RELMSE_EPS))),
        "noise_mse": float(np.mean(rgb_var)),
        "noise_note": "expected relMSE/MSE of this reference against the converged image, from the across-chunk "
                      "variance; E[metric(test, ref)] = metric(test, truth) + this; "
                      f"relMSE = mean over pixels and RGB of (a - b)^2 / (b^2 + {RELMSE_EPS:g})",
        "mean_rgb": [float(c) for c in rgb_mean.reshape(-1, 3).mean(0)],
        "nonfinite_fraction": float(1.0 - finite.mean()),
        "warnings": scene.warnings,
    }
    if chunk_times is not None:
        info["motion_blur"] = {
            "shutter_seconds": [motion["open"], motion["close"]],
            "chunk_times_seconds": chunk_times,
            "world_velocity": {str(i): [float(x) for x in w] for i, w in motion["velocity"].items()},
            "note": "time average of static renders with each volume translated by its uniform world velocity "
                    "times the chunk's time (stratified over the shutter, one stratum per chunk)",
        }
    Path(str(stem) + ".json").write_text(json.dumps(info, indent=1) + "\n")
    print(f"reference: {k} x {n} spp, noise_relmse {info['noise_relmse']:.3e}, "
          f"render {sum(times):.1f} s -> {out}, {stem}.var.exr, {stem}.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
