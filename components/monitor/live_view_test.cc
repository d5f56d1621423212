// The live view's documents without DDS: the map geometry in the floor frame, covariance
// ellipses, the state of devices with and without a usable pose, and a page that needs nothing
// from elsewhere.

#include "emloc/monitor/live_view.h"

#include <cmath>
#include <fstream>
#include <regex>

#include <sstream>

#include <gtest/gtest.h>

#include "emloc/core/map_io.h"
#include "emloc/core/synthetic_map.h"
#include "tests/testing/test_env.h"

namespace emloc::monitor {
namespace {

TEST(LiveViewTest, MapGeometryInTheFloorFrame) {
  core::SyntheticMapOptions options;
  options.num_nodes = 30;
  options.num_points = 5000;
  const core::Map map = core::MakeSyntheticMap(options);
  std::string error;
  const std::optional<MapGeometry> g = GeometryOfMap(map, 2.0, 1000, &error);
  ASSERT_TRUE(g) << error;
  ASSERT_EQ(g->nodes_m.size(), map.nodes.size());
  EXPECT_EQ(g->edges.size(), map.edges.size());
  EXPECT_LE(g->points_m.size(), 1000u);
  EXPECT_GE(g->points_m.size(), 900u);
  core::HorizontalFrame frame;
  ASSERT_TRUE(core::EstimateHorizontalFrame(map.nodes, 2.0, &frame, &error));
  for (size_t i = 0; i < map.nodes.size(); ++i) {
    EXPECT_EQ(g->node_ids[i], map.nodes[i].node_id);
    EXPECT_LT((g->nodes_m[i] - frame.CameraPosition(map.nodes[i].world_from_camera)).norm(), 1e-12);
  }
  // The walk is 29 x 0.5 m long in world units; drawn in metres it doubles.
  const double extent = (g->nodes_m.front() - g->nodes_m.back()).norm();
  EXPECT_GT(extent, 20.0);
  EXPECT_NEAR(g->frame.metres_per_unit, 2.0, 0.0);

  // From a file, and a clear error for a file that is not a map.
  testing::TempDir dir;
  ASSERT_TRUE(core::WriteMap(map, dir.path() / "m.emloc", &error)) << error;
  const std::optional<MapGeometry> from_file = MapGeometryFromFile(dir.path() / "m.emloc", 2.0, 0, &error);
  ASSERT_TRUE(from_file) << error;
  EXPECT_TRUE(from_file->points_m.empty());
  EXPECT_NE(from_file->source.find("m.emloc (30 nodes, 5000 points)"), std::string::npos) << from_file->source;
  std::ofstream(dir.path() / "bad.emloc") << "not a map";
  EXPECT_FALSE(MapGeometryFromFile(dir.path() / "bad.emloc", 1.0, 10, &error));
  EXPECT_NE(error.find("bad.emloc"), std::string::npos) << error;
}

// A radio map is in floor metres: drawn where its nodes are (the identity frame), whatever its
// node rotations; read from a stream of its bytes (what a map_server serves) as from its file;
// the revision travels in both documents.
TEST(LiveViewTest, RadioMapFromAStreamIsDrawnWhereItsNodesAre) {
  core::SyntheticMapOptions options;
  options.num_nodes = 12;
  options.num_points = 40;
  core::Map map = core::MakeSyntheticMap(options);
  map.metadata.kind = core::MapKind::kRadio;  // a synthetic map is in metres already
  std::string error;
  std::ostringstream bytes;
  ASSERT_TRUE(core::WriteMap(map, bytes, &error)) << error;
  std::istringstream in(bytes.str());
  std::optional<MapGeometry> g = MapGeometryFromStream(in, "map 'r' of the map_server", 1.0, 10, &error);
  ASSERT_TRUE(g) << error;
  EXPECT_EQ(g->source, "map 'r' of the map_server (12 nodes, 40 points, radio map)");
  ASSERT_EQ(g->nodes_m.size(), 12u);
  for (size_t i = 0; i < map.nodes.size(); ++i) {
    const Eigen::Vector3d& t = map.nodes[i].world_from_camera.translation;
    EXPECT_LT((g->nodes_m[i] - t.head<2>()).norm(), 1e-12) << i;
  }
  EXPECT_TRUE(g->frame.floor_from_world_rotation.isIdentity(0.0));
  g->revision = 7;
  EXPECT_EQ(MapJson(*g)["revision"], 7);
  EXPECT_EQ(StateJson({}, *g, 0, 1.0)["map_revision"], 7);
  std::istringstream broken(bytes.str().substr(0, 100));
  EXPECT_FALSE(MapGeometryFromStream(broken, "map 'r' of the map_server", 1.0, 10, &error));
  EXPECT_NE(error.find("map 'r' of the map_server"), std::string::npos) << error;
}

TEST(LiveViewTest, FloorEllipses) {
  const MapGeometry g = GeometryWithoutMap(2.0);
  // Variances 4 and 1 map units^2 on x and y: 1-sigma 2 and 1 units = 4 and 2 m, along x.
  Eigen::Matrix3d c = Eigen::Vector3d(4.0, 1.0, 9.0).asDiagonal();
  std::optional<FloorEllipse> e = FloorEllipseOf(g.frame, c);
  ASSERT_TRUE(e);
  EXPECT_NEAR(e->major_m, 4.0, 1e-9);
  EXPECT_NEAR(e->minor_m, 2.0, 1e-9);
  EXPECT_NEAR(std::abs(std::sin(e->angle_rad)), 0.0, 1e-9);
  // The same rotated by 30 degrees in the plane.
  const double a = M_PI / 6;
  Eigen::Matrix3d r = Eigen::AngleAxisd(a, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  e = FloorEllipseOf(g.frame, r * c * r.transpose());
  ASSERT_TRUE(e);
  EXPECT_NEAR(e->major_m, 4.0, 1e-9);
  EXPECT_NEAR(std::tan(e->angle_rad), std::tan(a), 1e-9);
  // Unknown (all zero): a point. Not finite or not positive semi-definite: none.
  e = FloorEllipseOf(g.frame, Eigen::Matrix3d::Zero());
  ASSERT_TRUE(e);
  EXPECT_EQ(e->major_m, 0.0);
  Eigen::Matrix3d bad = Eigen::Matrix3d::Identity();
  bad(0, 0) = NAN;
  EXPECT_FALSE(FloorEllipseOf(g.frame, bad));
  bad = Eigen::Vector3d(1.0, -1.0, 1.0).asDiagonal();
  EXPECT_FALSE(FloorEllipseOf(g.frame, bad));
}

TEST(LiveViewTest, StateOfDevicesWithAndWithoutPoses) {
  const MapGeometry g = GeometryWithoutMap(5.0);
  DeviceView ok;
  ok.device_id = "robot1";
  ok.has_pose = true;
  ok.position_in_world = Eigen::Vector3d(1.0, -2.0, 0.5);
  ok.position_covariance_world = Eigen::Matrix3d::Identity() * 0.01;
  ok.pose_stamp_ns = 1766000000123456789LL;  // beyond a double's integers: sent as a string
  ok.pose_received_s = 99.0;
  ok.status = "localized";
  ok.has_fix = true;
  ok.fix_inliers = 42;
  ok.fix_node_ids = {3, 4};
  ok.fix_received_s = 98.0;
  DeviceView none;
  none.device_id = "phone1";
  DeviceView nan = ok;
  nan.device_id = "robot2";
  nan.position_in_world.x() = NAN;
  nan.invalid_poses = 3;
  const core::Json j = StateJson({ok, none, nan}, g, 17, 100.0);
  EXPECT_EQ(j["updates"], 17);
  ASSERT_EQ(j["devices"].size(), 3u);
  const core::Json& d0 = j["devices"][0];
  EXPECT_EQ(d0["device"], "robot1");
  EXPECT_EQ(d0["status"], "localized");
  EXPECT_NEAR(d0["pose"]["floor_m"][0].get<double>(), 5.0, 1e-9);
  EXPECT_NEAR(d0["pose"]["floor_m"][1].get<double>(), -10.0, 1e-9);
  EXPECT_EQ(d0["pose"]["stamp_ns"], "1766000000123456789");
  EXPECT_NEAR(d0["pose"]["age_s"].get<double>(), 1.0, 1e-9);
  EXPECT_NEAR(d0["pose"]["ellipse_m"]["major"].get<double>(), 0.5, 1e-9);
  EXPECT_EQ(d0["last_fix"]["inliers"], 42);
  EXPECT_EQ(d0["last_fix"]["matched_nodes"], core::Json::array({3, 4}));
  EXPECT_TRUE(d0["last_fix"]["nearest_node"].is_null());  // no map nodes
  EXPECT_TRUE(j["devices"][1]["pose"].is_null());
  EXPECT_EQ(j["devices"][1]["pose_problem"], "no pose yet");
  EXPECT_TRUE(j["devices"][1]["last_fix"].is_null());
  EXPECT_TRUE(j["devices"][2]["pose"].is_null());
  EXPECT_EQ(j["devices"][2]["pose_problem"], "last pose not finite");
  EXPECT_EQ(j["devices"][2]["invalid_poses"], 3);
  // The document is valid JSON after a round trip (NaN never reaches it).
  EXPECT_EQ(core::Json::parse(j.dump()), j);
}

TEST(LiveViewTest, FixNamesTheNearestNode) {
  core::SyntheticMapOptions options;
  options.num_nodes = 10;
  options.num_points = 100;
  const core::Map map = core::MakeSyntheticMap(options);
  std::string error;
  const std::optional<MapGeometry> g = GeometryOfMap(map, 1.0, 100, &error);
  ASSERT_TRUE(g) << error;
  DeviceView d;
  d.device_id = "robot1";
  d.has_fix = true;
  d.fix_position_in_world = map.nodes[6].world_from_camera.translation + Eigen::Vector3d(0.05, 0.0, 0.0);
  const core::Json j = StateJson({d}, *g, 1, 0.0);
  EXPECT_EQ(j["devices"][0]["last_fix"]["nearest_node"], map.nodes[6].node_id);
  const core::Json m = MapJson(*g);
  EXPECT_EQ(m["nodes"].size(), 10u);
  EXPECT_EQ(m["edges"].size(), map.edges.size());
}

TEST(LiveViewTest, PageIsSelfContained) {
  const std::string& page = LiveViewPage();
  EXPECT_NE(page.find("state.json"), std::string::npos);
  EXPECT_NE(page.find("map.json"), std::string::npos);
  // Nothing loaded from elsewhere: no src / href attributes, no URL but the SVG namespace.
  EXPECT_FALSE(std::regex_search(page, std::regex("\\s(src|href)\\s*=")));
  const std::regex url("https?://[^\"' ]*");
  for (auto it = std::sregex_iterator(page.begin(), page.end(), url); it != std::sregex_iterator(); ++it) {
    EXPECT_EQ(it->str(), "http://www.w3.org/2000/svg");
  }
  EXPECT_EQ(page.find("import "), std::string::npos);
}

}  // namespace
}  // namespace emloc::monitor
