# emloc::localizer (no DDS) -- the EM-LOC Rao-Blackwellised particle filter over graph nodes,
# the localisation policy (paper Alg. 1), one device's loop (DeviceLocalizer: map loading, inputs,
# match requests, 6-DoF pose) and the baselines A2 (product ranking) and A3 (SVM).
find_package(OpenCV REQUIRED COMPONENTS core ml)

emloc_add_library(localizer INSTALL
  SOURCES localizer.cc localizer_map.cc online_localizer.cc device_localizer.cc product_ranking.cc svm_ranking.cc
          synthetic_floor.cc
  PUBLIC_LIBS emloc::sidechannel emloc::odometry Eigen3::Eigen
  PRIVATE_LIBS emloc::sensing opencv_core opencv_ml)

emloc_add_test(localizer/localizer_test SOURCES localizer_test.cc LIBS emloc::localizer LABELS unit)
emloc_add_test(localizer/baselines_test SOURCES baselines_test.cc LIBS emloc::localizer LABELS unit)
emloc_add_test(localizer/online_localizer_test SOURCES online_localizer_test.cc LIBS emloc::localizer LABELS unit)
emloc_add_test(localizer/device_localizer_test SOURCES device_localizer_test.cc LIBS emloc::localizer emloc::sensing LABELS unit)

# The localizer component (DDS; linked into emloc_launch) and its tests over real DDS (domains 61-64).
emloc_add_component(localizer SOURCES localizer_component.cc LIBS emloc::localizer emloc::sensing emloc::matcher emloc::map_client)
emloc_add_test(localizer/live_localizer_test SOURCES live_localizer_test.cc
  LIBS emloc::runtime emloc::sidechannel emloc::sensing emloc::core LABELS dds TIMEOUT 180)
if(TARGET localizer_live_localizer_test)
  add_dependencies(localizer_live_localizer_test emloc_launch emloc_map)
endif()

# One filter update with 2,000 particles on a 10,000-node graph; reported, never asserted.
if(EMLOC_BUILD_BENCHMARKS)
  add_executable(emloc_localizer_benchmark ${PROJECT_SOURCE_DIR}/tests/benchmarks/localizer_benchmark.cc)
  target_link_libraries(emloc_localizer_benchmark PRIVATE emloc::localizer benchmark::benchmark)
  emloc_set_warnings(emloc_localizer_benchmark)
endif()
