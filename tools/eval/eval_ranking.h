#pragma once

// emloc_eval ranking: rank the radio-only graph's nodes for every WiFi scan of a floor's test
// paths by WiFi alone, magnetic alone and their product (the paper's baseline A2), under the
// fixed ILC protocol (components/sidechannel/floor_protocol.h). Real data (ILC).
//
// The graph (a node every 1 m, WiFi + magnetic fingerprints) is built from the floor's mapping
// paths (sorted path files, index % 4 != 3); the queries are the WiFi scans of its test paths
// (index % 4 == 3). Hit at k: one of the top-k nodes within 3 m of ground truth, over covered
// scans (within 3 m of a mapping walk).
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

#include <filesystem>
#include <ostream>
#include <string>
#include <vector>

namespace CLI {
class App;
}

namespace emloc::eval {

struct RankingEvalOptions {
  std::filesystem::path floor;  // ILC floor folder (DIR/path_data_files/*.txt[.gz] or the files in DIR)
  std::filesystem::path json;   // where the results are written (JSON)
  size_t max_test_paths = 0;    // use only the first N test paths (0: all)
  size_t max_map_paths = 0;     // use only the first N mapping paths (0: all)
  double wifi_scale = 1.0;      // s_w, nats per AP (--calibrate: always 1)
  double magnetic_scale = 2.0;  // s_m, uT per DTW sample
  bool magnetic_scale_given = false;  // --magnetic-scale was given: --calibrate evaluates it alone
  bool calibrate = false;       // leave-one-path-out on the mapping paths, sweeping s_m
  // Expert knobs for sweeps, "key=value" (keys in the --help footer); applied in order.
  std::vector<std::string> settings;

  bool Check(std::string* error) const;
};

void BindRankingEvalOptions(CLI::App& app, RankingEvalOptions& options);

// Writes the JSON report (keys data, floor, map_paths, ..., then hit rates, or the calibration
// sweep) to options.json; progress on `err`. Throws std::runtime_error for unreadable data.
int RunRankingEval(const RankingEvalOptions& options, std::ostream& out, std::ostream& err);

}  // namespace emloc::eval
