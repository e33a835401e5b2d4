#!/usr/bin/env bash
# The Blender tier (issue 19): the add-on against Blender 3.4 headless and Brume. Needs
# `blender` (Debian 12's 3.4.1) on PATH, the release brume binary (built here first) and
# tools/.venv (tools/setup.sh: EXR reading for the Cycles comparison). About 10 minutes on two
# busy cores (about 25 with step 5), most of it Cycles (reused from target/blender-smoke*/cycles on a second run).
#   tools/blender_tests.sh            # steps 1-4 (5 with BRUME_BLENDER_MOTION=1); exit status 1 at the first failure
# 1. addon/check_install.sh: the add-on installs, enables, exports through its menu operator;
# 2. addon/check_operators.sh: "Render with Brume" loads the CLI's EXR (size, pixels bit for
#    bit; preferences path, PATH, a missing binary), the export report names what it cannot
#    express and nothing is dropped silently;
# 2b. addon/fluid_check.py: a Mantaflow smoke domain baked headless (3 frames, resolution 16),
#    exported: the cache file of the frame, voxels on Cycles' cell centres, the shader, a render;
# 3. addon/roundtrip.py: the golden scenes (and addon/scenes/exact_box.toml) -> Blender -> scene,
#    key by key, and both files rendered by brume at 16 spp, same seed: bit-identical pixels where
#    the file round-trips exactly (exact_box), else a z-test with both variances (the others);
# 4. addon/smoke_vs_cycles.sh: the Blender-authored smoke scene, exported by the add-on and
#    rendered by Brume, against Cycles (image mean per channel + per-pixel z-test);
# 5. only with BRUME_BLENDER_MOTION=1: the same with Cycles' velocity motion blur (BLUR=1:
#    issue 14): Cycles' advection bias measured with Brume (time slices of its two-lookup
#    scheme), the comparison of Brume + that bias, two negative controls that must fail (no
#    blur; velocity reversed) and a 3-frame `--frames` run with blur on. At reduced settings
#    (4 Cycles seeds) the image means pass and 3 of 9,216 pixel-channels fail (max |z| 5.9):
#    tools/blender/README.md, "The causes separated"; the defaults were not run yet.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
export CARGO_INCREMENTAL=${CARGO_INCREMENTAL:-0}
cargo build --release --locked -p brume-cli
echo "== check_install"; tools/blender/addon/check_install.sh
echo "== check_operators"; tools/blender/addon/check_operators.sh
echo "== fluid_check"
blender -b --factory-startup --python-exit-code 1 -P tools/blender/addon/fluid_check.py -- \
  --brume target/release/brume --work target/addon-fluid 2>&1 | grep -v '^Fra:'
echo "== roundtrip"
blender -b --factory-startup --python-exit-code 1 -P tools/blender/addon/roundtrip.py -- \
  tools/blender/addon/scenes/exact_box.toml \
  scenes/golden/{affine_euler,ortho_box,thinlens_gauss,fog_spot_sphere,two_lobe_cloud,chromatic_smoke,fire_floor,moving_box}.toml \
  --render --spp 16 \
  2>&1 | grep -v '^Fra:'
echo "== smoke_vs_cycles"; tools/blender/addon/smoke_vs_cycles.sh
if [[ -n "${BRUME_BLENDER_MOTION:-}" ]]; then
  echo "== smoke_vs_cycles (motion blur)"; BLUR=1 tools/blender/addon/smoke_vs_cycles.sh
fi
echo "blender tier: PASS"
