# Interoperability with another DDS implementation: Fast DDS (Debian's libfastrtps-dev) reads
# EM-LOC's topics. Test-only; EM-LOC itself does not link Fast DDS.
find_package(fastcdr QUIET)
find_package(fastrtps QUIET)
if(NOT fastrtps_FOUND OR NOT fastcdr_FOUND)
  message(STATUS "Fast DDS not found: the interop test is not built (apt-get install libfastrtps-dev)")
  return()
endif()

add_executable(emloc_fastdds_pose_echo fastdds_pose_echo.cc)
target_link_libraries(emloc_fastdds_pose_echo PRIVATE fastrtps fastcdr emloc::tool_common)
emloc_set_warnings(emloc_fastdds_pose_echo)

emloc_add_test(interop/fastdds_interop_test SOURCES fastdds_interop_test.cc
  LIBS emloc::runtime emloc::msg LABELS dds)
if(TARGET interop_fastdds_interop_test)
  add_dependencies(interop_fastdds_interop_test emloc_fastdds_pose_echo)
endif()
