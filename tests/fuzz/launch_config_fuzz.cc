// Fuzz target: launch configs and component parameters (components/runtime/launch_config.h,
// parameters.h).
//
// Input: YAML text. It is parsed as a launch config; every component's parameters are then read
// the way components read them: every key through every typed Get (each on a fresh copy, since a
// Get records usage and errors), a Require of an absent key, CheckAllUsed and status. The same
// text is also parsed as a bare `parameters:` block (Parameters::FromYamlText, the command-line
// override path).

#include <cstdint>
#include <string>
#include <vector>

#include "emloc/runtime/launch_config.h"
#include "emloc/runtime/parameters.h"

namespace {

using emloc::runtime::Parameters;

void ReadEveryKey(const Parameters& parameters) {
  for (const std::string& key : parameters.Keys()) {
    {
      Parameters p = parameters;
      bool v = false;
      p.Get(key, &v);
    }
    {
      Parameters p = parameters;
      int64_t v = 0;
      p.Get(key, &v);
    }
    {
      Parameters p = parameters;
      int v = 0;
      p.Get(key, &v);
    }
    {
      Parameters p = parameters;
      double v = 0.0;
      p.Get(key, &v);
    }
    {
      Parameters p = parameters;
      std::string v;
      p.Get(key, &v);
    }
    {
      Parameters p = parameters;
      std::vector<double> v;
      p.Get(key, &v);
    }
    {
      Parameters p = parameters;
      std::vector<std::string> v;
      p.Get(key, &v);
    }
  }
  Parameters p = parameters;
  std::string absent;
  p.Require("fuzz_absent_key", &absent);
  if (!p.Keys().empty()) {
    std::string first;
    p.Get(p.Keys().front(), &first);
  }
  (void)p.CheckAllUsed();
  (void)p.CheckAllUsed();  // errors are reported once
  (void)p.status().message();
  p.ResetUsage();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  emloc::runtime::LaunchConfig config;
  const emloc::runtime::Status status =
      emloc::runtime::ParseLaunchConfigText(text, "fuzz.yaml", nullptr, &config);
  if (status.ok()) {
    (void)config.ProcessNames();
    for (const emloc::runtime::ComponentConfig& component : config.components) {
      (void)config.ComponentsOf(component.process);
      ReadEveryKey(component.parameters);
    }
  }
  Parameters parameters;
  std::string error;
  if (Parameters::FromYamlText(text, "fuzz.yaml", "fuzz", &parameters, &error)) {
    ReadEveryKey(parameters);
  }
  return 0;
}
