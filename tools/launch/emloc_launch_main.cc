// emloc_launch: runs the components of a launch config (tools/launch/launch_cli.h,
// components/runtime/launcher.h). Linked with every registered component.
#include <iostream>

#include "emloc/runtime/registry.h"
#include "tools/common/cli.h"
#include "tools/launch/launch_cli.h"

int main(int argc, char** argv) {
  return emloc::runtime::RunLaunchCli(emloc::tools::Args(argc, argv), emloc::runtime::ComponentRegistry::Global(),
                                      std::cout, std::cerr);
}
