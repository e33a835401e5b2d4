"""Headless check of the add-on's fluid domain export (run by tools/blender_tests.sh):

    blender -b --factory-startup --python-exit-code 1 -P fluid_check.py -- --brume BRUME [--work DIR]

Builds a Mantaflow smoke domain (a 2 m cube moved, turned 30 degrees about Z and scaled 1.5 on
Z, resolution 16 -> 11 x 11 x 16 cells, OpenVDB cache) with a smoke inflow sphere at its bottom,
bakes frames 1-3 headless (cache type Replay: stepping the frames writes Blender's cache files
cache/data/fluid_data_NNNN.vdb; a second or so), and exports frame 3. Checks:
1. the scene has one volume naming cache/data/fluid_data_0003.vdb, and nothing about the domain
   in the report;
2. its transform maps the file's voxel (0,0,0) and voxel (10,10,15) to the centres of the first
   and last cell of the domain as Cycles samples them: world = matrix_world x (corner + (i + 0.5)
   x 2 m / resolution), in the scene's axes (x, z, -y) -- computed here from the cube's known
   size, not from what the exporter reads (texture space, file voxel size);
3. its shader is the domain's Principled Volume (colour, density, anisotropy, absorption colour,
   density grid "density");
4. brume renders it (32x24, 16 spp): exit status 0, pixels that see only the constant world
   equal its radiance exactly (the image corners), the smoke darkens the image (min < 0.9 x
   world), and the darkest rows are in the image's lower half (the smoke fills the bottom of the
   domain after three frames; Z up came out as the scene's +y);
5. a UNI cache and a frame outside the cache range are reported, not exported.
Exit status 1 on the first failed check.
"""

from __future__ import annotations

import argparse
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import bpy
import numpy as np
from mathutils import Vector

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent.parent / "common"))
import brume_scene as bs  # noqa: E402
import io_scene_brume  # noqa: E402

ENV = 0.5
COLOR, DENSITY, ANISO, ABSORB = (0.8, 0.6, 0.4), 4.0, 0.3, (0.1, 0.2, 0.3)


def build(work: Path):
    shutil.rmtree(work / "cache", ignore_errors=True)   # Replay would read an old cache
    bpy.ops.wm.read_factory_settings(use_empty=True)
    s = bpy.context.scene
    s.render.resolution_x, s.render.resolution_y, s.render.resolution_percentage = 32, 24, 100
    s.cycles.samples = 16
    s.world = bpy.data.worlds.new("world")
    s.world.use_nodes = True
    bg = s.world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (ENV, ENV, ENV, 1.0)
    bg.inputs["Strength"].default_value = 1.0
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    s.collection.objects.link(cam)
    s.camera = cam
    cam.location = (0.3, -9.0, 1.5)
    cam.rotation_euler = (math.radians(90), 0, 0)
    cam.data.sensor_fit = "VERTICAL"
    cam.data.angle = math.radians(30)
    bpy.ops.mesh.primitive_cube_add(size=2, location=(0.3, -0.2, 1.5), rotation=(0, 0, math.radians(30)))
    dom = bpy.context.active_object
    dom.name = "smoke_domain"
    dom.scale = (1.0, 1.0, 1.5)
    fds = dom.modifiers.new("Fluid", "FLUID")
    fds.fluid_type = "DOMAIN"
    d = fds.domain_settings
    d.domain_type, d.resolution_max = "GAS", 16
    d.cache_directory = str(work / "cache")
    d.cache_type, d.cache_data_format = "REPLAY", "OPENVDB"
    d.cache_frame_start, d.cache_frame_end = 1, 3
    mat = bpy.data.materials.new("smoke")
    mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.remove(nt.nodes["Principled BSDF"])
    pv = nt.nodes.new("ShaderNodeVolumePrincipled")
    pv.inputs["Color"].default_value = (*COLOR, 1.0)
    pv.inputs["Density"].default_value = DENSITY
    pv.inputs["Anisotropy"].default_value = ANISO
    pv.inputs["Absorption Color"].default_value = (*ABSORB, 1.0)
    nt.links.new(pv.outputs["Volume"], nt.nodes["Material Output"].inputs["Volume"])
    dom.data.materials.append(mat)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.4, location=(0.3, -0.2, 0.5))
    flow = bpy.context.active_object
    flow.name = "inflow"
    flow.hide_render = True
    f = flow.modifiers.new("Fluid", "FLUID")
    f.fluid_type = "FLOW"
    f.flow_settings.flow_type, f.flow_settings.flow_behavior = "SMOKE", "INFLOW"
    for frame in (1, 2, 3):
        s.frame_set(frame)
    return s, dom


def scene_point(p) -> np.ndarray:
    return np.array([p[0], p[2], -p[1]])


def check(brume: Path, work: Path):
    s, dom = build(work)
    cache = work / "cache" / "data" / "fluid_data_0003.vdb"
    assert cache.is_file(), f"the headless bake wrote no {cache}"
    out = work / "fluid.toml"
    report = io_scene_brume.export_scene(s, out)
    about = [r for r in report if "smoke_domain" in r]
    assert not about, f"the domain is reported: {about}"
    sc = bs.load_scene(out)
    assert len(sc.volumes) == 1, f"{len(sc.volumes)} volumes exported"
    v = sc.volumes[0]
    assert Path(v["file"]) == cache, f"file {v['file']} is not {cache}"

    # 2. voxel centres: index i of the file -> the centre of cell i of the domain.
    ev = dom.evaluated_get(bpy.context.evaluated_depsgraph_get())
    res = np.array(ev.modifiers["Fluid"].domain_settings.domain_resolution)
    assert tuple(res) == (11, 11, 16), f"domain resolution {tuple(res)}"
    probe = bpy.data.volumes.new("probe")
    probe.filepath = str(cache)
    probe.grids.load()
    i2f = np.array(probe.grids["density"].matrix_object)
    t = bs.scene_transform(v["transform"])
    mw = np.array(dom.matrix_world)
    for i in (np.zeros(3), res - 1.0):
        got = (t @ i2f @ np.append(i, 1.0))[:3]
        local = -1.0 + (i + 0.5) * 2.0 / res
        want = scene_point((mw @ np.append(local, 1.0))[:3])
        assert np.allclose(got, want, atol=1e-5), f"voxel {i}: at {got}, the cell centre is {want}"

    # 3. the shader.
    sh = v["shader"]
    assert sh["kind"] == "principled" and sh.get("density_grid") == "density", sh
    for k, want in (("color", COLOR), ("density", DENSITY), ("anisotropy", ANISO), ("absorption_color", ABSORB)):
        assert np.allclose(sh[k], want, atol=1e-6), f"shader.{k} = {sh[k]}, not {want}"

    # 4. Brume renders it.
    exr = work / "fluid.exr"
    proc = subprocess.run([str(brume), "render", str(out), "-o", str(exr)], capture_output=True, text=True)
    assert proc.returncode == 0, f"brume render: {proc.stderr[-400:]}"
    img = bpy.data.images.load(str(exr), check_existing=False)
    w, h = img.size
    px = np.empty(w * h * img.channels, dtype=np.float32)
    img.pixels.foreach_get(px)
    px = px.reshape(h, w, img.channels)[::-1, :, :3]   # Blender's rows go bottom up
    assert (w, h) == (32, 24), (w, h)
    corners = px[[0, 0, -1, -1], [0, -1, 0, -1]]
    assert np.array_equal(corners, np.full_like(corners, ENV)), f"corners {corners.tolist()} are not the world {ENV}"
    lum = px.mean(axis=2)
    assert lum.min() < 0.9 * ENV, f"the smoke does not show: darkest pixel {lum.min()}"
    rows = lum.mean(axis=1)
    assert rows.argmin() >= h // 2, f"the darkest row is {rows.argmin()} of {h} (the smoke should fill the bottom)"
    print(f"fluid export: file {cache.name}, voxel corners on the cell centres, shader {sh}; "
          f"render min {lum.min():.4f} (world {ENV}), darkest row {rows.argmin()} of {h}")

    # 5. what is not exported is reported.
    d = dom.modifiers["Fluid"].domain_settings
    d.cache_data_format = "UNI"
    report = io_scene_brume.export_scene(s, work / "uni.toml")
    assert any(r.startswith("fluid domain smoke_domain: cache format uni") for r in report), report
    assert not bs.load_scene(work / "uni.toml").volumes
    d.cache_data_format = "OPENVDB"
    s.frame_current = 7
    report = io_scene_brume.export_scene(s, work / "late.toml")
    assert any(r.startswith("fluid domain smoke_domain: frame 7 is outside its cache") for r in report), report
    print("fluid check: PASS")


def main():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser(prog="fluid_check.py")
    ap.add_argument("--brume", required=True)
    ap.add_argument("--work")
    args = ap.parse_args(argv)
    work = Path(args.work or tempfile.mkdtemp(prefix="brume_fluid_")).resolve()
    work.mkdir(parents=True, exist_ok=True)
    check(Path(args.brume).resolve(), work)


if __name__ == "__main__":
    main()
