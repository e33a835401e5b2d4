#!/usr/bin/env python3
"""Writes a copy of a .glb without its vertex normals (NORMAL attributes), so that renderers
shade it with geometric (flat) normals:  strip_normals.py IN.glb OUT.glb

scenes/assets/suzanne_flat.glb was made from suzanne.glb with it. The buffer is kept as it
is (the normals' bytes stay, unreferenced); only the JSON chunk changes."""
import json
import struct
import sys


def main() -> None:
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    data = open(sys.argv[1], "rb").read()
    magic, version, _ = struct.unpack("<III", data[:12])
    if magic != 0x46546C67:
        sys.exit(f"{sys.argv[1]}: not a binary glTF")
    json_len, json_type = struct.unpack("<II", data[12:20])
    if json_type != 0x4E4F534A:
        sys.exit(f"{sys.argv[1]}: first chunk is not JSON")
    doc = json.loads(data[20:20 + json_len])
    rest = data[20 + json_len:]
    for mesh in doc.get("meshes", []):
        for prim in mesh.get("primitives", []):
            prim.get("attributes", {}).pop("NORMAL", None)
    text = json.dumps(doc, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<II", len(text), 0x4E4F534A) + text + rest
    with open(sys.argv[2], "wb") as f:
        f.write(struct.pack("<III", magic, version, 12 + len(body)) + body)


if __name__ == "__main__":
    main()
