// emloc_eval simcal: calibrates the sensor simulator (components/simulation) on a real ILC floor.
//
//   emloc_eval simcal --floor DIR --json OUT [--max-paths N]
//
// Reads every path file of the floor (map and test paths alike: this measures the sensors, it
// scores nothing), estimates the SensorModel values with simulation::CalibrateSensorModel
// (calibration.h says how each is measured) and writes them as JSON. The SensorModel defaults
// are the values this command measures on ilc/site1/F3 (components/simulation/README.md).

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "tools/eval/eval_cli.h"
#include "tools/eval/eval_floor.h"
#include "tools/eval/eval_util.h"
#include "components/sidechannel/floor_protocol.h"
#include "components/simulation/calibration.h"

namespace emloc::eval {

namespace {

namespace fs = std::filesystem;

constexpr const char* kUsage =
    "usage: emloc_eval simcal --floor DIR --json OUT [--max-paths N]\n"
    "  Measures the sensor simulator's model on a real ILC floor: APs per scan, scan interval,\n"
    "  per-scan RSSI noise, path-loss exponent and shadowing, AP density, magnetic |B| mean / std /\n"
    "  correlation length along walks, median step frequency. All path files are used.\n"
    "  --floor DIR      ILC floor folder (DIR/path_data_files/*.txt[.gz] or the files in DIR)\n"
    "  --json OUT       where to write the results (JSON)\n"
    "  --max-paths N    use only the first N path files (sorted by name)\n";

int Usage(std::ostream& err, const std::string& what) { return eval::UsageError(err, "simcal", what); }

}  // namespace

int RunSimcalEval(const EvalArgs& args, std::ostream& out, std::ostream& err) {
  fs::path floor_dir, json_path;
  long max_paths = -1;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    std::string v;
    if (a == "-h" || a == "--help") {
      out << kUsage;
      return 0;
    } else if (a == "--floor") {
      if (!NextValue(args, &i, &v)) return Usage(err, "--floor needs a directory");
      floor_dir = v;
    } else if (a == "--json") {
      if (!NextValue(args, &i, &v)) return Usage(err, "--json needs a file");
      json_path = v;
    } else if (a == "--max-paths") {
      if (!NextValue(args, &i, &v)) return Usage(err, "--max-paths needs a number");
      if (!ParseCount(v, 1, std::numeric_limits<long>::max(), &max_paths)) {
        return Usage(err, "--max-paths needs a positive integer, got '" + v + "'");
      }
    } else {
      return Usage(err, "unknown option '" + a + "'");
    }
  }
  if (floor_dir.empty()) return Usage(err, "--floor is required");
  if (json_path.empty()) return Usage(err, "--json is required");

  std::string error;
  const std::optional<sidechannel::FloorSplit> split = sidechannel::SplitFloor(floor_dir, {}, &error);
  if (!split) {
    err << "emloc_eval: error: simcal: " << error << "\n";
    return 1;
  }
  std::vector<fs::path> files = split->map_paths;
  files.insert(files.end(), split->test_paths.begin(), split->test_paths.end());
  std::sort(files.begin(), files.end(),
            [](const fs::path& a, const fs::path& b) { return a.filename().string() < b.filename().string(); });
  if (max_paths > 0 && files.size() > static_cast<size_t>(max_paths)) files.resize(max_paths);
  std::vector<core::SensorTrace> traces;
  if (!ReadFloorPaths(files, "simcal", "floor", &traces, err, &error)) {
    err << "emloc_eval: error: simcal: " << error << "\n";
    return 1;
  }
  err << "simcal: fitting the sensor model on " << traces.size() << " paths\n";
  simulation::CalibrationResult r;
  if (!simulation::CalibrateSensorModel(traces, {}, &r, &error)) {
    err << "emloc_eval: error: simcal: " << error << "\n";
    return 1;
  }
  std::ostringstream json;
  json << "{\n"
       << "  \"data\": \"real (ILC)\",\n"
       << "  \"floor\": " << JsonString(floor_dir.string()) << ",\n"
       << "  \"paths\": " << r.traces << ",\n"
       << "  \"scans\": " << r.scans << ",\n"
       << "  \"aps_per_scan_median\": " << JsonNumber(r.aps_per_scan_median) << ",\n"
       << "  \"aps_per_scan_p95\": " << JsonNumber(r.aps_per_scan_p95) << ",\n"
       << "  \"scan_interval_s_median\": " << JsonNumber(r.scan_interval_s_median) << ",\n"
       << "  \"scan_noise_sigma_db\": " << JsonNumber(r.scan_noise_sigma_db) << ",\n"
       << "  \"scan_noise_pairs\": " << r.scan_noise_pairs << ",\n"
       << "  \"path_loss_exponent\": " << JsonNumber(r.path_loss_exponent) << ",\n"
       << "  \"tx_power_dbm_median\": " << JsonNumber(r.tx_power_dbm_median) << ",\n"
       << "  \"tx_power_sigma_db\": " << JsonNumber(r.tx_power_sigma_db) << ",\n"
       << "  \"max_range_m\": " << JsonNumber(r.max_range_m) << ",\n"
       << "  \"fit_residual_sigma_db\": " << JsonNumber(r.fit_residual_sigma_db) << ",\n"
       << "  \"shadowing_sigma_db\": " << JsonNumber(r.shadowing_sigma_db) << ",\n"
       << "  \"fitted_aps\": " << r.fitted_aps << ",\n"
       << "  \"fitted_observations\": " << r.fitted_observations << ",\n"
       << "  \"ap_density_per_100m2\": " << JsonNumber(r.ap_density_per_100m2) << ",\n"
       << "  \"magnetic_mean_ut\": " << JsonNumber(r.magnetic_mean_ut) << ",\n"
       << "  \"magnetic_std_ut\": " << JsonNumber(r.magnetic_std_ut) << ",\n"
       << "  \"magnetic_std_total_ut\": " << JsonNumber(r.magnetic_std_total_ut) << ",\n"
       << "  \"magnetic_correlation_m\": " << JsonNumber(r.magnetic_correlation_m) << ",\n"
       << "  \"magnetic_samples\": " << r.magnetic_samples << ",\n"
       << "  \"step_frequency_hz_median\": " << JsonNumber(r.step_frequency_hz_median) << ",\n"
       << "  \"steps\": " << r.steps << ",\n"
       << "  \"max_aps_per_scan\": " << r.model.max_aps_per_scan << "\n"
       << "}\n";
  if (!WriteFileAtomically(json_path, json.str(), &error)) {
    err << "emloc_eval: error: simcal: " << error << "\n";
    return 1;
  }
  err << "simcal: wrote " << json_path.string() << "\n";
  out << json.str();
  return 0;
}

}  // namespace emloc::eval
