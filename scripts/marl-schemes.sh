#!/bin/bash
# Issue 11's Fig. 10 comparison: concurrent (one policy per agent) against shared (one policy for
# both) PPO on 10x10 games of 2 droplets, both started from the single-droplet rl-10x10 checkpoint
# the shipped teams started from (models/warm-start/: the rl-10x10 of before 2026-12-20),
# run side by side (one core each). Writes both curves into one CSV with a scheme column.
# Usage: scripts/marl-schemes.sh [BINARY] [STEPS] [OUT.csv]
BIN=${1:-target/release/dmfb}; STEPS=${2:-40960}; OUT=${3:-models/comparisons/marl-10x10-2-schemes.csv}
DIR=$(mktemp -d)
for s in concurrent shared; do
  taskset -c $([ $s = concurrent ] && echo 0 || echo 1) "$BIN" train --size 10 --agents 2 --scheme $s \
    --steps "$STEPS" --eval-every 5120 --warm-start models/warm-start/rl-10x10.2026-12-12.ckpt.safetensors \
    --out "$DIR/$s/marl.json" > "$DIR/$s.log" 2>&1 &
done
wait
{
  echo "scheme,$(head -1 "$DIR/concurrent/marl.curve.csv")"
  for s in concurrent shared; do tail -n +2 "$DIR/$s/marl.curve.csv" | sed "s/^/$s,/"; done
} > "$OUT"
cat "$OUT"
