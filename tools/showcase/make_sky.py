#!/usr/bin/env python3
"""Writes scenes/assets/dusk_sky.exr, the HDRI of the showcase scene (scenes/showcase.toml):
a dusk sky of our own making, 512 x 256 linear RGB float, equirectangular in the contract's
convention (u = atan2(d.x, -d.z) / 2pi, v = acos(d.y) / pi, pixel centres at (k + 0.5) / W,
(j + 0.5) / H). A deep-blue zenith over a warm horizon band, a low sun of about 1.2 degrees
with a forward glow, and a dark ground. Deterministic: run it to regenerate the file.

  tools/.venv/bin/python tools/showcase/make_sky.py
"""
from pathlib import Path

import numpy as np
import mitsuba as mi

mi.set_variant("scalar_rgb")
W, H = 512, 256
SUN = np.array([-0.75, 0.16, -0.64])
SUN /= np.linalg.norm(SUN)
SUN_RADIUS = np.radians(0.6)
SUN_RADIANCE = np.array([9000.0, 6200.0, 3600.0])

v = (np.arange(H) + 0.5) / H
u = (np.arange(W) + 0.5) / W
uu, vv = np.meshgrid(u, v)
theta, phi = np.pi * vv, 2 * np.pi * uu
d = np.stack([np.sin(theta) * np.sin(phi), np.cos(theta), -np.sin(theta) * np.cos(phi)], axis=-1)
y = d[..., 1:2]
up = np.clip(y, 0.0, 1.0)
zenith = np.array([0.025, 0.045, 0.12])
horizon = np.array([0.55, 0.32, 0.18])
band = np.exp(-up / 0.08)
sky = zenith * (1 - band) + horizon * band
cos_sun = np.clip(d @ SUN, -1.0, 1.0)[..., None]
glow = 0.6 * np.exp((cos_sun - 1.0) / 0.02) + 0.15 * np.exp((cos_sun - 1.0) / 0.25)
sky = sky + glow * np.array([1.0, 0.6, 0.3])
ground = np.array([0.03, 0.025, 0.022]) * (1 + 2 * np.exp(y / 0.05))
img = np.where(y >= 0, sky, ground)
# The sun disc: pixels whose centre lies within the disc, at least the nearest one.
inside = cos_sun[..., 0] >= np.cos(SUN_RADIUS)
if not inside.any():
    inside.flat[np.argmax(cos_sun)] = True
img[inside] = SUN_RADIANCE
out = Path(__file__).resolve().parents[2] / "scenes" / "assets" / "dusk_sky.exr"
mi.Bitmap(np.ascontiguousarray(img.astype(np.float32))).write(str(out))
print(f"{out}: {W}x{H}, sun pixels: {int(inside.sum())}")
