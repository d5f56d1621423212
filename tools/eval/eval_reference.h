#pragma once

// emloc_eval reference: a map's cameras against a reference reconstruction of the same images
// (a COLMAP sparse model, or a Middlebury par file), after the robust alignment every evaluation
// uses (core::AlignCameraPosesRobust: RANSAC over 3-camera samples, an inlier within 2 % of the
// reference's extent and 5 degrees, refit on the inliers). Reported: cameras shared by name,
// inliers and outliers (by name), and per camera, outliers included, its centre error as a
// fraction of the extent (the largest side of the reference centres' bounding box, the
// alignment's own unit): median, max, the worst camera, and how many exceed 1 %.

#include <filesystem>
#include <ostream>
#include <string>

namespace CLI {
class App;
}

namespace emloc::eval {

struct ReferenceEvalOptions {
  std::filesystem::path map;
  std::filesystem::path reference;  // COLMAP sparse model folder, or a Middlebury *_par.txt
  std::filesystem::path json;       // the report (optional)
  double bound = 0.01;              // of the extent: a camera farther off is counted
  bool Check(std::string* error) const;
};

void BindReferenceEvalOptions(CLI::App& app, ReferenceEvalOptions& options);

// Prints the report and writes the JSON when asked. Throws std::runtime_error for an unreadable
// map or reference, or fewer than 3 shared cameras, or no alignment.
int RunReferenceEval(const ReferenceEvalOptions& options, std::ostream& out, std::ostream& err);

}  // namespace emloc::eval
