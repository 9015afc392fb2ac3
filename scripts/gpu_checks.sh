#!/usr/bin/env bash
# The CUDA checks and GPU benchmarks (run on the GPU machine). Stages run in the order given, each
# under its own time limit; the logs and the benchmarks' JSON are written straight into OUTDIR/run-<time>/
# (so a call stopped by its time limit, or a machine taken back, still returns what was printed).
#   usage: scripts/gpu_checks.sh OUTDIR STAGE...
#   stages: tests[:PYTEST_K] | study:LIMIT_S[:JOBS[:EXTRA]] | step | peers | concurrent[:ENVS[:ITERATIONS[:JOBS,...[:mps]]]] | sdm | sdm-new (bf16 and held layer 1 only) | profile-sdm | ppo-host | train:ENVS[:ITERATIONS[:EVAL_EVERY[:EVAL_FROM[:SDM_MODE[:KEY=VALUE,...]]]]] | weights[:LIMIT_S]
#   (train: SEEDS="0 1 2" runs those seeds in turn and reports their median time to 90%)
#   (study: `corl-warp study` into /tmp/study, resumable across calls on a warm machine, under LIMIT_S;
#   EXTRA: more study options with ',' for ' ', e.g. --quick,--iterations,30; its report is copied to OUTDIR)
#   (weights: the reference SDM with the full default recipe, 200 epochs, resumable; the file is
#   copied to OUTDIR/reference_sdm.pt when done)
# Stage limits (s): tests 300 (170 cold before the bf16 test: kernel compilation), step 120 + 150, sdm 400 (each
# new tile configuration compiles for minutes), train 540 (TRAIN_LIMIT), weights 540: keep one device call's
# stages inside its 600 s.
set -uo pipefail
dest=${1:?out dir}; shift
out=$dest/run-$(date +%H%M%S)
mkdir -p "$out" "$dest"
export PYTHONUNBUFFERED=1
PY=${PY:-$(command -v python || command -v python3)}
nvidia-smi --query-gpu=name,memory.total,clocks.max.sm,driver_version --format=csv > "$out/gpu.txt" 2>&1
# a reference SDM made by an earlier 'weights' stage on this (warm) machine replaces the embedded one
use_new_weights() {
  if [ -f /tmp/ref/reference_sdm.pt ]; then
    cp /tmp/ref/reference_sdm.pt corl_warp/assets/data/reference_sdm.pt
    echo "using the new reference SDM: $(sha256sum corl_warp/assets/data/reference_sdm.pt)"
  fi
}
for stage in "$@"; do
  echo "=== $stage $(date +%T)"
  case $stage in
    tests|tests:*) k=${stage#tests}; k=${k#:}
            timeout 300 "$PY" -m pytest -q -s -rs tests/gpu -p no:cacheprovider ${k:+-k "$k"} 2>&1 \
              | tee -a "$out/gpu_tests.log" ;;
    study:*) IFS=: read -r _ lim jobs extra <<< "$stage"; t0=$SECONDS
            mkdir -p /tmp/study
            # shellcheck disable=SC2086  # extra is a list
            timeout "${lim:-540}" "$PY" -m corl_warp.cli study --device cuda:0 --jobs "${jobs:-8}" --out /tmp/study \
              ${extra//,/ } 2>&1 | grep -v "^it " | tee -a "$out/study.log"
            echo "study stage: $((SECONDS - t0)) s" | tee -a "$out/study.log" "$dest/study_times.txt"
            # the device returns at most 8 files, 2 folders down: report.md and results.json as they are, and
            # one archive with the report's figures and each cell's log (its iterations thinned) and result
            mkdir -p "$out/study" && cp /tmp/study/report.md /tmp/study/results.json "$out/study/" 2>/dev/null
            pack=$(mktemp -d); cp /tmp/study/report.* /tmp/study/*.png "$pack/" 2>/dev/null
            for c in /tmp/study/cells/*/; do
              [ -d "$c" ] || continue
              n=$(basename "$c"); mkdir -p "$pack/cells/$n"
              [ -f "$c/cell.log" ] && awk '/^it /{k++; if (k%50) next} {print}' "$c/cell.log" > "$pack/cells/$n/cell.log"
              cp "$c"/result.json "$c"/error.txt "$pack/cells/$n/" 2>/dev/null
            done
            tar -C "$pack" -czf "$out/study/study.tar.gz" . && rm -rf "$pack"
            ls /tmp/study/cells 2>/dev/null | wc -l ;;
    step) timeout 120 "$PY" benchmarks/bench_step.py --device cuda:0 --worlds 1000 10000 100000 1000000 --policy \
            --drag box linear sdm_baked 2>&1 | tee "$out/bench_step.log"
          timeout 150 "$PY" benchmarks/bench_step.py --device cuda:0 --worlds 1000 10000 100000 1000000 --policy \
            --drag sdm_mlp --steps 5 --repeat 3 2>&1 | tee "$out/bench_step_mlp.log" ;;
    peers) timeout 420 "$PY" benchmarks/bench_peers.py --device cuda:0 --worlds 10000 100000 1000000 2>&1 \
            | tee "$out/bench_peers.log" ;;
    concurrent|concurrent:*) IFS=: read -r _ envs iters jobs mps <<< "$stage"
            timeout "${CONCURRENT_LIMIT:-540}" "$PY" benchmarks/bench_concurrent.py --device cuda:0 --jobs $(echo ${jobs:-1,2,4,8} | tr , ' ') \
              --envs "${envs:-10000}" --iterations "${iters:-100}" ${mps:+--mps} --out /tmp/concurrent-$(date +%H%M%S) 2>&1 \
              | tee -a "$out/bench_concurrent.log" ;;
    sdm) timeout 400 "$PY" benchmarks/bench_sdm.py --device cuda:0 --worlds 10000 100000 \
            --tiles 32,64,64,128,1 --tile-precisions fp32 tf32 2>&1 | tee "$out/bench_sdm.log" ;;
    sdm-new) timeout "${SDM_LIMIT:-250}" "$PY" benchmarks/bench_sdm.py --device cuda:0 --worlds 10000 100000 --precisions bf16 \
            --tiles 32,64,64,128,1 --tile-precisions fp32 2>&1 | tee "$out/bench_sdm_new.log" ;;
    profile-sdm) # what limits the fused SDM kernel: Nsight Compute on one launch of the fp32 kernel at 10k worlds
            NCU=$(command -v ncu || ls /usr/local/cuda*/bin/ncu /opt/nvidia/nsight-compute/*/ncu 2>/dev/null | head -1)
            if [ -n "$NCU" ]; then
              timeout "${PROFILE_LIMIT:-300}" "$NCU" -k regex:sdm_mlp_tile --launch-skip 2 --launch-count 1 \
                --section SpeedOfLight --section Occupancy --section LaunchStats --section MemoryWorkloadAnalysis \
                --section ComputeWorkloadAnalysis "$PY" benchmarks/bench_sdm.py --device cuda:0 --worlds 10000 \
                --precisions fp32 --repeat 3 2>&1 | tee "$out/ncu_sdm.txt"
            else
              echo "no ncu on this machine; the fused bf16 kernel against torch instead"
              timeout "${PROFILE_LIMIT:-300}" "$PY" -m pytest -q -s -rs tests/gpu -p no:cacheprovider \
                -k "sdm_kernel_matches_torch and bf16" 2>&1 | tee -a "$out/gpu_tests.log"
            fi ;;
    ppo-host) # rsl-rl's own cost per iteration (no physics; default vs fused Adam); needs no Warp
            timeout 200 "$PY" benchmarks/bench_ppo_host.py --device cuda:0 --envs 4096 10000 2>&1 \
              | grep -v Warning | tee "$out/bench_ppo_host.log" ;;
    train:*) IFS=: read -r _ envs iters every from mode sets <<< "$stage"
            use_new_weights
            timeout "${TRAIN_LIMIT:-540}" "$PY" benchmarks/bench_train.py --device cuda:0 --envs "$envs" --iterations "${iters:-1200}" \
              --eval-every "${every:-25}" --eval-from "${from:-0}" --sdm-mode "${mode:-baked}" --episodes 1000 ${SEEDS:+--seeds $SEEDS} ${sets:+--set ${sets//,/ }} \
              2>&1 | awk '/^it /{n++; if (n%50) next} {print; fflush()}' | tee "$out/bench_train_$envs.log" ;;
    weights|weights:*) lim=${stage#weights}; lim=${lim#:}; mkdir -p /tmp/ref; t0=$SECONDS
            timeout "${lim:-540}" "$PY" -m corl_warp.cli --device cuda:0 sdm train --linear corl_warp/assets/data/linear.parquet \
              --angular corl_warp/assets/data/angular.parquet --out /tmp/ref/reference_sdm.pt --no-progress 2>&1 | tail -30
            echo "weights stage: $((SECONDS - t0)) s"
            ls -la /tmp/ref
            [ -f /tmp/ref/reference_sdm.pt.ckpt ] && "$PY" -c "import torch; print('checkpoint at epoch', \
              torch.load('/tmp/ref/reference_sdm.pt.ckpt', weights_only=True)['epoch'])"
            [ -f /tmp/ref/reference_sdm.pt ] && cp /tmp/ref/reference_sdm.pt "$dest/" ;;
    *) echo "unknown stage $stage" ;;
  esac
  find benchmarks/results -name '*cuda*.json' -newer "$out/gpu.txt" -exec cp {} "$out/" \;  # this run's JSON
done
ls -la "$out"
exit 0
