#!/usr/bin/env bash
# Fault drills of map creation (issue: hardened). Each drill starts from an old, valid map at the
# output path and checks that it is still there, byte for byte, with no temporary file beside it:
#   file_limit  `ulimit -f` below the new map's size: exit 1, one line "... File too large";
#   disk_full   a 1 MiB tmpfs (needs root and mount; skipped otherwise): "No space left on device";
#   sigint      SIGINT to `emloc_map build` while colmap runs: the build dies (exit 130) and takes
#               its colmap child with it;
#   sigkill     the same with SIGKILL (exit 137): the child dies with it;
#   silent      SIGKILL while a (fake) colmap writes nothing: a real colmap dies of SIGPIPE on
#               its next line anyway, a silent one (bundle adjustment, dense stereo) only through
#               PR_SET_PDEATHSIG (mapping/colmap_driver.cc);
#   rerun       the interrupted workspace rebuilt by the same command: a new map that verifies.
# Runs the real colmap binary on the 8 bundled templeRing views (about 30 s on 2 cores).
#
#   map_faults_test.sh <bin dir> <source dir>
set -euo pipefail
BIN="$(cd "$1" && pwd)"
SRC="$(cd "$2" && pwd)"
SCRATCH="$(mktemp -d)"
MOUNTED=""
cleanup() {
  if [ -n "$MOUNTED" ]; then umount "$MOUNTED" 2>/dev/null || true; fi
  rm -rf "$SCRATCH"
}
trap cleanup EXIT
cd "$SCRATCH"
fail() { echo "map_faults_test: FAIL: $*" >&2; exit 1; }
MAP="$BIN/emloc_map"

"$MAP" synth --nodes 20 --points 500 old.emloc > /dev/null
# The old map is still at $1, unchanged, and nothing else was left in its folder.
expect_old_intact() {
  cmp -s old.emloc "$1" || fail "$2: the old map at $1 was changed"
  local litter
  litter="$(ls -a "$(dirname "$1")" | grep -F "$(basename "$1").tmp" || true)"
  [ -z "$litter" ] || fail "$2: temporary file(s) left: $litter"
}
# Exit code $1 and exactly one stderr line containing $2, in file $3.
expect_one_line_error() {
  local lines
  lines="$(grep -c . "$3" || true)"
  [ "$lines" -eq 1 ] || { cat "$3"; fail "expected one error line, got $lines"; }
  grep -q "$2" "$3" || { cat "$3"; fail "the error does not say '$2'"; }
}

echo "== file_limit: ulimit -f 100 (100 KiB) below the new map's size"
cp old.emloc out.emloc
rc=0
bash -c "ulimit -f 100; exec \"$MAP\" synth --nodes 200 --points 20000 out.emloc" > /dev/null 2> err.txt || rc=$?
[ "$rc" -eq 1 ] || { cat err.txt; fail "file_limit: exit code $rc, expected 1"; }
expect_one_line_error 1 "File too large" err.txt
expect_old_intact out.emloc file_limit
echo "   $(cat err.txt)"

echo "== disk_full: a 1 MiB tmpfs"
mkdir small
if [ "$(id -u)" -eq 0 ] && mount -t tmpfs -o size=1m tmpfs small 2> /dev/null; then
  MOUNTED="$SCRATCH/small"
  cp old.emloc small/out.emloc
  rc=0
  "$MAP" synth --nodes 200 --points 20000 small/out.emloc > /dev/null 2> err.txt || rc=$?
  [ "$rc" -eq 1 ] || { cat err.txt; fail "disk_full: exit code $rc, expected 1"; }
  expect_one_line_error 1 "No space left on device" err.txt
  expect_old_intact small/out.emloc disk_full
  echo "   $(cat err.txt)"
  umount small && MOUNTED=""
else
  echo "EMLOC_SKIPPED faults/map_faults.disk_full: mounting a tmpfs needs root and mount rights"
fi

mkdir images
cp "$SRC"/data/sample/templeRing/*.png images/
BUILD_ARGS=(build --images images --workspace ws --out map.emloc --max-features 4000)
# Starts the build (extra arguments after $2), waits for its colmap child, sends signal $1;
# checks exit code $2.
interrupt_build() {
  local sig="$1" expected="$2" pid child="" rc=0
  shift 2
  cp old.emloc map.emloc
  # Background jobs of a script ignore SIGINT; the build gets the default disposition back, as
  # it has when a user presses Ctrl-C in a terminal.
  env --default-signal=INT "$MAP" "${BUILD_ARGS[@]}" "$@" > "build_$sig.log" 2>&1 &
  pid=$!
  for _ in $(seq 1 300); do
    child="$(pgrep -P "$pid" || true)"
    [ -n "$child" ] && break
    sleep 0.1
  done
  [ -n "$child" ] || { kill -KILL "$pid" 2> /dev/null || true; cat "build_$sig.log"; fail "$sig: colmap never started"; }
  sleep 1
  kill -"$sig" "$pid"
  wait "$pid" || rc=$?
  [ "$rc" -eq "$expected" ] || fail "$sig: exit code $rc, expected $expected"
  # The child is gone (or a zombie waiting for init) within 2 s.
  local state="x"
  for _ in $(seq 1 20); do
    state="$(ps -o stat= -p "$child" 2> /dev/null || true)"
    case "$state" in ""|Z*) break ;; esac
    sleep 0.1
  done
  case "$state" in
    ""|Z*) ;;
    *) kill -KILL "$child" 2> /dev/null || true; fail "$sig: colmap ($child) still runs after its build died" ;;
  esac
  expect_old_intact map.emloc "$sig"
  echo "   $sig at $(tail -1 "build_$sig.log" | cut -c1-60)...: exit $rc, colmap child gone, old map intact"
}
echo "== sigint / sigkill during emloc_map build (real colmap)"
interrupt_build INT 130
interrupt_build KILL 137
echo "== silent: SIGKILL while colmap prints nothing"
printf '#!/bin/sh\necho "fake colmap: silent for a minute"\nexec sleep 60\n' > silent_colmap
chmod +x silent_colmap
interrupt_build KILL 137 --colmap "$SCRATCH/silent_colmap"

echo "== rerun: the same build in the interrupted workspace"
"$MAP" "${BUILD_ARGS[@]}" > rerun.log 2>&1 || { tail -20 rerun.log; fail "rerun failed"; }
tail -1 rerun.log | cut -c1-100
cmp -s old.emloc map.emloc && fail "rerun: the map was not replaced"
"$MAP" verify map.emloc > /dev/null || fail "rerun: the new map does not verify"
echo "map_faults_test: OK"
