#include "components/core/geometry.h"

#include <algorithm>
#include <cmath>

#include <Eigen/SVD>

namespace emloc::core {

bool IsUnitQuaternion(const Eigen::Quaterniond& q, double tolerance) {
  return q.coeffs().allFinite() && std::abs(q.norm() - 1.0) <= tolerance;
}

Rigid3d Rigid3d::Inverse() const {
  const Eigen::Quaterniond inverse_rotation = rotation.conjugate();
  return Rigid3d(inverse_rotation, -(inverse_rotation * translation));
}

Matrix3x4d Rigid3d::ToMatrix() const {
  Matrix3x4d m;
  m.leftCols<3>() = rotation.toRotationMatrix();
  m.col(3) = translation;
  return m;
}

bool Rigid3d::AllFinite() const { return rotation.coeffs().allFinite() && translation.allFinite(); }

bool Rigid3d::IsValid(double tolerance) const {
  return AllFinite() && IsUnitQuaternion(rotation, tolerance);
}

Rigid3d operator*(const Rigid3d& a_from_b, const Rigid3d& b_from_c) {
  return Rigid3d((a_from_b.rotation * b_from_c.rotation).normalized(),
                 a_from_b.rotation * b_from_c.translation + a_from_b.translation);
}

bool operator==(const Rigid3d& a, const Rigid3d& b) {
  return a.rotation.coeffs() == b.rotation.coeffs() && a.translation == b.translation;
}

bool ApproxEqual(const Rigid3d& a, const Rigid3d& b, double max_angle_rad, double max_distance) {
  return a.rotation.angularDistance(b.rotation) <= max_angle_rad &&
         (a.translation - b.translation).norm() <= max_distance;
}

Sim3d Sim3d::Inverse() const {
  const Eigen::Quaterniond inverse_rotation = rotation.conjugate();
  const double inverse_scale = 1.0 / scale;
  return Sim3d(inverse_scale, inverse_rotation, -inverse_scale * (inverse_rotation * translation));
}

Matrix3x4d Sim3d::ToMatrix() const {
  Matrix3x4d m;
  m.leftCols<3>() = scale * rotation.toRotationMatrix();
  m.col(3) = translation;
  return m;
}

bool Sim3d::IsValid(double tolerance) const {
  return std::isfinite(scale) && scale > 0.0 && rotation.coeffs().allFinite() &&
         translation.allFinite() && IsUnitQuaternion(rotation, tolerance);
}

Rigid3d Sim3d::TransformPose(const Rigid3d& source_from_x) const {
  return Rigid3d((rotation * source_from_x.rotation).normalized(),
                 scale * (rotation * source_from_x.translation) + translation);
}

Sim3d operator*(const Sim3d& a_from_b, const Sim3d& b_from_c) {
  return Sim3d(a_from_b.scale * b_from_c.scale,
               (a_from_b.rotation * b_from_c.rotation).normalized(),
               a_from_b.scale * (a_from_b.rotation * b_from_c.translation) + a_from_b.translation);
}

std::optional<Sim3d> AlignCameraPoses(const std::vector<Rigid3d>& map_poses, const std::vector<Rigid3d>& ref_poses) {
  // map = source, ref = target.
  const size_t n = std::min(map_poses.size(), ref_poses.size());
  if (n < 3) return std::nullopt;
  Eigen::Matrix3d m = Eigen::Matrix3d::Zero();
  Eigen::Vector3d mean_map = Eigen::Vector3d::Zero(), mean_ref = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < n; ++i) {
    m += ref_poses[i].rotation.toRotationMatrix() * map_poses[i].rotation.toRotationMatrix().transpose();
    mean_map += map_poses[i].translation;
    mean_ref += ref_poses[i].translation;
  }
  mean_map /= double(n);
  mean_ref /= double(n);
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d d = Eigen::Matrix3d::Identity();
  d(2, 2) = (svd.matrixU() * svd.matrixV().transpose()).determinant() < 0 ? -1.0 : 1.0;
  const Eigen::Matrix3d rotation = svd.matrixU() * d * svd.matrixV().transpose();
  double num = 0.0, den = 0.0;
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d a = rotation * (map_poses[i].translation - mean_map);
    num += a.dot(ref_poses[i].translation - mean_ref);
    den += (map_poses[i].translation - mean_map).squaredNorm();
  }
  if (!(den > 0.0) || !(num > 0.0)) return std::nullopt;
  const double scale = num / den;
  const Eigen::Vector3d translation = mean_ref - scale * rotation * mean_map;
  if (!std::isfinite(scale) || !translation.allFinite()) return std::nullopt;
  return Sim3d(scale, Eigen::Quaterniond(rotation).normalized(), translation);
}

namespace {

Matrix6d SwapHalves(const Matrix6d& m) {
  Matrix6d out;
  out << m.block<3, 3>(3, 3), m.block<3, 3>(3, 0), m.block<3, 3>(0, 3), m.block<3, 3>(0, 0);
  return out;
}

}  // namespace

Matrix6d CovarianceToRosOrder(const Matrix6d& estimator_order) { return SwapHalves(estimator_order); }

Matrix6d CovarianceFromRosOrder(const Matrix6d& ros_order) { return SwapHalves(ros_order); }

}  // namespace emloc::core
