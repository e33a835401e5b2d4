#!/usr/bin/env bash
# Makes a Cycles 3.4 golden reference tests/golden/NAME.{exr,var.exr,json} of
# scenes/golden/NAME.toml (used by tests/tests/golden.rs), and measures Cycles' volume
# step bias beside it:
#
#   tools/blender/golden.sh NAME
#
# 1. CHUNKS renders at step rate RATE (seeds SEED_BASE.. SEED_BASE+CHUNKS-1, SPP each), combined
#    by tools/mean_var_exr.py into the mean and the variance of the mean;
# 2. BIAS_CHUNKS of the same seeds again at step rates 2, 4 and 8 x RATE (paired: the same
#    random numbers, so the differences between rates are far less noisy than the images);
# 3. tools/blender/step_bias.py fits the step-rate convergence of the image mean (per channel),
#    extrapolates it to rate 0 and writes the measured bias into NAME.json ("cycles_step_bias").
#
# BIAS_FROM=OTHER copies OTHER's measured bias instead (the same scene, e.g. with motion blur).
# Environment: CHUNKS (16), SPP (128), RATE (0.1), BIAS_CHUNKS (4), SEED_BASE (1000),
# THREADS (1). Renders run under nice. Needs blender (Debian's 3.4) and tools/.venv (EXR I/O).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$root"
py="${PY:-$root/tools/.venv/bin/python}"
[[ -x "$py" ]] || py=/work/main/tools/.venv/bin/python
name=${1:?usage: tools/blender/golden.sh NAME}
scene="scenes/golden/$name.toml"
[[ -f "$scene" ]] || { echo "error: no scene $scene" >&2; exit 1; }
chunks=${CHUNKS:-16}; spp=${SPP:-128}; rate=${RATE:-0.1}; bias_chunks=${BIAS_CHUNKS:-4}
seed=${SEED_BASE:-1000}; threads=${THREADS:-1}
work="target/blender-golden/$name"
mkdir -p "$work" tests/golden
render() { # RATE SEED OUT
  if [[ -f "$3" ]]; then return; fi
  nice tools/blender/render.sh "$scene" "$3.tmp.exr" --spp "$spp" --seed "$2" --step-rate "$1" \
    --threads "$threads" --report "$3.json" | grep 'cycles:'
  mv "$3.tmp.exr" "$3"
}
ref=()
for ((i = 0; i < chunks; i++)); do
  render "$rate" $((seed + i)) "$work/r${rate}_s$((seed + i)).exr"
  ref+=("$work/r${rate}_s$((seed + i)).exr")
done
"$py" tools/mean_var_exr.py "tests/golden/$name.exr" "${ref[@]}"
if [[ -n "${BIAS_FROM:-}" ]]; then   # the step bias of another reference of the same scene and rate
  "$py" tools/blender/step_bias.py "tests/golden/$name.json" "$work" --bias-from "tests/golden/$BIAS_FROM.json" \
    --rates "$rate" --seeds "$seed" --scene "$scene" --spp-per-chunk "$spp"
  exit 0
fi
rates=("$rate")
for f in 2 4 8; do
  r=$(awk "BEGIN { print $rate * $f }")
  rates+=("$r")
  for ((i = 0; i < bias_chunks; i++)); do
    render "$r" $((seed + i)) "$work/r${r}_s$((seed + i)).exr"
  done
done
"$py" tools/blender/step_bias.py "tests/golden/$name.json" "$work" --rates "${rates[@]}" \
  --seeds $(seq "$seed" $((seed + bias_chunks - 1))) --scene "$scene" --spp-per-chunk "$spp"
