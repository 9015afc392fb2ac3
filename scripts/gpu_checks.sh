#!/usr/bin/env bash
# The CUDA checks and GPU benchmarks (run on the GPU machine). Stages run in the order given, each
# under its own time limit; the logs and the benchmarks' JSON end up in OUTDIR/results-<time>.tgz.
#   usage: scripts/gpu_checks.sh OUTDIR STAGE...
#   stages: tests | step | sdm | train:ENVS[:ITERATIONS[:EVAL_EVERY[:EVAL_FROM]]]
set -uo pipefail
dest=${1:?out dir}; shift
out=/tmp/gpu_checks/$(date +%H%M%S)
mkdir -p "$out" "$dest"
export PYTHONUNBUFFERED=1
PY=${PY:-$(command -v python || command -v python3)}
nvidia-smi --query-gpu=name,memory.total,clocks.max.sm,driver_version --format=csv > "$out/gpu.txt" 2>&1
for stage in "$@"; do
  echo "=== $stage $(date +%T)"
  case $stage in
    tests) timeout 200 "$PY" -m pytest -q -s -rs tests/gpu -p no:cacheprovider 2>&1 | tee "$out/gpu_tests.log" ;;
    step) timeout 170 "$PY" benchmarks/bench_step.py --device cuda:0 --worlds 1000 10000 100000 1000000 --policy \
            2>&1 | tee "$out/bench_step.log" ;;
    sdm) timeout 240 "$PY" benchmarks/bench_sdm.py --device cuda:0 --worlds 10000 100000 \
            --tiles 64,64,64,256 64,32,128,256 128,32,64,256 2>&1 | tee "$out/bench_sdm.log" ;;
    train:*) IFS=: read -r _ envs iters every from <<< "$stage"
            timeout 540 "$PY" benchmarks/bench_train.py --device cuda:0 --envs "$envs" --iterations "${iters:-400}" \
              --eval-every "${every:-20}" --eval-from "${from:-0}" --episodes 1000 2>&1 | tee "$out/bench_train_$envs.log" ;;
    *) echo "unknown stage $stage" ;;
  esac
done
cp benchmarks/results/*cuda*.json "$out/" 2>/dev/null
tar -C "$out" -czf "$dest/results-$(basename "$out").tgz" . && ls -la "$dest"
exit 0
