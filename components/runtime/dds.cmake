# DDS wrappers, QoS profiles, sample validation and the logger (owned by the
# DDS engineer; component.cmake holds the component base and launcher).
target_sources(emloc_runtime PRIVATE
  ${CMAKE_CURRENT_LIST_DIR}/dds.cc
  ${CMAKE_CURRENT_LIST_DIR}/log.cc
  ${CMAKE_CURRENT_LIST_DIR}/qos.cc
  ${CMAKE_CURRENT_LIST_DIR}/security.cc
  ${CMAKE_CURRENT_LIST_DIR}/validate.cc)

# emloc_dds_peer, the helper process of the cross-process tests, is in tools/dds_peer.

emloc_add_test(runtime/validate_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/validate_test.cc
  LIBS emloc::runtime LABELS unit)
emloc_add_test(runtime/dds_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/dds_test.cc
  LIBS emloc::runtime LABELS unit dds TIMEOUT 120)
emloc_add_test(runtime/dds_two_process_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/dds_two_process_test.cc
  LIBS emloc::runtime LABELS dds TIMEOUT 120)
if(TARGET runtime_dds_two_process_test)
  # The test spawns build/bin/emloc_dds_peer.
  add_dependencies(runtime_dds_two_process_test emloc_dds_peer)
endif()
# DDS Security: credentials from scripts/make_security.sh (needs openssl), real plugins.
emloc_add_test(runtime/security_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/security_test.cc
  LIBS emloc::runtime LABELS dds TIMEOUT 120)
if(TARGET runtime_security_test)
  add_dependencies(runtime_security_test emloc_dds_peer)
endif()
