#pragma once

// emloc_eval simcal: calibrates the sensor simulator (components/simulation) on a real ILC floor.
//
// Reads every path file of the floor (map and test paths alike: this measures the sensors, it
// scores nothing), estimates the SensorModel values with simulation::CalibrateSensorModel
// (calibration.h says how each is measured) and writes them as JSON. The SensorModel defaults
// are the values this command measures on ilc/site1/F3 (components/simulation/README.md).

#include <filesystem>
#include <ostream>
#include <string>

namespace CLI {
class App;
}

namespace emloc::eval {

struct SimcalEvalOptions {
  std::filesystem::path floor;  // ILC floor folder (DIR/path_data_files/*.txt[.gz] or the files in DIR)
  std::filesystem::path json;   // where the results are written (JSON; also printed on stdout)
  int max_paths = 0;            // use only the first N path files, sorted by name (0: all)

  bool Check(std::string* error) const;
};

void BindSimcalEvalOptions(CLI::App& app, SimcalEvalOptions& options);

// Writes the measured model (keys data, floor, paths, scans, aps_per_scan_median, ...) to
// options.json and `out`; progress on `err`. Throws std::runtime_error for unreadable data or a
// failed fit.
int RunSimcalEval(const SimcalEvalOptions& options, std::ostream& out, std::ostream& err);

}  // namespace emloc::eval
