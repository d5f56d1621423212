// emloc_eval simcal: see eval_simcal.h.

#include "tools/eval/eval_simcal.h"

#include <CLI/CLI.hpp>

#include <algorithm>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "emloc/sidechannel/floor_protocol.h"
#include "emloc/simulation/calibration.h"
#include "tools/common/cli.h"
#include "tools/common/json.h"
#include "tools/eval/eval_floor.h"

namespace emloc::eval {

namespace {

namespace fs = std::filesystem;
using tools::Json;
using tools::Real;

// Every path file of the floor (map and test paths), sorted by name, the first max_paths of them.
std::vector<core::SensorTrace> ReadAllPaths(const SimcalEvalOptions& options, std::ostream& err) {
  std::string error;
  const std::optional<sidechannel::FloorSplit> split = sidechannel::SplitFloor(options.floor, {}, &error);
  if (!split) throw std::runtime_error(error);
  std::vector<fs::path> files = split->map_paths;
  files.insert(files.end(), split->test_paths.begin(), split->test_paths.end());
  std::sort(files.begin(), files.end(),
            [](const fs::path& a, const fs::path& b) { return a.filename().string() < b.filename().string(); });
  if (options.max_paths > 0 && files.size() > static_cast<size_t>(options.max_paths)) {
    files.resize(options.max_paths);
  }
  std::vector<core::SensorTrace> traces;
  if (!ReadFloorPaths(files, "simcal", "floor", &traces, err, &error)) throw std::runtime_error(error);
  return traces;
}

Json Report(const SimcalEvalOptions& options, const simulation::CalibrationResult& r) {
  Json j;
  j["data"] = "real (ILC)";
  j["floor"] = options.floor.string();
  j["paths"] = r.traces;
  j["scans"] = r.scans;
  j["aps_per_scan_median"] = Real(r.aps_per_scan_median);
  j["aps_per_scan_p95"] = Real(r.aps_per_scan_p95);
  j["scan_interval_s_median"] = Real(r.scan_interval_s_median);
  j["scan_noise_sigma_db"] = Real(r.scan_noise_sigma_db);
  j["scan_noise_pairs"] = r.scan_noise_pairs;
  j["path_loss_exponent"] = Real(r.path_loss_exponent);
  j["tx_power_dbm_median"] = Real(r.tx_power_dbm_median);
  j["tx_power_sigma_db"] = Real(r.tx_power_sigma_db);
  j["max_range_m"] = Real(r.max_range_m);
  j["fit_residual_sigma_db"] = Real(r.fit_residual_sigma_db);
  j["shadowing_sigma_db"] = Real(r.shadowing_sigma_db);
  j["fitted_aps"] = r.fitted_aps;
  j["fitted_observations"] = r.fitted_observations;
  j["ap_density_per_100m2"] = Real(r.ap_density_per_100m2);
  j["magnetic_mean_ut"] = Real(r.magnetic_mean_ut);
  j["magnetic_std_ut"] = Real(r.magnetic_std_ut);
  j["magnetic_std_total_ut"] = Real(r.magnetic_std_total_ut);
  j["magnetic_correlation_m"] = Real(r.magnetic_correlation_m);
  j["magnetic_samples"] = r.magnetic_samples;
  j["step_frequency_hz_median"] = Real(r.step_frequency_hz_median);
  j["steps"] = r.steps;
  j["max_aps_per_scan"] = r.model.max_aps_per_scan;
  return j;
}

}  // namespace

bool SimcalEvalOptions::Check(std::string* error) const {
  if (max_paths < 0) {
    *error = "--max-paths must be >= 1";
    return false;
  }
  return true;
}

void BindSimcalEvalOptions(CLI::App& app, SimcalEvalOptions& o) {
  BindFloorAndJson(app, &o.floor, &o.json, "where to write the results (JSON; also printed on stdout)");
  app.add_option("--max-paths", o.max_paths, "use only the first N path files (sorted by name)")
      ->check(tools::kPositive)
      ->type_name("N");
  app.footer(
      "Measures the sensor simulator's model on a real ILC floor: APs per scan, scan interval, per-scan "
      "RSSI noise, path-loss exponent and shadowing, AP density, magnetic |B| mean / std / correlation "
      "length along walks, median step frequency. All path files are used.");
}

int RunSimcalEval(const SimcalEvalOptions& options, std::ostream& out, std::ostream& err) {
  const std::vector<core::SensorTrace> traces = ReadAllPaths(options, err);
  err << "simcal: fitting the sensor model on " << traces.size() << " paths\n";
  simulation::CalibrationResult result;
  std::string error;
  if (!simulation::CalibrateSensorModel(traces, {}, &result, &error)) throw std::runtime_error(error);
  const Json report = Report(options, result);
  if (!tools::WriteJsonFile(options.json, report, &error)) throw std::runtime_error(error);
  err << "simcal: wrote " << options.json.string() << "\n";
  out << tools::Dump(report);
  return 0;
}

}  // namespace emloc::eval
