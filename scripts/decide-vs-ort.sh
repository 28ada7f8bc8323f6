#!/usr/bin/env bash
# Decision latency of the shipped single-droplet policies, dmfb (native, and tract) beside
# onnxruntime (1 thread), on the same files and the same pinned core, in one run:
#   scripts/decide-vs-ort.sh [PYTHON]        (PYTHON needs onnxruntime and numpy)
set -euo pipefail
cd "$(dirname "$0")/.."
python=${1:-python3}
core=$(( $(nproc) - 1 ))
cargo bench --locked --bench decide --no-run >/dev/null 2>&1
out=$(mktemp)
taskset -c "$core" cargo bench --locked --bench decide -- 'decide_(native|tract)/' \
  --warm-up-time 1 --measurement-time 3 2>/dev/null | grep -E "time:" >"$out"
mean_us() { # criterion's middle estimate for GROUP/SIZE, in µs
  awk -v id="$1" '$1 == id { v = $5; u = $6; if (u == "ms") v *= 1000; if (u == "ns") v /= 1000; print v }' "$out"
}
printf '| size | dmfb (native) | tract | onnxruntime | native / onnxruntime | tract / onnxruntime |\n'
printf '|---|---|---|---|---|---|\n'
for size in 10x10 20x20 30x30 35x35; do
  ort_ms=$(taskset -c "$core" "$python" scripts/bench_ort.py "models/rl-$size.onnx" | sed -E 's/.*onnxruntime ([0-9.]+) ms \(1 thread\).*/\1/')
  native=$(mean_us "decide_native/$size")
  tract=$(mean_us "decide_tract/$size")
  awk -v s="$size" -v n="$native" -v t="$tract" -v o="$ort_ms" 'BEGIN {
    o *= 1000; printf "| %s | %.1f µs | %.1f µs | %.1f µs | %.2f× | %.2f× |\n", s, n, t, o, n / o, t / o }'
done
rm -f "$out"
