#!/usr/bin/env bash
# Round-trip latency of our DDS wrappers vs Cyclone's own ddsperf, same run,
# same machine, same payload size (1 KiB), reliable, two processes on loopback.
#
#   tests/benchmarks/dds_latency_vs_ddsperf.sh [build_dir] [ddsperf_seconds]
#
# ddsperf: `ddsperf -i D pong` and `ddsperf -i D -D S ping size 1k` (ping
# sends the next ping from its listener when the pong arrives; reliable,
# keep-last 1, KS topic whose 1024 bytes include seq and key). ddsperf prints
# one line per second with the median of that second, and what it prints is
# HALF the round trip (ddsperf.c records (t_now - t_ping) / 2 per pong); the
# median here is the count-weighted median of those per-second medians (first
# second dropped: discovery), doubled for the round trip.
# Ours: emloc_dds_latency_benchmark, echo in another process (emloc_dds_peer);
# p50 over every round trip. "listener" is the like-for-like variant (next
# ping from the pong callback, as ddsperf); "blocking" adds the hop to a
# waiting application thread. Both report round-trip times; one-way = RTT/2.
# ddsperf runs on its own domain id D (DDSPERF_DOMAIN, default 100 + pid % 100)
# and ours on D + 1, so that neither sees other users of the machine.
set -euo pipefail

script_dir="$(cd "$(dirname "$0")" && pwd)"
build_dir="${1:-${script_dir}/../../build}"
seconds="${2:-10}"
domain="${DDSPERF_DOMAIN:-$((100 + $$ % 100))}"
bench="${build_dir}/bin/emloc_dds_latency_benchmark"
[[ -x "${bench}" ]] || { echo "missing ${bench}: build target emloc_dds_latency_benchmark" >&2; exit 1; }
command -v ddsperf >/dev/null || { echo "ddsperf not found (apt: cyclonedds-tools)" >&2; exit 1; }

tmp="$(mktemp -d)"
pong_pid=""
cleanup() {
  if [[ -n "${pong_pid}" ]]; then kill "${pong_pid}" 2>/dev/null || true; wait "${pong_pid}" 2>/dev/null || true; fi
  rm -rf "${tmp}"
}
trap cleanup EXIT

echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
echo "== ddsperf (domain ${domain}, ${seconds} s): ddsperf -i ${domain} -D $((seconds + 2)) pong & ddsperf -i ${domain} -D ${seconds} ping size 1k"
ddsperf -i "${domain}" -D "$((seconds + 2))" pong >"${tmp}/pong.txt" 2>&1 &
pong_pid=$!
timeout "$((seconds + 20))" ddsperf -i "${domain}" -D "${seconds}" ping size 1k >"${tmp}/ping.txt" 2>&1 || true
kill "${pong_pid}" 2>/dev/null || true; wait "${pong_pid}" 2>/dev/null || true; pong_pid=""
grep " size " "${tmp}/ping.txt" || { echo "ddsperf produced no latency lines:"; cat "${tmp}/ping.txt"; exit 1; }

our_domain=$((domain + 1))
echo "== ours (domain ${our_domain}): EMLOC_DDS_DOMAIN=${our_domain} ${bench}"
EMLOC_DDS_DOMAIN="${our_domain}" "${bench}" --benchmark_out="${tmp}/ours.json" --benchmark_out_format=json | tail -n 5

python3 - "${tmp}/ping.txt" "${tmp}/ours.json" <<'PY'
import json, re, sys

# ddsperf: "... size 1024 mean 19.0us min 6.1us 50% 18.0us 90% ... cnt 26048"
rows = []
for line in open(sys.argv[1]):
    m = re.search(r"size (\d+) .*? 50% ([\d.]+)us .*? cnt (\d+)", line)
    if m:
        rows.append((float(m.group(2)), int(m.group(3))))
rows = rows[1:] if len(rows) > 1 else rows
rows.sort()
total = sum(c for _, c in rows)
acc, ddsperf_half = 0, rows[-1][0]
for p50, cnt in rows:
    acc += cnt
    if acc * 2 >= total:
        ddsperf_half = p50
        break
ddsperf_p50 = 2.0 * ddsperf_half  # ddsperf prints RTT / 2

ours = {}
for b in json.load(open(sys.argv[2]))["benchmarks"]:
    ours[b["name"]] = b
def pick(cross, listener, own):
    for name, b in ours.items():
        if f"cross_process:{cross}/listener:{listener}/own_thread:{own}" in name:
            return b["p50_rtt_us"]
    return float("nan")

listener = pick(1, 1, 0)
blocking = pick(1, 0, 0)
own_thread = pick(1, 0, 1)
inproc = pick(0, 0, 0)
print()
print(f"ddsperf ping/pong, 1 KiB, reliable, 2 processes: median RTT {ddsperf_p50:8.2f} us  (printed RTT/2 {ddsperf_half:.2f} us, {total} round trips)")
print(f"ours, echo process, next ping from callback:     median RTT {listener:8.2f} us  ratio ours/ddsperf {listener / ddsperf_p50:.2f}")
print(f"ours, echo process, blocking application thread: median RTT {blocking:8.2f} us  ratio ours/ddsperf {blocking / ddsperf_p50:.2f}")
print(f"ours, echo process, blocking, Dispatch::kOwnThread: median RTT {own_thread:7.2f} us  ratio ours/ddsperf {own_thread / ddsperf_p50:.2f}")
print(f"ours, echo in the same process (local delivery): median RTT {inproc:8.2f} us")
print(f"one-way (RTT/2): ours {listener / 2:.2f} us, ddsperf {ddsperf_half:.2f} us")
PY
