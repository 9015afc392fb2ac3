#!/usr/bin/env bash
# Make the embedded reference data: hull_drag wrench tables at the paper's sizes and the SDM
# trained on them with the paper's recipe (the defaults of `corl-warp sdm train`).
#
#   usage: scripts/make_reference_data.sh OUTDIR [--device cuda:0]
#
# Tables are deterministic by seed (linear 0, angular 1, coupled 2) and stored as float32 Parquet;
# the embedded tables in corl_warp/assets/data were made with this script on the project CPU machine and
# the SDM on a GPU (see README), and the SDM file records the SHA-256 of the exact tables it was
# trained on. Rerun = resume: the table sampler and the trainer both continue from their partial files.
set -euo pipefail
out=${1:?usage: $0 OUTDIR [--device DEV]}; shift
dev=("$@")
mkdir -p "$out"
py="python -m corl_warp.cli ${dev[*]}"
read -r n_lin n_ang n_cpl <<< "${REF_SIZES:-183000 90000 9125}"   # REF_SIZES / REF_EPOCHS: small trial runs
for spec in "linear $n_lin 0" "angular $n_ang 1" "coupled $n_cpl 2"; do
  set -- $spec
  f="$out/$1.parquet"
  [ -f "$f" ] && continue
  $py cfd sample --kind "$1" --n "$2" --seed "$3" --out "$out/$1.f64.parquet"
  python - "$out/$1.f64.parquet" "$f" <<'PY'
import sys, pandas as pd
df = pd.read_parquet(sys.argv[1])
cols = ["u", "v", "w", "p", "q", "r", "Fx", "Fy", "Fz", "Mx", "My", "Mz"]
df[cols] = df[cols].astype("float32")
df.to_parquet(sys.argv[2] + ".tmp", compression="zstd", index=False)
PY
  mv "$f.tmp" "$f" && rm "$out/$1.f64.parquet"
done
$py sdm train --linear "$out/linear.parquet" --angular "$out/angular.parquet" --out "$out/reference_sdm.pt" --epochs "${REF_EPOCHS:-200}"
