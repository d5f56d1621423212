#include "emloc/core/map.h"

#include <gtest/gtest.h>

#include <cmath>

#include "emloc/core/synthetic_map.h"

namespace emloc::core {
namespace {

SyntheticMapOptions SmallOptions() {
  SyntheticMapOptions options;
  options.num_nodes = 10;
  options.num_points = 1500;
  options.num_traces = 2;
  return options;
}

TEST(Map, SyntheticMapIsValidAndDeterministic) {
  const Map map = MakeSyntheticMap(SmallOptions());
  std::string error;
  ASSERT_TRUE(map.Validate(&error)) << error;
  EXPECT_EQ(map.nodes.size(), 10u);
  EXPECT_EQ(map.points.size(), 1500u);
  EXPECT_EQ(map.edges.size(), 9u);
  EXPECT_EQ(map.traces.size(), 2u);
  EXPECT_EQ(map.fingerprints.size(), 19u);              // one per node and per edge
  EXPECT_EQ(map.edges[4].kind, EdgeKind::kCoLocation);  // node 4 ends trace 0
  EXPECT_EQ(map.edges[3].kind, EdgeKind::kOdometry);
  EXPECT_TRUE(map == MakeSyntheticMap(SmallOptions()));
  SyntheticMapOptions other = SmallOptions();
  other.seed += 1;
  EXPECT_FALSE(map == MakeSyntheticMap(other));
  for (uint32_t i : {0u, 700u, 1499u})
    EXPECT_EQ(map.points[i], MakeSyntheticPoint(SmallOptions(), i));
}

TEST(Map, SyntheticVisiblePointsProjectIntoTheirNode) {
  const Map map = MakeSyntheticMap(SmallOptions());
  const Camera& camera = map.cameras.at(0);
  for (const Node& node : map.nodes) {
    ASSERT_FALSE(node.visible_point_ids.empty());
    const Rigid3d camera_from_world = node.world_from_camera.Inverse();
    for (uint32_t id : node.visible_point_ids) {
      const auto pixel = camera.ImgFromCam(camera_from_world * map.points.at(id).point_in_world);
      ASSERT_TRUE(pixel.has_value());
      EXPECT_GE(pixel->x(), 0.0);
      EXPECT_LT(pixel->x(), 640.0);
      EXPECT_GE(pixel->y(), 0.0);
      EXPECT_LT(pixel->y(), 480.0);
    }
  }
  // Relative edge poses chain the node poses.
  for (const Edge& edge : map.edges) {
    const Rigid3d predicted = map.nodes[edge.from_node_id].world_from_camera * edge.from_from_to;
    EXPECT_TRUE(ApproxEqual(predicted, map.nodes[edge.to_node_id].world_from_camera, 1e-9, 1e-9));
  }
}

TEST(Map, ValidateReportsEachKindOfProblem) {
  const Map good = MakeSyntheticMap(SmallOptions());
  std::string error;
  struct Case {
    const char* expected;
    void (*mutate)(Map*);
  };
  const Case cases[] = {
      {"duplicate node id 1", [](Map* m) { m->nodes[2].node_id = 1; }},
      {"duplicate point id", [](Map* m) { m->points[5].point_id = m->points[4].point_id; }},
      {"visible point 999999 does not exist",
       [](Map* m) { m->nodes[0].visible_point_ids.push_back(999999); }},
      {"camera 7 does not exist", [](Map* m) { m->nodes[3].camera_id = 7; }},
      {"trace 9 does not exist", [](Map* m) { m->nodes[3].trace_id = 9; }},
      {"node 77 does not exist", [](Map* m) { m->edges[0].to_node_id = 77; }},
      {"world_from_camera is not finite",
       [](Map* m) { m->nodes[1].world_from_camera.translation.y() = std::nan(""); }},
      {"not a unit quaternion",
       [](Map* m) { m->nodes[1].world_from_camera.rotation.coeffs() *= 1.1; }},
      {"position is not finite", [](Map* m) { m->points[3].point_in_world.z() = INFINITY; }},
      {"information matrix is not symmetric", [](Map* m) { m->edges[1].information(0, 5) = 3.0; }},
      {"BoW word ids not strictly increasing",
       [](Map* m) { std::swap(m->fingerprints[0].bow[0], m->fingerprints[0].bow[1]); }},
      {"units must be", [](Map* m) { m->metadata.units = "ft"; }},
      {"reserved", [](Map* m) { m->points[0].point_id = kInvalidId; }},
      {"owner does not exist", [](Map* m) { m->fingerprints[0].owner_id = 12345; }},
  };
  for (const Case& c : cases) {
    Map map = good;
    c.mutate(&map);
    error.clear();
    EXPECT_FALSE(map.Validate(&error)) << c.expected;
    EXPECT_NE(error.find(c.expected), std::string::npos)
        << "expected \"" << c.expected << "\", got \"" << error << "\"";
  }
}

TEST(Map, SummaryCounts) {
  const Map map = MakeSyntheticMap(SmallOptions());
  const MapSummary summary = Summarize(map);
  EXPECT_EQ(summary.num_nodes, 10u);
  EXPECT_EQ(summary.num_points, 1500u);
  EXPECT_EQ(summary.num_edges, 9u);
  EXPECT_EQ(summary.num_traces, 2u);
  EXPECT_EQ(summary.num_models, 1u);
  EXPECT_EQ(summary.scale_source, ScaleSource::kGroundTruth);
  double visible = 0;
  for (const Node& n : map.nodes) visible += n.visible_point_ids.size();
  EXPECT_DOUBLE_EQ(summary.mean_visible_points_per_node, visible / 10.0);
  EXPECT_GT(summary.mean_visible_points_per_node, 50.0);
}

TEST(Map, RemoveNodesTakesTheirEdgesAndFingerprintsAndKeepsTheMapValid) {
  Map map = MakeSyntheticMap(SmallOptions());
  const size_t edges = map.edges.size(), fingerprints = map.fingerprints.size(), points = map.points.size();
  const uint32_t gone = map.nodes[4].node_id;
  size_t touching = 0;
  for (const Edge& e : map.edges) touching += (e.from_node_id == gone || e.to_node_id == gone) ? 1 : 0;
  ASSERT_GT(touching, 0u);
  EXPECT_EQ(RemoveNodes(&map, {gone, 999999}), 1u);  // an absent id is ignored
  EXPECT_EQ(map.nodes.size(), 9u);
  EXPECT_EQ(map.FindNode(gone), nullptr);
  EXPECT_EQ(map.edges.size(), edges - touching);
  EXPECT_LT(map.fingerprints.size(), fingerprints);  // the node's and its edges'
  EXPECT_EQ(map.points.size(), points);
  for (const Fingerprint& f : map.fingerprints) {
    if (f.owner == FingerprintOwner::kNode) {
      EXPECT_NE(f.owner_id, gone);
    }
  }
  std::string error;
  EXPECT_TRUE(map.Validate(&error)) << error;
  EXPECT_EQ(RemoveNodes(&map, {}), 0u);
}

TEST(Map, NamesAndMacs) {
  EXPECT_EQ(ScaleSourceName(ScaleSource::kPdr), "pdr");
  EXPECT_EQ(*ScaleSourceFromName("known_distance"), ScaleSource::kKnownDistance);
  EXPECT_FALSE(ScaleSourceFromName("bogus").has_value());
  EXPECT_EQ(*MacFromString("AA:bb:0c:00:ff:01"), 0xAABB0C00FF01ull);
  EXPECT_EQ(MacToString(0xAABB0C00FF01ull), "aa:bb:0c:00:ff:01");
  EXPECT_EQ(*MacFromString("aa-bb-0c-00-ff-01"), 0xAABB0C00FF01ull);
  EXPECT_FALSE(MacFromString("aa:bb:0c:00:ff").has_value());
  EXPECT_FALSE(MacFromString("aa:bb:0c:00:ff:0g").has_value());
}

TEST(SyntheticMap, OptionsCheck) {
  SyntheticMapOptions options;
  std::string error;
  EXPECT_TRUE(options.Check(&error));
  options.num_traces = options.num_nodes + 1;
  EXPECT_FALSE(options.Check(&error));
  EXPECT_THROW(MakeSyntheticMap(options), std::invalid_argument);
}

}  // namespace
}  // namespace emloc::core
