// emloc_eval policy: see eval_policy.h.

#include "tools/eval/eval_policy.h"

#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <memory>
#include <optional>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <unordered_map>
#include <vector>

#include "components/core/file_util.h"
#include "components/core/format.h"
#include "components/core/statistics.h"
#include "components/core/time.h"
#include "components/localizer/device_localizer.h"
#include "components/localizer/localizer.h"
#include "components/localizer/product_ranking.h"
#include "components/localizer/svm_ranking.h"
#include "components/matcher/localize.h"
#include "components/replay/replay.h"
#include "components/server/match_service.h"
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
const char* const kLoopDriver =
    "replay::Replay: the walk's raw streams through localizer::DeviceLocalizer (the localizer component's library) "
    "and server::MatchService (the pose_matcher's)";
const char* const kLatencyModel =
    "measured: an answer is applied at sent + its extract + match + RANSAC time + 5 ms (replay::ReplayOptions "
    "defaults)";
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

// What the shipped loop did for EM-LOC at one k (replay::ReplayLog, summed).
struct LoopStats {
  size_t requests = 0, fixes_applied = 0, answers_without_pose = 0, answers_refused = 0, refused_inputs = 0;
  size_t events = 0;               // inputs, image offers and answers the device handled
  std::vector<double> latency_ms;  // request sent -> answer applied, replay clock
};

struct PolicyRun {
  std::map<std::string, std::map<size_t, Records>> records;  // method -> k -> frames
  std::map<size_t, LoopStats> loop;                           // EM-LOC: k -> the replay's counts
  bool has_extraction = false;
  bool a3_available = true;
  std::string a3_note;
  size_t frames = 0;
};

// What every method shares: the scenario's frames, one MatchService on the scenario's map (the
// pose_matcher's library: every method's matching; its kd-tree cache fills once), the query
// features of every frame (given, or extracted once by the service's own decode + SIFT) and, for
// --exhaustive-global, one kd-tree over all points (the service has no global index).
struct Bench {
  Bench(const PolicyScenario& s, bool exhaustive_global)
      : scenario(s), map(s.Map()), service(map, ServiceOptions(s)) {
    if (exhaustive_global) global.emplace(map, matcher::NodeMatcherOptions{});
  }
  static server::MatchServiceOptions ServiceOptions(const PolicyScenario& s) {
    server::MatchServiceOptions o;  // the component's defaults: 4096 features, EPnP RANSAC, >= 8 inliers
    o.map_id = s.DeviceMap().map_id;
    return o;
  }

  const PolicyScenario& scenario;
  const core::Map& map;
  server::MatchService service;
  std::optional<matcher::NodeMatcher> global;
  std::vector<ScenarioFrame> frames;
  std::vector<matcher::QueryFeatures> features;  // per frame: given, or extracted from its image file
  std::vector<double> extraction_ms;             // per frame: 0 when the features were given
};

void Score(const PolicyScenario& scenario, const ScenarioFrame& frame, const server::MatchAnswer& a, FrameRecord* rec) {
  rec->attempted = true;
  rec->success = a.success;
  rec->inliers = static_cast<int>(a.num_inliers);
  rec->correspondences = static_cast<int>(a.num_matches);
  rec->matching_ms += a.match_ms;
  rec->ransac_ms += a.ransac_ms;
  rec->extraction_ms += a.extract_ms;
  if (!a.success) return;
  const core::Rigid3d& est = a.world_from_camera;
  rec->translation_error = (est.translation - frame.world_from_camera.translation).norm();
  rec->rotation_error_deg = est.rotation.angularDistance(frame.world_from_camera.rotation) * 180.0 / kPi;
  rec->correct = rec->translation_error <= scenario.MaxTranslationError() &&
                 rec->rotation_error_deg <= scenario.MaxRotationErrorDeg();
}

// A refusal of the query itself (not a failed match) means the experiment's inputs are broken.
void ThrowIfRefused(const server::MatchAnswer& a, size_t frame) {
  if (!a.success && (a.failure.rfind("features:", 0) == 0 || a.failure.rfind("camera_info", 0) == 0 ||
                     a.failure.rfind("image:", 0) == 0 || a.failure.rfind("map '", 0) == 0)) {
    throw std::runtime_error("the matcher refused frame " + std::to_string(frame) + ": " + a.failure);
  }
}

// One attempt of a baseline at frame f against `nodes`, through the MatchService with the
// frame's features; the frame's extraction time counts where it is matched.
void Attempt(Bench& bench, size_t f, const std::vector<uint32_t>& nodes, FrameRecord* rec) {
  server::MatchQuery q;
  q.map_id = bench.scenario.DeviceMap().map_id;
  q.node_ids = nodes;
  q.features = bench.features[f];
  q.camera = bench.scenario.Streams().images[f].camera;
  q.min_inliers = 8;  // the paper's success rule
  const server::MatchAnswer a = bench.service.Process(q);
  ThrowIfRefused(a, f);
  Score(bench.scenario, bench.frames[f], a, rec);
  rec->extraction_ms += bench.extraction_ms[f];
}

// The scenario's frames and their query features (the service's SIFT, timed, where the scenario
// gives image files).
void LoadFrames(Bench* bench, PolicyRun* run) {
  run->frames = bench->scenario.NumFrames();
  const std::vector<replay::ReplayImage>& images = bench->scenario.Streams().images;
  if (images.size() != run->frames) throw std::logic_error("policy: the scenario gives one image per frame");
  for (size_t f = 0; f < run->frames; ++f) {
    bench->frames.push_back(bench->scenario.Frame(f));
    const replay::ReplayImage& image = images[f];
    if (image.stamp_ns != bench->frames.back().stamp_ns) throw std::logic_error("policy: image and frame stamps differ");
    if (image.features) {
      bench->features.push_back(*image.features);
      bench->extraction_ms.push_back(0.0);
      continue;
    }
    run->has_extraction = true;
    std::ifstream in(image.path, std::ios::binary);
    const std::vector<uint8_t> data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (!in.good() && !in.eof()) throw std::runtime_error("cannot read image " + image.path.string());
    std::string error;
    const auto t0 = Clock::now();
    std::optional<matcher::QueryFeatures> features = bench->service.ExtractFeatures(data, &error);
    bench->extraction_ms.push_back(MsSince(t0));
    if (!features) throw std::runtime_error(image.path.string() + ": " + error);
    bench->features.push_back(std::move(*features));
  }
}

// Exhaustive: every node (through the service) or the global kd-tree (matcher::LocalizeGlobal
// with the service's camera conversion and pose options) at every frame.
Records RunExhaustive(Bench& bench, std::ostream& err) {
  const std::vector<uint32_t> all_nodes = matcher::AllNodeIds(bench.map);
  const size_t frames = bench.frames.size();
  Records recs;
  for (size_t f = 0; f < frames; ++f) {
    FrameRecord rec;
    if (bench.global) {
      const matcher::QueryFeatures& q = bench.features[f];
      std::string error;
      const std::optional<core::Camera> camera =
          server::CameraFromRos(bench.scenario.Streams().images[f].camera, static_cast<uint32_t>(q.image_width),
                                static_cast<uint32_t>(q.image_height), &error);
      if (!camera) throw std::runtime_error("frame " + std::to_string(f) + ": " + error);
      const matcher::LocalizationResult r =
          matcher::LocalizeGlobal(*bench.global, q, *camera, Bench::ServiceOptions(bench.scenario).pose);
      server::MatchAnswer a;
      a.success = r.pose.success;
      a.num_matches = static_cast<uint32_t>(r.pose.num_correspondences);
      a.num_inliers = static_cast<uint32_t>(r.pose.num_inliers);
      a.world_from_camera = r.pose.world_from_camera;
      a.match_ms = r.match_ms;
      a.ransac_ms = r.ransac_ms;
      Score(bench.scenario, bench.frames[f], a, &rec);
      rec.extraction_ms += bench.extraction_ms[f];
    } else {
      Attempt(bench, f, all_nodes, &rec);
    }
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
    FrameRecord rec;
    Attempt(bench, f, matcher::RandomNodeIds(bench.map, k, &rng), &rec);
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
        FrameRecord rec;
        rec.sidechannel_ms = rank_ms[f];
        if (!ranks[f].empty()) {
          std::vector<uint32_t> nodes;
          for (size_t i = 0; i < std::min(k, ranks[f].size()); ++i) nodes.push_back(lmap.MapNodeId(ranks[f][i]));
          Attempt(bench, f, nodes, &rec);
        }
        recs.push_back(rec);
      }
      run->records[method][k] = recs;
    }
    err << "policy: " << method << " done\n";
  }
}

// EM-LOC at one k: the shipped loop. replay::Replay feeds the scenario's raw streams through a
// DeviceLocalizer (the localizer component's library: the online filter, match request planning,
// fix attachment) and answers its requests with the bench's MatchService at sent + the measured
// latency (the request's extract + match + RANSAC + 5 ms). Per frame: an attempt when a request
// was planned for its image, scored by the answer; side-channel time = the device's time for the
// inputs between this frame's stamp and the next (frame 0 also those before it).
Records RunEmloc(Bench& bench, size_t k, int particles, uint64_t seed, LoopStats* stats) {
  lc::DeviceLocalizerOptions options;
  options.online.filter.num_particles = particles;
  options.online.filter.seed = static_cast<uint32_t>(seed * 7 + k);
  options.propose_k = static_cast<int>(k);
  lc::DeviceLocalizer device(bench.scenario.DeviceMap(), options);
  replay::ReplayOptions replay_options;  // measured latency
  replay_options.record_device_times = true;
  const replay::ReplayLog log = replay::Replay(bench.scenario.Streams(), &device, &bench.service,
                                               bench.scenario.DeviceMap().map_id, replay_options);
  const size_t frames = bench.frames.size();
  std::vector<int64_t> stamps;
  for (const ScenarioFrame& f : bench.frames) stamps.push_back(f.stamp_ns);
  auto frame_at = [&](int64_t stamp_ns) {  // the frame whose interval holds stamp_ns
    const auto it = std::upper_bound(stamps.begin(), stamps.end(), stamp_ns);
    return it == stamps.begin() ? size_t{0} : static_cast<size_t>(it - stamps.begin()) - 1;
  };
  Records recs(frames);
  for (const auto& t : log.device_times) recs[frame_at(t.stamp_ns)].sidechannel_ms += t.ms;
  std::unordered_map<uint64_t, const replay::ReplayLog::Answer*> answer_of;
  for (const auto& a : log.answers) answer_of[a.request_id] = &a;
  for (const auto& r : log.requests) {
    const size_t f = frame_at(r.plan.image_stamp_ns);
    if (stamps[f] != r.plan.image_stamp_ns) throw std::logic_error("policy: a request for an unknown image");
    const auto it = answer_of.find(r.plan.request_id);
    if (it == answer_of.end()) throw std::logic_error("policy: a request without answer");
    ThrowIfRefused(it->second->answer, f);
    Score(bench.scenario, bench.frames[f], it->second->answer, &recs[f]);
    stats->latency_ms.push_back((it->second->arrival_ns - r.sent_ns) * 1e-6);
    switch (it->second->outcome) {
      case lc::DeviceLocalizer::MatchOutcome::kApplied: ++stats->fixes_applied; break;
      case lc::DeviceLocalizer::MatchOutcome::kNoPose: ++stats->answers_without_pose; break;
      case lc::DeviceLocalizer::MatchOutcome::kRefused: ++stats->answers_refused; break;
    }
  }
  stats->requests = log.requests.size();
  stats->events = log.device_times.size();
  stats->refused_inputs = log.refused_inputs;
  return recs;
}

// Every method over the scenario, in the order the header gives (exhaustive first).
PolicyRun RunPolicy(const PolicyScenario& scenario, int particles, bool exhaustive_global, uint64_t seed,
                    std::ostream& err) {
  Bench bench(scenario, exhaustive_global);
  PolicyRun run;
  LoadFrames(&bench, &run);
  const Records exhaustive = RunExhaustive(bench, err);
  for (size_t k : kKs) run.records["exhaustive"][k] = exhaustive;
  for (size_t k : kKs) run.records["A1"][k] = RunRandom(bench, k, seed);
  err << "policy: A1 done\n";
  RunRankings(bench, &run, err);
  for (size_t k : kKs) {
    run.records["emloc"][k] = RunEmloc(bench, k, particles, seed, &run.loop[k]);
    err << "policy: emloc k=" << k << " done (" << run.loop[k].requests << " requests, " << run.loop[k].fixes_applied
        << " fixes applied)\n";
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
  Json loop = Json::object();
  for (const auto& [k, l] : run.loop) {
    loop[std::to_string(k)] = {{"requests", l.requests},
                               {"fixes_applied", l.fixes_applied},
                               {"answers_without_pose", l.answers_without_pose},
                               {"answers_refused", l.answers_refused},
                               {"refused_inputs", l.refused_inputs},
                               {"device_events", l.events},
                               {"latency_ms", Stats(l.latency_ms)}};
  }
  j["emloc_loop"] = {{"driver", kLoopDriver}, {"latency", kLatencyModel}, {"by_k", loop}};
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
    << " " << scenario.DistanceUnit() << ". Efficiency and correct-rate are per attempt.\n\n";
  r << "**EM-LOC runs the shipped loop:** " << kLoopDriver
    << ", on a replay clock; the matcher's answer is " << kLatencyModel
    << ". An attempt is a match request the device planned for a frame's image (the policy: the N_eff of the "
       "last side-channel update, before resampling, > tau_eff * N, at most one request outstanding); a "
       "successful answer is attached to the filter by the device itself (FixInNodeFrame, node attachment). "
       "Side-channel time = the device's time for the inputs of the frame (filter predict / update, pose, "
       "request planning, fix). A1, A2, A3 and exhaustive keep their per-frame decisions and match through the "
       "same MatchService (exhaustive through the global kd-tree uses matcher::LocalizeGlobal with the service's "
       "camera conversion and pose options: the service has no global index). Extraction counts at a method's "
       "attempts only.\n\n";
  r << "| EM-LOC loop | k = 10 | k = 5 | k = 1 |\n|---|---|---|---|\n";
  auto loop_row = [&](const std::string& title, auto value) {
    r << "| " << title;
    for (size_t k : {10, 5, 1}) {
      const auto it = run.loop.find(k);
      r << " | " << (it == run.loop.end() ? std::string("-") : value(it->second));
    }
    r << " |\n";
  };
  loop_row("requests / fixes applied", [](const LoopStats& l) {
    return std::to_string(l.requests) + " / " + std::to_string(l.fixes_applied);
  });
  loop_row("answer latency median / p95 (ms)",
           [](const LoopStats& l) { return Text(Med(l.latency_ms), 1) + " / " + Text(P95(l.latency_ms), 1); });
  loop_row("device events (inputs, image offers, answers) per frame", [&](const LoopStats& l) {
    return Text(double(l.events) / double(std::max<size_t>(run.frames, 1)), 1);
  });
  loop_row("inputs refused by the device", [](const LoopStats& l) { return std::to_string(l.refused_inputs); });
  r << "\n";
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
                  {"alignment_inliers", r->NumAlignmentInliers()},
                  {"alignment_outliers", r->NumAlignmentOutliers()},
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
