"""The Blender-authored smoke scene of the Cycles comparison (tools/blender/addon/smoke_vs_cycles.sh),
made with Blender's own API (not from a Brume scene), and its Cycles renders.

    blender -b --factory-startup --python-exit-code 1 -P smoke_scene.py -- build OUT.blend [--vdb FILE] [--blur SCALE [--shutter FRAMES]]
    blender -b OUT.blend --python-exit-code 1 -P smoke_scene.py -- cycles DIR --rate R --seeds S... --spp N [--threads T]

`build`: a Volume object holding the Mantaflow bake ../shared/assets/blender_smoke_dev.vdb
(27x27x40 cells of 0.0375 m, Z up) with a Principled Volume (grey smoke, density 8,
anisotropy 0.3; the node's default Density/Temperature attributes), on a Diffuse BSDF floor,
lit by a sun (Blender's default angle) and a constant world colour, seen by a 50 mm camera
(sensor fit AUTO) at 64x48, Blackman-Harris 1.5 (Cycles' default filter). Settings that would
make Cycles differ from the scene's meaning for reasons other than its ray marching are set
as a careful user would: volume precision FULL, clipping 0, space WORLD; no clamping, light
threshold 0, no denoising or adaptive sampling; every bounce type = max_bounces.

`--blur SCALE` (the motion-blurred variant, issue 14): render.use_motion_blur on, a shutter of
FRAMES (0.5) centred on the frame (motion_blur_position CENTER), and the Volume data's
velocity_grid "velocity", velocity_scale SCALE, velocity_unit SECOND (Mantaflow writes
voxels per second; Cycles and Brume both read the grid's numbers as units per second).

`cycles`: renders the .blend at step rate R for each seed into DIR/r{R}_s{seed}.exr (the layout
of tools/blender/step_bias.py), 32-bit EXR, linear.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import bpy
from mathutils import Vector

ROOT = Path(__file__).resolve().parents[3]
DEFAULT_VDB = ROOT.parent / "shared" / "assets" / "blender_smoke_dev.vdb"
BOUNCES = 8


def build(out: Path, vdb: Path, blur: float | None = None, shutter: float = 0.5):
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)   # keeps the preferences (add-ons)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    # The smoke: a Volume object of the bake, at the origin (domain-local: the plume rises along +Z).
    data = bpy.data.volumes.new("smoke")
    data.filepath = str(vdb)
    data.render.space = "WORLD"
    data.render.precision = "FULL"
    data.render.clipping = 0.0
    smoke = bpy.data.objects.new("smoke", data)
    scene.collection.objects.link(smoke)
    mat = bpy.data.materials.new("smoke")
    mat.use_nodes = True
    nodes = mat.node_tree.nodes
    for n in list(nodes):
        if n.type != "OUTPUT_MATERIAL":
            nodes.remove(n)
    out_node = next(n for n in nodes if n.type == "OUTPUT_MATERIAL")
    pv = nodes.new("ShaderNodeVolumePrincipled")
    pv.inputs["Color"].default_value = (0.8, 0.8, 0.8, 1.0)
    pv.inputs["Density"].default_value = 8.0
    pv.inputs["Anisotropy"].default_value = 0.3
    mat.node_tree.links.new(pv.outputs["Volume"], out_node.inputs["Volume"])
    data.materials.append(mat)
    # The floor: a 6 m plane at z = 0 with a Diffuse BSDF.
    bpy.ops.mesh.primitive_plane_add(size=6.0, location=(0.5, 0.5, 0.0))
    floor = bpy.context.active_object
    floor.name = "floor"
    fmat = bpy.data.materials.new("floor")
    fmat.use_nodes = True
    fn = fmat.node_tree.nodes
    for n in list(fn):
        if n.type != "OUTPUT_MATERIAL":
            fn.remove(n)
    diffuse = fn.new("ShaderNodeBsdfDiffuse")
    diffuse.inputs["Color"].default_value = (0.5, 0.45, 0.4, 1.0)
    fmat.node_tree.links.new(diffuse.outputs["BSDF"], next(n for n in fn if n.type == "OUTPUT_MATERIAL").inputs["Surface"])
    floor.data.materials.append(fmat)
    # The sun, from the upper left behind the camera.
    sun_data = bpy.data.lights.new("sun", "SUN")
    sun_data.energy = 3.0
    sun = bpy.data.objects.new("sun", sun_data)
    sun.rotation_euler = (math.radians(50.0), 0.0, math.radians(-35.0))
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("world")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.05, 0.07, 0.1, 1.0)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 1.0
    scene.world = world
    # The camera, level, looking along +Y at the plume's middle.
    cam_data = bpy.data.cameras.new("camera")
    cam_data.lens = 50.0
    cam = bpy.data.objects.new("camera", cam_data)
    cam.location = (0.5, -3.4, 0.7)
    direction = Vector((0.5, 0.5, 0.7)) - cam.location
    cam.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()
    scene.collection.objects.link(cam)
    scene.camera = cam
    r, c = scene.render, scene.cycles
    r.resolution_x, r.resolution_y, r.resolution_percentage = 64, 48, 100
    c.device = "CPU"
    c.samples = 64
    c.seed = 0
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.sample_clamp_direct = 0.0
    c.sample_clamp_indirect = 0.0
    c.light_sampling_threshold = 0.0
    for key in ("max_bounces", "diffuse_bounces", "glossy_bounces", "transmission_bounces", "volume_bounces"):
        setattr(c, key, BOUNCES)
    c.transparent_max_bounces = 64
    c.volume_step_rate = 0.1
    c.volume_max_steps = 100000
    scene.view_settings.view_transform = "Standard"
    if blur is not None:
        r.use_motion_blur = True
        r.motion_blur_shutter = shutter
        c.motion_blur_position = "CENTER"
        data.velocity_grid = "velocity"
        data.velocity_scale = blur
        data.velocity_unit = "SECOND"
    bpy.ops.wm.save_as_mainfile(filepath=str(out))
    print(f"smoke_scene: wrote {out}")


def cycles(folder: Path, rate: float, seeds: list, spp: int, threads: int):
    scene = bpy.context.scene
    c, r = scene.cycles, scene.render
    c.volume_step_rate = rate
    c.volume_preview_step_rate = rate
    c.samples = spp
    if threads:
        r.threads_mode, r.threads = "FIXED", threads
    r.use_persistent_data = False
    img = r.image_settings
    img.file_format, img.color_mode, img.color_depth, img.exr_codec = "OPEN_EXR", "RGB", "32", "ZIP"
    r.use_file_extension = False
    folder.mkdir(parents=True, exist_ok=True)
    for seed in seeds:
        out = folder / f"r{rate:g}_s{seed}.exr"
        if out.is_file():
            continue
        c.seed = seed
        tmp = out.with_suffix(".tmp.exr")
        r.filepath = str(tmp)
        t0 = time.perf_counter()
        bpy.ops.render.render(write_still=True)
        tmp.rename(out)
        print(f"smoke_scene cycles: rate {rate:g} seed {seed} {spp} spp: {time.perf_counter() - t0:.1f} s -> {out}")


def main():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build")
    b.add_argument("out")
    b.add_argument("--vdb", default=str(DEFAULT_VDB))
    b.add_argument("--blur", type=float, default=None)
    b.add_argument("--shutter", type=float, default=0.5)
    cy = sub.add_parser("cycles")
    cy.add_argument("folder")
    cy.add_argument("--rate", type=float, default=0.1)
    cy.add_argument("--seeds", type=int, nargs="+", required=True)
    cy.add_argument("--spp", type=int, required=True)
    cy.add_argument("--threads", type=int, default=0)
    args = ap.parse_args(argv)
    if args.cmd == "build":
        build(Path(args.out).resolve(), Path(args.vdb).resolve(), args.blur, args.shutter)
    else:
        cycles(Path(args.folder).resolve(), args.rate, args.seeds, args.spp, args.threads)


if __name__ == "__main__":
    main()
