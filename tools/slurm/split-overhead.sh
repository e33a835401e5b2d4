#!/bin/bash
# The overhead of N-way sample splitting: a scene rendered whole, then as N sample-range
# tasks run one after another (each a separate `brume render --samples` process: scene
# load, BVH and majorant build per task) and merged. Prints a Markdown table.
#   tools/slurm/split-overhead.sh [SCENE] [SPP] [N...]     (default: cloud_sun, 1024, 1 2 4 8)
# Environment: BRUME (default target/release/brume), THREADS (default 1), WIDTH and HEIGHT
# (a smaller film: a copy of the scene with its paths made absolute), OUT (a scratch folder).
set -eu
scene=$(realpath "${1:-../shared/scenes/cloud_sun.toml}")
spp=${2:-1024}
shift $(( $# > 2 ? 2 : $# ))
splits=${*:-1 2 4 8}
brume=$(realpath "${BRUME:-target/release/brume}")
threads=${THREADS:-1}
out=${OUT:-$(mktemp -d /tmp/split-overhead.XXXXXX)}
mkdir -p "$out"
if [ -n "${WIDTH:-}" ]; then
    dir=$(dirname "$scene")
    sed -e "s|^width *=.*|width  = $WIDTH|" -e "s|^height *=.*|height = ${HEIGHT:?HEIGHT too}|" \
        -e "s|^file *= *\"\([^/\"][^\"]*\)\"|file = \"$dir/\1\"|" -e '/^output/d' "$scene" >"$out/scene.toml"
    scene=$out/scene.toml
fi
now() { date +%s.%N; }
# Runs "$@" niced, its stderr to $LOG; sets WALL and CPU (user + system seconds): CPU time is
# what the figures compare, wall time depends on the machine's load.
timed() {
    local t0 t1
    t0=$(now)
    /usr/bin/time -f "%U %S" -o "$LOG.time" nice "$@" 2>"$LOG"
    t1=$(now)
    WALL=$(echo "$t1 - $t0" | bc -l)
    CPU=$(awk '{ print $1 + $2 }' "$LOG.time")
}

echo "scene $scene, ${spp} spp, --threads $threads, $(nproc) cores; load average at start: $(cut -d' ' -f1-3 /proc/loadavg)"
LOG=$out/single.log timed "$brume" render "$scene" --spp "$spp" --threads "$threads" -o "$out/single.exr"
single=$CPU
single_wall=$WALL
single_load=$(sed -n 's/.*: load \([0-9.]*\) s, render.*/\1/p' "$out/single.log")
printf 'single render: %.2f s CPU (%.2f s wall; %s s of it loading)\n' "$single" "$single_wall" "$single_load"
# The fixed cost of a task: one sample of every pixel (load, BVH, majorants, the partial).
LOG=$out/one.log timed "$brume" render "$scene" --spp "$spp" --threads "$threads" --samples 0..1 -o "$out/one.bpart"
printf 'a 1-sample task: %.2f s CPU (%.2f s wall)\n\n' "$CPU" "$WALL"
echo "| N | tasks' CPU, total (s) | total vs single | tasks' wall (s) | merge CPU (s) | merge wall (s) | merged RGB = single |"
echo "|---|---|---|---|---|---|---|"
for n in $splits; do
    total=0
    wall=0
    parts=()
    for k in $(seq 0 $((n - 1))); do
        a=$((spp * k / n))
        b=$((spp * (k + 1) / n))
        p="$out/n${n}_$k.bpart"
        LOG=$out/n${n}_$k.log timed "$brume" render "$scene" --spp "$spp" --threads "$threads" --samples "$a..$b" -o "$p"
        total=$(echo "$total + $CPU" | bc -l)
        wall=$(echo "$wall + $WALL" | bc -l)
        parts+=("$p")
    done
    LOG=$out/merge_$n.log timed "$brume" merge "${parts[@]}" -o "$out/merged_$n.exr"
    merge=$CPU
    same=$("$brume" compare "$out/merged_$n.exr" "$out/single.exr" --json 2>/dev/null |
        python3 -c 'import json,sys; d=json.load(sys.stdin); print("yes" if all(c["rmse"] == 0 for c in d["channels"].values()) else "NO")' 2>/dev/null || echo "?")
    printf '| %d | %.2f | %+.1f%% | %.1f | %.3f | %.3f | %s |\n' "$n" "$total" \
        "$(echo "100 * ($total / $single - 1)" | bc -l)" "$wall" "$merge" "$WALL" "$same"
done
echo
echo "load average at end: $(cut -d' ' -f1-3 /proc/loadavg); files in $out"
