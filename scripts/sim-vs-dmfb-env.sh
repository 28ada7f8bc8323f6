#!/usr/bin/env bash
# Simulator steps/s beside the authors' DMFB-Env, both pinned to the same core, in one run:
#   scripts/sim-vs-dmfb-env.sh DMFB_ENV_CHECKOUT [PYTHON]
# DMFB_ENV_CHECKOUT holds dmfb_env/envs/dmfb.py; PYTHON needs numpy and gym 0.26.
set -euo pipefail
cd "$(dirname "$0")/.."
checkout=${1:?usage: scripts/sim-vs-dmfb-env.sh DMFB_ENV_CHECKOUT [PYTHON]}
python=${2:-python3}
core=$(( $(nproc) - 1 ))
cargo bench --locked --bench sim_steps --no-run >/dev/null 2>&1
taskset -c "$core" cargo bench --locked --bench sim_steps -- --warm-up-time 1 --measurement-time 4 2>&1 |
  grep -E "^env_steps|thrpt" | grep -v "%" || true
taskset -c "$core" "$python" scripts/bench_dmfb_env.py "$checkout" 3 2>/dev/null | grep DMFB-Env
