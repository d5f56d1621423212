#pragma once

// Rigid and similarity transforms. A transform is named target_from_source: applying
// `world_from_camera` to `point_in_camera` gives `point_in_world`, and composition reads
// right to left: `world_from_node * node_from_camera == world_from_camera`.
// Quaternions are Eigen's Hamilton (w, x, y, z) and are expected to be unit norm; translations are
// in map units (metres in a metric map).

#include <optional>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace emloc::core {

using Matrix3x4d = Eigen::Matrix<double, 3, 4>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;

// Default tolerance on | |q| - 1 | for a quaternion to count as a rotation.
constexpr double kQuaternionNormTolerance = 1e-6;

bool IsUnitQuaternion(const Eigen::Quaterniond& q, double tolerance = kQuaternionNormTolerance);

template <typename Derived>
bool AllFinite(const Eigen::MatrixBase<Derived>& m) {
  return m.allFinite();
}

// x = rotation * x_source + translation.
struct Rigid3d {
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  Rigid3d() = default;
  Rigid3d(const Eigen::Quaterniond& rotation, const Eigen::Vector3d& translation)
      : rotation(rotation), translation(translation) {}

  // source_from_target for a target_from_source transform.
  Rigid3d Inverse() const;
  // [R | t].
  Matrix3x4d ToMatrix() const;
  // Finite coefficients and a unit quaternion.
  bool IsValid(double tolerance = kQuaternionNormTolerance) const;
  bool AllFinite() const;
};

// target_from_source * point_in_source.
inline Eigen::Vector3d operator*(const Rigid3d& t, const Eigen::Vector3d& point) {
  return t.rotation * point + t.translation;
}
// (a_from_b * b_from_c) == a_from_c.
Rigid3d operator*(const Rigid3d& a_from_b, const Rigid3d& b_from_c);
// Exact coefficient equality (for round-trip tests); use ApproxEqual for numerics.
bool operator==(const Rigid3d& a, const Rigid3d& b);
inline bool operator!=(const Rigid3d& a, const Rigid3d& b) { return !(a == b); }
// Rotation angle between the two (rad) <= max_angle_rad and translation distance <= max_distance.
bool ApproxEqual(const Rigid3d& a, const Rigid3d& b, double max_angle_rad, double max_distance);

// x = scale * rotation * x_source + translation; scale > 0.
struct Sim3d {
  double scale = 1.0;
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();
  Eigen::Vector3d translation = Eigen::Vector3d::Zero();

  Sim3d() = default;
  Sim3d(double scale, const Eigen::Quaterniond& rotation, const Eigen::Vector3d& translation)
      : scale(scale), rotation(rotation), translation(translation) {}

  Sim3d Inverse() const;
  // [s R | t].
  Matrix3x4d ToMatrix() const;
  bool IsValid(double tolerance = kQuaternionNormTolerance) const;
  // For this = target_from_source, maps a rigid pose source_from_x to target_from_x: the frame x
  // keeps its own (unscaled) axes, its origin moves to this * origin. Used to re-express camera
  // poses after a 7-DoF alignment.
  Rigid3d TransformPose(const Rigid3d& source_from_x) const;
};

inline Eigen::Vector3d operator*(const Sim3d& t, const Eigen::Vector3d& point) {
  return t.scale * (t.rotation * point) + t.translation;
}
Sim3d operator*(const Sim3d& a_from_b, const Sim3d& b_from_c);

// target_from_source, a 7-DoF similarity fitted to pairs of camera POSES (world_from_camera in
// each world, pair i the same camera): the rotation is the chordal L2 mean of
// R_target_i R_source_i^T, then scale and translation by least squares on the centres. Centres
// alone (Umeyama) leave the rotation about the axis of a straight walk nearly undetermined: on
// corridor/floor1 they left a map's own nodes 1.01 deg from the reference. nullopt with fewer
// than 3 pairs or a degenerate fit.
std::optional<Sim3d> AlignCameraPoses(const std::vector<Rigid3d>& source_poses, const std::vector<Rigid3d>& target_poses);

// The same fit made robust to misregistered cameras (DESIGN.md, evaluation protocol: one bad
// camera must not move the frame): RANSAC over 3-pair samples of AlignCameraPoses, pair i an
// inlier when its aligned camera centre lies within inlier_fraction of the target centres' largest
// extent (bounding-box side) of its target centre and its rotation within max_rotation_deg; then
// refits on the inliers until the set is stable. Deterministic (seeded).
struct RobustAlignmentOptions {
  double inlier_fraction = 0.02;   // of the target centres' extent (the correct bound is 1 %)
  double max_rotation_deg = 5.0;   // of an inlier's aligned rotation from its target
  int iterations = 300;            // 3-pair samples (all of them when fewer)
  uint32_t seed = 1;
};

struct RobustAlignment {
  Sim3d target_from_source;
  std::vector<bool> inliers;      // per pair
  size_t num_inliers = 0;
  double inlier_bound = 0.0;      // target units
  double rms_inlier_error = 0.0;  // camera centres of the inliers after the fit, target units
};

// nullopt with fewer than 3 pairs, or when no sample gives 3 inliers.
std::optional<RobustAlignment> AlignCameraPosesRobust(const std::vector<Rigid3d>& source_poses,
                                                      const std::vector<Rigid3d>& target_poses,
                                                      const RobustAlignmentOptions& options = {});

// 6x6 pose covariances come in two orders: the pose estimator's (rotation x y z in the world,
// then the camera centre x y z) and ROS PoseWithCovariance's (position x y z, then rotation x y
// z). Each is the other with its two 3x3 halves swapped.
Matrix6d CovarianceToRosOrder(const Matrix6d& estimator_order);
Matrix6d CovarianceFromRosOrder(const Matrix6d& ros_order);

}  // namespace emloc::core
