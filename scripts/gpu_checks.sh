#!/usr/bin/env bash
# The CUDA checks and GPU benchmarks, in one run (used on the GPU machine; writes to $OUT).
#   usage: scripts/gpu_checks.sh SDM_WEIGHTS OUTDIR
set -uo pipefail
w=${1:?SDM weights}; out=${2:?out dir}
mkdir -p "$out"
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total,clocks.max.sm --format=csv | tee "$out/gpu.txt"
timeout 240 python -m pytest -q -s tests/gpu -p no:cacheprovider 2>&1 | tee "$out/gpu_tests.log"
timeout 150 python benchmarks/bench_sdm.py --device cuda:0 --worlds 10000 100000 --weights "$w" 2>&1 | tee "$out/bench_sdm.log"
timeout 200 python benchmarks/bench_step.py --device cuda:0 --worlds 1000 10000 100000 1000000 --policy --weights "$w" 2>&1 | tee "$out/bench_step.log"
cp benchmarks/results/*.json "$out/" 2>/dev/null
exit 0
