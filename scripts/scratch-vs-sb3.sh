#!/usr/bin/env bash
# PPO from scratch (no imitation) at 10x10 without modules, dmfb beside stable-baselines3 on the
# Python port of the same environment, in one run: for each seed both trainers at once, one
# pinned core and one thread each, evaluated on 200 held-out tasks every 10 240 steps. Prints
# the first point of each curve with >= 99% greedy success and <= 1.01x shortest paths, and
# appends every point to the CSV (the format of models/comparisons/ppo-vs-sb3.csv).
#   scripts/scratch-vs-sb3.sh DMFB PYTHON CSV [SEEDS...]
# e.g. (libtorch build, see the README's Training section)
#   OMP_NUM_THREADS=1 scripts/scratch-vs-sb3.sh target/tch/release/dmfb python3 /tmp/s.csv 1 2 3
set -euo pipefail
dmfb=$1 python=$2 csv=$3
shift 3
seeds=${*:-1 2 3}
out=$(mktemp -d)
[ -s "$csv" ] || echo "trainer,size,modules,seed,steps,wall_s,success,path_ratio" > "$csv"
for s in $seeds; do
  OMP_NUM_THREADS=1 taskset -c 0 "$dmfb" train --size 10 --steps 204800 --seed "$s" \
    --eval-every 10240 --no-modules --out "$out/rl-$s.onnx" > "$out/dmfb-$s.log" 2>&1 &
  taskset -c 1 "$python" scripts/sb3_reference.py --size 10 --steps 204800 --seed "$s" \
    --threads 1 --eval-every 10240 --stop-at 0.99 --stop-path 1.01 --no-modules \
    --csv "$out/sb3-$s.csv" > "$out/sb3-$s.log" 2>&1 &
  wait
  tail -n +2 "$out/sb3-$s.csv" | awk -F, -v OFS=, '{print $1, 10, "no", $2, $3, $4, $5, $6}' >> "$csv"
  tail -n +2 "$out/rl-$s.curve.csv" |
    awk -F, -v OFS=, -v s="$s" '{print "dmfb", 10, "no", s, $1, $5, $3, $4}' >> "$csv"
done
awk -F, 'NR > 1 && $7 >= 0.99 && $8 <= 1.01 && !seen[$1 FS $4]++ {
  printf "%-18s seed %s: %6d steps, %7.1f s, success %.3f, path %.4f\n", $1, $4, $5, $6, $7, $8
}' "$csv"
