#pragma once

// emloc_eval session: a map built from a recorded session (`emloc_map build --session`) against
// the session's own ground truth (GT records: the sensor simulator's truth, or a survey).
//
//   scale         the map's camera centres (floor metres of the map's horizontal frame) against
//                 the ground truth at the frames' stamps (linear interpolation): a 2D similarity
//                 fitted robustly (RANSAC over pairs, an inlier within 2 % of the ground truth's
//                 extent, then least squares on the inliers; inliers and outliers reported). Its
//                 scale is the map's scale error: 1 when the map's metres are the truth's.
//   fingerprints  the session's WiFi scans placed on the map's frames by their stamps (the code
//                 the build runs, mapping/session_fingerprints.h) against the ground truth at the
//                 scans' stamps, after a 2D rigid fit of the frames (robust as above) that keeps
//                 the map's own scale: median / p90 / max placement error in metres.
// The ground truth is 2D (floor x, y), so both fits are in the floor plane: the 6-DoF alignment
// of the issue with roll, pitch and height fixed by the map's horizontal frame.

#include <filesystem>
#include <ostream>
#include <string>

namespace CLI {
class App;
}

namespace emloc::eval {

struct SessionEvalOptions {
  std::filesystem::path map;      // built from the session
  std::filesystem::path session;  // the recorded session folder (trace.emtrace + images/)
  std::filesystem::path json;     // the report (optional)
  bool Check(std::string* error) const;
};

void BindSessionEvalOptions(CLI::App& app, SessionEvalOptions& options);

// Prints the report and writes the JSON when asked. Throws std::runtime_error for an unreadable
// map or session, a session without ground truth, or fewer than 3 frames with ground truth.
int RunSessionEval(const SessionEvalOptions& options, std::ostream& out, std::ostream& err);

}  // namespace emloc::eval
