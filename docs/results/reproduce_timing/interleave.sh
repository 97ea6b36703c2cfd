#!/usr/bin/env bash
# Interleaved timings of `python -m benchmarks reproduce --no-sensitivity` at two commits: the
# figures of the README's "Two changes after 6d996f3" (wall clock and summary.json's elapsed_s,
# the load before each run). Scratch, not part of the package. From the repository's root:
#
#     bash docs/results/reproduce_timing/interleave.sh OLD NEW [PAIRS]
#
# e.g. `... a3b2e27 c252289 4` for the garbage-collection change, `... c252289 c91e8a0 5` for the
# forked plots. Each commit is checked out in a worktree under /tmp and run from there.
set -euo pipefail
old=$1; new=$2; pairs=${3:-5}
root=$(pwd); work=$(mktemp -d)
trap 'git -C "$root" worktree remove --force "$work/old" >/dev/null 2>&1 || true; git -C "$root" worktree remove --force "$work/new" >/dev/null 2>&1 || true; rm -rf "$work"' EXIT
git worktree add -q --detach "$work/old" "$old"
git worktree add -q --detach "$work/new" "$new"
# both share this checkout's oracle cache; one warm-up run each compiles its kernel (numba caches
# it beside the worktree's sources) and is not counted
run() { (cd "$work/$1" && python -m benchmarks reproduce --no-sensitivity --no-progress --cache-dir "$root/results/cache" --out "$2" >/dev/null); }
run old "$work/warm-old"; run new "$work/warm-new"
for i in $(seq 1 "$pairs"); do
  for side in old new; do
    load=$(cut -d' ' -f1 /proc/loadavg)
    start=$(date +%s.%N)
    run "$side" "$work/out-$side-$i"
    end=$(date +%s.%N)
    elapsed=$(python -c "import json,sys; print(round(json.load(open(sys.argv[1]))['elapsed_s'], 3))" "$work/out-$side-$i/summary.json")
    echo "$side $i wall $(python -c "print(round($end - $start, 3))") elapsed_s $elapsed load $load"
  done
done
cmp "$work/out-old-1/curves.csv" "$work/out-new-1/curves.csv" && echo "curves.csv the same at both commits"
