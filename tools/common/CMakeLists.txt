# emloc::tool_common: the tools' command-line conventions (cli.h, on CLI11) and JSON output
# (json.h, on nlohmann-json).
emloc_add_library(tool_common
  SOURCES cli.cc json.cc
  PUBLIC_LIBS CLI11::CLI11 nlohmann_json::nlohmann_json
  PRIVATE_LIBS emloc::core)
emloc_add_test(tools/common_test SOURCES common_test.cc LIBS emloc::tool_common LABELS unit)
