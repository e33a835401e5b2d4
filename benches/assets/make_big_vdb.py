#!/usr/bin/env python3
"""Writes the 21M-voxel blosc float VDB of issue 17's parallel-decoding and peak-memory
measurements (benches/README.md, "VDB ingestion"): one float grid "density" of
280 x 280 x 268 = 21,011,200 active voxels (41,650 leaves, the last layer of leaves half
full) of white noise uniform in [0.45, 1), 1 cm voxels, as OpenVDB writes it by default
(blosc LZ4 with byte shuffle + active-mask compaction). Noise keeps blosc from compressing
much: the file is ~77 MB against 84 MB of voxels (a smooth field would compress far more
and leave less decoding to measure). Deterministic (numpy's PCG64, seed 17): rerun it
rather than checking the file in.

  /usr/bin/python3 benches/assets/make_big_vdb.py [OUT]     # default benches/assets/big.vdb

Needs pyopenvdb (Debian: apt-get install python3-openvdb, for the system python3).
"""
import sys
from pathlib import Path

import numpy as np
import pyopenvdb as vdb

LO = 0.45
SHAPE = (280, 280, 268)

out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent / "big.vdb"
rng = np.random.default_rng(17)
values = rng.random(SHAPE, dtype=np.float32) * np.float32(1.0 - LO) + np.float32(LO)
grid = vdb.FloatGrid()
grid.name = "density"
grid.gridClass = vdb.GridClass.FOG_VOLUME
grid.transform = vdb.createLinearTransform(voxelSize=0.01)
grid.copyFromArray(values, ijk=(0, 0, 0), tolerance=0)
del values
vdb.write(str(out), grids=[grid])
print(f"{out}: {grid.activeVoxelCount()} active voxels, {grid.leafCount()} leaves, {out.stat().st_size} bytes")
