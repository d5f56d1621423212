#!/usr/bin/env bash
# The main job on the bundled sample (called by `scripts/setup.sh demo` after the
# build). It grows with every capability of the system.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
BIN=build/bin
# The demo stays on this machine: Cyclone DDS on loopback only.
export CYCLONEDDS_URI="${CYCLONEDDS_URI:-file://$ROOT/launch_configs/cyclonedds_loopback.xml}"

echo "== 1. Live sensing over DDS: three real ILC phone walks (data/sample/ilc) replayed at 4x"
echo "==    as three devices; a monitor component validates and summarises every sample."
"$BIN/emloc_launch" launch_configs/demo.yaml

echo
echo "== 2. The map file: a SYNTHETIC map (random points and descriptors, no real data),"
echo "==    written with checksummed chunks, then summarised (real maps: emloc_map build, step 3)."
TMP="$(mktemp -d)"
trap 'rm -rf "$TMP"' EXIT
"$BIN/emloc_map" synth --nodes 200 --points 20000 "$TMP/synthetic.emloc"
"$BIN/emloc_map" info "$TMP/synthetic.emloc"

echo
echo "== 3. Image-only mapping: 8 real Middlebury templeRing views (data/sample/templeRing)"
echo "==    -> COLMAP (CPU) -> map file, then its summary (metric scale from two GT camera centres)."
mkdir -p "$TMP/temple"
cp data/sample/templeRing/*.png "$TMP/temple/"
"$BIN/emloc_map" build --images "$TMP/temple" --workspace "$TMP/ws" --out "$TMP/temple.emloc" \
  --max-features 4000 --scale known:templeR0013.png,templeR0015.png,0.15  # GT: 0.150 m apart
"$BIN/emloc_map" info "$TMP/temple.emloc"
