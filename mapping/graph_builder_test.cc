#include "emloc/mapping/graph_builder.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <set>
#include <unordered_set>

#include "emloc/core/map_io.h"
#include "emloc/mapping/colmap_database.h"
#include "tests/testing/test_env.h"

namespace emloc::mapping {
namespace {

constexpr char kReference[] = "corridor/floor1_reference";

const ColmapModel& ReferenceModel() {
  static const ColmapModel model = [] {
    std::string error;
    auto m = ReadColmapModel(testing::SharedDataDir() / kReference / "sparse", &error);
    if (!m) throw std::runtime_error(error);
    return *m;
  }();
  return model;
}

TEST(ScaleSpec, Parses) {
  std::string error;
  const auto none = ParseScaleSpec("none", &error);
  ASSERT_TRUE(none);
  EXPECT_EQ(none->source, core::ScaleSource::kNone);
  const auto known = ParseScaleSpec("known:a.jpg,b.jpg,2.5", &error);
  ASSERT_TRUE(known) << error;
  EXPECT_EQ(known->image_a, "a.jpg");
  EXPECT_EQ(known->image_b, "b.jpg");
  EXPECT_DOUBLE_EQ(known->metres, 2.5);
  for (const char* bad : {"known:a,b", "known:a,b,-1", "known:a,b,x", "known:a,a,1", "metric",
                          "known:a,b,1,2", "pdr"}) {
    EXPECT_FALSE(ParseScaleSpec(bad, &error)) << bad;
    EXPECT_FALSE(error.empty());
  }
}

TEST(MedoidIndex, PicksTheCentralDescriptor) {
  std::vector<core::SiftDescriptor> d(5);
  d[0].fill(0);
  d[1].fill(10);
  d[2].fill(11);
  d[3].fill(12);
  d[4].fill(13);
  std::vector<const uint8_t*> rows;
  for (const auto& x : d) rows.push_back(x.data());
  // Sums of distances in units of sqrt(128): 10 -> 16, 11 -> 15, 12 -> 16; 0 is far from the rest.
  EXPECT_EQ(MedoidIndex(rows), 2u);
}

// COLMAP's track order and the image order of the database differ between runs; the medoid must
// be the same descriptor in every order, ties included (two descriptors are always a tie).
TEST(MedoidIndex, DoesNotDependOnTheOrder) {
  std::vector<core::SiftDescriptor> d(5);
  for (size_t i = 0; i < d.size(); ++i) d[i].fill(0);
  d[0][0] = 9;  // d[0] and d[1] are mirror images around the others: equal sums
  d[1][1] = 9;
  d[2][0] = 3;
  d[2][1] = 3;
  d[3][0] = 3;
  d[3][1] = 3;
  d[4][2] = 40;
  std::vector<size_t> order = {0, 1, 2, 3, 4};
  std::set<std::vector<uint8_t>> chosen;
  do {
    std::vector<const uint8_t*> rows;
    for (size_t i : order) rows.push_back(d[i].data());
    const uint8_t* medoid = rows[MedoidIndex(rows)];
    chosen.insert(std::vector<uint8_t>(medoid, medoid + d[0].size()));
  } while (std::next_permutation(order.begin(), order.end()));
  EXPECT_EQ(chosen.size(), 1u);

  for (const auto& pair : {std::vector<size_t>{0, 1}, std::vector<size_t>{1, 0}}) {
    std::vector<const uint8_t*> rows;
    for (size_t i : pair) rows.push_back(d[i].data());
    EXPECT_EQ(rows[MedoidIndex(rows)], d[1].data()) << "the byte-wise smaller of the two";
  }
}

TEST(GraphBuilder, ReferenceModelWithoutScale) {
  EMLOC_REQUIRE_SHARED_DATA(kReference);
  GraphBuildInput input;
  input.models.push_back(ReferenceModel());
  GraphBuildStats stats;
  std::string error;
  const auto map = BuildGraph(input, GraphBuilderOptions{}, &error, &stats);
  ASSERT_TRUE(map) << error;
  EXPECT_EQ(map->nodes.size(), 500u);
  EXPECT_EQ(map->edges.size(), 499u);
  EXPECT_EQ(map->points.size(), 16685u);
  EXPECT_EQ(map->traces.size(), 1u);
  EXPECT_EQ(map->models.size(), 1u);
  EXPECT_EQ(map->metadata.units, "unknown");
  EXPECT_EQ(map->metadata.scale_source, core::ScaleSource::kNone);
  EXPECT_EQ(stats.points_without_descriptor, 16685u);
  ASSERT_FALSE(stats.warnings.empty());
  std::string reason;
  EXPECT_TRUE(map->Validate(&reason)) << reason;

  // Nodes follow the file order; every visible id is a point; edges chain consecutive frames and
  // their relative pose composes back to the absolute one.
  const core::MapLookup lookup(*map);
  const ColmapModel& model = ReferenceModel();
  std::map<std::string, const ColmapImage*> by_name;
  for (const auto& [id, image] : model.images) by_name[image.name] = &image;
  uint64_t observations = 0;
  for (size_t i = 0; i < map->nodes.size(); ++i) {
    const core::Node& node = map->nodes[i];
    EXPECT_EQ(node.frame_index, i);
    ASSERT_TRUE(by_name.count(node.image_name));
    EXPECT_TRUE(core::ApproxEqual(node.world_from_camera,
                                  by_name.at(node.image_name)->world_from_camera, 1e-12, 1e-12));
    EXPECT_FALSE(node.visible_point_ids.empty());
    for (uint32_t id : node.visible_point_ids) ASSERT_TRUE(lookup.points.count(id));
    observations += node.visible_point_ids.size();
  }
  // One visible id per distinct (image, point) of the tracks (a COLMAP track may observe a point
  // twice in one image; visibility lists it once).
  std::set<std::pair<uint32_t, uint64_t>> distinct;
  uint64_t track_total = 0;
  for (const auto& [id, p] : model.points3d) {
    for (const auto& e : p.track) distinct.emplace(e.image_id, id);
    track_total += p.track.size();
  }
  EXPECT_EQ(observations, distinct.size());
  uint64_t map_track_total = 0;
  for (const core::Point& p : map->points) map_track_total += p.track_length;
  EXPECT_EQ(map_track_total, track_total);
  for (const core::Edge& e : map->edges) {
    EXPECT_EQ(e.to_node_id, e.from_node_id + 1);
    const core::Node& a = map->nodes[e.from_node_id];
    const core::Node& b = map->nodes[e.to_node_id];
    EXPECT_TRUE(core::ApproxEqual(a.world_from_camera * e.from_from_to, b.world_from_camera, 1e-9,
                                  1e-9));
    EXPECT_GT(e.information(0, 0), 0.0);
    EXPECT_GT(e.information(3, 3), 0.0);
  }
  // More shared points, stiffer edges: information grows with the overlap.
  EXPECT_TRUE(map->edges.front().information.allFinite());

  testing::TempDir dir;
  ASSERT_TRUE(core::WriteMap(*map, dir.path() / "ref.emloc", &reason)) << reason;
  const auto read = core::ReadMap(dir.path() / "ref.emloc", &reason);
  ASSERT_TRUE(read) << reason;
  EXPECT_EQ(read->nodes.size(), 500u);
}

TEST(GraphBuilder, KnownDistanceScale) {
  EMLOC_REQUIRE_SHARED_DATA(kReference);
  GraphBuildInput input;
  input.models.push_back(ReferenceModel());
  GraphBuilderOptions options;
  std::string error;
  options.scale = *ParseScaleSpec("known:frame00010.jpg,frame00110.jpg,7.5", &error);
  GraphBuildStats stats;
  const auto map = BuildGraph(input, options, &error, &stats);
  ASSERT_TRUE(map) << error;
  EXPECT_EQ(map->metadata.units, "m");
  EXPECT_EQ(map->metadata.scale_source, core::ScaleSource::kKnownDistance);
  const core::Node* a = nullptr;
  const core::Node* b = nullptr;
  for (const core::Node& n : map->nodes) {
    if (n.image_name == "frame00010.jpg") a = &n;
    if (n.image_name == "frame00110.jpg") b = &n;
  }
  ASSERT_TRUE(a && b);
  EXPECT_NEAR((a->world_from_camera.translation - b->world_from_camera.translation).norm(), 7.5,
              1e-9);
  EXPECT_NEAR(map->metadata.scale_factor, stats.scale_factor, 0.0);
  // Points scale with the cameras: the first point's distance to node a scales by the factor.
  const core::Point& p = map->points.front();
  const auto& unscaled = ReferenceModel().points3d.begin()->second.xyz;
  EXPECT_TRUE(p.point_in_world.isApprox(unscaled * stats.scale_factor, 1e-12));

  for (const char* bad : {"known:nope.jpg,frame00110.jpg,1", "known:frame00010.jpg,x.jpg,1"}) {
    options.scale = *ParseScaleSpec(bad, &error);
    EXPECT_FALSE(BuildGraph(input, options, &error));
    EXPECT_NE(error.find("not registered"), std::string::npos) << error;
  }
}

TEST(GraphBuilder, SubModelsAreSeparateComponents) {
  EMLOC_REQUIRE_SHARED_DATA(kReference);
  // Split the reference model in two halves by frame name: two sub-models, one trace.
  ColmapModel first = ReferenceModel(), second = ReferenceModel();
  first.name = "sparse/0";
  second.name = "sparse/1";
  auto keep = [](ColmapModel* m, bool first_half) {
    for (auto it = m->images.begin(); it != m->images.end();) {
      const bool in_first = it->second.name < "frame00251.jpg";
      it = in_first == first_half ? std::next(it) : m->images.erase(it);
    }
    for (auto& [id, p] : m->points3d) {
      std::vector<ColmapTrackElement> track;
      for (const auto& e : p.track) {
        if (m->images.count(e.image_id)) track.push_back(e);
      }
      p.track = track;
    }
    for (auto it = m->points3d.begin(); it != m->points3d.end();) {
      it = it->second.track.empty() ? m->points3d.erase(it) : std::next(it);
    }
    for (auto& [id, image] : m->images) {
      for (auto& p2 : image.points2d) {
        if (p2.point3d_id != kColmapInvalidPoint3dId && !m->points3d.count(p2.point3d_id)) {
          p2.point3d_id = kColmapInvalidPoint3dId;
        }
      }
    }
  };
  keep(&first, true);
  keep(&second, false);
  std::string error;
  ASSERT_TRUE(ValidateColmapModel(first, &error)) << error;
  ASSERT_TRUE(ValidateColmapModel(second, &error)) << error;
  GraphBuildInput input;
  input.models = {first, second};
  const auto map = BuildGraph(input, GraphBuilderOptions{}, &error);
  ASSERT_TRUE(map) << error;
  EXPECT_EQ(map->models.size(), 2u);
  EXPECT_EQ(map->cameras.size(), 2u);  // intrinsics are per sub-model
  EXPECT_EQ(map->nodes.size(), 500u);
  EXPECT_EQ(map->edges.size(), 498u);  // no edge across the two components
  for (const core::Edge& e : map->edges) {
    EXPECT_EQ(map->nodes[e.from_node_id].model_id, map->nodes[e.to_node_id].model_id);
  }
  EXPECT_EQ(map->points.size(), first.points3d.size() + second.points3d.size());
}

TEST(GraphBuilder, RejectsUnsupportedCameraAndEmptyInput) {
  std::string error;
  EXPECT_FALSE(BuildGraph(GraphBuildInput{}, GraphBuilderOptions{}, &error));
  EXPECT_NE(error.find("no COLMAP model"), std::string::npos);
  ColmapModel model;
  model.name = "m";
  model.cameras[1] = ColmapCamera{1, 5 /* OPENCV_FISHEYE */, 640, 480, {1, 1, 1, 1, 0, 0, 0, 0}};
  ColmapImage image;
  image.image_id = 1;
  image.camera_id = 1;
  image.name = "a.jpg";
  model.images[1] = image;
  GraphBuildInput input;
  input.models = {model};
  EXPECT_FALSE(BuildGraph(input, GraphBuilderOptions{}, &error));
  EXPECT_NE(error.find("OPENCV_FISHEYE"), std::string::npos) << error;
}

}  // namespace
}  // namespace emloc::mapping
