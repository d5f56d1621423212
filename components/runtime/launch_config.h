#pragma once

// Launch configs: which components run, in which processes, with which
// parameters. One block per component instance, like ROS 2's
// `node_name: ros__parameters:`. Format:
//
//   launch:                   # optional
//     domain_id: 0            # DDS domain of every participant (default: Cyclone's
//                             #   default domain, i.e. CYCLONEDDS_URI or 0)
//     shutdown_timeout_s: 2   # after SIGINT/SIGTERM: how long teardown may take
//                             #   before children are killed (default 2)
//     log_level: info         # debug | info | warn | error (default: EMLOC_LOG_LEVEL or info)
//   components:               # required, at least one
//     ping:                   # instance name: [A-Za-z0-9_]+, unique
//       type: ping            # required: a registered component type (emloc_launch --list)
//       process: main         # optional, default "main": components with the same
//                             #   process name share one process and one DDS participant
//       device_id: phone1     # optional: the device the component serves
//       parameters:           # optional: the component's own keys (parameters.h)
//         topic: demo/ping
//         period_ms: 100
//
// Components are constructed, configured and activated in file order and torn
// down in reverse. Everything except the parameter values is validated here; a
// parameter is type-checked when its component reads it in Configure, and an
// unknown parameter key is reported then (Parameters::CheckAllUsed).
//
// Every error names the file (with a line where known), the component and the
// key: `demo.yaml:7: component 'ping': key 'typo': unknown key (expected type,
// process, device_id, parameters)`. Only the first error is reported.

#include <cstdint>
#include <istream>
#include <optional>
#include <string>
#include <vector>

#include "emloc/runtime/lifecycle.h"
#include "emloc/runtime/parameters.h"

namespace emloc::runtime {

class ComponentRegistry;

struct ComponentConfig {
  std::string name;
  std::string type;
  std::string process = "main";
  std::string device_id;
  Parameters parameters;
  int line = 0;  // 1-based line of the instance name in the file
};

struct LaunchConfig {
  // The file name as given; used in every message.
  std::string file;
  // DDS domain; std::nullopt means Cyclone's default (DDS_DOMAIN_DEFAULT).
  std::optional<uint32_t> domain_id;
  // Teardown budget after a shutdown request, in seconds.
  double shutdown_timeout_s = 2.0;
  // "debug" | "info" | "warn" | "error"; empty keeps the environment's level.
  std::string log_level;
  // DDS Security (security.h): the credentials folder of scripts/make_security.sh and this
  // process's identity in it; both empty = no security. Relative dirs are relative to the
  // launch config's folder. Needs domain_id (the governance names the domain).
  std::string security_dir;
  std::string security_identity;
  // In file order.
  std::vector<ComponentConfig> components;

  // Process names in order of first appearance.
  std::vector<std::string> ProcessNames() const;
  // The components of `process`, in file order.
  std::vector<const ComponentConfig*> ComponentsOf(const std::string& process) const;
};

// Parses a launch config. `file` names it in messages. When `registry` is not
// null every `type:` must be registered there.
Status ParseLaunchConfig(std::istream& in, const std::string& file,
                         const ComponentRegistry* registry, LaunchConfig* config);
Status ParseLaunchConfigText(const std::string& text, const std::string& file,
                             const ComponentRegistry* registry, LaunchConfig* config);
// Reads `path` (an error when it cannot be read) and parses it.
Status LoadLaunchConfig(const std::string& path, const ComponentRegistry* registry,
                        LaunchConfig* config);

}  // namespace emloc::runtime
