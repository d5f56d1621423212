#pragma once

// The horizontal floor frame of a 3D map: where the 2D side-channel world (PDR
// steps, WiFi and magnetic fields, the particle filter) meets the 6-DoF map.
//
// A camera map from SfM has an arbitrary rotation and, when monocular, an
// arbitrary scale. For a walk with the camera held or mounted upright, "up" is
// the mean of the cameras' -y axes (COLMAP cameras: x right, y down, z forward).
// The floor frame has its origin at the mean camera centre, z = up, x = the
// principal direction of the centres in the horizontal plane (the walk's main
// direction; the sign makes the first node's x smaller than the last node's),
// y = z × x, and lengths in metres through `metres_per_unit`.
//
//   HorizontalFrame frame;
//   if (!EstimateHorizontalFrame(map.nodes, metres_per_unit, &frame, &error)) ...
//   Eigen::Vector2d xy_m = frame.ToFloor(node.world_from_camera.Inverse().translation);
//
// Pure value type; no map access after construction.

#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "emloc/core/geometry.h"
#include "emloc/core/map.h"

namespace emloc::core {

struct HorizontalFrame {
  // Rows: the floor frame's x, y, z (up) axes in world coordinates.
  Eigen::Matrix3d floor_from_world_rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d origin_in_world = Eigen::Vector3d::Zero();
  double metres_per_unit = 1.0;

  // Floor coordinates (metres) of a world point: x, y in the plane, z the height.
  Eigen::Vector3d ToFloor3(const Eigen::Vector3d& point_in_world) const;
  Eigen::Vector2d ToFloor(const Eigen::Vector3d& point_in_world) const { return ToFloor3(point_in_world).head<2>(); }
  // World point of floor coordinates (metres).
  Eigen::Vector3d ToWorld(const Eigen::Vector3d& point_in_floor_m) const;
  // Heading (rad, CCW from the floor's +x) of a camera's viewing direction (its z axis) projected
  // onto the floor; `world_from_camera` as stored in map nodes.
  double CameraHeading(const Rigid3d& world_from_camera) const;
  // Camera centre of a node's pose in floor coordinates (metres).
  Eigen::Vector2d CameraPosition(const Rigid3d& world_from_camera) const;
  Eigen::Vector3d up_in_world() const { return floor_from_world_rotation.row(2).transpose(); }
};

// Estimates the frame from the nodes' poses. False with *error when there are no nodes, a pose is
// not finite, metres_per_unit is not positive and finite, or the cameras' y axes cancel out (no
// consistent up direction). A single node (or centres on one spot) takes x from its viewing direction.
bool EstimateHorizontalFrame(const std::vector<Node>& nodes, double metres_per_unit, HorizontalFrame* frame,
                             std::string* error);

}  // namespace emloc::core
