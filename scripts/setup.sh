#!/usr/bin/env bash
# One entry point for a fresh Debian 12 machine: installs what is missing from
# Debian's archive, configures and builds into build/, then runs the demo on the
# bundled sample (`demo`) or the test suite (`test`).
#
#   bash scripts/setup.sh demo      # install + build + run the main job on data/sample
#   bash scripts/setup.sh test      # install + build + run every test (ctest)
#   bash scripts/setup.sh build     # install + build only
#   bash scripts/setup.sh test-asan # ASan + UBSan build in build-asan/, tests labelled unit, dds
#   bash scripts/setup.sh test-tsan # TSan build in build-tsan/, the threaded and DDS suites
#
# Environment: EMLOC_JOBS (build parallelism, default: nproc),
#              EMLOC_CTEST_ARGS (extra ctest arguments, e.g. "-LE slow").
# The sanitizer modes are not part of `test` (what CI runs): each takes its own build.
# Their runtime options and suppressions: tests/sanitizers/README.md.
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
  libfastrtps-dev libfastcdr-dev openssl time procps
  chromium
)
# The sanitizer runtimes of Debian's g++ 12 (test-asan, test-tsan); libgcc-12-dev, and so
# build-essential, already depends on them.
SANITIZER_PACKAGES=(libasan8 libubsan1 liblsan0 libtsan2)

log() { printf '[setup] %s\n' "$*"; }

# shellcheck source=scripts/packages.sh
source scripts/packages.sh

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

# build_sanitized DIR SANITIZERS: configures DIR with EMLOC_SANITIZE=SANITIZERS (GCC, -O1 -g:
# fast enough to run, precise stacks; no benchmarks) and builds it.
build_sanitized() {
  local dir="$1" sanitizers="$2"
  log "configuring $dir/ (EMLOC_SANITIZE=$sanitizers, -O1 -g, no benchmarks)"
  mkdir -p "$dir"
  cmake -S . -B "$dir" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DCMAKE_C_FLAGS_RELWITHDEBINFO="-O1 -g -DNDEBUG" -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O1 -g -DNDEBUG" \
    -DEMLOC_BUILD_BENCHMARKS=OFF -DEMLOC_SANITIZE="$sanitizers" > "$dir/configure.log" 2>&1 || {
    cat "$dir/configure.log"; exit 1; }
  log "building $dir/ with $JOBS jobs"
  cmake --build "$dir" -j "$JOBS"
}

# run_sanitized NAME DIR CTEST_ARGS...: runs ctest in DIR (the *SAN_OPTIONS exported by the
# caller reach every test and every child process it starts) and prints one summary line:
# tests run / passed / failed, sanitizer reports in the test output (children included, their
# stderr reaches the test's log), suppressed reports, wall time of the whole mode.
run_sanitized() {
  local name="$1" dir="$2"; shift 2
  export CYCLONEDDS_URI="${CYCLONEDDS_URI:-file://$ROOT/launch_configs/cyclonedds_loopback.xml}"
  log "running the tests under $name"
  local rc=0
  # shellcheck disable=SC2086
  (cd "$dir" && ctest --output-on-failure --timeout 900 -j "$JOBS" "$@" ${EMLOC_CTEST_ARGS:-}) \
    | tee "$dir/ctest.log" || rc=$?
  local log="$dir/Testing/Temporary/LastTest.log"
  local run passed failed reports suppressed
  run=$(grep -cE '^ *[0-9]+/[0-9]+ Test +#[0-9]+: ' "$dir/ctest.log" || true)
  passed=$(grep -cE '^ *[0-9]+/[0-9]+ Test +#[0-9]+: .* Passed ' "$dir/ctest.log" || true)
  failed=$(grep -cE '^ *[0-9]+/[0-9]+ Test +#[0-9]+: .*(Failed|Timeout|Exception|Not Run)' "$dir/ctest.log" || true)
  reports=$(grep -cE '^WARNING: ThreadSanitizer:|^==[0-9]+==ERROR: (Address|Leak)Sanitizer:|: runtime error: ' \
    "$log" 2>/dev/null || true)
  # TSan prints "ThreadSanitizer: Matched N suppressions" and LSan "Suppressions used:" tables
  # (print_suppressions=1): the count column of each row, summed.
  suppressed=$(awk '/^ThreadSanitizer: Matched [0-9]+ suppressions/ { in_t = 1; next }
                    /^Suppressions used:/ { in_l = 1; next }
                    in_l && /^ *count/ { next }
                    (in_t || in_l) && /^ *[0-9]+ / { n += $1; next }
                    { in_t = 0; in_l = 0 }
                    END { print n + 0 }' "$log" 2>/dev/null || echo 0)
  skip_summary "$log"
  if [ "$reports" -gt 0 ]; then
    log "$name reports in the test output (grep -n 'Sanitizer\|runtime error' $log):"
    grep -nE '^WARNING: ThreadSanitizer:|^==[0-9]+==ERROR: (Address|Leak)Sanitizer:|: runtime error: |^SUMMARY: ' \
      "$log" | head -40 || true  # head closes the pipe early: not a failure (pipefail)
    [ "$rc" -ne 0 ] || rc=1
  fi
  log "$name: $run tests run, $passed passed, $failed failed; $reports sanitizer reports," \
      "$suppressed suppressed (tests/sanitizers/*.supp); $SECONDS s wall"
  exit "$rc"
}

SUPP="$ROOT/tests/sanitizers"

case "$MODE" in
  demo)
    install_packages "${PACKAGES[@]}"
    build
    exec bash scripts/demo.sh
    ;;
  test)
    install_packages "${PACKAGES[@]}"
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
    install_packages "${PACKAGES[@]}"
    build
    ;;
  test-asan)
    # ASan + UBSan over the unit and DDS tests; colmap (external COLMAP runs, minutes each) and
    # slow (a multi-GB map) stay out.
    install_packages "${PACKAGES[@]}" "${SANITIZER_PACKAGES[@]}"
    build_sanitized build-asan address,undefined
    export ASAN_OPTIONS="${ASAN_OPTIONS:-halt_on_error=1:detect_leaks=1:check_initialization_order=1:detect_stack_use_after_return=1:strict_string_checks=1}"
    export UBSAN_OPTIONS="${UBSAN_OPTIONS:-halt_on_error=1:print_stacktrace=1:suppressions=$SUPP/ubsan.supp}"
    export LSAN_OPTIONS="${LSAN_OPTIONS:-print_suppressions=1:suppressions=$SUPP/lsan.supp}"
    run_sanitized ASan+UBSan build-asan -L 'unit|dds' -LE 'colmap|slow|install'
    ;;
  test-tsan)
    # TSan over what runs threads: the runtime (timers, reader threads, the launcher), the
    # server, localizer, monitor, sensing and simulation components, the end-to-end tests/ and
    # the interop test (colmap, slow and install left out as in test-asan).
    install_packages "${PACKAGES[@]}" "${SANITIZER_PACKAGES[@]}"
    build_sanitized build-tsan thread
    # ignore_noninstrumented_modules=1: the libc calls (memcpy, free, sendmsg, mutexes...) that
    # uninstrumented libraries make (Cyclone DDS, OpenCV and its TBB pool, GDAL, Fast DDS) do
    # not count as accesses and report nothing, while their locks and threads still order
    # EM-LOC's code; TSan cannot see those libraries' own atomics, so every report from them
    # was a false one (tests/sanitizers/README.md). EM-LOC's accesses are all still checked.
    export TSAN_OPTIONS="${TSAN_OPTIONS:-halt_on_error=1:ignore_noninstrumented_modules=1:second_deadlock_stack=1:print_suppressions=1:suppressions=$SUPP/tsan.supp}"
    run_sanitized TSan build-tsan -R '^(runtime|server|localizer|monitor|sensing|simulation|tests|interop)/' \
      -LE 'colmap|slow|install'
    ;;
  -h|--help|help)
    awk 'NR > 1 && /^#/ { print; next } NR > 1 { exit }' "$0"
    ;;
  *)
    echo "setup.sh: error: unknown mode '$MODE' (expected demo, test, build, test-asan or test-tsan)" >&2
    exit 2
    ;;
esac
