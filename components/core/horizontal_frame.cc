#include "emloc/core/horizontal_frame.h"

#include <cmath>

#include <Eigen/Eigenvalues>

namespace emloc::core {

Eigen::Vector3d HorizontalFrame::ToFloor3(const Eigen::Vector3d& point_in_world) const {
  return metres_per_unit * (floor_from_world_rotation * (point_in_world - origin_in_world));
}

Eigen::Vector3d HorizontalFrame::ToWorld(const Eigen::Vector3d& point_in_floor_m) const {
  return origin_in_world + floor_from_world_rotation.transpose() * (point_in_floor_m / metres_per_unit);
}

double HorizontalFrame::CameraHeading(const Rigid3d& world_from_camera) const {
  const Eigen::Vector3d forward_in_world = world_from_camera.rotation * Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d f = floor_from_world_rotation * forward_in_world;
  return std::atan2(f.y(), f.x());
}

Eigen::Vector2d HorizontalFrame::CameraPosition(const Rigid3d& world_from_camera) const {
  return ToFloor(world_from_camera.translation);
}

bool EstimateHorizontalFrame(const std::vector<Node>& nodes, double metres_per_unit, HorizontalFrame* frame,
                             std::string* error) {
  if (nodes.empty()) {
    *error = "horizontal frame: the map has no nodes";
    return false;
  }
  if (!(metres_per_unit > 0.0) || !std::isfinite(metres_per_unit)) {
    *error = "horizontal frame: metres_per_unit must be positive and finite";
    return false;
  }
  Eigen::Vector3d down_sum = Eigen::Vector3d::Zero();
  Eigen::Vector3d centre_sum = Eigen::Vector3d::Zero();
  for (const Node& node : nodes) {
    if (!node.world_from_camera.AllFinite()) {
      *error = "horizontal frame: node " + std::to_string(node.node_id) + " has a non-finite pose";
      return false;
    }
    down_sum += node.world_from_camera.rotation.normalized() * Eigen::Vector3d::UnitY();
    centre_sum += node.world_from_camera.translation;
  }
  if (down_sum.norm() < 0.5 * static_cast<double>(nodes.size())) {
    *error = "horizontal frame: the cameras' y axes do not agree on a down direction (mean length " +
             std::to_string(down_sum.norm() / static_cast<double>(nodes.size())) + " < 0.5)";
    return false;
  }
  const Eigen::Vector3d up = -down_sum.normalized();
  const Eigen::Vector3d origin = centre_sum / static_cast<double>(nodes.size());

  // Principal horizontal direction of the centres.
  const Eigen::Matrix3d to_plane = Eigen::Matrix3d::Identity() - up * up.transpose();
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (const Node& node : nodes) {
    const Eigen::Vector3d d = to_plane * (node.world_from_camera.translation - origin);
    scatter += d * d.transpose();
  }
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver(scatter);
  Eigen::Vector3d x = solver.eigenvectors().col(2);
  if (solver.eigenvalues()(2) <= 1e-18 * (1.0 + scatter.trace())) {
    x = to_plane * (nodes.front().world_from_camera.rotation.normalized() * Eigen::Vector3d::UnitZ());
    if (x.norm() < 1e-9) {
      *error = "horizontal frame: one camera centre and a vertical viewing direction leave x undefined";
      return false;
    }
  } else {
    const Eigen::Vector3d span = nodes.back().world_from_camera.translation - nodes.front().world_from_camera.translation;
    if (span.dot(x) < 0.0) x = -x;
  }
  x = (to_plane * x).normalized();
  const Eigen::Vector3d y = up.cross(x);
  frame->floor_from_world_rotation.row(0) = x.transpose();
  frame->floor_from_world_rotation.row(1) = y.transpose();
  frame->floor_from_world_rotation.row(2) = up.transpose();
  frame->origin_in_world = origin;
  frame->metres_per_unit = metres_per_unit;
  return true;
}

}  // namespace emloc::core
