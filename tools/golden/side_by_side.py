#!/usr/bin/env python3
"""Makes docs/images/compare_cloud_sun.png (Brume | Mitsuba | Blender) and prints the
agreement figures under it in README.md:

    side_by_side.py BRUME.exr BRUME.png MITSUBA.exr BLENDER.exr OUT.png [--ref REF.exr]

BRUME.png is `brume render --preview` of BRUME.exr (exposure 0); the other two EXRs get the
same tone map (clamp to [0, 1], sRGB, 8 bits; checked against BRUME.png). Prints the mean
ratio and relMSE (eps 1e-2, as compare_exr.py) of every pair and, with --ref, of each
against the reference. Run with tools/.venv/bin/python (needs mitsuba for EXR/PNG I/O)."""
import argparse

import mitsuba as mi
import numpy as np


def rgb(path):
    return np.array(mi.Bitmap(path))[..., :3]  # R, G, B come first in all three renderers' files


def tone_map(x):
    lin = np.clip(x, 0.0, 1.0)
    s = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055)
    return np.round(s * 255).astype(np.uint8)


def rel_mse(a, b):
    return float(np.mean((a - b) ** 2 / (b * b + 1e-2)))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for name in ["brume", "brume_png", "mitsuba", "blender", "out"]:
        ap.add_argument(name)
    ap.add_argument("--ref")
    a = ap.parse_args()
    mi.set_variant("scalar_rgb")
    imgs = {"Brume": rgb(a.brume), "Mitsuba": rgb(a.mitsuba), "Blender": rgb(a.blender)}
    png = np.array(mi.Bitmap(a.brume_png))[..., :3]
    d = int(np.abs(tone_map(imgs["Brume"]).astype(int) - png.astype(int)).max())
    print(f"tone map vs brume --preview: max difference {d} (of 255)")
    names = list(imgs)
    for i in range(3):
        for j in range(i + 1, 3):
            x, y = imgs[names[i]], imgs[names[j]]
            print(f"{names[i]} / {names[j]}: mean ratio {x.mean() / y.mean():.5f}, relMSE {rel_mse(x, y):.3e}")
    if a.ref:
        ref = rgb(a.ref)
        for n, x in imgs.items():
            print(f"{n} / reference: mean ratio {x.mean() / ref.mean():.5f}, relMSE {rel_mse(x, ref):.3e}")
    gap = np.full((png.shape[0], 4, 3), 255, np.uint8)
    row = np.concatenate([png, gap, tone_map(imgs["Mitsuba"]), gap, tone_map(imgs["Blender"])], 1)
    mi.Bitmap(row).write(a.out)
    print(f"-> {a.out} ({row.shape[1]}x{row.shape[0]})")


if __name__ == "__main__":
    main()
