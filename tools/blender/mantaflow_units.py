"""What unit Blender's Mantaflow OpenVDB caches store velocity in (issue 14).

Bakes Blender's quick-smoke (default cube, 24 fps) at two resolutions, 14 frames each, and
fits, away from the emitter, the advection equation d(rho)/d(frame) = -k v . grad(rho)
(gradients in voxels, the staggered velocity averaged to cell centres) for k. A velocity
in voxels per second gives k = 1/24 = 0.042 at both resolutions; in metres per second it
would be 1/(24 * voxel) (0.17 and 0.33 here), in voxels per frame 1.

    nice blender -b --python tools/blender/mantaflow_units.py -- /tmp/mantaflow_units

Measured with Blender 3.4.1 (2026-12-16): k = 0.037, 0.037, 0.047 (24 cells, voxel 0.25 m)
and 0.036, 0.048, 0.069 (48 cells, voxel 0.125 m) at frames 6, 9, 12, and the plume's
velocities double with the resolution: voxels per second.
"""
import os
import sys

import bpy
import numpy as np
import pyopenvdb as vdb


def bake(out, res):
    bpy.ops.wm.read_factory_settings(use_empty=False)
    cube = bpy.data.objects["Cube"]
    bpy.context.view_layer.objects.active = cube
    cube.select_set(True)
    bpy.ops.object.quick_smoke()
    dom = [o for o in bpy.data.objects if o.name.startswith("Smoke Domain")][0]
    s = dom.modifiers["Fluid"].domain_settings
    s.resolution_max = res
    s.cache_directory = out
    s.cache_type = "ALL"
    s.cache_data_format = "OPENVDB"
    s.cache_frame_start, s.cache_frame_end = 1, 14
    bpy.context.scene.frame_end = 14
    bpy.context.view_layer.objects.active = dom
    with bpy.context.temp_override(object=dom, active_object=dom):
        bpy.ops.fluid.bake_all()


def dense(out, frame, name, n):
    g = vdb.read(os.path.join(out, "data", "fluid_data_%04d.vdb" % frame), name)
    a = np.zeros((n, n, n, 3) if name == "velocity" else (n, n, n), np.float32)
    g.copyToArray(a, ijk=(0, 0, 0))
    return a, g.transform.voxelSize()[0]


def fit(out, frame, n, floor):
    rm, _ = dense(out, frame - 1, "density", n)
    r0, voxel = dense(out, frame, "density", n)
    rp, _ = dense(out, frame + 1, "density", n)
    v, _ = dense(out, frame, "velocity", n)
    vc = v.copy()
    for a in range(3):  # staggered: component a of voxel i sits at i - 1/2 along axis a
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[a], hi[a] = slice(0, n - 1), slice(1, n)
        vc[tuple(lo) + (a,)] = 0.5 * (v[tuple(lo) + (a,)] + v[tuple(hi) + (a,)])
    grad = np.gradient(r0)
    adv = sum(vc[..., a] * grad[a] for a in range(3))
    drho = (rp - rm) / 2
    mask = r0 > 0.02
    mask[:, :, :floor] = False
    k = -(drho[mask] * adv[mask]).sum() / (adv[mask] ** 2).sum()
    return k, voxel, float(vc[..., 2][r0 > 0.05].mean())


def main():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    root = argv[0] if argv else "/tmp/mantaflow_units"
    for res, n, floor in ((24, 40, 6), (48, 72, 12)):
        out = os.path.join(root, f"res{res}")
        bake(out, res)
        for frame in (6, 9, 12):
            k, voxel, vz = fit(out, frame, n, floor)
            print(f"res {res} (voxel {voxel} m) frame {frame}: k = {k:.4f} voxels per frame per unit "
                  f"(1/24 = 0.0417), mean v_z in the smoke {vz:.3f}")


main()
