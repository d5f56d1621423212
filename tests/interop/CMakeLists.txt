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
  # ASan build only: Fast DDS 2.9 (Debian's libfastrtps 2.9) tears a reader down with a sized
  # delete of the wrong type (an object StatisticsReaderImpl's constructor allocates, 64 bytes,
  # is deleted by RTPSReader::~RTPSReader as a 56-byte type), reported as new-delete-type-mismatch
  # when fastdds_pose_echo deletes its DataReader. Inside libfastrtps, not EM-LOC; ASan's
  # suppression files cannot name this kind of report, so the check is off for this one test
  # (the test process and the echo child it starts), appended to the ASAN_OPTIONS setup.sh
  # exports.
  if(EMLOC_SANITIZE MATCHES "(^|,)address(,|$)")
    set_property(TEST interop/fastdds_interop_test APPEND PROPERTY
      ENVIRONMENT_MODIFICATION "ASAN_OPTIONS=string_append::new_delete_type_mismatch=0")
  endif()
endif()
