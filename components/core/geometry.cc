#include "components/core/geometry.h"

#include <cmath>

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

}  // namespace emloc::core
