// emloc_eval colocation: co-location links across a floor's mapping paths (paper eq. 1) and
// their verification by the robust pose graph (switchable constraints), scored against ground
// truth. Real data (ILC); the fixed protocol (floor_protocol.h): only the mapping paths (sorted
// path files, index % 4 != 3) are used.
//
// Per node: position from the walk's own PDR (odometry; each trace in its own frame), WiFi and
// magnetic fingerprints from the radio graph (node placement along the walk uses the walk's
// waypoints, as a surveyor's walk provides them; ground-truth POSITIONS are used only to score).
// A link is correct when its two nodes are within 3 m by ground truth. Precision = correct /
// accepted links; recall = share of trace pairs that truly meet (two nodes within 2 m) joined by
// at least one correct accepted link. Both before (candidates passing tau) and after the pose
// graph (switch >= 0.5).
//
// tau: the sweep over -ln tau is in the JSON (`curve`) and the PNG; the default
// (CoLocationOptions::max_sequence_divergence, 4 nats) keeps the tightest few % of the
// candidates on site1/F3. No tau of the sweep reaches precision 0.95 there (0.03-0.41 after the
// pose graph):
//   emloc_eval colocation --floor ../shared/data/ilc/site1/F3 --json /tmp/coloc.json --plot /tmp/coloc.png
// relink_diagnostic: whether the optimised geometry could make the links instead. Traces joined
// by accepted links share a frame; every node pair of two joined traces within 2 m in that frame
// is scored like a link (site1/F3 at 4 nats: 1,742 pairs, precision 0.33, recall 0.13).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <map>
#include <numeric>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "tools/eval/eval_cli.h"
#include "tools/eval/eval_floor.h"
#include "tools/eval/eval_plot.h"
#include "tools/eval/eval_util.h"
#include "components/odometry/pdr.h"
#include "components/sidechannel/colocation.h"
#include "components/sidechannel/floor_protocol.h"
#include "components/sidechannel/radio_graph.h"

namespace emloc::eval {

namespace fs = std::filesystem;
namespace sc = emloc::sidechannel;

namespace {

constexpr const char* kUsage =
    "usage: emloc_eval colocation --floor DIR --json OUT [--plot PNG] [--max-map-paths N]\n"
    "                             [--tau-divergence D] [--sequence-half-length H] [--sweep N]\n"
    "                             [--magnetic-scale S] [--unsurveyed-every K]\n"
    "  Co-location links between the floor's mapping paths (sorted path files, index % 4 != 3):\n"
    "  sequence-matched WiFi x magnetic likelihoods (paper eq. 1, accept when -ln L < D), then a\n"
    "  robust pose graph over the walks' PDR (switchable constraints) that switches wrong links\n"
    "  off. Scores precision (linked nodes within 3 m by ground truth) and recall (share of path\n"
    "  pairs that meet within 2 m joined by a correct link), before and after the pose graph,\n"
    "  at D and over a sweep of N thresholds (JSON `curve`, PNG precision/recall plot).\n"
    "  Defaults: D = 4 nats, H = 0 (single nodes; see colocation.h), N = 8.\n"
    "  --unsurveyed-every K: every K-th mapping path (index % K == K - 1) loses its waypoints: its\n"
    "  nodes follow its own PDR track and are placed into the floor frame by its links at D to the\n"
    "  surveyed paths (PlaceUnsurveyedTraces); JSON `placement` scores the placed nodes against the\n"
    "  withheld ground truth. Links and meetings are always scored on ground truth.\n";

constexpr double kCorrectRadiusM = 3.0;
constexpr double kMeetRadiusM = 2.0;

int UsageError(std::ostream& err, const std::string& what) { return eval::UsageError(err, "colocation", what); }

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

struct Score {
  size_t links = 0, correct = 0, pairs_joined = 0;
  double median_distance_m = std::nan("");  // ground-truth distance of the linked nodes
  double precision() const { return links ? double(correct) / double(links) : std::nan(""); }
};

}  // namespace

int RunColocationEval(const EvalArgs& args, std::ostream& out, std::ostream& err) {
  fs::path floor_dir, json_path, plot_path;
  size_t max_map = 0;
  double tau_divergence = sc::CoLocationOptions{}.max_sequence_divergence;
  int half_length = sc::CoLocationOptions{}.sequence_half_length;
  int sweep = 8;
  double magnetic_scale = sc::CoLocationOptions{}.magnetic_scale;
  double consensus_radius = 0.0;
  size_t unsurveyed_every = 0;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    std::string v;
    auto value = [&]() { return NextValue(args, &i, &v); };
    double x = 0;
    if (a == "-h" || a == "--help") {
      out << kUsage;
      return 0;
    } else if (a == "--floor") {
      if (!value()) return UsageError(err, "--floor needs a directory");
      floor_dir = v;
    } else if (a == "--json") {
      if (!value()) return UsageError(err, "--json needs a file");
      json_path = v;
    } else if (a == "--plot") {
      if (!value()) return UsageError(err, "--plot needs a file");
      plot_path = v;
    } else if (a == "--max-map-paths") {
      if (!value() || !ParseFiniteNumber(v, &x) || x < 2 || x != std::floor(x)) {
        return UsageError(err, "--max-map-paths needs an integer >= 2");
      }
      max_map = static_cast<size_t>(x);
    } else if (a == "--tau-divergence") {
      if (!value() || !ParseFiniteNumber(v, &x) || x <= 0) return UsageError(err, "--tau-divergence needs a number > 0");
      tau_divergence = x;
    } else if (a == "--sequence-half-length") {
      if (!value() || !ParseFiniteNumber(v, &x) || x < 0 || x > 50 || x != std::floor(x)) {
        return UsageError(err, "--sequence-half-length needs an integer in [0, 50]");
      }
      half_length = static_cast<int>(x);
    } else if (a == "--magnetic-scale") {
      if (!value() || !ParseFiniteNumber(v, &x) || x <= 0) return UsageError(err, "--magnetic-scale needs a number > 0");
      magnetic_scale = x;
    } else if (a == "--consensus-radius") {
      if (!value() || !ParseFiniteNumber(v, &x) || x < 0) return UsageError(err, "--consensus-radius needs a number >= 0");
      consensus_radius = x;
    } else if (a == "--unsurveyed-every") {
      if (!value() || !ParseFiniteNumber(v, &x) || x < 2 || x != std::floor(x)) {
        return UsageError(err, "--unsurveyed-every needs an integer >= 2");
      }
      unsurveyed_every = static_cast<size_t>(x);
    } else if (a == "--sweep") {
      if (!value() || !ParseFiniteNumber(v, &x) || x < 0 || x > 50 || x != std::floor(x)) {
        return UsageError(err, "--sweep needs an integer in [0, 50]");
      }
      sweep = static_cast<int>(x);
    } else {
      return UsageError(err, "unknown option '" + a + "'");
    }
  }
  if (floor_dir.empty()) return UsageError(err, "--floor is required");
  if (json_path.empty()) return UsageError(err, "--json is required");

  std::string error;
  auto split = sc::SplitFloor(floor_dir, sc::FloorProtocolOptions{}, &error);
  if (!split) {
    err << "emloc_eval: error: colocation: " << error << "\n";
    return 1;
  }
  if (max_map && split->map_paths.size() > max_map) split->map_paths.resize(max_map);
  std::vector<core::SensorTrace> traces;
  if (!ReadFloorPaths(split->map_paths, "colocation", "map", &traces, err, &error)) {
    err << "emloc_eval: error: colocation: " << error << "\n";
    return 1;
  }
  // Withheld ground truth of the unsurveyed paths (only scores).
  std::vector<std::vector<core::Waypoint>> hidden(traces.size());
  std::vector<sc::PositionTrack> tracks(traces.size());
  for (size_t t = 0; unsurveyed_every && t < traces.size(); ++t) {
    if (t % unsurveyed_every != unsurveyed_every - 1) continue;
    hidden[t] = std::move(traces[t].waypoints);
    traces[t].waypoints.clear();
    tracks[t] = PdrTrack(traces[t]);
  }
  const auto t0 = std::chrono::steady_clock::now();
  const sc::RadioGraph graph = sc::BuildRadioGraph(traces, sc::RadioGraphOptions{}, &tracks);
  const std::vector<Eigen::Vector2d> odometry = PdrNodePositions(graph, traces);
  std::vector<Eigen::Vector2d> truth;  // ground truth of every node
  for (const sc::RadioNode& node : graph.nodes) {
    truth.push_back(node.surveyed ? node.position_m : WithheldTruth(hidden[node.trace_index], node.stamp_ns));
  }
  err << "colocation: radio graph " << graph.nodes.size() << " nodes over " << traces.size()
      << " mapping paths; PDR positions done\n";

  // Candidates at no threshold, then filtered per tau (the filter commutes with the search:
  // suppression and mutual checks do not depend on tau).
  sc::CoLocationOptions options;
  options.sequence_half_length = half_length;
  options.magnetic_scale = magnetic_scale;
  options.min_sequence_terms = half_length + 1;  // at least half of a sequence scored
  options.max_sequence_divergence = std::numeric_limits<double>::infinity();
  const std::vector<sc::CoLocationLink> candidates = sc::FindCoLocationLinks(graph, options);
  const double search_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  err << "colocation: " << candidates.size() << " candidate links (mutual, locally best) in " << search_s << " s\n";

  // Ground truth: trace pairs that meet.
  std::set<std::pair<uint32_t, uint32_t>> meeting;
  for (size_t i = 0; i < graph.nodes.size(); ++i) {
    for (size_t j = i + 1; j < graph.nodes.size(); ++j) {
      const auto& a = graph.nodes[i];
      const auto& b = graph.nodes[j];
      if (a.trace_index == b.trace_index) continue;
      if ((truth[i] - truth[j]).norm() <= kMeetRadiusM) {
        meeting.insert({std::min(a.trace_index, b.trace_index), std::max(a.trace_index, b.trace_index)});
      }
    }
  }
  auto correct = [&](const sc::CoLocationLink& l) {
    return (truth[l.node_a] - truth[l.node_b]).norm() <= kCorrectRadiusM;
  };
  auto score = [&](const std::vector<sc::CoLocationLink>& links, const std::vector<bool>* accepted) {
    Score s;
    std::set<std::pair<uint32_t, uint32_t>> joined;
    std::vector<double> distances;
    for (size_t k = 0; k < links.size(); ++k) {
      if (accepted && !(*accepted)[k]) continue;
      ++s.links;
      distances.push_back((truth[links[k].node_a] - truth[links[k].node_b]).norm());
      if (!correct(links[k])) continue;
      ++s.correct;
      const uint32_t ta = graph.nodes[links[k].node_a].trace_index, tb = graph.nodes[links[k].node_b].trace_index;
      const auto pair = std::make_pair(std::min(ta, tb), std::max(ta, tb));
      if (meeting.count(pair)) joined.insert(pair);
    }
    s.pairs_joined = joined.size();
    if (!distances.empty()) s.median_distance_m = Median(distances);
    return s;
  };
  auto recall = [&](const Score& s) { return meeting.empty() ? std::nan("") : double(s.pairs_joined) / meeting.size(); };

  struct Row {
    double tau;
    Score before, after;
    double verify_s = 0;
    sc::CoLocationVerifyResult verified;
    std::vector<sc::CoLocationLink> links;
  };
  auto evaluate = [&](double tau) {
    Row row;
    row.tau = tau;
    for (const auto& l : candidates) {
      if (l.divergence < tau) row.links.push_back(l);
    }
    if (consensus_radius > 0) {
      std::vector<sc::CoLocationLink> kept;
      for (size_t k : sc::ConsensusLinks(graph, odometry, row.links, consensus_radius, 1)) kept.push_back(row.links[k]);
      row.links = std::move(kept);
    }
    row.before = score(row.links, nullptr);
    const auto v0 = std::chrono::steady_clock::now();
    row.verified = sc::VerifyCoLocationLinks(graph, odometry, row.links, sc::CoLocationVerifyOptions{});
    row.verify_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - v0).count();
    row.after = score(row.links, &row.verified.accepted);
    err << "colocation: -ln tau < " << tau << ": " << row.links.size() << " links, precision "
        << row.before.precision() << " -> " << row.after.precision() << " (" << row.after.links
        << " kept), recall " << recall(row.before) << " -> " << recall(row.after) << ", median distance "
        << row.before.median_distance_m << " -> " << row.after.median_distance_m << " m (pose graph "
        << row.verify_s << " s)\n";
    return row;
  };

  const Row main_row = evaluate(tau_divergence);
  // What the optimised geometry itself says (a diagnostic for a relink step, not done by the
  // pipeline): traces joined by accepted links share a frame (one per connected component);
  // every node pair of two such traces within kMeetRadiusM in that frame is a "relink".
  // Scored like links: correct within kCorrectRadiusM by ground truth; recall over meeting pairs.
  Score relink;
  {
    // Union-find over the traces (as in VerifyCoLocationLinks, there over all links), then each
    // trace's root once, so the pair loop below only compares two numbers.
    std::vector<uint32_t> root(graph.trace_names.size());
    std::iota(root.begin(), root.end(), 0u);
    auto find = [&](uint32_t x) {
      while (root[x] != x) x = root[x] = root[root[x]];
      return x;
    };
    for (size_t k = 0; k < main_row.links.size(); ++k) {
      if (!main_row.verified.accepted[k]) continue;
      root[find(graph.nodes[main_row.links[k].node_a].trace_index)] = find(graph.nodes[main_row.links[k].node_b].trace_index);
    }
    for (uint32_t t = 0; t < root.size(); ++t) root[t] = find(t);
    std::set<std::pair<uint32_t, uint32_t>> joined;
    std::vector<double> distances;
    const double r2 = kMeetRadiusM * kMeetRadiusM;
    for (size_t i = 0; i < graph.nodes.size(); ++i) {
      for (size_t k = i + 1; k < graph.nodes.size(); ++k) {
        const uint32_t ta = graph.nodes[i].trace_index, tb = graph.nodes[k].trace_index;
        if (ta == tb || root[ta] != root[tb]) continue;
        if ((main_row.verified.positions[i] - main_row.verified.positions[k]).squaredNorm() > r2) continue;
        ++relink.links;
        const double d = (truth[i] - truth[k]).norm();
        distances.push_back(d);
        if (d > kCorrectRadiusM) continue;
        ++relink.correct;
        const auto pair = std::make_pair(std::min(ta, tb), std::max(ta, tb));
        if (meeting.count(pair)) joined.insert(pair);
      }
    }
    relink.pairs_joined = joined.size();
    if (!distances.empty()) relink.median_distance_m = Median(distances);
    err << "colocation: relink diagnostic: " << relink.links << " node pairs within " << kMeetRadiusM
        << " m in the optimised frames, precision " << relink.precision() << ", recall " << recall(relink) << "\n";
  }
  // Placement of the unsurveyed paths by the links at D.
  sc::PlacementResult placement;
  std::vector<double> placement_errors;
  if (unsurveyed_every) {
    placement = sc::PlaceUnsurveyedTraces(graph, main_row.links, sc::PlacementOptions{});
    for (size_t i = 0; i < graph.nodes.size(); ++i) {
      if (placement.placed[graph.nodes[i].trace_index]) placement_errors.push_back((placement.positions[i] - truth[i]).norm());
    }
    err << "colocation: placed " << placement.placed_traces << "/" << placement.unsurveyed_traces
        << " unsurveyed paths; node error median "
        << (placement_errors.empty() ? std::nan("") : Median(placement_errors)) << " m\n";
  }
  std::vector<Row> curve;
  if (sweep > 0 && !candidates.empty()) {
    std::vector<double> d;
    for (const auto& l : candidates) d.push_back(l.divergence);
    std::sort(d.begin(), d.end());
    for (int s = 1; s <= sweep; ++s) {
      // Thresholds at quantiles of the candidates' divergences (the tightest few % up to all).
      const double q = std::pow(double(s) / sweep, 2.0);
      const size_t idx = std::min(d.size() - 1, static_cast<size_t>(q * (d.size() - 1)));
      curve.push_back(evaluate(std::nextafter(d[idx], INFINITY)));
    }
  }

  std::ostringstream j;
  auto score_json = [&](const Score& s) {
    std::ostringstream o;
    o << "{\"links\": " << s.links << ", \"correct\": " << s.correct << ", \"precision\": " << JsonNumber(s.precision())
      << ", \"recall\": " << JsonNumber(recall(s)) << ", \"pairs_joined\": " << s.pairs_joined
      << ", \"median_distance_m\": " << JsonNumber(s.median_distance_m) << "}";
    return o.str();
  };
  j << "{\n"
    << "  \"floor\": " << JsonString(floor_dir.string()) << ",\n"
    << "  \"map_paths\": " << traces.size() << ",\n"
    << "  \"nodes\": " << graph.nodes.size() << ",\n"
    << "  \"meeting_pairs\": " << meeting.size() << ",\n"
    << "  \"candidates\": " << candidates.size() << ",\n"
    << "  \"tau_divergence\": " << JsonNumber(tau_divergence) << ",\n"
    << "  \"sequence_half_length\": " << half_length << ",\n"
    << "  \"links\": " << main_row.after.links << ",\n"
    << "  \"precision\": " << JsonNumber(main_row.after.precision()) << ",\n"
    << "  \"recall\": " << JsonNumber(recall(main_row.after)) << ",\n"
    << "  \"before_optimisation\": " << score_json(main_row.before) << ",\n"
    << "  \"after_optimisation\": " << score_json(main_row.after) << ",\n"
    << "  \"relink_diagnostic\": " << score_json(relink) << ",\n"
    << "  \"components\": " << main_row.verified.components << ",\n"
    << "  \"unusable_components\": " << main_row.verified.unusable_components << ",\n"
    << "  \"seconds\": {\"link_search\": " << JsonNumber(search_s) << ", \"pose_graph\": "
    << JsonNumber(main_row.verify_s) << "},\n"
    << "  \"unsurveyed_every\": " << unsurveyed_every << ",\n";
  if (unsurveyed_every) {
    j << "  \"placement\": {\"unsurveyed_paths\": " << placement.unsurveyed_traces
      << ", \"placed_paths\": " << placement.placed_traces << ", \"placed_nodes\": " << placement_errors.size()
      << ", \"node_error_median_m\": " << JsonNumber(placement_errors.empty() ? std::nan("") : Median(placement_errors))
      << ", \"node_error_p75_m\": " << JsonNumber(placement_errors.empty() ? std::nan("") : Quantile(placement_errors, 0.75))
      << ", \"within_3m\": " << JsonNumber(placement_errors.empty() ? std::nan("")
                                            : double(std::count_if(placement_errors.begin(), placement_errors.end(),
                                                                   [](double e) { return e <= kCorrectRadiusM; })) /
                                                  placement_errors.size())
      << "},\n";
  }
  j << "  \"curve\": [";
  for (size_t i = 0; i < curve.size(); ++i) {
    j << (i ? ",\n" : "\n") << "    {\"tau_divergence\": " << JsonNumber(curve[i].tau)
      << ", \"before\": " << score_json(curve[i].before) << ", \"after\": " << score_json(curve[i].after) << "}";
  }
  j << "\n  ],\n  \"correct_radius_m\": " << kCorrectRadiusM << ",\n  \"meet_radius_m\": " << kMeetRadiusM
    << ",\n  \"odometry\": \"PDR per path (real IMU); ground truth only scores\"\n}\n";
  if (!WriteFileAtomically(json_path, j.str(), &error)) {
    err << "emloc_eval: error: colocation: " << error << "\n";
    return 1;
  }
  if (!plot_path.empty() && !curve.empty()) {
    // Precision and recall against -ln tau, before and after the pose graph (recall is NaN, so
    // not drawn, when no two paths meet).
    std::vector<PlotSeries> series(4);
    const char* names[4] = {"precision, candidates", "precision, after pose graph", "recall, candidates",
                            "recall, after pose graph"};
    for (int i = 0; i < 4; ++i) {
      series[i].label = names[i];
      series[i].rgb = PlotColor(i);
      series[i].markers = true;
    }
    for (const Row& r : curve) {
      const double values[4] = {r.before.precision(), r.after.precision(), recall(r.before), recall(r.after)};
      for (int i = 0; i < 4; ++i) {
        series[i].x.push_back(r.tau);
        series[i].y.push_back(values[i]);
      }
    }
    PlotOptions po;
    po.title = "co-location links over tau: " + floor_dir.filename().string() + " (correct: within 3 m)";
    po.x_label = "-ln tau (accept links with sequence divergence below)";
    po.y_label = "precision / recall";
    po.y_min = 0, po.y_max = 1;
    if (!WritePlotPng(plot_path, po, series, &error)) {
      err << "emloc_eval: error: colocation: " << error << "\n";
      return 1;
    }
  }
  out << "colocation: " << main_row.after.links << " links, precision " << main_row.after.precision() << ", recall "
      << recall(main_row.after) << " (before the pose graph: " << main_row.before.links << " links, precision "
      << main_row.before.precision() << ", recall " << recall(main_row.before) << "); " << json_path.string() << "\n";
  return 0;
}

}  // namespace emloc::eval
