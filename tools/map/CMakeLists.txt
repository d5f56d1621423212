# emloc::map_cli (the `emloc_map` command line as a tested library) and the emloc_map executable.
find_package(SQLite3 REQUIRED)

emloc_add_library(map_cli
  SOURCES map_cli.cc
  PUBLIC_LIBS emloc::core emloc::mapping emloc::matcher emloc::localizer emloc::tool_common
  PRIVATE_LIBS emloc::simulation)

add_executable(emloc_map emloc_map_main.cc)
target_link_libraries(emloc_map PRIVATE emloc::map_cli)
emloc_set_warnings(emloc_map)
install(TARGETS emloc_map RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT tools)

emloc_add_test(map/map_cli_test SOURCES map_cli_test.cc LIBS emloc::map_cli LABELS unit)
# emloc_map simulate-sidechannels on a map of real camera poses.
emloc_add_test(map/simulate_sidechannels_test SOURCES simulate_sidechannels_test.cc
  LIBS emloc::map_cli emloc::core LABELS unit)
# Runs the real colmap binary on 8 templeRing views (about 40 s on 2 cores): in the default run.
emloc_add_test(map/map_build_test SOURCES map_build_test.cc
  LIBS emloc::mapping emloc::map_cli SQLite::SQLite3 LABELS colmap TIMEOUT 600)
if(TARGET map_map_build_test)
  add_dependencies(map_map_build_test emloc_map)
endif()
