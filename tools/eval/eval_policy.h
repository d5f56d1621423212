#pragma once

// emloc_eval policy: the paper's experiment (Clark et al., efficiency table, timing breakdown,
// error CDFs) over one scenario (policy_scenario.h): EM-LOC (particle filter + Propose top-k),
// A1 (k random nodes), A2 (product ranking of the current instant), A3 (SVM over WiFi) and the
// exhaustive baseline, at k = 1, 5, 10, every method through the same matcher (server::MatchService,
// the pose_matcher component's library). Scenarios: (b) the synthetic building (--synthetic NODES;
// SIMULATED) and (a) real images with a COLMAP reference and SIMULATED side channels (--images DIR,
// real_images_scenario.h).
//
// EM-LOC is the shipped loop, not a copy of it: replay::Replay feeds the scenario's raw streams
// (motion, WiFi, magnetometer, one image per frame) through localizer::DeviceLocalizer (what the
// localizer component runs: the online filter, the policy, request planning, fix attachment) and
// answers its match requests with the MatchService, applied at sent + the measured latency
// (extract + match + RANSAC + 5 ms, replay::ReplayOptions' defaults). One DeviceLocalizer per k
// (fixes feed back, so the runs at different k differ), seeded seed * 7 + k.
//
// Definitions (DESIGN.md, Evaluation protocol):
//  - attempt: one match + PnP RANSAC over the method's nodes at a frame. EM-LOC attempts when its
//    device planned a request for the frame's image (update N_eff > tau_eff * N, Propose non-empty,
//    no request outstanding); A1, A2, A3 and exhaustive at every frame where they have nodes (A2 /
//    A3 need side-channel data).
//  - success: >= 8 RANSAC inliers (the paper); efficiency = successes / attempts.
//  - correct: success and rotation error <= 2 deg and camera-centre error <= 0.25 m (metric map;
//    real images: 1 % of the reference walk's extent in map units);
//    correct_rate = correct / attempts.
//  - errors: of successful attempts, against the ground-truth camera pose.
//  - time per frame (ms, mean over all frames), per stage median / p95 over frames: side channel
//    (EM-LOC: the device's time for the inputs from this frame's stamp to the next, from
//    ReplayLog::device_times; A2 / A3: the ranking), matching (index builds + searches), RANSAC
//    (PnP RANSAC + refinement), extraction (decode + SIFT, only when the scenario gives image
//    files, counted at a method's attempts; EM-LOC's by the service per request, the baselines'
//    once per frame by MatchService::ExtractFeatures).
//  - Exhaustive does not depend on k: it runs once and fills every k column. It runs first, over
//    the same MatchService, so every node's kd-tree is built (and counted) there and the other
//    methods find them cached (the cache holds the whole map at the sizes `policy` is meant for).
//    With --exhaustive-global it matches one kd-tree over all points instead (matcher::LocalizeGlobal
//    with the service's camera conversion and pose options; the service has no global index).

#include <cstdint>
#include <filesystem>
#include <ostream>
#include <string>

namespace CLI {
class App;
}

namespace emloc::eval {

struct PolicyEvalOptions {
  // Scenario (b): a SIMULATED synthetic building of this many map nodes (0: scenario (a)).
  int synthetic_nodes = 0;
  int frames = 150;  // (synthetic) query frames of the walk
  // Scenario (a): REAL images; the map is built from part of them, the queries are the others.
  std::filesystem::path images;     // the image folder (query frames in name order)
  std::filesystem::path map;        // EM-LOC map built (emloc_map build) from part of `images`
  std::filesystem::path reference;  // COLMAP model of all frames (ground truth)
  double metres_per_unit = 5.0;     // (images) ASSUMED map scale
  int every = 1;                    // (images) keep every N-th query frame
  int max_frames = 0;               // (images) at most N query frames (0: all)
  // Both scenarios.
  std::filesystem::path out;       // folder of report.md and the PNG plots
  std::filesystem::path json;      // where the results are written (JSON)
  uint64_t seed = 1;               // building / walk / side-channel seed
  int particles = 2000;            // particles of the EM-LOC filter
  bool exhaustive_global = false;  // exhaustive through one kd-tree over all points, not every node

  bool Check(std::string* error) const;
};

void BindPolicyEvalOptions(CLI::App& app, PolicyEvalOptions& options);

// Runs every method over the scenario, writes the JSON report (efficiency, correct_rate,
// attempts, ms_per_frame, stage timings, errors per method and k) to options.json and
// report.md + *.png to options.out, and prints one summary line on `out`; progress on `err`.
// Throws std::runtime_error for unreadable data or a failed write.
int RunPolicyEval(const PolicyEvalOptions& options, std::ostream& out, std::ostream& err);

}  // namespace emloc::eval
