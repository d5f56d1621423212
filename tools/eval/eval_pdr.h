#pragma once

// emloc_eval pdr: calibrates PDR on a real ILC floor's mapping walks and scores it on its test
// walks.
//
// Split: path files sorted by name, index % 4 == 3 are test paths, the rest map paths (with
// fewer than 4 paths the last one is the test path, reported as "split"). On the map paths: step
// detection, then alpha, b of l = alpha f + b by least squares over waypoint segments
// (odometry::CalibrateStepLength), then the heading offset map_from_north_rad as the 2D Procrustes
// rotation that best aligns the PDR segment displacements with the ground-truth ones
// (odometry::EstimateHeadingOffsetRad). On the test paths, with those parameters, per waypoint
// segment of at least 2 m: distance error |PDR - GT| / GT (PDR distance = sum of step lengths),
// its RMS in metres, and the direction error of the PDR displacement against the GT one. Ground
// truth is the straight line between consecutive waypoints (the ILC data has a few per path).

#include <filesystem>
#include <ostream>
#include <string>

namespace CLI {
class App;
}

namespace emloc::eval {

struct PdrEvalOptions {
  std::filesystem::path floor;  // ILC floor folder (DIR/path_data_files/*.txt[.gz] or the files in DIR)
  std::filesystem::path json;   // where the results are written (JSON; also printed on stdout)
  int max_paths = 0;            // use only the first N path files of the sorted list (0: all)

  bool Check(std::string* error) const;
};

void BindPdrEvalOptions(CLI::App& app, PdrEvalOptions& options);

// Writes the JSON report (keys data, floor, split, paths, alpha, b, ...) to options.json and
// `out`; progress on `err`. Throws std::runtime_error for unreadable data.
int RunPdrEval(const PdrEvalOptions& options, std::ostream& out, std::ostream& err);

}  // namespace emloc::eval
