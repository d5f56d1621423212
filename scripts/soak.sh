#!/usr/bin/env bash
# Soak test: the load test's N devices against one server (scripts/load_harness.sh) for MINUTES,
# every sensor_sim walking its path back and forth (`loop: true`) so the load never ends.
#
#   bash scripts/soak.sh MINUTES N [--out DIR] [--warmup-min W] [--threads T] [--features]
#
# --features: the devices send features extracted ahead of the run (load_test.sh --features).
#
# Every 10 s: the resident set (VmRSS, /proc/PID/status) and the CPU time used so far (user +
# system, /proc/PID/stat) of the server and the devices emloc_launch, the machine's busy share of
# all cores (/proc/stat: whatever else runs shows here), and a monitor record (counts per stream, image -> result latency, localised
# share). After MINUTES: SIGINT to the devices (the monitor stops last and waits up to 20 s for
# the answers to the last match requests), then to the server. Writes DIR/soak.json (series,
# loss, checks), DIR/soak.png (RSS, p50 / p95 latency and CPU over time; /usr/bin/python3 with Debian's
# python3-matplotlib, installed with apt-get when missing), the monitor's series.json and
# summary.json, and the logs. DIR defaults to build/soak, W to 5 minutes, T to 2.
#
# Checks, on the S = MINUTES - W minutes after the warm-up (windows shrink for short runs):
#   rss_growth      per process, median RSS of the last min(5, S/2) minutes / median RSS of the
#                   first min(1, S/2) minutes after warm-up - 1; passes when <= 0.05 for both
#   latency_p95     p95 over all devices' image -> result latencies of the last min(10, S/2)
#                   minutes / of the first min(10, S/2) minutes after warm-up - 1; passes
#                   within +-0.10
#   reliable_loss   over the whole run, published - received on the State-QoS (reliable)
#                   topics: images, WiFi scans, odometry (simulators' counts vs the monitor's),
#                   match requests (the monitor's vs the server's) and results (the server's
#                   answers vs the monitor's); passes at 0
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
usage_error() { echo "soak.sh: $1 (see --help)" >&2; exit 2; }
MINUTES=""
N=""
WARMUP=5
THREADS=2
FEATURES_MODE=0
OUT=build/soak
while [[ $# -gt 0 ]]; do
  case "$1" in
    -h|--help) sed -n '2,27p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    --features) FEATURES_MODE=1; shift ;;
    --out|--warmup-min|--threads)
      [[ $# -ge 2 ]] || usage_error "$1 needs a value"
      case "$1" in --out) OUT="$2" ;; --warmup-min) WARMUP="$2" ;; --threads) THREADS="$2" ;; esac
      shift 2 ;;
    -*) usage_error "unknown option '$1'" ;;
    *)
      if [[ -z "$MINUTES" ]]; then MINUTES="$1"; elif [[ -z "$N" ]]; then N="$1"; else usage_error "unexpected argument '$1'"; fi
      shift ;;
  esac
done
[[ -n "$MINUTES" && -n "$N" ]] || usage_error "MINUTES and N are required"
[[ "$MINUTES" =~ ^[0-9]+$ ]] && (( MINUTES >= 2 && MINUTES <= 1440 )) || usage_error "MINUTES must be 2..1440, not '$MINUTES'"
[[ "$N" =~ ^[0-9]+$ ]] && (( N >= 1 && N <= 64 )) || usage_error "N must be 1..64, not '$N'"
[[ "$WARMUP" =~ ^[0-9]+$ ]] && (( WARMUP < MINUTES )) || usage_error "--warmup-min must be an integer below MINUTES, not '$WARMUP'"
[[ "$THREADS" =~ ^[0-9]+$ ]] && (( THREADS >= 1 )) || usage_error "--threads must be >= 1, not '$THREADS'"

log() { printf '[soak] %s\n' "$*"; }
PYTHON=/usr/bin/python3
if ! "$PYTHON" -c "import matplotlib" 2>/dev/null; then
  # shellcheck source=scripts/packages.sh
  source scripts/packages.sh
  install_packages python3-matplotlib
fi

# shellcheck source=scripts/load_harness.sh
source scripts/load_harness.sh
harness_prepare soak.sh
HARNESS_NAME=soak
HARNESS_SHUTDOWN_TIMEOUT_S=30  # the teardown budget holds the monitor's 20 s drain
HARNESS_SIM_EXTRA="loop: true"
if (( FEATURES_MODE )); then harness_write_features; fi
HARNESS_MONITOR_PARAMETERS="summary_json: $OUT/summary.json, series_json: $OUT/series.json, series_period_s: 10, drain_s: 20"
harness_write_config "$N" "$THREADS"
rm -f "$OUT/summary.json" "$OUT/series.json" "$OUT/rss.tsv" "$OUT/soak.json" "$OUT/soak.png"

log "$N devices for $MINUTES min (warm-up $WARMUP min) against one server ($THREADS worker threads)$( (( FEATURES_MODE )) && echo ", sending features extracted ahead"); config $CONFIG"
harness_start_server
/usr/bin/time -f "%U %S %e" -o "$OUT/devices.time" "$BIN/emloc_launch" "$CONFIG" --process devices \
  > "$OUT/devices.log" 2>&1 &
DEVICES=$!
stop_all() {
  pkill -INT -P "$DEVICES" 2>/dev/null || true
  wait "$DEVICES" 2>/dev/null || true
  harness_signal_server
}
trap stop_all EXIT
SERVER_PID="" DEVICES_PID=""
for _ in 1 2 3 4 5; do
  sleep 1
  SERVER_PID=$(harness_child_pid "$SERVER") DEVICES_PID=$(harness_child_pid "$DEVICES")
  [[ -z "$SERVER_PID" || -z "$DEVICES_PID" ]] || break
done
[[ -n "$SERVER_PID" && -n "$DEVICES_PID" ]] || { echo "soak.sh: a process did not start; see $OUT/*.log" >&2; exit 1; }

rss_kb() { awk '/^VmRSS:/ { print $2 }' "/proc/$1/status" 2>/dev/null; }
# CPU seconds (user + system, all threads) a process has used: /proc/PID/stat fields 14 and 15,
# in clock ticks; the command name (field 2) may hold spaces, so count from after its ')'.
TICKS=$(getconf CLK_TCK)
cpu_s() { sed 's/^.*) //' "/proc/$1/stat" 2>/dev/null | awk -v hz="$TICKS" '{ printf "%.2f", ($12 + $13) / hz }'; }
# Busy and total jiffies of all cores (/proc/stat "cpu" line; idle + iowait count as idle).
machine_jiffies() { awk '/^cpu / { t = 0; for (i = 2; i <= NF; i++) t += $i; print t - $5 - $6, t }' /proc/stat; }
start=$SECONDS
start_real=$EPOCHREALTIME
end=$((start + 60 * MINUTES))
printf 't_s\tserver_kb\tdevices_kb\tserver_cpu_s\tdevices_cpu_s\tmachine_busy\n' > "$OUT/rss.tsv"
read -r busy0 total0 < <(machine_jiffies)
while (( SECONDS < end )); do
  s=$(rss_kb "$SERVER_PID") d=$(rss_kb "$DEVICES_PID")
  sc=$(cpu_s "$SERVER_PID") dc=$(cpu_s "$DEVICES_PID")
  [[ -n "$s" && -n "$d" && -n "$sc" && -n "$dc" ]] || { echo "soak.sh: a process ended early; see $OUT/server.log and $OUT/devices.log" >&2; exit 1; }
  read -r busy total < <(machine_jiffies)
  share=$(awk -v b=$((busy - busy0)) -v t=$((total - total0)) 'BEGIN { printf "%.3f", (t > 0 ? b / t : 0) }')
  busy0=$busy total0=$total
  # The time to a millisecond (bash's EPOCHREALTIME): CPU seconds over whole-second intervals
  # would dip or jump whenever the 10 s loop slipped a second.
  t=$(awk -v now="$EPOCHREALTIME" -v t0="$start_real" 'BEGIN { printf "%.3f", now - t0 }')
  printf '%s\t%s\t%s\t%s\t%s\t%s\n' "$t" "$s" "$d" "$sc" "$dc" "$share" >> "$OUT/rss.tsv"
  if (( (SECONDS - start) % 60 < 10 )); then log "$(( (SECONDS - start) / 60 )) min: RSS server $((s / 1024)) MiB, devices $((d / 1024)) MiB"; fi
  sleep 10
done
log "stopping the devices (SIGINT), then the server"
kill -INT "$DEVICES_PID"
wait "$DEVICES" || { echo "soak.sh: the devices process failed; see $OUT/devices.log" >&2; tail -5 "$OUT/devices.log" >&2; exit 1; }
harness_stop_server
trap - EXIT
[[ -s "$OUT/summary.json" && -s "$OUT/series.json" ]] || { echo "soak.sh: no monitor output; see $OUT/devices.log" >&2; exit 1; }

"$PYTHON" - "$OUT" "$MINUTES" "$N" "$WARMUP" "$THREADS" <<'EOF'
import json, os, re, statistics, sys
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt

out, minutes, n, warmup, threads = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
span = minutes - warmup
base_min, last_rss_min, lat_min = min(1.0, span / 2), min(5.0, span / 2), min(10.0, span / 2)
w0, end = 60.0 * warmup, 60.0 * minutes

rows = [l.split("\t") for l in open(out + "/rss.tsv").read().split("\n")[1:] if l]
rss = {"t_s": [float(r[0]) for r in rows], "server_kb": [int(r[1]) for r in rows], "devices_kb": [int(r[2]) for r in rows],
       "server_cpu_s": [float(r[3]) for r in rows], "devices_cpu_s": [float(r[4]) for r in rows],
       "machine_busy": [float(r[5]) for r in rows]}
# CPU use per sampling period, in cores (CPU seconds / wall seconds), per process.
cpu = {"t_s": rss["t_s"][1:]}
for proc in ("server", "devices"):
    c = rss[proc + "_cpu_s"]
    cpu[proc + "_cores"] = [round((c[i] - c[i - 1]) / max(1, rss["t_s"][i] - rss["t_s"][i - 1]), 3) for i in range(1, len(c))]
cpu["machine_busy"] = rss["machine_busy"][1:]
def mean_in(key, lo, hi):
    v = [x for t, x in zip(cpu["t_s"], cpu[key]) if lo <= t < hi]
    return round(statistics.mean(v), 3) if v else None
def median_in(key, lo, hi):
    v = [x for t, x in zip(rss["t_s"], rss[key]) if lo <= t < hi]
    return statistics.median(v) if v else None
growth = {}
for proc in ("server", "devices"):
    b = median_in(proc + "_kb", w0, w0 + 60 * base_min)
    l = median_in(proc + "_kb", end - 60 * last_rss_min, end + 1)
    growth[proc] = round(l / b - 1, 4) if b and l else None

# JSON Lines: a header, then one record per period (a torn last line of a killed run is skipped).
records = []
for line in open(out + "/series.json").read().splitlines()[1:]:
    try:
        records.append(json.loads(line))
    except ValueError:
        pass
lat = {"t_s": [r["t_s"] for r in records], "p50_ms": [r["all"]["latency_ms"]["p50"] for r in records],
       "p95_ms": [r["all"]["latency_ms"]["p95"] for r in records], "count": [r["all"]["latency_ms"]["count"] for r in records],
       "localized_share": [r["all"]["localized_share"] for r in records]}
def p95_in(lo, hi):
    # The records of periods that end inside [lo, hi): the monitor's clock starts at its
    # activation, a few seconds after the process's, which the minute-long windows absorb.
    v = sorted(x for r in records if lo < r["t_s"] <= hi for x in r["all"]["latency_ms"]["samples"])
    if not v:
        return None, 0
    k = 0.95 * (len(v) - 1)  # linear interpolation, as core::Quantile
    i = int(k)
    return round(v[i] + (v[min(i + 1, len(v) - 1)] - v[i]) * (k - i), 2), len(v)
first_p95, first_n = p95_in(w0, w0 + 60 * lat_min)
last_p95, last_n = p95_in(end - 60 * lat_min, end + 60)
# What each window had of the machine: a latency change with a CPU change beside it points at
# the load, not at EM-LOC.
cpu_windows = {}
for name, lo, hi in (("first", w0, w0 + 60 * lat_min), ("last", end - 60 * lat_min, end + 60)):
    cpu_windows[name] = {k: mean_in(k, lo, hi) for k in ("server_cores", "devices_cores", "machine_busy")}
lat_change = round(last_p95 / first_p95 - 1, 4) if first_p95 and last_p95 else None

summary = json.load(open(out + "/summary.json"))
published = {}
for line in open(out + "/devices.log", errors="replace"):
    m = re.search(r"(robot\d+)_sim.*published \d+ simulated samples over (\d+) lap\(s\): \d+ IMU, \d+ magnetic, "
                  r"(\d+) WiFi scans, (\d+) odometry, (\d+) images", line)
    if m:
        published[m.group(1)] = {"laps": int(m.group(2)), "wifi": int(m.group(3)), "odometry": int(m.group(4)), "images": int(m.group(5))}
server = None
for line in open(out + "/server.log", errors="replace"):
    m = re.search(r"pose_matcher.*summary: (\d+) requests, (\d+) answered", line)
    if m:
        server = {"requests": int(m.group(1)), "answered": int(m.group(2))}
loss = {"images": 0, "wifi": 0, "odometry": 0}
per_device = {}
for dev, r in summary["devices"].items():
    p = published.get(dev)
    per_device[dev] = {"published": p, "received": {k: r[k] for k in ("images", "wifi", "odometry")}}
    for k in ("images", "wifi", "odometry"):
        # Without a simulator's count the stream cannot be compared: no number, and no pass.
        loss[k] = loss[k] + p[k] - r[k] if p and loss[k] is not None else None
a = summary["all"]
loss["match_requests"] = a["requests"] - server["requests"] if server else None
loss["match_results"] = server["answered"] - a["results"] if server else None
total = None if None in loss.values() else sum(abs(v) for v in loss.values())

checks = {
    "rss_growth": {"server": growth["server"], "devices": growth["devices"], "limit": 0.05,
                   "baseline_window_min": [warmup, warmup + base_min], "last_window_min": [minutes - last_rss_min, minutes],
                   "pass": all(g is not None and g <= 0.05 for g in growth.values())},
    "latency_p95": {"first_ms": first_p95, "first_samples": first_n, "last_ms": last_p95, "last_samples": last_n,
                    "change": lat_change, "limit": 0.10, "first_window_min": [warmup, warmup + lat_min],
                    "last_window_min": [minutes - lat_min, minutes], "pass": lat_change is not None and abs(lat_change) <= 0.10},
    "reliable_loss": {"total": total, "pass": total == 0},
}
report = {
    "minutes": minutes, "devices": n, "warmup_min": warmup, "threads": threads,
    "definitions": {
        "rss_growth": "median VmRSS of the last window / median VmRSS of the first window after warm-up - 1, per process",
        "latency_p95": "p95 of every image -> match result latency (all devices) in the last window / in the first window after warm-up - 1",
        "reliable_loss": "sum of |published - received| over the run: images, wifi, odometry (sensor_sim's counts vs the monitor's), "
                         "match_requests (monitor - server received), match_results (server answered - monitor received)",
    },
    "checks": checks, "loss": loss, "unanswered_at_stop": a["requests"] - a["results"],
    "laps": {dev: p["laps"] for dev, p in published.items()}, "per_device": per_device, "server": server,
    "totals": {k: a[k] for k in ("images", "wifi", "odometry", "requests", "results", "successes")},
    "cpu_windows": cpu_windows, "rss": rss, "cpu": cpu, "latency": lat,
}
json.dump(report, open(out + "/soak.json", "w"), indent=2)

fig, (ax1, ax2, ax3) = plt.subplots(3, 1, sharex=True, figsize=(9, 8))
for proc in ("server", "devices"):
    ax1.plot([t / 60 for t in rss["t_s"]], [kb / 1024 for kb in rss[proc + "_kb"]], label=proc)
ax1.set_ylabel("RSS (MiB)")
ax1.legend()
ax2.plot([t / 60 for t in lat["t_s"]], lat["p95_ms"], label="p95 per 10 s")
ax2.plot([t / 60 for t in lat["t_s"]], lat["p50_ms"], label="p50 per 10 s")
ax2.set_ylabel("image -> result (ms)")
ax2.legend()
for proc in ("server", "devices"):
    ax3.plot([t / 60 for t in cpu["t_s"]], cpu[proc + "_cores"], label=proc)
cores = os.cpu_count() or 1
ax3.plot([t / 60 for t in cpu["t_s"]], [b * cores for b in cpu["machine_busy"]], label="whole machine (%d cores)" % cores, linestyle=":")
ax3.set_ylabel("CPU (cores)")
ax3.set_xlabel("minutes")
ax3.legend()
for ax in (ax1, ax2, ax3):
    ax.axvline(warmup, color="grey", linestyle="--")
fig.suptitle("soak: %d devices, %d min (warm-up %d min)" % (n, minutes, warmup))
fig.savefig(out + "/soak.png", dpi=100)

def fmt(v, spec):
    return "n/a" if v is None else spec % v
print("  RSS growth after warm-up: server %s, devices %s (limit 5 %%) -> %s" % (
    fmt(growth["server"], "%+.4f"), fmt(growth["devices"], "%+.4f"), "pass" if checks["rss_growth"]["pass"] else "FAIL"))
print("  p95 latency: first window %s ms, last window %s ms, change %s (limit +-10 %%) -> %s" % (
    fmt(first_p95, "%.1f"), fmt(last_p95, "%.1f"), fmt(lat_change, "%+.4f"), "pass" if checks["latency_p95"]["pass"] else "FAIL"))
for name in ("first", "last"):
    w = cpu_windows[name]
    print("  %s window CPU: server %s cores, devices %s cores, machine busy %s" % (
        name, fmt(w["server_cores"], "%.2f"), fmt(w["devices_cores"], "%.2f"), fmt(w["machine_busy"], "%.2f")))
print("  reliable-topic loss: %s %s -> %s" % (total, loss, "pass" if checks["reliable_loss"]["pass"] else "FAIL"))
print("  wrote %s/soak.json and %s/soak.png" % (out, out))
EOF
