#!/usr/bin/env bash
# Cost of velocity motion blur (issue 14) on the fire scene: scenes/golden/fire_floor.toml
# (Blender's Mantaflow plume, blender_smoke_dev.vdb, principled shader with blackbody
# emission), static and blurred by its own `velocity` grid (24 fps, shutter [-0.25, 0.25]
# frames, velocity_scale 0.0375 = the voxel size: Blender's caches store voxels per
# second, see docs/scene-format.md), in the same run. Each configuration is compared with
# its own high-spp reference (seed 1); prints seconds, relMSE and relMSE x seconds, and the
# null/real collision counts of each test render.
#
#   benches/motion_blur.sh [TEST_SPP] [REF_SPP]     (defaults 64 and 1024; needs
#   target/release/brume: cargo build --release -p brume-cli)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
brume=$root/target/release/brume
spp=${1:-64}
ref_spp=${2:-1024}
work=$(mktemp -d /tmp/brume_motion_bench.XXXX)
src=$root/scenes/golden/fire_floor.toml
sed -e "s#\.\./assets/#$root/scenes/assets/#" -e 's#^output = .*##' "$src" > "$work/static.toml"
{
  sed -e "s#\.\./assets/#$root/scenes/assets/#" -e 's#^output = .*##' \
      -e 's#^transform = { rotate = \[-90.0, 0.0, 0.0\].*#&\nvelocity_grid  = "velocity"\nvelocity_scale = 0.0375#' "$src"
  printf '\n[animation]\nframe = 1\nfps = 24.0\nshutter = [-0.25, 0.25]\n'
} > "$work/blurred.toml"
grep -q velocity_grid "$work/blurred.toml"
printf '%-8s %5s %9s %11s %14s  %s\n' config spp seconds relMSE "relMSE*s" "statistics line"
for config in static blurred; do
  "$brume" render "$work/$config.toml" --spp "$ref_spp" --seed 1 -o "$work/${config}_ref.exr" > /dev/null 2>&1
  stats=$("$brume" render "$work/$config.toml" --spp "$spp" --seed 0 -o "$work/${config}.exr" 2>&1 | grep -E "render [0-9.]+ s" | tail -1)
  # The render's own seconds (loading excluded), from its statistics line.
  secs=$(echo "$stats" | sed -E 's/.*render ([0-9.]+) s.*/\1/')
  rel=$("$brume" compare "$work/${config}.exr" "$work/${config}_ref.exr" --json | python3 -c 'import json,sys; print(json.load(sys.stdin)["overall"]["rel_mse"])')
  printf '%-8s %5d %9.2f %11.3e %14.3e  %s\n' "$config" "$spp" "$secs" "$rel" "$(echo "$rel * $secs" | bc -l)" "$stats"
done
echo "(scenes, references and renders in $work; reference relMSE against a converged image would be lower by the reference's own noise, about relMSE x $spp/$ref_spp)"
