#!/usr/bin/env bash
# The main job on the bundled sample (called by `scripts/setup.sh demo` after the
# build). It grows with every capability of the system.
#
# Installed (the emloc-data package: <prefix>/bin/emloc_demo), it runs the same steps with the
# installed tools, configs and sample, in a scratch folder laid out like the source tree (its
# launch_configs/ copied, data/ linked to <prefix>/share/emloc/data, build/demo/ for the map it
# writes), so the configs' relative paths hold. EMLOC_DEMO_DIR names that folder (kept; it must
# be empty or made by an earlier demo); default: a temporary one, removed at the end.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
CLEANUP=()
trap 'rm -rf "${CLEANUP[@]}"' EXIT
if [ -d "$ROOT/share/emloc/launch_configs" ]; then
  BIN="$ROOT/bin"
  SHARE="$ROOT/share/emloc"
  if [ -n "${EMLOC_DEMO_DIR:-}" ]; then
    WORK="$EMLOC_DEMO_DIR"
    # Only an empty folder or one an earlier demo made: the demo replaces its launch_configs/
    # and data link, and never touches anything else of a user's.
    if [ -e "$WORK" ] && [ -n "$(ls -A "$WORK" 2>/dev/null)" ] && [ ! -f "$WORK/.emloc_demo" ]; then
      echo "emloc_demo: error: EMLOC_DEMO_DIR=$WORK is not empty and was not made by emloc_demo" >&2
      exit 2
    fi
    mkdir -p "$WORK"
  else
    WORK="$(mktemp -d)"
    CLEANUP+=("$WORK")
  fi
  touch "$WORK/.emloc_demo"
  rm -rf "$WORK/launch_configs" "$WORK/data"
  cp -r "$SHARE/launch_configs" "$WORK/launch_configs"
  ln -s "$SHARE/data" "$WORK/data"
  echo "== installed EM-LOC: tools in $BIN, configs and sample from $SHARE, work folder $WORK"
  ROOT="$WORK"
  cd "$ROOT"
else
  cd "$ROOT"
  BIN=build/bin
fi
# The demo stays on this machine: Cyclone DDS on loopback only.
export CYCLONEDDS_URI="${CYCLONEDDS_URI:-file://$ROOT/launch_configs/cyclonedds_loopback.xml}"

echo "== 1. Live sensing over DDS: three real ILC phone walks (data/sample/ilc) replayed at 4x"
echo "==    as three devices; a monitor component validates and summarises every sample."
"$BIN/emloc_launch" launch_configs/sensing.yaml

echo
echo "== 2. The map file: a SYNTHETIC map (random points and descriptors, no real data),"
echo "==    written with checksummed chunks, then summarised (real maps: emloc_map build, step 3)."
TMP="$(mktemp -d)"
CLEANUP+=("$TMP")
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

echo
echo "== 4. Live localisation over DDS, every component in one process (launch_configs/demo.yaml):"
echo "==    robot1: REAL corridor frames 2,4,..,40 at 2 Hz against the bundled corridor map (odd"
echo "==    frames of the 500-frame walk), with SIMULATED wheel odometry and WiFi (the corridor data"
echo "==    has no radio; map fingerprints simulated with the same seed; ASSUMED 5 m per map unit);"
echo "==    phone1: a REAL ILC walk, PDR on its IMU, the filter on a radio map of 8 other real walks"
echo "==    (emloc_map radio). Neither device has a map file: two map_servers serve the corridor map"
echo "==    and the radio map over DDS; one pose_matcher serves robot1; monitors print poses and a summary."
echo "==    Live view while it runs: http://127.0.0.1:8088/ (robot1 on the corridor map) and"
echo "==    http://127.0.0.1:8089/ (phone1); served by the monitors, on this machine only."
mkdir -p build/demo
"$BIN/emloc_map" simulate-sidechannels --map data/sample/corridor_floor1/corridor_map.emloc \
  --out build/demo/corridor_sim.emloc --metres-per-unit 5 --seed 7
"$BIN/emloc_map" radio --floor data/sample/ilc/site1_F3_map --out build/demo/site1_F3_map.emloc
"$BIN/emloc_launch" launch_configs/demo.yaml

echo
echo "== 5. A map from a recorded session (launch_configs/record_session.yaml): sensor_sim drives robot1"
echo "==    along the bundled corridor (REAL frames 1,3,..,39; SIMULATED wheel odometry, IMU,"
echo "==    magnetometer and WiFi: the corridor data has no sensors) and sensor_recorder writes what it"
echo "==    publishes over DDS into a session folder. emloc_map build --session runs SfM on its frames,"
echo "==    fits the metric scale to the recorded odometry and attaches the recorded WiFi and magnetometer"
echo "==    readings to the nodes as MEASURED fingerprints. A second recorded walk (record_query.yaml:"
echo "==    frames 2,4,..,40, other sensor noise, the same simulated world) then localises on it through"
echo "==    the shipped loop (replay of the localizer's and pose_matcher's libraries), beside the same map"
echo "==    with SIMULATED fingerprints; the truth is the simulator's (ASSUMED 5 m per reference unit)."
echo "==    20 frames over 7.6 m are little for SfM: the scale error and inliers printed say how good it is."
rm -rf build/sessions/robot1 build/sessions/robot1_query
"$BIN/emloc_launch" launch_configs/record_session.yaml
"$BIN/emloc_launch" launch_configs/record_query.yaml
rm -rf build/demo/session_ws
"$BIN/emloc_map" build --session build/sessions/robot1 --workspace build/demo/session_ws \
  --out build/demo/session_map.emloc --no-dense
"$BIN/emloc_map" info build/demo/session_map.emloc
"$BIN/emloc_eval" session --map build/demo/session_map.emloc --session build/sessions/robot1 \
  --localize build/sessions/robot1_query --world-seed 7
