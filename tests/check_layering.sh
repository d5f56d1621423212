#!/usr/bin/env bash
# Layering check (DESIGN.md): the algorithm libraries and their tests build and
# run without Cyclone DDS. Fails when a DDS-free binary links libddsc, or when
# the runtime does not (so the check itself is known to bite).
#   check_layering.sh BIN_DIR [no-benchmarks]
# no-benchmarks: the build has no benchmark programs (EMLOC_BUILD_BENCHMARKS=OFF, e.g. the
# sanitizer builds of scripts/setup.sh), so the DDS-free benchmark is not looked for.
set -euo pipefail
BIN="${1:?usage: check_layering.sh BIN_DIR [no-benchmarks]}"
LIB="$BIN/../lib"
status=0

dds_free=(
  "$BIN/tests/core_geometry_test"
  "$BIN/tests/core_camera_test"
  "$BIN/tests/core_map_test"
  "$BIN/tests/core_map_io_test"
  "$BIN/tests/sensing_ilc_reader_test"
  "$BIN/tests/sensing_trace_player_test"
  "$BIN/tests/map_map_cli_test"
  "$BIN/tests/mapping_graph_builder_test"
  "$BIN/tests/sidechannel_wifi_test"
  "$BIN/tests/sidechannel_ranking_test"
  "$BIN/tests/odometry_pdr_test"
  "$BIN/tests/eval_eval_ranking_test"
  "$BIN/tests/localizer_localizer_test"
  "$BIN/tests/localizer_online_localizer_test"
  "$BIN/tests/server_match_service_test"
  "$BIN/tests/simulation_simulate_test"
  "$BIN/tests/map_simulate_sidechannels_test"
  "$BIN/tests/tools_common_test"
  "$BIN/tests/http_http_server_test"
  "$BIN/tests/monitor_live_view_test"
  "$BIN/emloc_map"
  "$BIN/emloc_eval"
)
if [ "${2:-}" != "no-benchmarks" ]; then dds_free+=("$BIN/emloc_localizer_benchmark"); fi
for exe in "${dds_free[@]}"; do
  if [ ! -x "$exe" ]; then
    echo "FAIL missing binary: $exe"; status=1; continue
  fi
  # (ldd output captured first: with pipefail, grep -q closing the pipe early can fail ldd)
  if [[ "$(ldd "$exe")" == *libddsc* ]]; then
    echo "FAIL links Cyclone DDS: $exe"; status=1
  else
    echo "ok   no DDS: $(basename "$exe")"
  fi
done

for must in "$LIB/libemloc_runtime.so" "$BIN/emloc_launch"; do
  if [[ "$(ldd "$must")" == *libddsc* ]]; then
    echo "ok   links DDS (as it should): $(basename "$must")"
  else
    echo "FAIL expected to link Cyclone DDS: $must"; status=1
  fi
done
exit $status
