#!/usr/bin/env bash
# Many devices against one server on this machine (issue 7): N robots (default 8), each publishing
# REAL corridor images at ~2 Hz (the bundled even frames 2..40, which the map never saw) with
# SIMULATED 50 Hz IMU, wheel odometry and 1 Hz WiFi (sensor_sim), each with its own localiser,
# in one "devices" process; one map_server + pose_matcher in a "server" process. A monitor counts
# what arrives on the reliable topics and times image -> match result.
#
#   bash scripts/load_test.sh [N] [--threads T] [--out DIR]
#
# Prints: per device and over all devices the published vs received counts (images, WiFi scans,
# match requests vs results), image -> result latency p50/p95, localised share and error, and the
# CPU use of both processes (/usr/bin/time). Writes DIR/summary.json (the monitor's) and the logs.
# Needs a built tree (scripts/setup.sh). Every device walks the same path with the same simulated
# world (seed 7, the map's fingerprints; starts staggered by 125 ms), so the
# matcher sees 8 independent request streams of the same difficulty.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
BIN=build/bin
N=8
THREADS=2
OUT=build/load_test
while [[ $# -gt 0 ]]; do
  case "$1" in
    --threads) THREADS="$2"; shift 2 ;;
    --out) OUT="$2"; shift 2 ;;
    -h|--help) sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    [0-9]*) N="$1"; shift ;;
    *) echo "load_test.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
if ! [[ "$N" =~ ^[0-9]+$ ]] || (( N < 1 || N > 64 )); then
  echo "load_test.sh: N must be 1..64, not '$N'" >&2; exit 2
fi
for tool in emloc_launch emloc_map; do
  [[ -x "$BIN/$tool" ]] || { echo "load_test.sh: $BIN/$tool missing: run bash scripts/setup.sh first" >&2; exit 1; }
done
export CYCLONEDDS_URI="${CYCLONEDDS_URI:-file://$ROOT/launch_configs/cyclonedds_loopback.xml}"
mkdir -p "$OUT"
OUT="$(cd "$OUT" && pwd)"
MAP="$OUT/corridor_sim.emloc"
"$BIN/emloc_map" simulate-sidechannels --map data/sample/corridor_floor1/corridor_map.emloc \
  --out "$MAP" --metres-per-unit 5 --seed 7 > "$OUT/simulate.log"

CONFIG="$OUT/load_test.yaml"
SAMPLE="$ROOT/data/sample/corridor_floor1"
{
  echo "# Written by scripts/load_test.sh: $N simulated robots (real images) against one server."
  echo "launch:"
  echo "  shutdown_timeout_s: 5"
  echo "components:"
  echo "  map_server: {type: map_server, process: server, parameters: {map: $MAP}}"
  echo "  pose_matcher:"
  echo "    type: pose_matcher"
  echo "    process: server"
  echo "    parameters: {map: $MAP, threads: $THREADS, max_features: 4096, summary_period_s: 5}"
  devices=""
  for i in $(seq 1 "$N"); do
    d="robot$i"
    devices="$devices${devices:+, }$d"
    echo "  ${d}_sim:"
    echo "    type: sensor_sim"
    echo "    device_id: $d"
    echo "    process: devices"
    echo "    parameters: {colmap_model: $SAMPLE/reference, align_to_map: $MAP, metres_per_unit: 5.0,"
    echo "                 kind: robot, walk_speed_mps: 0.8, seed: 7, wifi_interval_s: 1.0,"
    echo "                 image_dir: $SAMPLE, images_every: 2, image_offset: 1, ground_truth_frame: world,"
    echo "                 start_delay_ms: $((3000 + 125 * i))}"
    echo "  ${d}_localizer:"
    echo "    type: localizer"
    echo "    device_id: $d"
    echo "    process: devices"
    echo "    parameters: {map: $MAP, metres_per_unit: 5.0, camera: true, propose_k: 5, fix_valid_s: 3.0,"
    echo "                 match_timeout_s: 10.0}"
  done
  echo "  monitor:"
  echo "    type: localization_monitor"
  echo "    process: devices"
  echo "    parameters: {devices: [$devices], metres_per_unit: 5.0, report_period_ms: 0,"
  echo "                 shutdown_when_idle_s: 6.0, summary_json: $OUT/summary.json}"
} > "$CONFIG"

echo "== $N devices (real images ~2 Hz, simulated IMU 50 Hz / odometry / WiFi 1 Hz) against one server"
echo "== process (map_server + pose_matcher, $THREADS worker threads); config $CONFIG"
rm -f "$OUT/summary.json"
/usr/bin/time -f "%U %S %e" -o "$OUT/server.time" "$BIN/emloc_launch" "$CONFIG" --process server \
  > "$OUT/server.log" 2>&1 &
SERVER=$!
# /usr/bin/time does not forward signals: stop the emloc_launch it runs.
stop_server() { pkill -INT -P "$SERVER" 2>/dev/null || true; }
trap stop_server EXIT
sleep 2
/usr/bin/time -f "%U %S %e" -o "$OUT/devices.time" "$BIN/emloc_launch" "$CONFIG" --process devices \
  > "$OUT/devices.log" 2>&1 || { echo "load_test.sh: the devices process failed; see $OUT/devices.log" >&2; tail -5 "$OUT/devices.log" >&2; exit 1; }
stop_server
wait $SERVER 2>/dev/null || true
trap - EXIT

[[ -s "$OUT/summary.json" ]] || { echo "load_test.sh: no summary written; see $OUT/devices.log" >&2; exit 1; }
# Published counts from the simulators' "trace:" lines; received from the monitor's JSON.
python_bin=$(command -v python3 || true)
[[ -n "$python_bin" ]] || { cat "$OUT/summary.json"; exit 0; }
"$python_bin" - "$OUT" "$N" <<'EOF'
import json, re, sys
out, n = sys.argv[1], int(sys.argv[2])
summary = json.load(open(out + "/summary.json"))
published = {}
for line in open(out + "/devices.log", errors="replace"):
    m = re.search(r"(robot\d+)_sim.*trace: (\d+) IMU, (\d+) WiFi scans, (\d+) odometry, (\d+) images", line)
    if m:
        published[m.group(1)] = {"imu": int(m.group(2)), "wifi": int(m.group(3)), "images": int(m.group(5))}
def cpu(name):
    try:
        u, s, e = map(float, open(out + "/" + name + ".time").read().split()[-3:])
        return u + s, e
    except Exception:
        return float("nan"), float("nan")
lost = 0
print("  %-8s %9s %9s %11s %8s %8s %8s %8s %9s" % ("device", "images", "wifi", "req/res", "fixes", "lat_p50", "lat_p95", "loc%", "err_loc_m"))
for dev in sorted(summary["devices"], key=lambda d: int(d[5:])):
    r = summary["devices"][dev]
    p = published.get(dev, {})
    lost += max(0, p.get("images", 0) - r["images"]) + max(0, p.get("wifi", 0) - r["wifi"]) + max(0, r["requests"] - r["results"])
    loc = 100.0 * r["poses_localized"] / r["poses"] if r["poses"] else float("nan")
    print("  %-8s %4d/%-4d %4d/%-4d %5d/%-5d %8d %8s %8s %8.1f %9s" % (
        dev, r["images"], p.get("images", -1), r["wifi"], p.get("wifi", -1), r["requests"], r["results"],
        r["successes"], r["latency_ms_p50"], r["latency_ms_p95"], loc, r["median_error_localized_m"]))
a = summary["all"]
cs, es = cpu("server")
cd, ed = cpu("devices")
print("  all: %d devices, %d images, %d WiFi scans, %d requests, %d results, %d fixes" % (
    a["devices"], a["images"], a["wifi"], a["requests"], a["results"], a["successes"]))
print("  image -> match result latency over all devices: p50 %s ms, p95 %s ms (%d requests)" % (
    a["latency_ms_p50"], a["latency_ms_p95"], a["latency_samples"]))
print("  reliable-topic samples missing (images + WiFi published but not received, requests without result): %d" % lost)
print("  invalid samples dropped by the monitor: %d" % summary["invalid_samples"])
print("  CPU: server %.1f s over %.1f s wall (%.0f %% of one core), devices %.1f s over %.1f s (%.0f %%); 2 cores = 200 %%" % (
    cs, es, 100 * cs / es if es else float("nan"), cd, ed, 100 * cd / ed if ed else float("nan")))
EOF
