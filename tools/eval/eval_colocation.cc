// emloc_eval colocation: see eval_colocation.h.

#include "tools/eval/eval_colocation.h"

#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <limits>
#include <map>
#include <numeric>
#include <set>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "emloc/core/statistics.h"
#include "emloc/odometry/pdr.h"
#include "emloc/sidechannel/floor_protocol.h"
#include "emloc/sidechannel/radio_graph.h"
#include "tools/common/cli.h"
#include "tools/common/json.h"
#include "tools/eval/eval_floor.h"
#include "tools/eval/eval_plot.h"

namespace emloc::eval {

namespace {

namespace fs = std::filesystem;
namespace sc = emloc::sidechannel;
using core::Median;
using core::Quantile;
using tools::Json;
using tools::Real;

constexpr double kCorrectRadiusM = 3.0;
constexpr double kMeetRadiusM = 2.0;

double Seconds(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

// Node positions from each trace's PDR: the cumulative step displacement at the node's stamp
// (linear between steps; the walk's start before the first step).
std::vector<Eigen::Vector2d> PdrNodePositions(const sc::RadioGraph& graph,
                                              const std::vector<core::SensorTrace>& traces) {
  std::vector<Eigen::Vector2d> positions(graph.nodes.size(), Eigen::Vector2d::Zero());
  std::map<uint32_t, std::vector<uint32_t>> nodes_of_trace;
  for (const sc::RadioNode& n : graph.nodes) nodes_of_trace[n.trace_index].push_back(n.node_id);
  const odometry::PdrOptions pdr;
  for (const auto& [t, nodes] : nodes_of_trace) {
    const std::vector<odometry::PdrStep> steps = odometry::RunPdr(traces[t], pdr);
    std::vector<int64_t> stamps = {std::numeric_limits<int64_t>::min()};
    std::vector<Eigen::Vector2d> cumulative = {Eigen::Vector2d::Zero()};
    for (const odometry::PdrStep& s : steps) {
      stamps.push_back(s.event.stamp_ns);
      cumulative.push_back(cumulative.back() + s.displacement_map_m);
    }
    for (uint32_t id : nodes) {
      const int64_t stamp = graph.nodes[id].stamp_ns;
      const size_t k = std::upper_bound(stamps.begin(), stamps.end(), stamp) - stamps.begin();  // >= 1
      if (k >= stamps.size()) {
        positions[id] = cumulative.back();
      } else if (k == 1) {
        positions[id] = cumulative[0];
      } else {
        const double f = double(stamp - stamps[k - 1]) / double(std::max<int64_t>(stamps[k] - stamps[k - 1], 1));
        positions[id] = cumulative[k - 1] + f * (cumulative[k] - cumulative[k - 1]);
      }
    }
  }
  return positions;
}

// Dead-reckoning track of a trace from its PDR steps: the origin at the first step's start,
// then the cumulative displacement after each step.
sc::PositionTrack PdrTrack(const core::SensorTrace& trace) {
  sc::PositionTrack track;
  const std::vector<odometry::PdrStep> steps = odometry::RunPdr(trace, odometry::PdrOptions{});
  Eigen::Vector2d p = Eigen::Vector2d::Zero();
  for (const odometry::PdrStep& s : steps) {
    if (track.stamp_ns.empty()) {
      track.stamp_ns.push_back(s.event.stamp_ns - 1);
      track.position_m.push_back(p);
    }
    p += s.displacement_map_m;
    track.stamp_ns.push_back(s.event.stamp_ns);
    track.position_m.push_back(p);
  }
  return track;
}

// Ground truth at `stamp` (sc::InterpolateGroundTruth), clamped to the waypoints' time span:
// a PDR track may start before the first waypoint or end after the last.
Eigen::Vector2d WithheldTruth(const std::vector<core::Waypoint>& wp, int64_t stamp) {
  if (const auto p = sc::InterpolateGroundTruth(wp, stamp)) return *p;
  if (wp.empty()) return Eigen::Vector2d::Constant(std::nan(""));
  return stamp < wp.front().stamp_ns ? wp.front().position_m : wp.back().position_m;
}

// The mapping paths, the radio graph over them, each node's PDR position and ground truth, and
// the trace pairs that truly meet.
struct LinkScene {
  std::vector<core::SensorTrace> traces;
  sc::RadioGraph graph;
  std::vector<Eigen::Vector2d> odometry;  // per node, in its trace's PDR frame
  std::vector<Eigen::Vector2d> truth;     // per node (withheld for unsurveyed paths: only scores)
  std::set<std::pair<uint32_t, uint32_t>> meeting;  // trace pairs with two nodes within kMeetRadiusM
};

// Reads the mapping paths and withholds the waypoints of every unsurveyed_every-th one.
// *hidden: the withheld waypoints per trace; *tracks: the unsurveyed traces' PDR tracks.
std::vector<core::SensorTrace> ReadMappingPaths(const ColocationEvalOptions& o,
                                                std::vector<std::vector<core::Waypoint>>* hidden,
                                                std::vector<sc::PositionTrack>* tracks, std::ostream& err) {
  std::string error;
  auto split = sc::SplitFloor(o.floor, sc::FloorProtocolOptions{}, &error);
  if (!split) throw std::runtime_error(error);
  const size_t max_map = static_cast<size_t>(o.max_map_paths);
  if (max_map && split->map_paths.size() > max_map) split->map_paths.resize(max_map);
  std::vector<core::SensorTrace> traces;
  if (!ReadFloorPaths(split->map_paths, "colocation", "map", &traces, err, &error)) throw std::runtime_error(error);
  const size_t every = static_cast<size_t>(o.unsurveyed_every);
  hidden->assign(traces.size(), {});
  tracks->assign(traces.size(), {});
  for (size_t t = 0; every && t < traces.size(); ++t) {
    if (t % every != every - 1) continue;
    (*hidden)[t] = std::move(traces[t].waypoints);
    traces[t].waypoints.clear();
    (*tracks)[t] = PdrTrack(traces[t]);
  }
  return traces;
}

void BuildScene(LinkScene* s, const std::vector<std::vector<core::Waypoint>>& hidden,
                const std::vector<sc::PositionTrack>& tracks, std::ostream& err) {
  s->graph = sc::BuildRadioGraph(s->traces, sc::RadioGraphOptions{}, &tracks);
  s->odometry = PdrNodePositions(s->graph, s->traces);
  for (const sc::RadioNode& node : s->graph.nodes) {
    s->truth.push_back(node.surveyed ? node.position_m : WithheldTruth(hidden[node.trace_index], node.stamp_ns));
  }
  err << "colocation: radio graph " << s->graph.nodes.size() << " nodes over " << s->traces.size()
      << " mapping paths; PDR positions done\n";
}

void FindMeetings(LinkScene* s) {
  const auto& nodes = s->graph.nodes;
  for (size_t i = 0; i < nodes.size(); ++i) {
    for (size_t j = i + 1; j < nodes.size(); ++j) {
      const auto& a = nodes[i];
      const auto& b = nodes[j];
      if (a.trace_index == b.trace_index) continue;
      if ((s->truth[i] - s->truth[j]).norm() <= kMeetRadiusM) {
        s->meeting.insert({std::min(a.trace_index, b.trace_index), std::max(a.trace_index, b.trace_index)});
      }
    }
  }
}

struct Score {
  size_t links = 0, correct = 0, pairs_joined = 0;
  double median_distance_m = std::nan("");  // ground-truth distance of the linked nodes
  double precision() const { return links ? double(correct) / double(links) : std::nan(""); }
};

double Recall(const LinkScene& s, const Score& score) {
  return s.meeting.empty() ? std::nan("") : double(score.pairs_joined) / s.meeting.size();
}

// Scores the links (those with (*accepted)[k] when given) against ground truth.
Score ScoreLinks(const LinkScene& s, const std::vector<sc::CoLocationLink>& links, const std::vector<bool>* accepted) {
  Score score;
  std::set<std::pair<uint32_t, uint32_t>> joined;
  std::vector<double> distances;
  for (size_t k = 0; k < links.size(); ++k) {
    if (accepted && !(*accepted)[k]) continue;
    ++score.links;
    const double d = (s.truth[links[k].node_a] - s.truth[links[k].node_b]).norm();
    distances.push_back(d);
    if (!(d <= kCorrectRadiusM)) continue;
    ++score.correct;
    const uint32_t ta = s.graph.nodes[links[k].node_a].trace_index, tb = s.graph.nodes[links[k].node_b].trace_index;
    const auto pair = std::make_pair(std::min(ta, tb), std::max(ta, tb));
    if (s.meeting.count(pair)) joined.insert(pair);
  }
  score.pairs_joined = joined.size();
  if (!distances.empty()) score.median_distance_m = Median(distances);
  return score;
}

// One threshold: the candidates below it, scored before and after the pose graph.
struct Row {
  double tau = 0.0;
  Score before, after;
  double verify_s = 0;
  sc::CoLocationVerifyResult verified;
  std::vector<sc::CoLocationLink> links;
};

Row EvaluateAt(const LinkScene& s, const std::vector<sc::CoLocationLink>& candidates, double tau,
               double consensus_radius_m, std::ostream& err) {
  Row row;
  row.tau = tau;
  for (const auto& l : candidates) {
    if (l.divergence < tau) row.links.push_back(l);
  }
  if (consensus_radius_m > 0) {
    std::vector<sc::CoLocationLink> kept;
    for (size_t k : sc::ConsensusLinks(s.graph, s.odometry, row.links, consensus_radius_m, 1)) {
      kept.push_back(row.links[k]);
    }
    row.links = std::move(kept);
  }
  row.before = ScoreLinks(s, row.links, nullptr);
  const auto v0 = std::chrono::steady_clock::now();
  row.verified = sc::VerifyCoLocationLinks(s.graph, s.odometry, row.links, sc::CoLocationVerifyOptions{});
  row.verify_s = Seconds(v0);
  row.after = ScoreLinks(s, row.links, &row.verified.accepted);
  err << "colocation: -ln tau < " << tau << ": " << row.links.size() << " links, precision " << row.before.precision()
      << " -> " << row.after.precision() << " (" << row.after.links << " kept), recall " << Recall(s, row.before)
      << " -> " << Recall(s, row.after) << ", median distance " << row.before.median_distance_m << " -> "
      << row.after.median_distance_m << " m (pose graph " << row.verify_s << " s)\n";
  return row;
}

// What the optimised geometry itself says (a diagnostic for a relink step, not done by the
// pipeline): traces joined by accepted links share a frame (one per connected component);
// every node pair of two such traces within kMeetRadiusM in that frame is a "relink".
// Scored like links: correct within kCorrectRadiusM by ground truth; recall over meeting pairs.
Score RelinkDiagnostic(const LinkScene& s, const Row& main_row, std::ostream& err) {
  const auto& nodes = s.graph.nodes;
  // Union-find over the traces (as in VerifyCoLocationLinks, there over all links), then each
  // trace's root once, so the pair loop below only compares two numbers.
  std::vector<uint32_t> root(s.graph.trace_names.size());
  std::iota(root.begin(), root.end(), 0u);
  auto find = [&](uint32_t x) {
    while (root[x] != x) x = root[x] = root[root[x]];
    return x;
  };
  for (size_t k = 0; k < main_row.links.size(); ++k) {
    if (!main_row.verified.accepted[k]) continue;
    root[find(nodes[main_row.links[k].node_a].trace_index)] = find(nodes[main_row.links[k].node_b].trace_index);
  }
  for (uint32_t t = 0; t < root.size(); ++t) root[t] = find(t);
  Score relink;
  std::set<std::pair<uint32_t, uint32_t>> joined;
  std::vector<double> distances;
  const double r2 = kMeetRadiusM * kMeetRadiusM;
  for (size_t i = 0; i < nodes.size(); ++i) {
    for (size_t k = i + 1; k < nodes.size(); ++k) {
      const uint32_t ta = nodes[i].trace_index, tb = nodes[k].trace_index;
      if (ta == tb || root[ta] != root[tb]) continue;
      if ((main_row.verified.positions[i] - main_row.verified.positions[k]).squaredNorm() > r2) continue;
      ++relink.links;
      const double d = (s.truth[i] - s.truth[k]).norm();
      distances.push_back(d);
      if (d > kCorrectRadiusM) continue;
      ++relink.correct;
      const auto pair = std::make_pair(std::min(ta, tb), std::max(ta, tb));
      if (s.meeting.count(pair)) joined.insert(pair);
    }
  }
  relink.pairs_joined = joined.size();
  if (!distances.empty()) relink.median_distance_m = Median(distances);
  err << "colocation: relink diagnostic: " << relink.links << " node pairs within " << kMeetRadiusM
      << " m in the optimised frames, precision " << relink.precision() << ", recall " << Recall(s, relink) << "\n";
  return relink;
}

// Placement of the unsurveyed paths by the links at tau, as the report's "placement" object.
Json Placement(const LinkScene& s, const Row& main_row, std::ostream& err) {
  const sc::PlacementResult placement = sc::PlaceUnsurveyedTraces(s.graph, main_row.links, sc::PlacementOptions{});
  std::vector<double> errors;
  for (size_t i = 0; i < s.graph.nodes.size(); ++i) {
    if (placement.placed[s.graph.nodes[i].trace_index]) errors.push_back((placement.positions[i] - s.truth[i]).norm());
  }
  const double median = errors.empty() ? std::nan("") : Median(errors);
  err << "colocation: placed " << placement.placed_traces << "/" << placement.unsurveyed_traces
      << " unsurveyed paths; node error median " << median << " m\n";
  const auto within = std::count_if(errors.begin(), errors.end(), [](double e) { return e <= kCorrectRadiusM; });
  Json j;
  j["unsurveyed_paths"] = placement.unsurveyed_traces;
  j["placed_paths"] = placement.placed_traces;
  j["placed_nodes"] = errors.size();
  j["node_error_median_m"] = Real(median);
  j["node_error_p75_m"] = Real(errors.empty() ? std::nan("") : Quantile(errors, 0.75));
  j["within_3m"] = Real(errors.empty() ? std::nan("") : double(within) / errors.size());
  return j;
}

// Thresholds at quantiles of the candidates' divergences (the tightest few % up to all).
std::vector<Row> Sweep(const LinkScene& s, const std::vector<sc::CoLocationLink>& candidates,
                       const ColocationEvalOptions& o, std::ostream& err) {
  std::vector<Row> curve;
  if (o.sweep <= 0 || candidates.empty()) return curve;
  std::vector<double> d;
  for (const auto& l : candidates) d.push_back(l.divergence);
  std::sort(d.begin(), d.end());
  for (int i = 1; i <= o.sweep; ++i) {
    const double q = std::pow(double(i) / o.sweep, 2.0);
    const size_t idx = std::min(d.size() - 1, static_cast<size_t>(q * (d.size() - 1)));
    curve.push_back(EvaluateAt(s, candidates, std::nextafter(d[idx], INFINITY), o.consensus_radius_m, err));
  }
  return curve;
}

Json ScoreJson(const LinkScene& s, const Score& score) {
  Json j;
  j["links"] = score.links;
  j["correct"] = score.correct;
  j["precision"] = Real(score.precision());
  j["recall"] = Real(Recall(s, score));
  j["pairs_joined"] = score.pairs_joined;
  j["median_distance_m"] = Real(score.median_distance_m);
  return j;
}

struct Results {
  size_t candidates = 0;
  double search_s = 0.0;  // radio graph, PDR positions and link search
  Row main_row;           // at options.tau_divergence
  Score relink;
  Json placement;         // null without unsurveyed paths
  std::vector<Row> curve;
};

Json Report(const ColocationEvalOptions& o, const LinkScene& s, const Results& r) {
  Json j;
  j["floor"] = o.floor.string();
  j["map_paths"] = s.traces.size();
  j["nodes"] = s.graph.nodes.size();
  j["meeting_pairs"] = s.meeting.size();
  j["candidates"] = r.candidates;
  j["tau_divergence"] = Real(o.tau_divergence);
  j["sequence_half_length"] = o.sequence_half_length;
  j["links"] = r.main_row.after.links;
  j["precision"] = Real(r.main_row.after.precision());
  j["recall"] = Real(Recall(s, r.main_row.after));
  j["before_optimisation"] = ScoreJson(s, r.main_row.before);
  j["after_optimisation"] = ScoreJson(s, r.main_row.after);
  j["relink_diagnostic"] = ScoreJson(s, r.relink);
  j["components"] = r.main_row.verified.components;
  j["unusable_components"] = r.main_row.verified.unusable_components;
  Json seconds;
  seconds["link_search"] = Real(r.search_s);
  seconds["pose_graph"] = Real(r.main_row.verify_s);
  j["seconds"] = seconds;
  j["unsurveyed_every"] = o.unsurveyed_every;
  if (o.unsurveyed_every) j["placement"] = r.placement;
  Json curve = Json::array();
  for (const Row& row : r.curve) {
    Json point;
    point["tau_divergence"] = Real(row.tau);
    point["before"] = ScoreJson(s, row.before);
    point["after"] = ScoreJson(s, row.after);
    curve.push_back(point);
  }
  j["curve"] = curve;
  j["correct_radius_m"] = Real(kCorrectRadiusM);
  j["meet_radius_m"] = Real(kMeetRadiusM);
  j["odometry"] = "PDR per path (real IMU); ground truth only scores";
  return j;
}

// Precision and recall against -ln tau, before and after the pose graph (recall is NaN, so not
// drawn, when no two paths meet).
void PlotCurve(const ColocationEvalOptions& o, const LinkScene& s, const std::vector<Row>& curve) {
  std::vector<PlotSeries> series(4);
  const char* names[4] = {"precision, candidates", "precision, after pose graph", "recall, candidates",
                          "recall, after pose graph"};
  for (int i = 0; i < 4; ++i) {
    series[i].label = names[i];
    series[i].rgb = PlotColor(i);
    series[i].markers = true;
  }
  for (const Row& r : curve) {
    const double values[4] = {r.before.precision(), r.after.precision(), Recall(s, r.before), Recall(s, r.after)};
    for (int i = 0; i < 4; ++i) {
      series[i].x.push_back(r.tau);
      series[i].y.push_back(values[i]);
    }
  }
  PlotOptions po;
  po.title = "co-location links over tau: " + o.floor.filename().string() + " (correct: within 3 m)";
  po.x_label = "-ln tau (accept links with sequence divergence below)";
  po.y_label = "precision / recall";
  po.y_min = 0, po.y_max = 1;
  std::string error;
  if (!WritePlotPng(o.plot, po, series, &error)) throw std::runtime_error(error);
}

}  // namespace

bool ColocationEvalOptions::Check(std::string* error) const {
  if (max_map_paths == 1 || max_map_paths < 0) {
    *error = "--max-map-paths must be >= 2";
    return false;
  }
  if (unsurveyed_every == 1 || unsurveyed_every < 0) {
    *error = "--unsurveyed-every must be >= 2";
    return false;
  }
  if (!(tau_divergence > 0.0) || !(magnetic_scale > 0.0) || !(consensus_radius_m >= 0.0)) {
    *error = "--tau-divergence and --magnetic-scale must be > 0, --consensus-radius >= 0";
    return false;
  }
  if (sequence_half_length < 0 || sequence_half_length > 50 || sweep < 0 || sweep > 50) {
    *error = "--sequence-half-length and --sweep must be in [0, 50]";
    return false;
  }
  return true;
}

void BindColocationEvalOptions(CLI::App& app, ColocationEvalOptions& o) {
  constexpr int kMaxInt = std::numeric_limits<int>::max();
  BindFloorAndJson(app, &o.floor, &o.json);
  app.add_option("--plot", o.plot, "precision / recall over the sweep's thresholds (PNG)")->type_name("PNG");
  app.add_option("--max-map-paths", o.max_map_paths, "use only the first N mapping paths")
      ->check(CLI::Range(2, kMaxInt))
      ->type_name("N");
  app.add_option("--tau-divergence", o.tau_divergence, "accept links with -ln L below D (nats)")
      ->check(tools::kPositive)
      ->type_name("D")
      ->capture_default_str();
  app.add_option("--sequence-half-length", o.sequence_half_length,
                 "nodes on each side scored as a sequence (0: single nodes; see colocation.h)")
      ->check(CLI::Range(0, 50))
      ->type_name("H")
      ->capture_default_str();
  app.add_option("--sweep", o.sweep, "thresholds in the JSON `curve` and the plot (0: none)")
      ->check(CLI::Range(0, 50))
      ->type_name("N")
      ->capture_default_str();
  app.add_option("--magnetic-scale", o.magnetic_scale, "s_m of the magnetic likelihood, uT per DTW sample")
      ->check(tools::kPositive)
      ->type_name("S")
      ->capture_default_str();
  app.add_option("--consensus-radius", o.consensus_radius_m,
                 "> 0: keep only links that other links between the same paths agree with within R m")
      ->check(tools::kNonNegative)
      ->type_name("R");
  app.add_option("--unsurveyed-every", o.unsurveyed_every,
                 "every K-th mapping path loses its waypoints and is placed by its links (JSON `placement`)")
      ->check(CLI::Range(2, kMaxInt))
      ->type_name("K");
  app.footer(
      "Co-location links between the floor's mapping paths (sorted path files, index % 4 != 3): "
      "sequence-matched WiFi x magnetic likelihoods (paper eq. 1, accept when -ln L < D), then a robust pose "
      "graph over the walks' PDR (switchable constraints) that switches wrong links off. Scores precision "
      "(linked nodes within 3 m by ground truth) and recall (share of path pairs that meet within 2 m joined "
      "by a correct link), before and after the pose graph, at D and over a sweep of N thresholds (JSON "
      "`curve`, PNG precision/recall plot).\n"
      "--unsurveyed-every K: every K-th mapping path (index % K == K - 1) loses its waypoints: its nodes "
      "follow its own PDR track and are placed into the floor frame by its links at D to the surveyed paths "
      "(PlaceUnsurveyedTraces); JSON `placement` scores the placed nodes against the withheld ground truth. "
      "Links and meetings are always scored on ground truth.");
}

int RunColocationEval(const ColocationEvalOptions& options, std::ostream& out, std::ostream& err) {
  LinkScene scene;
  std::vector<std::vector<core::Waypoint>> hidden;  // withheld ground truth of the unsurveyed paths
  std::vector<sc::PositionTrack> tracks;
  scene.traces = ReadMappingPaths(options, &hidden, &tracks, err);
  const auto t0 = std::chrono::steady_clock::now();
  BuildScene(&scene, hidden, tracks, err);

  // Candidates at no threshold, then filtered per tau (the filter commutes with the search:
  // suppression and mutual checks do not depend on tau).
  sc::CoLocationOptions search;
  search.sequence_half_length = options.sequence_half_length;
  search.magnetic_scale = options.magnetic_scale;
  search.min_sequence_terms = options.sequence_half_length + 1;  // at least half of a sequence scored
  search.max_sequence_divergence = std::numeric_limits<double>::infinity();
  const std::vector<sc::CoLocationLink> candidates = sc::FindCoLocationLinks(scene.graph, search);
  Results r;
  r.candidates = candidates.size();
  r.search_s = Seconds(t0);
  err << "colocation: " << candidates.size() << " candidate links (mutual, locally best) in " << r.search_s << " s\n";
  FindMeetings(&scene);

  r.main_row = EvaluateAt(scene, candidates, options.tau_divergence, options.consensus_radius_m, err);
  r.relink = RelinkDiagnostic(scene, r.main_row, err);
  if (options.unsurveyed_every) r.placement = Placement(scene, r.main_row, err);
  r.curve = Sweep(scene, candidates, options, err);

  std::string error;
  if (!tools::WriteJsonFile(options.json, Report(options, scene, r), &error)) throw std::runtime_error(error);
  if (!options.plot.empty() && !r.curve.empty()) PlotCurve(options, scene, r.curve);
  const Row& m = r.main_row;
  out << "colocation: " << m.after.links << " links, precision " << m.after.precision() << ", recall "
      << Recall(scene, m.after) << " (before the pose graph: " << m.before.links << " links, precision "
      << m.before.precision() << ", recall " << Recall(scene, m.before) << "); " << options.json.string() << "\n";
  return 0;
}

}  // namespace emloc::eval
