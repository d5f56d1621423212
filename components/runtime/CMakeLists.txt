# emloc::runtime -- the only layer (with emloc::msg) that links Cyclone DDS:
# DDS wrappers, QoS profiles, sample validation (dds.cmake), and the component
# base, lifecycle, parameters, registry and launcher (component.cmake).
add_library(emloc_runtime SHARED)
add_library(emloc::runtime ALIAS emloc_runtime)
target_include_directories(emloc_runtime PUBLIC
  $<BUILD_INTERFACE:${EMLOC_INCLUDE_ROOT}> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(emloc_runtime PUBLIC emloc::msg CycloneDDS::ddsc yaml-cpp Threads::Threads
  PRIVATE emloc::core)
set_target_properties(emloc_runtime PROPERTIES LINKER_LANGUAGE CXX)
emloc_set_warnings(emloc_runtime)
emloc_install_library(emloc_runtime runtime)
emloc_install_headers(${CMAKE_CURRENT_SOURCE_DIR})

include(${CMAKE_CURRENT_SOURCE_DIR}/dds.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/component.cmake)
