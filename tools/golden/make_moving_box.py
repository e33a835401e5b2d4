#!/usr/bin/env python3
"""Writes scenes/assets/moving_box.vdb for the golden scene moving_box.toml (issue 14):
box.vdb's density grid, and a uniform velocity grid "velocity" of (0.6, 0.15, -0.2) m/s
written as Blender writes velocities: a half-float vec3s grid of class `staggered`, 0.25 m
voxels, covering [-3, 3] x [-2, 3] x [-3, 3] m (well beyond where the moving box reaches,
so that every lookup reads the uniform value). Deterministic: run it to regenerate the file.

  tools/.venv/bin/python tools/golden/make_moving_box.py
"""
from pathlib import Path

import numpy as np
import pyopenvdb as vdb

VELOCITY = (0.6, 0.15, -0.2)
root = Path(__file__).resolve().parents[2]
density = vdb.read(str(root / "scenes/assets/box.vdb"), "density")
velocity = vdb.Vec3SGrid()
velocity.name = "velocity"
velocity.gridClass = vdb.GridClass.STAGGERED
velocity.saveFloatAsHalf = True
velocity.transform = vdb.createLinearTransform(voxelSize=0.25)
lo, hi = np.array([-12, -8, -12]), np.array([12, 12, 12])
dense = np.empty(tuple(int(n) for n in (hi - lo + 1)) + (3,), dtype=np.float32)
dense[...] = VELOCITY
velocity.copyFromArray(dense, ijk=tuple(int(i) for i in lo))
out = root / "scenes/assets/moving_box.vdb"
vdb.write(str(out), grids=[density, velocity])
print(f"{out}: density {density.activeVoxelCount()} voxels, velocity {velocity.activeVoxelCount()} voxels")
