# Sourced by load_test.sh and soak.sh: the many-devices-against-one-server set-up both run.
# N sensor_sim robots (REAL corridor images, SIMULATED IMU / odometry / WiFi), one localiser per
# device and a localization_monitor in a "devices" process; map_server + pose_matcher in a
# "server" process, each emloc_launch under /usr/bin/time for its CPU use.
#
# The caller sets ROOT (the source tree) and OUT (the output folder) and is in ROOT. Functions:
#   harness_prepare TOOL                  checks the build, sets CYCLONEDDS_URI, makes OUT absolute,
#                                         writes the simulated-side-channel map $MAP
#   harness_write_config N THREADS       writes $CONFIG (OUT/$HARNESS_NAME.yaml); the caller may set
#     HARNESS_NAME                        config / log stem (default load_test)
#     HARNESS_SHUTDOWN_TIMEOUT_S          launch shutdown_timeout_s (default 5)
#     HARNESS_SIM_EXTRA                   extra sensor_sim parameters, e.g. "loop: true"
#     HARNESS_LOCALIZER_EXTRA             extra localizer parameters, e.g. "match_input: features"
#     HARNESS_MONITOR_PARAMETERS          the monitor's parameters after devices / metres_per_unit /
#                                         report_period_ms (default: the load test's)
#     HARNESS_MATCHERS                    pose_matcher processes (default 1): the first in the
#                                         server process, the others alone in processes matcher2..M,
#                                         THREADS workers each; they split the devices (MatcherPresence)
#   harness_start_server                  starts the server process (SERVER) and the other matcher
#                                         processes (MATCHER_PIDS) in the background, each under
#                                         /usr/bin/time (OUT/server.time, OUT/matcherK.time: user,
#                                         system, wall seconds and minor page faults)
#   harness_stop_server                   SIGINT to them, waits for their end
#   harness_child_pid TIME_PID            the emloc_launch that /usr/bin/time TIME_PID runs
#
# Every device walks the same path with the same simulated world (seed 7, the map's fingerprints;
# starts staggered by 125 ms), so the matcher sees N independent request streams of the same
# difficulty. The monitor is the devices process's first component: the launcher tears down in
# reverse order, so it stops last and counts everything the simulators and localisers sent.

BIN=build/bin

harness_prepare() {
  local tool="$1"
  for t in emloc_launch emloc_map; do
    [[ -x "$BIN/$t" ]] || { echo "$tool: $BIN/$t missing: run bash scripts/setup.sh first" >&2; exit 1; }
  done
  export CYCLONEDDS_URI="${CYCLONEDDS_URI:-file://$ROOT/launch_configs/cyclonedds_loopback.xml}"
  mkdir -p "$OUT"
  OUT="$(cd "$OUT" && pwd)"
  MAP="$OUT/corridor_sim.emloc"
  "$BIN/emloc_map" simulate-sidechannels --map data/sample/corridor_floor1/corridor_map.emloc \
    --out "$MAP" --metres-per-unit 5 --seed 7 > "$OUT/simulate.log"
}

harness_write_config() {
  local n="$1" threads="$2" name="${HARNESS_NAME:-load_test}"
  local sample="$ROOT/data/sample/corridor_floor1" devices="" d i
  local monitor="${HARNESS_MONITOR_PARAMETERS:-shutdown_when_idle_s: 6.0, summary_json: $OUT/summary.json}"
  CONFIG="$OUT/$name.yaml"
  for i in $(seq 1 "$n"); do devices="$devices${devices:+, }robot$i"; done
  {
    echo "# Written by scripts/$name.sh: $n simulated robots (real images) against one server."
    echo "launch:"
    echo "  shutdown_timeout_s: ${HARNESS_SHUTDOWN_TIMEOUT_S:-5}"
    echo "components:"
    echo "  map_server: {type: map_server, process: server, parameters: {map: $MAP}}"
    echo "  pose_matcher:"
    echo "    type: pose_matcher"
    echo "    process: server"
    echo "    parameters: {map: $MAP, threads: $threads, max_features: 4096, summary_period_s: 5}"
    for i in $(seq 2 "${HARNESS_MATCHERS:-1}"); do
      echo "  pose_matcher$i:"
      echo "    type: pose_matcher"
      echo "    process: matcher$i"
      echo "    parameters: {map: $MAP, threads: $threads, max_features: 4096, summary_period_s: 5}"
    done
    echo "  monitor:"
    echo "    type: localization_monitor"
    echo "    process: devices"
    echo "    parameters: {devices: [$devices], metres_per_unit: 5.0, report_period_ms: 0,"
    echo "                 $monitor}"
    for i in $(seq 1 "$n"); do
      d="robot$i"
      echo "  ${d}_sim:"
      echo "    type: sensor_sim"
      echo "    device_id: $d"
      echo "    process: devices"
      echo "    parameters: {colmap_model: $sample/reference, align_to_map: $MAP, metres_per_unit: 5.0,"
      echo "                 kind: robot, walk_speed_mps: 0.8, seed: 7, wifi_interval_s: 1.0,"
      echo "                 image_dir: $sample, images_every: 2, image_offset: 1, ground_truth_frame: world,"
      echo "                 start_delay_ms: $((3000 + 125 * i))${HARNESS_SIM_EXTRA:+, $HARNESS_SIM_EXTRA}}"
      echo "  ${d}_localizer:"
      echo "    type: localizer"
      echo "    device_id: $d"
      echo "    process: devices"
      echo "    parameters: {map: $MAP, metres_per_unit: 5.0, camera: true, propose_k: 5, fix_valid_s: 3.0,"
      echo "                 match_timeout_s: 10.0${HARNESS_LOCALIZER_EXTRA:+, $HARNESS_LOCALIZER_EXTRA}}"
    done
  } > "$CONFIG"
}

# Features of the bundled corridor frames extracted ahead of the run ($FEATURES), so that devices
# with `match_input: features` replay them instead of extracting on the server's machine.
harness_write_features() {
  FEATURES="$OUT/corridor_features.emfeat"
  "$BIN/emloc_map" features --images data/sample/corridor_floor1 --out "$FEATURES" --max-features 4096 \
    > "$OUT/features.log" 2>&1 || { echo "emloc_map features failed; see $OUT/features.log" >&2; exit 1; }
  export HARNESS_LOCALIZER_EXTRA="match_input: features, features_cache: $FEATURES${HARNESS_LOCALIZER_EXTRA:+, $HARNESS_LOCALIZER_EXTRA}"
}

harness_start_server() {
  /usr/bin/time -f "%U %S %e %R" -o "$OUT/server.time" "$BIN/emloc_launch" "$CONFIG" --process server \
    > "$OUT/server.log" 2>&1 &
  SERVER=$!
  MATCHER_PIDS=()
  local i
  for i in $(seq 2 "${HARNESS_MATCHERS:-1}"); do
    /usr/bin/time -f "%U %S %e %R" -o "$OUT/matcher$i.time" "$BIN/emloc_launch" "$CONFIG" --process "matcher$i" \
      > "$OUT/matcher$i.log" 2>&1 &
    MATCHER_PIDS+=($!)
  done
  trap harness_signal_server EXIT
  sleep 2
}

# /usr/bin/time does not forward signals: signal the emloc_launch it runs.
harness_signal_server() {
  local p
  for p in "$SERVER" "${MATCHER_PIDS[@]}"; do pkill -INT -P "$p" 2>/dev/null || true; done
}

harness_stop_server() {
  harness_signal_server
  local p
  for p in "$SERVER" "${MATCHER_PIDS[@]}"; do wait "$p" 2>/dev/null || true; done
  trap - EXIT
}

harness_child_pid() { pgrep -P "$1" | head -1; }
