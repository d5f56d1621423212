# Test support without gtest (child processes; benchmarks use it too), the shared
# test main (fixed seed, data locations) and the integration tests.
add_library(emloc_test_support STATIC testing/child_process.cc)
add_library(emloc::test_support ALIAS emloc_test_support)
target_include_directories(emloc_test_support PUBLIC ${PROJECT_SOURCE_DIR})
emloc_set_warnings(emloc_test_support)

add_library(emloc_gtest_main STATIC testing/gtest_main.cc)
add_library(emloc::gtest_main ALIAS emloc_gtest_main)
target_include_directories(emloc_gtest_main PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(emloc_gtest_main PUBLIC GTest::gtest emloc::test_support)
emloc_set_warnings(emloc_gtest_main)
add_subdirectory(benchmarks)
add_subdirectory(interop)
add_subdirectory(fuzz)

emloc_add_test(tests/demo_replay_test SOURCES demo_replay_test.cc LIBS emloc::sensing LABELS dds)
emloc_add_test(tests/demo_live_test SOURCES demo_live_test.cc LABELS dds TIMEOUT 240)
emloc_add_test(tests/matcher_restart_test SOURCES matcher_restart_test.cc LABELS dds TIMEOUT 240)
# The demo's robot through the components over DDS and through the replay driver: one loop.
emloc_add_test(tests/one_loop_test SOURCES one_loop_test.cc
  LIBS emloc::replay emloc::simulation emloc::runtime LABELS dds TIMEOUT 300)
# It compares the components with the replay driver on the sensor clock, assuming the matcher
# answers within the fixed latency (2 s of wall time); beside a COLMAP test on 2 cores its
# features case once missed that and planned a request one frame early. It runs alone.
set_tests_properties(tests/one_loop_test PROPERTIES RUN_SERIAL TRUE)
# Fault drills over DDS: the device's localizer process and the map_server process SIGKILLed
# during a run and restarted (the pose_matcher's drill is matcher_restart_test).
emloc_add_test(faults/process_kill_test SOURCES faults/process_kill_test.cc
  LIBS emloc::runtime emloc::core LABELS faults dds TIMEOUT 300)
# Two pose_matcher processes share 8 devices; one is SIGKILLed and the other takes over.
emloc_add_test(faults/matcher_failover_test SOURCES faults/matcher_failover_test.cc
  LIBS emloc::server emloc::runtime LABELS faults dds TIMEOUT 300)
# Input fault drills over DDS: the device's pdr and localizer processes under an IMU gap, a camera
# and WiFi that stop, out-of-order stamps and a backwards clock jump, published by the test.
emloc_add_test(faults/input_drills_test SOURCES faults/input_drills_test.cc
  LIBS emloc::sensing emloc::runtime LABELS faults dds TIMEOUT 300)
# The monitor's live view opened in headless Chromium during a small live launch (skipped when
# chromium is absent; scripts/setup.sh installs it, so CI's default run includes it).
emloc_add_test(tests/live_view_test SOURCES live_view_test.cc LIBS emloc::runtime emloc::core
  LABELS "dds;chromium" TIMEOUT 240)
foreach(t tests_demo_live_test tests_matcher_restart_test tests_one_loop_test faults_process_kill_test
    faults_input_drills_test faults_matcher_failover_test tests_live_view_test)
  if(TARGET ${t})
    add_dependencies(${t} emloc_launch emloc_map)
  endif()
endforeach()

# The algorithm libraries must not link Cyclone DDS (checked on the built binaries).
add_test(NAME tests/layering COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/check_layering.sh ${CMAKE_BINARY_DIR}/bin
  $<$<NOT:$<BOOL:${EMLOC_BUILD_BENCHMARKS}>>:no-benchmarks>)
set_tests_properties(tests/layering PROPERTIES LABELS unit)
emloc_add_test(tests/sensing_components_test SOURCES sensing_components_test.cc
  LIBS emloc::runtime LABELS dds)
# A session recorded over DDS: sensor_sim -> sensor_recorder in one process (every sample, exact
# stamps) and in two (the recorder SIGKILLed mid-walk leaves a readable prefix).
emloc_add_test(tests/session_recording_test SOURCES session_recording_test.cc
  LIBS emloc_component_sensor_recorder emloc_component_sensor_replay emloc_component_sensor_sim emloc::simulation emloc::sensing emloc::runtime
  LABELS dds TIMEOUT 180)
if(TARGET tests_session_recording_test)
  add_dependencies(tests_session_recording_test emloc_launch)
endif()

# The installed package: cmake --install into a scratch prefix, every installed header compiled,
# an out-of-tree project using find_package(emloc) localising a bundled walk, the installed tools
# (tests/install/install_test.sh; about a minute on 2 cores).
add_test(NAME tests/install COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/install/install_test.sh
  ${CMAKE_BINARY_DIR} ${PROJECT_SOURCE_DIR})
set_tests_properties(tests/install PROPERTIES LABELS install TIMEOUT 900)
# The Debian packages (cpack -G DEB), extracted into a scratch root: control fields, emloc_map
# info and the whole demo from the installed paths (tests/install/package_test.sh; a few minutes).
add_test(NAME tests/package COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/install/package_test.sh
  ${CMAKE_BINARY_DIR} ${PROJECT_SOURCE_DIR})
set_tests_properties(tests/package PROPERTIES LABELS install TIMEOUT 1200)
# Fault drills of map creation: a file-size limit and a full disk while writing a map, SIGINT and
# SIGKILL during emloc_map build (real colmap, and a silent fake one), then a rerun
# (tests/faults/map_faults_test.sh; about 40 s).
add_test(NAME faults/map_faults COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/faults/map_faults_test.sh
  ${CMAKE_BINARY_DIR}/bin ${PROJECT_SOURCE_DIR})
set_tests_properties(faults/map_faults PROPERTIES LABELS "faults;colmap" TIMEOUT 300
  SKIP_REGULAR_EXPRESSION "EMLOC_ALL_SKIPPED")
