#pragma once

// The `emloc_launch` command line (runtime/launcher.h runs the launch):
//   emloc_launch <launch_config.yaml> [--process NAME] [--duration S] [--list] [--help]
// Flags are bound by CLI11 onto runtime::LaunchOptions. Exit codes: 0 after a clean shutdown,
// 1 when the launch failed, 2 for a usage error (one line `emloc_launch: error: ...`).

#include <ostream>
#include <string>
#include <vector>

#include "emloc/runtime/launcher.h"

namespace CLI {
class App;
}

namespace emloc::runtime {

class ComponentRegistry;

void BindLaunchOptions(CLI::App& app, LaunchOptions& options);

// Parses `args` (argv without the program name) and runs the launch with `registry`.
int RunLaunchCli(const std::vector<std::string>& args, const ComponentRegistry& registry, std::ostream& out,
                 std::ostream& err);

}  // namespace emloc::runtime
