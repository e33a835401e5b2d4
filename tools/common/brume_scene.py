"""Reading Brume scene files for the comparison tools (Mitsuba 3 and Blender exporters).

Shared by tools/mitsuba/brume2mitsuba.py and tools/blender/brume2blender.py: the scene file
(TOML or JSON, docs: /work/shared/SCENE_FORMAT.md), the scene transform, VDB validation
(through `brume info --json` when the binary is built) and a minimal glTF 2.0 reader (.gltf
with external or data-URI buffers, and .glb) that returns triangle meshes as numpy arrays.

Only numpy and the standard library are needed here, so Blender's Python can import it too.
"""

from __future__ import annotations

import base64
import hashlib
import json
import math
import os
import shutil
import struct
import subprocess
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]


class SceneError(Exception):
    """A scene, VDB or glTF file the tools refuse, with the file and the reason."""


# ----------------------------------------------------------------------------- scene file


@dataclass
class Scene:
    path: Path
    data: dict
    warnings: list = field(default_factory=list)

    @property
    def folder(self) -> Path:
        return self.path.parent

    def resolve(self, rel: str) -> Path:
        """Scene paths are relative to the scene file's folder."""
        return (self.folder / rel).resolve()

    def warn(self, msg: str) -> None:
        self.warnings.append(msg)
        print(f"warning: {msg}", flush=True)

    # Table accessors with the scene format's defaults.
    @property
    def film(self) -> dict:
        return self.data["film"]

    @property
    def camera(self) -> dict:
        return self.data["camera"]

    @property
    def integrator(self) -> dict:
        return self.data.get("integrator", {})

    @property
    def environment(self):
        env = self.data.get("environment")
        return None if env is None else env.get("radiance")

    @property
    def environment_map(self):
        """v2: the [environment] map table as (path, scale, rotate_y), or None."""
        env = self.data.get("environment") or {}
        if "map" not in env:
            return None
        return self.resolve(env["map"]), float(env.get("scale", 1.0)), float(env.get("rotate_y", 0.0))

    @property
    def lights(self) -> list:
        return self.data.get("lights", [])

    @property
    def volumes(self) -> list:
        return self.data.get("volumes", [])

    @property
    def meshes(self) -> list:
        return self.data.get("meshes", [])

    def max_depth(self, override=None) -> int:
        if override is not None:
            return int(override)
        return int(self.integrator.get("max_depth", 64))

    def input_files(self) -> list:
        """The scene file and every file it names, for sha256 records."""
        files = [self.path]
        for v in self.volumes:
            files.append(self.resolve(v["file"]))
        if self.environment_map is not None:
            files.append(self.environment_map[0])
        for m in self.meshes:
            p = self.resolve(m["file"])
            files.append(p)
            if p.suffix.lower() == ".gltf":
                try:
                    doc = json.loads(p.read_text())
                    for b in doc.get("buffers", []):
                        uri = b.get("uri", "")
                        if uri and not uri.startswith("data:"):
                            files.append((p.parent / uri).resolve())
                except (OSError, ValueError):
                    pass
        return files

    def sha256_map(self) -> dict:
        out = {}
        for f in self.input_files():
            key = f.name if f == self.path else os.path.relpath(f, self.folder)
            out[key] = sha256(f)
        return out


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def load_scene(path) -> Scene:
    path = Path(path).resolve()
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise SceneError(f"{path}: cannot read the scene file: {e}") from e
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(raw)
        else:
            data = tomllib.loads(raw.decode("utf-8"))
    except (ValueError, tomllib.TOMLDecodeError) as e:
        raise SceneError(f"{path}: not a valid scene file: {e}") from e
    for key in ("film", "camera"):
        if key not in data:
            raise SceneError(f"{path}: missing table [{key}]")
    for key in ("width", "height"):
        if key not in data["film"]:
            raise SceneError(f"{path}: missing key film.{key}")
    cam = data["camera"]
    required = [] if cam.get("transform") is not None else ["position", "look_at"]
    required.append("height" if cam.get("kind") == "orthographic" else "fov_y")
    if float(cam.get("aperture_radius", 0.0)) > 0:
        required.append("focus_distance")
    for key in required:
        if key not in cam:
            raise SceneError(f"{path}: missing key camera.{key}")
    scene = Scene(path, data)
    kind = scene.integrator.get("kind", "volpath")
    if kind != "volpath":
        scene.warn(f"integrator.kind = '{kind}': the reference renderers use their own "
                   "unbiased path tracer (volpath); compare a raymarch image with care")
    return scene


# ----------------------------------------------------------------------------- phase functions


def cloud_fit(d: float) -> tuple:
    """Jendersie & d'Eon (2023) supplemental Eqs. 7-22: (g_HG, g_D, alpha, w_D) for droplets of
    diameter d micrometres, 0 < d <= 50 (the renderer's `phase = { kind = "cloud" }`)."""
    if d <= 0.1:
        return 13.8 * d * d, 1.1456 * d * math.sin(9.29044 * d), 250.0, 0.252977 - 312.983 * d ** 4.3
    if d < 1.5:
        ln = math.log(d)
        inner = (ln - 0.238604) * (ln + 1.00667) / (0.507522 - 0.15677 * ln)
        return (0.862 - 0.143 * ln * ln, 0.379685 * math.cos(1.19692 * math.cos(inner) + 1.37932 * ln + 0.0625835) + 0.344213,
                250.0, 0.146209 * math.cos(3.38707 * ln + 2.11193) + 0.316072 + 0.0778917 * ln)
    if d < 5.0:
        ln = math.log(d)
        lnln = math.log(ln)
        return (0.0604931 * lnln + 0.940256, 0.500411 - 0.081287 / (-2.0 * ln + math.tan(ln) + 1.27551),
                7.30354 * ln + 6.31675, 0.026914 * (ln - math.cos(5.68947 * (lnln - 0.0292149))) + 0.376475)
    return (math.exp(-0.0990567 / (d - 1.67154)), math.exp(-2.20679 / (d + 3.91029) - 0.428934),
            math.exp(3.62489 - 8.29288 / (d + 5.52825)), math.exp(-0.599085 / (d - 0.641583) - 0.665888))


def draine_mean_cosine(g: float, alpha: float) -> float:
    """<cos theta> of Draine's phase function (Draine 2003, Eq. 5)."""
    return g * (1.0 + alpha * (3.0 + 2.0 * g * g) / 5.0) / (1.0 + alpha * (1.0 + 2.0 * g * g) / 3.0)


def phase_lobes(vol: dict, warn, tool: str) -> list:
    """A volume's phase function as Henyey-Greenstein lobes [(weight, g), ...], weights summing
    to 1: `anisotropy` (v1) or `phase = { kind = "hg" | "two_lobe" }` exactly. `draine` and
    `cloud` have no HG-mixture equivalent: they are replaced by one HG lobe of the same mean
    cosine, with a warning through `warn` (the image is then no reference for that phase)."""
    phase = vol.get("phase")
    if phase is None:
        return [(1.0, float(vol.get("anisotropy", 0.0)))]
    kind = phase.get("kind")
    if kind == "hg":
        return [(1.0, float(phase["g"]))]
    if kind == "two_lobe":
        w = float(phase["weight"])
        return [(w, float(phase["g1"])), (1.0 - w, float(phase["g2"]))]
    if kind == "draine":
        g = draine_mean_cosine(float(phase["g"]), float(phase["alpha"]))
    elif kind == "cloud":
        g_hg, g_d, alpha, w_d = cloud_fit(float(phase["diameter"]))
        g = (1.0 - w_d) * g_hg + w_d * draine_mean_cosine(g_d, alpha)
    else:
        raise SceneError(f"phase kind '{kind}': expected hg, two_lobe, draine or cloud")
    warn(f"phase kind '{kind}' has no {tool} equivalent: exported as one Henyey-Greenstein lobe "
         f"with the same mean cosine g = {g:.6f} (not a reference for this phase function)")
    return [(1.0, g)]


# ----------------------------------------------------------------------------- transforms


def translate(t) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = t
    return m


def scale(s) -> np.ndarray:
    s = np.broadcast_to(np.asarray(s, dtype=float), (3,))
    return np.diag([s[0], s[1], s[2], 1.0])


def rotate_y(degrees: float) -> np.ndarray:
    a = math.radians(degrees)
    c, s = math.cos(a), math.sin(a)
    m = np.eye(4)
    m[0, 0], m[0, 2], m[2, 0], m[2, 2] = c, s, -s, c
    return m


def rotate_x(degrees: float) -> np.ndarray:
    a = math.radians(degrees)
    c, s = math.cos(a), math.sin(a)
    m = np.eye(4)
    m[1, 1], m[1, 2], m[2, 1], m[2, 2] = c, -s, s, c
    return m


def rotate_z(degrees: float) -> np.ndarray:
    a = math.radians(degrees)
    c, s = math.cos(a), math.sin(a)
    m = np.eye(4)
    m[0, 0], m[0, 1], m[1, 0], m[1, 1] = c, -s, s, c
    return m


def scene_transform(t) -> np.ndarray:
    """`transform = {translate, rotate | rotate_y, scale}` (scale first, then rotate X, Y, Z about
    the world axes, then translate) or `{matrix}` (row-major 4x4, column vectors), as
    docs/scene-format.md says. The renderer validates; this only refuses what it can't read."""
    t = t or {}
    if "matrix" in t:
        m = np.asarray(t["matrix"], dtype=float)
        if m.shape != (16,):
            raise SceneError(f"transform.matrix: expected 16 numbers, got {m.size}")
        return m.reshape(4, 4)
    if "rotate" in t:
        rx, ry, rz = (float(a) for a in t["rotate"])
        rot = rotate_z(rz) @ rotate_y(ry) @ rotate_x(rx)
    else:
        rot = rotate_y(t.get("rotate_y", 0.0))
    return translate(t.get("translate", [0.0, 0.0, 0.0])) @ rot @ scale(t.get("scale", 1.0))


def camera_frame(cam: dict):
    """World-space (position, look_at, up) of `[camera]`: with a `transform` the look-at keys
    are in the rig's space (default: at the origin, looking down -Z, +Y up) and the rig is moved
    by the (rigid) transform."""
    t = cam.get("transform")
    pos = np.asarray(cam.get("position", [0.0, 0.0, 0.0]), dtype=float)
    look = np.asarray(cam.get("look_at", [0.0, 0.0, -1.0]), dtype=float)
    up = np.asarray(cam.get("up", [0.0, 1.0, 0.0]), dtype=float)
    if t is not None:
        m = scene_transform(t)
        pos = (m @ np.r_[pos, 1.0])[:3]
        look = (m @ np.r_[look, 1.0])[:3]
        up = m[:3, :3] @ up
    return pos, look, up


def transform_box(m: np.ndarray, lo, hi):
    """World AABB of the box [lo, hi] under the affine matrix m."""
    corners = np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    w = (m @ corners.T).T[:, :3]
    return w.min(0), w.max(0)


def boxes_overlap(a, b) -> bool:
    return bool(np.all(a[0] < b[1]) and np.all(b[0] < a[1]))


# ----------------------------------------------------------------------------- VDB files


def brume_binary():
    for p in (REPO / "target/release/brume", REPO / "target/debug/brume"):
        if p.is_file() and os.access(p, os.X_OK):
            return p
    found = shutil.which("brume")
    return Path(found) if found else None


def validate_vdb(path: Path, scene: Scene | None = None) -> dict | None:
    """Checks a VDB file before any renderer reads it (Blender 3.4 aborts on bad files).

    With the brume binary (target/release/brume, else target/debug/brume, else PATH) this
    runs `brume info --json FILE` and raises SceneError with brume's message when it rejects
    the file; it returns brume's report. Without the binary it checks the file header only
    (magic number, version, grid descriptors) and says so.
    """
    exe = brume_binary()
    if exe is not None:
        proc = subprocess.run([str(exe), "info", "--json", str(path)], capture_output=True, text=True)
        if proc.returncode != 0:
            msg = (proc.stderr or proc.stdout).strip()
            raise SceneError(f"{path}: rejected by `brume info` ({exe}): {msg}")
        try:
            report = json.loads(proc.stdout)
        except ValueError:
            raise SceneError(f"{path}: `brume info --json` printed no JSON: {proc.stdout[:200]!r}")
        print(f"note: {path.name} validated by {exe}", flush=True)
        return report
    note = ("the brume binary is not built (cargo build --release -p brume-cli): "
            f"{path.name} checked by its header only")
    if scene is not None:
        scene.warn(note)
    else:
        print(f"warning: {note}")
    check_vdb_header(path)
    return None


def check_vdb_header(path: Path) -> None:
    """The OpenVDB file header and grid descriptors, without decoding any tree."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise SceneError(f"{path}: cannot read: {e}") from e
    if len(data) < 8 or struct.unpack_from("<q", data, 0)[0] != 0x56444220:
        raise SceneError(f"{path}: not a VDB file (bad magic number)")
    pos = 8
    try:
        (version,) = struct.unpack_from("<I", data, pos)
        pos += 4
        if version < 213 or version > 230:
            raise SceneError(f"{path}: unsupported VDB file version {version}")
        pos += 8  # library major, minor
        pos += 1  # has grid offsets
        pos += 36  # uuid, as ASCII
        (n_meta,) = struct.unpack_from("<I", data, pos)
        pos += 4
        for _ in range(n_meta):
            for _ in range(2):
                (n,) = struct.unpack_from("<I", data, pos)
                pos += 4 + n
            (n,) = struct.unpack_from("<I", data, pos)
            pos += 4 + n
        (n_grids,) = struct.unpack_from("<I", data, pos)
        pos += 4
        if n_grids == 0 or n_grids > 10000:
            raise SceneError(f"{path}: implausible grid count {n_grids}")
        for _ in range(n_grids):
            (n,) = struct.unpack_from("<I", data, pos)
            pos += 4
            name = data[pos:pos + n].decode("utf-8", "replace")
            pos += n
            (n,) = struct.unpack_from("<I", data, pos)
            pos += 4
            gtype = data[pos:pos + n].decode("utf-8", "replace")
            pos += n
            if not gtype.startswith(("Tree_float_5_4_3", "Tree_double_5_4_3", "Tree_int32_5_4_3",
                                     "Tree_vec3s_5_4_3", "Tree_vec3d_5_4_3", "Tree_bool_5_4_3",
                                     "Tree_int64_5_4_3", "Tree_vec3i_5_4_3", "Tree_mask_5_4_3")):
                raise SceneError(f"{path}: grid '{name}' has unknown type {gtype}")
            (n,) = struct.unpack_from("<I", data, pos)
            pos += 4 + n  # instance parent
            grid_pos, block_pos, end_pos = struct.unpack_from("<qqq", data, pos)
            pos += 24
            if not (0 < grid_pos <= block_pos <= end_pos <= len(data)):
                raise SceneError(f"{path}: grid '{name}' extends past the end of the file "
                                 f"(ends at byte {end_pos}, file has {len(data)}): truncated?")
            pos = end_pos
    except struct.error as e:
        raise SceneError(f"{path}: truncated VDB header") from e


def density_grid_name(vol: dict, report: dict | None) -> str | None:
    """The grid to read: `density_grid`, else "density", else the file's only float grid."""
    if "density_grid" in vol:
        return vol["density_grid"]
    if report is None:
        return "density"
    names = [g["name"] for g in report.get("grids", [])]
    if "density" in names:
        return "density"
    floats = [g["name"] for g in report.get("grids", []) if g.get("value_type") == "float"]
    if len(floats) == 1:
        return floats[0]
    raise SceneError(f"{vol['file']}: no grid named 'density' and {len(floats)} float grids; "
                     "set density_grid")


# ----------------------------------------------------------------------------- glTF


@dataclass
class Primitive:
    name: str
    positions: np.ndarray      # (n, 3) float64, in the glTF file's own space (node transform NOT applied)
    normals: np.ndarray | None  # (n, 3) or None
    indices: np.ndarray        # (m, 3) int64 triangles
    node_matrix: np.ndarray    # 4x4: the node's world matrix inside the file
    base_color: tuple          # linear RGB albedo
    emission: tuple            # emitted radiance, RGB (emissiveFactor x strength)
    double_sided: bool
    textured: bool


_COMPONENT = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_KNOWN_EXT = {"KHR_materials_emissive_strength", "KHR_lights_punctual", "KHR_texture_transform",
              "KHR_materials_ior", "KHR_materials_specular"}


def _load_gltf_doc(path: Path):
    data = path.read_bytes()
    bin_chunk = None
    if data[:4] == b"glTF":
        version, length = struct.unpack_from("<II", data, 4)
        if version != 2:
            raise SceneError(f"{path}: glTF binary version {version}, expected 2")
        pos = 12
        doc = None
        while pos + 8 <= min(length, len(data)):
            clen, ctype = struct.unpack_from("<II", data, pos)
            chunk = data[pos + 8:pos + 8 + clen]
            if ctype == 0x4E4F534A:
                doc = json.loads(chunk)
            elif ctype == 0x004E4942:
                bin_chunk = chunk
            pos += 8 + clen
        if doc is None:
            raise SceneError(f"{path}: .glb without a JSON chunk")
    else:
        try:
            doc = json.loads(data)
        except ValueError as e:
            raise SceneError(f"{path}: neither glTF JSON nor .glb: {e}") from e
    return doc, bin_chunk


def _node_local(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.array(node["matrix"], dtype=float).reshape(4, 4).T  # column-major
    t = translate(node.get("translation", [0, 0, 0]))
    x, y, z, w = node.get("rotation", [0, 0, 0, 1])
    r = np.eye(4)
    r[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    return t @ r @ scale(node.get("scale", [1, 1, 1]))


def read_gltf(path: Path, warn=print) -> list:
    """Every triangle primitive of the default scene, with node transforms and materials."""
    doc, bin_chunk = _load_gltf_doc(path)
    unknown = [e for e in doc.get("extensionsRequired", []) if e not in _KNOWN_EXT]
    if unknown:
        raise SceneError(f"{path}: required glTF extensions not supported: {', '.join(unknown)}")

    buffers = []
    for i, b in enumerate(doc.get("buffers", [])):
        uri = b.get("uri")
        if uri is None:
            if bin_chunk is None:
                raise SceneError(f"{path}: buffer {i} has no uri and there is no GLB binary chunk")
            buffers.append(bin_chunk)
        elif uri.startswith("data:"):
            buffers.append(base64.b64decode(uri.split(",", 1)[1]))
        else:
            try:
                buffers.append((path.parent / uri).read_bytes())
            except OSError as e:
                raise SceneError(f"{path}: buffer {i} ('{uri}'): {e}") from e

    def accessor(idx: int) -> np.ndarray:
        acc = doc["accessors"][idx]
        if "sparse" in acc:
            raise SceneError(f"{path}: accessor {idx} is sparse (not supported)")
        dtype = np.dtype(_COMPONENT[acc["componentType"]]).newbyteorder("<")
        ncomp = _NCOMP[acc["type"]]
        count = acc["count"]
        if "bufferView" not in acc:
            return np.zeros((count, ncomp), dtype=dtype)
        view = doc["bufferViews"][acc["bufferView"]]
        buf = buffers[view["buffer"]]
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        elem = dtype.itemsize * ncomp
        stride = view.get("byteStride", elem)
        need = start + stride * (count - 1) + elem if count else start
        if need > len(buf):
            raise SceneError(f"{path}: accessor {idx} reads past the end of buffer {view['buffer']}")
        raw = np.frombuffer(buf, dtype=np.uint8, count=need - start, offset=start)
        if stride == elem:
            out = raw[:count * elem].view(dtype).reshape(count, ncomp)
        else:
            rows = np.lib.stride_tricks.as_strided(raw, shape=(count, elem), strides=(stride, 1))
            out = np.ascontiguousarray(rows).view(dtype).reshape(count, ncomp)
        if acc.get("normalized") and dtype.kind in "iu":
            out = out.astype(np.float64) / np.iinfo(dtype).max
        return out

    materials = doc.get("materials", [])
    scene_idx = doc.get("scene", 0)
    scenes = doc.get("scenes", [])
    if scenes:
        roots = scenes[scene_idx].get("nodes", [])
    else:
        children = {c for n in doc.get("nodes", []) for c in n.get("children", [])}
        roots = [i for i in range(len(doc.get("nodes", []))) if i not in children]

    prims = []

    def visit(node_idx: int, parent: np.ndarray, depth: int = 0):
        if depth > 64:
            raise SceneError(f"{path}: node hierarchy deeper than 64 (a cycle?)")
        node = doc["nodes"][node_idx]
        world = parent @ _node_local(node)
        if "mesh" in node:
            mesh = doc["meshes"][node["mesh"]]
            for p_i, prim in enumerate(mesh.get("primitives", [])):
                mode = prim.get("mode", 4)
                if mode != 4:
                    warn(f"{path.name}: mesh '{mesh.get('name', node['mesh'])}' primitive {p_i} has mode {mode} "
                         "(not triangles): skipped")
                    continue
                attrs = prim["attributes"]
                pos = accessor(attrs["POSITION"]).astype(np.float64)
                nrm = accessor(attrs["NORMAL"]).astype(np.float64) if "NORMAL" in attrs else None
                if "indices" in prim:
                    idx = accessor(prim["indices"]).astype(np.int64).reshape(-1)
                else:
                    idx = np.arange(len(pos), dtype=np.int64)
                if len(idx) % 3 or (len(idx) and (idx.max() >= len(pos) or idx.min() < 0)):
                    raise SceneError(f"{path}: mesh '{mesh.get('name')}' has bad triangle indices")
                mat = materials[prim["material"]] if "material" in prim else {}
                pbr = mat.get("pbrMetallicRoughness", {})
                bc = tuple(float(c) for c in pbr.get("baseColorFactor", [1, 1, 1, 1])[:3])
                strength = mat.get("extensions", {}).get("KHR_materials_emissive_strength", {}).get("emissiveStrength", 1.0)
                em = tuple(float(c) * float(strength) for c in mat.get("emissiveFactor", [0, 0, 0]))
                prims.append(Primitive(
                    name=f"{mesh.get('name', 'mesh')}_{p_i}", positions=pos, normals=nrm,
                    indices=idx.reshape(-1, 3), node_matrix=world, base_color=bc, emission=em,
                    double_sided=bool(mat.get("doubleSided", False)),
                    textured="baseColorTexture" in pbr or "emissiveTexture" in mat))
        for c in node.get("children", []):
            visit(c, world, depth + 1)

    for r in roots:
        visit(r, np.eye(4))
    return prims


def mesh_primitives(scene: Scene, mesh: dict) -> list:
    """A scene's [[meshes]] entry as primitives with the scene transform folded into node_matrix."""
    path = scene.resolve(mesh["file"])
    prims = read_gltf(path, warn=scene.warn)
    t = scene_transform(mesh.get("transform"))
    override = (mesh.get("material") or {}).get("base_color")
    for p in prims:
        p.node_matrix = t @ p.node_matrix
        if override is not None:
            p.base_color = tuple(float(c) for c in override)
        elif p.textured:
            scene.warn(f"{path.name}: primitive {p.name} has a texture; only its factors are used")
    return prims


def primitive_bbox(p: Primitive):
    w = (p.node_matrix @ np.c_[p.positions, np.ones(len(p.positions))].T).T[:, :3]
    return w.min(0), w.max(0)


def write_ply(path: Path, positions: np.ndarray, normals, indices: np.ndarray) -> None:
    """A binary little-endian PLY (float xyz [+ normals], int32 triangle lists)."""
    n, m = len(positions), len(indices)
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {n}",
              "property float x", "property float y", "property float z"]
    if normals is not None:
        header += ["property float nx", "property float ny", "property float nz"]
    header += [f"element face {m}", "property list uchar int vertex_indices", "end_header"]
    verts = positions.astype("<f4") if normals is None else np.c_[positions, normals].astype("<f4")
    faces = np.zeros(m, dtype=[("n", "u1"), ("v", "<i4", 3)])
    faces["n"] = 3
    faces["v"] = indices
    with open(path, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        fh.write(np.ascontiguousarray(verts).tobytes())
        fh.write(faces.tobytes())


# ----------------------------------------------------------------------------- v2 animation (frame patterns, grid class)


def animation(scene: Scene) -> dict:
    """The [animation] table with the scene format's defaults (frame 0 when absent; fps 24;
    shutter [0, 0] = no blur)."""
    a = dict(scene.data.get("animation") or {})
    a.setdefault("fps", 24.0)
    a.setdefault("shutter", [0.0, 0.0])
    return a


def frame_path(rel: str, scene: Scene, frame=None) -> str:
    """`rel` with its one run of `#` replaced by the frame number, zero-padded to the run's
    length (SCENE_FORMAT.md v2 "Animation"); the frame is `frame`, else [animation].frame."""
    runs = [m for m in __import__("re").finditer(r"#+", rel)]
    if not runs:
        return rel
    if len(runs) > 1:
        raise SceneError(f"{scene.path}: path '{rel}' holds {len(runs)} runs of '#': expected at most one")
    if frame is None:
        frame = getattr(scene, "frame_override", None)
    if frame is None:
        frame = animation(scene).get("frame")
    if frame is None:
        raise SceneError(f"{scene.path}: path '{rel}' has a frame pattern but no [animation].frame or --frame")
    r = runs[0]
    return rel[:r.start()] + f"{int(frame):0{len(r.group())}d}" + rel[r.end():]


def vdb_grid_class(path: Path, name: str):
    """The `class` metadata of grid `name` ("fog volume", "level set", "staggered", ...), read
    from the grid's own metadata block without decoding its tree; None if absent."""
    data = path.read_bytes()
    try:
        pos = 8
        (version,) = struct.unpack_from("<I", data, pos)
        pos += 4 + 8 + 1 + 36
        (n_meta,) = struct.unpack_from("<I", data, pos)
        pos += 4
        for _ in range(n_meta):
            for _ in range(3):
                (n,) = struct.unpack_from("<I", data, pos)
                pos += 4 + n
        (n_grids,) = struct.unpack_from("<I", data, pos)
        pos += 4
        for _ in range(min(n_grids, 10000)):
            fields = []
            for _ in range(3):
                (n,) = struct.unpack_from("<I", data, pos)
                fields.append(data[pos + 4:pos + 4 + n].decode("utf-8", "replace"))
                pos += 4 + n
            grid_pos, _, end_pos = struct.unpack_from("<qqq", data, pos)
            pos = end_pos
            if fields[0] != name:
                continue
            q = grid_pos + (4 if version >= 222 else 0)   # compression flags
            (n_meta,) = struct.unpack_from("<I", data, q)
            q += 4
            for _ in range(min(n_meta, 10000)):
                vals = []
                for _ in range(3):
                    (n,) = struct.unpack_from("<I", data, q)
                    vals.append(data[q + 4:q + 4 + n])
                    q += 4 + n
                if vals[0] == b"class":
                    return vals[2].decode("utf-8", "replace")
            return None
    except struct.error as e:
        raise SceneError(f"{path}: truncated VDB header or grid metadata") from e
    return None
