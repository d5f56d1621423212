#include "tools/launch/launch_cli.h"

#include <CLI/CLI.hpp>

#include "emloc/runtime/registry.h"
#include "tools/common/cli.h"

namespace emloc::runtime {

void BindLaunchOptions(CLI::App& app, LaunchOptions& o) {
  app.add_option("CONFIG", o.config_path, "the launch config (launch_configs/README.md)")->type_name("YAML");
  app.add_option("--process", o.process, "run only the components of process NAME (used for children)")
      ->type_name("NAME");
  app.add_option("--duration", o.duration_s, "stop after S seconds (0: run until stopped)")
      ->check(tools::kNonNegative)
      ->type_name("S");
  app.add_flag("--list", o.list, "print the registered component types");
}

int RunLaunchCli(const std::vector<std::string>& args, const ComponentRegistry& registry, std::ostream& out,
                 std::ostream& err) {
  CLI::App app(
      "Runs the components of a launch config (see launch_configs/README.md) until SIGINT/SIGTERM, a "
      "component ends the launch, or --duration seconds passed.",
      "emloc_launch");
  tools::UseConventions(app);
  tools::CommandRun selected;
  tools::SetCommand<LaunchOptions>(
      app, BindLaunchOptions,
      [&registry](const LaunchOptions& options, std::ostream&, std::ostream&) { return RunLaunch(options, registry); },
      &selected);
  return tools::ParseAndRun(app, args, selected, out, err);
}

}  // namespace emloc::runtime
