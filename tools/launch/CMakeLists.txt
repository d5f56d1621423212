# emloc::launch_cli: the `emloc_launch` command line (flags -> runtime::LaunchOptions ->
# runtime::RunLaunch). The executable itself links every component and is made by
# emloc_add_launcher() (components/runtime/component.cmake) at the end of the configure run.
emloc_add_library(launch_cli
  SOURCES launch_cli.cc
  PUBLIC_LIBS emloc::runtime emloc::tool_common)
emloc_add_test(launch/launch_cli_test SOURCES launch_cli_test.cc LIBS emloc::launch_cli LABELS unit)
