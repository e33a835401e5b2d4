#!/usr/bin/env bash
# Regenerates the golden references tests/golden/NAME.{exr,var.exr,json} of the scenes in
# scenes/golden/ with Mitsuba 3 (tools/mitsuba/brume2mitsuba.py --reference), used by
# tests/tests/golden.rs. Run from anywhere, after `sudo bash tools/setup.sh`:
#
#   tools/golden/regenerate.sh [NAME ...]      # default: every scenes/golden/*.toml
#
# Environment: CHUNKS (default 16), SPP_PER_CHUNK (default 1024), SEED_BASE (default 1000),
# VARIANT (default llvm_ad_rgb). 16 x 1024 = 16,384 spp per pixel: 32-64x the samples of the
# test's Brume renders, so the reference's noise is 3-7% of the comparison's (tests/golden/*.json: noise_relmse).
# The built brume binary (cargo build --release -p brume-cli) is used to validate the VDBs.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$root"
py="$root/tools/.venv/bin/python"
[[ -x "$py" ]] || { echo "error: $py missing: run 'sudo bash tools/setup.sh' first" >&2; exit 1; }
export DRJIT_LIBLLVM_PATH="${DRJIT_LIBLLVM_PATH:-/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1}"
chunks="${CHUNKS:-16}"
spc="${SPP_PER_CHUNK:-1024}"
seed="${SEED_BASE:-1000}"
variant="${VARIANT:-llvm_ad_rgb}"
if [[ $# -gt 0 ]]; then names=("$@"); else
  names=(); for f in scenes/golden/*.toml; do names+=("$(basename "$f" .toml)"); done
fi
mkdir -p tests/golden
for n in "${names[@]}"; do
  scene="scenes/golden/$n.toml"
  [[ -f "$scene" ]] || { echo "error: no scene $scene" >&2; exit 1; }
  # Cycles references (e.g. fire_floor: volume emission, which Mitsuba cannot render) are made
  # by tools/blender/golden.sh; their JSON names the renderer.
  if grep -q '"renderer": "Blender' "tests/golden/$n.json" 2>/dev/null; then
    echo "== $n: a Cycles reference, skipped (tools/blender/golden.sh $n)"; continue
  fi
  echo "== $n: $chunks x $spc spp ($variant, seeds $seed..$((seed + chunks - 1)))"
  "$py" tools/mitsuba/brume2mitsuba.py "$scene" -o "tests/golden/$n.exr" --variant "$variant" \
      --reference "$chunks" --spp-per-chunk "$spc" --seed-base "$seed"
done
ls -l tests/golden
