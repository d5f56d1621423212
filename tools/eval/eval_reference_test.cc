// emloc_eval reference on the bundled corridor reference (40 real COLMAP cameras): a map of the
// same cameras under a similarity, with two adjacent cameras displaced (as a misregistered pair
// of a real build), keeps its frame: the two are the outliers and the only cameras over 1 % of the
// extent; the others are exact. Bad input gives one line.

#include <algorithm>
#include <fstream>

#include <Eigen/Geometry>
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "emloc/core/map_io.h"
#include "emloc/mapping/reference_poses.h"
#include "emloc/simulation/test_maps.h"
#include "tests/testing/test_env.h"
#include "tools/eval/eval_cli.h"

namespace emloc::eval {
namespace {

namespace fs = std::filesystem;

TEST(EvalReferenceTest, TwoDisplacedCamerasAreTheOutliersAndTheRestAreExact) {
  testing::TempDir tmp;
  std::string error;
  const fs::path reference = testing::SourceDir() / "data/sample/corridor_floor1/reference";
  const auto poses = mapping::ReadReferencePoses(reference, &error);
  ASSERT_TRUE(poses) << error;
  ASSERT_EQ(poses->size(), 40u);
  // map = s R reference + t, cameras 20 and 21 moved 80 % of the way to the walk's far end.
  const double s = 3.0;
  const Eigen::Matrix3d r = Eigen::AngleAxisd(0.4, Eigen::Vector3d(0.2, 1.0, 0.3).normalized()).toRotationMatrix();
  const Eigen::Vector3d t(5.0, -2.0, 1.0);
  core::Map map = simulation::testing_maps::StraightWalkMap(40, 0.4, "unknown");
  size_t i = 0;
  Eigen::Vector3d far_end = Eigen::Vector3d::Zero();
  for (const auto& [name, world_from_camera] : *poses) far_end = world_from_camera.translation;
  for (const auto& [name, world_from_camera] : *poses) {
    core::Node& n = map.nodes[i];
    n.image_name = name;
    Eigen::Vector3d c = world_from_camera.translation;
    if (i == 20 || i == 21) c += 0.8 * (far_end - c);
    n.world_from_camera.translation = s * (r * c) + t;
    n.world_from_camera.rotation = Eigen::Quaterniond(r) * world_from_camera.rotation;
    ++i;
  }
  const fs::path map_path = tmp.path() / "map.emloc", json = tmp.path() / "r.json";
  ASSERT_TRUE(core::WriteMap(map, map_path, &error)) << error;
  std::string out, err;
  ASSERT_EQ(RunEvalCommand("reference",
                           {"--map", map_path.string(), "--reference", reference.string(), "--json", json.string()},
                           &out, &err),
            0)
      << err;
  std::ifstream in(json);
  const auto report = nlohmann::json::parse(in);
  EXPECT_EQ(report["shared_cameras"], 40);
  EXPECT_EQ(report["alignment"]["inliers"], 38) << out;
  ASSERT_EQ(report["alignment"]["outliers"].size(), 2u);
  EXPECT_EQ(report["alignment"]["outliers"][0], map.nodes[20].image_name);
  EXPECT_EQ(report["alignment"]["outliers"][1], map.nodes[21].image_name);
  EXPECT_NEAR(report["alignment"]["scale"].get<double>(), 1.0 / s, 1e-6);
  EXPECT_EQ(report["cameras_over_bound"], 2) << out;
  EXPECT_GT(report["max_error_rel"].get<double>(), 0.1);
  EXPECT_LT(report["median_error_rel"].get<double>(), 1e-6);
  EXPECT_NE(out.find("38/40 inliers"), std::string::npos) << out;

  // A map sharing no camera with the reference, and a missing reference: one line, exit 1.
  for (core::Node& n : map.nodes) n.image_name = "other_" + n.image_name;
  ASSERT_TRUE(core::WriteMap(map, map_path, &error)) << error;
  EXPECT_EQ(RunEvalCommand("reference", {"--map", map_path.string(), "--reference", reference.string()}, &out, &err), 1);
  EXPECT_NE(err.find("0 of the map's 40 cameras are in the reference"), std::string::npos) << err;
  EXPECT_EQ(RunEvalCommand("reference", {"--map", map_path.string(), "--reference", (tmp.path() / "none").string()},
                           &out, &err),
            1);
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
}

}  // namespace
}  // namespace emloc::eval
