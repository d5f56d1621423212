#include "tools/eval/eval_session.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <complex>
#include <map>
#include <random>
#include <stdexcept>
#include <vector>

#include "emloc/core/format.h"
#include "emloc/core/horizontal_frame.h"
#include "emloc/core/map_io.h"
#include "emloc/core/statistics.h"
#include "emloc/localizer/device_localizer.h"
#include "emloc/mapping/session_build.h"
#include "emloc/odometry/pdr.h"
#include "emloc/replay/replay.h"
#include "emloc/server/match_service.h"
#include "emloc/simulation/simulate.h"
#include "tools/common/cli.h"
#include "tools/common/json.h"

namespace emloc::eval {

namespace {

using Point = std::complex<double>;  // floor (x, y)
using tools::Json;
using tools::Real;

// A 2D similarity (or rigid transform when scale is fixed to 1): target = s e^{i theta} p + t,
// as a complex a = s e^{i theta}.
struct Similarity2d {
  Point a{1.0, 0.0};
  Point t{0.0, 0.0};
  Point operator()(Point p) const { return a * p + t; }
};

// Least squares (Umeyama in 2D) on the pairs flagged in `use`; rigid keeps |a| = 1.
Similarity2d Fit(const std::vector<Point>& source, const std::vector<Point>& target, const std::vector<bool>& use,
                 bool rigid) {
  Point ms{0, 0}, mt{0, 0};
  double n = 0;
  for (size_t i = 0; i < source.size(); ++i) {
    if (!use[i]) continue;
    ms += source[i];
    mt += target[i];
    n += 1;
  }
  ms /= n;
  mt /= n;
  Point cross{0, 0};
  double var = 0.0;
  for (size_t i = 0; i < source.size(); ++i) {
    if (!use[i]) continue;
    cross += (target[i] - mt) * std::conj(source[i] - ms);
    var += std::norm(source[i] - ms);
  }
  Similarity2d f;
  f.a = rigid ? cross / std::abs(cross) : cross / var;
  f.t = mt - f.a * ms;
  return f;
}

struct RobustFit {
  Similarity2d transform;
  std::vector<bool> inliers;
  size_t num_inliers = 0;
  double bound_m = 0.0;
  double rms_inliers_m = 0.0;
};

// RANSAC over pairs (every pair when few, else 2000 seeded samples), an inlier within `bound`,
// then least squares on the inliers until they are stable.
RobustFit FitRobust(const std::vector<Point>& source, const std::vector<Point>& target, double bound, bool rigid) {
  const size_t n = source.size();
  std::mt19937 rng(1);
  std::uniform_int_distribution<size_t> pick(0, n - 1);
  size_t best = 0;
  std::vector<bool> best_inliers(n, false);
  const auto count = [&](const Similarity2d& f, std::vector<bool>* in) {
    size_t k = 0;
    for (size_t i = 0; i < n; ++i) {
      (*in)[i] = std::abs(f(source[i]) - target[i]) <= bound;
      k += (*in)[i];
    }
    return k;
  };
  std::vector<std::pair<size_t, size_t>> pairs;
  if (n * (n - 1) / 2 <= 2000) {
    for (size_t i = 0; i < n; ++i) {
      for (size_t j = i + 1; j < n; ++j) pairs.emplace_back(i, j);
    }
  } else {
    while (pairs.size() < 2000) {
      const size_t i = pick(rng), j = pick(rng);
      if (i != j) pairs.emplace_back(i, j);
    }
  }
  for (const auto& [a, b] : pairs) {
    if (std::abs(source[a] - source[b]) < 1e-9) continue;
    std::vector<bool> pair(n, false);
    pair[a] = pair[b] = true;
    const Similarity2d f = Fit(source, target, pair, rigid);
    std::vector<bool> in(n);
    const size_t k = count(f, &in);
    if (k > best) {
      best = k;
      best_inliers = in;
    }
  }
  RobustFit r;
  r.bound_m = bound;
  r.inliers = best_inliers;
  for (int iteration = 0; iteration < 10 && best >= 2; ++iteration) {
    r.transform = Fit(source, target, r.inliers, rigid);
    std::vector<bool> in(n);
    const size_t k = count(r.transform, &in);
    if (in == r.inliers || k < 2) break;
    r.inliers = in;
  }
  double sum = 0.0;
  for (size_t i = 0; i < n; ++i) {
    if (!r.inliers[i]) continue;
    ++r.num_inliers;
    sum += std::norm(r.transform(source[i]) - target[i]);
  }
  r.rms_inliers_m = r.num_inliers ? std::sqrt(sum / static_cast<double>(r.num_inliers)) : NAN;
  return r;
}

// The ground truth at `stamp`, linearly between the waypoints around it; nullopt outside them.
std::optional<Point> TruthAt(const std::vector<core::Waypoint>& gt, int64_t stamp) {
  if (gt.empty() || stamp < gt.front().stamp_ns || stamp > gt.back().stamp_ns) return std::nullopt;
  const auto it = std::lower_bound(gt.begin(), gt.end(), stamp,
                                   [](const core::Waypoint& w, int64_t s) { return w.stamp_ns < s; });
  if (it->stamp_ns == stamp || it == gt.begin()) return Point(it->position_m.x(), it->position_m.y());
  const core::Waypoint& b = *it;
  const core::Waypoint& a = *(it - 1);
  const double u = static_cast<double>(stamp - a.stamp_ns) / static_cast<double>(b.stamp_ns - a.stamp_ns);
  const Eigen::Vector2d p = a.position_m + u * (b.position_m - a.position_m);
  return Point(p.x(), p.y());
}

Json FitJson(const RobustFit& f, size_t pairs) {
  Json j;
  j["method"] = "RANSAC over pairs, least squares on the inliers (2D, floor plane)";
  j["pairs"] = pairs;
  j["inliers"] = f.num_inliers;
  j["inlier_bound_m"] = Real(f.bound_m);
  j["rms_inliers_m"] = Real(f.rms_inliers_m);
  return j;
}

// The map with its node fingerprints' WiFi and magnetic parts replaced by those `session`
// gives with the build's code (the map's trace that holds the session's stamped frames).
core::Map WithSessionFingerprints(const core::Map& map, const mapping::SessionInput& session,
                                  const mapping::SessionFrames& frames, const mapping::SessionFingerprintOptions& options,
                                  mapping::SessionFingerprintSummary* summary) {
  core::Map m = map;
  for (core::Fingerprint& f : m.fingerprints) {
    if (f.owner != core::FingerprintOwner::kNode) continue;
    f.wifi.clear();
    f.magnetic = {};
    f.source = core::FingerprintSource::kUnknown;
  }
  mapping::SessionInput input = session;
  for (const core::Trace& t : m.traces) {
    if (!frames.nodes.empty() && t.trace_id == frames.nodes.front().trace_id) input.folder = t.name;
  }
  std::string error;
  if (!mapping::AttachSessionFingerprints(&m, {input}, options, summary, &error)) {
    throw std::runtime_error("measured fingerprints: " + error);
  }
  return m;
}

struct LocalizationScore {
  size_t poses = 0, scored = 0, localised = 0;
  size_t requests = 0, successes = 0, fixes = 0;
  std::vector<double> errors, localised_errors;  // metres, of the scored poses
  double loop_s = 0.0;
};

// `streams` through the shipped loop on `map` (in memory, metres), the demo robot's settings;
// every pose in the truth's floor frame by `truth_from_floor` against `gt`.
LocalizationScore Localize(const core::Map& map, const core::HorizontalFrame& frame, const replay::DeviceStreams& streams,
                           const std::vector<core::Waypoint>& gt, const Similarity2d& truth_from_floor, uint32_t seed) {
  namespace lc = localizer;
  std::string error;
  const std::optional<lc::DeviceMap> device_map = lc::MakeCameraMap(map, 1.0, {}, "session_eval", &error);
  if (!device_map) throw std::runtime_error("localize: " + error);
  lc::DeviceLocalizerOptions options;  // launch_configs/demo.yaml robot1_localizer
  options.propose_k = 5;
  options.min_inliers = 8;
  options.online.fix_valid_s = 3.0;
  options.online.filter.seed = seed;
  lc::DeviceLocalizer device(*device_map, options);
  server::MatchServiceOptions service_options;  // the pose_matcher's, 4096 features
  service_options.map_id = device_map->map_id;
  service_options.features.max_num_features = 4096;
  server::MatchService service(map, service_options);
  std::vector<std::pair<int64_t, lc::DeviceStatus>> statuses;
  const auto t0 = std::chrono::steady_clock::now();
  const replay::ReplayLog log = replay::Replay(streams, &device, &service, device_map->map_id, replay::ReplayOptions{},
                                               [&statuses](const lc::DeviceLocalizer& d) {
                                                 const lc::DeviceStatusReport r = d.Status();
                                                 statuses.emplace_back(r.stamp_ns, r.status);
                                               });
  LocalizationScore score;
  score.loop_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::stable_sort(statuses.begin(), statuses.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  score.requests = log.requests.size();
  for (const replay::ReplayLog::Answer& a : log.answers) {
    score.successes += a.answer.success;
    score.fixes += a.outcome == lc::DeviceLocalizer::MatchOutcome::kApplied;
  }
  for (const lc::DevicePose& pose : log.poses) {
    ++score.poses;
    const auto after = std::upper_bound(statuses.begin(), statuses.end(), pose.stamp_ns,
                                        [](int64_t stamp, const auto& s) { return stamp < s.first; });
    const bool localised = after != statuses.begin() && (after - 1)->second == lc::DeviceStatus::kLocalized;
    score.localised += localised;
    const auto truth = TruthAt(gt, pose.stamp_ns);
    if (!truth || !pose.position.allFinite()) continue;
    const Eigen::Vector2d floor = frame.ToFloor(pose.position);
    const double e = std::abs(truth_from_floor(Point(floor.x(), floor.y())) - *truth);
    ++score.scored;
    score.errors.push_back(e);
    if (localised) score.localised_errors.push_back(e);
  }
  return score;
}

Json ScoreJson(const LocalizationScore& s) {
  Json j;
  j["poses"] = s.poses;
  j["scored"] = s.scored;
  j["localised_share"] = Real(s.poses ? static_cast<double>(s.localised) / static_cast<double>(s.poses) : NAN);
  j["median_error_m"] = Real(core::Median(s.errors));
  j["p75_error_m"] = Real(core::Quantile(s.errors, 0.75));
  j["median_localised_error_m"] = Real(core::Median(s.localised_errors));
  j["requests"] = s.requests;
  j["successes"] = s.successes;
  j["fixes_applied"] = s.fixes;
  j["loop_s"] = Real(s.loop_s);
  return j;
}

std::string ScoreLine(const std::string& name, const LocalizationScore& s) {
  return "    " + name + ": " + std::to_string(s.poses) + " poses, localised " +
         core::Num(s.poses ? 100.0 * static_cast<double>(s.localised) / static_cast<double>(s.poses) : NAN) +
         " %, median error " + core::Num(core::Median(s.errors)) + " m (p75 " + core::Num(core::Quantile(s.errors, 0.75)) +
         " m, localised " + core::Num(core::Median(s.localised_errors)) + " m), " + std::to_string(s.fixes) + " fixes of " +
         std::to_string(s.requests) + " requests\n";
}

}  // namespace

bool SessionEvalOptions::Check(std::string* error) const {
  if (map.empty() || session.empty()) {
    *error = "--map and --session are required";
    return false;
  }
  if (!localize.empty() && world_seed < 0) {
    *error = "--localize needs --world-seed (the simulator's seed of the sessions, for the simulated fingerprints)";
    return false;
  }
  return true;
}

void BindSessionEvalOptions(CLI::App& app, SessionEvalOptions& o) {
  app.add_option("--map", o.map, "a map built with emloc_map build --session")->required()->type_name("MAP");
  app.add_option("--session", o.session, "the recorded session it was built from")->required()->type_name("DIR");
  app.add_option("--json", o.json, "write the report here too")->type_name("FILE");
  app.add_flag("--refit-scale", o.refit_scale,
               "fit the scale again from this session (odometry, else PDR steps) on the map's frames: the "
               "scale a build from another recording of the same walk would get");
  app.add_option("--localize", o.localize,
                 "another recorded session of the same place: localise it through the shipped loop on the map with "
                 "--session's measured fingerprints and on the same map with SIMULATED ones, side by side")
      ->type_name("DIR");
  app.add_option("--world-seed", o.world_seed, "with --localize: the simulator's world seed (sensor_sim's seed)")
      ->check(tools::kNonNegative);
  app.add_option("--seed", o.filter_seed, "with --localize: the particle filter's seed")->capture_default_str();
  app.footer(
      "Scores a session-built map against the session's ground truth (GT records): the scale (a robust "
      "2D similarity of the frames' floor positions to the truth at their stamps: its scale is the map's "
      "scale error) and the placement of the measured fingerprints (the scans placed on the frames by "
      "the build's code, against the truth at their stamps after a robust 2D rigid fit that keeps the "
      "map's scale). With a session recorded from sensor_sim the truth is SIMULATED (the simulator's "
      "trajectory, at its assumed metres per unit).");
}

int RunSessionEval(const SessionEvalOptions& options, std::ostream& out, std::ostream& err) {
  std::string error;
  const std::optional<core::Map> map = core::ReadMap(options.map, &error);
  if (!map) throw std::runtime_error(error);
  mapping::SessionInput session;
  if (!mapping::LoadSession(options.session, &session, &error)) throw std::runtime_error(error);
  const std::vector<core::Waypoint>& gt = session.trace.waypoints;
  if (gt.size() < 2) throw std::runtime_error(options.session.string() + ": no ground truth (GT records) to score against");

  // The session's frames in the map: nodes whose image has an IMAGE record.
  const mapping::SessionFrames of = mapping::FramesOfSession(*map, session, core::kInvalidId);
  const std::vector<core::Node>& nodes = of.nodes;
  const std::vector<mapping::NodeStamp>& frames = of.stamps;
  core::HorizontalFrame frame;
  if (nodes.size() < 3 || !core::EstimateHorizontalFrame(nodes, 1.0, &frame, &error)) {
    throw std::runtime_error("fewer than 3 of the session's frames are in the map" + (error.empty() ? "" : ": " + error));
  }
  std::vector<Point> source, target;
  for (size_t i = 0; i < nodes.size(); ++i) {
    const auto truth = TruthAt(gt, frames[i].stamp_ns);
    if (!truth) continue;
    const Eigen::Vector2d p = frame.CameraPosition(nodes[i].world_from_camera);
    source.emplace_back(p.x(), p.y());
    target.push_back(*truth);
  }
  if (source.size() < 3) throw std::runtime_error("fewer than 3 frames within the ground truth's time span");
  double extent = 0.0;
  for (size_t i = 0; i < target.size(); ++i) {
    for (size_t j = i + 1; j < target.size(); ++j) extent = std::max(extent, std::abs(target[i] - target[j]));
  }
  const double bound = 0.02 * extent;
  const RobustFit similarity = FitRobust(source, target, bound, false);
  const RobustFit rigid = FitRobust(source, target, bound, true);
  const double scale = std::abs(similarity.transform.a);

  Json report;
  report["map"] = options.map.string();
  report["session"] = options.session.string();
  report["map_units"] = map->metadata.units;
  report["map_scale_source"] = core::ScaleSourceName(map->metadata.scale_source);
  report["map_scale_factor"] = Real(map->metadata.scale_factor);
  report["map_scale_sigma"] = Real(map->metadata.scale_sigma);
  report["frames"] = source.size();
  report["truth_extent_m"] = Real(extent);
  Json s = FitJson(similarity, source.size());
  s["truth_metres_per_map_metre"] = Real(scale);
  s["scale_error_rel"] = Real(1.0 / scale - 1.0);
  report["scale"] = s;
  std::string refit_line;
  if (options.refit_scale) {
    const auto centres = mapping::SessionCameraCentres(*map, frames, &error);
    if (!centres) throw std::runtime_error(error);
    const bool odometry = !session.trace.odometry.empty();
    const auto fit = odometry ? mapping::FitScaleToOdometry(*centres, session.trace.odometry, mapping::SessionScaleOptions{}, &error)
                              : mapping::FitScaleToSteps(*centres, odometry::RunPdr(session.trace, mapping::DefaultSessionPdr()),
                                                         mapping::SessionScaleOptions{}, &error);
    if (!fit) throw std::runtime_error("refit: " + error);
    // The fit's metres per map metre against the truth's.
    Json r;
    r["source"] = fit->source;
    r["metres_per_map_metre"] = Real(fit->metres_per_unit);
    r["sigma"] = Real(fit->sigma);
    r["windows"] = std::to_string(fit->windows_used) + "/" + std::to_string(fit->windows_total);
    r["scale_error_rel"] = Real(fit->metres_per_unit / scale - 1.0);
    report["refit"] = r;
    refit_line = "  refit from this session: " + fit->source + " " + core::Num(fit->metres_per_unit) + " +- " +
                 core::Num(fit->sigma) + " per map metre, error " + core::Num(100.0 * (fit->metres_per_unit / scale - 1.0)) +
                 " % against the truth\n";
  }

  // Fingerprint placement, with the build's code and defaults.
  const mapping::SessionFingerprintOptions fingerprint_options = mapping::DefaultSessionFingerprints();
  const auto fps = mapping::FingerprintsFromSession(*map, frame, frames, session.trace, fingerprint_options, &error);
  if (!fps) throw std::runtime_error(error);
  std::vector<double> errors;
  for (const mapping::PlacedScan& scan : fps->placed_scans) {
    const auto truth = TruthAt(gt, scan.stamp_ns);
    if (!truth) continue;
    errors.push_back(std::abs(rigid.transform(Point(scan.position_m.x(), scan.position_m.y())) - *truth));
  }
  Json f = FitJson(rigid, source.size());
  f["alignment"] = "rigid (the map's scale kept)";
  f["scans"] = fps->stats.scans;
  f["scans_placed"] = fps->placed_scans.size();
  f["scored"] = errors.size();
  f["median_error_m"] = Real(core::Median(errors));
  f["p90_error_m"] = Real(core::Quantile(errors, 0.9));
  f["max_error_m"] = Real(errors.empty() ? NAN : *std::max_element(errors.begin(), errors.end()));
  report["fingerprints"] = f;

  std::string localize_lines;
  if (!options.localize.empty()) {
    mapping::SessionInput query;
    if (!mapping::LoadSession(options.localize, &query, &error)) throw std::runtime_error(error);
    if (query.trace.waypoints.size() < 2) {
      throw std::runtime_error(options.localize.string() + ": no ground truth (GT records) to score against");
    }
    replay::DeviceStreams streams = replay::StreamsFromTrace(query.trace, simulation::SimulatedOdometryCovariance());
    if (streams.odometry.empty()) {  // a walker: steps from the PDR on its IMU, as the pdr component
      const odometry::PdrOptions pdr = mapping::DefaultSessionPdr();
      streams.steps = replay::StepsFromPdr(odometry::RunPdr(query.trace, pdr), pdr);
    }
    if (streams.odometry.empty() && streams.steps.empty()) {
      throw std::runtime_error(options.localize.string() + ": no odometry and no steps (IMU) to localise with");
    }
    size_t without_camera = 0;
    streams.images = replay::ImagesFromTrace(query.trace, options.localize, &without_camera);
    mapping::SessionFingerprintSummary attached;
    const core::Map measured = WithSessionFingerprints(*map, session, of, fingerprint_options, &attached);
    core::Map simulated = *map;
    simulation::FingerprintStats stats;
    const auto at_truth = [&](const core::Node& n) {
      const Eigen::Vector2d p = frame.CameraPosition(n.world_from_camera);
      const Point q = similarity.transform(Point(p.x(), p.y()));
      return Eigen::Vector2d(q.real(), q.imag());
    };
    if (!simulation::AttachSimulatedFingerprintsAt(&simulated, at_truth, scale, simulation::SensorModel{},
                                                   static_cast<uint64_t>(options.world_seed), &stats, &error)) {
      throw std::runtime_error("simulated fingerprints: " + error);
    }
    const std::vector<core::Waypoint>& query_gt = query.trace.waypoints;
    const LocalizationScore m = Localize(measured, frame, streams, query_gt, rigid.transform, options.filter_seed);
    const LocalizationScore sim = Localize(simulated, frame, streams, query_gt, rigid.transform, options.filter_seed);
    Json l;
    l["query_session"] = options.localize.string();
    l["inputs"] = "REAL images; side channels as recorded (SIMULATED when the sessions come from sensor_sim)";
    l["loop"] = "replay::Replay over localizer::DeviceLocalizer and server::MatchService (measured matcher latency)";
    l["query_motion"] = streams.odometry.empty() ? "pdr_steps" : "wheel_odometry";
    l["query_images"] = streams.images.size();
    l["query_images_without_camera_info"] = without_camera;
    l["world_seed"] = options.world_seed;
    l["filter_seed"] = options.filter_seed;
    l["measured_fingerprints"] = attached.detail;
    l["measured_fingerprint_nodes"] = attached.nodes_with_wifi;
    l["simulated_fingerprint_nodes"] = stats.nodes;
    l["measured"] = ScoreJson(m);
    l["simulated"] = ScoreJson(sim);
    const auto ratio = [](double a, double b) { return Real(b > 0.0 ? a / b : NAN); };
    l["ratio_median_error"] = ratio(core::Median(m.errors), core::Median(sim.errors));
    l["ratio_localised_share"] = ratio(static_cast<double>(m.localised) / std::max<size_t>(m.poses, 1),
                                       static_cast<double>(sim.localised) / std::max<size_t>(sim.poses, 1));
    report["localization"] = l;
    localize_lines = "  localisation of " + options.localize.string() + " (" + std::to_string(streams.images.size()) +
                     " frames, filter seed " + std::to_string(options.filter_seed) + "):\n" +
                     ScoreLine("measured fingerprints ", m) + ScoreLine("simulated fingerprints", sim);
  }

  out << "session " << options.session.string() << " vs its ground truth: " << source.size() << " frames, extent "
      << core::Num(extent) << " m\n"
      << "  scale: map " << core::ScaleSourceName(map->metadata.scale_source) << " " << core::Num(map->metadata.scale_factor)
      << " +- " << core::Num(map->metadata.scale_sigma) << "; truth / map metres " << core::Num(scale) << " (error "
      << core::Num(100.0 * (1.0 / scale - 1.0)) << " %), " << similarity.num_inliers << "/" << source.size()
      << " inliers within " << core::Num(bound) << " m, rms " << core::Num(similarity.rms_inliers_m) << " m\n"
      << "  fingerprints: " << errors.size() << " placed scans scored, median " << core::Num(core::Median(errors))
      << " m, p90 " << core::Num(core::Quantile(errors, 0.9)) << " m (rigid fit " << rigid.num_inliers << "/"
      << source.size() << " inliers, rms " << core::Num(rigid.rms_inliers_m) << " m)\n"
      << refit_line << localize_lines;
  if (!options.json.empty()) {
    if (!tools::WriteJsonFile(options.json, report, &error)) throw std::runtime_error(error);
    err << "session: wrote " << options.json.string() << "\n";
  }
  return 0;
}

}  // namespace emloc::eval
