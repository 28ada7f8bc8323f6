#!/bin/bash
# Issue 11's multi-droplet table: makespan by chip-age bucket, completion, refusals and violations for
# static (id order), adaptive, space-time, rl, rl-health and marl on 10x10 and 20x20 with 2 and 3
# droplets, 10% degrading electrodes. Usage: scripts/games-eval.sh [BINARY] [GAMES] [EXTRA EVAL FLAGS]
BIN=${1:-target/release/dmfb}; GAMES=${2:-10000}; shift 2 2>/dev/null
for p in sim-10x10 sim-20x20; do
  for a in 2 3; do
    "$BIN" eval --profile profiles/$p.toml --agents $a --routers static,adaptive,space-time,rl,rl-health,marl \
      --tasks "$GAMES" --seeds 1 --buckets 5 --degrade-frac 0.1 "$@"
    echo
  done
done
