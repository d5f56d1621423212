// Trajectories from points, from a map's nodes and from a real COLMAP model; bad inputs rejected
// with a clear message.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "emloc/core/map_io.h"
#include "emloc/core/synthetic_map.h"
#include "emloc/simulation/test_maps.h"
#include "emloc/simulation/trajectory.h"
#include "tests/testing/test_env.h"

namespace emloc::simulation {
namespace {

core::Map StraightMap(int nodes, double spacing_units, const std::string& units) {
  return testing_maps::StraightWalkMap(nodes, spacing_units, units);
}

TEST(TrajectoryTest, FromPointsHasLengthTimesAndHeading) {
  const Trajectory t = TrajectoryFromPoints({{0, 0}, {10, 0}, {10, 5}}, 1.25);
  EXPECT_NEAR(t.LengthM(), 15.0, 1e-9);
  EXPECT_NEAR(t.DurationS(), 12.0, 1e-9);
  EXPECT_NEAR(t.At(4.0).position_m.x(), 5.0, 1e-9);
  EXPECT_NEAR(t.At(4.0).heading_rad, 0.0, 1e-9);
  EXPECT_NEAR(t.At(11.0).heading_rad, M_PI / 2, 1e-9);
  EXPECT_NEAR(t.DistanceAt(10.0), 12.5, 1e-9);
  EXPECT_NEAR(t.PositionAtDistance(12.5).y(), 2.5, 1e-9);
}

TEST(TrajectoryTest, FromMapInMetresAndWithAGivenScale) {
  std::string error;
  const core::Map metres = StraightMap(21, 0.5, "m");
  TrajectoryOptions options;
  options.walk_speed_mps = 1.0;
  auto t = TrajectoryFromMap(metres, options, &error);
  ASSERT_TRUE(t) << error;
  EXPECT_NEAR(t->LengthM(), 10.0, 0.05);
  EXPECT_NEAR(t->DurationS(), 10.0, 0.05);
  EXPECT_NE(t->scale_note().find("metres"), std::string::npos);
  // Camera looks along the walk: heading equals the direction of travel (+x of the floor frame).
  for (const auto& p : t->poses()) EXPECT_NEAR(std::cos(p.heading_rad), 1.0, 1e-3);
  EXPECT_EQ(t->poses()[3].image_name, "frame00004.jpg");

  // Arbitrary units: metres_per_unit is required, then scales the path.
  const core::Map sfm = StraightMap(21, 0.1, "unknown");
  EXPECT_FALSE(TrajectoryFromMap(sfm, options, &error));
  EXPECT_NE(error.find("metres_per_unit is required"), std::string::npos) << error;
  options.metres_per_unit = 5.0;
  t = TrajectoryFromMap(sfm, options, &error);
  ASSERT_TRUE(t) << error;
  EXPECT_NEAR(t->LengthM(), 10.0, 0.05);
  EXPECT_NE(t->scale_note().find("assumed 5 metres per map unit"), std::string::npos) << t->scale_note();
}

TEST(TrajectoryTest, BadInputsAreRejectedWithAClearMessage) {
  std::string error;
  EXPECT_THROW(TrajectoryFromPoints({}, 1.0), std::invalid_argument);
  try {
    Trajectory(std::vector<TrajectoryPose>{}, core::HorizontalFrame{}, "x");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("empty trajectory"), std::string::npos);
  }
  EXPECT_THROW(TrajectoryFromPoints({{0, 0}, {std::nan(""), 1}}, 1.0), std::invalid_argument);
  std::vector<TrajectoryPose> nan_pose(2);
  nan_pose[1].time_s = 1.0;
  nan_pose[1].position_m.x() = std::nan("");
  EXPECT_THROW(Trajectory(nan_pose, core::HorizontalFrame{}, "x"), std::invalid_argument);

  core::Map empty;
  EXPECT_FALSE(TrajectoryFromMap(empty, {}, &error));
  EXPECT_NE(error.find("empty trajectory"), std::string::npos) << error;
  core::Map map = StraightMap(5, 1.0, "m");
  map.nodes[2].world_from_camera.translation.y() = std::nan("");
  EXPECT_FALSE(TrajectoryFromMap(map, {}, &error));
  EXPECT_NE(error.find("non-finite pose"), std::string::npos) << error;
  TrajectoryOptions options;
  options.metres_per_unit = -1.0;
  EXPECT_FALSE(TrajectoryFromMap(StraightMap(5, 1.0, "m"), options, &error));
  EXPECT_NE(error.find("metres_per_unit must be > 0"), std::string::npos) << error;
  options = TrajectoryOptions{};
  options.walk_speed_mps = 0.0;
  EXPECT_FALSE(TrajectoryFromMap(StraightMap(5, 1.0, "m"), options, &error));
  EXPECT_NE(error.find("walk_speed_mps"), std::string::npos) << error;
  EXPECT_FALSE(TrajectoryFromColmapModel("/nonexistent/model", {1.0}, &error));
}

// The real COLMAP reference of the corridor walk (500 frames): ordered by name, a path of the
// expected length under an assumed scale, mostly forward-looking camera.
TEST(TrajectoryTest, FromTheRealCorridorReferenceModel) {
  EMLOC_REQUIRE_SHARED_DATA("corridor/floor1_reference/sparse");
  std::string error;
  TrajectoryOptions options;
  options.metres_per_unit = 1.0;
  const auto t = TrajectoryFromColmapModel(testing::SharedDataDir() / "corridor/floor1_reference/sparse", options, &error);
  ASSERT_TRUE(t) << error;
  EXPECT_EQ(t->poses().size(), 500u);
  for (size_t i = 1; i < t->poses().size(); ++i) EXPECT_LT(t->poses()[i - 1].image_name, t->poses()[i].image_name);
  EXPECT_GT(t->LengthM(), 0.0);
  ASSERT_FALSE(t->cameras().empty());
  // The camera mostly looks along the walk: heading vs direction of travel over 10-frame chords.
  int agree = 0, total = 0;
  for (size_t i = 10; i < t->poses().size(); i += 10) {
    const Eigen::Vector2d d = (t->poses()[i].position_m - t->poses()[i - 10].position_m).head<2>();
    if (d.norm() < 1e-6) continue;
    ++total;
    const double h = t->poses()[i - 5].heading_rad;
    if (d.normalized().dot(Eigen::Vector2d(std::cos(h), std::sin(h))) > 0.7) ++agree;
  }
  EXPECT_GT(agree, 0.7 * total) << agree << "/" << total;
}

}  // namespace
}  // namespace emloc::simulation

namespace emloc::simulation {
namespace {

// The bundled reference (frames 1-40) walked in the bundled corridor map's frame: the map's own
// frames (odd ones) land on their nodes, so every frame's ground truth is in map coordinates.
TEST(TrajectoryTest, ReferenceModelAlignedToTheMapLandsOnTheSharedNodes) {
  const auto dir = testing::SourceDir() / "data/sample/corridor_floor1";
  std::string error;
  const std::optional<core::Map> map = core::ReadMap(dir / "corridor_map.emloc", &error);
  ASSERT_TRUE(map) << error;
  TrajectoryOptions options;
  options.metres_per_unit = 5.0;
  core::Sim3d map_from_model;
  const auto walk = TrajectoryFromColmapModelInMap(dir / "reference", *map, options, &error, &map_from_model);
  ASSERT_TRUE(walk) << error;
  ASSERT_EQ(walk->poses().size(), 40u);
  std::vector<double> residual_m;
  for (const TrajectoryPose& pose : walk->poses()) {
    for (const core::Node& node : map->nodes) {
      if (node.image_name != pose.image_name) continue;
      const Eigen::Vector3d node_floor = walk->frame().ToFloor3(node.world_from_camera.translation);
      residual_m.push_back((node_floor - pose.position_m).norm());
    }
  }
  ASSERT_EQ(residual_m.size(), 20u);  // frames 1, 3, ..., 39
  std::sort(residual_m.begin(), residual_m.end());
  std::printf("aligned reference vs map nodes: median %.3f m, max %.3f m (scale %.4f)\n", residual_m[10],
              residual_m.back(), map_from_model.scale);
  EXPECT_LT(residual_m[10], 0.1);
  // A reference sharing no image with the map cannot be aligned.
  core::Map other = *map;
  for (core::Node& n : other.nodes) n.image_name = "other_" + n.image_name;
  EXPECT_FALSE(TrajectoryFromColmapModelInMap(dir / "reference", other, options, &error));
  EXPECT_NE(error.find("in common"), std::string::npos) << error;
}

}  // namespace
}  // namespace emloc::simulation
