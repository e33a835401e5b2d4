#!/usr/bin/env bash
# Installs the add-on into a throw-away BLENDER_USER_SCRIPTS (the user's Blender setup is
# untouched), enables it and runs operator_checks.py: "Render with Brume" loads the right image
# (preferences path, then PATH; a missing binary is an error), and the export report names
# everything the export cannot express.
#
#   tools/blender/addon/check_operators.sh [BRUME]      # default target/release/brume
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/../../.." && pwd)
brume=$(realpath "${1:-$root/target/release/brume}")
[[ -x "$brume" ]] || { echo "error: $brume is missing: cargo build --release -p brume-cli" >&2; exit 1; }
work="$root/target/addon-operators"
rm -rf "$work"; mkdir -p "$work"
scripts=$(mktemp -d)
trap 'rm -rf "$scripts"' EXIT
BLENDER_USER_SCRIPTS="$scripts" blender -b --factory-startup --python-exit-code 1 --python-expr "
import bpy, sys
bpy.ops.preferences.addon_install(filepath='$here/io_scene_brume.py')
bpy.ops.preferences.addon_enable(module='io_scene_brume')
sys.argv = ['operator_checks.py', '--', '--brume', '$brume', '--work', '$work']
import runpy
runpy.run_path('$here/operator_checks.py', run_name='__main__')
" 2>&1 | grep -v '^Fra:'
