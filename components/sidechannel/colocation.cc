#include "emloc/sidechannel/colocation.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <queue>
#include <stdexcept>
#include <utility>

#include "emloc/core/statistics.h"
#include "emloc/sidechannel/magnetic.h"
#include "emloc/sidechannel/pose_graph.h"
#include "emloc/sidechannel/wifi.h"

namespace emloc::sidechannel {

namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();

// Node id ranges [begin, end) per trace index (BuildRadioGraph appends each trace's nodes in
// walk order; this does not rely on it beyond grouping).
std::vector<std::vector<uint32_t>> NodesByTrace(const RadioGraph& graph) {
  std::vector<std::vector<uint32_t>> by_trace(graph.trace_names.size());
  for (const RadioNode& n : graph.nodes) {
    if (n.trace_index >= by_trace.size()) by_trace.resize(n.trace_index + 1);
    by_trace[n.trace_index].push_back(n.node_id);
  }
  for (auto& nodes : by_trace) {
    std::stable_sort(nodes.begin(), nodes.end(), [&](uint32_t a, uint32_t b) {
      return graph.nodes[a].walked_m < graph.nodes[b].walked_m;
    });
  }
  return by_trace;
}

// Consecutive nodes of one trace, `d` apart in its odometry (frames start unrotated, so the
// displacement is also the from-frame translation); relative rotation held near zero.
PoseGraphEdge OdometryEdge(int from, int to, const Eigen::Vector2d& d, const CoLocationVerifyOptions& options) {
  PoseGraphEdge edge;
  edge.from = from;
  edge.to = to;
  edge.from_from_to = {d.x(), d.y(), 0.0};
  const double sigma = options.odometry_sigma_m + options.odometry_sigma_per_m * d.norm();
  edge.information = Eigen::Vector3d(1.0 / (sigma * sigma), 1.0 / (sigma * sigma), 1e4).asDiagonal();
  return edge;
}

// A co-location link as a switchable "same place" edge: position only; the walkers' headings
// there are unrelated.
PoseGraphEdge SamePlaceEdge(int from, int to, const CoLocationVerifyOptions& options) {
  PoseGraphEdge edge;
  edge.from = from;
  edge.to = to;
  const double info = 1.0 / (options.link_sigma_m * options.link_sigma_m);
  edge.information = Eigen::Vector3d(info, info, 1e-6).asDiagonal();
  edge.switchable = true;
  return edge;
}

// The pose-graph solver settings of a verification (or placement) run.
PoseGraphOptions SolverOptions(const CoLocationVerifyOptions& options) {
  PoseGraphOptions pg;
  pg.switch_prior_sigma = options.switch_prior_sigma;
  pg.max_num_iterations = options.max_num_iterations;
  pg.continuation_stages = options.continuation_stages;
  return pg;
}

// Dense N x N pairwise terms: the fused per-node divergence, symmetrised.
class PairTerms {
 public:
  PairTerms(const RadioGraph& graph, const CoLocationOptions& options) : n_(graph.nodes.size()) {
    std::vector<WifiFingerprint> fingerprints;
    std::vector<std::vector<float>> forward, reverse;
    fingerprints.reserve(n_);
    for (const RadioNode& node : graph.nodes) {
      fingerprints.push_back(node.wifi);
      forward.push_back(node.magnetic);
      reverse.push_back(node.magnetic_reverse);
    }
    WifiLikelihoodOptions wifi_options;
    wifi_options.scale = options.wifi_scale;
    const WifiIndex wifi(std::move(fingerprints), wifi_options);
    DtwOptions dtw;
    dtw.band = options.dtw_band;
    dtw.scale = options.magnetic_scale;
    const MagneticIndex mag_forward(forward, dtw);
    const MagneticIndex mag_reverse(reverse, dtw);

    wifi_.assign(n_ * n_, kInf);
    same_.assign(n_ * n_, kInf);
    opposite_.assign(n_ * n_, kInf);
    std::vector<double> row;
    for (size_t i = 0; i < n_; ++i) {
      wifi.Score(graph.nodes[i].wifi, &row);
      for (size_t j = 0; j < n_; ++j) wifi_[i * n_ + j] = Finite(row[j]);
      mag_forward.Score(forward[i], &row);
      for (size_t j = 0; j < n_; ++j) same_[i * n_ + j] = Finite(row[j]);
      mag_reverse.Score(forward[i], &row);
      for (size_t j = 0; j < n_; ++j) opposite_[i * n_ + j] = Finite(row[j]);
    }
    // Symmetrise (the WiFi divergence and the opposite-direction DTW are not symmetric), and
    // find a neutral magnetic value for nodes without a segment: the median finite DTW.
    std::vector<double> finite_dtw;
    for (size_t i = 0; i < n_; ++i) {
      for (size_t j = i + 1; j < n_; ++j) {
        Symmetrise(&wifi_, i, j);
        Symmetrise(&same_, i, j);
        Symmetrise(&opposite_, i, j);
        if ((i * 131 + j) % 97 == 0 && std::isfinite(same_[i * n_ + j])) finite_dtw.push_back(same_[i * n_ + j]);
      }
    }
    neutral_dtw_ = finite_dtw.empty() ? 0.0 : core::Median(finite_dtw);
    inv_wifi_scale_ = 1.0 / options.wifi_scale;
    inv_magnetic_scale_ = 1.0 / options.magnetic_scale;
  }

  // Fused term of nodes i and j (walking the same or opposite ways); +inf without WiFi.
  double Term(uint32_t i, uint32_t j, bool opposite) const {
    const float w = wifi_[i * n_ + j];
    if (!std::isfinite(w)) return kInf;
    const float m = (opposite ? opposite_ : same_)[i * n_ + j];
    return w * inv_wifi_scale_ + (std::isfinite(m) ? m : neutral_dtw_) * inv_magnetic_scale_;
  }

 private:
  static float Finite(double v) { return std::isfinite(v) ? static_cast<float>(v) : kInf; }
  void Symmetrise(std::vector<float>* m, size_t i, size_t j) const {
    float& a = (*m)[i * n_ + j];
    float& b = (*m)[j * n_ + i];
    float v;
    if (std::isfinite(a) && std::isfinite(b)) {
      v = 0.5f * (a + b);
    } else {
      v = std::isfinite(a) ? a : b;
    }
    a = b = v;
  }

  size_t n_;
  std::vector<float> wifi_, same_, opposite_;
  double neutral_dtw_ = 0.0;
  double inv_wifi_scale_ = 1.0, inv_magnetic_scale_ = 1.0;
};

// D_seq of positions (ia, ib) in traces a, b (indices into the per-trace node lists).
double SequenceDivergence(const PairTerms& terms, const std::vector<uint32_t>& a, const std::vector<uint32_t>& b,
                          int ia, int ib, bool opposite, const CoLocationOptions& options) {
  double sum = 0.0;
  int count = 0;
  const int h = options.sequence_half_length;
  for (int o = -h; o <= h; ++o) {
    const int x = ia + o, y = opposite ? ib - o : ib + o;
    if (x < 0 || y < 0 || x >= static_cast<int>(a.size()) || y >= static_cast<int>(b.size())) continue;
    const double t = terms.Term(a[x], b[y], opposite);
    if (!std::isfinite(t)) continue;
    sum += t;
    ++count;
  }
  return count >= options.min_sequence_terms ? sum / count : std::numeric_limits<double>::infinity();
}

struct Best {
  double divergence = std::numeric_limits<double>::infinity();
  int partner = -1;
  bool opposite = false;
};

// Best partner in `b` for position ia of `a`.
Best BestPartner(const PairTerms& terms, const std::vector<uint32_t>& a, const std::vector<uint32_t>& b, int ia,
                 const CoLocationOptions& options) {
  Best best;
  for (int dir = 0; dir < (options.both_directions ? 2 : 1); ++dir) {
    for (int ib = 0; ib < static_cast<int>(b.size()); ++ib) {
      const double d = SequenceDivergence(terms, a, b, ia, ib, dir == 1, options);
      if (d < best.divergence) best = {d, ib, dir == 1};
    }
  }
  return best;
}

}  // namespace

bool CoLocationOptions::Check(std::string* error) const {
  auto fail = [&](const char* what) {
    if (error) *error = what;
    return false;
  };
  if (!(wifi_scale > 0.0) || !std::isfinite(wifi_scale)) return fail("wifi_scale must be positive and finite");
  if (!(magnetic_scale > 0.0) || !std::isfinite(magnetic_scale)) {
    return fail("magnetic_scale must be positive and finite");
  }
  if (dtw_band < 0) return fail("dtw_band must be >= 0");
  if (sequence_half_length < 0 || sequence_half_length > 50) return fail("sequence_half_length must be in [0, 50]");
  if (min_sequence_terms < 1 || min_sequence_terms > 2 * sequence_half_length + 1) {
    return fail("min_sequence_terms must be in [1, 2 * sequence_half_length + 1]");
  }
  if (std::isnan(max_sequence_divergence)) return fail("max_sequence_divergence must not be NaN");
  return true;
}

bool CoLocationVerifyOptions::Check(std::string* error) const {
  auto fail = [&](const char* what) {
    if (error) *error = what;
    return false;
  };
  for (double v : {link_sigma_m, odometry_sigma_m, switch_prior_sigma}) {
    if (!(v > 0.0) || !std::isfinite(v)) return fail("sigmas must be positive and finite");
  }
  if (!(odometry_sigma_per_m >= 0.0) || !std::isfinite(odometry_sigma_per_m)) {
    return fail("odometry_sigma_per_m must be >= 0 and finite");
  }
  if (!(switch_threshold >= 0.0 && switch_threshold <= 1.0)) return fail("switch_threshold must be in [0, 1]");
  if (max_num_iterations < 1) return fail("max_num_iterations must be >= 1");
  if (continuation_stages < 1) return fail("continuation_stages must be >= 1");
  return true;
}

std::vector<CoLocationLink> FindCoLocationLinks(const RadioGraph& graph, const CoLocationOptions& options) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("CoLocationOptions: " + error);
  std::vector<CoLocationLink> links;
  if (graph.nodes.empty()) return links;
  const PairTerms terms(graph, options);
  const auto by_trace = NodesByTrace(graph);
  const int h = options.sequence_half_length;
  for (size_t ta = 0; ta < by_trace.size(); ++ta) {
    const auto& a = by_trace[ta];
    for (size_t tb = ta + 1; tb < by_trace.size(); ++tb) {
      const auto& b = by_trace[tb];
      if (a.empty() || b.empty()) continue;
      std::vector<Best> best(a.size());
      for (int ia = 0; ia < static_cast<int>(a.size()); ++ia) best[ia] = BestPartner(terms, a, b, ia, options);
      for (int ia = 0; ia < static_cast<int>(a.size()); ++ia) {
        const Best& c = best[ia];
        if (c.partner < 0 || !(c.divergence < options.max_sequence_divergence)) continue;
        // Non-maximum suppression along trace a (ties go to the first).
        bool local_best = true;
        for (int o = -h; o <= h && local_best; ++o) {
          const int x = ia + o;
          if (o == 0 || x < 0 || x >= static_cast<int>(a.size())) continue;
          local_best = best[x].divergence > c.divergence || (best[x].divergence == c.divergence && x > ia);
        }
        if (!local_best) continue;
        // Mutual: a's position must be (within one node) b's best partner back in a.
        const Best back = BestPartner(terms, b, a, c.partner, options);
        if (back.partner < 0 || std::abs(back.partner - ia) > 1) continue;
        links.push_back({a[ia], b[c.partner], c.divergence, c.opposite});
      }
    }
  }
  return links;
}

std::vector<size_t> ConsensusLinks(const RadioGraph& graph, const std::vector<Eigen::Vector2d>& odometry_positions,
                                   const std::vector<CoLocationLink>& links, double radius_m, int min_support) {
  if (odometry_positions.size() != graph.nodes.size()) {
    throw std::invalid_argument("ConsensusLinks: odometry positions do not match the graph's nodes");
  }
  std::map<std::pair<uint32_t, uint32_t>, std::vector<size_t>> by_pair;
  for (size_t k = 0; k < links.size(); ++k) {
    if (links[k].node_a >= graph.nodes.size() || links[k].node_b >= graph.nodes.size()) {
      throw std::invalid_argument("ConsensusLinks: link node id out of range");
    }
    by_pair[{graph.nodes[links[k].node_a].trace_index, graph.nodes[links[k].node_b].trace_index}].push_back(k);
  }
  auto offset = [&](size_t k) {
    return Eigen::Vector2d(odometry_positions[links[k].node_a] - odometry_positions[links[k].node_b]);
  };
  std::vector<size_t> kept;
  for (const auto& [pair, ks] : by_pair) {
    (void)pair;
    for (size_t k : ks) {
      int support = 0;
      for (size_t m : ks) support += m != k && (offset(m) - offset(k)).norm() <= radius_m;
      if (support >= min_support) kept.push_back(k);
    }
  }
  std::sort(kept.begin(), kept.end());
  return kept;
}

CoLocationVerifyResult VerifyCoLocationLinks(const RadioGraph& graph,
                                             const std::vector<Eigen::Vector2d>& odometry_positions,
                                             const std::vector<CoLocationLink>& links,
                                             const CoLocationVerifyOptions& options) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("CoLocationVerifyOptions: " + error);
  const size_t n = graph.nodes.size();
  if (odometry_positions.size() != n) {
    throw std::invalid_argument("VerifyCoLocationLinks: " + std::to_string(odometry_positions.size()) +
                                " odometry positions for " + std::to_string(n) + " nodes");
  }
  for (size_t i = 0; i < n; ++i) {
    if (!odometry_positions[i].allFinite()) {
      throw std::invalid_argument("VerifyCoLocationLinks: non-finite odometry position of node " + std::to_string(i));
    }
  }
  for (const CoLocationLink& l : links) {
    if (l.node_a >= n || l.node_b >= n || l.node_a == l.node_b) {
      throw std::invalid_argument("VerifyCoLocationLinks: link node id out of range");
    }
  }
  const size_t num_traces = std::max<size_t>(graph.trace_names.size(), 1);
  auto trace_of = [&](uint32_t node) { return graph.nodes[node].trace_index; };

  // Connected components of traces joined by links (union-find).
  std::vector<size_t> parent(num_traces);
  std::iota(parent.begin(), parent.end(), 0);
  auto find = [&](size_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  std::vector<std::vector<size_t>> trace_links(num_traces);  // link indices per trace
  for (size_t k = 0; k < links.size(); ++k) {
    const size_t ta = trace_of(links[k].node_a), tb = trace_of(links[k].node_b);
    parent[find(ta)] = find(tb);
    trace_links[ta].push_back(k);
    trace_links[tb].push_back(k);
  }
  std::map<size_t, std::vector<size_t>> components;  // root -> traces with at least one link
  for (size_t t = 0; t < num_traces; ++t) {
    if (!trace_links[t].empty()) components[find(t)].push_back(t);
  }

  CoLocationVerifyResult result;
  result.accepted.assign(links.size(), false);
  result.switches.assign(links.size(), 1.0);
  result.positions = odometry_positions;
  result.components = components.size();

  for (const auto& [root, traces] : components) {
    (void)root;
    // Initial placement: breadth-first from the trace with most links; each newly reached trace
    // is shifted by the median offset of its links to the traces placed so far.
    std::vector<Eigen::Vector2d> offset(num_traces, Eigen::Vector2d::Zero());
    std::vector<bool> placed(num_traces, false);
    const size_t start = *std::max_element(traces.begin(), traces.end(), [&](size_t x, size_t y) {
      return trace_links[x].size() < trace_links[y].size();
    });
    std::queue<size_t> frontier;
    frontier.push(start);
    placed[start] = true;
    while (!frontier.empty()) {
      const size_t t = frontier.front();
      frontier.pop();
      std::map<size_t, std::pair<std::vector<double>, std::vector<double>>> shifts;  // new trace -> dx, dy
      for (size_t k : trace_links[t]) {
        const CoLocationLink& l = links[k];
        const bool t_is_a = trace_of(l.node_a) == t;
        const uint32_t here = t_is_a ? l.node_a : l.node_b, there = t_is_a ? l.node_b : l.node_a;
        const size_t other = trace_of(there);
        if (placed[other]) continue;
        const Eigen::Vector2d d = odometry_positions[here] + offset[t] - odometry_positions[there];
        shifts[other].first.push_back(d.x());
        shifts[other].second.push_back(d.y());
      }
      for (auto& [other, d] : shifts) {
        offset[other] = {core::Median(d.first), core::Median(d.second)};
        placed[other] = true;
        frontier.push(other);
      }
    }

    // The component's nodes, re-indexed.
    std::vector<int> index(n, -1);
    std::vector<uint32_t> nodes;
    std::vector<Pose2d> initial;
    for (size_t t : traces) {
      for (const RadioNode& node : graph.nodes) {
        if (node.trace_index != t) continue;
        index[node.node_id] = static_cast<int>(nodes.size());
        nodes.push_back(node.node_id);
        const Eigen::Vector2d p = odometry_positions[node.node_id] + offset[t];
        initial.push_back({p.x(), p.y(), 0.0});
      }
    }
    std::vector<PoseGraphEdge> edges;
    for (const RadioEdge& e : graph.edges) {
      if (e.from_node >= n || e.to_node >= n || index[e.from_node] < 0 || index[e.to_node] < 0) continue;
      edges.push_back(OdometryEdge(index[e.from_node], index[e.to_node],
                                   odometry_positions[e.to_node] - odometry_positions[e.from_node], options));
    }
    std::vector<size_t> link_of_edge;
    for (size_t t : traces) {
      for (size_t k : trace_links[t]) {
        if (trace_of(links[k].node_a) != t) continue;  // each link once, from its a side
        edges.push_back(SamePlaceEdge(index[links[k].node_a], index[links[k].node_b], options));
        link_of_edge.push_back(k);
      }
    }
    const PoseGraphResult solved = OptimizePoseGraph(initial, edges, SolverOptions(options));
    if (!solved.usable) {
      ++result.unusable_components;
      continue;
    }
    for (size_t i = 0; i < nodes.size(); ++i) result.positions[nodes[i]] = {solved.poses[i].x, solved.poses[i].y};
    for (size_t s = 0; s < link_of_edge.size(); ++s) {
      result.switches[link_of_edge[s]] = solved.switches[s];
      result.accepted[link_of_edge[s]] = solved.switches[s] >= options.switch_threshold;
    }
  }
  return result;
}

bool PlacementOptions::Check(std::string* error) const {
  if (!verify.Check(error)) return false;
  if (min_accepted_links < 1) {
    if (error) *error = "min_accepted_links must be >= 1";
    return false;
  }
  return true;
}

PlacementResult PlaceUnsurveyedTraces(const RadioGraph& graph, const std::vector<CoLocationLink>& links,
                                      const PlacementOptions& options) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("PlacementOptions: " + error);
  const size_t n = graph.nodes.size();
  for (const CoLocationLink& l : links) {
    if (l.node_a >= n || l.node_b >= n || l.node_a == l.node_b) {
      throw std::invalid_argument("PlaceUnsurveyedTraces: link node id out of range");
    }
  }
  const std::vector<std::vector<uint32_t>> by_trace = NodesByTrace(graph);
  PlacementResult result;
  result.positions.reserve(n);
  for (const RadioNode& node : graph.nodes) result.positions.push_back(node.position_m);
  result.placed.assign(by_trace.size(), false);
  result.accepted.assign(links.size(), false);
  // Links of each unsurveyed trace to surveyed nodes.
  std::vector<std::vector<size_t>> trace_links(by_trace.size());
  for (size_t k = 0; k < links.size(); ++k) {
    const RadioNode& a = graph.nodes[links[k].node_a];
    const RadioNode& b = graph.nodes[links[k].node_b];
    if (a.surveyed == b.surveyed) continue;
    trace_links[a.surveyed ? b.trace_index : a.trace_index].push_back(k);
  }
  for (size_t t = 0; t < by_trace.size(); ++t) {
    if (by_trace[t].empty() || graph.nodes[by_trace[t].front()].surveyed) continue;
    ++result.unsurveyed_traces;
    if (trace_links[t].size() < static_cast<size_t>(options.min_accepted_links)) continue;
    // Problem: this trace's nodes first, then the linked surveyed nodes (constant).
    std::map<uint32_t, int> index;
    std::vector<Pose2d> initial;
    std::vector<bool> constant;
    // Each link's node on this trace (first) and on the surveyed one (second).
    auto ends = [&](size_t k) {
      const bool a_here = graph.nodes[links[k].node_a].trace_index == t;
      return a_here ? std::make_pair(links[k].node_a, links[k].node_b) : std::make_pair(links[k].node_b, links[k].node_a);
    };
    std::vector<double> dx, dy;
    for (size_t k : trace_links[t]) {
      const auto [here, there] = ends(k);
      const Eigen::Vector2d d = graph.nodes[there].position_m - graph.nodes[here].position_m;
      dx.push_back(d.x());
      dy.push_back(d.y());
    }
    const Eigen::Vector2d offset(core::Median(dx), core::Median(dy));
    for (uint32_t id : by_trace[t]) {
      index[id] = static_cast<int>(initial.size());
      const Eigen::Vector2d p = graph.nodes[id].position_m + offset;
      initial.push_back({p.x(), p.y(), 0.0});
      constant.push_back(false);
    }
    std::vector<PoseGraphEdge> edges;
    for (size_t i = 0; i + 1 < by_trace[t].size(); ++i) {
      const Eigen::Vector2d d = graph.nodes[by_trace[t][i + 1]].position_m - graph.nodes[by_trace[t][i]].position_m;
      edges.push_back(OdometryEdge(static_cast<int>(i), static_cast<int>(i + 1), d, options.verify));
    }
    for (size_t k : trace_links[t]) {
      const auto [here, there] = ends(k);
      if (!index.count(there)) {
        index[there] = static_cast<int>(initial.size());
        const Eigen::Vector2d& p = graph.nodes[there].position_m;
        initial.push_back({p.x(), p.y(), 0.0});
        constant.push_back(true);
      }
      edges.push_back(SamePlaceEdge(index[here], index[there], options.verify));
    }
    const PoseGraphResult solved = OptimizePoseGraph(initial, edges, SolverOptions(options.verify), &constant);
    if (!solved.usable) continue;
    int on = 0;
    for (size_t s = 0; s < trace_links[t].size(); ++s) {
      const bool accepted = solved.switches[s] >= options.verify.switch_threshold;
      result.accepted[trace_links[t][s]] = accepted;
      on += accepted ? 1 : 0;
    }
    if (on < options.min_accepted_links) {
      for (size_t k : trace_links[t]) result.accepted[k] = false;
      continue;
    }
    for (size_t i = 0; i < by_trace[t].size(); ++i) {
      result.positions[by_trace[t][i]] = {solved.poses[i].x, solved.poses[i].y};
    }
    result.placed[t] = true;
    ++result.placed_traces;
  }
  return result;
}

}  // namespace emloc::sidechannel
