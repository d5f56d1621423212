// Dense stereo on rendered images of a textured slanted plane (exact depth known), for
// horizontal and vertical baselines, plus neighbour selection and input checks.

#include "emloc/mapping/dense_stereo.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <iostream>
#include <sstream>
#include <random>

#include "emloc/core/map_io.h"
#include "emloc/core/statistics.h"
#include "tools/map/map_cli.h"
#include "emloc/mapping/mapping_pipeline.h"
#include "tests/testing/test_env.h"

namespace emloc::mapping {
namespace {

// The plane z = kPlaneZ + kSlope * x (world frame), textured over x, y in [-kHalf, kHalf].
constexpr double kPlaneZ = 8.0;
constexpr double kSlope = 0.25;
constexpr double kHalf = 12.0;

core::Camera TestCamera() {
  core::Camera camera;
  camera.camera_id = 0;
  camera.model = core::CameraModelId::kSimpleRadial;
  camera.width = 480;
  camera.height = 360;
  camera.params = {420.0, 240.0, 180.0, 0.0};
  return camera;
}

cv::Mat Texture() {
  cv::Mat noise(1024, 1024, CV_8U);
  cv::RNG rng(static_cast<uint64_t>(testing::kRandomSeed));
  rng.fill(noise, cv::RNG::UNIFORM, 0, 256);
  cv::Mat smooth;
  cv::GaussianBlur(noise, smooth, cv::Size(0, 0), 1.5);
  cv::normalize(smooth, smooth, 0, 255, cv::NORM_MINMAX);
  return smooth;
}

// Depth of the plane along the ray through the pixel centre, and the texture coordinate there.
bool Intersect(const core::Node& node, const core::Camera& camera, double u, double v,
               double* depth, cv::Point2f* texel) {
  const Eigen::Vector3d ray = camera.RayFromImg(Eigen::Vector2d(u + 0.5, v + 0.5));
  const Eigen::Vector3d d = node.world_from_camera.rotation * ray;
  const Eigen::Vector3d o = node.world_from_camera.translation;
  // o.z + t d.z = kPlaneZ + kSlope (o.x + t d.x)
  const double denominator = d.z() - kSlope * d.x();
  if (std::abs(denominator) < 1e-9) return false;
  const double t = (kPlaneZ + kSlope * o.x() - o.z()) / denominator;
  if (!(t > 0.0)) return false;
  const Eigen::Vector3d p = o + t * d;
  if (std::abs(p.x()) > kHalf || std::abs(p.y()) > kHalf) return false;
  *depth = t * ray.z();
  *texel = cv::Point2f(static_cast<float>((p.x() + kHalf) / (2 * kHalf) * 1023.0),
                       static_cast<float>((p.y() + kHalf) / (2 * kHalf) * 1023.0));
  return true;
}

cv::Mat Render(const core::Node& node, const core::Camera& camera, const cv::Mat& texture) {
  cv::Mat map_x(static_cast<int>(camera.height), static_cast<int>(camera.width), CV_32F,
                cv::Scalar(-1.0f));
  cv::Mat map_y = map_x.clone();
  for (int v = 0; v < map_x.rows; ++v) {
    for (int u = 0; u < map_x.cols; ++u) {
      double depth;
      cv::Point2f t;
      if (Intersect(node, camera, u, v, &depth, &t)) {
        map_x.at<float>(v, u) = t.x;
        map_y.at<float>(v, u) = t.y;
      }
    }
  }
  cv::Mat image;
  cv::remap(texture, image, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
  return image;
}

core::Node MakeNode(uint32_t id, const Eigen::Vector3d& centre) {
  core::Node node;
  node.node_id = id;
  node.frame_index = id;
  node.camera_id = 0;
  node.image_name = "view" + std::to_string(id) + ".png";
  node.world_from_camera.translation = centre;
  return node;
}

// Nodes at `centres` looking along +z, SfM points on the plane seen by all of them.
core::Map MakeMap(const std::vector<Eigen::Vector3d>& centres) {
  core::Map map;
  map.cameras.push_back(TestCamera());
  map.traces.push_back({0, "synthetic", true, false, false, false});
  map.models.push_back({0, "synthetic"});
  for (size_t i = 0; i < centres.size(); ++i) {
    map.nodes.push_back(MakeNode(static_cast<uint32_t>(i), centres[i]));
  }
  for (double x = -3.0; x <= 3.0; x += 1.0) {
    for (double y = -2.0; y <= 2.0; y += 1.0) {
      core::Point p;
      p.point_id = static_cast<uint32_t>(map.points.size());
      p.point_in_world = Eigen::Vector3d(x, y, kPlaneZ + kSlope * x);
      map.points.push_back(p);
    }
  }
  for (core::Node& n : map.nodes) {
    for (const core::Point& p : map.points) n.visible_point_ids.push_back(p.point_id);
  }
  return map;
}

struct DepthErrors {
  double coverage = 0.0;
  double median_relative = 1.0;
  double p95_relative = 1.0;
};

DepthErrors Compare(const core::Map& map, const DepthMap& depth) {
  DepthErrors out;
  const core::Node& node = map.nodes[depth.node_id];
  std::vector<double> errors;
  for (int v = 0; v < depth.depth.rows; ++v) {
    for (int u = 0; u < depth.depth.cols; ++u) {
      const float d = depth.depth.at<float>(v, u);
      if (d <= 0.0f) continue;
      double truth;
      cv::Point2f t;
      if (!Intersect(node, depth.camera, u, v, &truth, &t)) {
        errors.push_back(1.0);
        continue;
      }
      errors.push_back(std::abs(d - truth) / truth);
    }
  }
  out.coverage = depth.Coverage();
  if (errors.empty()) return out;
  std::sort(errors.begin(), errors.end());
  out.median_relative = errors[errors.size() / 2];
  out.p95_relative = errors[errors.size() * 95 / 100];
  return out;
}

class DenseStereoPlane : public ::testing::TestWithParam<int> {};

TEST_P(DenseStereoPlane, RecoversRenderedDepth) {
  // 0: neighbours left and right; 1: above and below (vertical rectification); 2: ahead and
  // behind (forward motion: no rectifiable pair, the plane sweep takes over).
  Eigen::Vector3d step = Eigen::Vector3d::Zero();
  step[GetParam()] = 0.8;
  const bool sweep = GetParam() == 2;
  core::Map map = MakeMap({Eigen::Vector3d::Zero(), step, -step});
  const cv::Mat texture = Texture();
  testing::TempDir dir;
  for (const core::Node& n : map.nodes) {
    ASSERT_TRUE(cv::imwrite((dir.path() / n.image_name).string(), Render(n, TestCamera(), texture)));
  }
  DenseStereoOptions options;
  options.max_width = 240;
  options.min_shared_points = 10;
  EXPECT_EQ(SelectStereoNeighbors(map, map.nodes[0], options).size(), sweep ? 0u : 2u);
  EXPECT_EQ(SelectSweepNeighbors(map, map.nodes[0], options).size(), 2u);
  DenseStereoStats stats;
  std::vector<std::string> lines;
  const std::vector<DepthMap> depth = ComputeDepthMaps(
      map, [&](const core::Node& n) { return dir.path() / n.image_name; }, options, &stats,
      [&](const std::string& line) { lines.push_back(line); });
  EXPECT_FALSE(lines.empty());
  ASSERT_EQ(depth.size(), 3u) << (stats.warnings.empty() ? "" : stats.warnings[0]);
  EXPECT_EQ(stats.depth_maps, 3u);
  EXPECT_EQ(stats.images_unreadable, 0u);
  EXPECT_EQ(stats.nodes_plane_sweep, sweep ? 3u : 0u);
  for (const DepthMap& d : depth) {
    EXPECT_EQ(d.plane_sweep, sweep);
    EXPECT_EQ(d.camera.width, 240u);
    EXPECT_EQ(d.camera.height, 180u);
    const DepthErrors e = Compare(map, d);
    std::cout << "node " << d.node_id << ": coverage " << e.coverage << ", median relative error "
              << e.median_relative << ", p95 " << e.p95_relative << "\n";
    // The sweep has no depth near the epipole (image centre) and 64 discrete planes.
    EXPECT_GT(e.coverage, sweep ? 0.2 : 0.3) << "node " << d.node_id;
    EXPECT_LT(e.median_relative, sweep ? 0.02 : 0.01) << "node " << d.node_id;
    EXPECT_LT(e.p95_relative, sweep ? 0.08 : 0.05) << "node " << d.node_id;
  }
}

INSTANTIATE_TEST_SUITE_P(Baselines, DenseStereoPlane, ::testing::Values(0, 1, 2));

// `emloc_map densify` end to end on the rendered scene: images in WS/images/<trace>/, a map with
// SfM visibility in, a map with ray-cast visibility out (every node gains the plane points in its
// frustum), the statistics in the output and in `info`.
TEST(DenseStereo, DensifyCommandAddsVisiblePoints) {
  core::Map map = MakeMap({Eigen::Vector3d::Zero(), {0.8, 0, 0}, {-0.8, 0, 0}, {0, 0, 0.8}});
  // Denser points on the plane; SfM saw only the first 35 (the MakeMap grid).
  for (double x = -4.0; x <= 4.0; x += 0.25) {
    for (double y = -2.5; y <= 2.5; y += 0.25) {
      core::Point p;
      p.point_id = static_cast<uint32_t>(map.points.size());
      p.point_in_world = Eigen::Vector3d(x, y, kPlaneZ + kSlope * x);
      map.points.push_back(p);
    }
  }
  map.metadata.provenance.tool = "emloc_map";
  map.metadata.provenance.tool_version = "0.1.0 (graph: COLMAP SfM; visibility: SfM observations)";
  std::string error;
  ASSERT_TRUE(map.Validate(&error)) << error;
  testing::TempDir dir;
  const auto ws = dir.path() / "ws";
  std::filesystem::create_directories(ws / "images" / "synthetic");
  const cv::Mat texture = Texture();
  for (const core::Node& n : map.nodes) {
    ASSERT_TRUE(cv::imwrite((ws / "images" / "synthetic" / n.image_name).string(),
                            Render(n, TestCamera(), texture)));
  }
  const auto in = dir.path() / "in.emloc";
  const auto out_map = dir.path() / "out.emloc";
  ASSERT_TRUE(core::WriteMap(map, in, &error)) << error;
  const std::vector<std::string> args = {"emloc_map", "densify", "--map", in.string(),
                                         "--workspace", ws.string(), "--out", out_map.string(),
                                         "--dense-width", "240", "--colmap",
                                         (dir.path() / "no_colmap").string()};
  std::vector<const char*> argv;
  for (const std::string& a : args) argv.push_back(a.c_str());
  std::ostringstream out, err;
  ASSERT_EQ(RunMapCli(static_cast<int>(argv.size()), argv.data(), out, err), 0) << err.str();
  EXPECT_NE(out.str().find("[dense] done: 4/4 depth maps"), std::string::npos) << out.str();
  EXPECT_NE(out.str().find("[visibility] mean visible points per node: SfM 35.0"), std::string::npos)
      << out.str();
  const auto densified = core::ReadMap(out_map, &error);
  ASSERT_TRUE(densified) << error;
  EXPECT_NE(densified->metadata.provenance.tool_version.find(kRayCastMarker), std::string::npos);
  for (const core::Node& node : densified->nodes) {
    const core::Rigid3d camera_from_world = node.world_from_camera.Inverse();
    size_t in_frustum = 0;
    for (const core::Point& p : densified->points) {
      const auto pixel = TestCamera().ImgFromCam(camera_from_world * p.point_in_world);
      if (pixel && pixel->x() >= 2 && pixel->y() >= 2 && pixel->x() < 478 && pixel->y() < 358) {
        ++in_frustum;
      }
    }
    // Nothing occludes the plane: nearly all in-frustum points are visible (depth-map holes at
    // the borders and near the forward node's epipole fall back to the SfM rule).
    EXPECT_GT(node.visible_point_ids.size(), 35u + (in_frustum - 35) / 2) << node.image_name;
    EXPECT_LE(node.visible_point_ids.size(), in_frustum + 2) << node.image_name;
  }
  // A second densify is refused.
  const std::vector<std::string> again = {"emloc_map", "densify", "--map", out_map.string(),
                                          "--workspace", ws.string(), "--out",
                                          (dir.path() / "again.emloc").string()};
  argv.clear();
  for (const std::string& a : again) argv.push_back(a.c_str());
  std::ostringstream out2, err2;
  EXPECT_EQ(RunMapCli(static_cast<int>(argv.size()), argv.data(), out2, err2), 1);
  EXPECT_NE(err2.str().find("already has ray-cast visibility"), std::string::npos) << err2.str();
}

TEST(DenseStereo, NeighbourSelectionAvoidsForwardMotionAndFarViews) {
  // Node 1 sideways (good), node 2 straight ahead (forward motion), node 3 far sideways (angle
  // 2 atan(20 / 16) > 40 deg), node 4 sideways but in another model.
  core::Map map = MakeMap({Eigen::Vector3d::Zero(), {0.8, 0, 0}, {0, 0, 1.0}, {20, 0, 0},
                           {-0.8, 0, 0}});
  map.models.push_back({1, "other"});
  map.nodes[4].model_id = 1;
  DenseStereoOptions options;
  options.min_shared_points = 10;
  EXPECT_EQ(SelectStereoNeighbors(map, map.nodes[0], options), std::vector<uint32_t>{1});
  options.min_shared_points = 100;  // more than the 35 shared points
  EXPECT_TRUE(SelectStereoNeighbors(map, map.nodes[0], options).empty());
}

TEST(DenseStereo, UnreadableImagesAndBadOptions) {
  core::Map map = MakeMap({Eigen::Vector3d::Zero(), {0.8, 0, 0}});
  testing::TempDir dir;  // no images written
  DenseStereoStats stats;
  const auto depth = ComputeDepthMaps(
      map, [&](const core::Node& n) { return dir.path() / n.image_name; }, DenseStereoOptions{},
      &stats);
  EXPECT_TRUE(depth.empty());
  EXPECT_EQ(stats.images_unreadable, 2u);
  ASSERT_FALSE(stats.warnings.empty());
  EXPECT_NE(stats.warnings[0].find("view"), std::string::npos) << stats.warnings[0];

  std::string reason;
  const cv::Mat wrong_size(10, 10, CV_8U, cv::Scalar(0));
  EXPECT_FALSE(ComputeDepthMap(map, map.nodes[0], wrong_size, {&map.nodes[1]}, {wrong_size},
                               DenseStereoOptions{}, &reason));
  EXPECT_NE(reason.find("view0.png"), std::string::npos) << reason;
  EXPECT_THROW(ComputeDepthMap(map, map.nodes[0], wrong_size, {}, {}, DenseStereoOptions{},
                               &reason),
               std::invalid_argument);
  DenseStereoOptions bad;
  bad.sgbm_block_size = 4;
  std::string error;
  EXPECT_FALSE(bad.Check(&error));
  EXPECT_NE(error.find("block"), std::string::npos);
}

TEST(DenseStereo, OpenCvIntrinsicsShiftThePixelConvention) {
  core::Camera camera = TestCamera();
  camera.params[3] = 0.1;
  cv::Mat k, d;
  OpenCvIntrinsics(camera, 0.5, 0.5, &k, &d);
  EXPECT_DOUBLE_EQ(k.at<double>(0, 0), 210.0);
  EXPECT_DOUBLE_EQ(k.at<double>(0, 2), 119.5);
  EXPECT_DOUBLE_EQ(k.at<double>(1, 2), 89.5);
  EXPECT_DOUBLE_EQ(d.at<double>(0, 0), 0.1);
}

}  // namespace
}  // namespace emloc::mapping
