#!/usr/bin/env bash
# Installs the add-on into a throw-away Blender user-scripts folder (BLENDER_USER_SCRIPTS, so
# the user's own Blender setup is untouched), enables it, builds SCENE (default
# ../shared/scenes/cloud_sun.toml) in Blender with tools/blender/brume2blender.py and exports it
# through the registered operator File > Export > Brume scene (bpy.ops.export_scene.brume):
#
#   tools/blender/addon/check_install.sh [SCENE.toml] [OUT.toml]
#
# Exit status 0 if the operator finished and the file it wrote loads as a scene.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/../../.." && pwd)
scene=$(realpath "${1:-$root/../shared/scenes/cloud_sun.toml}")
out=$(realpath -m "${2:-$root/target/addon-install/exported.toml}")
mkdir -p "$(dirname "$out")"
scripts=$(mktemp -d)
trap 'rm -rf "$scripts"' EXIT
BLENDER_USER_SCRIPTS="$scripts" blender -b --factory-startup --python-exit-code 1 --python-expr "
import sys, bpy
bpy.ops.preferences.addon_install(filepath='$here/io_scene_brume.py')
bpy.ops.preferences.addon_enable(module='io_scene_brume')
assert hasattr(bpy.ops.export_scene, 'brume') and hasattr(bpy.ops.render, 'brume'), 'operators not registered'
sys.path.insert(0, '$root/tools/blender')
import brume2blender as b2b
b2b.build(b2b.parse_args(['$scene', '-o', '/dev/null']))
res = bpy.ops.export_scene.brume(filepath='$out')
assert res == {'FINISHED'}, res
sys.path.insert(0, '$root/tools/common')
import brume_scene as bs
s = bs.load_scene('$out')
print('add-on installed, enabled, exported', len(s.volumes), 'volume(s),', len(s.lights), 'light(s),',
      len(s.meshes), 'mesh(es) ->', '$out')
" 2>&1 | grep -v '^Fra:'
