# The command-line tools: thin mains over libraries that are tested (COLMAP's exe/). Flags are
# bound with CLI11 (tools/common), JSON is written with nlohmann-json (components/core/json.h).
#   emloc_map      inspect and create map files        (map/)
#   emloc_eval     the evaluation experiments           (eval/)
#   emloc_launch   run components from a launch config (launch/)
#   emloc_dds_peer helper process of the DDS tests      (dds_peer/)
find_package(CLI11 CONFIG REQUIRED)

add_subdirectory(common)
add_subdirectory(map)
add_subdirectory(eval)
add_subdirectory(launch)
add_subdirectory(dds_peer)
