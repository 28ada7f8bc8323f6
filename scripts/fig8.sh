#!/bin/bash
# The paper's Fig. 8 (mean cycles per task as the chip wears, 50% of electrodes degrading) for
# the seven single-droplet routers at 5x5, 10x10, 20x20 and 30x30, with the shipped models;
# models/comparisons/fig8.md holds the tables it gave. Each size is one `dmfb eval` (its routers
# run in parallel threads on the same seeded tasks and wear); at 30x30 rl-online's PPO updates and
# rl-twin's rounds take about 2 hours of a core each (the other sizes: minutes to half an hour).
# Usage: scripts/fig8.sh [BINARY] [OUT_DIR] [SIZES...]   (defaults: target/release/dmfb, fig8, 5 10 20 30)
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
BIN=${1:-$ROOT/target/release/dmfb}
OUT=${2:-fig8}
shift $(( $# < 2 ? $# : 2 ))
SIZES=${*:-5 10 20 30}
ROUTERS=static,adaptive,oracle,rl,rl-online,rl-health,rl-twin
mkdir -p "$OUT"
for n in $SIZES; do
  case $n in
    5) extra=(--tasks 6000 --seeds 2 --buckets 4) ;;
    *) extra=(--tasks 10000 --seeds 1) ;;
  esac
  echo "== ${n}x${n} -> $OUT/fig8-${n}x${n}.txt" >&2
  "$BIN" eval --profile "$ROOT/profiles/sim-${n}x${n}.toml" --routers "$ROUTERS" "${extra[@]}" \
    | tee "$OUT/fig8-${n}x${n}.txt"
done
