#include "emloc/core/horizontal_frame.h"

#include <cmath>
#include <string>
#include <vector>

#include <gtest/gtest.h>

namespace emloc::core {
namespace {

// Upright COLMAP camera (y down) at `centre`, looking along the world direction `forward`, in a
// world whose up is `up`.
Node UprightNode(uint32_t id, const Eigen::Vector3d& centre, const Eigen::Vector3d& forward,
                 const Eigen::Vector3d& up) {
  Eigen::Matrix3d world_from_camera;
  const Eigen::Vector3d z = forward.normalized();
  const Eigen::Vector3d y = -up.normalized();
  world_from_camera.col(0) = y.cross(z);
  world_from_camera.col(1) = y;
  world_from_camera.col(2) = z;
  Node node;
  node.node_id = id;
  node.world_from_camera = Rigid3d(Eigen::Quaterniond(world_from_camera), centre);
  return node;
}

TEST(HorizontalFrameTest, RecoversUpAxisScaleAndHeadingOfATiltedWorld) {
  // The world is rotated arbitrarily; the walk goes 10 units along `dir`, cameras look along it.
  const Eigen::Matrix3d world_from_true = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  const Eigen::Vector3d up = world_from_true * Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d dir = world_from_true * Eigen::Vector3d(std::cos(0.3), std::sin(0.3), 0.0);
  std::vector<Node> nodes;
  for (uint32_t i = 0; i <= 10; ++i) nodes.push_back(UprightNode(i, Eigen::Vector3d(5, -1, 2) + i * dir, dir, up));
  HorizontalFrame frame;
  std::string error;
  ASSERT_TRUE(EstimateHorizontalFrame(nodes, 2.0, &frame, &error)) << error;
  EXPECT_NEAR(frame.up_in_world().dot(up), 1.0, 1e-9);
  // The walk runs along +x, 2 m per unit: 20 m end to end, centred on the origin.
  const Eigen::Vector2d first = frame.CameraPosition(nodes.front().world_from_camera);
  const Eigen::Vector2d last = frame.CameraPosition(nodes.back().world_from_camera);
  EXPECT_NEAR(last.x() - first.x(), 20.0, 1e-9);
  EXPECT_NEAR(last.y() - first.y(), 0.0, 1e-9);
  EXPECT_NEAR(first.x(), -10.0, 1e-9);
  EXPECT_NEAR(frame.CameraHeading(nodes[3].world_from_camera), 0.0, 1e-9);
  // A camera turned 90 degrees to the left has heading +pi/2 (CCW).
  const Node left = UprightNode(99, nodes[0].world_from_camera.translation, up.cross(dir), up);
  EXPECT_NEAR(frame.CameraHeading(left.world_from_camera), M_PI / 2, 1e-9);
  // Round trip.
  const Eigen::Vector3d p(1.5, -2.0, 0.25);
  EXPECT_LT((frame.ToFloor3(frame.ToWorld(p)) - p).norm(), 1e-12);
}

TEST(HorizontalFrameTest, SingleNodeTakesXFromItsViewingDirection) {
  const Node node = UprightNode(0, Eigen::Vector3d(1, 2, 3), Eigen::Vector3d(0, 1, 0), Eigen::Vector3d::UnitZ());
  HorizontalFrame frame;
  std::string error;
  ASSERT_TRUE(EstimateHorizontalFrame({node}, 1.0, &frame, &error)) << error;
  EXPECT_NEAR(frame.CameraHeading(node.world_from_camera), 0.0, 1e-9);
}

TEST(HorizontalFrameTest, RejectsBadInput) {
  HorizontalFrame frame;
  std::string error;
  EXPECT_FALSE(EstimateHorizontalFrame({}, 1.0, &frame, &error));
  EXPECT_NE(error.find("no nodes"), std::string::npos);
  Node node = UprightNode(0, Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitZ());
  EXPECT_FALSE(EstimateHorizontalFrame({node}, 0.0, &frame, &error));
  EXPECT_FALSE(EstimateHorizontalFrame({node}, std::nan(""), &frame, &error));
  Node upside_down = UprightNode(1, Eigen::Vector3d::UnitX(), Eigen::Vector3d::UnitX(), -Eigen::Vector3d::UnitZ());
  EXPECT_FALSE(EstimateHorizontalFrame({node, upside_down}, 1.0, &frame, &error));
  EXPECT_NE(error.find("down direction"), std::string::npos);
  node.world_from_camera.translation.x() = std::nan("");
  EXPECT_FALSE(EstimateHorizontalFrame({node}, 1.0, &frame, &error));
  EXPECT_NE(error.find("non-finite"), std::string::npos);
}

}  // namespace
}  // namespace emloc::core
