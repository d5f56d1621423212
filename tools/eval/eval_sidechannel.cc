// emloc_eval sidechannel: see eval_sidechannel.h.

#include "tools/eval/eval_sidechannel.h"

#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "emloc/core/file_util.h"
#include "emloc/core/statistics.h"
#include "emloc/localizer/localizer.h"
#include "emloc/localizer/device_localizer.h"
#include "emloc/localizer/online_localizer.h"
#include "emloc/replay/replay.h"
#include "emloc/localizer/product_ranking.h"
#include "emloc/localizer/svm_ranking.h"
#include "emloc/odometry/pdr.h"
#include "emloc/sensing/ilc_reader.h"
#include "emloc/sidechannel/floor_protocol.h"
#include "emloc/sidechannel/wifi_knn.h"
#include "emloc/core/time.h"
#include "emloc/sidechannel/radio_graph.h"
#include "tools/common/cli.h"
#include "tools/common/json.h"
#include "tools/eval/eval_floor.h"
#include "tools/eval/eval_plot.h"
#include "tools/eval/eval_settings.h"

namespace emloc::eval {

namespace {

namespace fs = std::filesystem;
namespace sc = emloc::sidechannel;
namespace lc = emloc::localizer;
using core::Quantile;
using tools::Json;
using tools::Real;

constexpr double kHitRadiusM = 3.0;
// Kidnapping: also "back to the filter's normal accuracy" (the p75 bound of 5 m), and the
// walking-time budget a recovery is judged against.
constexpr double kRecoveredRadiusM = 5.0;
constexpr double kRecoveryBudgetS = 20.0;
constexpr double kMinSegmentM = 2.0;
constexpr int64_t kNsPerS = 1'000'000'000;
// Share of a calibrated 2-D Gaussian's draws inside its 2-sigma ellipse (Mahalanobis^2 <= 4).
const double kCalibratedInside = 1.0 - std::exp(-2.0);
const std::vector<size_t> kKs = {1, 5, 10};
// A3's RBF width: the best of gamma 0.05 / 0.5 (/ 2) on site1/F3 (top-1 0.122 / 0.154), so the
// baseline gets its best setting.
constexpr double kSvmGamma = 0.5;

// ---- Settings: the filter, the online loop and A3, with --set applied.

struct FilterSetup {
  lc::OnlineLocalizerOptions online;  // .filter: the particle filter
  lc::SvmRankingOptions svm;          // A3
  sc::RadioGraphOptions graph;        // the radio graph (defaults)
};

bool ApplySetting(const Setting& s, FilterSetup* setup, std::string* error) {
  lc::LocalizerOptions& f = setup->online.filter;
  lc::SvmRankingOptions& svm = setup->svm;
  const std::string& key = s.key;
  const double x = s.value;
  if (key == "temper") f.temper = x;
  else if (key == "wifi_scale") f.wifi_scale = x;
  else if (key == "magnetic_scale") f.magnetic_scale = x;
  else if (key == "distance_scale_m") f.distance_scale_m = x;
  else if (key == "attach_sigma_m") f.attach_sigma_m = x;
  else if (key == "init_yaw_sigma_rad") f.init_yaw_sigma_rad = x;
  else if (key == "tau_eff") f.tau_eff = x;
  else if (key == "proposal_separation_m") f.proposal_separation_m = x;
  else if (key == "collapse_gap") f.recovery.collapse_gap = x;
  else if (key == "inject_fraction") f.recovery.inject_fraction = x;
  else if (key == "recovery_smoothing") f.recovery.smoothing = x;
  else if (key == "inject_top_nodes") f.recovery.inject_top_nodes = static_cast<int>(x);
  else if (key == "resample_fraction") f.resample_fraction = x;
  else if (key == "jitter_scale") f.jitter_scale = x;
  else if (key == "localised_sigma_m") f.localised_sigma_m = x;
  else if (key == "coarse_sigma_floor_m") setup->online.coarse_sigma_floor_m = x;
  else if (key == "svm_cell_m") svm.cell_size_m = x;
  else if (key == "svm_c") svm.c = x;
  else if (key == "svm_gamma") svm.gamma = x;
  else if (key == "no_magnetic") setup->online.use_magnetic = x == 0.0;
  else if (key == "max_scan_wait_s") setup->online.max_scan_wait_s = x;
  else {
    *error = "--set: unknown key '" + key + "'";
    return false;
  }
  return true;
}

// False with *error (a usage error) when a setting is malformed, unknown or out of range.
bool ResolveSetup(const SidechannelEvalOptions& o, FilterSetup* setup, std::string* error) {
  lc::LocalizerOptions& filter = setup->online.filter;
  filter.num_particles = o.particles;
  filter.seed = o.seed;
  setup->svm.gamma = kSvmGamma;
  std::vector<Setting> settings;
  if (!ParseSettings(o.settings, &settings, error)) return false;
  for (const Setting& s : settings) {
    if (!ApplySetting(s, setup, error)) return false;
  }
  setup->online.wifi = setup->graph.wifi;
  setup->online.magnetic = setup->graph.magnetic;
  std::string why;
  if (!filter.Check(&why) || !setup->svm.Check(&why) || !setup->online.Check(&why)) {
    *error = "--set: " + why;
    return false;
  }
  return true;
}

// ---- The floor: traces, PDR calibration, radio graph, filter map, A2, A3, coverage.

struct FloorTraces {
  std::vector<core::SensorTrace> map, test;
  sc::FloorProtocolOptions protocol;
};

void ReadPaths(const std::vector<fs::path>& paths, const char* what, std::vector<core::SensorTrace>* traces,
               std::ostream& err) {
  std::string error;
  for (size_t i = 0; i < paths.size(); ++i) {
    core::SensorTrace t;
    if (!sensing::ReadIlcPathFile(paths[i], &t, &error)) throw std::runtime_error(error);
    t.name = paths[i].filename().string();
    traces->push_back(std::move(t));
    if ((i + 1) % 20 == 0 || i + 1 == paths.size()) {
      err << "sidechannel: read " << (i + 1) << "/" << paths.size() << " " << what << " paths\n";
    }
  }
}

FloorTraces ReadFloor(const SidechannelEvalOptions& o, std::ostream& err) {
  FloorTraces f;
  std::string error;
  auto split = sc::SplitFloor(o.floor, f.protocol, &error);
  if (!split) throw std::runtime_error(error);
  if (o.max_map_paths && split->map_paths.size() > o.max_map_paths) split->map_paths.resize(o.max_map_paths);
  if (o.max_test_paths && split->test_paths.size() > o.max_test_paths) split->test_paths.resize(o.max_test_paths);
  if (split->test_paths.empty()) throw std::runtime_error("the floor has no test path (needs at least 4 path files)");
  ReadPaths(split->map_paths, "map", &f.map, err);
  ReadPaths(split->test_paths, "test", &f.test, err);
  return f;
}

// PDR calibration on the map paths (step length, then heading offset), as emloc_eval pdr.
odometry::PdrOptions CalibratePdr(const std::vector<core::SensorTrace>& map_traces, std::ostream& err) {
  const odometry::PdrCalibration calibration = odometry::CalibratePdr(map_traces, odometry::PdrOptions{}, kMinSegmentM);
  const odometry::PdrOptions pdr = calibration.options;
  if (!calibration.step_length_calibrated) err << "sidechannel: step-length calibration failed; default model kept\n";
  err << "sidechannel: PDR alpha " << pdr.step_length.alpha_m_per_hz << " m/Hz, b " << pdr.step_length.b_m
      << " m, map_from_north " << pdr.map_from_north_rad * 180.0 / M_PI << " deg\n";
  return pdr;
}

sc::RadioGraph BuildGraph(const std::vector<core::SensorTrace>& map_traces, const sc::RadioGraphOptions& options) {
  sc::RadioGraph graph = sc::BuildRadioGraph(map_traces, options);
  if (graph.nodes.empty()) throw std::runtime_error("the map paths give no node (no waypoints?)");
  return graph;
}

// A2 with the filter's likelihoods.
lc::ProductRankingOptions A2Options(const lc::LocalizerOptions& filter) {
  lc::ProductRankingOptions a2;
  a2.wifi_scale = filter.wifi_scale;
  a2.magnetic_scale = filter.magnetic_scale;
  a2.magnetic_band = filter.magnetic_band;
  a2.wifi = filter.wifi;
  return a2;
}

// A3's training set: the map paths' scans at ground truth.
std::vector<lc::SvmTrainingSample> A3Training(const std::vector<core::SensorTrace>& map_traces,
                                              const sc::RadioGraph& graph, const sc::RadioGraphOptions& options,
                                              std::ostream& err) {
  std::vector<lc::SvmTrainingSample> training;
  for (const auto& t : map_traces) {
    for (const auto& scan : t.wifi) {
      const auto truth = sc::InterpolateGroundTruth(t.waypoints, scan.stamp_ns);
      if (!truth) continue;
      training.push_back({sc::BuildWifiFingerprint(t.wifi, scan.stamp_ns, scan.stamp_ns, options.wifi), *truth});
    }
  }
  err << "sidechannel: graph " << graph.nodes.size() << " nodes; training A3 on " << training.size() << " scans\n";
  return training;
}

std::vector<std::vector<core::Waypoint>> Walks(const std::vector<core::SensorTrace>& traces) {
  std::vector<std::vector<core::Waypoint>> walks;
  for (const auto& t : traces) walks.push_back(t.waypoints);
  return walks;
}

// The mapping walks' scans at their interpolated ground truth (the k-NN baseline's references).
std::vector<std::pair<core::WifiScan, Eigen::Vector2d>> KnnReferences(const std::vector<core::SensorTrace>& map_traces) {
  std::vector<std::pair<core::WifiScan, Eigen::Vector2d>> refs;
  for (const core::SensorTrace& t : map_traces) {
    for (const core::WifiScan& scan : t.wifi) {
      if (const auto truth = sc::InterpolateGroundTruth(t.waypoints, scan.stamp_ns)) refs.emplace_back(scan, *truth);
    }
  }
  return refs;
}

// Everything the replays share. Not movable: A2, A3 and the replays hold references to `map`.
struct FloorModels {
  // with_a3 false: no A3 (the calibration's replays score the filter alone).
  FloorModels(const FloorTraces& traces, const FilterSetup& setup, std::ostream& err, bool with_a3 = true)
      : pdr(CalibratePdr(traces.map, err)),
        graph(BuildGraph(traces.map, setup.graph)),
        device_map{lc::LocalizerMap::FromRadioGraph(graph), core::HorizontalFrame{}, {}, std::nullopt, std::nullopt,
                   false, "", "radio graph"},
        map(device_map.graph),
        a2(map, A2Options(setup.online.filter)),
        coverage(Walks(traces.map), traces.protocol.coverage_radius_m),
        knn(KnnReferences(traces.map), sc::WifiKnnOptions{}) {
    if (!with_a3) return;
    a3.emplace(map, A3Training(traces.map, graph, setup.graph, err), setup.svm);
    err << "sidechannel: A3 has " << a3->NumCells() << " cells\n";
  }
  FloorModels(const FloorModels&) = delete;
  FloorModels& operator=(const FloorModels&) = delete;

  odometry::PdrOptions pdr;  // calibrated on the map paths
  sc::RadioGraph graph;
  // What the localizer component would run on (its fingerprint settings are the eval's own
  // OnlineLocalizerOptions, so they stay unset here).
  lc::DeviceMap device_map;
  const lc::LocalizerMap& map;
  lc::ProductRanking a2;
  std::optional<lc::SvmRanking> a3;  // unset when built without A3
  sc::Coverage coverage;
  sc::WifiKnn knn;  // the static k-NN baseline over the mapping walks' scans
};

// ---- Replay.

// One test path ready for replay: PDR steps (as the pdr component publishes them), WiFi scans
// (with ground truth) and magnetometer samples, replayed through the shipped loop (replay::Replay
// over lc::DeviceLocalizer, what the localizer component runs).
struct Event {
  int64_t stamp_ns = 0;
  bool is_step = false;
  lc::StepInput step;                    // steps: length, map heading and their variances
  core::WifiScan scan;                   // scans
  std::optional<Eigen::Vector2d> truth;  // scans
  bool covered = false;
};

struct PreparedPath {
  std::string name;
  std::vector<Event> events;                   // steps and scans, time order
  std::vector<core::MagneticSample> magnetic;  // time order
};

PreparedPath Prepare(const core::SensorTrace& trace, const odometry::PdrOptions& pdr, const sc::Coverage& coverage,
                     bool use_magnetic) {
  PreparedPath out;
  out.name = trace.name;
  for (const lc::StepInput& step : replay::StepsFromPdr(odometry::RunPdr(trace, pdr), pdr)) {
    Event e;
    e.stamp_ns = step.stamp_ns;
    e.is_step = true;
    e.step = step;  // the pdr component's StepEvent
    out.events.push_back(e);
  }
  for (const auto& scan : trace.wifi) {
    Event e;
    e.stamp_ns = scan.stamp_ns;
    e.scan = scan;
    e.truth = sc::InterpolateGroundTruth(trace.waypoints, scan.stamp_ns);
    e.covered = e.truth && coverage.Covered(*e.truth);
    out.events.push_back(e);
  }
  std::stable_sort(out.events.begin(), out.events.end(),
                   [](const Event& a, const Event& b) { return a.stamp_ns < b.stamp_ns; });
  if (use_magnetic) out.magnetic = trace.magnetic;
  std::stable_sort(out.magnetic.begin(), out.magnetic.end(),
                   [](const auto& a, const auto& b) { return a.stamp_ns < b.stamp_ns; });
  return out;
}

struct ScanRecord {
  int64_t stamp_ns = 0;
  bool has_truth = false, covered = false;
  Eigen::Vector2d truth = Eigen::Vector2d::Zero();
  lc::LocalizerEstimate estimate;
  Eigen::Matrix3d published_covariance = Eigen::Matrix3d::Zero();  // OnlineLocalizer::PositionCovariance
  double error_m = std::nan("");
  std::vector<lc::NodeBelief> proposal;  // empty: no decision (update N_eff <= tau_eff N)
  std::vector<uint32_t> a2, a3;
  std::optional<Eigen::Vector2d> knn;  // the static k-NN baseline's position for this scan
  bool wifi_dropped = false;
};

// Replays a path through a fresh DeviceLocalizer on the replay loop. Scans in
// [drop_begin, drop_end) lose their WiFi.
std::vector<ScanRecord> Replay(const FloorModels& models, const lc::OnlineLocalizerOptions& options,
                               const PreparedPath& path, const lc::ProductRanking* a2, const lc::SvmRanking* a3,
                               int64_t drop_begin = 0, int64_t drop_end = 0, const sc::WifiKnn* knn = nullptr) {
  lc::DeviceLocalizerOptions device_options;
  device_options.online = options;
  lc::DeviceLocalizer device(models.device_map, device_options);
  replay::DeviceStreams streams;
  std::map<int64_t, const Event*> scan_at;
  for (const Event& e : path.events) {
    if (e.is_step) {
      streams.steps.push_back(e.step);
      continue;
    }
    scan_at.emplace(e.stamp_ns, &e);
    if (e.stamp_ns >= drop_begin && e.stamp_ns < drop_end) {
      streams.withheld_scans.push_back(e.stamp_ns);
    } else {
      streams.wifi.push_back(e.scan);
    }
  }
  streams.magnetic = path.magnetic;
  std::vector<ScanRecord> out;
  device.SetObservationHook([&](const lc::SideChannelObservation& obs, const lc::Localizer& filter) {
    const Event& e = *scan_at.at(obs.stamp_ns);
    ScanRecord r;
    r.stamp_ns = obs.stamp_ns;
    r.wifi_dropped = obs.stamp_ns >= drop_begin && obs.stamp_ns < drop_end;
    r.has_truth = e.truth.has_value();
    r.covered = e.covered;
    r.estimate = filter.Estimate(kKs.back());
    r.published_covariance = device.online().PositionCovariance(r.estimate, obs.stamp_ns);
    if (r.has_truth) {
      r.truth = *e.truth;
      r.error_m = (r.estimate.position_m - r.truth).norm();
    }
    r.proposal = filter.Propose(kKs.back());
    if (a2) r.a2 = a2->Rank(obs, kKs.back());
    if (a3) r.a3 = a3->Rank(obs, kKs.back());
    if (knn) r.knn = knn->Locate(e.scan);
    out.push_back(std::move(r));
  });
  replay::ReplayOptions replay_options;
  replay_options.record_poses = false;
  replay::Replay(streams, &device, nullptr, "", replay_options);
  return out;
}

bool Hit(const lc::LocalizerMap& map, const std::vector<uint32_t>& nodes, size_t k, const Eigen::Vector2d& truth) {
  for (size_t i = 0; i < std::min(k, nodes.size()); ++i) {
    if ((map.Position(nodes[i]) - truth).norm() <= kHitRadiusM) return true;
  }
  return false;
}

std::vector<uint32_t> Nodes(const std::vector<lc::NodeBelief>& b) {
  std::vector<uint32_t> out;
  for (const auto& x : b) out.push_back(x.node);
  return out;
}

// ---- The main replay of every test path, scored per scan.

struct MainScores {
  std::vector<std::vector<ScanRecord>> records;  // per test path
  std::vector<double> errors, converge_s, errors_a2;
  // The k-NN baseline: on the scans of `errors` (where it gives a position), on every covered
  // test scan, and on every test scan with ground truth.
  std::vector<double> errors_knn, errors_knn_covered, errors_knn_all;
  size_t knn_unplaced = 0;  // scans of `errors` without a fresh reading of a mapped AP
  // By (LocalizerStatus, the mixture's covariance without the floor?).
  std::map<std::pair<lc::LocalizerStatus, bool>, size_t> consistency_scans, consistency_inside;
  size_t scans = 0, covered_scans = 0, never = 0, uncovered_after = 0, uncovered_localised = 0;
  std::map<std::string, std::vector<size_t>> hits;  // method -> per k
  size_t decisions = 0, all_covered = 0;

  double Rate(const char* method, size_t k, size_t total) const {
    return total ? double(hits.at(method)[k]) / double(total) : 0.0;
  }
  double InsideShare(lc::LocalizerStatus status, bool mixture) const {
    const auto n = consistency_scans.find({status, mixture});
    if (n == consistency_scans.end() || n->second == 0) return std::nan("");
    return double(consistency_inside.at({status, mixture})) / double(n->second);
  }
};

// Hits of every covered scan (and of the policy's decisions), whether converged or not.
void ScoreHits(const lc::LocalizerMap& map, const ScanRecord& r, MainScores* s) {
  ++s->all_covered;
  if (!r.a2.empty()) s->errors_a2.push_back((map.Position(r.a2[0]) - r.truth).norm());
  for (size_t k = 0; k < kKs.size(); ++k) {
    s->hits["all_emloc"][k] += Hit(map, Nodes(r.estimate.top_nodes), kKs[k], r.truth);
    s->hits["all_A2"][k] += Hit(map, r.a2, kKs[k], r.truth);
    s->hits["all_A3"][k] += Hit(map, r.a3, kKs[k], r.truth);
  }
  if (r.proposal.empty()) return;
  ++s->decisions;
  for (size_t k = 0; k < kKs.size(); ++k) {
    s->hits["emloc"][k] += Hit(map, Nodes(r.proposal), kKs[k], r.truth);
    s->hits["A2"][k] += Hit(map, r.a2, kKs[k], r.truth);
    s->hits["A3"][k] += Hit(map, r.a3, kKs[k], r.truth);
  }
}

// Whether the scan's ground truth lies inside the 2-sigma ellipse of the position block of
// `covariance` around its estimate; nullopt when that block is not positive definite.
std::optional<bool> InsideTwoSigma(const ScanRecord& r, const Eigen::Matrix3d& covariance) {
  const Eigen::Vector2d d = r.estimate.position_m - r.truth;
  const Eigen::LDLT<Eigen::Matrix2d> ldlt(covariance.topLeftCorner<2, 2>().eval());
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) return std::nullopt;
  const double maha2 = d.dot(ldlt.solve(d));
  if (!std::isfinite(maha2)) return std::nullopt;
  return maha2 <= 4.0;
}

// Error and covariance consistency of a scan after the path's first convergence.
void ScoreConverged(const ScanRecord& r, MainScores* s) {
  if (!r.covered) {
    ++s->uncovered_after;
    s->uncovered_localised += r.estimate.status == lc::LocalizerStatus::kLocalised;
    return;
  }
  s->errors.push_back(r.error_m);
  if (r.knn) {
    s->errors_knn.push_back((*r.knn - r.truth).norm());
  } else {
    ++s->knn_unplaced;
  }
  // Consistency of the covariance: is the truth inside its 2-sigma ellipse? The published one
  // (with the floor) and the particle mixture's.
  for (const bool mixture : {false, true}) {
    const auto inside = InsideTwoSigma(r, mixture ? r.estimate.covariance : r.published_covariance);
    if (!inside) continue;
    s->consistency_scans[{r.estimate.status, mixture}] += 1;
    s->consistency_inside[{r.estimate.status, mixture}] += *inside;
  }
}

MainScores ReplayTestPaths(const FloorModels& models, const lc::OnlineLocalizerOptions& online,
                           const std::vector<PreparedPath>& prepared, std::ostream& err) {
  MainScores s;
  for (const char* m : {"emloc", "A2", "A3", "all_emloc", "all_A2", "all_A3"}) s.hits[m].assign(kKs.size(), 0);
  for (size_t p = 0; p < prepared.size(); ++p) {
    s.records.push_back(Replay(models, online, prepared[p], &models.a2, models.a3 ? &*models.a3 : nullptr, 0, 0, &models.knn));
    for (const Event& e : prepared[p].events) {
      if (e.is_step || !e.truth) continue;
      const auto at = models.knn.Locate(e.scan);
      if (!at) continue;
      s.errors_knn_all.push_back((*at - *e.truth).norm());
      if (e.covered) s.errors_knn_covered.push_back((*at - *e.truth).norm());
    }
    const auto& rs = s.records.back();
    std::optional<int64_t> converged_at;
    for (const ScanRecord& r : rs) {
      if (!r.has_truth) continue;
      ++s.scans;
      s.covered_scans += r.covered;
      if (!converged_at && r.estimate.status == lc::LocalizerStatus::kLocalised) {
        converged_at = r.stamp_ns;
        s.converge_s.push_back(double(r.stamp_ns - rs.front().stamp_ns) / kNsPerS);
      }
      if (r.covered) ScoreHits(models.map, r, &s);
      if (converged_at) ScoreConverged(r, &s);
    }
    if (!converged_at) ++s.never;
    err << "sidechannel: test path " << (p + 1) << "/" << prepared.size() << " " << prepared[p].name << ": "
        << rs.size() << " scans, " << (converged_at ? "converged" : "never converged") << "\n";
  }
  return s;
}

// ---- Kidnapping: first half of path p spliced onto path p+1.

struct KidnapScores {
  std::vector<double> recovery_s, recovery_5m_s;
  size_t splices = 0, not_recovered = 0, judged = 0, judged_within = 0, judged_within_5m = 0;
  size_t judged_a2_within_5m = 0, judged_both_within_5m = 0;
  Json per_splice = Json::array();
};

// The first half of `a`, then all of `b` shifted in time to start half a second later (ILC
// paths are short, ~20-60 s). *splice_ns: the moment of the jump.
PreparedPath Splice(const PreparedPath& a, const PreparedPath& b, int64_t* splice_ns) {
  PreparedPath spliced;
  spliced.name = a.name + "+next";
  const size_t half = a.events.size() / 2;
  spliced.events.assign(a.events.begin(), a.events.begin() + static_cast<long>(half));
  for (const auto& m : a.magnetic) {
    if (m.stamp_ns <= spliced.events.back().stamp_ns) spliced.magnetic.push_back(m);
  }
  *splice_ns = spliced.events.back().stamp_ns + kNsPerS / 2;
  const int64_t shift = *splice_ns - b.events.front().stamp_ns;
  for (Event e : b.events) {
    e.stamp_ns += shift;
    e.scan.stamp_ns += shift;
    for (auto& o : e.scan.observations) o.last_seen_ns += shift;
    e.step.stamp_ns += shift;
    spliced.events.push_back(std::move(e));
  }
  for (auto m : b.magnetic) {
    m.stamp_ns += shift;
    if (m.stamp_ns > spliced.events[half - 1].stamp_ns) spliced.magnetic.push_back(m);
  }
  return spliced;
}

// Recovered at radius R: walking time after the jump to the first of two consecutive scans
// whose error is <= R. The error is EM-LOC's (mixture mean) or, as the reference of what the
// signals allow without memory, A2's (its top-1 node at that scan alone).
std::optional<double> Recovery(const lc::LocalizerMap& map, const std::vector<ScanRecord>& rs, int64_t splice_ns,
                               double radius_m, bool by_a2) {
  auto error = [&](const ScanRecord& r) {
    if (!by_a2) return r.error_m;
    return r.a2.empty() ? std::numeric_limits<double>::infinity() : (map.Position(r.a2.front()) - r.truth).norm();
  };
  const ScanRecord* prev = nullptr;
  for (const auto& r : rs) {
    if (r.stamp_ns < splice_ns || !r.has_truth) continue;
    if (prev && error(*prev) <= radius_m && error(r) <= radius_m) return double(prev->stamp_ns - splice_ns) / kNsPerS;
    prev = &r;
  }
  return std::nullopt;
}

Json NumberOrNull(const std::optional<double>& v) { return Real(v ? *v : std::nan("")); }

// Scores one splice's replay; false when it does not count (the filter had not converged
// before the jump, or the second part stays within 10 m of that place).
bool ScoreSplice(const lc::LocalizerMap& map, const std::vector<ScanRecord>& rs, int64_t splice_ns,
                 const std::string& name, KidnapScores* k) {
  const ScanRecord* before = nullptr;
  for (const auto& r : rs) {
    if (r.stamp_ns < splice_ns && r.has_truth) before = &r;
  }
  if (!before || !(before->error_m <= kHitRadiusM)) return false;
  bool far = false;
  double available_s = 0.0;
  size_t after = 0, covered_after = 0;
  for (const auto& r : rs) {
    if (r.stamp_ns < splice_ns || !r.has_truth) continue;
    far |= (r.truth - before->truth).norm() > 10.0;
    available_s = double(r.stamp_ns - splice_ns) / kNsPerS;
    ++after;
    covered_after += r.covered;
  }
  if (!far) return false;
  const std::optional<double> rec = Recovery(map, rs, splice_ns, kHitRadiusM, false);
  const std::optional<double> rec_5m = Recovery(map, rs, splice_ns, kRecoveredRadiusM, false);
  const std::optional<double> a2_rec_5m = Recovery(map, rs, splice_ns, kRecoveredRadiusM, true);
  ++k->splices;
  if (rec) {
    k->recovery_s.push_back(*rec);
  } else {
    ++k->not_recovered;
  }
  if (rec_5m) k->recovery_5m_s.push_back(*rec_5m);
  // Splices with at least kRecoveryBudgetS of walking after the jump can be judged against it.
  if (available_s >= kRecoveryBudgetS) {
    ++k->judged;
    k->judged_within += rec && *rec <= kRecoveryBudgetS;
    k->judged_within_5m += rec_5m && *rec_5m <= kRecoveryBudgetS;
    if (a2_rec_5m && *a2_rec_5m <= kRecoveryBudgetS) {
      ++k->judged_a2_within_5m;
      k->judged_both_within_5m += rec_5m && *rec_5m <= kRecoveryBudgetS;
    }
  }
  Json j;
  j["path"] = name;
  j["walk_after_s"] = Real(available_s);
  j["covered_share_after"] = Real(after ? double(covered_after) / after : 0.0);
  j["recovery_s"] = NumberOrNull(rec);
  j["recovery_5m_s"] = NumberOrNull(rec_5m);
  j["A2_recovery_5m_s"] = NumberOrNull(a2_rec_5m);
  k->per_splice.push_back(j);
  return true;
}

KidnapScores Kidnapping(const FloorModels& models, const lc::OnlineLocalizerOptions& online,
                        const std::vector<PreparedPath>& prepared, std::ostream& err) {
  KidnapScores k;
  for (size_t p = 0; prepared.size() > 1 && p < prepared.size(); ++p) {
    const PreparedPath& a = prepared[p];
    const PreparedPath& b = prepared[(p + 1) % prepared.size()];
    if (a.events.size() < 10 || b.events.size() < 10) continue;
    int64_t splice_ns = 0;
    const PreparedPath spliced = Splice(a, b, &splice_ns);
    const auto rs = Replay(models, online, spliced, &models.a2, nullptr);
    ScoreSplice(models.map, rs, splice_ns, a.name, &k);
  }
  err << "sidechannel: kidnapping: " << k.splices << " splices, " << k.recovery_s.size() << " recovered\n";
  return k;
}

// ---- WiFi outage: 30 s from 40 % of each long-enough path.

struct OutageScores {
  size_t outages = 0, grew = 0, back = 0;
  std::vector<double> ratio;  // covariance trace at the end / at the beginning
  Json per_path = Json::array();
};

OutageScores WifiOutage(const FloorModels& models, const lc::OnlineLocalizerOptions& online,
                        const std::vector<PreparedPath>& prepared, std::ostream& err) {
  OutageScores o;
  for (const auto& p : prepared) {
    if (p.events.empty()) continue;
    const int64_t t0 = p.events.front().stamp_ns, t1 = p.events.back().stamp_ns;
    if (t1 - t0 < 50 * kNsPerS) continue;
    const int64_t begin = t0 + (t1 - t0) * 2 / 5;
    const int64_t end = begin + 30 * kNsPerS;
    if (t1 - end < 20 * kNsPerS) continue;
    const auto rs = Replay(models, online, p, nullptr, nullptr, begin, end);
    const ScanRecord* at_begin = nullptr;
    const ScanRecord* at_end = nullptr;
    bool back = false;
    for (const auto& r : rs) {
      if (r.stamp_ns < begin) at_begin = &r;
      if (r.stamp_ns < end) at_end = &r;
      if (r.stamp_ns >= end && r.stamp_ns < end + 20 * kNsPerS && r.has_truth && r.error_m < 5.0) back = true;
    }
    if (!at_begin || !at_end || at_begin == at_end) continue;
    ++o.outages;
    const double c0 = at_begin->estimate.covariance.topLeftCorner<2, 2>().trace();
    const double c1 = at_end->estimate.covariance.topLeftCorner<2, 2>().trace();
    o.ratio.push_back(c1 / std::max(c0, 1e-9));
    o.grew += c1 > c0;
    o.back += back;
    // Whether a covariance that did not grow was earned: the error beside the spread.
    Json j;
    j["path"] = p.name;
    j["sigma_begin_m"] = Real(std::sqrt(c0 / 2));
    j["sigma_end_m"] = Real(std::sqrt(c1 / 2));
    j["error_begin_m"] = Real(at_begin->has_truth ? at_begin->error_m : std::nan(""));
    j["error_end_m"] = Real(at_end->has_truth ? at_end->error_m : std::nan(""));
    j["back_under_5m"] = back;
    o.per_path.push_back(j);
  }
  err << "sidechannel: WiFi outage: " << o.outages << " paths\n";
  return o;
}

// ---- Calibration from the mapping walks alone (--calibrate).
//
// K-fold over the floor's mapping walks (fold f: the walks with index % K == f; K is
// --calibrate-folds, or by default one fold per walk: leave-one-walk-out, whose graphs are the
// closest to the map the test paths and a deployment run on). Each fold's walks are replayed
// through the shipped loop (the Replay above) on the models of the other mapping walks (their
// PDR calibration, radio graph and coverage), and the filter's parameters are chosen one after
// the other, each over a fixed grid, by a criterion on those held-out replays. No test path is
// read. The grids and criteria are the same for every floor.

// The policy threshold's target: at its decisions the filter's top-1 proposal is within 3 m at
// least this many times as often as A2's top-1 at the same scans (the instantaneous ranking the
// policy is there to beat; the factor the project's evaluation asks for).
constexpr double kPolicyGainOverA2 = 1.5;
// Every grid value is replayed with these filter seeds and their scans pooled: one seed's
// p75 moves by about as much as neighbouring grid values differ.
const std::vector<uint32_t> kCalibrationSeeds = {1, 2};

enum class Criterion {
  // p75 of |mean - truth| over covered scans after the walk first reports "localised", as the
  // report scores the test paths (lower is better).
  kP75Error,
  // The most policy decisions among the grid values whose decisions' top-1 hit rate is at least
  // kPolicyGainOverA2 times A2's at the same scans; when none is, the highest ratio.
  kPolicyGain,
  kConsistency,  // |share of localised scans with truth inside the 2-sigma ellipse - 0.865| (lower)
};

const char* CriterionName(Criterion c) {
  switch (c) {
    case Criterion::kP75Error: return "p75_error_m";
    case Criterion::kPolicyGain: return "decisions_with_hit1_gain_over_A2";
    case Criterion::kConsistency: return "consistency_gap_to_0.865";
  }
  return "";
}

struct CalibrationStep {
  const char* key;  // a --set key
  std::vector<double> grid;
  Criterion criterion;
};

// In order: the filter's map constraint and likelihood sharpness by error, then the policy
// threshold (as many match attempts as keep the proposals clearly better than A2's), then the
// published covariance floor by consistency (it changes the published covariance only, so it
// comes last).
const std::vector<CalibrationStep>& CalibrationSteps() {
  static const std::vector<CalibrationStep> steps = {
      {"distance_scale_m", {1.0, 1.5, 2.0, 3.0, 4.0}, Criterion::kP75Error},
      {"temper", {0.3, 0.4, 0.5, 0.65, 0.8}, Criterion::kP75Error},
      {"attach_sigma_m", {2.0, 3.0, 4.5, 6.0}, Criterion::kP75Error},
      {"tau_eff", {0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7}, Criterion::kPolicyGain},
      {"coarse_sigma_floor_m", {0.0, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0}, Criterion::kConsistency},
  };
  return steps;
}

struct CalibrationFold {
  std::unique_ptr<FloorModels> models;  // of the other mapping walks
  std::vector<PreparedPath> held_out;
};

struct HeldOutScores {
  std::vector<double> errors;
  size_t decisions = 0, hits = 0, a2_hits = 0, localised = 0, inside = 0;
};

void ScoreHeldOut(const lc::LocalizerMap& map, const std::vector<ScanRecord>& rs, HeldOutScores* s) {
  if (rs.empty()) return;
  bool converged = false;
  for (const ScanRecord& r : rs) {
    converged |= r.estimate.status == lc::LocalizerStatus::kLocalised;
    if (!r.has_truth || !r.covered) continue;
    if (!r.proposal.empty()) {
      ++s->decisions;
      s->hits += Hit(map, Nodes(r.proposal), 1, r.truth);
      s->a2_hits += Hit(map, r.a2, 1, r.truth);
    }
    if (!converged) continue;
    s->errors.push_back(r.error_m);
    if (r.estimate.status != lc::LocalizerStatus::kLocalised) continue;
    const auto inside = InsideTwoSigma(r, r.published_covariance);
    if (!inside) continue;
    ++s->localised;
    s->inside += *inside;
  }
}

// Lower is better.
double Cost(Criterion c, const HeldOutScores& s) {
  constexpr double kInf = std::numeric_limits<double>::infinity();
  switch (c) {
    case Criterion::kP75Error: return s.errors.empty() ? kInf : Quantile(s.errors, 0.75);
    case Criterion::kPolicyGain: {
      if (s.hits >= kPolicyGainOverA2 * double(s.a2_hits) && s.hits > 0) return -double(s.decisions);
      return s.a2_hits ? 1e9 - double(s.hits) / double(s.a2_hits) : kInf;  // after every admissible value
    }
    case Criterion::kConsistency:
      return s.localised ? std::abs(double(s.inside) / double(s.localised) - kCalibratedInside) : kInf;
  }
  return kInf;
}

void ReplayFolds(const std::vector<CalibrationFold>& folds, const lc::OnlineLocalizerOptions& online,
                 HeldOutScores* s) {
  for (const CalibrationFold& f : folds) {
    for (const PreparedPath& p : f.held_out) {
      ScoreHeldOut(f.models->map, Replay(*f.models, online, p, &f.models->a2, nullptr), s);
    }
  }
}

std::string PolicyText(const HeldOutScores& s) {
  return std::to_string(s.decisions) + " decisions, hit@1 " + std::to_string(s.hits) + " vs A2 " +
         std::to_string(s.a2_hits);
}

Json HeldOutJson(const HeldOutScores& s) {
  Json j;
  j["scans"] = s.errors.size();
  j["median_error_m"] = Real(s.errors.empty() ? std::nan("") : Quantile(s.errors, 0.5));
  j["p75_error_m"] = Real(s.errors.empty() ? std::nan("") : Quantile(s.errors, 0.75));
  j["decisions"] = s.decisions;
  j["decision_hits"] = s.hits;
  j["decision_A2_hits"] = s.a2_hits;
  j["localised_scans"] = s.localised;
  j["consistency_localised"] = Real(s.localised ? double(s.inside) / double(s.localised) : std::nan(""));
  return j;
}

// Fits the keys of CalibrationSteps() that --set does not give, into *setup; returns the
// report's "calibration" object.
Json Calibrate(const SidechannelEvalOptions& o, const FloorTraces& traces, FilterSetup* setup, std::ostream& err) {
  const auto start = std::chrono::steady_clock::now();
  std::vector<Setting> given;
  std::string error;
  ParseSettings(o.settings, &given, &error);  // already checked by ResolveSetup
  // 0: leave-one-walk-out.
  const size_t k = o.calibrate_folds == 0 ? traces.map.size() : std::min(o.calibrate_folds, traces.map.size());
  std::vector<CalibrationFold> folds;
  for (size_t f = 0; f < k; ++f) {
    FloorTraces fold;
    fold.protocol = traces.protocol;
    for (size_t i = 0; i < traces.map.size(); ++i) (i % k == f ? fold.test : fold.map).push_back(traces.map[i]);
    if (fold.test.empty() || fold.map.empty()) continue;
    err << "sidechannel: calibration fold " << (f + 1) << "/" << k << ": " << fold.test.size()
        << " held-out mapping walks on the other " << fold.map.size() << "\n";
    CalibrationFold c;
    c.models = std::make_unique<FloorModels>(fold, *setup, err, /*with_a3=*/false);
    for (const auto& t : fold.test) {
      c.held_out.push_back(Prepare(t, c.models->pdr, c.models->coverage, setup->online.use_magnetic));
    }
    folds.push_back(std::move(c));
  }
  if (folds.empty()) throw std::runtime_error("--calibrate needs at least 2 mapping paths");
  Json steps = Json::array();
  Json fitted = Json::object();
  for (const CalibrationStep& step : CalibrationSteps()) {
    Json j;
    j["key"] = step.key;
    j["criterion"] = CriterionName(step.criterion);
    if (std::any_of(given.begin(), given.end(), [&](const Setting& s) { return s.key == step.key; })) {
      j["given_by_set"] = true;
      steps.push_back(j);
      continue;
    }
    Json grid = Json::array(), costs = Json::array(), details = Json::array();
    double best_cost = std::numeric_limits<double>::infinity();
    std::optional<double> best;
    for (const double v : step.grid) {
      FilterSetup trial = *setup;
      if (!ApplySetting(Setting{step.key, "", v}, &trial, &error)) throw std::logic_error(error);
      HeldOutScores scores;
      for (const uint32_t seed : kCalibrationSeeds) {
        trial.online.filter.seed = seed;
        ReplayFolds(folds, trial.online, &scores);
      }
      const double cost = Cost(step.criterion, scores);
      details.push_back(HeldOutJson(scores));
      grid.push_back(Real(v));
      costs.push_back(Real(cost));
      err << "sidechannel: calibration " << step.key << " " << v << ": " << CriterionName(step.criterion) << " "
          << (step.criterion == Criterion::kPolicyGain ? PolicyText(scores) : std::to_string(cost)) << "\n";
      if (cost < best_cost) best_cost = cost, best = v;
    }
    j["grid"] = grid;
    j["cost"] = costs;  // lower is better (kPolicyGain: minus the decisions when admissible)
    j["held_out"] = details;
    if (best) {
      if (!ApplySetting(Setting{step.key, "", *best}, setup, &error)) throw std::logic_error(error);
      j["chosen"] = Real(*best);
      fitted[step.key] = Real(*best);
      err << "sidechannel: calibration chose " << step.key << " = " << *best << "\n";
    }
    steps.push_back(j);
  }
  Json out;
  out["method"] = (o.calibrate_folds == 0 ? std::string("leave-one-walk-out")
                                          : std::to_string(k) + "-fold (walk index % " + std::to_string(k) + ")") +
                  " over the mapping walks; each fold replayed on the other walks' models; no test path read";
  out["folds"] = folds.size();
  out["policy_gain_over_A2"] = Real(kPolicyGainOverA2);
  out["seeds"] = kCalibrationSeeds;
  out["steps"] = steps;
  out["fitted"] = fitted;
  out["runtime_s"] = Real(core::MsSince(start) * 1e-3, 3);
  return out;
}

// ---- Report.

double MaxOrNan(const std::vector<double>& v) {
  return v.empty() ? std::nan("") : *std::max_element(v.begin(), v.end());
}

Json ConsistencyJson(const MainScores& s, double sigma_floor_m) {
  using lc::LocalizerStatus;
  Json j;
  j["sigma_floor_m"] = Real(sigma_floor_m);
  j["localised"] = Real(s.InsideShare(LocalizerStatus::kLocalised, false));
  j["coarse"] = Real(s.InsideShare(LocalizerStatus::kCoarse, false));
  j["mixture_localised"] = Real(s.InsideShare(LocalizerStatus::kLocalised, true));
  j["mixture_coarse"] = Real(s.InsideShare(LocalizerStatus::kCoarse, true));
  const auto scans = [&](LocalizerStatus status) {
    const auto it = s.consistency_scans.find({status, false});
    return it == s.consistency_scans.end() ? size_t{0} : it->second;
  };
  j["scans_localised"] = scans(LocalizerStatus::kLocalised);
  j["scans_coarse"] = scans(LocalizerStatus::kCoarse);
  j["calibrated"] = Real(kCalibratedInside);
  return j;
}

// {"emloc": {"1": rate, "5": ..., "10": ...}, "A2": ..., "A3": ...} over `total` scans.
Json HitsJson(const MainScores& s, const std::vector<std::pair<const char*, const char*>>& methods, size_t total) {
  Json j;
  for (const auto& [name, method] : methods) {
    Json by_k;
    for (size_t k = 0; k < kKs.size(); ++k) by_k[std::to_string(kKs[k])] = Real(s.Rate(method, k, total));
    j[name] = by_k;
  }
  return j;
}

Json KidnapJson(const KidnapScores& k) {
  Json j;
  j["splices"] = k.splices;
  j["recovered"] = k.recovery_s.size();
  j["median_recovery_s"] = Real(Quantile(k.recovery_s, 0.5));
  j["max_recovery_s"] = Real(MaxOrNan(k.recovery_s));
  j["not_recovered"] = k.not_recovered;
  j["median_recovery_5m_s"] = Real(Quantile(k.recovery_5m_s, 0.5));
  j["max_recovery_5m_s"] = Real(MaxOrNan(k.recovery_5m_s));
  j["recovered_5m"] = k.recovery_5m_s.size();
  j["judged_splices"] = k.judged;
  j["judged_recovered_within_20s"] = k.judged_within;
  j["judged_recovered_5m_within_20s"] = k.judged_within_5m;
  j["judged_A2_recovered_5m_within_20s"] = k.judged_a2_within_5m;
  j["judged_both_recovered_5m_within_20s"] = k.judged_both_within_5m;
  j["per_splice"] = k.per_splice;
  return j;
}

Json OutageJson(const OutageScores& o) {
  Json j;
  j["paths"] = o.outages;
  j["covariance_grew"] = o.grew;
  j["median_covariance_ratio"] = Real(Quantile(o.ratio, 0.5));
  j["error_under_5m_within_20s"] = o.back;
  j["per_path"] = o.per_path;
  return j;
}

struct Results {
  MainScores main;
  KidnapScores kidnapping;
  OutageScores outage;
  Json calibration;  // null without --calibrate
};

// Static WiFi k-NN (sidechannel/wifi_knn.h: Euclidean RSSI over the mapping walks' APs, missing =
// -100 dBm, readings older than 3 s dropped, mean of the 5 nearest mapping-walk scans).
Json KnnJson(const MainScores& s) {
  auto scored = [](const std::vector<double>& e) {
    Json j;
    j["median_error_m"] = Real(e.empty() ? std::nan("") : Quantile(e, 0.5));
    j["p75_error_m"] = Real(e.empty() ? std::nan("") : Quantile(e, 0.75));
    j["scans"] = e.size();
    return j;
  };
  const sc::WifiKnnOptions o;
  Json j = scored(s.errors_knn);  // the scans EM-LOC's median / p75 are counted on
  j["unplaced_scans"] = s.knn_unplaced;
  j["k"] = o.k;
  j["missing_dbm"] = Real(o.missing_dbm);
  j["max_staleness_s"] = Real(o.max_staleness_ns * 1e-9);
  j["covered_scans"] = scored(s.errors_knn_covered);
  j["all_scans"] = scored(s.errors_knn_all);
  return j;
}

Json Report(const SidechannelEvalOptions& o, const FilterSetup& setup, const FloorTraces& traces,
            const FloorModels& models, const Results& r) {
  const MainScores& s = r.main;
  const odometry::PdrOptions& pdr = models.pdr;
  Json j;
  j["data"] = "real (ILC)";
  j["floor"] = o.floor.generic_string();
  j["map_paths"] = traces.map.size();
  j["nodes"] = models.graph.nodes.size();
  j["paths"] = traces.test.size();
  j["particles"] = setup.online.filter.num_particles;
  j["settings"] = SettingsJson(o.settings);
  Json pdr_json;
  pdr_json["alpha_m_per_hz"] = Real(pdr.step_length.alpha_m_per_hz);
  pdr_json["b_m"] = Real(pdr.step_length.b_m);
  pdr_json["map_from_north_deg"] = Real(pdr.map_from_north_rad * 180 / M_PI);
  j["pdr"] = pdr_json;
  j["scans"] = s.scans;
  j["covered_scans"] = s.covered_scans;
  j["coverage"] = Real(s.scans ? double(s.covered_scans) / s.scans : 0.0);
  j["median_error_m"] = Real(Quantile(s.errors, 0.5));
  j["p75_error_m"] = Real(Quantile(s.errors, 0.75));
  j["errors_counted"] = s.errors.size();
  j["a2_top1_median_error_m"] = Real(Quantile(s.errors_a2, 0.5));
  j["baseline_knn"] = KnnJson(s);
  j["converge_s"] = Real(Quantile(s.converge_s, 0.5));
  j["paths_never_converged"] = s.never;
  j["uncovered_localised"] = Real(s.uncovered_after ? double(s.uncovered_localised) / s.uncovered_after : 0.0);
  j["uncovered_scans_after_convergence"] = s.uncovered_after;
  j["covariance_consistency"] = ConsistencyJson(s, setup.online.coarse_sigma_floor_m);
  j["decisions"] = s.decisions;
  j["decision_share"] = Real(s.all_covered ? double(s.decisions) / double(s.all_covered) : 0.0);
  j["proposal_hit"] = HitsJson(s, {{"emloc", "emloc"}, {"A2", "A2"}, {"A3", "A3"}}, s.decisions);
  j["covered_scans_all"] = s.all_covered;
  j["hit_all_scans"] = HitsJson(s, {{"emloc", "all_emloc"}, {"A2", "all_A2"}, {"A3", "all_A3"}}, s.all_covered);
  j["kidnapping"] = KidnapJson(r.kidnapping);
  j["wifi_outage"] = OutageJson(r.outage);
  if (!r.calibration.is_null()) j["calibration"] = r.calibration;
  return j;
}

// ---- Plots (OpenCV drawing): the error CDFs and one path over the floor image.

bool PlotCdf(const fs::path& file, const std::vector<std::pair<std::string, std::vector<double>>>& curves,
             std::string* error) {
  std::vector<PlotSeries> series;
  for (size_t c = 0; c < curves.size(); ++c) series.push_back(CdfSeries(curves[c].first, curves[c].second, PlotColor(c)));
  PlotOptions options;
  options.title = "localisation error CDF (covered scans after first convergence)";
  options.x_label = "error (m)";
  options.y_label = "fraction of scans";
  options.x_min = 0, options.x_max = 20, options.y_min = 0, options.y_max = 1;
  return WritePlotPng(file, options, series, error);
}

// The floor's size in metres from floor_info.json ({"map_info": {"width": W, "height": H}});
// zeros when it is missing or unreadable.
std::pair<double, double> FloorSizeM(const fs::path& floor_dir) {
  std::ifstream in(floor_dir / "floor_info.json");
  const Json info = Json::parse(in, nullptr, /*allow_exceptions=*/false);
  if (!info.is_object()) return {0.0, 0.0};
  const Json& size = info.contains("map_info") ? info["map_info"] : info;
  auto number = [&](const char* key) {
    return size.is_object() && size.contains(key) && size[key].is_number() ? size[key].get<double>() : 0.0;
  };
  return {number("width"), number("height")};
}

bool PlotPath(const fs::path& file, const fs::path& floor_dir, const lc::LocalizerMap& map,
              const std::vector<ScanRecord>& scans, const std::string& name, std::string* error) {
  cv::Mat img = cv::imread((floor_dir / "floor_image.png").string(), cv::IMREAD_COLOR);
  auto [width_m, height_m] = FloorSizeM(floor_dir);
  if (img.empty() || !(width_m > 0) || !(height_m > 0)) {
    // No floor image: a white canvas over the nodes' bounding box.
    width_m = height_m = 1.0;
    for (uint32_t i = 0; i < map.NumNodes(); ++i) {
      width_m = std::max(width_m, map.Position(i).x() + 5);
      height_m = std::max(height_m, map.Position(i).y() + 5);
    }
    img = cv::Mat(600, static_cast<int>(600 * width_m / height_m), CV_8UC3, cv::Scalar(255, 255, 255));
  }
  // Floor metres: x right, y up (ILC), image rows downwards.
  auto px = [&](const Eigen::Vector2d& p) {
    return cv::Point(static_cast<int>(p.x() / width_m * img.cols), static_cast<int>(img.rows - p.y() / height_m * img.rows));
  };
  for (uint32_t i = 0; i < map.NumNodes(); ++i) cv::circle(img, px(map.Position(i)), 1, cv::Scalar(180, 180, 180), -1);
  std::vector<cv::Point> gt, est;
  for (const auto& r : scans) {
    if (!r.has_truth) continue;
    gt.push_back(px(r.truth));
    est.push_back(px(r.estimate.position_m));
    cv::line(img, gt.back(), est.back(), cv::Scalar(160, 160, 255), 1);
  }
  if (gt.size() > 1) cv::polylines(img, gt, false, cv::Scalar(0, 150, 0), 2);
  if (est.size() > 1) cv::polylines(img, est, false, cv::Scalar(0, 0, 220), 2);
  cv::putText(img, name + ": green ground truth, red EM-LOC estimate", cv::Point(10, 20), cv::FONT_HERSHEY_SIMPLEX,
              0.45, cv::Scalar(0, 0, 0));
  std::vector<uchar> png;
  if (!cv::imencode(".png", img, png)) {
    if (error) *error = "plot " + file.string() + ": PNG encoding failed";
    return false;
  }
  return core::WriteFileAtomically(file, std::string(png.begin(), png.end()), error);
}

// A plot that cannot be written is a warning: the report is already written.
void WritePlots(const SidechannelEvalOptions& o, const FloorModels& models, const std::vector<PreparedPath>& prepared,
                const MainScores& s, std::ostream& err) {
  std::error_code ec;
  fs::create_directories(o.plots, ec);
  std::string error;
  if (!PlotCdf(o.plots / "error_cdf.png", {{"EM-LOC (mean)", s.errors}, {"A2 top-1", s.errors_a2}}, &error)) {
    err << "sidechannel: warning: " << error << "\n";
  }
  size_t best = 0;  // the path with the most scans
  for (size_t p = 0; p < s.records.size(); ++p) {
    if (s.records[p].size() > s.records[best].size()) best = p;
  }
  if (!s.records.empty() &&
      !PlotPath(o.plots / "path.png", o.floor, models.map, s.records[best], prepared[best].name, &error)) {
    err << "sidechannel: warning: " << error << "\n";
  }
}

}  // namespace

bool SidechannelEvalOptions::Check(std::string* error) const {
  if (particles < 1) {
    *error = "--particles must be >= 1";
    return false;
  }
  FilterSetup setup;
  return ResolveSetup(*this, &setup, error);
}

void BindSidechannelEvalOptions(CLI::App& app, SidechannelEvalOptions& o) {
  BindFloorAndJson(app, &o.floor, &o.json);
  app.add_option("--plots", o.plots, "write error_cdf.png and path.png (one path's estimate vs ground truth) here")
      ->type_name("DIR");
  BindPathLimits(app, &o.max_test_paths, &o.max_map_paths);
  app.add_option("--particles", o.particles, "particles of the filter")
      ->check(tools::kPositive)
      ->type_name("N")
      ->capture_default_str();
  app.add_option("--seed", o.seed, "the filter's random seed")
      ->check(tools::kPositive)
      ->type_name("N")
      ->capture_default_str();
  app.add_option("--set", o.settings, "override a filter or baseline parameter (keys below); repeatable")
      ->check(kKeyValue)
      ->type_name("KEY=VALUE")
      ->take_all()
      ->allow_extra_args(false);  // one key=value per --set
  app.add_option("--calibrate-folds", o.calibrate_folds,
                 "--calibrate: folds of the mapping walks (walk index % N); 0: leave one walk out")
      ->check(CLI::NonNegativeNumber)
      ->type_name("N")
      ->capture_default_str();
  app.add_flag("--calibrate", o.calibrate,
               "fit tau_eff, temper, distance_scale_m, attach_sigma_m and coarse_sigma_floor_m on the mapping walks "
               "alone (--calibrate-folds) and run the test paths with them; --set keys are kept as given");
  app.footer(
      "Replays the floor's test paths (sorted path files, index % 4 == 3) through PDR and the EM-LOC particle "
      "filter on the radio-only graph of its mapping paths, and scores A2 (product ranking) and A3 (SVM) at "
      "the same instants. Accuracy over covered positions (within 3 m of a mapping walk); also a kidnapping "
      "(spliced paths) and a 30 s WiFi outage. See eval_sidechannel.h for every definition.\n"
      "--set keys: temper, wifi_scale, magnetic_scale, distance_scale_m, attach_sigma_m, init_yaw_sigma_rad, "
      "tau_eff, proposal_separation_m, collapse_gap, inject_fraction, recovery_smoothing, inject_top_nodes, "
      "resample_fraction, jitter_scale, localised_sigma_m, svm_cell_m, svm_c, svm_gamma, no_magnetic (0/1), "
      "max_scan_wait_s (online loop: longest wait of a scan for the walk to pass it), coarse_sigma_floor_m "
      "(published covariance floor without a fix)");
}

int RunSidechannelEval(const SidechannelEvalOptions& options, std::ostream& /*out: nothing printed*/,
                       std::ostream& err) {
  const auto start = std::chrono::steady_clock::now();
  FilterSetup setup;
  std::string error;
  if (!ResolveSetup(options, &setup, &error)) throw tools::UsageError(error);
  const FloorTraces traces = ReadFloor(options, err);
  Results r;
  if (options.calibrate) r.calibration = Calibrate(options, traces, &setup, err);
  const FloorModels models(traces, setup, err);

  std::vector<PreparedPath> prepared;
  for (const auto& t : traces.test) prepared.push_back(Prepare(t, models.pdr, models.coverage, setup.online.use_magnetic));
  r.main = ReplayTestPaths(models, setup.online, prepared, err);
  r.kidnapping = Kidnapping(models, setup.online, prepared, err);
  r.outage = WifiOutage(models, setup.online, prepared, err);

  Json report = Report(options, setup, traces, models, r);
  const double runtime_s = core::MsSince(start) * 1e-3;
  report["runtime_s"] = Real(runtime_s, 3);
  if (!tools::WriteJsonFile(options.json, report, &error)) throw std::runtime_error(error);
  if (!options.plots.empty()) WritePlots(options, models, prepared, r.main, err);
  const MainScores& s = r.main;
  err << "sidechannel: median " << Quantile(s.errors, 0.5) << " m, p75 " << Quantile(s.errors, 0.75)
      << " m, hit@1 emloc " << s.Rate("emloc", 0, s.decisions) << " A2 " << s.Rate("A2", 0, s.decisions) << " A3 "
      << s.Rate("A3", 0, s.decisions) << "; k-NN baseline median "
      << (s.errors_knn.empty() ? std::nan("") : Quantile(s.errors_knn, 0.5)) << " m, p75 "
      << (s.errors_knn.empty() ? std::nan("") : Quantile(s.errors_knn, 0.75)) << " m\n";
  err << "sidechannel: " << options.floor.string() << " took " << runtime_s << " s\n";
  return 0;
}

}  // namespace emloc::eval
