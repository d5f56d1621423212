# emloc::odometry -- the filter's motion input (no DDS): pedestrian dead
# reckoning (step detection, step length, heading) and odometry increments.
emloc_add_library(odometry INSTALL
  SOURCES motion.cc step_detector.cc step_length.cc heading.cc pdr.cc sample_order.cc synthetic_walk.cc
  PUBLIC_LIBS emloc::core Eigen3::Eigen)

# The pdr component (DDS; linked into emloc_launch). emloc_add_component comes with the runtime,
# added before this folder in components/CMakeLists.txt.
emloc_add_component(pdr SOURCES pdr_component.cc LIBS emloc::odometry emloc::sidechannel emloc::sensing)

emloc_add_test(odometry/motion_test SOURCES motion_test.cc LIBS emloc::odometry)
emloc_add_test(odometry/step_detector_test SOURCES step_detector_test.cc LIBS emloc::odometry)
emloc_add_test(odometry/step_length_test SOURCES step_length_test.cc LIBS emloc::odometry)
emloc_add_test(odometry/heading_test SOURCES heading_test.cc LIBS emloc::odometry)
emloc_add_test(odometry/pdr_test SOURCES pdr_test.cc LIBS emloc::odometry emloc::sensing)
emloc_add_test(odometry/sample_order_test SOURCES sample_order_test.cc LIBS emloc::odometry)

if(EMLOC_BUILD_BENCHMARKS)
  # PDR cost per IMU sample on a synthetic walk (reported, never asserted).
  add_executable(emloc_pdr_benchmark ${PROJECT_SOURCE_DIR}/tests/benchmarks/pdr_benchmark.cc)
  target_link_libraries(emloc_pdr_benchmark PRIVATE emloc::odometry benchmark::benchmark)
  emloc_set_warnings(emloc_pdr_benchmark)
endif()
