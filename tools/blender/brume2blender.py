"""Renders a Brume scene file with Blender 3.4 Cycles (CPU, headless) to an EXR.

Run inside Blender (tools/blender/render.sh does this):

    blender -b --factory-startup --python-exit-code 1 -P tools/blender/brume2blender.py -- \\
        SCENE.toml -o OUT.exr [--spp N] [--seed S] [--max-depth N] [--percent P]
        [--step-rate 0.1] [--threads N] [--frame F] [--sphere-lights mesh|point]
        [--report REPORT.json] [--save-blend FILE.blend]

Settings follow /work/shared/REFERENCE_NOTES.md: the volume object is shifted by -0.5 voxel
(Cycles puts voxel i's value at index coordinate i + 0.5), volume space WORLD, precision
FULL, clipping 0, step rate 0.1, one Volume Scatter + one Volume Absorption for the v1 model
(with extinction_color and color_grid: volume_material), Blender's Principled Volume for
`shader = { kind = "principled" }` (principled_material), sun strength = irradiance (angle =
the sun's angle), point watts = 4 pi x intensity (radius 0), spot (falloff fitted:
spot_blend_fit), sphere lights as emissive UV spheres (or point lights of radius r,
watts = 4 pi^2 r^2 L), world background = radiance or an Environment Texture, DOF for a thin
lens, orthographic, the film's pixel filter, [animation] as Cycles motion blur with the volume's
velocity grid, bounces = max_depth - 2, no clamping, no light threshold, no denoising, no
adaptive sampling, scene axes (x, y, z) -> Blender (x, -z, y). Meshes come straight from the
glTF buffers (tools/common/brume_scene.py), not through Debian's glTF importer, which fails on
np.bool. VDB files are checked with `brume info --json` first: Blender 3.4 aborts on bad ones.
What Blender cannot express is printed as a warning and listed in --report's JSON.
--percent renders at P% of film.width x film.height (compare against a reference
block-averaged by 100/P: tools/compare_exr.py --downsample-b). See tools/blender/README.md.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "common"))
import brume_scene as bs  # noqa: E402

# Scene (x, y, z) -> Blender (x, -z, y): +Y up becomes +Z up.
AXES = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])


def to_blender(m: np.ndarray) -> Matrix:
    return Matrix((AXES @ m).tolist())


def rgb_split(v):
    """An RGB quantity as (colour with max 1, scalar strength)."""
    v = [float(x) for x in v]
    s = max(v)
    if s <= 0:
        return (0.0, 0.0, 0.0), 0.0
    return tuple(x / s for x in v), s


def clear_scene():
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj, do_unlink=True)
    for coll in (bpy.data.meshes, bpy.data.lights, bpy.data.cameras, bpy.data.materials, bpy.data.volumes):
        for block in list(coll):
            coll.remove(block)


def link(obj):
    bpy.context.scene.collection.objects.link(obj)
    return obj


# ----------------------------------------------------------------------------- volumes


class Nodes:
    """A little helper over a node tree: math and vector-math nodes from sockets or constants."""

    def __init__(self, nt):
        self.nt = nt

    def new(self, kind: str, **props):
        n = self.nt.nodes.new(kind)
        for k, v in props.items():
            setattr(n, k, v)
        return n

    def feed(self, socket, value):
        if hasattr(value, "is_linked") or hasattr(value, "links"):   # a socket
            self.nt.links.new(value, socket)
        else:
            socket.default_value = value

    def math(self, op: str, a, b=0.0):
        n = self.new("ShaderNodeMath", operation=op)
        self.feed(n.inputs[0], a)
        self.feed(n.inputs[1], b)
        return n.outputs[0]

    def vmath(self, op: str, a, b=(0.0, 0.0, 0.0)):
        n = self.new("ShaderNodeVectorMath", operation=op)
        self.feed(n.inputs[0], a)
        self.feed(n.inputs[1], b)
        return n.outputs[0]

    def attribute(self, name: str, output: str = "Fac"):
        n = self.new("ShaderNodeAttribute", attribute_type="GEOMETRY", attribute_name=name)
        return n.outputs[output]


def new_material(name: str):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    for n in list(nt.nodes):
        nt.nodes.remove(n)
    mat.cycles.volume_interpolation = "LINEAR"
    mat.cycles.homogeneous_volume = False
    return mat, Nodes(nt), nt.nodes.new("ShaderNodeOutputMaterial")


def phase_anisotropy(nodes: Nodes, lobes: list):
    """The HG g of the volume's phase function as a constant or a socket. Cycles 3.4 does not
    mix several scatter closures as a weighted mixture (two identical HG lobes of weights 0.7
    and 0.3 render 35% brighter than one: measured, tools/blender/README.md), so a two-lobe
    phase is ONE scatter closure whose g is g1 where a white-noise hash of the shading point
    falls below the weight, else g2: a one-sample (unbiased) estimate of the mixture at every
    scattering event, with light and phase sampling consistent at that point."""
    if len(lobes) == 1:
        return float(lobes[0][1])
    (w1, g1), (_, g2) = lobes
    geo = nodes.new("ShaderNodeNewGeometry")
    noise = nodes.new("ShaderNodeTexWhiteNoise", noise_dimensions="3D")
    nodes.feed(noise.inputs["Vector"], geo.outputs["Position"])
    pick = nodes.math("LESS_THAN", noise.outputs["Value"], float(w1))
    return nodes.math("ADD", nodes.math("MULTIPLY", pick, float(g1) - float(g2)), float(g2))


def volume_material(name: str, vol: dict, grid: str, emission_grid: str | None, lobes: list) -> bpy.types.Material:
    """The v1 model (plus v2 extinction_color, color_grid, phase) as Volume Scatter + Volume
    Absorption: with e = extinction_color / max(extinction_color) and m = max(extinction_color),
    both get density m * k * max(density, 0); the scatter colour is A * e and the absorption
    colour 1 - e (1 - A), A = albedo x clamp(color_grid, 0, 1): sigma_s = k m e A d and
    sigma_a = k m e (1 - A) d, so sigma_t = k * extinction_color * d per channel. Emission on top."""
    mat, nodes, out = new_material(name)
    ext = [float(c) for c in vol.get("extinction_color", [1.0, 1.0, 1.0])]
    m = max(ext)
    e = tuple(c / m for c in ext) if m > 0 else (1.0, 1.0, 1.0)
    density = nodes.math("MULTIPLY", nodes.math("MAXIMUM", nodes.attribute(grid), 0.0),
                         float(vol["density_scale"]) * m)
    albedo = tuple(float(a) for a in vol.get("albedo", [1.0, 1.0, 1.0]))
    if "color_grid" in vol:
        c = nodes.attribute(vol["color_grid"], "Vector")
        c = nodes.vmath("MINIMUM", nodes.vmath("MAXIMUM", c, (0.0, 0.0, 0.0)), (1.0, 1.0, 1.0))
        albedo = nodes.vmath("MULTIPLY", c, albedo)
        scatter_colour = nodes.vmath("MULTIPLY", albedo, e)
        absorb_colour = nodes.vmath("SUBTRACT", (1.0, 1.0, 1.0),
                                    nodes.vmath("MULTIPLY", nodes.vmath("SUBTRACT", (1.0, 1.0, 1.0), albedo), e))
    else:
        scatter_colour = (*[a * ei for a, ei in zip(albedo, e)], 1.0)
        absorb_colour = (*[1.0 - ei * (1.0 - a) for a, ei in zip(albedo, e)], 1.0)
    absorb = nodes.new("ShaderNodeVolumeAbsorption")
    nodes.feed(absorb.inputs["Color"], absorb_colour)
    nodes.feed(absorb.inputs["Density"], density)
    scatter = nodes.new("ShaderNodeVolumeScatter")
    nodes.feed(scatter.inputs["Color"], scatter_colour)
    nodes.feed(scatter.inputs["Density"], density)
    nodes.feed(scatter.inputs["Anisotropy"], phase_anisotropy(nodes, lobes))
    add = nodes.new("ShaderNodeAddShader")
    nodes.feed(add.inputs[0], scatter.outputs[0])
    nodes.feed(add.inputs[1], absorb.outputs[0])
    shader = add.outputs[0]
    if emission_grid:
        # Cycles' volume emission is radiance per metre, as in the scene format.
        strength = nodes.math("MULTIPLY", nodes.math("MAXIMUM", nodes.attribute(emission_grid), 0.0),
                              float(vol.get("emission_scale", 1.0)))
        emit = nodes.new("ShaderNodeEmission")
        emit.inputs["Color"].default_value = (*[float(c) for c in vol.get("emission_color", [1, 1, 1])], 1.0)
        nodes.feed(emit.inputs["Strength"], strength)
        add2 = nodes.new("ShaderNodeAddShader")
        nodes.feed(add2.inputs[0], shader)
        nodes.feed(add2.inputs[1], emit.outputs[0])
        shader = add2.outputs[0]
    nodes.feed(out.inputs["Volume"], shader)
    return mat


# Blender's Principled Volume defaults, which are also the scene format's (SCENE_FORMAT.md v2).
PRINCIPLED_DEFAULTS = {
    "color": [0.5, 0.5, 0.5], "density": 1.0, "anisotropy": 0.0, "absorption_color": [0.0, 0.0, 0.0],
    "emission_strength": 0.0, "emission_color": [1.0, 1.0, 1.0], "blackbody_intensity": 0.0,
    "blackbody_tint": [1.0, 1.0, 1.0], "temperature": 1000.0,
}
PRINCIPLED_KEYS = set(PRINCIPLED_DEFAULTS) | {"kind", "color_grid", "density_grid", "temperature_grid"}


def principled_material(name: str, shader: dict, where: str) -> bpy.types.Material:
    """`shader = { kind = "principled" }` as Blender's own Principled Volume node: every key is
    one input of the node, grids are its attribute inputs (the scene format's grid defaults:
    density_grid "density", no colour and no temperature grid - Blender's own default
    temperature attribute is cleared)."""
    unknown = sorted(set(shader) - PRINCIPLED_KEYS)
    if unknown:
        raise bs.SceneError(f"{where}: unknown key(s) {unknown}; expected {sorted(PRINCIPLED_KEYS)}")
    v = {**PRINCIPLED_DEFAULTS, **shader}
    mat, nodes, out = new_material(name)
    n = nodes.new("ShaderNodeVolumePrincipled")
    for key, socket in (("color", "Color"), ("absorption_color", "Absorption Color"),
                        ("emission_color", "Emission Color"), ("blackbody_tint", "Blackbody Tint")):
        n.inputs[socket].default_value = (*[float(c) for c in v[key]], 1.0)
    for key, socket in (("density", "Density"), ("anisotropy", "Anisotropy"),
                        ("emission_strength", "Emission Strength"),
                        ("blackbody_intensity", "Blackbody Intensity"), ("temperature", "Temperature")):
        n.inputs[socket].default_value = float(v[key])
    n.inputs["Density Attribute"].default_value = shader.get("density_grid", "density")
    n.inputs["Color Attribute"].default_value = shader.get("color_grid", "")
    n.inputs["Temperature Attribute"].default_value = shader.get("temperature_grid", "")
    nodes.feed(out.inputs["Volume"], n.outputs["Volume"])
    return mat


def grid_matrix(path: Path, grid: str, report: dict | None):
    """(index-to-VDB-world 4x4, report grid entry or None) of one grid, from `brume info` when
    it ran, else from Blender's own reading of the file (VolumeGrid.matrix_object)."""
    if report is not None:
        g = next((g for g in report["grids"] if g["name"] == grid), None)
        if g is None:
            raise bs.SceneError(f"{path}: no grid named '{grid}' (has {[x['name'] for x in report['grids']]})")
        return np.array(g["index_to_world"], dtype=float), g
    return None, None


def add_volume(scene: bs.Scene, vol: dict, index: int, objects_boxes: list):
    where = f"{scene.path}: volumes[{index}]"
    path = scene.resolve(bs.frame_path(vol["file"], scene))
    report = bs.validate_vdb(path, scene)   # raises SceneError for files brume rejects
    shader = vol.get("shader")
    if shader is not None:
        if shader.get("kind") != "principled":
            raise bs.SceneError(f"{where}.shader.kind = '{shader.get('kind')}': expected \"principled\"")
        v1 = sorted(k for k in ("density_grid", "density_scale", "albedo", "anisotropy", "phase", "emission_grid",
                                "emission_scale", "emission_color", "extinction_color", "color_grid") if k in vol)
        if v1:
            raise bs.SceneError(f"{where}: shader together with the v1 key(s) {v1}")
        grid = shader.get("density_grid", "density")
        named = [shader[k] for k in ("density_grid", "color_grid", "temperature_grid") if k in shader]
    else:
        grid = bs.density_grid_name(vol, report)
        named = [vol[k] for k in ("emission_grid", "color_grid") if k in vol]
    if vol.get("velocity_grid"):
        named.append(vol["velocity_grid"])
    i2w, g = grid_matrix(path, grid, report)
    if g is not None:
        if g["value_type"] != "float":
            raise bs.SceneError(f"{path}: grid '{grid}' holds {g['value_type']}, expected float")
        if not g.get("index_bbox"):
            scene.warn(f"volume {index} ({path.name}): grid '{grid}' has no active voxels: it renders nothing")
        else:
            lo, hi = np.array(g["index_bbox"][0]) - 1.0, np.array(g["index_bbox"][1]) + 1.0
            objects_boxes.append(bs.transform_box(bs.scene_transform(vol.get("transform")) @ i2w, lo, hi))
    data = bpy.data.volumes.new(f"volume_{index}")
    data.filepath = str(path)
    data.render.space = "WORLD"
    data.render.precision = "FULL"
    data.render.clipping = 0.0
    data.render.step_size = 0.0          # automatic: the voxel size, times the scene's step rate
    data.grids.load()
    names = [x.name for x in data.grids]
    for name in [grid, *named]:
        if name not in names:
            raise bs.SceneError(f"{where}: {path} has no grid '{name}' that Blender sees (it sees {names})")
    if i2w is None:
        bgrid = next(x for x in data.grids if x.name == grid)
        i2w = np.array(bgrid.matrix_object, dtype=float)
    linear = i2w[:3, :3]
    # Cycles samples voxel i at index coordinate i + 0.5: move the object back half a voxel.
    shift = linear @ np.array([-0.5, -0.5, -0.5])
    obj = link(bpy.data.objects.new(f"volume_{index}", data))
    obj.matrix_world = to_blender(bs.scene_transform(vol.get("transform")) @ bs.translate(shift))
    if shader is not None:
        mat = principled_material(f"volume_{index}", shader, f"{where}.shader")
    else:
        lobes = bs.phase_lobes(vol, lambda msg: scene.warn(f"volume {index}: {msg}"),
                               "Blender 3.4 (Henyey-Greenstein only)")
        mat = volume_material(f"volume_{index}", vol, grid, vol.get("emission_grid"), lobes)
    obj.data.materials.append(mat)
    add_velocity(scene, vol, data, obj, index, names)


def add_velocity(scene: bs.Scene, vol: dict, data, obj, index: int, names: list):
    """v2 motion blur: the volume's velocity grid as Blender's velocity attribute (units per
    second, scaled by velocity_scale; Cycles advects every grid by it, first order, as the
    scene format says). The shutter itself is set by render_settings()."""
    name = vol.get("velocity_grid")
    open_, close = (float(x) for x in bs.animation(scene)["shutter"])
    blur = bool(name) and close > open_
    obj.cycles.use_motion_blur = blur
    if not blur:
        # No shutter: no velocity attribute at all (with one set and motion blur off, the moving
        # box of motion_check.py --no-blur vanished from Cycles' render).
        return
    data.velocity_grid = name
    data.velocity_unit = "SECOND"
    data.velocity_scale = float(vol.get("velocity_scale", 1.0))
    report = bs.vdb_grid_class(scene.resolve(bs.frame_path(vol["file"], scene)), name)
    if report == "staggered":
        scene.warn(f"volume {index}: velocity grid '{name}' is staggered (face-centred): Cycles 3.4 reads it as "
                   "cell-centred, half a voxel off per component (cannot be expressed exactly)")


# ----------------------------------------------------------------------------- meshes


def surface_material(name: str, p: bs.Primitive) -> bpy.types.Material:
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    for n in list(nt.nodes):
        nt.nodes.remove(n)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    diffuse = nt.nodes.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Color"].default_value = (*p.base_color, 1.0)
    diffuse.inputs["Roughness"].default_value = 0.0   # Lambertian
    shader = diffuse.outputs[0]
    if max(p.emission) > 0:
        emit = nt.nodes.new("ShaderNodeEmission")
        colour, strength = rgb_split(p.emission)
        emit.inputs["Color"].default_value = (*colour, 1.0)
        emit.inputs["Strength"].default_value = strength
        add = nt.nodes.new("ShaderNodeAddShader")
        nt.links.new(shader, add.inputs[0])
        nt.links.new(emit.outputs[0], add.inputs[1])
        shader = add.outputs[0]
    if not p.double_sided:
        # One-sided, as Mitsuba's bare diffuse and area emitter: black from behind.
        geo = nt.nodes.new("ShaderNodeNewGeometry")
        black = nt.nodes.new("ShaderNodeBsdfDiffuse")
        black.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
        mix = nt.nodes.new("ShaderNodeMixShader")
        nt.links.new(geo.outputs["Backfacing"], mix.inputs["Fac"])
        nt.links.new(shader, mix.inputs[1])
        nt.links.new(black.outputs[0], mix.inputs[2])
        shader = mix.outputs[0]
    nt.links.new(shader, out.inputs["Surface"])
    return mat


def add_meshes(scene: bs.Scene, mesh: dict, index: int, volume_boxes: list):
    mesh = {**mesh, "file": bs.frame_path(mesh["file"], scene)}
    for p_idx, p in enumerate(bs.mesh_primitives(scene, mesh)):
        name = f"mesh_{index}_{p_idx}"
        me = bpy.data.meshes.new(name)
        me.from_pydata(p.positions.tolist(), [], p.indices.tolist())
        me.update()
        if p.normals is not None:
            me.polygons.foreach_set("use_smooth", [True] * len(me.polygons))
            me.use_auto_smooth = True
            me.normals_split_custom_set_from_vertices(p.normals.tolist())
        me.materials.append(surface_material(name, p))
        obj = link(bpy.data.objects.new(name, me))
        obj.matrix_world = to_blender(p.node_matrix)
        box = bs.primitive_bbox(p)
        if any(bs.boxes_overlap(box, vb) for vb in volume_boxes):
            scene.warn(f"{mesh['file']}: {p.name} reaches into a volume's box (Cycles handles it; Mitsuba does not)")


# ----------------------------------------------------------------------------- lights, camera, world


def look_rotation(forward: np.ndarray, up_hint: np.ndarray) -> np.ndarray:
    """A 3x3 rotation whose local -Z is `forward` and local +Y lies towards `up_hint` (scene axes)."""
    f = forward / np.linalg.norm(forward)
    r = np.cross(f, up_hint)
    if np.linalg.norm(r) < 1e-9:
        r = np.cross(f, np.array([1.0, 0.0, 0.0]) if abs(f[0]) < 0.9 else np.array([0.0, 0.0, 1.0]))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    return np.c_[r, u, -f]


def add_lights(scene: bs.Scene):
    for i, light in enumerate(scene.lights):
        kind = light.get("kind")
        if kind == "directional":
            data = bpy.data.lights.new(f"light_{i}", "SUN")
            colour, strength = rgb_split(light["irradiance"])
            data.energy = strength                   # W/m^2 = irradiance
            # v2 `angle`: Cycles' sun strength is the irradiance whatever its angle, spread over
            # the disc (0 = a delta light; Blender's default is 0.526 degrees).
            data.angle = math.radians(float(light.get("angle", 0.0)))
            m = np.eye(4)
            m[:3, :3] = look_rotation(np.array(light["direction"], float), np.array([0.0, 1.0, 0.0]))
        elif kind == "point":
            data = bpy.data.lights.new(f"light_{i}", "POINT")
            colour, strength = rgb_split(light["intensity"])
            data.energy = 4.0 * math.pi * strength    # watts = 4 pi x W/sr
            data.shadow_soft_size = 0.0               # a point, not the default 0.25 m sphere
            m = bs.translate(light["position"])
        elif kind == "spot":
            # Declared difference: Blender's spot blend is a smoothstep in its own parameter,
            # not Mitsuba's linear-in-angle falloff; spot_blend approximates the transition.
            data = bpy.data.lights.new(f"light_{i}", "SPOT")
            colour, strength = rgb_split(light["intensity"])
            data.energy = 4.0 * math.pi * strength    # watts = 4 pi x W/sr on the axis
            data.shadow_soft_size = 0.0
            cutoff = float(light["cutoff_angle"])
            beam = float(light.get("beam_width", 0.75 * cutoff))
            data.spot_size = math.radians(2.0 * cutoff)
            data.spot_blend, power = spot_blend_fit(cutoff, beam)
            scene.warn(f"lights[{i}] spot: Blender's falloff (a smoothstep in cos theta over spot_blend) is not "
                       f"Mitsuba's (linear in the angle from beam_width to cutoff_angle): spot_blend {data.spot_blend:.3f} "
                       f"is the least-squares fit of the profile over the solid angle; the cone's power is "
                       f"{power:.4f} x the scene's (the cutoff itself is exact)")
            m = bs.translate(light["position"])
            axis = np.array(light["look_at"], float) - np.array(light["position"], float)
            m[:3, :3] = look_rotation(axis, np.array([0.0, 1.0, 0.0]))
        elif kind == "sphere" and getattr(scene, "sphere_lights", "mesh") == "point":
            # A Cycles point light of radius r is a disc of radius r facing the shading point, of
            # uniform radiance L = P / (4 pi * pi r^2): watts P = 4 pi^2 r^2 L. Declared: a disc
            # (not a sphere: the solid angle differs close to it), invisible to camera rays, not opaque.
            data = bpy.data.lights.new(f"light_{i}", "POINT")
            r = float(light["radius"])
            colour, strength = rgb_split(light["radiance"])
            data.energy = 4.0 * math.pi ** 2 * r * r * strength
            data.shadow_soft_size = r
            m = bs.translate(light["position"])
            scene.warn(f"lights[{i}] sphere as a Cycles point light: a disc of radius {r} facing each shading point "
                       "(irradiance exact only far from it), not seen by the camera, not opaque")
        elif kind == "sphere":
            add_sphere_light(i, light)
            continue
        else:
            raise bs.SceneError(f"{scene.path}: lights[{i}].kind = '{kind}': expected directional, point, sphere or spot")
        data.color = colour
        data.use_shadow = True
        data.cycles.max_bounces = 1024
        data.cycles.use_multiple_importance_sampling = True
        obj = link(bpy.data.objects.new(f"light_{i}", data))
        obj.matrix_world = to_blender(m)


def spot_blend_fit(cutoff_deg: float, beam_deg: float):
    """(spot_blend, power ratio): the Cycles spot_blend whose falloff, smoothstep((cos t - cos c)
    / ((1 - cos c) blend)), is closest in the least-squares sense over the solid angle to the
    scene format's (Mitsuba's) 1 inside beam_width, linear in the angle down to 0 at cutoff; and
    the ratio of the two cones' powers. (The blend (cutoff - beam) / cutoff this tool used gave
    +22% power for cutoff 25, beam 15.)"""
    cut, beam = math.radians(cutoff_deg), math.radians(min(beam_deg, cutoff_deg))
    t = (np.arange(4000) + 0.5) * cut / 4000
    w = np.sin(t)
    target = np.where(t <= beam, 1.0, np.clip((cut - t) / max(cut - beam, 1e-12), 0.0, 1.0))
    c = math.cos(cut)

    def profile(blend):
        if blend <= 0:
            return np.ones_like(t)
        x = np.clip((np.cos(t) - c) / ((1 - c) * blend), 0.0, 1.0)
        return x * x * (3 - 2 * x)

    b, step = 0.5, 0.5
    for _ in range(4):   # grids of 201 blends, each 1/100 the previous span: resolution 1e-8
        blends = np.clip(np.linspace(b - step, b + step, 201), 0.0, 1.0)
        errs = [float(np.sum((profile(x) - target) ** 2 * w)) for x in blends]
        b, step = float(blends[int(np.argmin(errs))]), step / 100
    return b, float(np.sum(profile(b) * w) / np.sum(target * w))


def add_sphere_light(i: int, light: dict):
    """A v2 sphere light: a UV sphere (128 x 64 segments, smooth) with an emission-only
    material (radiance = colour x strength 1; it reflects nothing and is opaque). Declared
    difference: the tessellation (the sphere's silhouette and solid angle within ~0.1%)."""
    import bmesh

    mesh = bpy.data.meshes.new(f"light_{i}")
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=128, v_segments=64, radius=float(light["radius"]))
    bm.to_mesh(mesh)
    bm.free()
    for poly in mesh.polygons:
        poly.use_smooth = True
    mat = bpy.data.materials.new(f"light_{i}")
    mat.use_nodes = True
    nodes = mat.node_tree.nodes
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    emission = nodes.new("ShaderNodeEmission")
    emission.inputs["Color"].default_value = (*[float(x) for x in light["radiance"]], 1.0)
    emission.inputs["Strength"].default_value = 1.0
    mat.node_tree.links.new(emission.outputs["Emission"], out.inputs["Surface"])
    mesh.materials.append(mat)
    obj = link(bpy.data.objects.new(f"light_{i}", mesh))
    obj.matrix_world = to_blender(bs.translate(light["position"]))


def add_environment_map(world, bg, path, scale: float, rotate_y: float):
    """A v2 map: an Environment Texture (equirectangular, linear interpolation) on the world.
    Cycles' equirectangular u is 1/2 - phi / 2 pi (phi = atan2(y, x) in Blender's axes), the
    contract's is 1/4 - phi / 2 pi (scene axes (x, y, z) -> Blender (x, -z, y)), so the lookup
    direction is turned by 90 degrees about Blender's Z, less rotate_y (checked by a render: the
    map's sun pixel lands in the centre of a 20-degree view aimed at the contract's direction of
    it, for rotate_y 0 and 40; 270 degrees, as this tool had it, put it behind the camera).
    Declared difference: Cycles' texture filtering at the poles and the seam, and its own map
    importance sampling (resolution = the map's)."""
    nodes, links = world.node_tree.nodes, world.node_tree.links
    coords = nodes.new("ShaderNodeTexCoord")
    mapping = nodes.new("ShaderNodeMapping")
    mapping.vector_type = "POINT"
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, math.radians(90.0 - rotate_y))
    tex = nodes.new("ShaderNodeTexEnvironment")
    tex.image = bpy.data.images.load(str(path))
    tex.image.colorspace_settings.name = "Non-Color"
    tex.interpolation = "Linear"
    tex.projection = "EQUIRECTANGULAR"
    links.new(coords.outputs["Generated"], mapping.inputs["Vector"])
    links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
    links.new(tex.outputs["Color"], bg.inputs["Color"])
    bg.inputs["Strength"].default_value = float(scale)
    world.cycles.sampling_method = "MANUAL"
    # Cycles builds its importance map by evaluating the world at the centres of a
    # res x res/2 grid: at res = W a 2-degree sun in a 128-wide map is under-weighted and
    # found by phase/BSDF samples only (cloud_hdri_small: the cloud 10-20% dark with
    # fireflies carrying the rest); 4 W resolves it.
    world.cycles.sample_map_resolution = min(max(4 * tex.image.size[0], 256), 8192)


def add_world(scene: bs.Scene):
    world = bpy.data.worlds.new("environment")
    bpy.context.scene.world = world
    world.use_nodes = True
    bg = world.node_tree.nodes["Background"]
    if scene.environment_map is not None:
        add_environment_map(world, bg, *scene.environment_map)
        return
    radiance = scene.environment or [0.0, 0.0, 0.0]
    bg.inputs["Color"].default_value = (*[float(x) for x in radiance], 1.0)
    bg.inputs["Strength"].default_value = 1.0
    world.cycles.sampling_method = "MANUAL"   # a constant background: no importance map needed
    world.cycles.sample_map_resolution = 64


def add_camera(scene: bs.Scene):
    """Perspective (with DOF for a thin lens) or orthographic; a camera `transform` moves the
    look-at rig (bs.camera_frame). Thin lens: Cycles' aperture radius is lens / (2 f-stop)
    (lens in metres), a circular aperture (0 blades), focal plane at focus_distance along
    the view axis: the scene format's thin lens. Orthographic: sensor fit VERTICAL makes
    ortho_scale the view's height."""
    cam = scene.camera
    data = bpy.data.cameras.new("camera")
    data.sensor_fit = "VERTICAL"
    if cam.get("kind", "perspective") == "orthographic":
        data.type = "ORTHO"
        data.ortho_scale = float(cam["height"])
    else:
        data.type = "PERSP"
        data.angle_y = math.radians(float(cam["fov_y"]))
        aperture = float(cam.get("aperture_radius", 0.0))
        if aperture > 0:
            data.dof.use_dof = True
            data.dof.focus_distance = float(cam["focus_distance"])
            data.dof.aperture_blades = 0
            data.dof.aperture_ratio = 1.0
            data.dof.aperture_fstop = (data.lens * 1e-3) / (2.0 * aperture)
    data.clip_start = 1e-4
    data.clip_end = 1e6
    pos, look, up = bs.camera_frame(cam)
    m = np.eye(4)
    m[:3, :3] = look_rotation(look - pos, up)
    m[:3, 3] = pos
    obj = link(bpy.data.objects.new("camera", data))
    obj.matrix_world = to_blender(m)
    bpy.context.scene.camera = obj


def pixel_filter(scene: bs.Scene):
    """(Cycles filter type, width) for film.filter. Blackman-Harris is Cycles' own (same width
    meaning). Cycles' Gaussian is exp(-x^2 / (2 (w/4)^2)) on |x| <= 1.5 w, not Mitsuba's
    (truncated at 4 stddev, offset to 0 there): width 4 stddev approximates it (warned)."""
    filt = scene.film.get("filter") or {"kind": "box"}
    kind = filt.get("kind", "box")
    if kind == "blackman_harris":
        return "BLACKMAN_HARRIS", float(filt["width"])
    if kind == "gaussian":
        scene.warn("film.filter gaussian: Cycles' Gaussian differs from Mitsuba's (no offset, support 6 stddev "
                   "instead of 4); approximated by filter_width = 4 * stddev")
        return "GAUSSIAN", 4.0 * float(filt["stddev"])
    return "BOX", 1.0


# ----------------------------------------------------------------------------- render settings


def render_settings(scene: bs.Scene, args, out: Path):
    s = bpy.context.scene
    s.render.engine = "CYCLES"
    c = s.cycles
    c.device = "CPU"
    c.samples = args.spp
    c.seed = args.seed
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.pixel_filter_type, c.filter_width = pixel_filter(scene)
    bounces = max(scene.max_depth(args.max_depth) - 2, 0)
    c.max_bounces = bounces
    c.diffuse_bounces = bounces
    c.glossy_bounces = bounces
    c.transmission_bounces = bounces
    c.volume_bounces = bounces
    c.transparent_max_bounces = max(bounces, 64)
    c.sample_clamp_direct = 0.0
    c.sample_clamp_indirect = 0.0
    c.light_sampling_threshold = 0.0
    c.caustics_reflective = True
    c.caustics_refractive = True
    c.blur_glossy = 0.0
    c.volume_step_rate = args.step_rate
    c.volume_preview_step_rate = args.step_rate
    c.volume_max_steps = 100000          # 0.1-voxel steps across a 170-voxel cloud exceed the default 1024
    motion_blur(scene, s)
    s.render.film_transparent = False
    s.render.resolution_x = int(scene.film["width"])
    s.render.resolution_y = int(scene.film["height"])
    s.render.resolution_percentage = args.percent
    s.render.use_border = False
    s.render.use_persistent_data = False
    if args.threads:
        s.render.threads_mode = "FIXED"
        s.render.threads = args.threads
    s.view_settings.view_transform = "Standard"
    s.view_settings.look = "None"
    s.view_settings.exposure = 0.0
    s.view_settings.gamma = 1.0
    s.display_settings.display_device = "sRGB"
    s.sequencer_colorspace_settings.name = "Linear"
    img = s.render.image_settings
    img.file_format = "OPEN_EXR"
    img.color_mode = "RGB"
    img.color_depth = "32"
    img.exr_codec = "ZIP"
    s.render.use_file_extension = False
    s.render.filepath = str(out)


def motion_blur(scene: bs.Scene, s):
    """[animation] as Cycles motion blur: fps (Blender's integer fps / fps_base), the frame, and
    the shutter [a, b] in frames as motion_blur_shutter = b - a with the motion position
    CENTER (a = -b) or START (a = 0); Cycles cannot place a shutter anywhere else (an error).
    Each camera sample gets a time in the shutter (flat shutter curve, no rolling shutter), and
    volumes with a velocity grid are advected by (time - frame) / fps x velocity x scale."""
    a = bs.animation(scene)
    fps = float(a["fps"])
    if not fps > 0:
        raise bs.SceneError(f"{scene.path}: animation.fps = {fps}: expected a positive number")
    s.render.fps = max(1, round(fps))
    s.render.fps_base = s.render.fps / fps
    frame = getattr(scene, "frame_override", None)
    frame = int(a.get("frame", 0) if frame is None else frame)
    s.frame_start = min(s.frame_start, frame)
    s.frame_end = max(s.frame_end, frame)
    s.frame_set(frame)
    open_, close = (float(x) for x in a["shutter"])
    moving = any(v.get("velocity_grid") for v in scene.volumes)
    if close - open_ <= 0 or not moving:
        s.render.use_motion_blur = False
        return
    if abs(open_ + close) < 1e-9:
        s.cycles.motion_blur_position = "CENTER"
    elif abs(open_) < 1e-12:
        s.cycles.motion_blur_position = "START"
    else:
        raise bs.SceneError(f"{scene.path}: animation.shutter = [{open_}, {close}]: Cycles 3.4 can only open the "
                            "shutter centred on the frame ([-s, s]) or at it ([0, s])")
    s.render.use_motion_blur = True
    s.render.motion_blur_shutter = close - open_
    s.cycles.rolling_shutter_type = "NONE"


def parse_args(argv=None):
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser(prog="brume2blender.py", description="Brume scene -> Blender 3.4 Cycles EXR")
    ap.add_argument("scene")
    ap.add_argument("-o", "--output", required=True)
    ap.add_argument("--spp", type=int, help="samples per pixel (default: film.spp)")
    ap.add_argument("--seed", type=int, help="Cycles seed (default: film.seed)")
    ap.add_argument("--max-depth", type=int, help="override integrator.max_depth")
    ap.add_argument("--percent", type=int, default=100, help="render at this percentage of the film size")
    ap.add_argument("--step-rate", type=float, default=0.1, help="Cycles volume step rate (default 0.1)")
    ap.add_argument("--threads", type=int, default=0, help="render threads (default: all)")
    ap.add_argument("--save-blend", help="also save the built .blend here")
    ap.add_argument("--frame", type=int, help="the frame to render (default: animation.frame)")
    ap.add_argument("--sphere-lights", choices=("mesh", "point"), default="mesh",
                    help="sphere lights as emissive UV spheres (default: opaque, seen, exact but for the "
                         "tessellation) or as Cycles point lights of that radius")
    ap.add_argument("--report", help="write the export report (settings, warnings, what Blender cannot "
                                     "express) as JSON here")
    return ap.parse_args(argv)


# What Cycles 3.4 renders differently from the scene format in every export (the scene's own
# inexpressible features are warnings, listed beside these in the report).
DECLARED_DIFFERENCES = [
    "Cycles 3.4 ray-marches heterogeneous volumes with a step of volume_step_rate x the voxel size: "
    "biased by the step (measure it by the step-rate convergence, tools/blender/README.md)",
    "volume emission is gathered by the ray marching only (Cycles 3.4 never samples lights at volume emission)",
    "a two-lobe phase is one HG closure whose g is chosen per shading point by a white-noise hash "
    "(unbiased for the mixture; Cycles does not mix two scatter closures as a mixture)",
]


def write_report(path: Path, scene: bs.Scene, args, out: Path, w: int, h: int, load_s: float, render_s: float):
    import json

    s = bpy.context.scene
    report = {
        "scene": str(scene.path), "output": str(out), "blender": bpy.app.version_string,
        "width": w, "height": h, "spp": args.spp, "seed": args.seed, "step_rate": args.step_rate,
        "bounces": s.cycles.max_bounces, "pixel_filter": [s.cycles.pixel_filter_type, s.cycles.filter_width],
        "motion_blur": ({"position": s.cycles.motion_blur_position, "shutter_frames": s.render.motion_blur_shutter,
                         "fps": s.render.fps / s.render.fps_base} if s.render.use_motion_blur else None),
        "frame": s.frame_current, "load_s": load_s, "render_s": render_s,
        "cannot_express": scene.warnings, "declared_differences": DECLARED_DIFFERENCES,
    }
    path.write_text(json.dumps(report, indent=1) + "\n")


def build(args) -> tuple:
    """Loads the scene and builds it in the current Blender file (no render): (scene, output path).
    Raises bs.SceneError."""
    scene = bs.load_scene(args.scene)
    scene.frame_override = args.frame
    scene.sphere_lights = args.sphere_lights
    if scene.film.get("aovs"):
        scene.warn(f"film.aovs {scene.film['aovs']}: not exported (the Blender image is the beauty pass only)")
    args.spp = args.spp or int(scene.film.get("spp", 64))
    args.seed = args.seed if args.seed is not None else int(scene.film.get("seed", 0))
    out = Path(args.output).resolve()
    clear_scene()
    volume_boxes = []
    for i, vol in enumerate(scene.volumes):
        add_volume(scene, vol, i, volume_boxes)
    for a in range(len(volume_boxes)):
        for b in range(a + 1, len(volume_boxes)):
            if bs.boxes_overlap(volume_boxes[a], volume_boxes[b]):
                scene.warn(f"volumes {a} and {b} overlap (Cycles sums them; Mitsuba does not)")
    for i, mesh in enumerate(scene.meshes):
        add_meshes(scene, mesh, i, volume_boxes)
    add_lights(scene)
    add_world(scene)
    add_camera(scene)
    render_settings(scene, args, out)
    return scene, out


def main() -> int:
    args = parse_args()
    try:
        t0 = time.perf_counter()
        scene, out = build(args)
        if args.save_blend:
            bpy.ops.wm.save_as_mainfile(filepath=str(Path(args.save_blend).resolve()))
        load_s = time.perf_counter() - t0
    except bs.SceneError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    t1 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    render_s = time.perf_counter() - t1
    s = bpy.context.scene
    w = s.render.resolution_x * s.render.resolution_percentage // 100
    h = s.render.resolution_y * s.render.resolution_percentage // 100
    if args.report:
        write_report(Path(args.report), scene, args, out, w, h, load_s, render_s)
    print(f"blender {bpy.app.version_string} cycles: {w}x{h}, {args.spp} spp, seed {args.seed}, "
          f"bounces {s.cycles.max_bounces}, step rate {s.cycles.volume_step_rate:g}: load {load_s:.2f} s, "
          f"render {render_s:.2f} s -> {out}")
    return 0


if __name__ == "__main__":
    code = main()
    if code:
        sys.exit(code)
