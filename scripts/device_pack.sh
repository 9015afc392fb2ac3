#!/usr/bin/env bash
# Pack what the GPU machine lacks (warp, newton, usd-core, rsl-rl and their small dependencies) for
# the device tool, which carries at most 64 MiB per call *including this repo's tracked tree*
# (37.5 MiB with the embedded data): chunks of what is left (about 25 MiB, 4 of them) in .devpkgs/s1..sN
# (ignored by git).
#
#   usage: scripts/device_pack.sh            (needs network access to PyPI)
#   DEVICE_PKGS="..." DEVPKGS_DIR=.devpkgs/NAME scripts/device_pack.sh   (another set into another folder,
#   e.g. the core without MuJoCo in fewer chunks, and MuJoCo alone for benchmarks/bench_peers.py)
#
# On the device, in N calls straight after one another (the machine is given back 30 s after a
# call), carrying .devpkgs/s1, then .devpkgs/s2, ... (the last one holds install.sh):
#   mkdir -p /tmp/stage && cp .devpkgs/s1/* /tmp/stage/
#   cp .devpkgs/s2/* /tmp/stage/   (and so on)
#   cp .devpkgs/sN/chunk.* /tmp/stage/ && bash .devpkgs/sN/install.sh && export PYTHONPATH=/tmp/site:$PWD && ...
# (a one-chunk set installs from where it was carried: bash DIR/s1/install.sh DIR/s1; sets add to /tmp/site)
# The device runs Python 3.12 on x86-64 Linux with torch, numpy, scipy, matplotlib, pandas,
# tensorboard and onnx already installed. Left out: viser and its websockets/msgspec/zstandard (no
# viewer there), newton's tests and examples, Warp's examples, tests and CPU compiler; added: pyvers
# (tensordict needs it, the device image lacks it), MuJoCo and MuJoCo Warp for benchmarks/bench_peers.py.
set -euo pipefail
cd "$(dirname "$0")/.."
work=$(mktemp -d)
dest=${DEVPKGS_DIR:-.devpkgs}
DEVICE_PKGS=${DEVICE_PKGS:-"warp-lang==1.20.1 newton==1.8.0 newton-usd-schemas rsl-rl-lib==6.1.0 usd-core==26.11 \
trimesh==5.2.5 tensordict pyvers GitPython gitdb smmap mujoco-core==4.1.0 mujoco-warp==4.1.0 absl-py etils"}
# shellcheck disable=SC2086  # DEVICE_PKGS is a list
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
  --platform manylinux2014_x86_64 --platform manylinux1_x86_64 -d "$work/whl" $DEVICE_PKGS
mkdir -p "$work/site"
python3 - "$work/site" "$work"/whl/*.whl <<'PY'
import sys, zipfile
for wheel in sys.argv[2:]:
    zipfile.ZipFile(wheel).extractall(sys.argv[1])
PY
rm -rf "$work/site/warp/examples" "$work/site/warp/tests" "$work/site/warp/bin/warp-clang.so"
rm -rf "$work/site/newton/tests" "$work/site/newton/examples"
find "$work/site" -name __pycache__ -type d -prune -exec rm -rf {} +
tar -C "$work/site" -cf - . | xz -T2 -9e > "$work/site.tar.xz"
rm -rf "$dest"/s[0-9]*
# each call carries one chunk beside the tracked tree: a chunk takes what the 64 MiB of a call leaves, less
# 6 MiB for the tree to grow (new benchmark results) before the chunks must be made again
tree=$(git ls-files -z | xargs -0 du -cb | tail -1 | cut -f1)
chunk=$((64 * 1048576 - tree - 6 * 1048576))
[ "$chunk" -gt 4194304 ] || { echo "the tracked tree ($tree bytes) leaves no room for a chunk" >&2; exit 1; }
(cd "$work" && split -b "$chunk" -d site.tar.xz chunk.)
i=0
for c in "$work"/chunk.*; do i=$((i+1)); mkdir -p "$dest/s$i"; mv "$c" "$dest/s$i/"; done
cat > "$dest/s$i/install.sh" <<'INNER'
set -e
mkdir -p /tmp/site
cat "${1:-/tmp/stage}"/chunk.* | xz -d | tar -C /tmp/site -xf -
echo "installed into /tmp/site: $(ls /tmp/site | grep -c dist-info) packages"
INNER
grep -qxF "/.devpkgs/" .git/info/exclude 2>/dev/null || echo "/.devpkgs/" >> .git/info/exclude
rm -rf "$work"
du -sh "$dest"/s[0-9]*
echo "$i chunk(s) in $dest/s1..s$i (git's tracked tree: $(git ls-files -z | xargs -0 du -cb | tail -1 | cut -f1) bytes)"
