#!/usr/bin/env bash
# Many devices against one server on this machine (issue 7): N robots (default 8), each publishing
# REAL corridor images at ~2 Hz (the bundled even frames 2..40, which the map never saw) with
# SIMULATED 50 Hz IMU, wheel odometry and 1 Hz WiFi (sensor_sim), each with its own localiser,
# in one "devices" process; one map_server + pose_matcher in a "server" process. A monitor counts
# what arrives on the reliable topics and times image -> match result.
#
#   bash scripts/load_test.sh [N] [--threads T] [--matchers M] [--features] [--out DIR]
#
# --matchers M: M pose_matcher processes with T workers each (default 1), splitting the devices
# between them over DDS (MatcherPresence; components/server/README.md "Several matchers").
# --features: the devices send SIFT features instead of images (MatchRequest.features); the
# features of the bundled frames are extracted ahead of the run (`emloc_map features`) and
# replayed, so the devices' extraction does not eat the server's cores.
#
# Prints: per device and over all devices the published vs received counts (images, WiFi scans,
# match requests vs results), image -> result latency p50/p95, localised share and error, and the
# CPU use of both processes (/usr/bin/time). Writes DIR/summary.json (the monitor's) and the logs.
# Needs a built tree (scripts/setup.sh). The set-up (config, processes) is scripts/load_harness.sh,
# shared with soak.sh: every device walks the same path with the same simulated world, so the
# matcher sees N independent request streams of the same difficulty.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
N=8
THREADS=2
MATCHERS=1
FEATURES_MODE=0
OUT=build/load_test
while [[ $# -gt 0 ]]; do
  case "$1" in
    --threads) THREADS="$2"; shift 2 ;;
    --features) FEATURES_MODE=1; shift ;;
    --matchers) MATCHERS="$2"; shift 2 ;;
    --out) OUT="$2"; shift 2 ;;
    -h|--help) sed -n '2,21p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    [0-9]*) N="$1"; shift ;;
    *) echo "load_test.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
if ! [[ "$N" =~ ^[0-9]+$ ]] || (( N < 1 || N > 64 )); then
  echo "load_test.sh: N must be 1..64, not '$N'" >&2; exit 2
fi
if ! [[ "$MATCHERS" =~ ^[0-9]+$ ]] || (( MATCHERS < 1 || MATCHERS > 16 )); then
  echo "load_test.sh: --matchers must be 1..16, not '$MATCHERS'" >&2; exit 2
fi
export HARNESS_MATCHERS="$MATCHERS"
# shellcheck source=scripts/load_harness.sh
source scripts/load_harness.sh
harness_prepare load_test.sh
MODE="images"
if (( FEATURES_MODE )); then harness_write_features; MODE="features (extracted ahead, replayed)"; fi
harness_write_config "$N" "$THREADS"

echo "== $N devices (real images ~2 Hz, simulated IMU 50 Hz / odometry / WiFi 1 Hz) against one server"
if (( MATCHERS > 1 )); then
  echo "== process (map_server + pose_matcher) and $((MATCHERS - 1)) more pose_matcher process(es), $THREADS worker"
  echo "== thread(s) each, splitting the devices; devices send $MODE; config $CONFIG"
else
  echo "== process (map_server + pose_matcher, $THREADS worker threads); devices send $MODE; config $CONFIG"
fi
rm -f "$OUT/summary.json"
harness_start_server
/usr/bin/time -f "%U %S %e" -o "$OUT/devices.time" "$BIN/emloc_launch" "$CONFIG" --process devices \
  > "$OUT/devices.log" 2>&1 || { echo "load_test.sh: the devices process failed; see $OUT/devices.log" >&2; tail -5 "$OUT/devices.log" >&2; exit 1; }
harness_stop_server

[[ -s "$OUT/summary.json" ]] || { echo "load_test.sh: no summary written; see $OUT/devices.log" >&2; exit 1; }
# Published counts from the simulators' "trace:" lines; received from the monitor's JSON.
python_bin=$(command -v python3 || true)
[[ -n "$python_bin" ]] || { cat "$OUT/summary.json"; exit 0; }
"$python_bin" - "$OUT" "$N" "$MATCHERS" <<'EOF'
import json, re, sys
out, n, matchers = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
summary = json.load(open(out + "/summary.json"))
published = {}
for line in open(out + "/devices.log", errors="replace"):
    m = re.search(r"(robot\d+)_sim.*trace: (\d+) IMU, (\d+) WiFi scans, (\d+) odometry, (\d+) images", line)
    if m:
        published[m.group(1)] = {"imu": int(m.group(2)), "wifi": int(m.group(3)), "images": int(m.group(5))}
def timing(name):
    # /usr/bin/time's last line: user s, system s, wall s [, minor page faults].
    # Returns (CPU s, wall s, minor page faults); NaN, NaN, 0 when the file is missing.
    try:
        lines = [f for f in open(out + "/" + name + ".time").read().split("\n") if f.strip()]
        values = lines[-1].split()
        return float(values[0]) + float(values[1]), float(values[2]), int(values[3]) if len(values) > 3 else 0
    except Exception:
        return float("nan"), float("nan"), 0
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
cs, es, server_faults = timing("server")
# Every matcher's last summary line: how many requests it answered (the split between them).
answered = {}
for k in range(1, matchers + 1):
    log = out + ("/server.log" if k == 1 else "/matcher%d.log" % k)
    for line in open(log, errors="replace"):
        m = re.search(r"summary: (\d+) requests, (\d+) answered", line)
        if m:
            answered[k] = int(m.group(2))
extra = []
for k in range(2, matchers + 1):
    c, e, f = timing("matcher%d" % k)
    extra.append((k, c, e))
    cs += c
    server_faults += f
cd, ed, _ = timing("devices")
print("  all: %d devices, %d images, %d WiFi scans, %d requests, %d results, %d fixes" % (
    a["devices"], a["images"], a["wifi"], a["requests"], a["results"], a["successes"]))
print("  image -> match result latency over all devices: p50 %s ms, p95 %s ms (%d requests)" % (
    a["latency_ms_p50"], a["latency_ms_p95"], a["latency_samples"]))
print("  reliable-topic samples missing (images + WiFi published but not received, requests without result): %d" % lost)
print("  invalid samples dropped by the monitor: %d" % summary["invalid_samples"])
print("  CPU: server%s %.1f s over %.1f s wall (%.0f %% of one core), devices %.1f s over %.1f s (%.0f %%); 2 cores = 200 %%" % (
    " + %d matcher processes" % (matchers - 1) if matchers > 1 else "",
    cs, es, 100 * cs / es if es else float("nan"), cd, ed, 100 * cd / ed if ed else float("nan")))
if matchers > 1:
    print("  answered per matcher (its last summary): " + ", ".join(
        "matcher%d %s" % (k, answered.get(k, "?")) for k in range(1, matchers + 1)) +
        "; CPU of the extra processes: " + ", ".join("matcher%d %.1f s" % (k, c) for k, c, e in extra))
# The wall time includes the start (3 s before the first image) and the drain (6 s idle before
# the monitor stops), so the share above understates the load while requests flow; per request:
print("  server CPU per answered request: %.1f ms (the whole server process: map_server, pose_matcher, DDS)" % (
    1000.0 * cs / a["results"] if a["results"] else float("nan")))
print("  server minor page faults per answered request: %.0f (%d in all)" % (
    server_faults / a["results"] if a["results"] else float("nan"), server_faults))
EOF
