// emloc_eval policy: the paper's experiment (Clark et al., efficiency table, timing breakdown,
// error CDFs) over one scenario (policy_scenario.h): EM-LOC (particle filter + Propose top-k),
// A1 (k random nodes), A2 (product ranking of the current instant), A3 (SVM over WiFi) and the
// exhaustive baseline, at k = 1, 5, 10, every method through the same matcher and pose estimator.
// Scenarios: (b) the synthetic building (--synthetic NODES; SIMULATED) and (a) real images with a
// COLMAP reference and SIMULATED side channels (--images DIR, real_images_scenario.h).
//
// Definitions (DESIGN.md, Evaluation protocol):
//  - attempt: one match + PnP RANSAC over the method's nodes at a frame. EM-LOC attempts only when
//    its policy says so (update N_eff > tau_eff * N, Propose non-empty); A1, A2, A3 and exhaustive at every
//    frame where they have nodes (A2 / A3 need side-channel data).
//  - success: >= 8 RANSAC inliers (the paper); efficiency = successes / attempts.
//  - correct: success and rotation error <= 2 deg and camera-centre error <= 0.25 m (metric map;
//    real images: 1 % of the reference walk's extent in map units);
//    correct_rate = correct / attempts.
//  - errors: of successful attempts, against the ground-truth camera pose.
//  - time per frame (ms, mean over all frames, frames without an attempt count as their
//    side-channel cost only), per stage median / p95 over frames: side-channel update (filter
//    predict + update + propose, or the ranking), matching (index builds + searches), RANSAC
//    (PnP RANSAC + refinement); extraction (SIFT) only when the scenario gives images.
//  - EM-LOC feeds each successful fix back into its filter (ApplyFix at the proposed node nearest
//    the estimated camera centre).
//  - Exhaustive does not depend on k: it runs once and fills every k column. It runs first, over
//    the same matcher, so every node's kd-tree is built (and counted) there and the other methods
//    find them cached (the cache holds the whole map at the sizes `policy` is meant for).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <memory>
#include <random>
#include <sstream>
#include <string>
#include <unordered_map>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "tools/eval/eval_cli.h"
#include "tools/eval/eval_plot.h"
#include "tools/eval/eval_util.h"
#include "tools/eval/policy_scenario.h"
#include "tools/eval/real_images_scenario.h"
#include "components/localizer/localizer.h"
#include "components/localizer/product_ranking.h"
#include "components/localizer/svm_ranking.h"
#include "components/matcher/localize.h"

namespace emloc::eval {

namespace fs = std::filesystem;
namespace lc = emloc::localizer;

namespace {

const std::vector<size_t> kKs = {1, 5, 10};
const std::vector<std::string> kMethods = {"emloc", "A1", "A2", "A3", "exhaustive"};
constexpr double kPi = 3.14159265358979323846;

constexpr const char* kUsage =
    "usage: emloc_eval policy --synthetic NODES --out OUTDIR --json OUT [--seed S] [--frames N]\n"
    "                         [--particles N] [--exhaustive-global]\n"
    "       emloc_eval policy --images DIR --map MAP --reference MODEL --out OUTDIR --json OUT\n"
    "                         [--metres-per-unit X] [--seed S] [--max-frames N] [--every N]\n"
    "                         [--particles N] [--exhaustive-global]\n"
    "  The paper's experiment. Runs EM-LOC (filter + policy top-k), A1 (random nodes), A2 (product\n"
    "  ranking), A3 (SVM) and exhaustive at k = 1, 5, 10. Writes OUT (efficiency, correct_rate,\n"
    "  attempts, ms_per_frame, stage timings, errors per method and k), OUTDIR/report.md (tables laid\n"
    "  out like the paper's) and OUTDIR/*.png. Definitions: the header of\n"
    "  tools/eval/eval_policy.cc.\n"
    "  Scenario (b), --synthetic NODES: a SIMULATED synthetic building of NODES map nodes (corridors,\n"
    "  rooms, look-alike sections; WiFi / magnetic fields; a PDR query walk with projected keypoints,\n"
    "  pixel noise and outliers).\n"
    "  Scenario (a), --images DIR: REAL images. MAP is an EM-LOC map built (emloc_map build) from part\n"
    "  of DIR (e.g. every 2nd frame); the queries are DIR's other frames in name order (SIFT extracted);\n"
    "  MODEL is a COLMAP model of all frames (ground truth, aligned to the map on the shared images).\n"
    "  Side channels are SIMULATED (node fingerprints, a robot's odometry / WiFi / magnetometer).\n"
    "  --seed S             building / walk / side-channel seed (default 1)\n"
    "  --frames N           (synthetic) query frames (default 150)\n"
    "  --metres-per-unit X  (images) ASSUMED map scale (default 5)\n"
    "  --every N            (images) keep every N-th query frame (default 1)\n"
    "  --max-frames N       (images) at most N query frames (default all)\n"
    "  --particles N        particles of the EM-LOC filter (default 2000)\n"
    "  --exhaustive-global  exhaustive through one kd-tree over all points instead of every node\n";

int UsageError(std::ostream& err, const std::string& what) { return eval::UsageError(err, "policy", what); }

struct FrameRecord {
  bool attempted = false, success = false, correct = false;
  int inliers = 0, correspondences = 0;
  double translation_error = std::nan(""), rotation_error_deg = std::nan("");
  double sidechannel_ms = 0.0, matching_ms = 0.0, ransac_ms = 0.0, extraction_ms = 0.0;
  double Total() const { return sidechannel_ms + matching_ms + ransac_ms + extraction_ms; }
};

using Records = std::vector<FrameRecord>;  // one per frame

struct PolicyRun {
  std::map<std::string, std::map<size_t, Records>> records;  // method -> k -> frames
  bool has_extraction = false;
  bool a3_available = true;
  std::string a3_note;
  size_t frames = 0;
};

void Score(const PolicyScenario& scenario, const ScenarioFrame& frame, const matcher::LocalizationResult& r,
           FrameRecord* rec) {
  rec->attempted = true;
  rec->success = r.pose.success;
  rec->inliers = r.pose.num_inliers;
  rec->correspondences = static_cast<int>(r.match.correspondences);
  rec->matching_ms += r.match_ms;
  rec->ransac_ms += r.ransac_ms;
  if (!r.pose.success) return;
  const core::Rigid3d& est = r.pose.world_from_camera;
  rec->translation_error = (est.translation - frame.world_from_camera.translation).norm();
  rec->rotation_error_deg = est.rotation.angularDistance(frame.world_from_camera.rotation) * 180.0 / kPi;
  rec->correct = rec->translation_error <= scenario.MaxTranslationError() &&
                 rec->rotation_error_deg <= scenario.MaxRotationErrorDeg();
}

// The fix of a successful pose at the proposed node nearest its camera centre (EM-LOC feedback).
void FeedBack(const core::Map& map, const std::unordered_map<uint32_t, size_t>& node_index,
              const std::vector<lc::NodeBelief>& proposal, const matcher::PoseEstimate& pose, lc::Localizer* filter) {
  const Eigen::Vector3d centre = pose.world_from_camera.translation;
  uint32_t best = proposal.front().node;
  double best_d = 1e300;
  for (const auto& b : proposal) {
    const double d = (map.nodes[node_index.at(b.node)].world_from_camera.translation - centre).norm();
    if (d < best_d) best_d = d, best = b.node;
  }
  const Eigen::Vector3d node_centre = map.nodes[node_index.at(best)].world_from_camera.translation;
  // Device body: x forward (camera z), y left (camera -x), z up (camera -y).
  Eigen::Matrix3d camera_from_body;
  camera_from_body << 0, -1, 0, 0, 0, -1, 1, 0, 0;
  const Eigen::Quaterniond node_from_device(pose.world_from_camera.rotation.toRotationMatrix() * camera_from_body);
  Eigen::Matrix<double, 6, 6> cov = Eigen::Matrix<double, 6, 6>::Zero();
  cov.diagonal() << 0.01, 0.01, 0.01, 4e-4, 4e-4, 1e-3;
  odometry::Pose2 fix;
  Eigen::Matrix3d planar;
  lc::ProjectFix(centre - node_centre, node_from_device.normalized(), cov, &fix, &planar);
  filter->ApplyFix(best, fix, planar);
}

PolicyRun RunPolicy(const PolicyScenario& scenario, int particles, bool exhaustive_global, uint64_t seed,
                    std::ostream& err) {
  using Clock = std::chrono::steady_clock;
  const core::Map& map = scenario.Map();
  const core::Camera& camera = map.cameras.front();
  std::unordered_map<uint32_t, size_t> node_index;
  for (size_t i = 0; i < map.nodes.size(); ++i) node_index[map.nodes[i].node_id] = i;
  matcher::NodeMatcher matcher(map, matcher::NodeMatcherOptions{});
  const matcher::PoseEstimatorOptions pnp;  // EPnP RANSAC, success at >= 8 inliers (the paper)
  const std::vector<uint32_t> all_nodes = matcher::AllNodeIds(map);

  PolicyRun run;
  run.frames = scenario.NumFrames();
  std::vector<ScenarioFrame> frames;
  std::vector<matcher::QueryFeatures> features;
  std::vector<double> extraction_ms;
  for (size_t f = 0; f < run.frames; ++f) {
    frames.push_back(scenario.Frame(f));
    if (frames.back().features) {
      features.push_back(*frames.back().features);
      extraction_ms.push_back(0.0);
    } else {
      run.has_extraction = true;
      const auto t0 = Clock::now();
      const cv::Mat gray = cv::imread(frames.back().image.string(), cv::IMREAD_GRAYSCALE);
      if (gray.empty()) throw std::runtime_error("cannot read image " + frames.back().image.string());
      features.push_back(matcher::ExtractFeatures(gray, matcher::FeatureExtractorOptions{}));
      extraction_ms.push_back(Ms(t0, Clock::now()));
    }
  }
  auto fresh = [&](size_t f) {
    FrameRecord r;
    r.extraction_ms = extraction_ms[f];
    return r;
  };

  // Exhaustive (once; fills every k).
  {
    Records recs;
    for (size_t f = 0; f < run.frames; ++f) {
      FrameRecord rec = fresh(f);
      const auto r = exhaustive_global ? matcher::LocalizeGlobal(matcher, features[f], camera, pnp)
                                       : matcher::LocalizeAgainstNodes(matcher, features[f], all_nodes, camera, pnp);
      Score(scenario, frames[f], r, &rec);
      recs.push_back(rec);
      if ((f + 1) % 25 == 0 || f + 1 == run.frames) err << "policy: exhaustive frame " << f + 1 << "/" << run.frames << "\n";
    }
    for (size_t k : kKs) run.records["exhaustive"][k] = recs;
  }

  // A1.
  for (size_t k : kKs) {
    std::mt19937_64 rng(seed * 1000 + k);
    Records recs;
    for (size_t f = 0; f < run.frames; ++f) {
      FrameRecord rec = fresh(f);
      Score(scenario, frames[f], matcher::LocalizeAgainstNodes(matcher, features[f], matcher::RandomNodeIds(map, k, &rng), camera, pnp), &rec);
      recs.push_back(rec);
    }
    run.records["A1"][k] = recs;
  }
  err << "policy: A1 done\n";

  // A2 and A3: one ranking per frame (top 10), prefixes for k.
  const lc::LocalizerMap& lmap = scenario.LocalizerMap();
  const lc::ProductRanking a2(lmap, lc::ProductRankingOptions{});
  std::unique_ptr<lc::SvmRanking> a3;
  try {
    lc::SvmRankingOptions svm;
    svm.gamma = 0.5;  // the better of 0.05 / 0.5 on real data (eval_sidechannel.cc)
    const auto t0 = Clock::now();
    a3 = std::make_unique<lc::SvmRanking>(lmap, scenario.SvmSamples(), svm);
    err << "policy: A3 trained " << a3->NumCells() << " cells in " << Ms(t0, Clock::now()) / 1000.0 << " s\n";
  } catch (const std::invalid_argument& e) {
    run.a3_available = false;
    run.a3_note = e.what();
    err << "policy: A3 unavailable: " << e.what() << "\n";
  }
  for (const std::string method : {"A2", "A3"}) {
    if (method == "A3" && !a3) continue;
    std::vector<std::vector<uint32_t>> ranks;
    std::vector<double> rank_ms;
    for (size_t f = 0; f < run.frames; ++f) {
      const auto t0 = Clock::now();
      ranks.push_back(method == "A2" ? a2.Rank(frames[f].observation, kKs.back()) : a3->Rank(frames[f].observation, kKs.back()));
      rank_ms.push_back(Ms(t0, Clock::now()));
    }
    for (size_t k : kKs) {
      Records recs;
      for (size_t f = 0; f < run.frames; ++f) {
        FrameRecord rec = fresh(f);
        rec.sidechannel_ms = rank_ms[f];
        if (!ranks[f].empty()) {
          const std::vector<uint32_t> nodes(ranks[f].begin(), ranks[f].begin() + std::min(k, ranks[f].size()));
          Score(scenario, frames[f], matcher::LocalizeAgainstNodes(matcher, features[f], nodes, camera, pnp), &rec);
        }
        recs.push_back(rec);
      }
      run.records[method][k] = recs;
    }
    err << "policy: " << method << " done\n";
  }

  // EM-LOC: one filter per k (fixes feed back, so the runs differ).
  for (size_t k : kKs) {
    lc::LocalizerOptions options;
    options.num_particles = particles;
    options.seed = static_cast<uint32_t>(seed * 7 + k);
    lc::Localizer filter(lmap, options);
    Records recs;
    for (size_t f = 0; f < run.frames; ++f) {
      FrameRecord rec = fresh(f);
      const auto t0 = Clock::now();
      if (f == 0) {
        filter.InitFromObservation(frames[f].observation, frames[f].increment.heading_map_rad);
      } else {
        filter.Predict(frames[f].increment);
        filter.Update(frames[f].observation);
      }
      const std::vector<lc::NodeBelief> proposal = filter.Propose(k);
      rec.sidechannel_ms = Ms(t0, Clock::now());
      if (!proposal.empty()) {
        std::vector<uint32_t> nodes;
        for (const auto& b : proposal) nodes.push_back(b.node);
        const auto r = matcher::LocalizeAgainstNodes(matcher, features[f], nodes, camera, pnp);
        Score(scenario, frames[f], r, &rec);
        if (r.pose.success) FeedBack(map, node_index, proposal, r.pose, &filter);
      }
      recs.push_back(rec);
    }
    run.records["emloc"][k] = recs;
    err << "policy: emloc k=" << k << " done\n";
  }
  return run;
}

struct Summary {
  size_t attempts = 0, successes = 0, correct = 0;
  double efficiency = std::nan(""), correct_rate = std::nan(""), ms_per_frame = std::nan("");
  std::vector<double> t_err, r_err, matched, sidechannel, matching, ransac, extraction, total;
};

Summary Summarise(const Records& recs) {
  Summary s;
  double sum = 0;
  for (const auto& r : recs) {
    sum += r.Total();
    s.sidechannel.push_back(r.sidechannel_ms);
    s.matching.push_back(r.matching_ms);
    s.ransac.push_back(r.ransac_ms);
    s.extraction.push_back(r.extraction_ms);
    s.total.push_back(r.Total());
    if (!r.attempted) continue;
    ++s.attempts;
    s.matched.push_back(r.correspondences);
    if (r.success) {
      ++s.successes;
      s.t_err.push_back(r.translation_error);
      s.r_err.push_back(r.rotation_error_deg);
    }
    if (r.correct) ++s.correct;
  }
  if (s.attempts > 0) {
    s.efficiency = double(s.successes) / s.attempts;
    s.correct_rate = double(s.correct) / s.attempts;
  }
  if (!recs.empty()) s.ms_per_frame = sum / recs.size();
  return s;
}

double Med(const std::vector<double>& v) { return v.empty() ? std::nan("") : Median(v); }
double P95(const std::vector<double>& v) { return v.empty() ? std::nan("") : Quantile(v, 0.95); }

std::string Fixed(double v, int digits) {
  if (!std::isfinite(v)) return "-";
  std::ostringstream o;
  o.setf(std::ios::fixed);
  o.precision(digits);
  o << v;
  return o.str();
}

std::string Json(const PolicyRun& run, const std::map<std::string, std::map<size_t, Summary>>& sums,
                 const std::string& inputs, const PolicyScenario& scenario) {
  std::ostringstream j;
  auto per_method = [&](const std::string& key, auto value) {
    j << "  " << JsonString(key) << ": {";
    for (size_t m = 0; m < kMethods.size(); ++m) {
      j << (m ? ", " : "") << JsonString(kMethods[m]) << ": {";
      for (size_t i = 0; i < kKs.size(); ++i) {
        const auto it = sums.find(kMethods[m]);
        j << (i ? ", " : "") << "\"" << kKs[i] << "\": "
          << (it == sums.end() ? std::string("null") : value(it->second.at(kKs[i])));
      }
      j << "}";
    }
    j << "},\n";
  };
  auto stats = [](const std::vector<double>& v) {
    return "{\"median\": " + JsonNumber(Med(v)) + ", \"p95\": " + JsonNumber(P95(v)) + "}";
  };
  j << "{\n  \"command\": \"policy\",\n  \"scenario\": " << JsonString(scenario.Name()) << ",\n";
  j << "  \"simulated\": " << (scenario.Simulated() ? "true" : "false") << ",\n";
  j << "  \"inputs_note\": " << JsonString(scenario.InputsNote()) << ",\n";
  j << "  \"inputs\": " << inputs << ",\n";
  j << "  \"frames\": " << run.frames << ",\n";
  j << "  \"success_min_inliers\": 8,\n";
  j << "  \"distance_unit\": " << JsonString(scenario.DistanceUnit()) << ",\n";  // unit of translation_m / translation_error_m
  j << "  \"correct_bounds\": {\"translation_m\": " << JsonNumber(scenario.MaxTranslationError())
    << ", \"rotation_deg\": " << JsonNumber(scenario.MaxRotationErrorDeg()) << "},\n";
  j << "  \"a3_available\": " << (run.a3_available ? "true" : "false") << ",\n";
  j << "  \"extraction\": " << (run.has_extraction ? "\"measured\"" : "\"absent (projected keypoints)\"") << ",\n";
  per_method("efficiency", [](const Summary& s) { return JsonNumber(s.efficiency); });
  per_method("correct_rate", [](const Summary& s) { return JsonNumber(s.correct_rate); });
  per_method("attempts", [](const Summary& s) { return std::to_string(s.attempts); });
  per_method("successes", [](const Summary& s) { return std::to_string(s.successes); });
  per_method("correct", [](const Summary& s) { return std::to_string(s.correct); });
  per_method("ms_per_frame", [](const Summary& s) { return JsonNumber(s.ms_per_frame); });
  per_method("matched_features_per_attempt", [&](const Summary& s) { return stats(s.matched); });
  per_method("translation_error_m", [&](const Summary& s) { return stats(s.t_err); });
  per_method("rotation_error_deg", [&](const Summary& s) { return stats(s.r_err); });
  per_method("stage_ms", [&](const Summary& s) {
    return "{\"sidechannel\": " + stats(s.sidechannel) + ", \"matching\": " + stats(s.matching) +
           ", \"ransac\": " + stats(s.ransac) + ", \"extraction\": " +
           (run.has_extraction ? stats(s.extraction) : std::string("null")) + ", \"total\": " + stats(s.total) + "}";
  });
  j << "  \"notes\": " << JsonString("exhaustive does not depend on k (one run fills every column); A3 " +
                                     (run.a3_available ? std::string("trained") : "unavailable: " + run.a3_note))
    << "\n}\n";
  return j.str();
}

std::string Report(const PolicyRun& run, const std::map<std::string, std::map<size_t, Summary>>& sums,
                   const PolicyScenario& scenario, const std::string& description) {
  std::ostringstream r;
  const std::map<std::string, std::string> names = {{"emloc", "EM-LOC"}, {"A1", "A1 (random)"}, {"A2", "A2 (product)"},
                                                    {"A3", "A3 (SVM)"}, {"exhaustive", "Exhaustive"}};
  r << "# Policy experiment: " << scenario.Name() << "\n\n";
  r << "**Inputs:** " << scenario.InputsNote() << ".\n\n" << description << "\n\n";
  r << "Success = >= 8 RANSAC inliers (the paper); correct = success and rotation error <= "
    << scenario.MaxRotationErrorDeg() << " deg and position error <= " << scenario.MaxTranslationError()
    << " " << scenario.DistanceUnit() << ". Efficiency and correct-rate are per attempt; EM-LOC attempts only when the N_eff of its last side-channel update (before resampling) > tau_eff * N.\n\n";
  auto table = [&](const std::string& title, auto value) {
    r << "### " << title << "\n\n| Method | k = 10 | k = 5 | k = 1 |\n|---|---|---|---|\n";
    for (const std::string& m : kMethods) {
      r << "| " << names.at(m);
      for (size_t k : {10, 5, 1}) {
        const auto it = sums.find(m);
        r << " | " << (it == sums.end() ? std::string("n/a") : value(it->second.at(k)));
      }
      r << " |\n";
    }
    r << "\n";
  };
  table("Localisation efficiency (successes / attempts)", [](const Summary& s) { return Fixed(s.efficiency, 3); });
  table("Correct-rate (correct / attempts)", [](const Summary& s) { return Fixed(s.correct_rate, 3); });
  table("Attempts / successes / correct", [](const Summary& s) {
    return std::to_string(s.attempts) + " / " + std::to_string(s.successes) + " / " + std::to_string(s.correct);
  });
  r << "### Time per frame at k = 1 (ms; median / p95 over " << run.frames << " frames)\n\n"
    << "| Method | side channel | matching | RANSAC | extraction | total (mean) |\n|---|---|---|---|---|---|\n";
  for (const std::string& m : kMethods) {
    const auto it = sums.find(m);
    if (it == sums.end()) continue;
    const Summary& s = it->second.at(1);
    auto mp = [](const std::vector<double>& v) { return Fixed(Med(v), 2) + " / " + Fixed(P95(v), 2); };
    r << "| " << names.at(m) << " | " << mp(s.sidechannel) << " | " << mp(s.matching) << " | " << mp(s.ransac) << " | "
      << (run.has_extraction ? mp(s.extraction) : std::string("absent")) << " | " << Fixed(s.ms_per_frame, 2) << " |\n";
  }
  r << "\n### Accuracy of successful attempts at k = 1 (median / p95)\n\n"
    << "| Method | translation (" << scenario.DistanceUnit() << ") | rotation (deg) | matched features per attempt (median) |\n|---|---|---|---|\n";
  for (const std::string& m : kMethods) {
    const auto it = sums.find(m);
    if (it == sums.end()) continue;
    const Summary& s = it->second.at(1);
    r << "| " << names.at(m) << " | " << Fixed(Med(s.t_err), 3) << " / " << Fixed(P95(s.t_err), 3) << " | "
      << Fixed(Med(s.r_err), 2) << " / " << Fixed(P95(s.r_err), 2) << " | " << Fixed(Med(s.matched), 0) << " |\n";
  }
  r << "\nPlots: translation_cdf.png, rotation_cdf.png, timing.png, successes.png.\n";
  if (!run.a3_available) r << "\nA3 unavailable: " << run.a3_note << "\n";
  r << "\nExhaustive does not depend on k (one run fills every column).\n";
  return r.str();
}

bool Plots(const fs::path& dir, const PolicyRun& run, const std::map<std::string, std::map<size_t, Summary>>& sums,
           const PolicyScenario& scenario, std::string* error) {
  for (const bool rotation : {false, true}) {
    std::vector<PlotSeries> series;
    for (size_t m = 0; m < kMethods.size(); ++m) {
      const auto it = sums.find(kMethods[m]);
      if (it == sums.end()) continue;
      const auto& v = rotation ? it->second.at(1).r_err : it->second.at(1).t_err;
      if (v.empty()) continue;
      std::vector<double> clipped;
      // log10: correct poses are millimetres off, look-alike poses tens of metres.
      for (double x : v) clipped.push_back(std::log10(std::clamp(x, rotation ? 1e-2 : 1e-3, 100.0)));
      series.push_back(CdfSeries(kMethods[m], clipped, PlotColor(m)));
    }
    if (series.empty()) continue;
    PlotOptions o;
    o.title = std::string(rotation ? "rotation" : "position") + " error CDF of successes, k = 1";
    o.x_label = rotation ? "log10 rotation error (deg); correct: <= " + Fixed(std::log10(scenario.MaxRotationErrorDeg()), 2)
                         : "log10 camera centre error (" + scenario.DistanceUnit() + "); correct: <= " +
                               Fixed(std::log10(scenario.MaxTranslationError()), 2);
    o.y_label = "fraction of successes";
    o.x_min = rotation ? -2.0 : -3.0, o.x_max = 2.0, o.y_min = 0, o.y_max = 1;
    if (!WritePlotPng(dir / (rotation ? "rotation_cdf.png" : "translation_cdf.png"), o, series, error)) return false;
  }
  {
    // Timing bars at k = 1 on a log scale (exhaustive is orders of magnitude slower): one bar
    // outline per stage, methods along x.
    std::vector<PlotSeries> series;
    const std::vector<std::string> stages = {"side channel", "matching", "RANSAC", "total"};
    constexpr double kFloorLog = -2.0;  // 0.01 ms
    for (size_t st = 0; st < stages.size(); ++st) {
      PlotSeries s;
      s.label = stages[st];
      s.rgb = PlotColor(st);
      for (size_t m = 0; m < kMethods.size(); ++m) {
        const auto it = sums.find(kMethods[m]);
        if (it == sums.end()) continue;
        const Summary& sum = it->second.at(1);
        const std::vector<double>& v = st == 0 ? sum.sidechannel : st == 1 ? sum.matching : st == 2 ? sum.ransac : sum.total;
        const double h = std::max(kFloorLog, std::log10(std::max(1e-9, Med(v))));
        const double x0 = m + 0.2 * st - 0.38, x1 = x0 + 0.16;
        for (double x : {x0, x0, x1, x1}) s.x.push_back(x);
        s.y.insert(s.y.end(), {kFloorLog, h, h, kFloorLog});
        s.x.push_back(std::nan(""));
        s.y.push_back(std::nan(""));
      }
      series.push_back(s);
    }
    PlotOptions o;
    o.title = "median time per frame by stage, k = 1";
    o.x_label = "method: 0 EM-LOC, 1 A1, 2 A2, 3 A3, 4 exhaustive";
    o.y_label = "log10(ms per frame)";
    o.x_min = -0.6, o.x_max = 5.6, o.y_min = kFloorLog;
    if (!WritePlotPng(dir / "timing.png", o, series, error)) return false;
  }
  {
    std::vector<PlotSeries> series;
    for (size_t m = 0; m < kMethods.size(); ++m) {
      const auto it = run.records.find(kMethods[m]);
      if (it == run.records.end()) continue;
      PlotSeries s;
      s.label = kMethods[m];
      s.rgb = PlotColor(m);
      s.lines = false;
      s.markers = true;
      const Records& recs = it->second.at(1);
      for (size_t f = 0; f < recs.size(); ++f) {
        if (!recs[f].success) continue;
        s.x.push_back(double(f));
        s.y.push_back(double(m) + (recs[f].correct ? 0.15 : -0.15));
      }
      if (!s.x.empty()) series.push_back(s);
    }
    if (!series.empty()) {
      PlotOptions o;
      o.title = "successes per frame, k = 1 (above row: correct, below: wrong pose)";
      o.x_label = "frame";
      o.y_label = "0 EM-LOC, 1 A1, 2 A2, 3 A3, 4 exhaustive";
      o.y_min = -0.5, o.y_max = 4.5, o.x_min = 0, o.x_max = double(std::max<size_t>(run.frames, 1)) * 1.25;
      if (!WritePlotPng(dir / "successes.png", o, series, error)) return false;
    }
  }
  return true;
}

}  // namespace

int RunPolicyEval(const EvalArgs& args, std::ostream& out, std::ostream& err) {
  long nodes = 0, frames = 150, particles = 2000, seed = 1, every = 1, max_frames = 0;
  double metres_per_unit = 5.0;
  fs::path out_dir, json_path, images_dir, map_path, reference_dir;
  bool exhaustive_global = false;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    std::string v;
    if (a == "-h" || a == "--help") {
      out << kUsage;
      return 0;
    } else if (a == "--synthetic") {
      if (!NextValue(args, &i, &v) || !ParseCount(v, 20, 200000, &nodes)) {
        return UsageError(err, "--synthetic needs a node count in [20, 200000]");
      }
    } else if (a == "--out") {
      if (!NextValue(args, &i, &v)) return UsageError(err, "--out needs a directory");
      out_dir = v;
    } else if (a == "--json") {
      if (!NextValue(args, &i, &v)) return UsageError(err, "--json needs a file");
      json_path = v;
    } else if (a == "--frames") {
      if (!NextValue(args, &i, &v) || !ParseCount(v, 1, 100000, &frames)) return UsageError(err, "--frames needs a count in [1, 100000]");
    } else if (a == "--particles") {
      if (!NextValue(args, &i, &v) || !ParseCount(v, 10, 1000000, &particles)) return UsageError(err, "--particles needs a count in [10, 1000000]");
    } else if (a == "--seed") {
      if (!NextValue(args, &i, &v) || !ParseCount(v, 0, 1L << 40, &seed)) return UsageError(err, "--seed needs a non-negative integer");
    } else if (a == "--exhaustive-global") {
      exhaustive_global = true;
    } else if (a == "--images") {
      if (!NextValue(args, &i, &v)) return UsageError(err, "--images needs a directory");
      images_dir = v;
    } else if (a == "--map") {
      if (!NextValue(args, &i, &v)) return UsageError(err, "--map needs a map file");
      map_path = v;
    } else if (a == "--reference") {
      if (!NextValue(args, &i, &v)) return UsageError(err, "--reference needs a COLMAP model folder");
      reference_dir = v;
    } else if (a == "--metres-per-unit") {
      char* end = nullptr;
      if (!NextValue(args, &i, &v) || (metres_per_unit = std::strtod(v.c_str(), &end), end == v.c_str() || *end != '\0') ||
          !(metres_per_unit > 0.0) || !std::isfinite(metres_per_unit)) {
        return UsageError(err, "--metres-per-unit needs a positive number");
      }
    } else if (a == "--every") {
      if (!NextValue(args, &i, &v) || !ParseCount(v, 1, 100000, &every)) return UsageError(err, "--every needs a count in [1, 100000]");
    } else if (a == "--max-frames") {
      if (!NextValue(args, &i, &v) || !ParseCount(v, 2, 1000000, &max_frames)) return UsageError(err, "--max-frames needs a count in [2, 1000000]");
    } else {
      return UsageError(err, "unknown option '" + a + "'");
    }
  }
  const bool real = !images_dir.empty();
  if (real && nodes != 0) return UsageError(err, "--synthetic and --images exclude each other");
  if (!real && nodes == 0) return UsageError(err, "--synthetic NODES or --images DIR is required");
  if (real && map_path.empty()) {
    return UsageError(err, "--map is required with --images; build it first (about 90 min) with: emloc_map build "
                           "--images " + images_dir.string() + " --every 2 --workspace WS --out MAP");
  }
  if (real && reference_dir.empty()) return UsageError(err, "--reference MODEL (COLMAP model of all frames) is required with --images");
  if (out_dir.empty()) return UsageError(err, "--out is required");
  if (json_path.empty()) return UsageError(err, "--json is required");

  std::unique_ptr<PolicyScenario> scenario;
  std::ostringstream inputs, description;
  if (real) {
    RealImagesScenarioOptions o;
    o.images_dir = images_dir;
    o.map_path = map_path;
    o.reference_dir = reference_dir;
    o.metres_per_unit = metres_per_unit;
    o.seed = static_cast<uint64_t>(seed);
    o.every = static_cast<size_t>(every);
    o.max_frames = static_cast<size_t>(max_frames);
    std::string error;
    std::ostringstream log;  // progress only on success: a failure is one line
    std::unique_ptr<RealImagesPolicyScenario> r = RealImagesPolicyScenario::Create(o, log, &error);
    if (!r) {
      err << "emloc_eval: error: policy: " << error << "\n";
      return 1;
    }
    err << log.str() << "policy: " << r->NumFrames() << " query frames (SIFT extraction next)\n";
    inputs << "{\"images\": " << JsonString(images_dir.string()) << ", \"map\": " << JsonString(map_path.string())
           << ", \"reference\": " << JsonString(reference_dir.string()) << ", \"reference_images\": " << r->NumReferenceImages()
           << ", \"common_images\": " << r->NumCommonImages() << ", \"map_nodes\": " << r->Map().nodes.size()
           << ", \"metres_per_unit_assumed\": " << JsonNumber(metres_per_unit) << ", \"walk_speed_mps_assumed\": "
           << JsonNumber(o.walk_speed_mps) << ", \"seed\": " << seed << ", \"every\": " << every
           << ", \"max_frames\": " << max_frames << ", \"particles\": " << particles
           << ", \"exhaustive\": " << (exhaustive_global ? "\"global kd-tree\"" : "\"every node\"")
           << ", \"side_channels\": \"SIMULATED\"}";
    description << r->Description() << " " << particles << " particles. Exhaustive: "
                << (exhaustive_global ? "one global kd-tree" : "every node") << ".";
    scenario = std::move(r);
  } else {
    simulation::SyntheticBuildingOptions building;
    building.num_nodes = static_cast<uint32_t>(nodes);
    building.seed = static_cast<uint64_t>(seed);
    simulation::QueryWalkOptions walk;
    walk.num_frames = static_cast<uint32_t>(frames);
    walk.seed = static_cast<uint64_t>(seed) + 1000;
    err << "policy: generating the synthetic building (" << nodes << " nodes, SIMULATED)\n";
    auto synthetic = std::make_unique<SyntheticPolicyScenario>(building, walk);
    err << "policy: " << synthetic->Map().points.size() << " points, " << synthetic->building().NumFloors()
        << " floor(s), " << synthetic->NumFrames() << " query frames\n";
    inputs << "{\"synthetic_nodes\": " << nodes << ", \"points_per_node\": " << building.points_per_node
           << ", \"looks\": " << building.num_looks << ", \"shared_fraction\": " << JsonNumber(building.shared_fraction)
           << ", \"seed\": " << seed << ", \"frames_requested\": " << frames << ", \"particles\": " << particles
           << ", \"exhaustive\": " << (exhaustive_global ? "\"global kd-tree\"" : "\"every node\"") << "}";
    description << "Synthetic building: " << nodes << " nodes on " << synthetic->building().NumFloors() << " floor(s), "
                << building.points_per_node << " points per node, " << building.num_looks << " section looks ("
                << JsonNumber(building.shared_fraction * 100) << " % of a look-alike node's points shared), "
                << synthetic->NumFrames() << " query frames, " << particles << " particles, seed " << seed
                << ". Exhaustive: " << (exhaustive_global ? "one global kd-tree" : "every node") << ".";
    scenario = std::move(synthetic);
  }
  const PolicyRun run = RunPolicy(*scenario, int(particles), exhaustive_global, uint64_t(seed), err);

  std::map<std::string, std::map<size_t, Summary>> sums;
  for (const auto& [method, by_k] : run.records) {
    for (const auto& [k, recs] : by_k) sums[method][k] = Summarise(recs);
  }
  std::string error;
  std::error_code ec;
  fs::create_directories(out_dir, ec);
  if (ec) {
    err << "emloc_eval: error: policy: cannot create " << out_dir.string() << ": " << ec.message() << "\n";
    return 1;
  }
  if (!WriteFileAtomically(json_path, Json(run, sums, inputs.str(), *scenario), &error) ||
      !WriteFileAtomically(out_dir / "report.md", Report(run, sums, *scenario, description.str()), &error) ||
      !Plots(out_dir, run, sums, *scenario, &error)) {
    err << "emloc_eval: error: policy: " << error << "\n";
    return 1;
  }
  const Summary& e1 = sums["emloc"][1];
  out << "policy: emloc k=1 efficiency " << Fixed(e1.efficiency, 3) << " correct " << Fixed(e1.correct_rate, 3)
      << " attempts " << e1.attempts << "; A1 " << Fixed(sums["A1"][1].efficiency, 3) << ", A2 "
      << Fixed(sums["A2"][1].efficiency, 3) << ", A3 "
      << (sums.count("A3") ? Fixed(sums["A3"][1].efficiency, 3) : std::string("n/a")) << "; wrote "
      << json_path.string() << " and " << (out_dir / "report.md").string() << "\n";
  return 0;
}

}  // namespace emloc::eval
