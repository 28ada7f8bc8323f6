#!/usr/bin/env bash
# Writes (or, with --check, compares) the headless outputs that must not change across a
# refactor: `dmfb sim --json` for every router and `dmfb eval --json` on three profiles, fixed seeds,
# and every router on the fabricated 6x6 chip with one electrode lowered (learning routers learn).
# Usage: scripts/golden.sh BINARY OUTDIR [--check]
set -euo pipefail
bin=$1; out=$2; check=${3:-}
routers="static adaptive oracle rl rl-raw rl-online rl-health rl-twin"
mkdir -p "$out"
status=0
emit() { # name, args...
  local name=$1; shift
  local got; got=$("$bin" "$@")
  if [ "$check" = --check ]; then
    if ! diff -q <(echo "$got") "$out/$name.json" >/dev/null; then echo "DIFFERS: $name"; status=1; else echo "same: $name"; fi
  else
    echo "$got" > "$out/$name.json"; echo "wrote $name"
  fi
}
for p in sim-10x10 sim-5x5 fabricated-6x6; do
  for r in $routers; do
    emit "sim-$p-$r" sim --profile "profiles/$p.toml" --router "$r" --tasks 30 --seed 7 --json
  done
  emit "eval-$p" eval --profile "profiles/$p.toml" --routers "${routers// /,}" --tasks 20 --seeds 2 --buckets 4 --seed 3 --json
done
# The paper's bench with electrode (3,4) at 150 Vpp: moves fail, so the learning routers learn.
for r in $routers; do
  emit "sim-fabricated-6x6-lowered-$r" sim --profile profiles/fabricated-6x6.toml --router "$r" --tasks 300 --seed 2 --lower 3,4:150 --json
done
exit $status
