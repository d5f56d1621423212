// emloc_eval ranking: see eval_ranking.h.

#include "tools/eval/eval_ranking.h"

#include <CLI/CLI.hpp>

#include <cstdint>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "emloc/sidechannel/floor_protocol.h"
#include "emloc/sidechannel/radio_graph.h"
#include "emloc/sidechannel/ranking.h"
#include "tools/common/cli.h"
#include "tools/common/json.h"
#include "tools/eval/eval_floor.h"
#include "tools/eval/eval_settings.h"

namespace emloc::eval {

namespace {

namespace fs = std::filesystem;
namespace sc = emloc::sidechannel;
using tools::Json;
using tools::Real;

// The magnetic scales --calibrate sweeps (s_w = 1).
const std::vector<double> kCalibrationGrid = {0.03, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0, 3.0, 5.0, 10.0, 30.0, 100.0};

// The graph's and the ranking's options: defaults, then --set, then the scales.
struct RankingSetup {
  sc::RadioGraphOptions graph;
  sc::RankingOptions ranking;
};

bool ApplySetting(const Setting& s, RankingSetup* setup, std::string* error) {
  sc::RadioGraphOptions& g = setup->graph;
  sc::RankingOptions& r = setup->ranking;
  const double x = s.value;
  if (s.key == "wifi_missing_dbm") {
    r.wifi.missing_rssi_dbm = x;
  } else if (s.key == "wifi_missing_var") {
    r.wifi.missing_variance_db2 = x;
  } else if (s.key == "wifi_min_var") {
    g.wifi.min_variance_db2 = x;
  } else if (s.key == "wifi_min_rssi") {
    g.wifi.min_rssi_dbm = x;
  } else if (s.key == "node_wifi_window_s") {
    g.wifi_half_window_ns = static_cast<int64_t>(x * 1e9);
  } else if (s.key == "magnetic_length_m") {
    g.magnetic.length = x;
  } else if (s.key == "magnetic_spacing_m") {
    g.magnetic.spacing = x;
  } else if (s.key == "magnetic_subtract_mean") {
    g.magnetic.subtract_mean = x != 0.0;
  } else if (s.key == "magnetic_both_directions") {
    r.magnetic_both_directions = x != 0.0;
  } else if (s.key == "dtw_band") {
    r.dtw.band = static_cast<int>(x);
  } else {
    *error = "--set: unknown key '" + s.key + "'";
    return false;
  }
  return true;
}

// False with *error (a usage error) when a setting is malformed, unknown or out of range.
bool ResolveSetup(const RankingEvalOptions& o, RankingSetup* setup, std::string* error) {
  std::vector<Setting> settings;
  if (!ParseSettings(o.settings, &settings, error)) return false;
  for (const Setting& s : settings) {
    if (!ApplySetting(s, setup, error)) return false;
  }
  std::string why;
  if (!setup->graph.Check(&why)) {
    *error = "--set: " + why;
    return false;
  }
  sc::RankingOptions& r = setup->ranking;
  r.wifi_fingerprint = setup->graph.wifi;
  r.magnetic_segment = setup->graph.magnetic;
  r.wifi.scale = o.calibrate ? 1.0 : o.wifi_scale;
  r.dtw.scale = o.magnetic_scale;
  r.exclude_same_trace = o.calibrate;
  if (!r.Check(&why)) {
    *error = "--set: " + why;
    return false;
  }
  return true;
}

struct Floor {
  std::vector<core::SensorTrace> map_traces, test_traces;  // no test traces with --calibrate
  sc::RadioGraph graph;
  std::optional<sc::Coverage> coverage;  // within protocol.coverage_radius_m of a mapping walk
  sc::FloorProtocolOptions protocol;
};

Floor LoadFloor(const RankingEvalOptions& o, const RankingSetup& setup, std::ostream& err) {
  Floor f;
  std::string error;
  auto split = sc::SplitFloor(o.floor, f.protocol, &error);
  if (!split) throw std::runtime_error(error);
  if (o.max_map_paths && split->map_paths.size() > o.max_map_paths) split->map_paths.resize(o.max_map_paths);
  if (o.max_test_paths && split->test_paths.size() > o.max_test_paths) split->test_paths.resize(o.max_test_paths);
  if (!ReadFloorPaths(split->map_paths, "ranking", "map", &f.map_traces, err, &error) ||
      (!o.calibrate && !ReadFloorPaths(split->test_paths, "ranking", "test", &f.test_traces, err, &error))) {
    throw std::runtime_error(error);
  }
  f.graph = sc::BuildRadioGraph(f.map_traces, setup.graph);
  err << "ranking: radio graph of " << f.graph.nodes.size() << " nodes, " << f.graph.edges.size() << " edges from "
      << f.map_traces.size() << " map paths\n";
  if (f.graph.nodes.empty()) throw std::runtime_error("the map paths give no node (no waypoints?)");
  std::vector<std::vector<core::Waypoint>> walks;
  for (const auto& t : f.map_traces) walks.push_back(t.waypoints);
  f.coverage.emplace(walks, f.protocol.coverage_radius_m);
  return f;
}

// One RankingResult as the report's keys (scans ... ms_per_scan).
void AddResult(const sc::RankingResult& r, const sc::RankingOptions& options, Json* j) {
  (*j)["scans"] = r.scans;
  (*j)["covered_scans"] = r.covered;
  (*j)["coverage"] = Real(r.Coverage());
  (*j)["covered_scans_without_magnetic"] = r.no_magnetic;
  Json hit_rate, median_error, ms_per_scan;
  for (int m = 0; m < sc::kNumModalities; ++m) {
    Json by_k;
    for (size_t k = 0; k < options.ks.size(); ++k) by_k[std::to_string(options.ks[k])] = Real(r.HitRate(m, k));
    hit_rate[sc::ModalityName(m)] = by_k;
    median_error[sc::ModalityName(m)] = Real(r.MedianError(m));
    ms_per_scan[sc::ModalityName(m)] = Real(r.MedianMs(m));
  }
  (*j)["hit_rate"] = hit_rate;
  (*j)["median_error_m"] = median_error;
  (*j)["ms_per_scan"] = ms_per_scan;
}

// Leave-one-path-out over the mapping paths: each mapping path is covered by, and ranks
// against, the other mapping paths only; s_m swept with s_w = 1. Adds mode, sweep and the best
// scale to *report.
void Calibrate(const RankingEvalOptions& o, const Floor& f, sc::RankingOptions options, Json* report,
               std::ostream& err) {
  // An explicit --magnetic-scale evaluates that one value (for sweeps of the other knobs).
  const std::vector<double> grid = o.magnetic_scale_given ? std::vector<double>{o.magnetic_scale} : kCalibrationGrid;
  Json sweep = Json::array();
  double best_scale = grid[0], best_hit = -1.0;
  for (const double scale : grid) {
    options.dtw.scale = scale;
    sc::RankingResult r;
    for (size_t q = 0; q < f.map_traces.size(); ++q) {
      std::vector<std::vector<core::Waypoint>> others;
      for (size_t other = 0; other < f.map_traces.size(); ++other) {
        if (other != q) others.push_back(f.map_traces[other].waypoints);
      }
      const sc::Coverage loo(others, f.protocol.coverage_radius_m);
      sc::Accumulate(sc::EvaluateRanking(f.graph, {f.map_traces[q]}, loo, options), &r);
    }
    err << "ranking: calibrate magnetic_scale " << scale << ": product top-1 " << r.HitRate(sc::kProduct, 0)
        << " (wifi " << r.HitRate(sc::kWifi, 0) << ", magnetic " << r.HitRate(sc::kMagnetic, 0) << ")\n";
    if (r.HitRate(sc::kProduct, 0) > best_hit) {
      best_hit = r.HitRate(sc::kProduct, 0);
      best_scale = scale;
    }
    Json row;
    row["magnetic_scale"] = Real(scale);
    AddResult(r, options, &row);
    sweep.push_back(row);
  }
  (*report)["mode"] = "calibrate (leave-one-path-out on the mapping paths, wifi_scale 1)";
  (*report)["sweep"] = sweep;
  (*report)["best_magnetic_scale"] = Real(best_scale);
  (*report)["best_product_hit_rate_1"] = Real(best_hit);
}

// Every test path's scans against the graph of the mapping paths; adds the scales and the
// result to *report.
void Evaluate(const RankingEvalOptions& o, const Floor& f, const sc::RankingOptions& options, Json* report,
              std::ostream& err) {
  size_t done = 0;
  sc::RankingResult total;
  // One path at a time for progress; the per-scan records are merged.
  for (const core::SensorTrace& t : f.test_traces) {
    const sc::RankingResult r = sc::EvaluateRanking(f.graph, {t}, *f.coverage, options);
    sc::Accumulate(r, &total);
    err << "ranking: test path " << ++done << "/" << f.test_traces.size() << " " << t.name << ": " << r.covered
        << "/" << r.scans << " scans covered\n";
  }
  total.nodes = f.graph.nodes.size();
  (*report)["wifi_scale"] = Real(o.wifi_scale);
  (*report)["magnetic_scale"] = Real(o.magnetic_scale);
  AddResult(total, options, report);
  err << "ranking: product top-1/5/10 " << total.HitRate(sc::kProduct, 0) << " / " << total.HitRate(sc::kProduct, 1)
      << " / " << total.HitRate(sc::kProduct, 2) << ", coverage " << total.Coverage() << "\n";
}

}  // namespace

bool RankingEvalOptions::Check(std::string* error) const {
  RankingSetup setup;
  return ResolveSetup(*this, &setup, error);
}

void BindRankingEvalOptions(CLI::App& app, RankingEvalOptions& o) {
  BindFloorAndJson(app, &o.floor, &o.json);
  BindPathLimits(app, &o.max_test_paths, &o.max_map_paths);
  app.add_option("--wifi-scale", o.wifi_scale, "s_w, nats per AP (--calibrate: 1)")
      ->check(tools::kPositive)
      ->type_name("S")
      ->capture_default_str();
  app.add_option("--magnetic-scale", o.magnetic_scale, "s_m, uT per DTW sample (--calibrate: evaluate this one)")
      ->check(tools::kPositive)
      ->type_name("S")
      ->capture_default_str()
      ->each([&o](const std::string&) { o.magnetic_scale_given = true; });
  app.add_flag("--calibrate", o.calibrate,
               "query the mapping paths leave-one-path-out and sweep the magnetic scale instead");
  app.add_option("--set", o.settings, "expert knob for sweeps, key=value (keys below); repeatable")
      ->check(kKeyValue)
      ->type_name("KEY=VALUE")
      ->take_all()
      ->allow_extra_args(false);  // one key=value per --set
  app.footer(
      "Builds the radio-only graph (a node every 1 m, WiFi + magnetic fingerprints) from the floor's "
      "mapping paths (sorted path files, index % 4 != 3) and ranks its nodes for every WiFi scan of the "
      "test paths (index % 4 == 3) by WiFi, magnetic and their product. Hit at k: one of the top-k nodes "
      "within 3 m of ground truth, over covered scans (within 3 m of a mapping walk). --calibrate instead "
      "queries the mapping paths leave-one-path-out and sweeps the magnetic scale (see eval_ranking.h).\n"
      "--set keys (sweeps): wifi_missing_dbm, wifi_missing_var, wifi_min_var, wifi_min_rssi, "
      "node_wifi_window_s, magnetic_length_m, magnetic_spacing_m, magnetic_subtract_mean, dtw_band, "
      "magnetic_both_directions (0/1)");
}

int RunRankingEval(const RankingEvalOptions& options, std::ostream& /*out: nothing printed*/, std::ostream& err) {
  RankingSetup setup;
  std::string error;
  if (!ResolveSetup(options, &setup, &error)) throw tools::UsageError(error);
  const Floor floor = LoadFloor(options, setup, err);
  Json report;
  report["data"] = "real (ILC)";
  report["floor"] = options.floor.generic_string();
  report["map_paths"] = floor.map_traces.size();
  report["test_paths"] = options.calibrate ? 0 : floor.test_traces.size();
  report["nodes"] = floor.graph.nodes.size();
  report["settings"] = SettingsJson(options.settings);
  if (options.calibrate) {
    Calibrate(options, floor, setup.ranking, &report, err);
  } else {
    Evaluate(options, floor, setup.ranking, &report, err);
  }
  if (!tools::WriteJsonFile(options.json, report, &error)) throw std::runtime_error(error);
  return 0;
}

}  // namespace emloc::eval
