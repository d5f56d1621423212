#!/usr/bin/env bash
# Builds the libFuzzer targets of tests/fuzz with Debian's clang-14 into build-fuzz/ and runs
# each for SECONDS (default 60), one after the other.
#
#   bash scripts/fuzz.sh [SECONDS] [TARGET...]     # default: every target
#
# Each target starts from its seeds in tests/fuzz/corpus/<name> (never written); new corpus
# entries go to build-fuzz/corpus/<name>; a crash, leak, timeout or out-of-memory input is
# written to tests/fuzz/regressions/<name>/ (replayed by the default build's fuzz/<name>_replay
# test once the bug is fixed). Prints per target: seconds, executions, exec/s, coverage at the
# start and end, new corpus entries, crashes. Exit status 1 when any target found something.
#
# Environment: EMLOC_FUZZ_JOBS (build parallelism, default nproc), EMLOC_FUZZ_ARGS (extra
# libFuzzer flags, e.g. "-fork=2 -ignore_crashes=1" to keep going after a crash).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
SECONDS_PER_TARGET="${1:-60}"
shift || true
ALL_TARGETS=(map launch_config dds_sample ilc emtrace image feature_cache colmap_model colmap_database)
if [ "$#" -gt 0 ]; then TARGETS=("$@"); else TARGETS=("${ALL_TARGETS[@]}"); fi
JOBS="${EMLOC_FUZZ_JOBS:-$(nproc)}"
BUILD="$ROOT/build-fuzz"
FUZZ_DIR="$ROOT/tests/fuzz"
PACKAGES=(clang-14 libfuzzer-14-dev libclang-rt-14-dev)

log() { printf '[fuzz] %s\n' "$*"; }

if ! [[ "$SECONDS_PER_TARGET" =~ ^[0-9]+$ ]] || [ "$SECONDS_PER_TARGET" -lt 1 ]; then
  echo "fuzz.sh: error: SECONDS must be a positive integer, got '$SECONDS_PER_TARGET'" >&2
  exit 2
fi
for t in "${TARGETS[@]}"; do
  [[ " ${ALL_TARGETS[*]} " == *" $t "* ]] || {
    echo "fuzz.sh: error: unknown target '$t' (known: ${ALL_TARGETS[*]})" >&2; exit 2; }
done

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ "${#missing[@]}" -gt 0 ]; then
  log "installing ${missing[*]}"
  sudo=""
  if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

# The project's libraries are instrumented too (coverage feedback and sanitizers inside the
# readers), the targets add -fsanitize=fuzzer (tests/fuzz/CMakeLists.txt). -O1 with assertions
# on: an assert a bad input reaches is a finding.
SANITIZE="-fsanitize=address,undefined -fno-sanitize-recover=undefined -fsanitize=fuzzer-no-link"
log "configuring $BUILD (clang-14, libFuzzer + ASan + UBSan)"
mkdir -p "$BUILD"
launcher=()
if command -v ccache > /dev/null; then
  launcher=(-DCMAKE_C_COMPILER_LAUNCHER=ccache -DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
fi
cmake -S . -B "$BUILD" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_C_COMPILER=clang-14 -DCMAKE_CXX_COMPILER=clang++-14 "${launcher[@]}" \
  "-DCMAKE_C_FLAGS=$SANITIZE" "-DCMAKE_CXX_FLAGS=$SANITIZE" \
  "-DCMAKE_C_FLAGS_RELWITHDEBINFO=-O1 -g" "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g" \
  -DEMLOC_FUZZ=ON -DEMLOC_BUILD_TESTS=OFF -DEMLOC_BUILD_BENCHMARKS=OFF \
  > "$BUILD/configure.log" 2>&1 || { cat "$BUILD/configure.log"; exit 1; }
bins=()
for t in "${TARGETS[@]}"; do bins+=("fuzz_$t"); done
log "building ${bins[*]} with $JOBS jobs"
ninja -C "$BUILD" -j "$JOBS" "${bins[@]}" > "$BUILD/build.log" 2>&1 || { tail -50 "$BUILD/build.log"; exit 1; }

# LeakSanitizer on (libFuzzer reports leaks as findings); no symbolizer round trips per report.
export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=1:allocator_may_return_null=1}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"

summary=()
status=0
for t in "${TARGETS[@]}"; do
  corpus="$BUILD/corpus/$t"
  regressions="$FUZZ_DIR/regressions/$t"
  mkdir -p "$corpus" "$regressions"
  dict=()
  if [ -f "$FUZZ_DIR/dict/$t.dict" ]; then dict=("-dict=$FUZZ_DIR/dict/$t.dict"); fi
  # Findings are the files libFuzzer writes during this run (not those already kept).
  stamp="$BUILD/.fuzz_$t.start"
  touch "$stamp"
  out="$BUILD/fuzz_$t.log"
  log "fuzzing $t for ${SECONDS_PER_TARGET}s (log: $out)"
  start=$(date +%s)
  rc=0
  # shellcheck disable=SC2086
  "$BUILD/bin/fuzz_$t" -max_total_time="$SECONDS_PER_TARGET" -timeout=10 -rss_limit_mb=2048 \
    -malloc_limit_mb=1024 -print_final_stats=1 -artifact_prefix="$regressions/" "${dict[@]}" \
    ${EMLOC_FUZZ_ARGS:-} "$corpus" "$FUZZ_DIR/corpus/$t" > "$out" 2>&1 || rc=$?
  elapsed=$(( $(date +%s) - start ))
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$out" | tail -1)
  rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$out" | tail -1)
  added=$(sed -n 's/^stat::new_units_added: *//p' "$out" | tail -1)
  cov_start=$(sed -n 's/.*INITED cov: \([0-9]*\).*/\1/p' "$out" | head -1)
  cov_end=$(sed -n 's/.* cov: \([0-9]*\) ft:.*/\1/p' "$out" | tail -1)
  found=$(find "$regressions" -type f ! -name '.*' -newer "$stamp" | wc -l)
  what=$(grep -m1 -oE "ERROR: (AddressSanitizer|LeakSanitizer|libFuzzer): [^ ]+( [^ ]+)?|runtime error: .*|deadly signal|timeout after [0-9]+ seconds" "$out" || true)
  line=$(printf '%-16s %5ss  execs %-10s %6s exec/s  cov %s -> %s  new units %-5s crashes %s%s' \
    "$t" "$elapsed" "${execs:-?}" "${rate:-?}" "${cov_start:-?}" "${cov_end:-?}" "${added:-?}" "$found" \
    "${what:+  ($what)}")
  log "$line"
  summary+=("$line")
  if [ "$found" -gt 0 ] || [ "$rc" -ne 0 ]; then status=1; fi
done

log "summary (${SECONDS_PER_TARGET}s per target; findings in tests/fuzz/regressions/<target>/):"
for line in "${summary[@]}"; do log "  $line"; done
exit "$status"
