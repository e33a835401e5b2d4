#!/usr/bin/env bash
# Open Image Denoise against more samples (issue 15): relMSE against the Mitsuba reference of
# renders at 16 and 64 spp, raw and denoised (`brume denoise`, albedo + normal AOVs), and of
# raw renders at 256 and 1024 spp, on cloud_sun (../shared) and the golden suzanne_fog.
# Needs a brume built with `--features oidn` (tools/setup.sh --oidn first).
#
#   benches/denoise.sh [BRUME] [OUT_DIR]     # defaults: target/release/brume, target/denoise
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
brume=${1:-$root/target/release/brume}
out=${2:-$root/target/denoise}
mkdir -p "$out"
relmse() { # mean over R, G, B of `brume compare --json`'s rel_mse
  "$brume" compare "$1" "$2" --json | python3 -c 'import json,sys; c=json.load(sys.stdin)["channels"]; print("%.3e" % (sum(c[k]["rel_mse"] for k in "RGB")/3))'
}
field() { python3 -c "import json,sys; print('%.2f' % json.load(open('$1'))['$2'])"; }
printf '%-12s %6s %-9s %10s %9s %10s\n' scene spp image relMSE render_s denoise_s
for pair in "cloud_sun:$root/../shared/scenes/cloud_sun.toml:$root/../shared/refs/cloud_sun.exr" \
            "suzanne_fog:$root/scenes/golden/suzanne_fog.toml:$root/tests/golden/suzanne_fog.exr"; do
  IFS=: read -r name scene ref <<<"$pair"
  for spp in 16 64 256 1024; do
    raw="$out/${name}_$spp.exr"
    nice "$brume" render "$scene" -o "$raw" --spp "$spp" --aovs albedo,normal --stats-json >"$raw.json" 2>/dev/null
    printf '%-12s %6s %-9s %10s %9s %10s\n' "$name" "$spp" raw "$(relmse "$raw" "$ref")" "$(field "$raw.json" render_seconds)" -
    if [ "$spp" -le 64 ]; then
      dn="$out/${name}_${spp}_denoised.exr"
      msg=$(nice "$brume" denoise "$raw" -o "$dn" 2>&1)
      secs=$(sed -n 's/.*denoised in \([0-9.]*\) s.*/\1/p' <<<"$msg")
      printf '%-12s %6s %-9s %10s %9s %10s\n' "$name" "$spp" denoised "$(relmse "$dn" "$ref")" - "$secs"
    fi
  done
done
