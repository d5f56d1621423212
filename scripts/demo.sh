#!/usr/bin/env bash
# The main job on the bundled sample (called by `scripts/setup.sh demo` after the
# build). It grows with every capability of the system.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
BIN=build/bin

echo "== 1. Live sensing over DDS: three real ILC phone walks (data/sample/ilc) replayed at 4x"
echo "==    as three devices; a monitor component validates and summarises every sample."
"$BIN/emloc_launch" launch_configs/demo.yaml

echo
echo "== 2. The map file: a SYNTHETIC map (random points and descriptors, no real data),"
echo "==    written with checksummed chunks, then summarised. Real maps come from emloc_map build."
TMP="$(mktemp -d)"
trap 'rm -rf "$TMP"' EXIT
"$BIN/emloc_map" synth --nodes 200 --points 20000 "$TMP/synthetic.emloc"
"$BIN/emloc_map" info "$TMP/synthetic.emloc"
