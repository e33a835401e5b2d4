#!/usr/bin/env bash
# Renders a Brume scene with Blender 3.4 Cycles (CPU, headless):
#   tools/blender/render.sh SCENE.toml OUT.exr [--spp N] [--seed S] [--percent P] [--threads N] ...
# Extra options go to tools/blender/brume2blender.py (see its docstring). Needs
# `bash tools/setup.sh --blender`. Blender is slow here: try --spp 16 --percent 50 first.
set -euo pipefail
if [ $# -lt 2 ]; then
  sed -n '2,6p' "$0" >&2
  exit 2
fi
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
scene=$1
out=$2
shift 2
blender_bin=${BLENDER:-blender}
command -v "$blender_bin" >/dev/null || { echo "render.sh: no blender (bash tools/setup.sh --blender)" >&2; exit 1; }
exec "$blender_bin" -b --factory-startup --python-exit-code 1 \
  -P "$here/brume2blender.py" -- "$scene" -o "$out" "$@"
