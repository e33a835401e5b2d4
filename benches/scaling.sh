#!/usr/bin/env bash
# Parallel efficiency of `brume render`, and the machine's own ceiling.
#
#   benches/scaling.sh [SCENE] [SPP] [REPEATS]
#
# Prints, per repeat, the render time (load excluded) with --threads 1 and --threads 2, and
# the time of two independent --threads 1 renders run at the same moment. The last one is
# the ceiling a 2-thread render can reach on this machine: if two unrelated processes slow
# each other down (shared caches, memory bandwidth, a hypervisor's sibling hyperthreads),
# no tile schedule can beat it. Reported: speed-up = t1 / t2, ceiling = 2 · t1 / t_pair
# (the throughput of two concurrent processes relative to one alone), efficiency = their
# ratio. Medians at the end.
set -euo pipefail
cd "$(dirname "$0")/.."
scene=${1:-../shared/scenes/cloud_sky.toml}
spp=${2:-256}
repeats=${3:-5}
bin=target/release/brume
cargo build --release -p brume-cli >/dev/null 2>&1
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

seconds() { # scene threads output -> render seconds
    "$bin" render "$1" --spp "$spp" --threads "$2" -o "$3" --stats-json 2>/dev/null |
        python3 -c 'import json, sys; print(json.load(sys.stdin)["render_seconds"])'
}

echo "scene $scene, $spp spp, $repeats repeats"
printf '%-8s %9s %9s %13s %9s %9s %11s\n' repeat "1 thread" "2 threads" "2 x 1 at once" speed-up ceiling efficiency
rows=()
for r in $(seq 1 "$repeats"); do
    t1=$(seconds "$scene" 1 "$tmp/a.exr")
    t2=$(seconds "$scene" 2 "$tmp/b.exr")
    seconds "$scene" 1 "$tmp/c.exr" >"$tmp/c.txt" &
    seconds "$scene" 1 "$tmp/d.exr" >"$tmp/d.txt"
    wait
    tp=$(python3 -c "print(max(float(open('$tmp/c.txt').read()), float(open('$tmp/d.txt').read())))")
    row=$(python3 -c "t1, t2, tp = $t1, $t2, $tp; print(f'{t1:9.2f} {t2:9.2f} {tp:13.2f} {t1 / t2:8.2f}x {2 * t1 / tp:8.2f}x {(t1 / t2) / (2 * t1 / tp):10.0%}')")
    printf '%-8s %s\n' "$r" "$row"
    rows+=("$t1 $t2 $tp")
done
printf '%s\n' "${rows[@]}" | python3 -c '
import statistics, sys
rows = [tuple(map(float, line.split())) for line in sys.stdin if line.strip()]
speed = statistics.median(t1 / t2 for t1, t2, _ in rows)
ceiling = statistics.median(2 * t1 / tp for t1, _, tp in rows)
eff = statistics.median((t1 / t2) / (2 * t1 / tp) for t1, t2, tp in rows)
print(f"median: speed-up {speed:.2f}x, machine ceiling {ceiling:.2f}x, efficiency against the ceiling {eff:.0%}")'
