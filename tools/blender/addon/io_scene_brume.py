"""Brume scene export and "Render with Brume" for Blender 3.4+ (issue 19).

File > Export > Brume scene (.toml) writes the active scene in the Brume scene format
(version 2, docs/scene-format.md); Render > Render with Brume exports to a temporary folder,
runs the `brume` command line (add-on preferences, else $BRUME, else PATH) and shows the EXR
in an image editor. Everything the export cannot express is listed in its report (the
operator's messages, and the `report` list of `export_scene`), never silently dropped.

Conventions, the inverse of tools/blender/brume2blender.py (see tools/blender/README.md):
Blender (x, y, z) -> scene (x, z, -y); Cycles samples voxel i at index coordinate i + 0.5, so a
Volume object's transform gets +0.5 voxel (a fluid domain's cache: +0.5 cell of the domain's
texture space, see export_fluid_domain); sun strength = irradiance, point/spot watts =
4 pi x intensity (W/sr), a point light of radius r > 0 = a sphere light of radiance
watts / (4 pi^2 r^2) (Cycles renders it as a disc facing the shading point); max_depth =
max_bounces + 2; a world Environment Texture turned by the Mapping node's Z rotation rz is
rotate_y = 90 - rz degrees.

Headless use (tools/blender/addon/roundtrip.py does this):

    import io_scene_brume
    report = io_scene_brume.export_scene(bpy.context.scene, "/tmp/out.toml")
"""

from __future__ import annotations

bl_info = {
    "name": "Brume scene format",
    "author": "Brume",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "File > Export > Brume scene (.toml); Render > Render with Brume",
    "description": "Export the scene to Brume (volumes with Principled Volume, lights, camera) and render with it",
    "category": "Import-Export",
}

import base64
import json
import math
import os
import shutil
import struct
import subprocess
import tempfile
from pathlib import Path

import bpy
from mathutils import Matrix, Vector

# Blender (x, y, z) -> scene (x, z, -y).
TO_SCENE = Matrix(((1, 0, 0, 0), (0, 0, 1, 0), (0, -1, 0, 0), (0, 0, 0, 1)))


def vec(v) -> list:
    return [float(x) for x in v]


def scene_point(p) -> list:
    return vec((TO_SCENE @ Vector((*p[:3], 1.0)))[:3])


def scene_dir(d) -> list:
    return vec(TO_SCENE.to_3x3() @ Vector(d[:3]))


def rgb(c, s=1.0) -> list:
    return [float(c[i]) * s for i in range(3)]


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def float_text(v: float) -> str:
    """Blender holds float32: a value that is exactly a float32 is written as the shortest
    decimal that reads back as that float32 (0.3, not 0.30000001192092896), i.e. as typed in
    Blender, so typed values round-trip exactly; any other value (computed in Python's
    doubles) in full."""
    if abs(v) <= 3.4e38 and f32(v) == v:
        for digits in range(1, 10):
            t = f"{v:.{digits}g}"
            if f32(float(t)) == v:
                return repr(float(t))
    return repr(float(v))


def matrix_entries(m) -> list:
    """A 4x4 mathutils matrix, row-major. Blender computes in float32: a rotation by a multiple
    of 90 degrees leaves residues like cos(float32(pi/2)) = -4.4e-8; entries below float32's
    resolution of the matrix (1e-7 x its largest entry) are written as 0."""
    rows = [[float(m[r][c]) for c in range(4)] for r in range(4)]
    floor = 1e-7 * max(abs(x) for row in rows[:3] for x in row)
    return [0.0 if abs(x) < floor and r < 3 else x for r, row in enumerate(rows) for x in row]


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int,)):
        return str(v)
    if isinstance(v, float):
        if math.isfinite(v):
            return float_text(float(v))
        raise ValueError(f"non-finite number {v}")
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def to_toml(doc: dict) -> str:
    """The scene as TOML: top-level keys, tables, arrays of tables (one level of sub-tables)."""
    lines = []
    for k, v in doc.items():
        if not isinstance(v, (dict, list)) or (isinstance(v, list) and not (v and isinstance(v[0], dict))):
            lines.append(f"{k} = {toml_value(v)}")
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{a} = {toml_value(b)}" for a, b in v.items()]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines += ["", f"[[{k}]]"]
                subs = {a: b for a, b in item.items() if isinstance(b, dict) and a == "shader"}
                lines += [f"{a} = {toml_value(b)}" for a, b in item.items() if a not in subs]
                for a, b in subs.items():
                    lines += [f"[{k}.{a}]"] + [f"{x} = {toml_value(y)}" for x, y in b.items()]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- camera, film


def export_camera(scene, report: list) -> dict:
    ob = scene.camera
    if ob is None:
        raise ValueError("the scene has no active camera")
    cam = ob.data
    m = ob.matrix_world
    pos = m.translation
    fwd = -(m.to_3x3() @ Vector((0, 0, 1)))
    up = m.to_3x3() @ Vector((0, 1, 0))
    r = scene.render
    w, h = r.resolution_x * r.pixel_aspect_x, r.resolution_y * r.pixel_aspect_y
    aspect = w / h
    fit = cam.sensor_fit
    if fit == "AUTO":
        fit = "HORIZONTAL" if w >= h else "VERTICAL"
        sensor = cam.sensor_width
    else:
        sensor = cam.sensor_width if fit == "HORIZONTAL" else cam.sensor_height
    out = {"position": scene_point(pos), "look_at": scene_point(pos + fwd), "up": scene_dir(up)}
    if cam.type == "ORTHO":
        out["kind"] = "orthographic"
        out["height"] = float(cam.ortho_scale if fit == "VERTICAL" else cam.ortho_scale / aspect)
    elif cam.type == "PERSP":
        half = sensor / (2.0 * cam.lens)
        fov_y = 2.0 * math.atan(half if fit == "VERTICAL" else half / aspect)
        # (at Blender's float32 precision: 40 degrees comes back as 40.0, not 39.99999849896589)
        out["fov_y"] = f32(math.degrees(fov_y))
        if cam.dof.use_dof:
            out["aperture_radius"] = cam.lens * 1e-3 / (2.0 * cam.dof.aperture_fstop)
            if cam.dof.focus_object is not None:
                d = cam.dof.focus_object.matrix_world.translation - pos
                out["focus_distance"] = float(d.dot(fwd.normalized()))
            else:
                out["focus_distance"] = float(cam.dof.focus_distance)
            if cam.dof.aperture_blades >= 3:
                report.append(f"camera: a {cam.dof.aperture_blades}-blade aperture exported as a disc")
    else:
        raise ValueError(f"camera type {cam.type} (panoramic) cannot be exported")
    if cam.shift_x or cam.shift_y:
        report.append("camera: lens shift is not exported (the scene format has none)")
    return out


def export_film(scene, report: list) -> dict:
    r, c = scene.render, scene.cycles
    film = {"width": int(r.resolution_x * r.resolution_percentage // 100),
            "height": int(r.resolution_y * r.resolution_percentage // 100),
            "spp": int(c.samples), "seed": int(c.seed)}
    if c.pixel_filter_type == "BLACKMAN_HARRIS":
        film["filter"] = {"kind": "blackman_harris", "width": float(c.filter_width)}
    elif c.pixel_filter_type == "GAUSSIAN":
        film["filter"] = {"kind": "gaussian", "stddev": float(c.filter_width) / 4.0}
        report.append("film: Cycles' Gaussian filter exported as Mitsuba's gaussian with stddev = width / 4 (approximate)")
    elif abs(c.filter_width - 1.0) > 1e-6:
        report.append(f"film: a box filter of width {c.filter_width} exported as width 1 (the scene format's box)")
    if c.use_adaptive_sampling or c.use_denoising:
        report.append("film: adaptive sampling / denoising settings are not exported")
    if c.sample_clamp_direct > 0 or c.sample_clamp_indirect > 0:
        report.append(f"render: Cycles' sample clamping (direct {c.sample_clamp_direct:g}, indirect "
                      f"{c.sample_clamp_indirect:g}) is not exported (Brume does not clamp)")
    # (Cycles' light sampling threshold terminates light samples at random, unbiased: nothing to report)
    limits = {k: getattr(c, f"{k}_bounces") for k in ("diffuse", "glossy", "transmission", "volume")}
    lower = {k: v for k, v in limits.items() if v < c.max_bounces}
    if lower:
        report.append("render: Cycles' per-type bounce limits (" + ", ".join(f"{k} {v}" for k, v in lower.items())
                      + f") below max_bounces {c.max_bounces} are not exported (Brume: one max_depth = "
                      "max_bounces + 2)")
    return film


# ----------------------------------------------------------------------------- lights, world


def export_light(ob, report: list):
    L = ob.data
    if not getattr(L.cycles, "cast_shadow", True):
        report.append(f"light {ob.name}: 'cast shadow' off is not exported (Brume lights always cast shadows)")
    if L.use_nodes and L.node_tree is not None and any(n.type not in ("EMISSION", "OUTPUT_LIGHT") for n in L.node_tree.nodes):
        report.append(f"light {ob.name}: its shader nodes are not exported (colour x strength used)")
    m = ob.matrix_world
    pos = m.translation
    fwd = -(m.to_3x3() @ Vector((0, 0, 1)))
    colour = L.color
    if L.type == "SUN":
        out = {"kind": "directional", "direction": scene_dir(fwd.normalized()), "irradiance": rgb(colour, L.energy)}
        if L.angle > 0:
            out["angle"] = math.degrees(L.angle)
        return out
    if L.type == "POINT":
        r = float(L.shadow_soft_size)
        if r > 0:
            report.append(f"light {ob.name}: a point light of radius {r} exported as a sphere light (Cycles renders a "
                          "disc facing the shading point)")
            return {"kind": "sphere", "position": scene_point(pos), "radius": r,
                    "radiance": rgb(colour, L.energy / (4.0 * math.pi ** 2 * r * r))}
        return {"kind": "point", "position": scene_point(pos), "intensity": rgb(colour, L.energy / (4.0 * math.pi))}
    if L.type == "SPOT":
        cutoff = math.degrees(L.spot_size) / 2.0
        if L.shadow_soft_size > 0:
            report.append(f"light {ob.name}: spot radius {L.shadow_soft_size} not exported (a point spot)")
        beam = spot_beam_for_blend(cutoff, L.spot_blend)
        report.append(f"light {ob.name}: spot blend {L.spot_blend:.3f} exported as beam_width {beam:.3f} (the "
                      "Mitsuba falloff whose least-squares fit is this blend; not Blender's smoothstep)")
        return {"kind": "spot", "position": scene_point(pos), "look_at": scene_point(pos + fwd),
                "intensity": rgb(colour, L.energy / (4.0 * math.pi)), "cutoff_angle": cutoff,
                "beam_width": beam}
    report.append(f"light {ob.name}: {L.type} lights are not exported (area lights: model them as emissive meshes)")
    return None


def spot_blend_fit(cutoff_deg: float, beam_deg: float) -> float:
    """The Cycles spot_blend closest (least squares over the solid angle) to the scene format's
    falloff (1 inside beam_width, linear in the angle to 0 at cutoff_angle): the same fit as
    tools/blender/brume2blender.py's spot_blend_fit."""
    import numpy as np

    cut, beam = math.radians(cutoff_deg), math.radians(min(beam_deg, cutoff_deg))
    t = (np.arange(4000) + 0.5) * cut / 4000
    w = np.sin(t)
    target = np.where(t <= beam, 1.0, np.clip((cut - t) / max(cut - beam, 1e-12), 0.0, 1.0))
    c = math.cos(cut)
    def err(b):
        x = np.clip((np.cos(t) - c) / ((1 - c) * b), 0.0, 1.0) if b > 0 else np.ones_like(t)
        return float(np.sum((x * x * (3 - 2 * x) - target) ** 2 * w))

    b, step = 0.5, 0.5
    for _ in range(4):   # grids of 201 blends, each 1/100 the previous span: resolution 1e-8
        blends = np.clip(np.linspace(b - step, b + step, 201), 0.0, 1.0)
        b, step = float(min(blends, key=err)), step / 100
    return b


def spot_beam_for_blend(cutoff_deg: float, blend: float) -> float:
    """The beam_width whose fitted blend is `blend` (bisection: the fit decreases with the beam)."""
    lo, hi = 0.0, cutoff_deg
    for _ in range(30):
        mid = (lo + hi) / 2
        if spot_blend_fit(cutoff_deg, mid) > blend:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2


def linked_node(socket):
    return socket.links[0].from_node if socket.is_linked else None


def export_world(scene, blend_dir: Path, report: list):
    world = scene.world
    if world is None:
        return None
    if not world.use_nodes:
        return {"radiance": rgb(world.color)}
    out_node = next((n for n in world.node_tree.nodes if n.type == "OUTPUT_WORLD" and n.is_active_output), None)
    if out_node is not None and out_node.inputs["Volume"].is_linked:
        report.append("world: a world volume (fog) is not exported (use a Volume object)")
    bg = linked_node(out_node.inputs["Surface"]) if out_node else None
    if bg is None or bg.type != "BACKGROUND":
        report.append("world: not a Background node on the output: not exported (black)")
        return None
    strength = bg.inputs["Strength"]
    if strength.is_linked:
        report.append("world: a linked Strength is not exported (1 used)")
    s = float(strength.default_value)
    tex = linked_node(bg.inputs["Color"])
    if tex is None:
        return {"radiance": rgb(bg.inputs["Color"].default_value, s)}
    if tex.type != "TEX_ENVIRONMENT" or tex.image is None or tex.projection != "EQUIRECTANGULAR":
        report.append(f"world: colour from a {tex.type} node is not exported (black)")
        return None
    rz = 0.0
    mapping = linked_node(tex.inputs["Vector"])
    if mapping is not None and mapping.type == "MAPPING":
        rot = mapping.inputs["Rotation"].default_value
        if abs(rot[0]) > 1e-9 or abs(rot[1]) > 1e-9:
            report.append("world: environment rotation about X or Y is not exported (only about the vertical)")
        rz = math.degrees(rot[2])
    elif mapping is not None and mapping.type != "TEX_COORD":
        report.append(f"world: environment vector from a {mapping.type} node is not exported")
    rotate_y = (90.0 - rz + 180.0) % 360.0 - 180.0
    path = bpy.path.abspath(tex.image.filepath, library=tex.image.library)
    if not path.lower().endswith(".exr"):
        report.append(f"world: environment image {path} is not an EXR (the scene format reads linear EXR maps)")
    return {"map": path, "scale": s, "rotate_y": rotate_y}


# ----------------------------------------------------------------------------- volumes


def principled_of(mat):
    if mat is None or not mat.use_nodes:
        return None
    out = next((n for n in mat.node_tree.nodes if n.type == "OUTPUT_MATERIAL" and n.is_active_output), None)
    node = linked_node(out.inputs["Volume"]) if out else None
    return node if node is not None and node.type == "PRINCIPLED_VOLUME" else node


PRINCIPLED_SOCKETS = [("color", "Color", 3), ("density", "Density", 1), ("anisotropy", "Anisotropy", 1),
                      ("absorption_color", "Absorption Color", 3), ("emission_strength", "Emission Strength", 1),
                      ("emission_color", "Emission Color", 3), ("blackbody_intensity", "Blackbody Intensity", 1),
                      ("blackbody_tint", "Blackbody Tint", 3), ("temperature", "Temperature", 1)]


def export_shader(ob, node, grids: list, report: list, attributes: dict | None = None):
    """Principled Volume -> shader keys. `attributes` maps Cycles' attribute names to the file's
    grid names where they differ (a fluid domain's cache); None: the names are the grids'."""
    if node is None:
        report.append(f"volume {ob.name}: no volume shader: exported with Blender's Principled Volume defaults")
        return {"kind": "principled"}
    if node.type != "PRINCIPLED_VOLUME":
        report.append(f"volume {ob.name}: a {node.type} volume shader is not exported (only Principled Volume): "
                      "Principled defaults used")
        return {"kind": "principled"}
    shader = {"kind": "principled"}
    for key, socket, n in PRINCIPLED_SOCKETS:
        s = node.inputs[socket]
        if s.is_linked:
            report.append(f"volume {ob.name}: Principled Volume input '{socket}' is linked: its unlinked value is used")
        v = s.default_value
        shader[key] = rgb(v) if n == 3 else float(v)
    for key, socket in (("density_grid", "Density Attribute"), ("color_grid", "Color Attribute"),
                        ("temperature_grid", "Temperature Attribute")):
        name = node.inputs[socket].default_value
        if attributes is not None and name:
            if name not in attributes and name in ("temperature", "color") and (
                    key != "temperature_grid" or node.inputs["Blackbody Intensity"].default_value > 0):
                report.append(f"volume {ob.name}: Cycles' fluid attribute '{name}' ({socket}) is derived, not a grid "
                              "of the cache: factor 1 (use 'flame' or 'heat')")
            name = attributes.get(name, "")
        if name and name in grids:
            shader[key] = name
        elif name and key != "temperature_grid":
            report.append(f"volume {ob.name}: attribute '{name}' ({socket}) is no grid of the file: factor 1")
            if key == "density_grid":
                shader[key] = name   # the scene format's default would read "density"
        elif name:
            pass   # Blender's default "temperature" attribute absent from the file: factor 1, as Cycles
    if "density_grid" not in shader and "density" in grids:
        report.append(f"volume {ob.name}: no density attribute: the scene format reads 'density' (Cycles: factor 1)")
    return shader


def upstream(socket, kind: str):
    """The node of type `kind` linked into `socket`, or None."""
    n = linked_node(socket)
    return n if n is not None and n.type == kind else None


def export_v1_model(ob, node, report: list):
    """tools/blender's v1 graph (Add Shader of a Volume Scatter and a Volume Absorption of one
    colour, density = max(Attribute, 0) x scale, optionally + an Emission of max(Attribute, 0) x
    scale) back as v1 keys, or None when the graph is anything else."""
    if node is None or node.type != "ADD_SHADER":
        return None
    emission = None
    a, b = linked_node(node.inputs[0]), linked_node(node.inputs[1])
    if a is not None and a.type == "ADD_SHADER" and b is not None and b.type == "EMISSION":
        emission, node = b, a
        a, b = linked_node(node.inputs[0]), linked_node(node.inputs[1])
    kinds = {getattr(a, "type", None): a, getattr(b, "type", None): b}
    scatter, absorb = kinds.get("VOLUME_SCATTER"), kinds.get("VOLUME_ABSORPTION")
    if scatter is None or absorb is None or scatter.inputs["Color"].is_linked:
        return None
    phase = None
    if scatter.inputs["Anisotropy"].is_linked:
        # tools/blender's two-lobe graph: g = (noise < w) * (g1 - g2) + g2.
        add = upstream(scatter.inputs["Anisotropy"], "MATH")
        mul = upstream(add.inputs[0], "MATH") if add is not None else None
        lt = upstream(mul.inputs[0], "MATH") if mul is not None else None
        if lt is None or (add.operation, mul.operation, lt.operation) != ("ADD", "MULTIPLY", "LESS_THAN") \
                or upstream(lt.inputs[0], "TEX_WHITE_NOISE") is None:
            return None
        g2 = float(add.inputs[1].default_value)
        phase = {"kind": "two_lobe", "g1": float(mul.inputs[1].default_value) + g2, "g2": g2,
                 "weight": float(lt.inputs[1].default_value)}

    def grid_and_scale(socket):
        mul = upstream(socket, "MATH")
        mx = upstream(mul.inputs[0], "MATH") if mul is not None else None
        attr = upstream(mx.inputs[0], "ATTRIBUTE") if mx is not None else None
        if attr is None or mul.operation != "MULTIPLY" or mx.operation != "MAXIMUM":
            return None
        return attr.attribute_name, float(mul.inputs[1].default_value)

    d = grid_and_scale(scatter.inputs["Density"])
    if d is None or grid_and_scale(absorb.inputs["Density"]) != d:
        return None
    if absorb.inputs["Color"].is_linked:
        return None
    # Scatter colour A e and absorption colour 1 - e (1 - A) (tools/blender): e = their sum less 1.
    sc, ab = rgb(scatter.inputs["Color"].default_value), rgb(absorb.inputs["Color"].default_value)
    e = [x + 1.0 - y for x, y in zip(sc, ab)]
    if min(e) <= 0:
        return None
    out = {"density_grid": d[0], "density_scale": d[1], "albedo": [x / y for x, y in zip(sc, e)]}
    if phase is None:
        out["anisotropy"] = float(scatter.inputs["Anisotropy"].default_value)
    else:
        out["phase"] = phase
    if any(abs(x - 1.0) > 1e-6 for x in e):
        out["extinction_color"] = e
    if emission is not None:
        e = grid_and_scale(emission.inputs["Strength"])
        if e is None:
            return None
        out.update(emission_grid=e[0], emission_scale=e[1], emission_color=rgb(emission.inputs["Color"].default_value))
    return out


def export_volume(scene, ob, report: list):
    data = ob.data
    path = os.path.normpath(bpy.path.abspath(data.filepath, library=data.library))
    for mod in ob.modifiers:
        report.append(f"volume {ob.name}: modifier {mod.name} ({mod.type}) is not exported (the file's grids are used)")
    if data.is_sequence:
        report.append(f"volume {ob.name}: a VDB sequence: the file of frame {scene.frame_current} is exported")
        path = bpy.path.abspath(data.grids.frame_filepath) if data.grids.frame_filepath else path
    data.grids.load()
    grids = [g.name for g in data.grids]
    if not grids:
        report.append(f"volume {ob.name}: {path}: Blender reads no grids ({data.grids.error_message}): skipped")
        return None
    g = data.grids["density"] if "density" in grids else data.grids[data.grids.active_index]
    i2o = Matrix(g.matrix_object)
    half = i2o.to_3x3() @ Vector((0.5, 0.5, 0.5))
    m = TO_SCENE @ ob.matrix_world @ Matrix.Translation(half)
    if data.render.space != "WORLD" or data.render.precision != "FULL" or data.render.clipping > 0:
        report.append(f"volume {ob.name}: render space / precision / clipping ({data.render.space}, "
                      f"{data.render.precision}, {data.render.clipping}) have no Brume equivalent (Brume: exact)")
    out = {"file": path, "transform": {"matrix": matrix_entries(m)}}
    mat = ob.active_material or (data.materials[0] if len(data.materials) else None)
    node = principled_of(mat)
    v1 = export_v1_model(ob, node, report)
    if v1 is not None:
        out.update(v1)
    else:
        out["shader"] = export_shader(ob, node, grids, report)
    if scene.render.use_motion_blur and data.velocity_grid and data.velocity_grid in grids:
        out["velocity_grid"] = data.velocity_grid
        scale = float(data.velocity_scale)
        if data.velocity_unit == "FRAME":
            scale *= scene.render.fps / scene.render.fps_base
        out["velocity_scale"] = scale
    return out


# Cycles' attribute names on a gas domain -> the grid names of Mantaflow's OpenVDB cache (its
# "temperature" grid is the heat; Cycles' "temperature" is derived from the flame grid).
FLUID_ATTRIBUTES = {"density": "density", "flame": "flame", "heat": "temperature"}


def fluid_cache_file(scene, ob, mod, report: list):
    """The OpenVDB cache file of the current frame (Blender's layout cache_directory/data/
    fluid_data_NNNN.vdb), or None with the reason in the report."""
    fds = mod.domain_settings
    if fds.domain_type != "GAS":
        report.append(f"fluid domain {ob.name}: a {fds.domain_type} (liquid) domain is not exported (only smoke)")
        return None
    if fds.cache_data_format != "OPENVDB":
        report.append(f"fluid domain {ob.name}: cache format {fds.cache_data_format.lower()} is not exported "
                      "(only OpenVDB caches: set Cache > Format Volumes to OpenVDB and bake again)")
        return None
    frame = scene.frame_current
    if not fds.cache_frame_start <= frame <= fds.cache_frame_end:
        report.append(f"fluid domain {ob.name}: frame {frame} is outside its cache "
                      f"({fds.cache_frame_start}..{fds.cache_frame_end}): not exported")
        return None
    folder = Path(bpy.path.abspath(fds.cache_directory, library=ob.library))
    path = Path(os.path.normpath(folder / "data" / f"fluid_data_{frame:04d}.vdb"))
    if not path.is_file():
        report.append(f"fluid domain {ob.name}: not exported: no OpenVDB cache file {path} (bake the domain)")
        return None
    return path


def export_fluid_domain(scene, ob, report: list):
    """A gas domain of the FLUID modifier as a volume of its OpenVDB cache file of the current
    frame. Cycles stretches the domain's texture space over the base resolution's cells and
    samples cell i at (i + 0.5) cells from its corner; the cache stores cell i at index i with
    a uniform voxel of (largest scaled side) / resolution. So the transform maps the file's
    index space onto the cells: TO_SCENE x world x translate(corner + cell/2) x scale(cell) x
    inverse(index-to-file)."""
    mod = next((m for m in ob.modifiers if m.type == "FLUID" and m.fluid_type == "DOMAIN"), None)
    if mod is None:
        return None
    path = fluid_cache_file(scene, ob, mod, report)
    if path is None:
        return None
    fds = mod.domain_settings
    if fds.use_noise:
        report.append(f"fluid domain {ob.name}: the noise upres is not exported (the base resolution's cache is)")
    if fds.use_adaptive_domain:
        report.append(f"fluid domain {ob.name}: an adaptive domain is not exported (its moving bounds are not in "
                      "the cache): the whole domain's bounds are used")
    for m in ob.modifiers:
        if m != mod:
            report.append(f"fluid domain {ob.name}: modifier {m.name} ({m.type}) is not exported")
    if scene.render.use_motion_blur:
        report.append(f"fluid domain {ob.name}: velocity motion blur is not exported (staggered velocity)")
    # The resolution and texture space are the evaluated domain's (the original's are unset).
    ev = ob.evaluated_get(bpy.context.evaluated_depsgraph_get())
    res = Vector(ev.modifiers[mod.name].domain_settings.domain_resolution)
    if min(res) < 1:
        report.append(f"fluid domain {ob.name}: Blender reports no domain resolution: not exported")
        return None
    loc, size = Vector(ev.data.texspace_location), Vector(ev.data.texspace_size)
    corner = loc - size
    cell = Vector([2.0 * size[k] / res[k] for k in range(3)])
    probe = bpy.data.volumes.new(f"brume_probe_{ob.name}")
    try:
        probe.filepath = str(path)
        probe.grids.load()
        grids = [g.name for g in probe.grids]
        if "density" not in grids:
            report.append(f"fluid domain {ob.name}: {path}: no density grid ({probe.grids.error_message or grids}): "
                          "not exported")
            return None
        i2f = Matrix(probe.grids["density"].matrix_object)
    finally:
        bpy.data.volumes.remove(probe)
    m = (TO_SCENE @ ob.matrix_world @ Matrix.Translation(corner + 0.5 * cell)
         @ Matrix.Diagonal((*cell, 1.0)) @ i2f.inverted())
    out = {"file": str(path), "transform": {"matrix": matrix_entries(m)}}
    mat = ob.active_material
    node = principled_of(mat)
    out["shader"] = export_shader(ob, node, grids, report, attributes=FLUID_ATTRIBUTES)
    if mat is not None and mat.use_nodes:
        o = next((n for n in mat.node_tree.nodes if n.type == "OUTPUT_MATERIAL" and n.is_active_output), None)
        if o is not None and o.inputs["Surface"].is_linked:
            report.append(f"fluid domain {ob.name}: the surface shader of material {mat.name} is not exported")
    return out


# ----------------------------------------------------------------------------- meshes


def surface_colours(mat, report: list, name: str):
    """(base colour, emission, double sided) of a material: Principled BSDF or Diffuse BSDF base
    colour; Emission shader (or the Principled emission) colour x strength; one-sided where the
    surface is mixed to black by Backfacing (tools/blender's one-sided export)."""
    if mat is None or not mat.use_nodes:
        return ([0.8, 0.8, 0.8] if mat is None else rgb(mat.diffuse_color)), [0.0, 0.0, 0.0], True
    base, emission, double = None, [0.0, 0.0, 0.0], True
    for n in mat.node_tree.nodes:
        if n.type == "BSDF_PRINCIPLED" and base is None:
            base = rgb(n.inputs["Base Color"].default_value)
            parts = [k for k in ("Metallic", "Specular", "Transmission", "Clearcoat", "Sheen", "Subsurface")
                     if k in n.inputs and (n.inputs[k].is_linked or n.inputs[k].default_value > 0)]
            if parts:
                report.append(f"mesh {name}: Principled BSDF of material {mat.name} exported as Lambertian base "
                              f"colour ({', '.join(parts)} not exported)")
            e = n.inputs["Emission"].default_value
            s = n.inputs["Emission Strength"].default_value if "Emission Strength" in n.inputs else 1.0
            emission = [emission[i] + e[i] * s for i in range(3)]
        elif n.type == "BSDF_DIFFUSE" and base is None and not (
                n.inputs["Color"].default_value[0] == 0 and n.inputs["Color"].default_value[1] == 0
                and n.inputs["Color"].default_value[2] == 0 and any(
                    l.to_node.type == "MIX_SHADER" and l.to_socket == l.to_node.inputs[2] for l in n.outputs[0].links)):
            base = rgb(n.inputs["Color"].default_value)
        elif n.type == "EMISSION":
            emission = [emission[i] + n.inputs["Color"].default_value[i] * n.inputs["Strength"].default_value
                        for i in range(3)]
        elif n.type == "MIX_SHADER" and n.inputs["Fac"].is_linked and n.inputs["Fac"].links[0].from_socket.name == "Backfacing":
            double = False
        elif n.type in ("BSDF_GLOSSY", "BSDF_GLASS", "BSDF_TRANSPARENT", "SUBSURFACE_SCATTERING", "BSDF_REFRACTION",
                        "BSDF_TRANSLUCENT", "BSDF_VELVET", "BSDF_TOON", "BSDF_HAIR", "BSDF_ANISOTROPIC",
                        "BSDF_HAIR_PRINCIPLED", "HOLDOUT"):
            report.append(f"mesh {name}: {n.type} in material {mat.name} is not exported (Lambertian only)")
        if n.type in ("BSDF_PRINCIPLED", "BSDF_DIFFUSE", "EMISSION"):
            for socket in ("Base Color", "Color", "Emission", "Strength", "Emission Strength"):
                if socket in n.inputs and n.inputs[socket].is_linked:
                    report.append(f"mesh {name}: input '{socket}' of {n.type} in material {mat.name} is linked "
                                  f"(a texture or node graph): not exported, its unlinked value is used")
    if base is None and max(emission) > 0:
        base = [0.0, 0.0, 0.0]   # an emission-only surface (tools/blender's sphere lights): reflects nothing
    elif base is None:
        base = [0.8, 0.8, 0.8]
        report.append(f"mesh {name}: material {mat.name} has no Principled/Diffuse BSDF: base colour 0.8")
    out = next((n for n in mat.node_tree.nodes if n.type == "OUTPUT_MATERIAL" and n.is_active_output), None)
    if out is not None and out.inputs["Volume"].is_linked:
        report.append(f"mesh {name}: the volume shader of material {mat.name} is not exported (only its surface; "
                      "use a Volume object)")
    return base, emission, double


def write_gltf(path: Path, positions: list, normals: list, material: dict):
    """A minimal glTF 2.0 file (one mesh, one material, an embedded buffer) of non-indexed
    triangles, already in scene (world) space."""
    n = len(positions)
    pos = struct.pack(f"<{3 * n}f", *[c for p in positions for c in p])
    nrm = struct.pack(f"<{3 * n}f", *[c for p in normals for c in p])
    buf = pos + nrm
    lo = [min(p[i] for p in positions) for i in range(3)]
    hi = [max(p[i] for p in positions) for i in range(3)]
    doc = {
        "asset": {"version": "2.0", "generator": "Brume io_scene_brume"},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"name": path.stem, "primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1}, "material": 0}]}],
        "materials": [material],
        "buffers": [{"byteLength": len(buf), "uri": "data:application/octet-stream;base64," + base64.b64encode(buf).decode()}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": len(pos)},
                        {"buffer": 0, "byteOffset": len(pos), "byteLength": len(nrm)}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": n, "type": "VEC3", "min": lo, "max": hi},
                      {"bufferView": 1, "componentType": 5126, "count": n, "type": "VEC3"}],
    }
    if "extensions" in material:
        doc["extensionsUsed"] = list(material["extensions"])
    path.write_text(json.dumps(doc))


def export_mesh(depsgraph, ob, folder: Path, report: list):
    ev = ob.evaluated_get(depsgraph)
    me = ev.to_mesh()
    try:
        me.calc_loop_triangles()
        if hasattr(me, "calc_normals_split"):
            me.calc_normals_split()
        m = TO_SCENE @ ob.matrix_world
        nm = m.to_3x3().inverted_safe().transposed()
        positions, normals = [], []
        for tri in me.loop_triangles:
            for li in tri.loops:
                v = me.vertices[me.loops[li].vertex_index].co
                positions.append(vec((m @ Vector((*v, 1.0)))[:3]))
                nn = nm @ (me.loops[li].normal if tri.use_smooth else tri.normal)
                normals.append(vec(nn.normalized()))
        if not positions:
            report.append(f"mesh {ob.name}: no faces: not exported")
            return None
        mat = ob.active_material
        base, emission, double = surface_colours(mat, report, ob.name)
        gm = {"name": mat.name if mat else "default", "doubleSided": double,
              "pbrMetallicRoughness": {"baseColorFactor": [*base, 1.0], "metallicFactor": 0.0}}
        peak = max(emission)
        if peak > 0:
            gm["emissiveFactor"] = [e / peak for e in emission] if peak > 1 else emission
            if peak > 1:
                gm["extensions"] = {"KHR_materials_emissive_strength": {"emissiveStrength": peak}}
        if len(ob.material_slots) > 1:
            report.append(f"mesh {ob.name}: {len(ob.material_slots)} materials: the active one is used for all faces")
        safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in ob.name)
        path = folder / f"{safe}.gltf"
        write_gltf(path, positions, normals, gm)
        return {"file": os.path.relpath(path, folder.parent) if folder.parent else str(path)}
    finally:
        ev.to_mesh_clear()


def is_volume_only(ob) -> bool:
    mats = [s.material for s in ob.material_slots if s.material is not None]
    if not mats:
        return False
    for mat in mats:
        if not mat.use_nodes:
            return False
        out = next((n for n in mat.node_tree.nodes if n.type == "OUTPUT_MATERIAL" and n.is_active_output), None)
        if out is None or out.inputs["Surface"].is_linked or not out.inputs["Volume"].is_linked:
            return False
    return True


# ----------------------------------------------------------------------------- the scene


def export_scene(scene, filepath, selected_only: bool = False, exported: list | None = None) -> list:
    """Writes `scene` as a Brume scene file at `filepath` (meshes as glTF files in a folder
    beside it) and returns the report: what could not be expressed. `exported`, if given,
    receives the names of the objects written (lights, volumes, meshes)."""
    exported = [] if exported is None else exported
    filepath = Path(filepath).resolve()
    report: list = []
    meshes_dir = filepath.parent / (filepath.stem + "_meshes")
    depsgraph = bpy.context.evaluated_depsgraph_get()
    doc = {"version": 2, "film": export_film(scene, report), "camera": export_camera(scene, report),
           "integrator": {"kind": "volpath", "max_depth": int(scene.cycles.max_bounces) + 2}}
    env = export_world(scene, filepath.parent, report)
    if env is not None:
        doc["environment"] = env
    lights, volumes, meshes = [], [], []
    for ob in scene.objects:
        if selected_only and not ob.select_get():
            continue
        if ob.hide_render:
            continue
        # (a light hidden from the camera is what Brume's lights are: point, spot and sun are never seen)
        hidden = [k for k in ("visible_camera", "visible_shadow", "visible_diffuse", "visible_glossy",
                              "visible_transmission", "visible_volume_scatter") if not getattr(ob, k, True)
                  and not (k == "visible_camera" and ob.type == "LIGHT")]
        if hidden and ob.type in ("MESH", "VOLUME", "LIGHT"):
            report.append(f"object {ob.name}: ray visibility off ({', '.join(hidden)}) is not exported (visible to all rays)")
        if ob.type == "EMPTY" and ob.instance_type == "COLLECTION" and ob.instance_collection is not None:
            report.append(f"object {ob.name}: an instance of collection {ob.instance_collection.name} is not exported "
                          "(make the instance real)")
            continue
        if ob.type == "MESH" and len(ob.particle_systems):
            report.append(f"mesh {ob.name}: particle systems (hair, instanced objects) are not exported")
        if ob.type == "LIGHT":
            light = export_light(ob, report)
            if light is not None:
                lights.append(light)
                exported.append(ob.name)
        elif ob.type == "VOLUME":
            v = export_volume(scene, ob, report)
            if v is not None:
                volumes.append(v)
                exported.append(ob.name)
        elif ob.type == "MESH":
            if any(m.type == "FLUID" and m.fluid_type == "DOMAIN" for m in ob.modifiers):
                v = export_fluid_domain(scene, ob, report)
                if v is not None:
                    volumes.append(v)
                    exported.append(ob.name)
                continue
            if any(m.type == "FLUID" for m in ob.modifiers):
                report.append(f"fluid object {ob.name}: not exported")
                continue
            if is_volume_only(ob):
                report.append(f"mesh {ob.name}: a volume material on a mesh is not exported (use a Volume object)")
                continue
            meshes_dir.mkdir(exist_ok=True)
            mesh = export_mesh(depsgraph, ob, meshes_dir, report)
            if mesh is not None:
                meshes.append(mesh)
                exported.append(ob.name)
        elif ob.type not in ("CAMERA", "EMPTY", "ARMATURE", "LATTICE", "LIGHT_PROBE", "SPEAKER"):
            # (cameras other than the scene's, empties and the types Cycles does not render are left out)
            report.append(f"object {ob.name}: type {ob.type} is not exported")
    if lights:
        doc["lights"] = lights
    if volumes:
        doc["volumes"] = volumes
    if meshes:
        doc["meshes"] = meshes
    if scene.render.use_motion_blur:
        report.append("render: motion blur of object, camera and mesh motion is not exported (only volume "
                      "velocity grids blur)")
    if scene.render.use_motion_blur and any("velocity_grid" in v for v in volumes):
        s = float(scene.render.motion_blur_shutter)
        pos = scene.cycles.motion_blur_position
        shutter = {"CENTER": [-s / 2, s / 2], "START": [0.0, s], "END": [-s, 0.0]}[pos]
        doc["animation"] = {"frame": int(scene.frame_current), "fps": scene.render.fps / scene.render.fps_base,
                            "shutter": shutter}
    header = [f"# Exported from {bpy.data.filepath or 'an unsaved .blend'} by io_scene_brume (Blender "
              f"{bpy.app.version_string})."] + [f"# cannot express: {r}" for r in report]
    filepath.write_text("\n".join(header) + "\n" + to_toml(doc))
    return report


def brume_executable():
    prefs = bpy.context.preferences.addons.get(__name__)
    if prefs is not None and getattr(prefs.preferences, "brume_path", ""):
        return bpy.path.abspath(prefs.preferences.brume_path)
    return os.environ.get("BRUME") or shutil.which("brume")


# ----------------------------------------------------------------------------- operators


from bpy_extras.io_utils import ExportHelper  # noqa: E402


class BrumePreferences(bpy.types.AddonPreferences):
    bl_idname = __name__
    brume_path: bpy.props.StringProperty(name="brume executable", subtype="FILE_PATH", default="")

    def draw(self, context):
        self.layout.prop(self, "brume_path")


class EXPORT_SCENE_OT_brume(bpy.types.Operator, ExportHelper):
    """Export the scene as a Brume scene file (.toml)"""
    bl_idname = "export_scene.brume"
    bl_label = "Export Brume scene"
    filename_ext = ".toml"
    filter_glob: bpy.props.StringProperty(default="*.toml", options={"HIDDEN"})
    use_selection: bpy.props.BoolProperty(name="Selected only", default=False)

    def execute(self, context):
        try:
            report = export_scene(context.scene, self.filepath, self.use_selection)
        except (ValueError, OSError) as e:
            self.report({"ERROR"}, f"Brume export: {e}")
            return {"CANCELLED"}
        for r in report:
            self.report({"WARNING"}, r)
        self.report({"INFO"}, f"Brume scene written to {self.filepath} ({len(report)} item(s) not expressible)")
        return {"FINISHED"}


def render_with_brume(context, exe: str, folder: Path):
    """Exports the scene into `folder`, renders it with `exe render` and loads the EXR as the
    image "Brume render" (replacing an earlier one), shown in an Image Editor if the screen has
    one. Returns (image, report, the CLI's last stderr line); raises RuntimeError with the
    CLI's message when the render fails, ValueError / OSError when the export does."""
    scene_path, out = folder / "scene.toml", folder / "render.exr"
    report = export_scene(context.scene, scene_path)
    try:
        proc = subprocess.run([exe, "render", str(scene_path), "-o", str(out)], capture_output=True, text=True)
    except OSError as e:
        raise RuntimeError(f"cannot run {exe}: {e}") from e
    if proc.returncode != 0 or not out.is_file():
        raise RuntimeError(f"brume render failed ({proc.returncode}): {(proc.stderr or proc.stdout).strip()[-500:]}")
    old = bpy.data.images.get("Brume render")
    if old is not None:
        bpy.data.images.remove(old)
    img = bpy.data.images.load(str(out), check_existing=False)
    img.name = "Brume render"
    img["brume_scene"] = str(scene_path)
    img["brume_report"] = list(report)
    img.pixels[0]   # decode now: a missing or unreadable file fails here, not in the editor
    for area in (context.screen.areas if context.screen else []):
        if area.type == "IMAGE_EDITOR":
            area.spaces.active.image = img
            break
    lines = proc.stderr.strip().splitlines()
    return img, report, (lines[-1] if lines else "done")


class RENDER_OT_brume(bpy.types.Operator):
    """Export the scene to a temporary folder, render it with the brume command line and show the EXR"""
    bl_idname = "render.brume"
    bl_label = "Render with Brume"

    def execute(self, context):
        exe = brume_executable()
        if not exe:
            self.report({"ERROR"}, "no brume executable (add-on preferences, $BRUME or PATH)")
            return {"CANCELLED"}
        folder = Path(tempfile.mkdtemp(prefix="brume_"))
        try:
            img, report, last = render_with_brume(context, exe, folder)
        except (ValueError, OSError) as e:
            self.report({"ERROR"}, f"Brume export: {e}")
            return {"CANCELLED"}
        except RuntimeError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        for r in report:
            self.report({"WARNING"}, r)
        self.report({"INFO"}, f"Brume: {img.filepath} ({last})")
        return {"FINISHED"}


def menu_export(self, context):
    self.layout.operator(EXPORT_SCENE_OT_brume.bl_idname, text="Brume scene (.toml)")


def menu_render(self, context):
    self.layout.operator(RENDER_OT_brume.bl_idname, text="Render with Brume")


CLASSES = (BrumePreferences, EXPORT_SCENE_OT_brume, RENDER_OT_brume)


def register():
    for c in CLASSES:
        bpy.utils.register_class(c)
    bpy.types.TOPBAR_MT_file_export.append(menu_export)
    bpy.types.TOPBAR_MT_render.append(menu_render)


def unregister():
    bpy.types.TOPBAR_MT_render.remove(menu_render)
    bpy.types.TOPBAR_MT_file_export.remove(menu_export)
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)


if __name__ == "__main__":
    register()
