// emloc_eval sidechannel: replays every test path of an ILC floor through PDR + the EM-LOC
// particle filter (components/localizer) on the radio-only graph of the floor's mapping paths,
// under the fixed protocol (components/sidechannel/floor_protocol.h), and scores the baselines
// A2 (product ranking at the instant) and A3 (SVM over WiFi features) on the same inputs.
// Real data (ILC).
//
// Per test path: PDR with the step length (alpha, b) and heading offset calibrated on the MAP
// paths (as `emloc_eval pdr` does); the magnetic query segment is resampled over PDR distance
// (no ground truth); each WiFi scan is one SideChannelObservation (the scan alone + the segment
// walked before it). The filter starts at the first scan, from that scan's tempered likelihood
// over the nodes (initialisation from a prior), yaw around the PDR heading.
// Scores (at each WiFi scan, after its update):
//  - median_error_m / p75_error_m: |mixture mean - ground truth| over covered scans, after the
//    filter first reports "localised" on that path; converge_s: median time from the path's
//    first scan to that moment (paths that never converge are counted in paths_never_converged).
//  - uncovered_localised: share of uncovered scans (after convergence) reported "localised".
//  - covariance_consistency: over covered scans after convergence, by the filter's status, the
//    share whose ground truth lies inside the 2-sigma ellipse of the published position covariance
//    (OnlineLocalizer::PositionCovariance: the mixture + sigma_floor_m^2, no fixes here), and of
//    the mixture's alone (mixture_*); Mahalanobis^2 <= 4, which a calibrated Gaussian meets at
//    1 - e^-2 = 0.865 ("calibrated").
//  - proposal_hit.emloc.k: fraction of policy decisions (covered scans whose update N_eff, before
//    resampling, exceeds tau_eff N: Localizer::ShouldPropose) where one of the k proposed nodes
//    lies within 3 m of ground truth; A2 and A3 at the same instants (proposal_hit), and A2 / A3
//    / EM-LOC over every covered scan (hit_all_scans). decision_share: decisions / covered scans
//    (the policy's match attempts per scan).
//  - kidnapping: each test path's first half spliced onto the whole next test path (another
//    part of the floor); recovery_s = walking time after the splice until the error is
//    <= 3 m at two consecutive scans (recovery_5m_s: <= 5 m, the filter's normal accuracy);
//    only splices whose filter had converged before the splice and whose second part goes
//    > 10 m away. judged_*: the splices with >= 20 s of walking after the jump (a shorter one
//    cannot show a 20 s recovery), and how many of them recovered within 20 s; per_splice lists
//    each splice's walk after the jump, the share of its scans after the jump that are covered,
//    and its recovery times (null: not recovered). Reference of what the signals allow without
//    a filter's memory: A2_recovery_5m_s, the same criterion on A2's top-1 node at each scan
//    alone; judged_A2_recovered_5m_within_20s counts the judged splices where it holds within
//    20 s, judged_both_recovered_5m_within_20s those where EM-LOC's 5 m recovery holds as well.
//  - wifi_outage: WiFi dropped for 30 s from 40 % of each path long enough (>= 30 s + 20 s after);
//    covariance growth over the outage and the error within 20 s after WiFi returns; per_path:
//    the RMS position sigma (sqrt of half the 2x2 trace) and the error at the last scan before
//    the outage and at the last scan inside it.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "tools/eval/eval_cli.h"
#include "tools/eval/eval_plot.h"
#include "tools/eval/eval_util.h"
#include "components/localizer/localizer.h"
#include "components/localizer/online_localizer.h"
#include "components/localizer/product_ranking.h"
#include "components/localizer/svm_ranking.h"
#include "components/odometry/heading.h"
#include "components/odometry/pdr.h"
#include "components/odometry/step_length.h"
#include "components/sensing/ilc_reader.h"
#include "components/sidechannel/floor_protocol.h"
#include "components/sidechannel/magnetic.h"
#include "components/sidechannel/radio_graph.h"

namespace emloc::eval {

namespace fs = std::filesystem;
namespace sc = emloc::sidechannel;
namespace lc = emloc::localizer;

namespace {

constexpr double kHitRadiusM = 3.0;
// Kidnapping: also "back to the filter's normal accuracy" (the p75 bound of 5 m), and the
// walking-time budget a recovery is judged against.
constexpr double kRecoveredRadiusM = 5.0;
constexpr double kRecoveryBudgetS = 20.0;
constexpr double kMinSegmentM = 2.0;
constexpr int64_t kNsPerS = 1'000'000'000;
const std::vector<size_t> kKs = {1, 5, 10};
// A3's RBF width: the best of gamma 0.05 / 0.5 (/ 2) on site1/F3 (top-1 0.122 / 0.154), so the
// baseline gets its best setting.
constexpr double kSvmGamma = 0.5;

constexpr const char* kUsage =
    "usage: emloc_eval sidechannel --floor DIR --json OUT [--plots DIR] [--max-test-paths N]\n"
    "                              [--max-map-paths N] [--particles N] [--seed N] [--set key=value]...\n"
    "  Replays the floor's test paths (sorted path files, index % 4 == 3) through PDR and the\n"
    "  EM-LOC particle filter on the radio-only graph of its mapping paths, and scores A2 (product\n"
    "  ranking) and A3 (SVM) at the same instants. Accuracy over covered positions (within 3 m of a\n"
    "  mapping walk); also a kidnapping (spliced paths) and a 30 s WiFi outage. See the header of\n"
    "  eval_sidechannel.cc for every definition.\n"
    "  --plots DIR   writes error_cdf.png and path.png (one path's estimate vs ground truth)\n"
    "  --set keys: temper, wifi_scale, magnetic_scale, distance_scale_m, attach_sigma_m,\n"
    "    init_yaw_sigma_rad, tau_eff, proposal_separation_m, collapse_gap, inject_fraction,\n"
    "    recovery_smoothing, inject_top_nodes, resample_fraction,\n"
    "    jitter_scale, localised_sigma_m, svm_cell_m, svm_c, svm_gamma, no_magnetic (0/1),\n"
    "    max_scan_wait_s (online loop: longest wait of a scan for the walk to pass it),\n"
    "    coarse_sigma_floor_m (published covariance floor without a fix)\n";

int UsageError(std::ostream& err, const std::string& what) { return eval::UsageError(err, "sidechannel", what); }

// One test path ready for replay: PDR steps, WiFi scans (with ground truth) and magnetometer
// samples, fed in stamp order to lc::OnlineLocalizer, which assembles the observations (the same
// class the live localizer component runs).
struct Event {
  int64_t stamp_ns = 0;
  bool is_step = false;
  odometry::MotionIncrement increment;  // steps (PDR map heading in increment.heading_map_rad)
  core::WifiScan scan;                // scans
  std::optional<Eigen::Vector2d> truth;  // scans
  bool covered = false;
};

struct PreparedPath {
  std::string name;
  std::vector<Event> events;                     // steps and scans, time order
  std::vector<core::MagneticSample> magnetic;  // time order
};

PreparedPath Prepare(const core::SensorTrace& trace, const odometry::PdrOptions& pdr, const sc::Coverage& coverage,
                     bool use_magnetic) {
  PreparedPath out;
  out.name = trace.name;
  for (const auto& s : odometry::RunPdr(trace, pdr)) {
    Event e;
    e.stamp_ns = s.increment.stamp_ns;
    e.is_step = true;
    e.increment = s.increment;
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
  bool wifi_dropped = false;
};

// Replays a path through a fresh OnlineLocalizer. Scans in [drop_begin, drop_end) lose their WiFi.
std::vector<ScanRecord> Replay(const lc::LocalizerMap& map, const lc::OnlineLocalizerOptions& options,
                               const PreparedPath& path, const lc::ProductRanking* a2, const lc::SvmRanking* a3,
                               int64_t drop_begin = 0, int64_t drop_end = 0) {
  lc::OnlineLocalizer online(map, options);
  std::map<int64_t, const Event*> scan_at;
  for (const Event& e : path.events) {
    if (!e.is_step) scan_at.emplace(e.stamp_ns, &e);
  }
  std::vector<ScanRecord> out;
  online.SetObservationHook([&](const lc::SideChannelObservation& obs, const lc::Localizer& filter) {
    const Event& e = *scan_at.at(obs.stamp_ns);
    ScanRecord r;
    r.stamp_ns = obs.stamp_ns;
    r.wifi_dropped = obs.stamp_ns >= drop_begin && obs.stamp_ns < drop_end;
    r.has_truth = e.truth.has_value();
    r.covered = e.covered;
    r.estimate = filter.Estimate(kKs.back());
    r.published_covariance = online.PositionCovariance(r.estimate, obs.stamp_ns);
    if (r.has_truth) {
      r.truth = *e.truth;
      r.error_m = (r.estimate.position_m - r.truth).norm();
    }
    r.proposal = filter.Propose(kKs.back());
    if (a2) r.a2 = a2->Rank(obs, kKs.back());
    if (a3) r.a3 = a3->Rank(obs, kKs.back());
    out.push_back(std::move(r));
  });
  // Stamp order; at equal stamps magnetometer, then steps, then scans.
  size_t m = 0;
  std::string why;
  for (const Event& e : path.events) {
    while (m < path.magnetic.size() && path.magnetic[m].stamp_ns <= e.stamp_ns) online.AddMagnetic(path.magnetic[m++], &why);
    if (e.is_step) {
      online.AddMotion(e.increment, &why);
    } else if (e.stamp_ns >= drop_begin && e.stamp_ns < drop_end) {
      online.AddScanWithoutWifi(e.stamp_ns, &why);
    } else {
      online.AddWifiScan(e.scan, &why);
    }
  }
  while (m < path.magnetic.size()) online.AddMagnetic(path.magnetic[m++], &why);
  online.Flush();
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

// Plots (OpenCV drawing): the error CDFs and one path over the floor image.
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

bool PlotPath(const fs::path& file, const fs::path& floor_dir, const lc::LocalizerMap& map,
              const std::vector<ScanRecord>& scans, const std::string& name, std::string* error) {
  cv::Mat img = cv::imread((floor_dir / "floor_image.png").string(), cv::IMREAD_COLOR);
  double width_m = 0, height_m = 0;
  {
    std::ifstream in(floor_dir / "floor_info.json");
    std::stringstream ss;
    ss << in.rdbuf();
    const std::string s = ss.str();
    auto number_after = [&](const std::string& key) {
      const size_t p = s.find("\"" + key + "\"");
      return p == std::string::npos ? 0.0 : std::strtod(s.c_str() + s.find(':', p) + 1, nullptr);
    };
    width_m = number_after("width");
    height_m = number_after("height");
  }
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
  return WriteFileAtomically(file, std::string(png.begin(), png.end()), error);
}

}  // namespace

int RunSidechannelEval(const EvalArgs& args, std::ostream& out, std::ostream& err) {
  fs::path floor_dir, json_path, plots_dir;
  size_t max_test = 0, max_map = 0, particles = 2000, seed = 1;
  std::vector<std::pair<std::string, std::string>> overrides;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    std::string v;
    auto value = [&]() { return NextValue(args, &i, &v); };
    if (a == "-h" || a == "--help") {
      out << kUsage;
      return 0;
    } else if (a == "--floor") {
      if (!value()) return UsageError(err, "--floor needs a directory");
      floor_dir = v;
    } else if (a == "--json") {
      if (!value()) return UsageError(err, "--json needs a file");
      json_path = v;
    } else if (a == "--plots") {
      if (!value()) return UsageError(err, "--plots needs a directory");
      plots_dir = v;
    } else if (a == "--max-test-paths" || a == "--max-map-paths" || a == "--particles" || a == "--seed") {
      long n = 0;
      if (!value() || !ParseCount(v, 1, std::numeric_limits<long>::max(), &n)) return UsageError(err, a + " needs a positive integer");
      (a == "--max-test-paths" ? max_test : a == "--max-map-paths" ? max_map : a == "--particles" ? particles : seed) = static_cast<size_t>(n);
    } else if (a == "--set") {
      if (!value() || v.find('=') == std::string::npos) return UsageError(err, "--set needs key=value");
      overrides.emplace_back(v.substr(0, v.find('=')), v.substr(v.find('=') + 1));
    } else {
      return UsageError(err, "unknown option '" + a + "'");
    }
  }
  if (floor_dir.empty()) return UsageError(err, "--floor is required");
  if (json_path.empty()) return UsageError(err, "--json is required");

  lc::LocalizerOptions options;
  options.num_particles = static_cast<int>(particles);
  options.seed = static_cast<uint32_t>(seed);
  lc::SvmRankingOptions svm_options;
  svm_options.gamma = kSvmGamma;
  bool use_magnetic = true;
  double max_scan_wait_s = lc::OnlineLocalizerOptions{}.max_scan_wait_s;
  double coarse_sigma_floor_m = lc::OnlineLocalizerOptions{}.coarse_sigma_floor_m;
  for (const auto& [key, text] : overrides) {
    char* end = nullptr;
    const double x = std::strtod(text.c_str(), &end);
    if (end == text.c_str() || *end != '\0' || !std::isfinite(x)) return UsageError(err, "--set " + key + ": not a number");
    if (key == "temper") options.temper = x;
    else if (key == "wifi_scale") options.wifi_scale = x;
    else if (key == "magnetic_scale") options.magnetic_scale = x;
    else if (key == "distance_scale_m") options.distance_scale_m = x;
    else if (key == "attach_sigma_m") options.attach_sigma_m = x;
    else if (key == "init_yaw_sigma_rad") options.init_yaw_sigma_rad = x;
    else if (key == "tau_eff") options.tau_eff = x;
    else if (key == "proposal_separation_m") options.proposal_separation_m = x;
    else if (key == "collapse_gap") options.recovery.collapse_gap = x;
    else if (key == "inject_fraction") options.recovery.inject_fraction = x;
    else if (key == "recovery_smoothing") options.recovery.smoothing = x;
    else if (key == "inject_top_nodes") options.recovery.inject_top_nodes = static_cast<int>(x);
    else if (key == "resample_fraction") options.resample_fraction = x;
    else if (key == "jitter_scale") options.jitter_scale = x;
    else if (key == "localised_sigma_m") options.localised_sigma_m = x;
    else if (key == "coarse_sigma_floor_m") coarse_sigma_floor_m = x;
    else if (key == "svm_cell_m") svm_options.cell_size_m = x;
    else if (key == "svm_c") svm_options.c = x;
    else if (key == "svm_gamma") svm_options.gamma = x;
    else if (key == "no_magnetic") use_magnetic = x == 0.0;
    else if (key == "max_scan_wait_s") max_scan_wait_s = x;
    else return UsageError(err, "--set: unknown key '" + key + "'");
  }
  std::string error;
  if (!options.Check(&error)) return UsageError(err, "--set: " + error);
  if (!svm_options.Check(&error)) return UsageError(err, "--set: " + error);

  const sc::FloorProtocolOptions protocol;
  auto split = sc::SplitFloor(floor_dir, protocol, &error);
  if (!split) {
    err << "emloc_eval: error: sidechannel: " << error << "\n";
    return 1;
  }
  if (max_map && split->map_paths.size() > max_map) split->map_paths.resize(max_map);
  if (max_test && split->test_paths.size() > max_test) split->test_paths.resize(max_test);
  if (split->test_paths.empty()) {
    err << "emloc_eval: error: sidechannel: the floor has no test path (needs at least 4 path files)\n";
    return 1;
  }
  auto read = [&](const std::vector<fs::path>& paths, const char* what, std::vector<core::SensorTrace>* traces) {
    for (size_t i = 0; i < paths.size(); ++i) {
      core::SensorTrace t;
      if (!sensing::ReadIlcPathFile(paths[i], &t, &error)) return false;
      t.name = paths[i].filename().string();
      traces->push_back(std::move(t));
      if ((i + 1) % 20 == 0 || i + 1 == paths.size()) err << "sidechannel: read " << (i + 1) << "/" << paths.size() << " " << what << " paths\n";
    }
    return true;
  };
  std::vector<core::SensorTrace> map_traces, test_traces;
  if (!read(split->map_paths, "map", &map_traces) || !read(split->test_paths, "test", &test_traces)) {
    err << "emloc_eval: error: sidechannel: " << error << "\n";
    return 1;
  }

  // PDR calibration on the map paths (step length, then heading offset), as emloc_eval pdr.
  const odometry::PdrCalibration calibration = odometry::CalibratePdr(map_traces, odometry::PdrOptions{}, kMinSegmentM);
  const odometry::PdrOptions pdr = calibration.options;
  if (!calibration.step_length_calibrated) err << "sidechannel: step-length calibration failed; default model kept\n";
  err << "sidechannel: PDR alpha " << pdr.step_length.alpha_m_per_hz << " m/Hz, b " << pdr.step_length.b_m
      << " m, map_from_north " << pdr.map_from_north_rad * 180.0 / M_PI << " deg\n";

  // Map: radio graph, filter map, A2, A3 (trained on the map paths' scans at ground truth).
  const sc::RadioGraphOptions graph_options;
  const sc::RadioGraph graph = sc::BuildRadioGraph(map_traces, graph_options);
  if (graph.nodes.empty()) {
    err << "emloc_eval: error: sidechannel: the map paths give no node (no waypoints?)\n";
    return 1;
  }
  const lc::LocalizerMap map = lc::LocalizerMap::FromRadioGraph(graph);
  lc::ProductRankingOptions a2_options;
  a2_options.wifi_scale = options.wifi_scale;
  a2_options.magnetic_scale = options.magnetic_scale;
  a2_options.magnetic_band = options.magnetic_band;
  a2_options.wifi = options.wifi;
  const lc::ProductRanking a2(map, a2_options);
  std::vector<lc::SvmTrainingSample> training;
  for (const auto& t : map_traces) {
    for (const auto& scan : t.wifi) {
      const auto truth = sc::InterpolateGroundTruth(t.waypoints, scan.stamp_ns);
      if (!truth) continue;
      training.push_back({sc::BuildWifiFingerprint(t.wifi, scan.stamp_ns, scan.stamp_ns, graph_options.wifi), *truth});
    }
  }
  err << "sidechannel: graph " << graph.nodes.size() << " nodes; training A3 on " << training.size() << " scans\n";
  const lc::SvmRanking a3(map, training, svm_options);
  err << "sidechannel: A3 has " << a3.NumCells() << " cells\n";

  std::vector<std::vector<core::Waypoint>> walks;
  for (const auto& t : map_traces) walks.push_back(t.waypoints);
  const sc::Coverage coverage(walks, protocol.coverage_radius_m);

  // Main replay.
  std::vector<PreparedPath> prepared;
  lc::OnlineLocalizerOptions online_options;
  online_options.filter = options;
  online_options.wifi = graph_options.wifi;
  online_options.magnetic = graph_options.magnetic;
  online_options.use_magnetic = use_magnetic;
  online_options.coarse_sigma_floor_m = coarse_sigma_floor_m;
  online_options.max_scan_wait_s = max_scan_wait_s;
  if (!online_options.Check(&error)) return UsageError(err, "--set: " + error);
  for (const auto& t : test_traces) prepared.push_back(Prepare(t, pdr, coverage, use_magnetic));
  std::vector<double> errors, converge_s, errors_a2;
  // By (LocalizerStatus, the mixture's covariance without the floor?).
  std::map<std::pair<lc::LocalizerStatus, bool>, size_t> consistency_scans, consistency_inside;
  size_t scans = 0, covered_scans = 0, never = 0, uncovered_after = 0, uncovered_localised = 0;
  std::map<std::string, std::vector<size_t>> hits;  // method -> per k
  size_t decisions = 0, all_covered = 0;
  for (const char* m : {"emloc", "A2", "A3", "all_emloc", "all_A2", "all_A3"}) hits[m].assign(kKs.size(), 0);
  std::vector<std::vector<ScanRecord>> records;
  for (size_t p = 0; p < prepared.size(); ++p) {
    records.push_back(Replay(map, online_options, prepared[p], &a2, &a3));
    const auto& rs = records.back();
    std::optional<int64_t> converged_at;
    for (const ScanRecord& r : rs) {
      if (!r.has_truth) continue;
      ++scans;
      covered_scans += r.covered;
      if (!converged_at && r.estimate.status == lc::LocalizerStatus::kLocalised) {
        converged_at = r.stamp_ns;
        converge_s.push_back(double(r.stamp_ns - rs.front().stamp_ns) / kNsPerS);
      }
      if (r.covered) {
        ++all_covered;
        if (!r.a2.empty()) errors_a2.push_back((map.Position(r.a2[0]) - r.truth).norm());
        for (size_t k = 0; k < kKs.size(); ++k) {
          hits["all_emloc"][k] += Hit(map, Nodes(r.estimate.top_nodes), kKs[k], r.truth);
          hits["all_A2"][k] += Hit(map, r.a2, kKs[k], r.truth);
          hits["all_A3"][k] += Hit(map, r.a3, kKs[k], r.truth);
        }
        if (!r.proposal.empty()) {
          ++decisions;
          for (size_t k = 0; k < kKs.size(); ++k) {
            hits["emloc"][k] += Hit(map, Nodes(r.proposal), kKs[k], r.truth);
            hits["A2"][k] += Hit(map, r.a2, kKs[k], r.truth);
            hits["A3"][k] += Hit(map, r.a3, kKs[k], r.truth);
          }
        }
      }
      if (!converged_at) continue;
      if (r.covered) {
        errors.push_back(r.error_m);
        // Consistency of the covariance: is the truth inside its 2-sigma ellipse? The published
        // one (with the floor) and the particle mixture's.
        const Eigen::Vector2d d = r.estimate.position_m - r.truth;
        for (const bool mixture : {false, true}) {
          const Eigen::Matrix2d c = (mixture ? r.estimate.covariance : r.published_covariance).topLeftCorner<2, 2>();
          const Eigen::LDLT<Eigen::Matrix2d> ldlt(c);
          const double maha2 = ldlt.info() == Eigen::Success && ldlt.isPositive() ? d.dot(ldlt.solve(d)) : std::nan("");
          if (!std::isfinite(maha2)) continue;
          consistency_scans[{r.estimate.status, mixture}] += 1;
          consistency_inside[{r.estimate.status, mixture}] += maha2 <= 4.0;
        }
      } else {
        ++uncovered_after;
        uncovered_localised += r.estimate.status == lc::LocalizerStatus::kLocalised;
      }
    }
    if (!converged_at) ++never;
    err << "sidechannel: test path " << (p + 1) << "/" << prepared.size() << " " << prepared[p].name << ": " << rs.size()
        << " scans, " << (converged_at ? "converged" : "never converged") << "\n";
  }

  // Kidnapping: first half of path p spliced onto path p+1.
  std::vector<double> recovery_s, recovery_5m_s;
  size_t splices = 0, not_recovered = 0, judged = 0, judged_within = 0, judged_within_5m = 0;
  size_t judged_a2_within_5m = 0, judged_both_within_5m = 0;
  std::vector<std::string> splice_lines;
  for (size_t p = 0; prepared.size() > 1 && p < prepared.size(); ++p) {
    const auto& a = prepared[p].events;
    const auto& b = prepared[(p + 1) % prepared.size()].events;
    if (a.size() < 10 || b.size() < 10) continue;
    PreparedPath spliced;
    spliced.name = prepared[p].name + "+next";
    spliced.events.assign(a.begin(), a.begin() + static_cast<long>(a.size() / 2));
    for (const auto& m : prepared[p].magnetic) {
      if (m.stamp_ns <= spliced.events.back().stamp_ns) spliced.magnetic.push_back(m);
    }
    const int64_t splice_ns = spliced.events.back().stamp_ns + kNsPerS / 2;
    const size_t b0 = 0;  // all of the next path: ILC paths are short (~20-60 s)
    const int64_t shift = splice_ns - b[b0].stamp_ns;
    for (size_t i = b0; i < b.size(); ++i) {
      Event e = b[i];
      e.stamp_ns += shift;
      e.scan.stamp_ns += shift;
      for (auto& o : e.scan.observations) o.last_seen_ns += shift;
      e.increment.stamp_ns += shift;
      e.increment.prev_stamp_ns += shift;
      spliced.events.push_back(std::move(e));
    }
    for (auto m : prepared[(p + 1) % prepared.size()].magnetic) {
      m.stamp_ns += shift;
      if (m.stamp_ns > spliced.events[a.size() / 2 - 1].stamp_ns) spliced.magnetic.push_back(m);
    }
    const auto rs = Replay(map, online_options, spliced, &a2, nullptr);
    // Only splices whose filter was converged (error <= 3 m) at the last scan before, and whose
    // second part goes more than 10 m from that place (a real kidnapping).
    const ScanRecord* before = nullptr;
    for (const auto& r : rs) {
      if (r.stamp_ns < splice_ns && r.has_truth) before = &r;
    }
    if (!before || !(before->error_m <= kHitRadiusM)) continue;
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
    if (!far) continue;
    // Recovered at radius R: walking time after the jump to the first of two consecutive scans
    // whose error is <= R. The error is EM-LOC's (mixture mean) or, as the reference of what the
    // signals allow without memory, A2's (its top-1 node at that scan alone).
    auto recovered = [&](double radius_m, bool by_a2) -> std::optional<double> {
      const ScanRecord* prev = nullptr;
      auto error = [&](const ScanRecord& r) {
        if (!by_a2) return r.error_m;
        return r.a2.empty() ? std::numeric_limits<double>::infinity() : (map.Position(r.a2.front()) - r.truth).norm();
      };
      for (const auto& r : rs) {
        if (r.stamp_ns < splice_ns || !r.has_truth) continue;
        if (prev && error(*prev) <= radius_m && error(r) <= radius_m) return double(prev->stamp_ns - splice_ns) / kNsPerS;
        prev = &r;
      }
      return std::nullopt;
    };
    const std::optional<double> rec = recovered(kHitRadiusM, false), rec_5m = recovered(kRecoveredRadiusM, false);
    const std::optional<double> a2_rec_5m = recovered(kRecoveredRadiusM, true);
    ++splices;
    if (rec) {
      recovery_s.push_back(*rec);
    } else {
      ++not_recovered;
    }
    if (rec_5m) recovery_5m_s.push_back(*rec_5m);
    // Splices with at least kRecoveryBudgetS of walking after the jump can be judged against it.
    if (available_s >= kRecoveryBudgetS) {
      ++judged;
      judged_within += rec && *rec <= kRecoveryBudgetS;
      judged_within_5m += rec_5m && *rec_5m <= kRecoveryBudgetS;
      if (a2_rec_5m && *a2_rec_5m <= kRecoveryBudgetS) {
        ++judged_a2_within_5m;
        judged_both_within_5m += rec_5m && *rec_5m <= kRecoveryBudgetS;
      }
    }
    splice_lines.push_back("{\"path\": \"" + prepared[p].name + "\", \"walk_after_s\": " + JsonNumber(available_s) +
                           ", \"covered_share_after\": " + JsonNumber(after ? double(covered_after) / after : 0.0) +
                           ", \"recovery_s\": " + JsonNumber(rec ? *rec : std::nan("")) +
                           ", \"recovery_5m_s\": " + JsonNumber(rec_5m ? *rec_5m : std::nan("")) +
                           ", \"A2_recovery_5m_s\": " + JsonNumber(a2_rec_5m ? *a2_rec_5m : std::nan("")) + "}");
  }
  err << "sidechannel: kidnapping: " << splices << " splices, " << recovery_s.size() << " recovered\n";

  // WiFi outage: 30 s from 40 % of each long-enough path.
  size_t outages = 0, outage_grew = 0, outage_back = 0;
  std::vector<double> outage_ratio;
  std::vector<std::string> outage_lines;
  for (const auto& p : prepared) {
    if (p.events.empty()) continue;
    const int64_t t0 = p.events.front().stamp_ns, t1 = p.events.back().stamp_ns;
    if (t1 - t0 < 50 * kNsPerS) continue;
    const int64_t begin = t0 + (t1 - t0) * 2 / 5;
    const int64_t end = begin + 30 * kNsPerS;
    if (t1 - end < 20 * kNsPerS) continue;
    const auto rs = Replay(map, online_options, p, nullptr, nullptr, begin, end);
    const ScanRecord* at_begin = nullptr;
    const ScanRecord* at_end = nullptr;
    bool back = false;
    for (const auto& r : rs) {
      if (r.stamp_ns < begin) at_begin = &r;
      if (r.stamp_ns < end) at_end = &r;
      if (r.stamp_ns >= end && r.stamp_ns < end + 20 * kNsPerS && r.has_truth && r.error_m < 5.0) back = true;
    }
    if (!at_begin || !at_end || at_begin == at_end) continue;
    ++outages;
    const double c0 = at_begin->estimate.covariance.topLeftCorner<2, 2>().trace();
    const double c1 = at_end->estimate.covariance.topLeftCorner<2, 2>().trace();
    outage_ratio.push_back(c1 / std::max(c0, 1e-9));
    outage_grew += c1 > c0;
    outage_back += back;
    // Whether a covariance that did not grow was earned: the error beside the spread.
    outage_lines.push_back("{\"path\": " + JsonString(p.name) + ", \"sigma_begin_m\": " + JsonNumber(std::sqrt(c0 / 2)) +
                           ", \"sigma_end_m\": " + JsonNumber(std::sqrt(c1 / 2)) +
                           ", \"error_begin_m\": " + JsonNumber(at_begin->has_truth ? at_begin->error_m : std::nan("")) +
                           ", \"error_end_m\": " + JsonNumber(at_end->has_truth ? at_end->error_m : std::nan("")) +
                           ", \"back_under_5m\": " + (back ? "true" : "false") + "}");
  }
  err << "sidechannel: WiFi outage: " << outages << " paths\n";

  // JSON.
  auto rate = [&](const char* m, size_t k, size_t total) { return total ? double(hits[m][k]) / double(total) : 0.0; };
  std::ostringstream j;
  j << "{\n  \"data\": \"real (ILC)\",\n  \"floor\": " << JsonString(floor_dir.generic_string()) << ",\n";
  j << "  \"map_paths\": " << map_traces.size() << ",\n  \"nodes\": " << graph.nodes.size() << ",\n";
  j << "  \"paths\": " << prepared.size() << ",\n  \"particles\": " << options.num_particles << ",\n";
  j << "  \"settings\": {";
  for (size_t i = 0; i < overrides.size(); ++i) j << (i ? ", " : "") << JsonString(overrides[i].first) << ": " << JsonString(overrides[i].second);
  j << "},\n";
  j << "  \"pdr\": {\"alpha_m_per_hz\": " << JsonNumber(pdr.step_length.alpha_m_per_hz) << ", \"b_m\": "
    << JsonNumber(pdr.step_length.b_m) << ", \"map_from_north_deg\": " << JsonNumber(pdr.map_from_north_rad * 180 / M_PI) << "},\n";
  j << "  \"scans\": " << scans << ",\n  \"covered_scans\": " << covered_scans << ",\n";
  j << "  \"coverage\": " << JsonNumber(scans ? double(covered_scans) / scans : 0.0) << ",\n";
  j << "  \"median_error_m\": " << JsonNumber(Quantile(errors, 0.5)) << ",\n";
  j << "  \"p75_error_m\": " << JsonNumber(Quantile(errors, 0.75)) << ",\n";
  j << "  \"errors_counted\": " << errors.size() << ",\n";
  j << "  \"a2_top1_median_error_m\": " << JsonNumber(Quantile(errors_a2, 0.5)) << ",\n";
  j << "  \"converge_s\": " << JsonNumber(Quantile(converge_s, 0.5)) << ",\n";
  j << "  \"paths_never_converged\": " << never << ",\n";
  j << "  \"uncovered_localised\": " << JsonNumber(uncovered_after ? double(uncovered_localised) / uncovered_after : 0.0) << ",\n";
  j << "  \"uncovered_scans_after_convergence\": " << uncovered_after << ",\n";
  auto inside_share = [&](lc::LocalizerStatus st, bool mixture) {
    const size_t n = consistency_scans[{st, mixture}];
    return n ? double(consistency_inside[{st, mixture}]) / double(n) : std::nan("");
  };
  j << "  \"covariance_consistency\": {\"sigma_floor_m\": " << JsonNumber(coarse_sigma_floor_m)
    << ", \"localised\": " << JsonNumber(inside_share(lc::LocalizerStatus::kLocalised, false))
    << ", \"coarse\": " << JsonNumber(inside_share(lc::LocalizerStatus::kCoarse, false))
    << ", \"mixture_localised\": " << JsonNumber(inside_share(lc::LocalizerStatus::kLocalised, true))
    << ", \"mixture_coarse\": " << JsonNumber(inside_share(lc::LocalizerStatus::kCoarse, true))
    << ", \"scans_localised\": " << consistency_scans[{lc::LocalizerStatus::kLocalised, false}]
    << ", \"scans_coarse\": " << consistency_scans[{lc::LocalizerStatus::kCoarse, false}]
    << ", \"calibrated\": " << JsonNumber(1.0 - std::exp(-2.0)) << "},\n";
  j << "  \"decisions\": " << decisions << ",\n";
  j << "  \"decision_share\": " << JsonNumber(all_covered ? double(decisions) / double(all_covered) : 0.0) << ",\n";
  auto write_hits = [&](const char* key, const std::vector<std::pair<const char*, const char*>>& methods, size_t total) {
    j << "  \"" << key << "\": {";
    for (size_t m = 0; m < methods.size(); ++m) {
      j << (m ? ", " : "") << "\"" << methods[m].first << "\": {";
      for (size_t k = 0; k < kKs.size(); ++k) j << (k ? ", " : "") << "\"" << kKs[k] << "\": " << JsonNumber(rate(methods[m].second, k, total));
      j << "}";
    }
    j << "},\n";
  };
  write_hits("proposal_hit", {{"emloc", "emloc"}, {"A2", "A2"}, {"A3", "A3"}}, decisions);
  j << "  \"covered_scans_all\": " << all_covered << ",\n";
  write_hits("hit_all_scans", {{"emloc", "all_emloc"}, {"A2", "all_A2"}, {"A3", "all_A3"}}, all_covered);
  j << "  \"kidnapping\": {\"splices\": " << splices << ", \"recovered\": " << recovery_s.size()
    << ", \"median_recovery_s\": " << JsonNumber(Quantile(recovery_s, 0.5))
    << ", \"max_recovery_s\": " << JsonNumber(recovery_s.empty() ? std::nan("") : *std::max_element(recovery_s.begin(), recovery_s.end()))
    << ", \"not_recovered\": " << not_recovered
    << ", \"median_recovery_5m_s\": " << JsonNumber(Quantile(recovery_5m_s, 0.5))
    << ", \"max_recovery_5m_s\": " << JsonNumber(recovery_5m_s.empty() ? std::nan("") : *std::max_element(recovery_5m_s.begin(), recovery_5m_s.end()))
    << ", \"recovered_5m\": " << recovery_5m_s.size()
    << ", \"judged_splices\": " << judged << ", \"judged_recovered_within_20s\": " << judged_within
    << ", \"judged_recovered_5m_within_20s\": " << judged_within_5m
    << ", \"judged_A2_recovered_5m_within_20s\": " << judged_a2_within_5m
    << ", \"judged_both_recovered_5m_within_20s\": " << judged_both_within_5m << ",\n    \"per_splice\": [";
  for (size_t i = 0; i < splice_lines.size(); ++i) j << (i ? ",\n      " : "\n      ") << splice_lines[i];
  j << "]},\n";
  j << "  \"wifi_outage\": {\"paths\": " << outages << ", \"covariance_grew\": " << outage_grew
    << ", \"median_covariance_ratio\": " << JsonNumber(Quantile(outage_ratio, 0.5))
    << ", \"error_under_5m_within_20s\": " << outage_back << ",\n    \"per_path\": [";
  for (size_t i = 0; i < outage_lines.size(); ++i) j << (i ? ",\n      " : "\n      ") << outage_lines[i];
  j << "]}\n}\n";
  if (!WriteFileAtomically(json_path, j.str(), &error)) {
    err << "emloc_eval: error: sidechannel: " << error << "\n";
    return 1;
  }
  if (!plots_dir.empty()) {
    std::error_code ec;
    fs::create_directories(plots_dir, ec);
    std::string plot_error;
    if (!PlotCdf(plots_dir / "error_cdf.png", {{"EM-LOC (mean)", errors}, {"A2 top-1", errors_a2}}, &plot_error)) {
      err << "sidechannel: warning: " << plot_error << "\n";
    }
    size_t best = 0;
    for (size_t p = 0; p < records.size(); ++p) {
      if (records[p].size() > records[best].size()) best = p;
    }
    if (!records.empty() &&
        !PlotPath(plots_dir / "path.png", floor_dir, map, records[best], prepared[best].name, &plot_error)) {
      err << "sidechannel: warning: " << plot_error << "\n";
    }
  }
  err << "sidechannel: median " << Quantile(errors, 0.5) << " m, p75 " << Quantile(errors, 0.75) << " m, hit@1 emloc "
      << rate("emloc", 0, decisions) << " A2 " << rate("A2", 0, decisions) << " A3 " << rate("A3", 0, decisions) << "\n";
  return 0;
}

}  // namespace emloc::eval
