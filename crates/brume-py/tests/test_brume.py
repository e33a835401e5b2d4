"""The Python tier: the `brume` module against the `brume` CLI.

Bit-identity of images, the CLI's messages on bad input (raised, never a crash), Ctrl-C,
`info`, grids, `compare`, and the README's example. Run by tools/python_tests.sh.
"""

import copy
import json
import math
import os
import re
import signal
import subprocess
import sys
import tomllib

import numpy as np
import pytest

import brume
from conftest import cli_error, without_position

BAD_VDBS = ["garbage.vdb", "garbage_magic.vdb", "truncated.vdb", "wrong_type.vdb", "empty.vdb", "nan.vdb"]


def bits(a):
    """An array's float32 bit patterns (NaN-proof, -0.0-proof equality)."""
    return np.ascontiguousarray(a, dtype=np.float32).view(np.uint32)


def toml_text(scene):
    """A scene dict as TOML (json.dumps writes numbers, strings, bools and lists as TOML)."""

    def value(v):
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return json.dumps(v)

    lines = [f"{k} = {value(v)}" for k, v in scene.items() if not isinstance(v, (dict, list))]
    for k, v in scene.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines += [f"{kk} = {value(vv)}" for kk, vv in v.items()]
    for k, v in scene.items():
        if isinstance(v, list):
            for item in v:
                lines.append(f"\n[[{k}]]")
                lines += [f"{kk} = {value(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="session")
def cloud_dict(root):
    """scenes/cloud.toml as a dict, its VDB path made absolute, its film made small."""
    with open(root / "scenes" / "cloud.toml", "rb") as f:
        scene = tomllib.load(f)
    scene["volumes"][0]["file"] = str(root / "scenes" / "assets" / "cloud.vdb")
    del scene["film"]["output"]
    scene["film"].update(width=48, height=36, spp=4, seed=3)
    return scene


def exr_layers(path):
    ch = brume.read_exr(path)
    rgba = np.stack([ch[c] for c in "RGBA"], axis=-1)
    var = np.stack([ch[f"variance.{c}"] for c in "RGB"], axis=-1) if "variance.R" in ch else None
    return rgba, var


# --- images ---------------------------------------------------------------------------


def test_default_scene_is_bit_identical_to_the_cli(root, cli, tmp_path):
    """The README's default scene (fire and smoke with the principled shader, emission NEE, an
    HDRI, a floor, depth of field): the module's image and variance are the CLI's bit for bit."""
    scene_path = root / "scenes" / "showcase.toml"
    out = tmp_path / "cli.exr"
    cli("render", scene_path, "-o", out, "--spp", 1, "--seed", 7, "--threads", 2, "--variance")
    cli_rgba, cli_var = exr_layers(out)
    scene = brume.load(scene_path)
    layers = scene.render_layers(spp=1, seed=7, threads=1)
    assert layers["rgba"].shape == (180, 320, 4) and layers["rgba"].dtype == np.float32
    assert layers["variance"].shape == (180, 320, 3)
    assert np.array_equal(bits(layers["rgba"]), bits(cli_rgba))
    assert np.array_equal(bits(layers["variance"]), bits(cli_var))
    # Not a blank image: the fire glows, the sky is lit.
    assert layers["rgba"][..., :3].mean() > 0.01
    assert layers["stats"]["camera_samples"] == 320 * 180 * 1
    # render() is render_layers()'s image.
    assert np.array_equal(bits(scene.render(spp=1, seed=7)), bits(layers["rgba"]))


def test_seed_and_spp_overrides_change_the_image(root):
    scene = brume.load(root / "scenes" / "cloud.toml")
    a = scene.render(spp=1, seed=1)
    b = scene.render(spp=1, seed=2)
    assert not np.array_equal(bits(a), bits(b))


def test_dict_scene_renders_as_its_file(cloud_dict, cli, tmp_path):
    path = tmp_path / "cloud.toml"
    path.write_text(toml_text(cloud_dict))
    out = tmp_path / "cloud.exr"
    cli("render", path, "-o", out, "--variance")
    cli_rgba, cli_var = exr_layers(out)
    from_dict = brume.load(cloud_dict, path=path).render_layers()
    assert np.array_equal(bits(from_dict["rgba"]), bits(cli_rgba))
    assert np.array_equal(bits(from_dict["variance"]), bits(cli_var))
    # numpy values in the dict are taken as the numbers they hold.
    with_numpy = copy.deepcopy(cloud_dict)
    with_numpy["camera"]["position"] = np.array(with_numpy["camera"]["position"])
    with_numpy["film"]["spp"] = np.int64(with_numpy["film"]["spp"])
    assert np.array_equal(bits(brume.render(with_numpy)), bits(cli_rgba))


# --- bad input: the CLI's messages ----------------------------------------------------


def test_bad_toml_raises_the_cli_message(cli, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[film]\nwidth = 64\nheight = \n")
    expected = cli_error(cli("render", path, "-o", tmp_path / "x.exr", expect_ok=False))
    with pytest.raises(brume.BrumeError) as raised:
        brume.load(path)
    assert str(raised.value) == expected
    assert str(path) in expected and ":3:" in expected


def test_missing_scene_file_raises_the_cli_message(cli, tmp_path):
    path = tmp_path / "none.toml"
    expected = cli_error(cli("render", path, "-o", tmp_path / "x.exr", expect_ok=False))
    with pytest.raises(brume.BrumeError, match=re.escape(expected)):
        brume.load(path)


BAD_EDITS = {
    "negative width": (lambda s: s["film"].update(width=-5), "film.width"),
    "fractional spp": (lambda s: s["film"].update(spp=2.5), "film.spp"),
    "unknown key": (lambda s: s["film"].update(colour="red"), "colour"),
    "short albedo": (lambda s: s["volumes"][0].update(albedo=[0.9, 0.9]), "volumes[0].albedo"),
    "string for a number": (lambda s: s["camera"].update(fov_y="wide"), "camera.fov_y"),
    "no camera": (lambda s: s.pop("camera"), "camera"),
    "bad integrator": (lambda s: s["integrator"].update(kind="bdpt"), "integrator.kind"),
    "missing VDB": (lambda s: s["volumes"][0].update(file="nope/missing.vdb"), "missing.vdb"),
    "missing grid": (lambda s: s["volumes"][0].update(density_grid="smoke"), "smoke"),
}


@pytest.mark.parametrize("case", sorted(BAD_EDITS))
def test_bad_dict_raises_the_cli_message(case, cloud_dict, cli, tmp_path):
    edit, needle = BAD_EDITS[case]
    scene = copy.deepcopy(cloud_dict)
    edit(scene)
    path = tmp_path / "scene.toml"
    path.write_text(toml_text(scene))
    expected = cli_error(cli("render", path, "-o", tmp_path / "x.exr", expect_ok=False))
    assert needle in expected
    # The file through the module: the CLI's message exactly.
    with pytest.raises(brume.BrumeError) as from_file:
        brume.load(path)
    assert str(from_file.value) == expected
    # The dict standing for that file: the same message, less the line and column.
    with pytest.raises(brume.BrumeError) as from_dict:
        brume.load(scene, path=path)
    assert str(from_dict.value) == without_position(expected)


@pytest.mark.parametrize("name", BAD_VDBS)
def test_broken_vdb_in_a_scene_behaves_as_in_the_cli(name, cloud_dict, shared, cli, tmp_path):
    scene = copy.deepcopy(cloud_dict)
    scene["volumes"][0]["file"] = str(shared / "assets" / "bad" / name)
    scene["film"].update(width=16, height=12, spp=1)
    path = tmp_path / "scene.toml"
    path.write_text(toml_text(scene))
    out = tmp_path / "x.exr"
    proc = cli("render", path, "-o", out, "--variance", expect_ok=False)
    if proc.returncode != 0:
        expected = cli_error(proc)
        with pytest.raises(brume.BrumeError) as raised:
            brume.load(scene, path=path)
        assert str(raised.value) == expected
    else:
        # Rendered by the CLI (e.g. an empty grid, with a warning): the module too, the same.
        rgba, var = exr_layers(out)
        with pytest.warns(UserWarning) if "warning" in proc.stderr else _nothing():
            layers = brume.load(scene, path=path).render_layers()
        assert np.array_equal(bits(layers["rgba"]), bits(rgba))
        assert np.array_equal(bits(layers["variance"]), bits(var))


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_values_toml_cannot_hold_are_refused(tmp_path):
    with pytest.raises(TypeError):
        brume.load(42)
    with pytest.raises(brume.BrumeError, match=r"`film.width`: a set cannot be written"):
        brume.load({"film": {"width": {1, 2}}}, path=tmp_path / "s.toml")
    with pytest.raises(brume.BrumeError, match=r"`film.width`: the integer .* does not fit in 64 bits"):
        brume.load({"film": {"width": 2**70}}, path=tmp_path / "s.toml")
    with pytest.raises(brume.BrumeError, match=r"a key must be a string"):
        brume.load({1: 2})


def test_bad_render_arguments(root):
    scene = brume.load(root / "scenes" / "cloud.toml")
    with pytest.raises(ValueError, match="spp must be at least 1"):
        scene.render(spp=0)
    with pytest.raises(ValueError, match="threads must be at least 1"):
        scene.render(spp=1, threads=0)
    with pytest.raises(OverflowError):
        scene.render(spp=-1)


# --- Ctrl-C and progress --------------------------------------------------------------

CTRL_C_SCRIPT = r"""
import sys, brume
scene = brume.load(sys.argv[1])
last = [0, 0]
def progress(done, total):
    if last[1] == 0:
        print("rendering", flush=True)
    last[:] = [done, total]
try:
    scene.render(spp=1 << 12, threads=2, progress=progress)
except KeyboardInterrupt:
    print(f"interrupted after {last[0]} of {last[1]} samples", flush=True)
    sys.exit(0)
print("finished", flush=True)
"""


def test_ctrl_c_during_a_render_raises_keyboard_interrupt(root):
    """A real SIGINT, as a terminal's Ctrl-C, to a Python process in a render."""
    proc = subprocess.Popen(
        [sys.executable, "-c", CTRL_C_SCRIPT, str(root / "scenes" / "cloud.toml")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout.readline().strip() == "rendering"
        proc.send_signal(signal.SIGINT)
        # The render stops between 8x8 tiles (4096 spp: 262,144 samples a tile); one that
        # ignored the signal would run for an hour: this bounds the test, it times nothing.
        out, err = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    m = re.fullmatch(r"interrupted after (\d+) of (\d+) samples\n", out)
    assert m, out + err
    assert int(m.group(2)) == 320 * 240 * (1 << 12) and int(m.group(1)) < int(m.group(2))


def test_an_exception_in_progress_stops_the_render(root):
    scene = brume.load(root / "scenes" / "cloud.toml")
    calls = []

    def progress(done, total):
        calls.append((done, total))
        raise RuntimeError("stop here")

    with pytest.raises(RuntimeError, match="stop here"):
        scene.render(spp=1 << 12, progress=progress)
    assert len(calls) == 1 and calls[0][0] < calls[0][1]
    # The scene is still usable.
    assert scene.render(spp=1, seed=0).shape == (240, 320, 4)


# --- VDB files ------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["cloud.vdb", "box.vdb", "fire.vdb"] + [f"bad/{n}" for n in BAD_VDBS])
def test_info_is_the_cli_report(name, shared, cli):
    path = str(shared / "assets" / name)
    proc = cli("info", "--json", path, expect_ok=False)
    if proc.returncode == 0:
        assert brume.info(path) == json.loads(proc.stdout)
    else:
        with pytest.raises(brume.BrumeError) as raised:
            brume.info(path)
        assert str(raised.value) == cli_error(proc)


def test_grid_dense_sparse_and_iterator_agree(shared):
    path = shared / "assets" / "cloud.vdb"
    report = brume.info(path)["grids"][0]
    grid = brume.read_grid(path, "density")
    assert (grid.name, grid.value_type, grid.grid_class) == ("density", "float", report["class"])
    assert grid.active_voxels == report["active_voxels"]
    assert [list(c) for c in grid.index_bbox] == report["index_bbox"]
    assert [list(r) for r in grid.index_to_world] == report["index_to_world"]
    ijk, values = grid.sparse()
    assert ijk.dtype == np.int32 and values.dtype == np.float32 and ijk.shape == (len(values), 3)
    if report["tile_count"] == 0:
        assert len(values) == report["active_voxels"]
    lo = np.array(grid.index_bbox[0])
    dense = grid.dense()
    assert dense.shape == tuple(np.array(grid.index_bbox[1]) - lo + 1)
    at = ijk - lo
    assert np.array_equal(bits(dense[at[:, 0], at[:, 1], at[:, 2]]), bits(values))
    # Outside the active voxels: the background (inactive voxels of a fog volume).
    box = grid.dense(((lo[0] - 2, lo[1], lo[2]), (lo[0] - 1, lo[1] + 1, lo[2] + 1)))
    assert box.shape == (2, 2, 2) and np.all(box == grid.background)
    first = [item for _, item in zip(range(1000), grid)]
    assert [tuple(p) for p, _ in first] == [tuple(p) for p in ijk[:1000].tolist()]
    assert np.array_equal(bits([v for _, v in first]), bits(values[:1000]))


def test_vec3_grid_and_refusals(shared):
    grid = brume.read_grid(shared / "assets" / "bad" / "wrong_type.vdb", "density")
    assert grid.value_type == "vec3"
    dense = grid.dense()
    assert dense.shape[-1] == 3
    assert np.allclose(dense.reshape(-1, 3), [0.5, 0.25, 1.0])
    # A box too large is refused before anything is allocated.
    with pytest.raises(brume.BrumeError, match="max_bytes"):
        grid.dense(((-(2**30),) * 3, (2**30,) * 3))
    with pytest.raises(ValueError, match="lower bound"):
        grid.dense(((1, 0, 0), (0, 0, 0)))
    with pytest.raises(brume.BrumeError, match="smoke"):
        brume.read_grid(shared / "assets" / "cloud.vdb", "smoke")
    with pytest.raises(brume.BrumeError, match="garbage.vdb"):
        brume.read_grid(shared / "assets" / "bad" / "garbage.vdb", "density")


# --- compare --------------------------------------------------------------------------


def _nan_to_none(value):
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {k: _nan_to_none(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_nan_to_none(v) for v in value]
    return value


def test_compare_returns_the_cli_statistics(cloud_dict, cli, tmp_path):
    path = tmp_path / "cloud.toml"
    path.write_text(toml_text(cloud_dict))
    a, b = tmp_path / "a.exr", tmp_path / "b.exr"
    cli("render", path, "-o", a, "--seed", 1, "--variance")
    cli("render", path, "-o", b, "--seed", 2, "--variance")
    expected = json.loads(cli("compare", a, b, "--var", b, "--json").stdout)
    got = brume.compare(str(a), str(b), var=str(b))
    assert _nan_to_none(got) == expected
    assert expected["z_test"]["n"] > 0 and expected["test_variance"] == "channels"
    # Arrays: the same statistics (the names aside).
    ra, va = exr_layers(a)
    rb, vb = exr_layers(b)
    from_arrays = brume.compare(ra, rb, var=vb, test_var=va)
    assert from_arrays["test"] == "<array>" and from_arrays["test_variance"] == "file"
    with_file_var = json.loads(cli("compare", a, b, "--var", b, "--test-var", a, "--json").stdout)
    for key in ("test", "reference", "test_variance"):
        del from_arrays[key], with_file_var[key]
    assert _nan_to_none(from_arrays) == with_file_var
    # No variance: metrics only, as the CLI.
    plain = json.loads(cli("compare", a, b, "--test-noise-free", "--json").stdout)
    assert _nan_to_none(brume.compare(a, b, test_noise_free=True)) == plain


def test_compare_refuses_as_the_cli(cloud_dict, cli, tmp_path):
    path = tmp_path / "cloud.toml"
    path.write_text(toml_text(cloud_dict))
    a = tmp_path / "a.exr"
    cli("render", path, "-o", a)
    small = copy.deepcopy(cloud_dict)
    small["film"].update(width=8, height=6)
    path.write_text(toml_text(small))
    b = tmp_path / "b.exr"
    cli("render", path, "-o", b)
    expected = cli_error(cli("compare", a, b, expect_ok=False))
    with pytest.raises(brume.BrumeError) as raised:
        brume.compare(a, b)
    assert str(raised.value) == expected
    missing = tmp_path / "none.exr"
    expected = cli_error(cli("compare", a, missing, expect_ok=False))
    with pytest.raises(brume.BrumeError) as raised:
        brume.compare(a, missing)
    assert str(raised.value) == expected


def test_write_exr_reads_back_bit_for_bit(tmp_path):
    rng = np.random.default_rng(0)
    rgba = rng.random((5, 7, 4), dtype=np.float32)
    var = rng.random((5, 7, 3), dtype=np.float32)
    brume.write_exr(tmp_path / "x.exr", rgba, var)
    back_rgba, back_var = exr_layers(tmp_path / "x.exr")
    assert np.array_equal(bits(back_rgba), bits(rgba)) and np.array_equal(bits(back_var), bits(var))
    with pytest.raises(ValueError, match=r"shape \(height, width, 4\)"):
        brume.write_exr(tmp_path / "y.exr", rgba[..., :3])


# --- the README's example -------------------------------------------------------------


def test_readme_example_runs(root, tmp_path):
    """The README's Python example, verbatim, in a folder holding the repo's scenes/."""
    text = (root / "README.md").read_text()
    section = text[text.index("## Python") :]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    (tmp_path / "scenes").symlink_to(root / "scenes")
    subprocess.run([sys.executable, "-c", code], cwd=tmp_path, check=True, timeout=600)
    image = np.load(tmp_path / "showcase.npy")
    assert image.shape == (180, 320, 4) and image.dtype == np.float32
    assert np.isfinite(image).all() and image[..., :3].mean() > 0.01 and image[..., :3].std() > 0.01
    rgba, _ = exr_layers(tmp_path / "showcase_py.exr")
    assert np.array_equal(bits(rgba), bits(image))
