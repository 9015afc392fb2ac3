#!/usr/bin/env bash
# The shipped OpenFOAM data set of the reference vehicle (docs/cfd.md): 150 linear, 80 angular and
# 40 coupled cases at mesh level 3, in OUT/{linear,angular,coupled} (default corl_warp/assets/data/cfd).
# Resumable: rerun the same command after an interruption; finished cases are never run again.
# A first pass takes a share of each kind, so that a partial data set already has all three.
#   scripts/make_cfd_data.sh [OUT]        (WORKERS=K solvers at once, default 1)
set -uo pipefail
OUT=${1:-corl_warp/assets/data/cfd}
W=${WORKERS:-1}
run() {  # kind n seed [extra args]; exit status 4 (some cases failed) does not stop the script
    python -m corl_warp.cli cfd run --kind "$1" --n "$2" --seed "$3" --out "$OUT/$1" --workers "$W" --level 3 "${@:4}"
    rc=$?
    if [ $rc -ne 0 ] && [ $rc -ne 4 ]; then exit $rc; fi
}
run linear 150 0 --first 30
run angular 80 1 --first 16
run coupled 40 2 --first 8
run linear 150 0
run angular 80 1
run coupled 40 2
