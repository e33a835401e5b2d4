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
# Motion-blurred variant (issue 14): BLUR=SCALE builds the .blend with Cycles' motion blur
# (smoke_scene.py --blur: shutter SHUTTER (0.5) frames centred on the frame, velocity grid
# "velocity", velocity_scale SCALE, unit SECOND); the add-on exports the same `[animation]`
# and `velocity_grid`/`velocity_scale`. After the comparison (which must pass; the exit status) it runs two
# negative controls that must FAIL against the blurred Cycles image: the same scene without
# `[animation]` (no blur) and with the velocity scale negated; then a 3-frame `--frames 1-3`
# run of a frame pattern (WORK/frames/smoke_0001..0003.vdb, links to the VDB) with blur on,
# whose frame 2's pixels must be bit-identical to a `--frame 2` render (the headers differ). WORK defaults to
# target/blender-smoke-blurSCALE. The figures are in tools/blender/README.md:
#
#   BLUR=1 tools/blender/addon/smoke_vs_cycles.sh
#
# Environment: SEEDS (8), SPP (32), BIAS_SEEDS (3), BRUME_SPP (1024), THREADS (1), BRUME (the
# binary, default target/release/brume), WORK (target/blender-smoke). Cycles renders already in
# WORK/cycles are reused (delete the folder after changing the scene). Renders run under nice.
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
root=$(cd "$here/../../.." && pwd)
cd "$root"
py="${PY:-$root/tools/.venv/bin/python}"
[[ -x "$py" ]] || py=/work/main/tools/.venv/bin/python
brume=$(realpath -m "${BRUME:-target/release/brume}")
[[ -n "${CYCLES_ONLY:-}" || -x "$brume" ]] || { echo "error: $brume is missing: cargo build --release -p brume-cli" >&2; exit 1; }
seeds=${SEEDS:-8}; spp=${SPP:-32}; bias_seeds=${BIAS_SEEDS:-3}; brume_spp=${BRUME_SPP:-1024}; threads=${THREADS:-1}
blur=${BLUR:-}; shutter=${SHUTTER:-0.5}
build_args=(); [[ -n "$blur" ]] && build_args=(--blur "$blur" --shutter "$shutter")
[[ -n "${VDB:-}" ]] && build_args+=(--vdb "$(realpath "$VDB")")
work=$(realpath -m "${WORK:-target/blender-smoke${blur:+-blur$blur}}")
mkdir -p "$work/cycles"
blender -b --factory-startup --python-exit-code 1 -P "$here/smoke_scene.py" -- build "$work/smoke.blend" "${build_args[@]}" | grep 'smoke_scene'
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
  nice -n 19 blender -b "$work/smoke.blend" --python-exit-code 1 -P "$here/smoke_scene.py" -- cycles "$work/cycles" \
    --rate "$rate" --seeds "$@" --spp "$spp" --threads "$threads" | grep 'smoke_scene' || true
}
cycles 0.1 $(seq 1 "$seeds")
if (( bias_seeds > 0 )); then for r in 0.2 0.4 0.8; do cycles "$r" $(seq 1 "$bias_seeds"); done; fi
chunks=(); for s in $(seq 1 "$seeds"); do chunks+=("$work/cycles/r0.1_s$s.exr"); done
"$py" tools/mean_var_exr.py "$work/cycles.exr" "${chunks[@]}" >/dev/null
# BIAS_SEEDS=0: no step-bias renders; smoke_compare.py then uses no step-bias bound (the
# static scene's is 2.6e-5 of the image mean, README).
if (( bias_seeds > 0 )); then
  "$py" tools/blender/step_bias.py "$work/cycles.json" "$work/cycles" --rates 0.1 0.2 0.4 0.8 \
    --seeds $(seq 1 "$bias_seeds") --spp-per-chunk "$spp"
fi
[[ -z "${CYCLES_ONLY:-}" ]] || { echo "CYCLES_ONLY: Cycles' renders in $work/cycles"; exit 0; }
[[ -n "${REUSE_BRUME:-}" && -f "$work/brume.exr" ]] || nice -n 19 "$brume" render "$work/smoke.toml" -o "$work/brume.exr" --spp "$brume_spp" --seed 1 --variance --threads "$threads"
# Motion blur: Cycles' advection scheme differs from the contract's (two velocity lookups,
# staggered read cell-centred): its bias D is measured with Brume on time slices
# (smoke_velocity.py cycles-scheme, advection_bias.py) and the comparison is of Brume + D
# with Cycles. ADVECTION_BIAS=0 compares Brume as it is.
compare_args=()
if [[ -n "$blur" && "${ADVECTION_BIAS:-1}" != 0 ]]; then
  src_vdb=$(sed -nE 's/^file = "(.*\.vdb)"$/\1/p' "$work/smoke.toml" | head -1)
  [[ -f "$work/slices/slices.json" ]] || nice -n 19 blender -b --factory-startup --python-exit-code 1 -P "$here/smoke_velocity.py" -- \
    cycles-scheme "$work/slices" --vdb "$src_vdb" --scale "$blur" --shutter "$shutter" --fps 24 \
    --slices "${SLICES:-8}" --fine "${FINE:-2}" | grep 'smoke_velocity'
  "$py" "$here/advection_bias.py" "$work" "$work/slices" --brume "$brume" --spp "${BIAS_SPP:-64}" \
    --chunks "${BIAS_CHUNKS:-4}" --threads "$threads"
  compare_args=(--advection-bias "$work/advection_bias.npz")
fi
status=0; "$py" "$here/smoke_compare.py" "$work" "${compare_args[@]}" || status=$?
[[ -n "$blur" ]] || exit "$status"
grep -q '^\[animation\]' "$work/smoke.toml" && grep -q '^velocity_grid' "$work/smoke.toml" \
  || { echo "error: the add-on exported no [animation] / velocity_grid" >&2; exit 1; }
# Negative controls: each must fail against the blurred Cycles image.
awk '/^\[animation\]/{skip=1; next} /^\[/{skip=0} !skip' "$work/smoke.toml" > "$work/smoke_static.toml"
sed -E 's/^velocity_scale = (.*)$/velocity_scale = -\1/' "$work/smoke.toml" > "$work/smoke_reversed.toml"
grep -q '^velocity_scale = -' "$work/smoke_reversed.toml" || { echo "error: no velocity_scale to negate" >&2; exit 1; }
for control in static reversed; do
  nice -n 19 "$brume" render "$work/smoke_$control.toml" -o "$work/brume_$control.exr" --spp "$brume_spp" --seed 1 --variance --threads "$threads"
  if "$py" "$here/smoke_compare.py" "$work" "brume_$control.exr" "summary_$control.json" "${compare_args[@]}"; then
    echo "error: negative control '$control' passed against the blurred Cycles image: the test cannot fail" >&2; exit 1
  fi
  echo "negative control '$control': fails as it must"
done
# The sequence path with blur on: a 3-frame pattern.
mkdir -p "$work/frames"
vdb=$(sed -nE 's/^file = "(.*\.vdb)"$/\1/p' "$work/smoke.toml" | head -1)
[[ -f "$vdb" ]] || { echo "error: no volume file in $work/smoke.toml" >&2; exit 1; }
for f in 1 2 3; do ln -sf "$vdb" "$work/frames/smoke_000$f.vdb"; done
sed "s|^file = \"$vdb\"|file = \"$work/frames/smoke_####.vdb\"|" "$work/smoke.toml" > "$work/smoke_seq.toml"
grep -q 'smoke_####.vdb' "$work/smoke_seq.toml" || { echo "error: the frame pattern was not set" >&2; exit 1; }
nice -n 19 "$brume" render "$work/smoke_seq.toml" --frames 1-3 -o "$work/frames/out_####.exr" --spp 16 --seed 1 --threads "$threads"
nice -n 19 "$brume" render "$work/smoke_seq.toml" --frame 2 -o "$work/frames/single_2.exr" --spp 16 --seed 1 --threads "$threads"
for f in 1 2 3; do [[ -f "$work/frames/out_000$f.exr" ]] || { echo "error: --frames wrote no frame $f" >&2; exit 1; }; done
"$py" - "$work/frames/out_0002.exr" "$work/frames/single_2.exr" <<'EOF'
import sys
import numpy as np
sys.path.insert(0, "tools")
import compare_exr
a, b = (compare_exr.read_exr(p) for p in sys.argv[1:3])
assert a.shape == b.shape and np.array_equal(a, b), "frame 2 of --frames 1-3 differs from --frame 2"
print("--frames 1-3 with blur: 3 frames written; frame 2's pixels bit-identical to --frame 2")
EOF
exit "$status"
