"""Headless checks of the installed add-on's operators (run by tools/blender/addon/check_operators.sh,
which installs the add-on into a throw-away BLENDER_USER_SCRIPTS first):

    blender -b --factory-startup --python-exit-code 1 -P operator_checks.py -- --brume BRUME [--work DIR]

1. render: "Render with Brume" (bpy.ops.render.brume) on the smoke scene of smoke_scene.py at
   32x24, 4 spp, with the brume path from the add-on preferences: the image "Brume render" is
   loaded at 32x24, its pixels are finite, not constant and not black, and they equal bit for
   bit the EXR that the same brume binary renders from the scene file the operator exported.
   Then without the preference, brume found on PATH: the same image. A preference naming a
   missing file: the operator is cancelled with an error naming it (no exception).
2. report: a scene holding what the export cannot express (an area light, a uni-cached fluid domain, a
   text object, a Glossy BSDF, a texture on the floor's colour, lens shift, a world volume, a
   linked Principled Volume input, a modifier on the Volume object, sample clamping, a volume
   bounce limit, a collection instance, a mesh without faces, a particle system, ray
   visibility off, object motion blur): each is named in the report and in the file's
   `# cannot express:` header, the file still loads, and every object of the scene is either
   exported or named in the report (nothing dropped silently).
Exit status 1 on the first failed check (the assertion says which).
"""

from __future__ import annotations

import argparse
import os
import runpy
import sys
import tempfile
from pathlib import Path

import bpy
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent / "common"))
import brume_scene as bs  # noqa: E402

SMOKE = runpy.run_path(str(HERE / "smoke_scene.py"), run_name="smoke_scene_module")


def addon():
    import io_scene_brume
    return io_scene_brume


def small_smoke(work: Path):
    SMOKE["build"](work / "smoke.blend", SMOKE["DEFAULT_VDB"])
    s = bpy.context.scene
    s.render.resolution_x, s.render.resolution_y = 32, 24
    s.cycles.samples = 4


def pixels(img) -> np.ndarray:
    w, h = img.size
    a = np.empty(w * h * img.channels, dtype=np.float32)
    img.pixels.foreach_get(a)
    return a.reshape(h, w, img.channels)


def check_render(brume: Path, work: Path):
    small_smoke(work)
    prefs = bpy.context.preferences.addons["io_scene_brume"].preferences
    prefs.brume_path = str(brume)
    res = bpy.ops.render.brume()
    assert res == {"FINISHED"}, f"render.brume returned {res}"
    img = bpy.data.images["Brume render"]
    assert tuple(img.size) == (32, 24), f"image size {tuple(img.size)}, expected (32, 24)"
    px = pixels(img)
    rgb = px[..., :3]
    assert np.isfinite(px).all(), "non-finite pixels"
    assert rgb.mean() > 1e-3 and rgb.std() > 1e-3, f"trivial image: mean {rgb.mean()}, std {rgb.std()}"
    assert (px[..., 3] >= 0).all() and (px[..., 3] <= 1).all() and px[..., 3].max() == 1.0, "alpha outside [0, 1] or no floor"
    # The same scene file through the same binary, directly.
    scene_path = Path(img["brume_scene"])
    direct = work / "direct.exr"
    import subprocess
    subprocess.run([str(brume), "render", str(scene_path), "-o", str(direct)], check=True, capture_output=True)
    ref = bpy.data.images.load(str(direct), check_existing=False)
    assert np.array_equal(pixels(ref).view(np.uint32), px.view(np.uint32)), "the loaded image is not the CLI's EXR"
    print(f"render: Brume render {img.size[0]}x{img.size[1]} loaded, mean {rgb.mean():.5f}, std {rgb.std():.5f}, "
          f"bit-identical to `brume render {scene_path.name}`")
    # PATH instead of the preference.
    prefs.brume_path = ""
    old_env = os.environ.get("PATH", ""), os.environ.pop("BRUME", None)
    bindir = work / "bin"
    bindir.mkdir(exist_ok=True)
    if not (bindir / "brume").exists():
        (bindir / "brume").symlink_to(brume)
    os.environ["PATH"] = f"{bindir}{os.pathsep}{old_env[0]}"
    try:
        assert bpy.ops.render.brume() == {"FINISHED"}
        again = pixels(bpy.data.images["Brume render"])
        assert np.array_equal(again.view(np.uint32), px.view(np.uint32)), "brume from PATH rendered another image"
    finally:
        os.environ["PATH"] = old_env[0]
    print("render: brume found on PATH gives the same image")
    # A preference naming a missing binary: cancelled, with the path in the message.
    missing = work / "no-such-brume"
    prefs.brume_path = str(missing)
    try:
        res = bpy.ops.render.brume()
    except RuntimeError as e:   # bpy raises the operator's ERROR report as RuntimeError in background mode
        assert str(missing) in str(e), e
        res = {"CANCELLED"}
    assert res == {"CANCELLED"}, res
    print("render: a missing brume binary cancels the operator with its path in the error")


def check_report(work: Path):
    small_smoke(work)
    s = bpy.context.scene
    c = s.cycles
    c.sample_clamp_indirect = 10.0
    c.volume_bounces = 0
    s.render.use_motion_blur = True
    s.camera.data.shift_x = 0.1
    smoke = bpy.data.objects["smoke"]
    smoke.modifiers.new("displace", "VOLUME_DISPLACE")
    pv = next(n for n in smoke.active_material.node_tree.nodes if n.type == "PRINCIPLED_VOLUME")
    attr = smoke.active_material.node_tree.nodes.new("ShaderNodeAttribute")
    smoke.active_material.node_tree.links.new(attr.outputs["Fac"], pv.inputs["Density"])
    light = bpy.data.objects.new("panel", bpy.data.lights.new("panel", "AREA"))
    s.collection.objects.link(light)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(3, 3, 1))
    dom = bpy.context.active_object
    dom.name = "domain"
    fluid = dom.modifiers.new("fluid", "FLUID")
    fluid.fluid_type = "DOMAIN"
    fluid.domain_settings.cache_data_format = "UNI"   # (an OpenVDB cache is exported: fluid_check.py)
    bpy.ops.object.text_add(location=(-2, 2, 0))
    bpy.context.active_object.name = "label"
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.2, location=(-1, 1, 0.2))
    shiny = bpy.context.active_object
    shiny.name = "shiny"
    m = bpy.data.materials.new("chrome")
    m.use_nodes = True
    glossy = m.node_tree.nodes.new("ShaderNodeBsdfGlossy")
    out = next(n for n in m.node_tree.nodes if n.type == "OUTPUT_MATERIAL")
    m.node_tree.links.new(glossy.outputs["BSDF"], out.inputs["Surface"])
    shiny.data.materials.append(m)
    shiny.visible_shadow = False
    shiny.modifiers.new("hair", "PARTICLE_SYSTEM")
    floor = bpy.data.objects["floor"]
    fnodes = floor.active_material.node_tree
    tex = fnodes.nodes.new("ShaderNodeTexChecker")
    diffuse = next(n for n in fnodes.nodes if n.type == "BSDF_DIFFUSE")
    fnodes.links.new(tex.outputs["Color"], diffuse.inputs["Color"])
    wnodes = s.world.node_tree
    wnodes.links.new(wnodes.nodes.new("ShaderNodeVolumePrincipled").outputs["Volume"],
                     next(n for n in wnodes.nodes if n.type == "OUTPUT_WORLD").inputs["Volume"])
    coll = bpy.data.collections.new("props")
    bpy.ops.mesh.primitive_cube_add(size=0.2, location=(0, 0, -5))
    prop = bpy.context.active_object
    for col in list(prop.users_collection):
        col.objects.unlink(prop)
    coll.objects.link(prop)
    inst = bpy.data.objects.new("props_instance", None)
    inst.instance_type, inst.instance_collection = "COLLECTION", coll
    s.collection.objects.link(inst)
    points = bpy.data.meshes.new("points")
    points.from_pydata([(0, 0, 0), (1, 0, 0)], [], [])
    s.collection.objects.link(bpy.data.objects.new("points", points))

    path = work / "report.toml"
    exported: list = []
    report = addon().export_scene(s, path, exported=exported)
    text = path.read_text()
    header = [line[len("# cannot express: "):] for line in text.splitlines() if line.startswith("# cannot express: ")]
    assert header == report, "the file's header is not the report"
    expected = {
        "area light": ("light panel:", "AREA lights are not exported"),
        "fluid domain": ("fluid domain domain:", "cache format uni is not exported"),
        "text object": ("object label:", "FONT is not exported"),
        "glossy": ("mesh shiny:", "BSDF_GLOSSY in material chrome is not exported"),
        "texture": ("mesh floor:", "input 'Color' of BSDF_DIFFUSE"),
        "lens shift": ("camera:", "lens shift"),
        "world volume": ("world:", "world volume"),
        "linked density": ("volume smoke:", "input 'Density' is linked"),
        "volume modifier": ("volume smoke:", "modifier displace (VOLUME_DISPLACE)"),
        "clamping": ("render:", "sample clamping"),
        "bounce limits": ("render:", "volume 0"),
        "instance": ("object props_instance:", "instance of collection props"),
        "no faces": ("mesh points:", "no faces"),
        "particles": ("mesh shiny:", "particle systems"),
        "visibility": ("object shiny:", "ray visibility off (visible_shadow)"),
        "motion blur": ("render:", "motion blur of object"),
    }
    missing = [k for k, (who, what) in expected.items() if not any(r.startswith(who) and what in r for r in report)]
    assert not missing, f"not in the report: {missing}\nreport:\n" + "\n".join(report)
    bs.load_scene(path)
    # Nothing dropped silently: every object is exported or named in the report (the camera,
    # the instanced collection's own object, outside the scene's collection, aside).
    silent = [ob.name for ob in s.objects if ob.type != "CAMERA" and ob.name not in exported
              and not any(f" {ob.name}:" in f" {r}" or f" {ob.name} " in f" {r}" for r in report)]
    assert not silent, f"dropped without a word: {silent}"
    print(f"report: {len(report)} items, all {len(expected)} expected ones named; exported {sorted(exported)}; "
          f"every other object is in the report")


def main():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser()
    ap.add_argument("--brume", required=True)
    ap.add_argument("--work")
    args = ap.parse_args(argv)
    assert "io_scene_brume" in bpy.context.preferences.addons, "the add-on is not enabled"
    work = Path(args.work or tempfile.mkdtemp(prefix="brume_addon_"))
    work.mkdir(parents=True, exist_ok=True)
    check_render(Path(args.brume).resolve(), work)
    check_report(work)
    print("operator checks: PASS")


if __name__ == "__main__":
    main()
