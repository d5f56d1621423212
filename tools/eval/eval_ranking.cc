// emloc_eval ranking: rank the radio-only graph's nodes for every WiFi scan of a floor's test
// paths by WiFi alone, magnetic alone and their product (the paper's baseline A2), under the
// fixed ILC protocol (components/sidechannel/floor_protocol.h). Real data (ILC).
//
// Likelihood scales. The product exp(-D_w/s_w) exp(-D_m/s_m) ranks like D_w/s_w + D_m/s_m, so
// only s_m/s_w matters; s_w is fixed at 1 and s_m calibrated by leave-one-path-out on the
// MAPPING paths of site1/F3 (each mapping path queries the graph of all mapping paths minus its
// own nodes; test paths are never used), taking the s_m with the best product top-1 hit rate:
//   emloc_eval ranking --floor ../shared/data/ilc/site1/F3 --json /tmp/calib.json --calibrate
// Chosen values: s_w = 1 (nats per AP), s_m = 2 (uT per DTW sample). Sweep on site1/F3
// (73 mapping paths, 3,080 nodes; 990 of 1,245 leave-one-out scans have another walk within 3 m),
// product top-1 hit rate by s_m: 0.03 -> 0.157, 0.1 -> 0.265, 0.3 -> 0.316, 0.5 -> 0.337,
// 1 -> 0.336, 1.5 -> 0.352, 2 -> 0.354, 3 -> 0.335, 10 -> 0.305, 100 -> 0.287 (WiFi alone
// 0.277, magnetic alone 0.017): a small s_m lets the weak magnetic channel dominate, a large one
// reduces the product to WiFi. The same command chose the WiFi "not seen" variance (wifi.h).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <sstream>
#include <string>
#include <vector>

#include "tools/eval/eval_cli.h"
#include "tools/eval/eval_floor.h"
#include "tools/eval/eval_util.h"
#include "components/sensing/ilc_reader.h"
#include "components/sidechannel/floor_protocol.h"
#include "components/sidechannel/radio_graph.h"
#include "components/sidechannel/ranking.h"

namespace emloc::eval {

namespace fs = std::filesystem;
namespace sc = emloc::sidechannel;

namespace {

constexpr double kDefaultWifiScale = 1.0;
constexpr double kDefaultMagneticScale = 2.0;

constexpr const char* kUsage =
    "usage: emloc_eval ranking --floor DIR --json OUT [--max-test-paths N] [--max-map-paths N]\n"
    "                          [--wifi-scale S] [--magnetic-scale S] [--calibrate] [--set k=v]...\n"
    "  --set keys (sweeps): wifi_missing_dbm, wifi_missing_var, wifi_min_var, wifi_min_rssi,\n"
    "    node_wifi_window_s, magnetic_length_m, magnetic_spacing_m, magnetic_subtract_mean, dtw_band,\n"
    "    magnetic_both_directions (0/1)\n"
    "  Builds the radio-only graph (a node every 1 m, WiFi + magnetic fingerprints) from the\n"
    "  floor's mapping paths (sorted path files, index % 4 != 3) and ranks its nodes for every\n"
    "  WiFi scan of the test paths (index % 4 == 3) by WiFi, magnetic and their product.\n"
    "  Hit at k: one of the top-k nodes within 3 m of ground truth, over covered scans (within\n"
    "  3 m of a mapping walk). --calibrate instead queries the mapping paths leave-one-path-out\n"
    "  and sweeps the magnetic scale (see the header of eval_ranking.cc).\n";

int UsageError(std::ostream& err, const std::string& what) { return eval::UsageError(err, "ranking", what); }

bool ParsePositive(const std::string& text, double* value) {
  double v = 0;
  if (!ParseFiniteNumber(text, &v) || !(v > 0.0)) return false;
  *value = v;
  return true;
}

void WriteResult(std::ostream& j, const sc::RankingResult& r, const sc::RankingOptions& options,
                 const std::string& indent) {
  j << indent << "\"scans\": " << r.scans << ",\n";
  j << indent << "\"covered_scans\": " << r.covered << ",\n";
  j << indent << "\"coverage\": " << JsonNumber(r.Coverage()) << ",\n";
  j << indent << "\"covered_scans_without_magnetic\": " << r.no_magnetic << ",\n";
  j << indent << "\"hit_rate\": {";
  for (int m = 0; m < sc::kNumModalities; ++m) {
    j << (m ? ", " : "") << "\"" << sc::ModalityName(m) << "\": {";
    for (size_t k = 0; k < options.ks.size(); ++k) {
      j << (k ? ", " : "") << "\"" << options.ks[k] << "\": " << JsonNumber(r.HitRate(m, k));
    }
    j << "}";
  }
  j << "},\n";
  j << indent << "\"median_error_m\": {";
  for (int m = 0; m < sc::kNumModalities; ++m) {
    j << (m ? ", " : "") << "\"" << sc::ModalityName(m) << "\": " << JsonNumber(r.MedianError(m));
  }
  j << "},\n";
  j << indent << "\"ms_per_scan\": {";
  for (int m = 0; m < sc::kNumModalities; ++m) {
    j << (m ? ", " : "") << "\"" << sc::ModalityName(m) << "\": " << JsonNumber(r.MedianMs(m));
  }
  j << "}";
}

}  // namespace

int RunRankingEval(const EvalArgs& args, std::ostream& out, std::ostream& err) {
  fs::path floor_dir, json_path;
  size_t max_test = 0, max_map = 0;  // 0: all
  double wifi_scale = kDefaultWifiScale, magnetic_scale = kDefaultMagneticScale;
  bool calibrate = false;
  bool magnetic_scale_given = false;
  std::vector<std::pair<std::string, std::string>> overrides;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    auto value = [&](std::string* v) { return NextValue(args, &i, v); };
    std::string v;
    if (a == "-h" || a == "--help") {
      out << kUsage;
      return 0;
    } else if (a == "--floor") {
      if (!value(&v)) return UsageError(err, "--floor needs a directory");
      floor_dir = v;
    } else if (a == "--json") {
      if (!value(&v)) return UsageError(err, "--json needs a file");
      json_path = v;
    } else if (a == "--max-test-paths" || a == "--max-map-paths") {
      double n = 0;
      if (!value(&v) || !ParsePositive(v, &n) || n != std::floor(n)) {
        return UsageError(err, a + " needs a positive integer");
      }
      (a == "--max-test-paths" ? max_test : max_map) = static_cast<size_t>(n);
    } else if (a == "--wifi-scale" || a == "--magnetic-scale") {
      double s = 0;
      if (!value(&v) || !ParsePositive(v, &s)) return UsageError(err, a + " needs a positive number");
      (a == "--wifi-scale" ? wifi_scale : magnetic_scale) = s;
      magnetic_scale_given |= a == "--magnetic-scale";
    } else if (a == "--set") {
      // Expert knobs for sweeps: --set key=value (keys in kUsage).
      if (!value(&v) || v.find('=') == std::string::npos) return UsageError(err, "--set needs key=value");
      overrides.emplace_back(v.substr(0, v.find('=')), v.substr(v.find('=') + 1));
    } else if (a == "--calibrate") {
      calibrate = true;
    } else {
      return UsageError(err, "unknown option '" + a + "'");
    }
  }
  if (floor_dir.empty()) return UsageError(err, "--floor is required");
  if (json_path.empty()) return UsageError(err, "--json is required");

  std::string error;
  const sc::FloorProtocolOptions protocol;
  auto split = sc::SplitFloor(floor_dir, protocol, &error);
  if (!split) {
    err << "emloc_eval: error: ranking: " << error << "\n";
    return 1;
  }
  if (max_map && split->map_paths.size() > max_map) split->map_paths.resize(max_map);
  if (max_test && split->test_paths.size() > max_test) split->test_paths.resize(max_test);
  std::vector<core::SensorTrace> map_traces, test_traces;
  if (!ReadFloorPaths(split->map_paths, "ranking", "map", &map_traces, err, &error) ||
      (!calibrate && !ReadFloorPaths(split->test_paths, "ranking", "test", &test_traces, err, &error))) {
    err << "emloc_eval: error: ranking: " << error << "\n";
    return 1;
  }

  sc::RadioGraphOptions graph_options;
  sc::RankingOptions options;
  for (const auto& [key, text] : overrides) {
    char* end = nullptr;
    const double x = std::strtod(text.c_str(), &end);
    if (end == text.c_str() || *end != '\0' || !std::isfinite(x)) {
      return UsageError(err, "--set " + key + ": not a number");
    }
    if (key == "wifi_missing_dbm") {
      options.wifi.missing_rssi_dbm = x;
    } else if (key == "wifi_missing_var") {
      options.wifi.missing_variance_db2 = x;
    } else if (key == "wifi_min_var") {
      graph_options.wifi.min_variance_db2 = x;
    } else if (key == "wifi_min_rssi") {
      graph_options.wifi.min_rssi_dbm = x;
    } else if (key == "node_wifi_window_s") {
      graph_options.wifi_half_window_ns = static_cast<int64_t>(x * 1e9);
    } else if (key == "magnetic_length_m") {
      graph_options.magnetic.length = x;
    } else if (key == "magnetic_spacing_m") {
      graph_options.magnetic.spacing = x;
    } else if (key == "magnetic_subtract_mean") {
      graph_options.magnetic.subtract_mean = x != 0.0;
    } else if (key == "magnetic_both_directions") {
      options.magnetic_both_directions = x != 0.0;
    } else if (key == "dtw_band") {
      options.dtw.band = static_cast<int>(x);
    } else {
      return UsageError(err, "--set: unknown key '" + key + "'");
    }
  }
  std::string why;
  if (!graph_options.Check(&why)) return UsageError(err, "--set: " + why);
  const sc::RadioGraph graph = sc::BuildRadioGraph(map_traces, graph_options);
  err << "ranking: radio graph of " << graph.nodes.size() << " nodes, " << graph.edges.size()
      << " edges from " << map_traces.size() << " map paths\n";
  if (graph.nodes.empty()) {
    err << "emloc_eval: error: ranking: the map paths give no node (no waypoints?)\n";
    return 1;
  }
  std::vector<std::vector<core::Waypoint>> walks;
  for (const auto& t : map_traces) walks.push_back(t.waypoints);
  const sc::Coverage coverage(walks, protocol.coverage_radius_m);

  options.wifi_fingerprint = graph_options.wifi;
  options.magnetic_segment = graph_options.magnetic;
  options.wifi.scale = wifi_scale;
  options.dtw.scale = magnetic_scale;

  std::ostringstream j;
  j << "{\n  \"data\": \"real (ILC)\",\n";
  j << "  \"floor\": \"" << floor_dir.generic_string() << "\",\n";
  j << "  \"map_paths\": " << map_traces.size() << ",\n";
  j << "  \"test_paths\": " << (calibrate ? 0 : test_traces.size()) << ",\n";
  j << "  \"nodes\": " << graph.nodes.size() << ",\n";
  j << "  \"settings\": {";
  for (size_t i = 0; i < overrides.size(); ++i) {
    j << (i ? ", " : "") << "\"" << overrides[i].first << "\": \"" << overrides[i].second << "\"";
  }
  j << "},\n";
  if (calibrate) {
    // Leave-one-path-out over the mapping paths: sweep s_m with s_w = 1.
    options.exclude_same_trace = true;
    options.wifi.scale = 1.0;
    // An explicit --magnetic-scale evaluates that one value (for sweeps of the other knobs).
    const std::vector<double> grid =
        magnetic_scale_given ? std::vector<double>{magnetic_scale}
                             : std::vector<double>{0.03, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0, 3.0, 5.0, 10.0, 30.0, 100.0};
    j << "  \"mode\": \"calibrate (leave-one-path-out on the mapping paths, wifi_scale 1)\",\n";
    j << "  \"sweep\": [\n";
    double best_scale = grid[0], best_hit = -1.0;
    for (size_t g = 0; g < grid.size(); ++g) {
      options.dtw.scale = grid[g];
      // Each mapping path is covered by, and ranks against, the other mapping paths only.
      sc::RankingResult r;
      for (size_t q = 0; q < map_traces.size(); ++q) {
        std::vector<std::vector<core::Waypoint>> others;
        for (size_t o = 0; o < map_traces.size(); ++o) {
          if (o != q) others.push_back(map_traces[o].waypoints);
        }
        const sc::Coverage loo(others, protocol.coverage_radius_m);
        sc::Accumulate(sc::EvaluateRanking(graph, {map_traces[q]}, loo, options), &r);
      }
      err << "ranking: calibrate magnetic_scale " << grid[g] << ": product top-1 " << r.HitRate(sc::kProduct, 0)
          << " (wifi " << r.HitRate(sc::kWifi, 0) << ", magnetic " << r.HitRate(sc::kMagnetic, 0) << ")\n";
      if (r.HitRate(sc::kProduct, 0) > best_hit) {
        best_hit = r.HitRate(sc::kProduct, 0);
        best_scale = grid[g];
      }
      j << "    {\"magnetic_scale\": " << JsonNumber(grid[g]) << ",\n";
      WriteResult(j, r, options, "     ");
      j << "}" << (g + 1 < grid.size() ? "," : "") << "\n";
    }
    j << "  ],\n  \"best_magnetic_scale\": " << JsonNumber(best_scale) << ",\n";
    j << "  \"best_product_hit_rate_1\": " << JsonNumber(best_hit) << "\n}\n";
  } else {
    size_t done = 0;
    sc::RankingResult total;
    // One path at a time for progress; the per-scan records are merged.
    for (const core::SensorTrace& t : test_traces) {
      const sc::RankingResult r = sc::EvaluateRanking(graph, {t}, coverage, options);
      sc::Accumulate(r, &total);
      err << "ranking: test path " << ++done << "/" << test_traces.size() << " " << t.name << ": "
          << r.covered << "/" << r.scans << " scans covered\n";
    }
    total.nodes = graph.nodes.size();
    j << "  \"wifi_scale\": " << JsonNumber(wifi_scale) << ",\n";
    j << "  \"magnetic_scale\": " << JsonNumber(magnetic_scale) << ",\n";
    WriteResult(j, total, options, "  ");
    j << "\n}\n";
    err << "ranking: product top-1/5/10 " << total.HitRate(sc::kProduct, 0) << " / "
        << total.HitRate(sc::kProduct, 1) << " / " << total.HitRate(sc::kProduct, 2) << ", coverage "
        << total.Coverage() << "\n";
  }
  if (!WriteFileAtomically(json_path, j.str(), &error)) {
    err << "emloc_eval: error: ranking: " << error << "\n";
    return 1;
  }
  return 0;
}

}  // namespace emloc::eval
