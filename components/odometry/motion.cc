#include "emloc/odometry/motion.h"

#include <cmath>
#include <stdexcept>
#include <string>

#include <Eigen/Eigenvalues>

namespace emloc::odometry {

namespace {

[[noreturn]] void Throw(const char* file, int line, const std::string& what) {
  throw std::invalid_argument(std::string(file) + ":" + std::to_string(line) + ": " + what);
}
#define EMLOC_ODOM_CHECK(cond, what) \
  do {                               \
    if (!(cond)) Throw(__FILE__, __LINE__, what); \
  } while (0)

Eigen::Matrix2d Rotation2(double yaw_rad) {
  const double c = std::cos(yaw_rad), s = std::sin(yaw_rad);
  Eigen::Matrix2d r;
  r << c, -s, s, c;
  return r;
}

}  // namespace

double WrapAngleRad(double angle_rad) {
  double a = std::remainder(angle_rad, 2.0 * M_PI);  // in [-pi, pi]
  if (a <= -M_PI) a += 2.0 * M_PI;
  return a;
}

double YawFromQuaternion(const Eigen::Quaterniond& q) {
  const Eigen::Vector3d x = q * Eigen::Vector3d::UnitX();
  return std::atan2(x.y(), x.x());
}

MotionIncrement IncrementFromOdometry(const OdometryPose& prev, const OdometryPose& pose,
                                      const Eigen::Matrix3d& covariance) {
  EMLOC_ODOM_CHECK(prev.position_m.allFinite() && pose.position_m.allFinite(),
                   "IncrementFromOdometry: non-finite position");
  EMLOC_ODOM_CHECK(prev.odom_from_base.coeffs().allFinite() && pose.odom_from_base.coeffs().allFinite() &&
                       std::abs(prev.odom_from_base.norm() - 1.0) < 1e-3 &&
                       std::abs(pose.odom_from_base.norm() - 1.0) < 1e-3,
                   "IncrementFromOdometry: orientation is not a unit quaternion");
  EMLOC_ODOM_CHECK(pose.stamp_ns >= prev.stamp_ns, "IncrementFromOdometry: time goes backwards");
  EMLOC_ODOM_CHECK(covariance.allFinite() && (covariance - covariance.transpose()).norm() <=
                                                 1e-9 * (1.0 + covariance.norm()),
                   "IncrementFromOdometry: covariance is not symmetric");
  EMLOC_ODOM_CHECK(Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(covariance).eigenvalues().minCoeff() >=
                       -1e-12,
                   "IncrementFromOdometry: covariance is not positive semi-definite");

  // Planar projection: a robot on a floor moves in odom's x-y plane; roll and
  // pitch (ramps, vibration) do not change where it is on the floor plan.
  const double yaw0 = YawFromQuaternion(prev.odom_from_base);
  const double yaw1 = YawFromQuaternion(pose.odom_from_base);
  MotionIncrement inc;
  inc.prev_stamp_ns = prev.stamp_ns;
  inc.stamp_ns = pose.stamp_ns;
  inc.delta_position_m =
      Rotation2(yaw0).transpose() * (pose.position_m.head<2>() - prev.position_m.head<2>());
  inc.delta_heading_rad = WrapAngleRad(yaw1 - yaw0);
  inc.covariance = covariance;
  inc.source = MotionSource::kOdometry;
  return inc;
}

Eigen::Matrix3d IncrementCovarianceFromPoseCovariances(const Eigen::Matrix<double, 6, 6>& prev_cov,
                                                       const Eigen::Matrix<double, 6, 6>& cov,
                                                       double prev_yaw_rad, double min_variance) {
  auto planar = [](const Eigen::Matrix<double, 6, 6>& c) {
    Eigen::Matrix3d p;
    const int idx[3] = {0, 1, 5};  // x, y, yaw in ROS's (x y z roll pitch yaw) order
    for (int r = 0; r < 3; ++r)
      for (int k = 0; k < 3; ++k) p(r, k) = c(idx[r], idx[k]);
    return p;
  };
  EMLOC_ODOM_CHECK(prev_cov.allFinite() && cov.allFinite() && std::isfinite(prev_yaw_rad),
                   "IncrementCovarianceFromPoseCovariances: non-finite input");
  Eigen::Matrix3d growth = planar(cov) - planar(prev_cov);
  growth = 0.5 * (growth + growth.transpose());
  Eigen::Matrix3d r = Eigen::Matrix3d::Identity();
  r.topLeftCorner<2, 2>() = Rotation2(prev_yaw_rad);
  const Eigen::Matrix3d in_body = r.transpose() * growth * r;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(in_body);
  const Eigen::Vector3d ev = es.eigenvalues().cwiseMax(min_variance);
  return es.eigenvectors() * ev.asDiagonal() * es.eigenvectors().transpose();
}

Pose2 ComposeIncrement(const Pose2& pose, const MotionIncrement& increment) {
  Pose2 out;
  out.position_m = pose.position_m + Rotation2(pose.yaw_rad) * increment.delta_position_m;
  out.yaw_rad = WrapAngleRad(pose.yaw_rad + increment.delta_heading_rad);
  return out;
}

}  // namespace emloc::odometry
