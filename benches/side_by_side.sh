#!/usr/bin/env bash
# Issue 17's three side-by-side tables in one go, each timed measurement under
# `flock /tmp/bench.lock` (one timed process on the machine at a time):
#
#   benches/side_by_side.sh [--spp N] [--repeats N] [--skip volumes|golden|bvh]...
#
# 1. volumes: cloud_sky and cloud_sun against Mitsuba 3 llvm_ad_rgb and pbrt-v4 (relMSE x s,
#    2 threads, whole processes for Brume and pbrt-v4, Mitsuba's render only);
# 2. golden: every golden scene with a Mitsuba reference against Mitsuba 3 llvm_ad_rgb;
# 3. bvh: triangle closest-hit and occlusion throughput and the build against Embree 4.4
#    (one core, `taskset -c 1`, the same rays), then our build on 1 and 2 threads unpinned.
#
# Needs: tools/setup.sh (tools/.venv with Mitsuba), tools/pbrt/setup.sh (or $PBRT, or
# --skip volumes to leave pbrt-v4 out: the volumes table then runs without it), and an
# Embree venv ($EMBREE_PYTHON, default /tmp/embree_venv/bin/python; made with
# `python3 -m venv /tmp/embree_venv && /tmp/embree_venv/bin/pip install embreex numpy`).
# Prints `uptime` before and after each part: compare ratios within one run. Prints the
# CPU first: Mitsuba's llvm variant compiles its kernels for the host's vector width
# (16 lanes with AVX-512), Brume is built for x86-64-v3, so the ratios depend on the CPU
# (benches/README.md, "Session 8").
set -euo pipefail
cd "$(dirname "$0")/.."
spp=256
repeats=3
skip=()
while [ $# -gt 0 ]; do
  case "$1" in
    --spp) spp=$2; shift 2 ;;
    --repeats) repeats=$2; shift 2 ;;
    --skip) skip+=("$2"); shift 2 ;;
    -h|--help) sed -n '2,17p' "$0"; exit 0 ;;
    *) echo "side_by_side.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
skipped() { local s; for s in "${skip[@]+"${skip[@]}"}"; do [ "$s" = "$1" ] && return 0; done; return 1; }

py=tools/.venv/bin/python
if [ ! -x "$py" ]; then
  echo "side_by_side.sh: $py missing: run tools/setup.sh first" >&2
  exit 1
fi
if [ -z "${DRJIT_LIBLLVM_PATH:-}" ]; then
  lib=$(ls /usr/lib/x86_64-linux-gnu/libLLVM.so.1[9]* /usr/lib/x86_64-linux-gnu/libLLVM.so.2* 2>/dev/null | head -n 1 || true)
  [ -n "$lib" ] && export DRJIT_LIBLLVM_PATH=$lib
fi
cargo build --release --locked -p brume-cli -p brume-benches --bin brume --bin bvh_throughput >/dev/null
cpu=$(grep -m1 '^model name' /proc/cpuinfo 2>/dev/null | cut -d: -f2- | sed 's/^ *//' || true)
vec=avx2
grep -qw avx512f /proc/cpuinfo 2>/dev/null && vec=avx512f
echo "== machine: ${cpu:-unknown CPU}, $(nproc) cpus, widest vectors: $vec"

if ! skipped volumes; then
  pbrt_args=()
  pbrt=${PBRT:-tools/pbrt/build/bin/pbrt}
  if [ -x "$pbrt" ]; then pbrt_args=(--pbrt "$pbrt"); else echo "(pbrt-v4 not built: $pbrt; the volumes table is Mitsuba only)"; fi
  echo "== volumes: $(uptime)"
  flock /tmp/bench.lock "$py" tools/mitsuba/bench.py --spp "$spp" --repeats "$repeats" \
    --scenes cloud_sky cloud_sun --variants llvm_ad_rgb --brume target/release/brume \
    "${pbrt_args[@]+"${pbrt_args[@]}"}" --threads 2
  echo "== after: $(uptime)"
fi

if ! skipped golden; then
  golden=()
  for f in tests/golden/*.json; do
    grep -q Blender "$f" || golden+=("golden/$(basename "$f" .json)")
  done
  echo "== golden: $(uptime)"
  flock /tmp/bench.lock "$py" tools/mitsuba/bench.py --spp "$spp" --repeats "$repeats" \
    --scenes "${golden[@]}" --variants llvm_ad_rgb --brume target/release/brume --threads 2
  echo "== after: $(uptime)"
fi

if ! skipped bvh; then
  embree=${EMBREE_PYTHON:-/tmp/embree_venv/bin/python}
  if [ ! -x "$embree" ]; then
    echo "side_by_side.sh: $embree missing (see the header for the Embree venv); skipping bvh" >&2
  else
    dump=$(mktemp -d)
    trap 'rm -rf "$dump"' EXIT
    echo "== bvh: $(uptime)"
    flock /tmp/bench.lock sh -c "taskset -c 1 target/release/bvh_throughput --repeats 5 --dump '$dump' &&
      taskset -c 1 '$embree' benches/embree_bvh.py '$dump' --repeats 5"
    # The builds on 1 and 2 threads, not pinned (taskset above keeps both on one core).
    flock /tmp/bench.lock target/release/bvh_throughput --builds-only --repeats 5
    echo "== after: $(uptime)"
  fi
fi
