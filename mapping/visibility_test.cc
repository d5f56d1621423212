// Ray-casting visibility on a synthetic scene with an occluding wall, depth maps rendered
// analytically (no stereo involved): the occlusion rule alone is under test.

#include "emloc/mapping/visibility.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>
#include <set>

#include "tests/testing/test_env.h"

namespace emloc::mapping {
namespace {

// Scene (world frame, map units): a back wall z = 10 and an occluding wall z = 5 covering
// x in [-10, 0] (all y). Cameras look roughly along +z.
constexpr double kBackZ = 10.0;
constexpr double kWallZ = 5.0;
constexpr double kWallXMin = -10.0, kWallXMax = 0.0;

core::Camera TestCamera() {
  core::Camera camera;
  camera.camera_id = 0;
  camera.model = core::CameraModelId::kPinhole;
  camera.width = 200;
  camera.height = 150;
  camera.params = {100.0, 100.0, 100.0, 75.0};
  return camera;
}

// Distance along the unit ray (origin, direction) to the first surface; infinity for none.
double CastRay(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction) {
  double best = std::numeric_limits<double>::infinity();
  if (direction.z() > 1e-12) {
    const double t_wall = (kWallZ - origin.z()) / direction.z();
    const double x = origin.x() + t_wall * direction.x();
    if (t_wall > 0.0 && x >= kWallXMin && x <= kWallXMax) best = t_wall;
    const double t_back = (kBackZ - origin.z()) / direction.z();
    if (t_back > 0.0) best = std::min(best, t_back);
  }
  return best;
}

// The depth map (z in the camera) rendered through each pixel centre.
DepthMap RenderDepth(const core::Node& node, const core::Camera& camera) {
  DepthMap out;
  out.node_id = node.node_id;
  out.camera = camera;
  out.depth = cv::Mat::zeros(static_cast<int>(camera.height), static_cast<int>(camera.width), CV_32F);
  const Eigen::Matrix3d rotation = node.world_from_camera.rotation.toRotationMatrix();
  for (int v = 0; v < out.depth.rows; ++v) {
    for (int u = 0; u < out.depth.cols; ++u) {
      const Eigen::Vector3d ray_in_camera = camera.RayFromImg(Eigen::Vector2d(u + 0.5, v + 0.5));
      const double t = CastRay(node.world_from_camera.translation, rotation * ray_in_camera);
      if (std::isfinite(t)) out.depth.at<float>(v, u) = static_cast<float>(t * ray_in_camera.z());
    }
  }
  return out;
}

// Whether the segment from the camera centre to the point crosses the occluding wall.
bool Occluded(const Eigen::Vector3d& centre, const Eigen::Vector3d& point) {
  const Eigen::Vector3d d = point - centre;
  const double length = d.norm();
  const double t = CastRay(centre, d / length);
  return t < length * (1.0 - 1e-6);
}

core::Node MakeNode(uint32_t id, const Eigen::Vector3d& centre, double yaw_deg) {
  core::Node node;
  node.node_id = id;
  node.trace_id = 0;
  node.frame_index = id;
  node.camera_id = 0;
  node.model_id = 0;
  node.world_from_camera.rotation =
      Eigen::Quaterniond(Eigen::AngleAxisd(yaw_deg * M_PI / 180.0, Eigen::Vector3d::UnitY()));
  node.world_from_camera.translation = centre;
  return node;
}

struct Scene {
  core::Map map;
  // Per node: the points that must be visible (in frustum, in range, unoccluded).
  std::vector<std::set<uint32_t>> expected;
  size_t occluded_in_frustum = 0;
};

// Points on both walls and in free space; a point whose projection lies within 1.5 pixels of a
// wall edge in any view is left out (the pixel grid cannot decide it).
Scene MakeScene(double max_range) {
  Scene scene;
  const core::Camera camera = TestCamera();
  scene.map.cameras.push_back(camera);
  scene.map.traces.push_back({0, "synthetic", true, false, false, false});
  scene.map.models.push_back({0, "synthetic"});
  scene.map.nodes.push_back(MakeNode(0, {0.0, 0.0, 0.0}, 0.0));
  scene.map.nodes.push_back(MakeNode(1, {-4.0, 0.5, 0.0}, 15.0));
  scene.map.nodes.push_back(MakeNode(2, {3.0, -0.5, 1.0}, -20.0));
  std::vector<Eigen::Vector3d> candidates;
  for (double x = -14.8; x <= 14.8; x += 0.4) {
    for (double y = -7.4; y <= 7.4; y += 0.8) {
      candidates.emplace_back(x, y, kBackZ - 0.01);  // on the back wall
      if (x >= kWallXMin && x <= kWallXMax) candidates.emplace_back(x, y, kWallZ - 0.01);
      candidates.emplace_back(x * 0.5, y * 0.5, 7.5);  // in free space between the walls
    }
  }
  auto edge_ambiguous = [&](const core::Node& node, const Eigen::Vector3d& point) {
    const core::Rigid3d camera_from_world = node.world_from_camera.Inverse();
    const auto pixel = camera.ImgFromCam(camera_from_world * point);
    if (!pixel) return false;
    const bool occluded = Occluded(node.world_from_camera.translation, point);
    const Eigen::Matrix3d rotation = node.world_from_camera.rotation.toRotationMatrix();
    const double z = (camera_from_world * point).z();
    for (double du : {-1.5, 0.0, 1.5}) {
      for (double dv : {-1.5, 0.0, 1.5}) {
        // The point moved sideways by 1.5 pixels at its depth.
        const Eigen::Vector3d ray = camera.RayFromImg(*pixel + Eigen::Vector2d(du, dv));
        const Eigen::Vector3d moved =
            node.world_from_camera.translation + rotation * (ray * (z / ray.z()));
        if (Occluded(node.world_from_camera.translation, moved) != occluded) return true;
      }
    }
    return false;
  };
  for (const Eigen::Vector3d& p : candidates) {
    bool ambiguous = false;
    for (const core::Node& n : scene.map.nodes) ambiguous = ambiguous || edge_ambiguous(n, p);
    if (ambiguous) continue;
    core::Point point;
    point.point_id = static_cast<uint32_t>(scene.map.points.size());
    point.point_in_world = p;
    point.track_length = 2;
    scene.map.points.push_back(point);
  }
  scene.expected.resize(scene.map.nodes.size());
  for (size_t i = 0; i < scene.map.nodes.size(); ++i) {
    const core::Node& node = scene.map.nodes[i];
    const core::Rigid3d camera_from_world = node.world_from_camera.Inverse();
    for (const core::Point& p : scene.map.points) {
      const Eigen::Vector3d in_camera = camera_from_world * p.point_in_world;
      const auto pixel = camera.ImgFromCam(in_camera);
      if (!pixel || pixel->x() < 0 || pixel->y() < 0 || pixel->x() >= camera.width ||
          pixel->y() >= camera.height || in_camera.z() > max_range) {
        continue;
      }
      if (Occluded(node.world_from_camera.translation, p.point_in_world)) {
        ++scene.occluded_in_frustum;
      } else {
        scene.expected[i].insert(p.point_id);
      }
    }
  }
  return scene;
}

TEST(Visibility, OccludingWallWithRenderedDepth) {
  Scene scene = MakeScene(50.0);
  ASSERT_GT(scene.map.points.size(), 500u);
  ASSERT_GT(scene.occluded_in_frustum, 200u);  // the wall really hides points
  std::vector<DepthMap> depth;
  for (const core::Node& n : scene.map.nodes) depth.push_back(RenderDepth(n, TestCamera()));
  VisibilityOptions options;
  options.max_range = 50.0;
  options.depth_tolerance = 0.01;
  const VisibilityStats stats = RayCastVisibility(&scene.map, depth, options);
  EXPECT_EQ(stats.nodes_with_depth, 3u);
  EXPECT_EQ(stats.rejected_no_depth, 0u);
  EXPECT_EQ(stats.rejected_occluded, scene.occluded_in_frustum);
  for (size_t i = 0; i < scene.map.nodes.size(); ++i) {
    const core::Node& node = scene.map.nodes[i];
    const std::set<uint32_t> got(node.visible_point_ids.begin(), node.visible_point_ids.end());
    for (uint32_t id : got) {
      EXPECT_TRUE(scene.expected[i].count(id))
          << "node " << i << ": occluded or out-of-frustum point " << id << " at "
          << scene.map.points[id].point_in_world.transpose() << " marked visible";
    }
    for (uint32_t id : scene.expected[i]) {
      EXPECT_TRUE(got.count(id)) << "node " << i << ": unoccluded point " << id << " at "
                                 << scene.map.points[id].point_in_world.transpose()
                                 << " not marked visible";
    }
  }
  std::string error;
  EXPECT_TRUE(scene.map.Validate(&error)) << error;
}

TEST(Visibility, RangeLimitsCandidates) {
  // Range 7: only points nearer than the free-space layer at z = 7.5 can be visible.
  Scene scene = MakeScene(7.0);
  std::vector<DepthMap> depth;
  for (const core::Node& n : scene.map.nodes) depth.push_back(RenderDepth(n, TestCamera()));
  VisibilityOptions options;
  options.max_range = 7.0;
  RayCastVisibility(&scene.map, depth, options);
  for (size_t i = 0; i < scene.map.nodes.size(); ++i) {
    const std::set<uint32_t> got(scene.map.nodes[i].visible_point_ids.begin(),
                                 scene.map.nodes[i].visible_point_ids.end());
    EXPECT_EQ(got, scene.expected[i]) << "node " << i;
    const core::Rigid3d camera_from_world = scene.map.nodes[i].world_from_camera.Inverse();
    for (uint32_t id : got) {
      EXPECT_LE((camera_from_world * scene.map.points[id].point_in_world).z(), 7.0);
    }
  }
}

TEST(Visibility, SfmObservationsStayAndHolesUseNearbySfm) {
  Scene scene = MakeScene(50.0);
  // Nearest nodes: 0 <-> 2 (3.2 apart), 1 -> 0 (4.0). Node 0 has no depth map; node 2's depth map
  // is all holes; node 2 sees ten points in SfM.
  std::vector<uint32_t> seen_by_2;
  for (uint32_t id : scene.expected[2]) {
    if (seen_by_2.size() < 10) seen_by_2.push_back(id);
  }
  ASSERT_EQ(seen_by_2.size(), 10u);
  scene.map.nodes[2].visible_point_ids = seen_by_2;
  // An occluded point in node 0's view, observed by node 0 itself in SfM, stays visible.
  uint32_t own = core::kInvalidId;
  for (const core::Point& p : scene.map.points) {
    if (p.point_in_world.z() > 9.0 && p.point_in_world.x() > -9.0 &&
        Occluded(scene.map.nodes[0].world_from_camera.translation, p.point_in_world)) {
      own = p.point_id;
      break;
    }
  }
  ASSERT_NE(own, core::kInvalidId);
  scene.map.nodes[0].visible_point_ids = {own};
  std::vector<DepthMap> depth = {RenderDepth(scene.map.nodes[1], TestCamera()),
                                 RenderDepth(scene.map.nodes[2], TestCamera())};
  depth[1].depth.setTo(0.0f);
  VisibilityOptions options;
  options.max_range = 50.0;
  options.sfm_neighbor_nodes = 1;
  const VisibilityStats stats = RayCastVisibility(&scene.map, depth, options);
  EXPECT_EQ(stats.nodes_with_depth, 2u);
  EXPECT_GT(stats.rejected_no_depth, 0u);
  EXPECT_GT(stats.added_by_sfm_neighbors, 0u);
  const auto& v0 = scene.map.nodes[0].visible_point_ids;
  EXPECT_TRUE(std::binary_search(v0.begin(), v0.end(), own));
  // Node 0 (no depth map): exactly its own observation plus what its nearest node's SfM saw and
  // lies in its frustum.
  std::set<uint32_t> expected0 = {own};
  const core::Rigid3d cam0 = scene.map.nodes[0].world_from_camera.Inverse();
  for (uint32_t id : seen_by_2) {
    const auto pixel = TestCamera().ImgFromCam(cam0 * scene.map.points[id].point_in_world);
    if (pixel && pixel->x() >= 0 && pixel->y() >= 0 && pixel->x() < 200 && pixel->y() < 150) {
      expected0.insert(id);
    }
  }
  EXPECT_GT(expected0.size(), 1u);
  EXPECT_EQ(std::set<uint32_t>(v0.begin(), v0.end()), expected0);
  // Node 2 (all holes): its own observations, plus at most the one point node 0 saw.
  const auto& v2 = scene.map.nodes[2].visible_point_ids;
  for (uint32_t id : seen_by_2) EXPECT_TRUE(std::binary_search(v2.begin(), v2.end(), id));
  EXPECT_LE(v2.size(), seen_by_2.size() + 1);
  // Node 1 (a full depth map) is unaffected by the SfM rule: exactly the unoccluded points.
  const auto& v1 = scene.map.nodes[1].visible_point_ids;
  EXPECT_EQ(std::set<uint32_t>(v1.begin(), v1.end()), scene.expected[1]);
}

TEST(Visibility, RejectsInconsistentInput) {
  Scene scene = MakeScene(50.0);
  DepthMap wrong = RenderDepth(scene.map.nodes[0], TestCamera());
  wrong.node_id = 99;
  EXPECT_THROW(RayCastVisibility(&scene.map, {wrong}, VisibilityOptions{}), std::invalid_argument);
  DepthMap small = RenderDepth(scene.map.nodes[0], TestCamera());
  small.depth = cv::Mat::zeros(10, 10, CV_32F);
  EXPECT_THROW(RayCastVisibility(&scene.map, {small}, VisibilityOptions{}), std::invalid_argument);
  VisibilityOptions bad;
  bad.depth_tolerance = -1.0;
  std::string error;
  EXPECT_FALSE(bad.Check(&error));
  EXPECT_NE(error.find("depth_tolerance"), std::string::npos);
  EXPECT_THROW(RayCastVisibility(&scene.map, {}, bad), std::invalid_argument);
}

}  // namespace
}  // namespace emloc::mapping
