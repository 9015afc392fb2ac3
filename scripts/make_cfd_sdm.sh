#!/usr/bin/env bash
# From the OpenFOAM sweep in DIR (default corl_warp/assets/data/cfd; scripts/make_cfd_data.sh): the mirrored
# training tables, the CFD SDM (corl_warp/assets/data/cfd_sdm.pt), hull_drag fit to the linear and angular
# cases (assets/models/hull_drag_cfd.toml) and the drag-model error table on the coupled cases
# (docs/drag_errors_cfd/). Recipe for a few hundred cases (docs/cfd.md): the paper's, trained on
# the cases and their mirror images in the hull's symmetry planes.
set -euo pipefail
D=${1:-corl_warp/assets/data/cfd}
cw() { python -m corl_warp.cli "$@"; }
mkdir -p "$D/sdm"
cw cfd mirror "$D/linear/wrench_table.parquet" --out "$D/sdm/linear_mirrored.parquet"
cw cfd mirror "$D/angular/wrench_table.parquet" --out "$D/sdm/angular_mirrored.parquet"
cw sdm train --linear "$D/sdm/linear_mirrored.parquet" --angular "$D/sdm/angular_mirrored.parquet" \
    --out corl_warp/assets/data/cfd_sdm.pt --fresh --no-progress
cw cfd fit-hull-drag --table "$D/linear/wrench_table.parquet" --table "$D/angular/wrench_table.parquet" \
    --out corl_warp/assets/models/hull_drag_cfd.toml
cw drag-errors --table "$D/coupled/wrench_table.parquet" --model assets/models/sdm_cfd.toml \
    --model assets/models/sdm.toml --model assets/models/hull_drag_cfd.toml --model assets/models/hull_drag.toml \
    --model assets/models/linear_sysid.toml --model assets/models/box.toml --out docs/drag_errors_cfd
