# emloc::map_cli (the `emloc_map` command line as a tested library) and the emloc_map executable.
# The COLMAP driver, stereo, graph builder and pose graph join this folder as their own libraries.
emloc_add_library(map_cli
  SOURCES map_cli.cc
  PUBLIC_LIBS emloc::core)

add_executable(emloc_map emloc_map_main.cc)
target_link_libraries(emloc_map PRIVATE emloc::map_cli)
emloc_set_warnings(emloc_map)

emloc_add_test(mapping/map_cli_test SOURCES map_cli_test.cc LIBS emloc::map_cli LABELS unit)
