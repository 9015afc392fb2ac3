#!/usr/bin/env bash
# Pack what the GPU machine lacks (warp, newton, usd-core, rsl-rl and their small dependencies) for
# the device tool, which carries at most 64 MiB per call *including this repo's tracked tree*
# (~27 MiB with the embedded data): three chunks of 32 MiB in .devpkgs/s1..s3 (ignored by git).
#
#   usage: scripts/device_pack.sh            (needs ../shared/device/pack.sh and network access)
#
# On the device, in three calls straight after one another (the machine is given back 30 s after a
# call), carrying .devpkgs/s1, then .devpkgs/s2, then .devpkgs/s3:
#   mkdir -p /tmp/stage && cp .devpkgs/s1/* /tmp/stage/
#   cp .devpkgs/s2/* /tmp/stage/
#   cp .devpkgs/s3/chunk.* /tmp/stage/ && bash .devpkgs/s3/install.sh && export PYTHONPATH=/tmp/site:$PWD && ...
# Left out against pack.sh's list: viser and its websockets/msgspec/zstandard (no viewer there),
# newton's tests and examples; added: pyvers (tensordict needs it, the device image lacks it).
set -euo pipefail
cd "$(dirname "$0")/.."
work=$(mktemp -d)
DEVICE_PKGS="warp-lang==1.19.0 newton==1.8.0 newton-usd-schemas rsl-rl-lib==5.5.1 usd-core==26.11 trimesh==5.2.5 \
tensordict pyvers GitPython gitdb smmap" bash ../shared/device/pack.sh "$work/pack" > /dev/null
mkdir -p "$work/site"
cat "$work"/pack/p*/chunk.* | xz -d | tar -C "$work/site" -xf -
rm -rf "$work/site/newton/tests" "$work/site/newton/examples"
find "$work/site" -name __pycache__ -type d -prune -exec rm -rf {} +
tar -C "$work/site" -cf - . | xz -T2 -9e > "$work/site.tar.xz"
rm -rf .devpkgs/s1 .devpkgs/s2 .devpkgs/s3 .devpkgs/s4
(cd "$work" && split -b 32M -d site.tar.xz chunk.)
i=0
for c in "$work"/chunk.*; do i=$((i+1)); mkdir -p ".devpkgs/s$i"; mv "$c" ".devpkgs/s$i/"; done
cat > ".devpkgs/s$i/install.sh" <<'INNER'
set -e
mkdir -p /tmp/site
cat /tmp/stage/chunk.* | xz -d | tar -C /tmp/site -xf -
echo "installed into /tmp/site: $(ls /tmp/site | grep -c dist-info) packages"
INNER
grep -qxF "/.devpkgs/" .git/info/exclude 2>/dev/null || echo "/.devpkgs/" >> .git/info/exclude
rm -rf "$work"
sed -i "\#${work}#d" .git/info/exclude  # pack.sh notes its output folder there
du -sh .devpkgs/s*
echo "$i chunk(s) in .devpkgs/s1..s$i (git's tracked tree: $(git ls-files -z | xargs -0 du -cb | tail -1 | cut -f1) bytes)"
