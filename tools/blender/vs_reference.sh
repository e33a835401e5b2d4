#!/usr/bin/env bash
# Cycles 3.4 against an existing (Mitsuba 3) reference, with Cycles' step bias measured:
#
#   tools/blender/vs_reference.sh SCENE.toml REF_PREFIX [PERCENT]
#
# renders SEEDS (default 2) paired seeds x SPP (64) at step rates 1/8, 1/4, 1/2 and 1, at
# PERCENT (50) % of the film, fits the step-rate convergence (tools/blender/step_bias.py),
# and compares the rate-1/8 mean with REF_PREFIX.{exr,var.exr} (block-averaged to the render's
# size): per-channel mean ratios (measured and extrapolated to rate 0) and the z-test of
# tools/compare_exr.py. Work files in target/blender-vs/NAME/.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$root"
py="${PY:-$root/tools/.venv/bin/python}"
[[ -x "$py" ]] || py=/work/main/tools/.venv/bin/python
scene=${1:?usage: vs_reference.sh SCENE.toml REF_PREFIX [PERCENT]}; ref=${2:?REF_PREFIX}; pct=${3:-50}
name=$(basename "$scene" .toml)
spp=${SPP:-64}; nseeds=${SEEDS:-2}; work="target/blender-vs/$name"
mkdir -p "$work"
seeds=$(seq 1 "$nseeds")
for r in 0.125 0.25 0.5 1; do
  for s in $seeds; do
    f="$work/r${r}_s$s.exr"
    [[ -f "$f" ]] || nice tools/blender/render.sh "$scene" "$f" --spp "$spp" --seed "$s" --step-rate "$r" \
      --percent "$pct" --threads "${THREADS:-1}" | grep 'cycles:'
  done
done
files=(); for s in $seeds; do files+=("$work/r0.125_s$s.exr"); done
"$py" tools/mean_var_exr.py "$work/cycles.exr" "${files[@]}" >/dev/null
"$py" tools/blender/step_bias.py "$work/cycles.json" "$work" --rates 0.125 0.25 0.5 1 --seeds $seeds --spp-per-chunk "$spp"
f=$((100 / pct))
"$py" - "$work/cycles.json" "$ref.exr" "$f" <<'PY'
import json, sys
sys.path.insert(0, "tools")
import compare_exr
info = json.load(open(sys.argv[1])); f = int(sys.argv[3])
ref = compare_exr.read_exr(sys.argv[2])
ref = compare_exr.block_mean(ref, f) if f > 1 else ref
m = ref.reshape(-1, 3).mean(0)
for c, fit in enumerate(info["cycles_step_bias"]["fit"]):
    meas = info["cycles_step_bias"]["image_mean_per_rate"]["0.125"][c]
    print(f"{fit['channel']}: Cycles(rate 1/8) / reference = {meas / m[c]:.5f}, extrapolated to rate 0: "
          f"{fit['extrapolated_mean'] / m[c]:.5f} (step bias at 1/8: {fit['bias_rel']:+.2e} +- {fit['bias_rel_se']:.1e})")
PY
"$py" tools/compare_exr.py "$work/cycles.exr" "$ref.exr" --var-a "$work/cycles.var.exr" --var-b "$ref.var.exr" \
  --chunks-a "$nseeds" --downsample-b "$f" || true
