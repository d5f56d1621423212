#include "components/core/geometry.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <random>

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

std::optional<RobustAlignment> AlignCameraPosesRobust(const std::vector<Rigid3d>& source_poses,
                                                      const std::vector<Rigid3d>& target_poses,
                                                      const RobustAlignmentOptions& options) {
  const size_t n = std::min(source_poses.size(), target_poses.size());
  if (n < 3) return std::nullopt;
  Eigen::Vector3d lo = target_poses.front().translation, hi = lo;
  for (size_t i = 0; i < n; ++i) {
    lo = lo.cwiseMin(target_poses[i].translation);
    hi = hi.cwiseMax(target_poses[i].translation);
  }
  const double bound = options.inlier_fraction * (hi - lo).maxCoeff();
  const double max_angle = options.max_rotation_deg * M_PI / 180.0;
  auto inliers_of = [&](const Sim3d& t, std::vector<size_t>* out) {
    out->clear();
    for (size_t i = 0; i < n; ++i) {
      const Rigid3d aligned = t.TransformPose(source_poses[i]);
      if ((aligned.translation - target_poses[i].translation).norm() <= bound &&
          aligned.rotation.angularDistance(target_poses[i].rotation) <= max_angle) {
        out->push_back(i);
      }
    }
  };
  auto fit_on = [&](const std::vector<size_t>& use) {
    std::vector<Rigid3d> s, t;
    for (size_t i : use) {
      s.push_back(source_poses[i]);
      t.push_back(target_poses[i]);
    }
    return AlignCameraPoses(s, t);
  };
  // Samples: every triple when there are few, otherwise random ones.
  std::vector<std::array<size_t, 3>> samples;
  if (n * (n - 1) * (n - 2) / 6 <= static_cast<size_t>(options.iterations)) {
    for (size_t a = 0; a < n; ++a) {
      for (size_t b = a + 1; b < n; ++b) {
        for (size_t c = b + 1; c < n; ++c) samples.push_back({a, b, c});
      }
    }
  } else {
    std::mt19937 rng(options.seed);
    std::uniform_int_distribution<size_t> pick(0, n - 1);
    while (samples.size() < static_cast<size_t>(options.iterations)) {
      const size_t a = pick(rng), b = pick(rng), c = pick(rng);
      if (a != b && b != c && a != c) samples.push_back({a, b, c});
    }
  }
  std::vector<size_t> best, current;
  for (const auto& sample : samples) {
    const auto t = fit_on({sample[0], sample[1], sample[2]});
    if (!t) continue;
    inliers_of(*t, &current);
    if (current.size() > best.size()) best.swap(current);
  }
  if (best.size() < 3) return std::nullopt;
  // Refit on the inliers until the set stops changing (at most 10 rounds).
  std::optional<Sim3d> fit;
  for (int round = 0; round < 10; ++round) {
    fit = fit_on(best);
    if (!fit) return std::nullopt;
    inliers_of(*fit, &current);
    if (current == best || current.size() < 3) break;
    best.swap(current);
  }
  fit = fit_on(best);
  if (!fit) return std::nullopt;
  RobustAlignment out;
  out.target_from_source = *fit;
  out.inliers.assign(n, false);
  out.inlier_bound = bound;
  double sum2 = 0.0;
  for (size_t i : best) {
    out.inliers[i] = true;
    sum2 += (fit->TransformPose(source_poses[i]).translation - target_poses[i].translation).squaredNorm();
  }
  out.num_inliers = best.size();
  out.rms_inlier_error = std::sqrt(sum2 / static_cast<double>(best.size()));
  return out;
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
