#pragma once

// emloc_eval session: a map built from a recorded session (`emloc_map build --session`) against
// the session's own ground truth (GT records: the sensor simulator's truth, or a survey).
//
//   scale         the map's camera centres (floor metres of the map's horizontal frame) against
//                 the ground truth at the frames' stamps (linear interpolation): a 2D similarity
//                 fitted robustly (RANSAC over pairs, an inlier within 2 % of the ground truth's
//                 extent, then least squares on the inliers; inliers and outliers reported). Its
//                 scale s (truth metres per map metre) gives the map's scale error 1/s - 1
//                 (positive: the map's metres are too long).
//   refit         with --refit-scale: the scale fitted again from this session (its odometry, else
//                 its PDR steps) on the map's registered frames with the build's code
//                 (mapping/session_scale.h): for another recording of the same walk (another
//                 seed's side channels, the same frames and stamps) this is the scale a build from
//                 it would get, without running SfM again; its error against the truth likewise.
//   fingerprints  the session's WiFi scans placed on the map's frames by their stamps (the code
//                 the build runs, mapping/session_fingerprints.h) against the ground truth at the
//                 scans' stamps, after a 2D rigid fit of the frames (robust as above) that keeps
//                 the map's own scale: median / p90 / max placement error in metres.
//   localization  with --localize QUERY: another recorded session of the same place (its own
//                 frames, odometry, WiFi and magnetometer) run through the shipped loop
//                 (replay::Replay over localizer::DeviceLocalizer and server::MatchService, the
//                 demo robot's settings: 5 nodes per request, >= 8 inliers, fixes valid 3 s) on
//                 two maps of the same SfM geometry that differ only in their fingerprints:
//                   measured   the fingerprints of --session, attached by the build's code
//                              (mapping::AttachSessionFingerprints; every old WiFi / magnetic
//                              part is cleared first, so this is the map a build from --session
//                              gives, whichever session the map was built from)
//                   simulated  today's SIMULATED fingerprints (simulation::AttachSimulatedFingerprints)
//                              of the simulator's world --world-seed, at the node positions the
//                              robust similarity above puts in the truth's frame (where the
//                              simulator's APs and fields are)
//                 Every published pose is taken to the truth's floor frame by the robust 2D
//                 rigid fit of the fingerprints' score (the map's scale kept) and scored against
//                 the query's ground truth at its stamp (the query walks the same simulated floor
//                 frame); localised = the device's last status at the pose said localized.
//                 Reported side by side, with the ratios measured / simulated.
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
  bool refit_scale = false;       // fit the scale again from this session on the map's frames
  std::filesystem::path localize; // a query session to localise on the map (empty: none)
  int64_t world_seed = -1;        // with localize: the simulator's world seed (sensor_sim `seed`)
  uint32_t filter_seed = 1;       // with localize: the particle filter's seed
  bool Check(std::string* error) const;
};

void BindSessionEvalOptions(CLI::App& app, SessionEvalOptions& options);

// Prints the report and writes the JSON when asked. Throws std::runtime_error for an unreadable
// map or session, a session without ground truth, or fewer than 3 frames with ground truth.
int RunSessionEval(const SessionEvalOptions& options, std::ostream& out, std::ostream& err);

}  // namespace emloc::eval
