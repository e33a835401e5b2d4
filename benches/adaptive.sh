#!/usr/bin/env bash
# Adaptive against uniform sampling at equal total samples (issue 15), on cloud_sun against
# its Mitsuba reference (../shared/refs). The adaptive render's samples, pilot included, set
# the uniform render's spp (rounded up); both relMSEs are printed, then the z-test of the
# adaptive image (its own variance.* channels) against the reference.
#
#   benches/adaptive.sh [THRESHOLD] [CAP] [BRUME] [OUT_DIR]   # defaults: 0.05 256 target/release/brume target/adaptive
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
threshold=${1:-0.05}
cap=${2:-256}
brume=${3:-$root/target/release/brume}
out=${4:-$root/target/adaptive}
scene=$root/../shared/scenes/cloud_sun.toml
ref=$root/../shared/refs/cloud_sun
mkdir -p "$out"
relmse() {
  "$brume" compare "$1" "$ref.exr" --json | python3 -c 'import json,sys; c=json.load(sys.stdin)["channels"]; print("%.3e" % (sum(c[k]["rel_mse"] for k in "RGB")/3))'
}
nice "$brume" render "$scene" -o "$out/adaptive.exr" --variance --spp "$cap" --min-spp 16 \
  --noise-threshold "$threshold" --stats-json >"$out/adaptive.json" 2>"$out/adaptive.log"
read -r pixels samples spp_line < <(python3 - "$out/adaptive.json" <<'PY'
import json, sys
j = json.load(open(sys.argv[1]))
a = j["adaptive_spp"]
px = j["width"] * j["height"]
total = a["image_samples"] + a["pilot_samples"]
print(px, total, f"min {a['min']} mean {a['mean']:.2f} max {a['max']}")
PY
)
uniform=$(( (samples + pixels - 1) / pixels ))
nice "$brume" render "$scene" -o "$out/uniform.exr" --variance --spp "$uniform" 2>"$out/uniform.log"
echo "cloud_sun 160x120, --noise-threshold $threshold --min-spp 16 --spp $cap: $samples samples (pilot included; image spp $spp_line)"
echo "adaptive: relMSE $(relmse "$out/adaptive.exr")"
echo "uniform $uniform spp ($(( uniform * pixels )) samples): relMSE $(relmse "$out/uniform.exr")"
echo "z-test of the adaptive image against the reference:"
"$brume" compare "$out/adaptive.exr" "$ref.exr" --var "$ref.var.exr" --robust-var --require-pass | grep -i -E "z-test|pass|fail"
