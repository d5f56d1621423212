#!/usr/bin/env bash
# The Debian packages as a user gets them: `cpack -G DEB` of this build, each package's control
# fields (name, Depends from dpkg-shlibdeps and the declared -dev dependencies), then the four
# packages extracted into a scratch root with dpkg-deb -x (no root rights, nothing installed on
# the machine) and, from the installed paths only, `emloc_map info` on the bundled map and the
# demo (emloc_demo: sensing, map file, COLMAP mapping, live localisation over DDS, a map from a
# recorded session), and the
# consumer project (tests/install/consumer) built against the extracted libemloc-dev.
#
#   package_test.sh <build dir> <source dir>
set -euo pipefail
BUILD="$(cd "$1" && pwd)"
SRC="$(cd "$2" && pwd)"
SCRATCH="$(mktemp -d)"
trap 'rm -rf "$SCRATCH"' EXIT
fail() { echo "package_test: FAIL: $*" >&2; exit 1; }
# shellcheck source=consumer.sh
source "$(dirname "${BASH_SOURCE[0]}")/consumer.sh"

echo "== cpack -G DEB"
(cd "$SCRATCH" && cpack -G DEB --config "$BUILD/CPackConfig.cmake" -B "$SCRATCH/packages") \
  > "$SCRATCH/cpack.log" 2>&1 || { tail -40 "$SCRATCH/cpack.log"; fail "cpack"; }
ls -l "$SCRATCH"/packages/*.deb

control() { dpkg-deb -f "$1" "$2"; }
deb_of() {
  local f
  f="$(ls "$SCRATCH"/packages/"$1"_*.deb 2>/dev/null | head -1)"
  [ -n "$f" ] || fail "no package $1 in $(ls "$SCRATCH/packages")"
  echo "$f"
}
RUNTIME="$(deb_of libemloc-runtime)"
DEV="$(deb_of libemloc-dev)"
TOOLS="$(deb_of emloc-tools)"
DATA="$(deb_of emloc-data)"
for d in "$RUNTIME" "$DEV" "$TOOLS" "$DATA"; do
  echo "$(control "$d" Package) $(control "$d" Version) $(control "$d" Architecture): $(control "$d" Depends)"
done
# Shared-library dependencies found by dpkg-shlibdeps, the declared ones present. (Fields and
# listings are kept in variables and files: `grep -q` on a pipe under pipefail can lose a match.)
RUNTIME_DEPS="$(control "$RUNTIME" Depends)"
TOOLS_DEPS="$(control "$TOOLS" Depends)"
DEV_DEPS="$(control "$DEV" Depends)"
DATA_DEPS="$(control "$DATA" Depends)"
grep -q -- "libddsc0debian" <<< "$RUNTIME_DEPS" || fail "libemloc-runtime does not depend on Cyclone DDS"
grep -q -- "libopencv" <<< "$TOOLS_DEPS" || fail "emloc-tools has no OpenCV dependency (dpkg-shlibdeps)"
grep -q -- "libemloc-runtime (= " <<< "$TOOLS_DEPS" || fail "emloc-tools does not depend on libemloc-runtime"
grep -q -- "colmap" <<< "$TOOLS_DEPS" || fail "emloc-tools does not depend on colmap"
for dep in libeigen3-dev libopencv-dev libceres-dev cyclonedds-dev libprotobuf-dev; do
  grep -q -- "$dep" <<< "$DEV_DEPS" || fail "libemloc-dev does not depend on $dep"
done
grep -q -- "emloc-tools" <<< "$DATA_DEPS" || fail "emloc-data does not depend on emloc-tools"
# What goes where (listings kept in files: grep -q on a pipe would cut dpkg-deb off).
for d in "$RUNTIME" "$DEV" "$TOOLS" "$DATA"; do dpkg-deb -c "$d" > "$d.list"; done
grep -q "usr/include/emloc/localizer/device_localizer.h" "$DEV.list" || fail "libemloc-dev lacks the headers"
grep -q "cmake/emloc/emlocConfig.cmake" "$DEV.list" || fail "libemloc-dev lacks the CMake package"
grep -q "usr/share/emloc/idl/emloc.idl" "$DEV.list" || fail "libemloc-dev lacks the IDL"
grep -q "libemloc_runtime.so" "$RUNTIME.list" || fail "libemloc-runtime lacks libemloc_runtime.so"
grep -q "usr/bin/emloc_map" "$TOOLS.list" || fail "emloc-tools lacks emloc_map"
grep -q "usr/share/emloc/launch_configs/demo.yaml" "$DATA.list" || fail "emloc-data lacks the launch configs"
grep -q "usr/bin/emloc_demo" "$DATA.list" || fail "emloc-data lacks emloc_demo"
if grep -q "usr/include" "$TOOLS.list" "$DATA.list" "$RUNTIME.list"; then fail "headers outside libemloc-dev"; fi

echo "== dpkg-deb -x into $SCRATCH/root"
for d in "$RUNTIME" "$DEV" "$TOOLS" "$DATA"; do dpkg-deb -x "$d" "$SCRATCH/root"; done
USR="$SCRATCH/root/usr"
# Only the extracted files: no build tree on PATH, the source tree moved out of reach of any
# relative path (the demo runs from its own scratch folder).
export PATH="$USR/bin:/usr/bin:/bin"
sections="$(readelf -S "$USR/bin/emloc_map")"
if grep -q '\.debug_info' <<< "$sections"; then fail "emloc_map keeps its debug info"; fi

echo "== emloc_map info (installed)"
"$USR/bin/emloc_map" info "$USR/share/emloc/data/sample/corridor_floor1/corridor_map.emloc" \
  | tee "$SCRATCH/info.log"
grep -q "nodes" "$SCRATCH/info.log" || fail "emloc_map info printed no node count"

echo "== emloc_demo refuses a work folder it did not make"
mkdir -p "$SCRATCH/users_folder/data"
echo "keep me" > "$SCRATCH/users_folder/data/notes.txt"
rc=0
EMLOC_DEMO_DIR="$SCRATCH/users_folder" "$USR/bin/emloc_demo" > "$SCRATCH/refused.log" 2>&1 || rc=$?
[ "$rc" -eq 2 ] || { cat "$SCRATCH/refused.log"; fail "emloc_demo took a user's folder (exit $rc)"; }
grep -q "is not empty and was not made by emloc_demo" "$SCRATCH/refused.log" || fail "no clear refusal"
[ "$(cat "$SCRATCH/users_folder/data/notes.txt")" = "keep me" ] || fail "emloc_demo touched a user's file"

echo "== emloc_demo (installed)"
# The installed loopback config on a DDS domain of its own (the demo's topics have their public
# names, and other tests may run beside this one).
sed 's/<Domain Id="any">/<Domain Id="91">/' "$USR/share/emloc/launch_configs/cyclonedds_loopback.xml" \
  > "$SCRATCH/cyclonedds_domain91.xml"
grep -q 'Domain Id="91"' "$SCRATCH/cyclonedds_domain91.xml" || fail "could not make the domain-91 config"
export CYCLONEDDS_URI="file://$SCRATCH/cyclonedds_domain91.xml"
# The monitors' live views on ephemeral ports (the demo's 8088 / 8089 may be taken here).
sed -i 's/http_port: [0-9]*/http_port: 0/' "$USR/share/emloc/launch_configs/demo.yaml"
EMLOC_DEMO_DIR="$SCRATCH/demo" "$USR/bin/emloc_demo" > "$SCRATCH/demo.log" 2>&1 \
  || { tail -60 "$SCRATCH/demo.log"; fail "emloc_demo exited $?"; }
grep -n "^== \|summary\|localised\|fixes" "$SCRATCH/demo.log" | head -40
grep -q "^== installed EM-LOC: tools in $USR/bin" "$SCRATCH/demo.log" || fail "the demo did not run in installed mode"
[ -f "$SCRATCH/demo/build/demo/corridor_sim.emloc" ] || fail "the demo wrote no map in its work folder"
[ -f "$SCRATCH/demo/build/demo/site1_F3_map.emloc" ] || fail "the demo wrote no radio map in its work folder"
grep -q "\[phone1_localizer\] map 'site1_F3_map' version .* from the map_server" "$SCRATCH/demo.log" \
  || fail "the installed demo's phone did not read its map from the map_server"
grep -q "robot1 localized" "$SCRATCH/demo.log" || fail "the installed demo never localised robot1"
[ -f "$SCRATCH/demo/build/demo/session_map.emloc" ] || fail "the demo built no map from its recorded session"
grep -q "measured fingerprints : .* poses, localised" "$SCRATCH/demo.log" \
  || fail "the installed demo did not localise on its session map"

echo "== the consumer project against the extracted libemloc-dev"
build_and_run_consumer "$SRC/tests/install/consumer" "$USR" "$SCRATCH/consumer-build" \
  "$USR/share/emloc/data/sample" 30
echo "package_test: OK"
