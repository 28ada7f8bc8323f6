#!/bin/bash
# Issue 13 (5): per router, the seeds (1-20, 100 tasks each, fabricated 6x6, (3,4) at 150 Vpp, no other wear)
# with a task after the first failure on (3,4) that crossed it though an equally short route avoided it.
# Usage: scripts/first-failure.sh [BINARY]
BIN=${1:-target/release/dmfb}
for r in static adaptive oracle rl-health rl-twin; do
  bad=0; tot=0; cyc=0; nf=0
  for s in $(seq 1 20); do
    j=$($BIN sim --profile profiles/fabricated-6x6.toml --router $r --degrade-frac 0 --tasks 100 --lower 3,4:150 --seed $s --json)
    n=$(echo "$j" | python3 -c 'import json,sys; v=json.load(sys.stdin); print(len(v.get("avoidable_crossings",[])), v["mean_cycles"], 0 if v.get("first_lowered_failure") is None else 1)')
    set -- $n
    [ "$1" -gt 0 ] && bad=$((bad+1)); tot=$((tot+$1)); cyc=$(python3 -c "print($cyc+$2)"); nf=$((nf+$3))
  done
  echo "$r seeds_with_avoidable_crossing=$bad total_avoidable=$tot mean_cycles=$(python3 -c "print(round($cyc/20,3))") seeds_with_failure=$nf"
done
