// emloc_eval policy: see eval_policy.h.

#include "tools/eval/eval_policy.h"

#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <map>
#include <memory>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <unordered_map>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "components/core/file_util.h"
#include "components/core/format.h"
#include "components/core/statistics.h"
#include "components/core/time.h"
#include "components/localizer/localizer.h"
#include "components/localizer/product_ranking.h"
#include "components/localizer/svm_ranking.h"
#include "components/matcher/localize.h"
#include "tools/common/cli.h"
#include "tools/common/json.h"
#include "tools/eval/eval_plot.h"
#include "tools/eval/policy_scenario.h"
#include "tools/eval/real_images_scenario.h"

namespace emloc::eval {

namespace fs = std::filesystem;
namespace lc = emloc::localizer;

namespace {

using Clock = std::chrono::steady_clock;
using core::MsSince;
using tools::Json;
using tools::Real;

const std::vector<size_t> kKs = {1, 5, 10};
const std::vector<std::string> kMethods = {"emloc", "A1", "A2", "A3", "exhaustive"};
constexpr double kPi = 3.14159265358979323846;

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

// What every method shares: the scenario's frames with their query features, one matcher (its
// kd-tree cache fills once) and the pose estimator's options.
struct Bench {
  explicit Bench(const PolicyScenario& s)
      : scenario(s), map(s.Map()), camera(map.cameras.front()), matcher(map, matcher::NodeMatcherOptions{}) {
    for (size_t i = 0; i < map.nodes.size(); ++i) node_index[map.nodes[i].node_id] = i;
  }
  // A record of frame f before any attempt (its extraction time counted).
  FrameRecord Fresh(size_t f) const {
    FrameRecord r;
    r.extraction_ms = extraction_ms[f];
    return r;
  }

  const PolicyScenario& scenario;
  const core::Map& map;
  const core::Camera& camera;
  matcher::NodeMatcher matcher;
  const matcher::PoseEstimatorOptions pnp;  // EPnP RANSAC, success at >= 8 inliers (the paper)
  std::unordered_map<uint32_t, size_t> node_index;  // node id -> index in map.nodes
  std::vector<ScenarioFrame> frames;
  std::vector<matcher::QueryFeatures> features;  // per frame: given, or SIFT of its image
  std::vector<double> extraction_ms;             // per frame: 0 when the features were given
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

// The scenario's frames and their query features (SIFT, timed, where the scenario gives images).
void LoadFrames(Bench* bench, PolicyRun* run) {
  run->frames = bench->scenario.NumFrames();
  for (size_t f = 0; f < run->frames; ++f) {
    bench->frames.push_back(bench->scenario.Frame(f));
    const ScenarioFrame& frame = bench->frames.back();
    if (frame.features) {
      bench->features.push_back(*frame.features);
      bench->extraction_ms.push_back(0.0);
    } else {
      run->has_extraction = true;
      const auto t0 = Clock::now();
      const cv::Mat gray = cv::imread(frame.image.string(), cv::IMREAD_GRAYSCALE);
      if (gray.empty()) throw std::runtime_error("cannot read image " + frame.image.string());
      bench->features.push_back(matcher::ExtractFeatures(gray, matcher::FeatureExtractorOptions{}));
      bench->extraction_ms.push_back(MsSince(t0));
    }
  }
}

// Exhaustive: every node (or the global kd-tree) at every frame.
Records RunExhaustive(Bench& bench, bool global, std::ostream& err) {
  const std::vector<uint32_t> all_nodes = matcher::AllNodeIds(bench.map);
  const size_t frames = bench.frames.size();
  Records recs;
  for (size_t f = 0; f < frames; ++f) {
    FrameRecord rec = bench.Fresh(f);
    const auto r = global ? matcher::LocalizeGlobal(bench.matcher, bench.features[f], bench.camera, bench.pnp)
                          : matcher::LocalizeAgainstNodes(bench.matcher, bench.features[f], all_nodes, bench.camera,
                                                          bench.pnp);
    Score(bench.scenario, bench.frames[f], r, &rec);
    recs.push_back(rec);
    if ((f + 1) % 25 == 0 || f + 1 == frames) err << "policy: exhaustive frame " << f + 1 << "/" << frames << "\n";
  }
  return recs;
}

// A1: k random nodes at every frame.
Records RunRandom(Bench& bench, size_t k, uint64_t seed) {
  std::mt19937_64 rng(seed * 1000 + k);
  Records recs;
  for (size_t f = 0; f < bench.frames.size(); ++f) {
    FrameRecord rec = bench.Fresh(f);
    const std::vector<uint32_t> nodes = matcher::RandomNodeIds(bench.map, k, &rng);
    Score(bench.scenario, bench.frames[f],
          matcher::LocalizeAgainstNodes(bench.matcher, bench.features[f], nodes, bench.camera, bench.pnp), &rec);
    recs.push_back(rec);
  }
  return recs;
}

// A2 and A3: one ranking per frame (top 10), its prefixes for each k.
void RunRankings(Bench& bench, PolicyRun* run, std::ostream& err) {
  const lc::LocalizerMap& lmap = bench.scenario.LocalizerMap();
  const lc::ProductRanking a2(lmap, lc::ProductRankingOptions{});
  std::unique_ptr<lc::SvmRanking> a3;
  try {
    lc::SvmRankingOptions svm;
    svm.gamma = 0.5;  // the better of 0.05 / 0.5 on real data (eval_sidechannel.cc)
    const auto t0 = Clock::now();
    a3 = std::make_unique<lc::SvmRanking>(lmap, bench.scenario.SvmSamples(), svm);
    err << "policy: A3 trained " << a3->NumCells() << " cells in " << MsSince(t0) / 1000.0 << " s\n";
  } catch (const std::invalid_argument& e) {
    run->a3_available = false;
    run->a3_note = e.what();
    err << "policy: A3 unavailable: " << e.what() << "\n";
  }
  const size_t frames = bench.frames.size();
  for (const std::string method : {"A2", "A3"}) {
    if (method == "A3" && !a3) continue;
    std::vector<std::vector<uint32_t>> ranks;
    std::vector<double> rank_ms;
    for (size_t f = 0; f < frames; ++f) {
      const auto t0 = Clock::now();
      const lc::SideChannelObservation& observation = bench.frames[f].observation;
      ranks.push_back(method == "A2" ? a2.Rank(observation, kKs.back()) : a3->Rank(observation, kKs.back()));
      rank_ms.push_back(MsSince(t0));
    }
    for (size_t k : kKs) {
      Records recs;
      for (size_t f = 0; f < frames; ++f) {
        FrameRecord rec = bench.Fresh(f);
        rec.sidechannel_ms = rank_ms[f];
        if (!ranks[f].empty()) {
          const std::vector<uint32_t> nodes(ranks[f].begin(), ranks[f].begin() + std::min(k, ranks[f].size()));
          Score(bench.scenario, bench.frames[f],
                matcher::LocalizeAgainstNodes(bench.matcher, bench.features[f], nodes, bench.camera, bench.pnp),
                &rec);
        }
        recs.push_back(rec);
      }
      run->records[method][k] = recs;
    }
    err << "policy: " << method << " done\n";
  }
}

// EM-LOC at one k: its own filter (fixes feed back, so the runs at different k differ).
Records RunEmloc(Bench& bench, size_t k, int particles, uint64_t seed) {
  lc::LocalizerOptions options;
  options.num_particles = particles;
  options.seed = static_cast<uint32_t>(seed * 7 + k);
  lc::Localizer filter(bench.scenario.LocalizerMap(), options);
  Records recs;
  for (size_t f = 0; f < bench.frames.size(); ++f) {
    const ScenarioFrame& frame = bench.frames[f];
    FrameRecord rec = bench.Fresh(f);
    const auto t0 = Clock::now();
    if (f == 0) {
      filter.InitFromObservation(frame.observation, frame.increment.heading_map_rad);
    } else {
      filter.Predict(frame.increment);
      filter.Update(frame.observation);
    }
    const std::vector<lc::NodeBelief> proposal = filter.Propose(k);
    rec.sidechannel_ms = MsSince(t0);
    if (!proposal.empty()) {
      std::vector<uint32_t> nodes;
      for (const auto& b : proposal) nodes.push_back(b.node);
      const auto r = matcher::LocalizeAgainstNodes(bench.matcher, bench.features[f], nodes, bench.camera, bench.pnp);
      Score(bench.scenario, frame, r, &rec);
      if (r.pose.success) FeedBack(bench.map, bench.node_index, proposal, r.pose, &filter);
    }
    recs.push_back(rec);
  }
  return recs;
}

// Every method over the scenario, in the order the header gives (exhaustive first).
PolicyRun RunPolicy(const PolicyScenario& scenario, int particles, bool exhaustive_global, uint64_t seed,
                    std::ostream& err) {
  Bench bench(scenario);
  PolicyRun run;
  LoadFrames(&bench, &run);
  const Records exhaustive = RunExhaustive(bench, exhaustive_global, err);
  for (size_t k : kKs) run.records["exhaustive"][k] = exhaustive;
  for (size_t k : kKs) run.records["A1"][k] = RunRandom(bench, k, seed);
  err << "policy: A1 done\n";
  RunRankings(bench, &run, err);
  for (size_t k : kKs) {
    run.records["emloc"][k] = RunEmloc(bench, k, particles, seed);
    err << "policy: emloc k=" << k << " done\n";
  }
  return run;
}

struct Summary {
  size_t attempts = 0, successes = 0, correct = 0;
  double efficiency = std::nan(""), correct_rate = std::nan(""), ms_per_frame = std::nan("");
  std::vector<double> t_err, r_err, matched, sidechannel, matching, ransac, extraction, total;
};

using Summaries = std::map<std::string, std::map<size_t, Summary>>;  // method -> k -> summary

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

double Med(const std::vector<double>& v) { return v.empty() ? std::nan("") : core::Median(v); }
double P95(const std::vector<double>& v) { return v.empty() ? std::nan("") : core::Quantile(v, 0.95); }

// `v` with `digits` decimals for the report's tables; "-" when not finite.
std::string Text(double v, int digits) {
  if (!std::isfinite(v)) return "-";
  std::ostringstream o;
  o.setf(std::ios::fixed);
  o.precision(digits);
  o << v;
  return o.str();
}

Json Stats(const std::vector<double>& v) { return Json{{"median", Real(Med(v))}, {"p95", Real(P95(v))}}; }

// {method: {"1": value(summary at k = 1), "5": ..., "10": ...}}, null for a method that did not run.
template <typename Value>
Json PerMethod(const Summaries& sums, Value value) {
  Json j = Json::object();
  for (const std::string& m : kMethods) {
    const auto it = sums.find(m);
    Json by_k = Json::object();
    for (size_t k : kKs) by_k[std::to_string(k)] = it == sums.end() ? Json(nullptr) : value(it->second.at(k));
    j[m] = by_k;
  }
  return j;
}

Json ReportJson(const PolicyRun& run, const Summaries& sums, const Json& inputs, const PolicyScenario& scenario) {
  Json j;
  j["command"] = "policy";
  j["scenario"] = scenario.Name();
  j["simulated"] = scenario.Simulated();
  j["inputs_note"] = scenario.InputsNote();
  j["inputs"] = inputs;
  j["frames"] = run.frames;
  j["success_min_inliers"] = 8;
  j["distance_unit"] = scenario.DistanceUnit();  // unit of translation_m / translation_error_m
  j["correct_bounds"] = {{"translation_m", Real(scenario.MaxTranslationError())},
                         {"rotation_deg", Real(scenario.MaxRotationErrorDeg())}};
  j["a3_available"] = run.a3_available;
  j["extraction"] = run.has_extraction ? "measured" : "absent (projected keypoints)";
  j["efficiency"] = PerMethod(sums, [](const Summary& s) { return Real(s.efficiency); });
  j["correct_rate"] = PerMethod(sums, [](const Summary& s) { return Real(s.correct_rate); });
  j["attempts"] = PerMethod(sums, [](const Summary& s) { return Json(s.attempts); });
  j["successes"] = PerMethod(sums, [](const Summary& s) { return Json(s.successes); });
  j["correct"] = PerMethod(sums, [](const Summary& s) { return Json(s.correct); });
  j["ms_per_frame"] = PerMethod(sums, [](const Summary& s) { return Real(s.ms_per_frame); });
  j["matched_features_per_attempt"] = PerMethod(sums, [](const Summary& s) { return Stats(s.matched); });
  j["translation_error_m"] = PerMethod(sums, [](const Summary& s) { return Stats(s.t_err); });
  j["rotation_error_deg"] = PerMethod(sums, [](const Summary& s) { return Stats(s.r_err); });
  j["stage_ms"] = PerMethod(sums, [&](const Summary& s) {
    return Json{{"sidechannel", Stats(s.sidechannel)},
                {"matching", Stats(s.matching)},
                {"ransac", Stats(s.ransac)},
                {"extraction", run.has_extraction ? Stats(s.extraction) : Json(nullptr)},
                {"total", Stats(s.total)}};
  });
  j["notes"] = "exhaustive does not depend on k (one run fills every column); A3 " +
               (run.a3_available ? std::string("trained") : "unavailable: " + run.a3_note);
  return j;
}

std::string Report(const PolicyRun& run, const Summaries& sums, const PolicyScenario& scenario,
                   const std::string& description) {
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
  table("Localisation efficiency (successes / attempts)", [](const Summary& s) { return Text(s.efficiency, 3); });
  table("Correct-rate (correct / attempts)", [](const Summary& s) { return Text(s.correct_rate, 3); });
  table("Attempts / successes / correct", [](const Summary& s) {
    return std::to_string(s.attempts) + " / " + std::to_string(s.successes) + " / " + std::to_string(s.correct);
  });
  r << "### Time per frame at k = 1 (ms; median / p95 over " << run.frames << " frames)\n\n"
    << "| Method | side channel | matching | RANSAC | extraction | total (mean) |\n|---|---|---|---|---|---|\n";
  for (const std::string& m : kMethods) {
    const auto it = sums.find(m);
    if (it == sums.end()) continue;
    const Summary& s = it->second.at(1);
    auto mp = [](const std::vector<double>& v) { return Text(Med(v), 2) + " / " + Text(P95(v), 2); };
    r << "| " << names.at(m) << " | " << mp(s.sidechannel) << " | " << mp(s.matching) << " | " << mp(s.ransac) << " | "
      << (run.has_extraction ? mp(s.extraction) : std::string("absent")) << " | " << Text(s.ms_per_frame, 2) << " |\n";
  }
  r << "\n### Accuracy of successful attempts at k = 1 (median / p95)\n\n"
    << "| Method | translation (" << scenario.DistanceUnit() << ") | rotation (deg) | matched features per attempt (median) |\n|---|---|---|---|\n";
  for (const std::string& m : kMethods) {
    const auto it = sums.find(m);
    if (it == sums.end()) continue;
    const Summary& s = it->second.at(1);
    r << "| " << names.at(m) << " | " << Text(Med(s.t_err), 3) << " / " << Text(P95(s.t_err), 3) << " | "
      << Text(Med(s.r_err), 2) << " / " << Text(P95(s.r_err), 2) << " | " << Text(Med(s.matched), 0) << " |\n";
  }
  r << "\nPlots: translation_cdf.png, rotation_cdf.png, timing.png, successes.png.\n";
  if (!run.a3_available) r << "\nA3 unavailable: " << run.a3_note << "\n";
  r << "\nExhaustive does not depend on k (one run fills every column).\n";
  return r.str();
}

// translation_cdf.png and rotation_cdf.png: error CDFs of the successes at k = 1.
void CdfPlots(const fs::path& dir, const Summaries& sums, const PolicyScenario& scenario) {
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
    o.x_label = rotation ? "log10 rotation error (deg); correct: <= " + Text(std::log10(scenario.MaxRotationErrorDeg()), 2)
                         : "log10 camera centre error (" + scenario.DistanceUnit() + "); correct: <= " +
                               Text(std::log10(scenario.MaxTranslationError()), 2);
    o.y_label = "fraction of successes";
    o.x_min = rotation ? -2.0 : -3.0, o.x_max = 2.0, o.y_min = 0, o.y_max = 1;
    std::string error;
    if (!WritePlotPng(dir / (rotation ? "rotation_cdf.png" : "translation_cdf.png"), o, series, &error)) {
      throw std::runtime_error(error);
    }
  }
}

// timing.png: median time per frame by stage at k = 1, on a log scale (exhaustive is orders of
// magnitude slower): one bar outline per stage, methods along x.
void TimingPlot(const fs::path& dir, const Summaries& sums) {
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
  std::string error;
  if (!WritePlotPng(dir / "timing.png", o, series, &error)) throw std::runtime_error(error);
}

// successes.png: which frames each method localised at k = 1, correct or not.
void SuccessesPlot(const fs::path& dir, const PolicyRun& run) {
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
  if (series.empty()) return;
  PlotOptions o;
  o.title = "successes per frame, k = 1 (above row: correct, below: wrong pose)";
  o.x_label = "frame";
  o.y_label = "0 EM-LOC, 1 A1, 2 A2, 3 A3, 4 exhaustive";
  o.y_min = -0.5, o.y_max = 4.5, o.x_min = 0, o.x_max = double(std::max<size_t>(run.frames, 1)) * 1.25;
  std::string error;
  if (!WritePlotPng(dir / "successes.png", o, series, &error)) throw std::runtime_error(error);
}

// A scenario with what the report says of its inputs.
struct Setup {
  std::unique_ptr<PolicyScenario> scenario;
  Json inputs;              // the report's "inputs"
  std::string description;  // report.md's paragraph on the inputs
};

const char* ExhaustiveMode(bool global) { return global ? "global kd-tree" : "every node"; }

// Scenario (a): real images, a real map and reference, simulated side channels.
Setup MakeRealScenario(const PolicyEvalOptions& options, std::ostream& err) {
  RealImagesScenarioOptions o;
  o.images_dir = options.images;
  o.map_path = options.map;
  o.reference_dir = options.reference;
  o.metres_per_unit = options.metres_per_unit;
  o.seed = options.seed;
  o.every = static_cast<size_t>(options.every);
  o.max_frames = static_cast<size_t>(options.max_frames);
  std::string error;
  std::ostringstream log;  // progress only on success: a failure is one line
  std::unique_ptr<RealImagesPolicyScenario> r = RealImagesPolicyScenario::Create(o, log, &error);
  if (!r) throw std::runtime_error(error);
  err << log.str() << "policy: " << r->NumFrames() << " query frames (SIFT extraction next)\n";
  Setup setup;
  setup.inputs = {{"images", options.images.string()},
                  {"map", options.map.string()},
                  {"reference", options.reference.string()},
                  {"reference_images", r->NumReferenceImages()},
                  {"common_images", r->NumCommonImages()},
                  {"map_nodes", r->Map().nodes.size()},
                  {"metres_per_unit_assumed", Real(options.metres_per_unit)},
                  {"walk_speed_mps_assumed", Real(o.walk_speed_mps)},
                  {"seed", options.seed},
                  {"every", options.every},
                  {"max_frames", options.max_frames},
                  {"particles", options.particles},
                  {"exhaustive", ExhaustiveMode(options.exhaustive_global)},
                  {"side_channels", "SIMULATED"}};
  setup.description = r->Description() + " " + std::to_string(options.particles) + " particles. Exhaustive: " +
                      (options.exhaustive_global ? "one global kd-tree" : "every node") + ".";
  setup.scenario = std::move(r);
  return setup;
}

// Scenario (b): the synthetic building, everything simulated.
Setup MakeSyntheticScenario(const PolicyEvalOptions& options, std::ostream& err) {
  simulation::SyntheticBuildingOptions building;
  building.num_nodes = static_cast<uint32_t>(options.synthetic_nodes);
  building.seed = options.seed;
  simulation::QueryWalkOptions walk;
  walk.num_frames = static_cast<uint32_t>(options.frames);
  walk.seed = options.seed + 1000;
  err << "policy: generating the synthetic building (" << options.synthetic_nodes << " nodes, SIMULATED)\n";
  auto synthetic = std::make_unique<SyntheticPolicyScenario>(building, walk);
  err << "policy: " << synthetic->Map().points.size() << " points, " << synthetic->building().NumFloors()
      << " floor(s), " << synthetic->NumFrames() << " query frames\n";
  Setup setup;
  setup.inputs = {{"synthetic_nodes", options.synthetic_nodes},
                  {"points_per_node", building.points_per_node},
                  {"looks", building.num_looks},
                  {"shared_fraction", Real(building.shared_fraction)},
                  {"seed", options.seed},
                  {"frames_requested", options.frames},
                  {"particles", options.particles},
                  {"exhaustive", ExhaustiveMode(options.exhaustive_global)}};
  std::ostringstream d;
  d << "Synthetic building: " << options.synthetic_nodes << " nodes on " << synthetic->building().NumFloors()
    << " floor(s), " << building.points_per_node << " points per node, " << building.num_looks << " section looks ("
    << core::Num(building.shared_fraction * 100) << " % of a look-alike node's points shared), "
    << synthetic->NumFrames() << " query frames, " << options.particles << " particles, seed " << options.seed
    << ". Exhaustive: " << (options.exhaustive_global ? "one global kd-tree" : "every node") << ".";
  setup.description = d.str();
  setup.scenario = std::move(synthetic);
  return setup;
}

// report JSON, report.md and the plots.
void WriteOutputs(const PolicyEvalOptions& options, const Setup& setup, const PolicyRun& run, const Summaries& sums) {
  std::error_code ec;
  fs::create_directories(options.out, ec);
  if (ec) throw std::runtime_error("cannot create " + options.out.string() + ": " + ec.message());
  std::string error;
  if (!tools::WriteJsonFile(options.json, ReportJson(run, sums, setup.inputs, *setup.scenario), &error) ||
      !core::WriteFileAtomically(options.out / "report.md", Report(run, sums, *setup.scenario, setup.description),
                                 &error)) {
    throw std::runtime_error(error);
  }
  CdfPlots(options.out, sums, *setup.scenario);
  TimingPlot(options.out, sums);
  SuccessesPlot(options.out, run);
}

}  // namespace

bool PolicyEvalOptions::Check(std::string* error) const {
  const bool real = !images.empty();
  if (real && synthetic_nodes != 0) {
    *error = "--synthetic and --images exclude each other";
  } else if (!real && synthetic_nodes == 0) {
    *error = "--synthetic NODES or --images DIR is required";
  } else if (real && map.empty()) {
    *error = "--map is required with --images; build it first (about 90 min) with: emloc_map build --images " +
             images.string() + " --every 2 --workspace WS --out MAP";
  } else if (real && reference.empty()) {
    *error = "--reference MODEL (COLMAP model of all frames) is required with --images";
  } else if (out.empty() || json.empty()) {
    *error = out.empty() ? "--out is required" : "--json is required";
  } else {
    return true;
  }
  return false;
}

void BindPolicyEvalOptions(CLI::App& app, PolicyEvalOptions& o) {
  CLI::Option* synthetic =
      app.add_option("--synthetic", o.synthetic_nodes, "scenario (b): a SIMULATED synthetic building of NODES map nodes")
          ->check(CLI::Range(20, 200000))
          ->type_name("NODES");
  app.add_option("--images", o.images, "scenario (a): the REAL image folder (queries: the frames not in MAP)")
      ->type_name("DIR")
      ->excludes(synthetic);
  app.add_option("--map", o.map, "(images) EM-LOC map built (emloc_map build) from part of DIR")->type_name("MAP");
  app.add_option("--reference", o.reference, "(images) COLMAP model of all frames (ground truth)")
      ->type_name("MODEL");
  app.add_option("--out", o.out, "folder of report.md and the plots")->required()->type_name("OUTDIR");
  app.add_option("--json", o.json, "where to write the results (JSON)")->required()->type_name("OUT");
  app.add_option("--seed", o.seed, "building / walk / side-channel seed (default 1)")
      ->check(CLI::Range(uint64_t{0}, uint64_t{1} << 40))  // "-3" wraps to above the bound
      ->type_name("S");
  app.add_option("--frames", o.frames, "(synthetic) query frames (default 150)")
      ->check(CLI::Range(1, 100000))
      ->type_name("N");
  app.add_option("--metres-per-unit", o.metres_per_unit, "(images) ASSUMED map scale (default 5)")
      ->check(tools::kPositive)
      ->type_name("X");
  app.add_option("--every", o.every, "(images) keep every N-th query frame (default 1)")
      ->check(CLI::Range(1, 100000))
      ->type_name("N");
  app.add_option("--max-frames", o.max_frames, "(images) at most N query frames (default all)")
      ->check(CLI::Range(2, 1000000))
      ->type_name("N");
  app.add_option("--particles", o.particles, "particles of the EM-LOC filter (default 2000)")
      ->check(CLI::Range(10, 1000000))
      ->type_name("N");
  app.add_flag("--exhaustive-global", o.exhaustive_global,
               "exhaustive through one kd-tree over all points instead of every node");
  app.footer(
      "The paper's experiment. Runs EM-LOC (filter + policy top-k), A1 (random nodes), A2 (product ranking), A3 "
      "(SVM) and exhaustive at k = 1, 5, 10. Writes OUT (efficiency, correct_rate, attempts, ms_per_frame, stage "
      "timings, errors per method and k), OUTDIR/report.md (tables laid out like the paper's) and OUTDIR/*.png. "
      "Definitions: the header of tools/eval/eval_policy.h.\n"
      "Scenario (b), --synthetic NODES: a SIMULATED synthetic building of NODES map nodes (corridors, rooms, "
      "look-alike sections; WiFi / magnetic fields; a PDR query walk with projected keypoints, pixel noise and "
      "outliers).\n"
      "Scenario (a), --images DIR: REAL images. MAP is an EM-LOC map built (emloc_map build) from part of DIR (e.g. "
      "every 2nd frame); the queries are DIR's other frames in name order (SIFT extracted); MODEL is a COLMAP model "
      "of all frames (ground truth, aligned to the map on the shared images). Side channels are SIMULATED (node "
      "fingerprints, a robot's odometry / WiFi / magnetometer).");
}

int RunPolicyEval(const PolicyEvalOptions& options, std::ostream& out, std::ostream& err) {
  const Setup setup = options.images.empty() ? MakeSyntheticScenario(options, err) : MakeRealScenario(options, err);
  const PolicyRun run = RunPolicy(*setup.scenario, options.particles, options.exhaustive_global, options.seed, err);
  Summaries sums;
  for (const auto& [method, by_k] : run.records) {
    for (const auto& [k, recs] : by_k) sums[method][k] = Summarise(recs);
  }
  WriteOutputs(options, setup, run, sums);
  const Summary& e1 = sums["emloc"][1];
  out << "policy: emloc k=1 efficiency " << Text(e1.efficiency, 3) << " correct " << Text(e1.correct_rate, 3)
      << " attempts " << e1.attempts << "; A1 " << Text(sums["A1"][1].efficiency, 3) << ", A2 "
      << Text(sums["A2"][1].efficiency, 3) << ", A3 "
      << (sums.count("A3") ? Text(sums["A3"][1].efficiency, 3) : std::string("n/a")) << "; wrote "
      << options.json.string() << " and " << (options.out / "report.md").string() << "\n";
  return 0;
}

}  // namespace emloc::eval
