#pragma once

// emloc_launch: runs the components of a launch config (launch_config.h), like
// `ros2 launch` with composable nodes in component containers.
//
//   emloc_launch <launch_config.yaml> [--process NAME] [--duration S] [--list] [--help]
//   (the command line: tools/launch/launch_cli.h)
//
// The whole config is parsed and validated first. When all components belong
// to one process, this process creates one DDS participant, constructs,
// configures and activates every component in file order, runs until SIGINT,
// SIGTERM, a component's RequestShutdown() or --duration, then deactivates,
// cleans up and shuts down all in reverse order (exit 0). A failure on the way
// up tears down what was started and exits 1 with one error line.
//
// With several process names the parent spawns `emloc_launch <config>
// --process NAME` (its own executable) per process, each in its own process
// group; it forwards SIGINT/SIGTERM, ends the launch when any child exits,
// SIGKILLs children still alive shutdown_timeout_s after the shutdown began,
// and exits non-zero when any child failed. A child dies with its parent
// (PR_SET_PDEATHSIG), so an orphan never keeps publishing.
//
// Signals are blocked in every thread and taken by sigwait() on one dedicated
// thread: no work ever runs in a signal handler.

#include <string>
#include <vector>

#include "emloc/runtime/launch_config.h"

namespace emloc::runtime {

class ComponentRegistry;

struct LaunchOptions {
  // The launch config to run; required unless `list`.
  std::string config_path;
  // Run only this process's components (set by the parent for its children);
  // empty: run everything, spawning children when there are several processes.
  std::string process;
  // Stop after this many seconds; 0 runs until a signal or RequestShutdown.
  double duration_s = 0.0;
  // Print the registered component types and exit.
  bool list = false;

  bool Check(std::string* error) const;
};

// Runs a launch as described above; returns the process exit code. Errors are
// printed as one line `emloc_launch: error: <message>` on stderr. Must be
// called from the main thread before any other thread exists (it blocks
// signals for the threads that follow).
int RunLaunch(const LaunchOptions& options, const ComponentRegistry& registry);

}  // namespace emloc::runtime
