#!/usr/bin/env bash
# The Blender-authored smoke scene, exported by the add-on and rendered by Brume, against
# Cycles' render of the same .blend (issue 19; the BRUME_BLENDER_TESTS tier, README):
#
#   tools/blender/addon/smoke_vs_cycles.sh
#
# 1. smoke_scene.py build: WORK/smoke.blend (a Volume object of ../shared/assets/
#    blender_smoke_dev.vdb, Mantaflow's bake, with a Principled Volume; a floor, a sun, a world
#    colour; 64x48);
# 2. the add-on, installed into a throw-away BLENDER_USER_SCRIPTS, exports it through
#    File > Export > Brume scene (bpy.ops.export_scene.brume): WORK/smoke.toml (its report printed);
# 3. Cycles: SEEDS seeds x SPP at step rate 0.1, and BIAS_SEEDS of the same seeds at 0.2, 0.4,
#    0.8 (tools/blender/step_bias.py measures the step bias from those pairs);
# 4. brume render WORK/smoke.toml --spp BRUME_SPP --variance;
# 5. smoke_compare.py: image mean per channel and per-pixel z-test (WORK/summary.json).
# Environment: SEEDS (8), SPP (32), BIAS_SEEDS (3), BRUME_SPP (1024), THREADS (1), BRUME (the
# binary, default target/release/brume), WORK (target/blender-smoke). Cycles renders already in
# WORK/cycles are reused (delete the folder after changing the scene). Renders run under nice.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/../../.." && pwd)
cd "$root"
py="${PY:-$root/tools/.venv/bin/python}"
[[ -x "$py" ]] || py=/work/main/tools/.venv/bin/python
brume=$(realpath "${BRUME:-target/release/brume}")
[[ -x "$brume" ]] || { echo "error: $brume is missing: cargo build --release -p brume-cli" >&2; exit 1; }
seeds=${SEEDS:-8}; spp=${SPP:-32}; bias_seeds=${BIAS_SEEDS:-3}; brume_spp=${BRUME_SPP:-1024}; threads=${THREADS:-1}
work=$(realpath -m "${WORK:-target/blender-smoke}")
mkdir -p "$work/cycles"
blender -b --factory-startup --python-exit-code 1 -P "$here/smoke_scene.py" -- build "$work/smoke.blend" | grep 'smoke_scene'
scripts=$(mktemp -d)
trap 'rm -rf "$scripts"' EXIT
BLENDER_USER_SCRIPTS="$scripts" blender -b "$work/smoke.blend" --python-exit-code 1 --python-expr "
import bpy
bpy.ops.preferences.addon_install(filepath='$here/io_scene_brume.py')
bpy.ops.preferences.addon_enable(module='io_scene_brume')
assert bpy.ops.export_scene.brume(filepath='$work/smoke.toml') == {'FINISHED'}
" 2>&1 | grep -i 'brume\|error' || true
[[ -f "$work/smoke.toml" ]] || { echo "error: the add-on wrote no $work/smoke.toml" >&2; exit 1; }
grep '^# cannot express' "$work/smoke.toml" || echo "add-on report: nothing it cannot express"
cycles() { # RATE SEEDS...
  local rate=$1; shift
  nice blender -b "$work/smoke.blend" --python-exit-code 1 -P "$here/smoke_scene.py" -- cycles "$work/cycles" \
    --rate "$rate" --seeds "$@" --spp "$spp" --threads "$threads" | grep 'smoke_scene' || true
}
cycles 0.1 $(seq 1 "$seeds")
for r in 0.2 0.4 0.8; do cycles "$r" $(seq 1 "$bias_seeds"); done
chunks=(); for s in $(seq 1 "$seeds"); do chunks+=("$work/cycles/r0.1_s$s.exr"); done
"$py" tools/mean_var_exr.py "$work/cycles.exr" "${chunks[@]}" >/dev/null
"$py" tools/blender/step_bias.py "$work/cycles.json" "$work/cycles" --rates 0.1 0.2 0.4 0.8 \
  --seeds $(seq 1 "$bias_seeds") --spp-per-chunk "$spp"
nice "$brume" render "$work/smoke.toml" -o "$work/brume.exr" --spp "$brume_spp" --seed 1 --variance --threads "$threads"
"$py" "$here/smoke_compare.py" "$work"
