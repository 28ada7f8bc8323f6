#!/usr/bin/env bash
# PPO training throughput, dmfb (cargo bench --bench train) beside stable-baselines3 on the
# Python port of the same environment, same settings, one after the other in one run:
#   scripts/train-vs-sb3.sh [PYTHON] [CARGO FLAGS]   (PYTHON with stable-baselines3 installed)
# e.g. scripts/train-vs-sb3.sh python3 --features train-tch   (LIBTORCH_USE_PYTORCH=1, and
# torch's lib folder on LD_LIBRARY_PATH: see Cargo.toml's train-tch). Both use OMP_NUM_THREADS
# threads (default 2); to race on one core: OMP_NUM_THREADS=1 taskset -c 1 scripts/train-vs-sb3.sh ...
set -euo pipefail
threads=${OMP_NUM_THREADS:-2}
export OMP_NUM_THREADS=$threads
cd "$(dirname "$0")/.."
python=${1:-python3}
shift || true
cargo bench --locked --bench train "$@" 2>/dev/null | grep '^train/\|^minibatch/'
# The same step counts as the bench: a warm-up iteration, then 3 (10x10) or 1 (30x30).
"$python" scripts/sb3_reference.py --size 10 --steps 4096 --eval-every 0 --threads "$threads" 2>/dev/null | tail -1
"$python" scripts/sb3_reference.py --size 30 --steps 2048 --eval-every 0 --threads "$threads" 2>/dev/null | tail -1
