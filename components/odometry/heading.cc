#include "emloc/odometry/heading.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "emloc/odometry/motion.h"

namespace emloc::odometry {

namespace {

// The device's forward direction (see heading.h) minus its component along up.
Eigen::Vector3d HorizontalForward(const Eigen::Vector3d& y_axis, const Eigen::Vector3d& minus_z_axis,
                                  const Eigen::Vector3d& up) {
  const Eigen::Vector3d fy = y_axis - y_axis.dot(up) * up;
  const Eigen::Vector3d fz = minus_z_axis - minus_z_axis.dot(up) * up;
  return fy + fz;
}

bool ValidQuaternion(const Eigen::Quaterniond& q) {
  return q.coeffs().allFinite() && std::abs(q.norm() - 1.0) < 1e-3;
}

}  // namespace

bool HeadingOptions::Check(std::string* error) const {
  auto fail = [error](const char* what) {
    if (error) *error = std::string("HeadingOptions: ") + what;
    return false;
  };
  auto positive = [](double v) { return std::isfinite(v) && v > 0.0; };
  if (!positive(gravity_time_constant_s)) return fail("gravity_time_constant_s must be > 0");
  if (!positive(magnetometer_time_constant_s)) return fail("magnetometer_time_constant_s must be > 0");
  if (!positive(max_sample_gap_s)) return fail("max_sample_gap_s must be > 0");
  if (error) error->clear();
  return true;
}

std::optional<double> HeadingFromOrientationRad(const Eigen::Quaterniond& world_from_device) {
  if (!ValidQuaternion(world_from_device)) return std::nullopt;
  const Eigen::Vector3d f = HorizontalForward(world_from_device * Eigen::Vector3d::UnitY(),
                                              world_from_device * -Eigen::Vector3d::UnitZ(),
                                              Eigen::Vector3d::UnitZ());
  if (f.head<2>().norm() < 1e-6) return std::nullopt;
  return std::atan2(f.y(), f.x());
}

std::optional<double> HeadingFromMagnetometerRad(const Eigen::Vector3d& field_in_device,
                                                 const Eigen::Vector3d& up_in_device) {
  if (!field_in_device.allFinite() || !up_in_device.allFinite() || up_in_device.norm() < 1e-9) {
    return std::nullopt;
  }
  const Eigen::Vector3d up = up_in_device.normalized();
  // As Android's SensorManager.getRotationMatrix: east = field x up, north = up x east.
  Eigen::Vector3d east = field_in_device.cross(up);
  if (east.norm() < 1e-9) return std::nullopt;
  east.normalize();
  const Eigen::Vector3d north = up.cross(east);
  const Eigen::Vector3d f = HorizontalForward(Eigen::Vector3d::UnitY(), -Eigen::Vector3d::UnitZ(), up);
  if (f.norm() < 1e-6) return std::nullopt;
  return std::atan2(f.dot(north), f.dot(east));
}

HeadingEstimator::HeadingEstimator(const HeadingOptions& options) : options_(options) {
  std::string error;
  if (!options_.Check(&error)) {
    throw std::invalid_argument(std::string(__FILE__) + ":" + std::to_string(__LINE__) + ": " + error);
  }
}

void HeadingEstimator::AddImu(const core::ImuSample& sample) {
  const Eigen::Vector3d& a = sample.linear_acceleration_mps2;
  if (!a.allFinite() || (have_imu_ && sample.stamp_ns <= last_imu_ns_)) {
    ++skipped_;
    return;
  }
  double dt_s = have_imu_ ? static_cast<double>(sample.stamp_ns - last_imu_ns_) * 1e-9 : 0.0;
  const bool gap = dt_s > options_.max_sample_gap_s;
  if (!have_imu_ || gap) {
    gravity_lp_ = a;
    dt_s = 0.0;
  } else {
    gravity_lp_ += dt_s / (options_.gravity_time_constant_s + dt_s) * (a - gravity_lp_);
  }
  have_imu_ = true;
  last_imu_ns_ = sample.stamp_ns;

  if (options_.use_rotation_vector && sample.world_from_device) {
    if (auto h = HeadingFromOrientationRad(*sample.world_from_device)) {
      heading_rad_ = *h;
      from_rotation_vector_ = true;
      return;
    }
  }
  from_rotation_vector_ = false;
  // Gyro: the heading turns at the rate of rotation about up (right-handed
  // about up = counter-clockwise seen from above = increasing heading).
  if (heading_rad_ && sample.has_angular_velocity && sample.angular_velocity_radps.allFinite() &&
      gravity_lp_.norm() > 1e-6 && !gap) {
    const double yaw_rate_radps = sample.angular_velocity_radps.dot(gravity_lp_.normalized());
    heading_rad_ = WrapAngleRad(*heading_rad_ + yaw_rate_radps * dt_s);
  }
}

void HeadingEstimator::AddMagnetic(const core::MagneticSample& sample) {
  if (!sample.field_ut.allFinite() || (have_mag_ && sample.stamp_ns <= last_mag_ns_)) {
    ++skipped_;
    return;
  }
  const double dt_s = have_mag_ ? static_cast<double>(sample.stamp_ns - last_mag_ns_) * 1e-9 : 0.0;
  have_mag_ = true;
  last_mag_ns_ = sample.stamp_ns;
  if (from_rotation_vector_ || !have_imu_) return;  // orientation already includes it
  const auto mag = HeadingFromMagnetometerRad(sample.field_ut, gravity_lp_);
  if (!mag) return;
  if (!heading_rad_) {
    heading_rad_ = *mag;
    return;
  }
  const double gain = std::min(1.0, dt_s / (options_.magnetometer_time_constant_s + dt_s));
  heading_rad_ = WrapAngleRad(*heading_rad_ + gain * WrapAngleRad(*mag - *heading_rad_));
}

std::optional<double> EstimateHeadingOffsetRad(const std::vector<Eigen::Vector2d>& pdr_displacements_m,
                                               const std::vector<Eigen::Vector2d>& gt_displacements_m) {
  if (pdr_displacements_m.size() != gt_displacements_m.size()) {
    throw std::invalid_argument(std::string(__FILE__) + ":" + std::to_string(__LINE__) +
                                ": EstimateHeadingOffsetRad: size mismatch");
  }
  double cross = 0.0, dot = 0.0;
  for (size_t i = 0; i < pdr_displacements_m.size(); ++i) {
    const Eigen::Vector2d& p = pdr_displacements_m[i];
    const Eigen::Vector2d& g = gt_displacements_m[i];
    if (!p.allFinite() || !g.allFinite()) continue;
    cross += p.x() * g.y() - p.y() * g.x();
    dot += p.dot(g);
  }
  if (std::hypot(cross, dot) < 1e-9) return std::nullopt;
  return std::atan2(cross, dot);
}

}  // namespace emloc::odometry
