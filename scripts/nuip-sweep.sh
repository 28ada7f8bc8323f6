#!/usr/bin/env bash
# The NuIP must-show of issue 10: every router on the healthy fabricated 6x6 chip, then static,
# adaptive, rl-health and rl-twin with (3,4) driven at 150 Vpp over 20 seeds: completion, mean
# total cycles, and how many seeds route a droplet onto (3,4) again after the first failure there.
# Usage: scripts/nuip-sweep.sh [BIN]   (default target/release/dmfb)
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${1:-target/release/dmfb}
run() { "$bin" assay run protocols/nuip.toml --profile profiles/fabricated-6x6.toml --degrade-frac 0 --json "$@" 2>/dev/null || true; }
echo "healthy chip (seed 1):"
printf "  %-10s %9s %7s %13s\n" router completed cycles routing-tasks
for r in static adaptive oracle rl rl-raw rl-health rl-online rl-twin; do
  run --router "$r" --seed 1 | python3 -c "import json,sys; d=json.load(sys.stdin); print('  %-10s %9s %7d %13d' % ('$r', d['completed'], d['total_cycles'], d['routing_tasks']))"
done
echo "(3,4) at 150 Vpp, seeds 1-20:"
printf "  %-10s %9s %12s %14s %22s\n" router completed mean-cycles seeds-failing seeds-back-after-fail
for r in static adaptive rl-health rl-twin; do
  for s in $(seq 1 20); do run --router "$r" --seed "$s" --lower 3,4:150; echo; done | python3 -c "
import json,sys
rs=[json.loads(x) for x in sys.stdin.read().split('\n}\n') if x.strip() for x in [x+'\n}']]
done=sum(r['completed'] for r in rs); mean=sum(r['total_cycles'] for r in rs)/len(rs)
failed=sum(1 for r in rs if r['watch']['failures']>0); back=sum(1 for r in rs if r['watch']['visits_after_failure']>0)
print('  %-10s %6d/%-2d %12.1f %14d %22d' % ('$r', done, len(rs), mean, failed, back))"
done
