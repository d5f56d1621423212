#!/usr/bin/env bash
# One entry point for a fresh Debian 12 machine: installs what is missing from
# Debian's archive, configures and builds into build/, then runs the demo on the
# bundled sample (`demo`) or the test suite (`test`).
#
#   bash scripts/setup.sh demo      # install + build + run the main job on data/sample
#   bash scripts/setup.sh test      # install + build + run every test (ctest)
#   bash scripts/setup.sh build     # install + build only
#
# Environment: EMLOC_JOBS (build parallelism, default: nproc),
#              EMLOC_CTEST_ARGS (extra ctest arguments, e.g. "-LE slow").
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
MODE="${1:-demo}"
JOBS="${EMLOC_JOBS:-$(nproc)}"

PACKAGES=(
  build-essential cmake ninja-build pkg-config
  cyclonedds-dev cyclonedds-tools libddsc0debian
  colmap
  libopencv-dev libeigen3-dev libceres-dev libflann-dev
  libprotobuf-dev protobuf-compiler zlib1g-dev libsqlite3-dev
  libyaml-cpp-dev libgtest-dev libgmock-dev libbenchmark-dev libcli11-dev nlohmann-json3-dev
  libfastrtps-dev libfastcdr-dev openssl time
)

log() { printf '[setup] %s\n' "$*"; }

install_packages() {
  local missing=()
  for p in "${PACKAGES[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
      missing+=("$p")
    fi
  done
  if [ "${#missing[@]}" -eq 0 ]; then
    log "all ${#PACKAGES[@]} Debian packages present"
    return
  fi
  log "installing ${#missing[@]} missing packages: ${missing[*]}"
  local sudo=""
  if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
}

build() {
  log "configuring build/ (RelWithDebInfo)"
  mkdir -p build
  cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo > build/configure.log 2>&1 || {
    cat build/configure.log; exit 1; }
  log "building with $JOBS jobs"
  cmake --build build -j "$JOBS"
}

# How many tests and cases were skipped, and why (tests/testing/gtest_main.cc prints one
# `EMLOC_SKIPPED suite.case: reason` line per skipped case and `EMLOC_ALL_SKIPPED` when a test
# executable skipped every case, which ctest then reports as skipped).
skip_summary() {
  local log="$1"
  [ -f "$log" ] || return 0
  awk '
    /^[0-9]+\/[0-9]+ Testing: / { test = $3 }
    /^EMLOC_SKIPPED / {
      line = $0; sub(/^EMLOC_SKIPPED [^:]*: /, "", line)
      cases++; by_reason[line]++; tests_with[test] = 1
    }
    /^EMLOC_ALL_SKIPPED/ { all_skipped[test] = 1 }
    END {
      n = 0; for (t in all_skipped) n++
      m = 0; for (t in tests_with) m++
      if (cases == 0) { print "[setup] skipped: none (every case of every test ran)"; exit }
      printf "[setup] skipped: %d test(s) skipped every case, %d case(s) skipped in %d test(s); why:\n", n, cases, m
      for (r in by_reason) printf "[setup]   %3d x %s\n", by_reason[r], r
    }' "$log"
}

case "$MODE" in
  demo)
    install_packages
    build
    exec bash scripts/demo.sh
    ;;
  test)
    install_packages
    build
    log "running the tests"
    export CYCLONEDDS_URI="${CYCLONEDDS_URI:-file://$ROOT/launch_configs/cyclonedds_loopback.xml}"
    cd build
    rc=0
    # shellcheck disable=SC2086
    ctest --output-on-failure --timeout 900 -j "$JOBS" ${EMLOC_CTEST_ARGS:-} || rc=$?
    skip_summary Testing/Temporary/LastTest.log
    exit "$rc"
    ;;
  build)
    install_packages
    build
    ;;
  -h|--help|help)
    sed -n '2,14p' "$0"
    ;;
  *)
    echo "setup.sh: error: unknown mode '$MODE' (expected demo, test or build)" >&2
    exit 2
    ;;
esac
