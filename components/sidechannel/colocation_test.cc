#include "emloc/sidechannel/colocation.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <set>
#include <stdexcept>

#include "tests/testing/test_env.h"

namespace emloc::sidechannel {
namespace {

// A synthetic floor: access points with a log-distance path-loss model, and a smooth magnetic
// magnitude field; walks along polylines sample both with noise. Simulated data (unit test).
struct Floor {
  std::vector<Eigen::Vector2d> aps;
  double Rssi(size_t ap, const Eigen::Vector2d& p) const {
    return -40.0 - 30.0 * std::log10(std::max((aps[ap] - p).norm(), 1.0));
  }
  static double Field(const Eigen::Vector2d& p) {
    return 45.0 + 6.0 * std::sin(0.7 * p.x()) * std::cos(0.5 * p.y()) + 3.0 * std::sin(0.23 * p.x() + 1.0);
  }
};

Floor MakeFloor(std::mt19937* rng) {
  Floor f;
  std::uniform_real_distribution<double> x(-10, 110), y(-10, 70);
  for (int i = 0; i < 60; ++i) f.aps.push_back({x(*rng), y(*rng)});
  return f;
}

// Adds a trace walking from `a` to `b` (1 m node spacing) to `graph`.
void AddWalk(const Floor& floor, const Eigen::Vector2d& a, const Eigen::Vector2d& b, std::mt19937* rng,
             RadioGraph* graph) {
  const uint32_t t = static_cast<uint32_t>(graph->trace_names.size());
  graph->trace_names.push_back("walk" + std::to_string(t));
  std::normal_distribution<double> rssi_noise(0.0, 3.0), mag_noise(0.0, 0.3);
  const int n = static_cast<int>(std::floor((b - a).norm()));
  const Eigen::Vector2d dir = (b - a).normalized();
  for (int i = 0; i <= n; ++i) {
    RadioNode node;
    node.node_id = static_cast<uint32_t>(graph->nodes.size());
    node.trace_index = t;
    node.stamp_ns = int64_t(i) * 1'000'000'000;
    node.walked_m = i;
    node.position_m = a + dir * i;
    for (size_t ap = 0; ap < floor.aps.size(); ++ap) {
      const double r = floor.Rssi(ap, node.position_m) + rssi_noise(*rng);
      if (r > -90.0) node.wifi.aps.push_back({ap + 1, static_cast<float>(r), 16.0f, 1});
    }
    // Look-back and (reversed) look-ahead segments of 10 m at 0.5 m spacing.
    for (int k = 20; k >= 0; --k) {
      const double s = i - 0.5 * k;
      if (s >= 0) node.magnetic.push_back(static_cast<float>(Floor::Field(a + dir * s) + mag_noise(*rng)));
    }
    for (int k = 20; k >= 0; --k) {
      const double s = i + 0.5 * k;
      if (s <= n) node.magnetic_reverse.push_back(static_cast<float>(Floor::Field(a + dir * s) + mag_noise(*rng)));
    }
    for (auto* seg : {&node.magnetic, &node.magnetic_reverse}) {
      if (seg->size() < 6) {
        seg->clear();
        continue;
      }
      double mean = 0;
      for (float v : *seg) mean += v;
      mean /= seg->size();
      for (float& v : *seg) v -= static_cast<float>(mean);
    }
    if (i > 0) graph->edges.push_back({node.node_id - 1, node.node_id, 1.0});
    graph->nodes.push_back(std::move(node));
  }
}

double GroundTruthDistance(const RadioGraph& g, const CoLocationLink& l) {
  return (g.nodes[l.node_a].position_m - g.nodes[l.node_b].position_m).norm();
}

// Whether node `id` has sequence_half_length nodes of its walk on both sides.
bool FullSequence(const RadioGraph& g, uint32_t id, const CoLocationOptions& options) {
  const int h = options.sequence_half_length;
  for (int o : {-h, h}) {
    const int x = static_cast<int>(id) + o;
    if (x < 0 || x >= static_cast<int>(g.nodes.size()) || g.nodes[x].trace_index != g.nodes[id].trace_index) {
      return false;
    }
  }
  return true;
}

TEST(CoLocationTest, LinksWalksThatShareACorridorInEitherDirectionAndNoOthers) {
  std::mt19937 rng(testing::kRandomSeed);
  const Floor floor = MakeFloor(&rng);
  RadioGraph g;
  AddWalk(floor, {0, 0}, {40, 0}, &rng, &g);     // 0: east along the corridor
  AddWalk(floor, {45, 0.5}, {5, 0.5}, &rng, &g);  // 1: the same corridor, westwards
  AddWalk(floor, {10, 0}, {30, 0}, &rng, &g);    // 2: part of it, eastwards
  AddWalk(floor, {0, 60}, {40, 60}, &rng, &g);   // 3: a corridor 60 m away

  CoLocationOptions options;
  options.max_sequence_divergence = 3.0;
  options.sequence_half_length = 3;  // sequences: the walk direction is determined
  options.min_sequence_terms = 4;
  const auto links = FindCoLocationLinks(g, options);
  std::set<std::pair<uint32_t, uint32_t>> pairs;
  int full = 0;
  for (const auto& l : links) {
    const uint32_t ta = g.nodes[l.node_a].trace_index, tb = g.nodes[l.node_b].trace_index;
    EXPECT_LT(ta, tb);
    EXPECT_NE(tb, 3u) << "a link to the far corridor: nodes " << l.node_a << ", " << l.node_b;
    EXPECT_LE(GroundTruthDistance(g, l), 3.0) << "nodes " << l.node_a << ", " << l.node_b;
    // The direction is only determined with a full sequence on both sides (not at walk ends).
    if (FullSequence(g, l.node_a, options) && FullSequence(g, l.node_b, options)) {
      EXPECT_EQ(l.reversed, ta == 1 || tb == 1) << "nodes " << l.node_a << ", " << l.node_b;
      ++full;
    }
    EXPECT_LT(l.divergence, options.max_sequence_divergence);
    pairs.insert({ta, tb});
  }
  EXPECT_GE(full, 3);
  EXPECT_EQ(pairs, (std::set<std::pair<uint32_t, uint32_t>>{{0, 1}, {0, 2}, {1, 2}}));
  // A tighter tau keeps a subset.
  options.max_sequence_divergence = 0.5 * links.front().divergence + 0.5 * links.back().divergence;
  EXPECT_LE(FindCoLocationLinks(g, options).size(), links.size());
}

TEST(CoLocationTest, ThePoseGraphSwitchesOffAWrongLinkAndKeepsTheRight) {
  std::mt19937 rng(testing::kRandomSeed);
  const Floor floor = MakeFloor(&rng);
  RadioGraph g;
  AddWalk(floor, {0, 0}, {40, 0}, &rng, &g);
  AddWalk(floor, {0, 1}, {40, 1}, &rng, &g);
  const uint32_t b0 = g.nodes.size() / 2 + 0;  // first node of walk 1 (both walks have 41 nodes)
  ASSERT_EQ(g.nodes[b0].trace_index, 1u);
  ASSERT_EQ(g.nodes[b0 - 1].trace_index, 0u);
  // Odometry: each walk in its own frame (walk 1 shifted by 100 m, with 3 % scale error).
  std::vector<Eigen::Vector2d> odometry;
  for (const auto& n : g.nodes) {
    odometry.push_back(n.trace_index == 0 ? n.position_m : Eigen::Vector2d(100 + 1.03 * n.walked_m, -20));
  }
  std::vector<CoLocationLink> links;
  for (int i : {5, 15, 25, 35}) links.push_back({uint32_t(i), b0 + uint32_t(i), 0.5, false});
  links.push_back({3, b0 + 33, 0.5, false});  // wrong: 30 m apart
  const auto result = VerifyCoLocationLinks(g, odometry, links, CoLocationVerifyOptions{});
  ASSERT_EQ(result.accepted.size(), links.size());
  EXPECT_EQ(result.components, 1u);
  EXPECT_EQ(result.unusable_components, 0u);
  for (size_t k = 0; k + 1 < links.size(); ++k) EXPECT_TRUE(result.accepted[k]) << "right link " << k;
  EXPECT_FALSE(result.accepted.back()) << "switch " << result.switches.back();
  // Walk 1 now lies along walk 0 (about 1 m apart, as the truth).
  const double d = (result.positions[b0 + 20] - result.positions[20]).norm();
  EXPECT_LT(d, 2.5);
}

TEST(CoLocationTest, PlacesAnUnsurveyedWalkThroughItsLinksAndIgnoresAWrongOne) {
  std::mt19937 rng(testing::kRandomSeed);
  const Floor floor = MakeFloor(&rng);
  RadioGraph g;
  AddWalk(floor, {0, 0}, {40, 0}, &rng, &g);   // surveyed, along x
  AddWalk(floor, {20, 0}, {20, 30}, &rng, &g);  // surveyed, along y
  AddWalk(floor, {0, 1}, {40, 1}, &rng, &g);   // unsurveyed: along walk 0, 1 m north
  const uint32_t u0 = static_cast<uint32_t>(g.nodes.size()) - 41;
  ASSERT_EQ(g.nodes[u0].trace_index, 2u);
  std::vector<Eigen::Vector2d> truth;
  for (RadioNode& n : g.nodes) {
    truth.push_back(n.position_m);
    if (n.trace_index != 2) continue;
    n.surveyed = false;  // its own dead-reckoning frame: shifted, 3 % long
    n.position_m = Eigen::Vector2d(-50 + 1.03 * n.walked_m, 70);
  }
  std::vector<CoLocationLink> links;
  for (uint32_t i : {5u, 15u, 25u, 35u}) links.push_back({i, u0 + i, 1.0, false});
  links.push_back({41 + 25, u0 + 8, 1.0, false});  // wrong: a node of walk 1, 25 m up its corridor
  links.push_back({3, 41 + 10, 1.0, false});       // between two surveyed walks: not used
  const PlacementResult r = PlaceUnsurveyedTraces(g, links, PlacementOptions{});
  EXPECT_EQ(r.unsurveyed_traces, 1u);
  EXPECT_EQ(r.placed_traces, 1u);
  ASSERT_EQ(r.placed.size(), 3u);
  EXPECT_TRUE(r.placed[2]);
  ASSERT_EQ(r.accepted.size(), links.size());
  for (size_t k = 0; k < 4; ++k) EXPECT_TRUE(r.accepted[k]) << "right link " << k;
  EXPECT_FALSE(r.accepted[4]);
  EXPECT_FALSE(r.accepted[5]);
  double worst = 0;
  for (uint32_t i = u0; i < u0 + 41; ++i) worst = std::max(worst, (r.positions[i] - truth[i]).norm());
  EXPECT_LT(worst, 2.0);
  for (uint32_t i = 0; i < u0; ++i) EXPECT_EQ(r.positions[i], g.nodes[i].position_m) << "surveyed node " << i;

  // Too few links: left in its own frame, not placed.
  PlacementOptions strict;
  strict.min_accepted_links = 5;
  const PlacementResult none = PlaceUnsurveyedTraces(g, links, strict);
  EXPECT_EQ(none.placed_traces, 0u);
  EXPECT_EQ(none.positions[u0 + 3], g.nodes[u0 + 3].position_m);
  strict.min_accepted_links = 0;
  EXPECT_THROW(PlaceUnsurveyedTraces(g, links, strict), std::invalid_argument);
  links.push_back({0, static_cast<uint32_t>(g.nodes.size()), 1.0, false});
  EXPECT_THROW(PlaceUnsurveyedTraces(g, links, PlacementOptions{}), std::invalid_argument);
}

TEST(CoLocationTest, RejectsBadInput) {
  RadioGraph g;
  CoLocationOptions bad;
  bad.wifi_scale = 0;
  EXPECT_THROW(FindCoLocationLinks(g, bad), std::invalid_argument);
  bad = {};
  bad.min_sequence_terms = 100;
  std::string error;
  EXPECT_FALSE(bad.Check(&error));
  EXPECT_NE(error.find("min_sequence_terms"), std::string::npos);
  EXPECT_TRUE(FindCoLocationLinks(g, CoLocationOptions{}).empty());

  std::mt19937 rng(testing::kRandomSeed);
  const Floor floor = MakeFloor(&rng);
  AddWalk(floor, {0, 0}, {10, 0}, &rng, &g);
  std::vector<Eigen::Vector2d> odometry(g.nodes.size(), Eigen::Vector2d::Zero());
  EXPECT_THROW(VerifyCoLocationLinks(g, {}, {}, CoLocationVerifyOptions{}), std::invalid_argument);
  odometry[2].x() = std::nan("");
  EXPECT_THROW(VerifyCoLocationLinks(g, odometry, {}, CoLocationVerifyOptions{}), std::invalid_argument);
  odometry[2].x() = 0;
  EXPECT_THROW(VerifyCoLocationLinks(g, odometry, {{0, 999, 1.0, false}}, CoLocationVerifyOptions{}),
               std::invalid_argument);
  const auto none = VerifyCoLocationLinks(g, odometry, {}, CoLocationVerifyOptions{});
  EXPECT_TRUE(none.accepted.empty());
  EXPECT_EQ(none.components, 0u);
}

}  // namespace
}  // namespace emloc::sidechannel
