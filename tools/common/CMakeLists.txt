# emloc::tool_common: the tools' command-line conventions (cli.h, on CLI11) and their JSON
# output (json.h: the core's nlohmann-json helpers).
emloc_add_library(tool_common
  SOURCES cli.cc
  PUBLIC_LIBS CLI11::CLI11 emloc::core)
emloc_add_test(tools/common_test SOURCES common_test.cc LIBS emloc::tool_common LABELS unit)
