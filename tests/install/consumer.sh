# Sourced by install_test.sh and package_test.sh (which define `fail`): the consumer project
# configured against one prefix only, built, and run on the start of a bundled real ILC walk.
#
#   build_and_run_consumer <project dir> <prefix> <build dir> <sample dir> <seconds>
build_and_run_consumer() {
  local project="$1" prefix="$2" build="$3" sample="$4" seconds="$5"
  # Only the prefix: the consumer never sees this build's CMake package registry or tree.
  cmake -S "$project" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release \
    -DCMAKE_PREFIX_PATH="$prefix" -DCMAKE_FIND_USE_PACKAGE_REGISTRY=OFF > "$build.configure.log" 2>&1 \
    || { cat "$build.configure.log"; fail "configuring the consumer against $prefix"; }
  grep -q "emloc_DIR:PATH=$prefix/" "$build/CMakeCache.txt" || fail "emloc was not found in $prefix"
  cmake --build "$build" -j "${EMLOC_JOBS:-2}" > "$build.build.log" 2>&1 \
    || { tail -60 "$build.build.log"; fail "building the consumer against $prefix"; }
  "$build/localize_one_walk" "$sample/ilc/site1_F3_map" "$sample/ilc/site1_F3/5ddba028c5b77e0006b179f6.txt.gz" \
    "$seconds" > "$build.walk.log" || { cat "$build.walk.log"; fail "localize_one_walk"; }
  cat "$build.walk.log"
  grep -q "^scan " "$build.walk.log" || fail "localize_one_walk localised no scan"
}
