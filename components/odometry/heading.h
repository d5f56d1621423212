#pragma once

// Walking heading of a handheld phone or wearable (PDR, stage 2 of DESIGN.md).
//
// Conventions: heading is the yaw of the device's FORWARD direction projected
// on the horizontal plane, counter-clockwise from east in the sensor's world
// frame (world = east-north-up, the Android rotation-vector frame): 0 = east,
// pi/2 = north. FORWARD, for a phone held in front of the walker, is the sum of
// the horizontal projections of the device's +y (the top edge, Android device
// frame: x right, y up along the screen, z out of the screen) and -z (out of
// the back): +y alone is forward for a phone held flat, -z alone for a phone
// held upright (camera forward), and their sum stays forward at any pitch in
// between, with no switching.
//
// The floor map's axes are not the sensor's east/north (unknown per site and
// per magnetometer): map heading = world heading + map_from_north_rad, an
// explicit parameter estimated by EstimateHeadingOffsetRad (emloc_eval pdr).
//
// Sources: the rotation-vector orientation when a sample has one (Android fuses
// gyro, accelerometer and magnetometer already); else gyroscope integration
// about the up axis, pulled towards the tilt-compensated magnetometer heading
// by a complementary filter with time constant `magnetometer_time_constant_s`
// (gyro for the short term, magnetometer against drift).

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "emloc/core/sensor_trace.h"

namespace emloc::odometry {

struct HeadingOptions {
  // Use ImuSample::world_from_device when present.
  bool use_rotation_vector = true;
  // Up direction from a low-pass of the acceleration (without orientation).
  double gravity_time_constant_s = 0.5;
  // Complementary filter: how fast the magnetometer corrects the gyro heading.
  double magnetometer_time_constant_s = 5.0;
  // Hole in the gyroscope samples after which integration restarts from the magnetometer.
  double max_sample_gap_s = 0.5;

  bool Check(std::string* error) const;
};

// Heading of the forward direction (see above) of a device with orientation
// world_from_device; empty when the device's forward is vertical.
std::optional<double> HeadingFromOrientationRad(const Eigen::Quaterniond& world_from_device);

// Tilt-compensated magnetometer heading of the forward direction given the up
// direction in the device frame; empty when degenerate (field parallel to up).
std::optional<double> HeadingFromMagnetometerRad(const Eigen::Vector3d& field_in_device,
                                                 const Eigen::Vector3d& up_in_device);

class HeadingEstimator {
 public:
  // Throws std::invalid_argument when options.Check() fails.
  explicit HeadingEstimator(const HeadingOptions& options = {});

  // Feed in time order (interleave both streams by stamp). Invalid samples
  // (NaN/Inf, non-increasing stamps) are skipped and counted.
  void AddImu(const core::ImuSample& sample);
  void AddMagnetic(const core::MagneticSample& sample);

  // Current heading in the world frame (CCW from east); empty before the first
  // usable orientation, magnetometer sample, or gyro integration start.
  std::optional<double> heading_world_rad() const { return heading_rad_; }
  // True when the last heading came from the rotation vector.
  bool from_rotation_vector() const { return from_rotation_vector_; }
  int64_t skipped() const { return skipped_; }

 private:
  HeadingOptions options_;
  std::optional<double> heading_rad_;
  bool from_rotation_vector_ = false;
  bool have_imu_ = false;
  int64_t last_imu_ns_ = 0;
  int64_t last_mag_ns_ = 0;
  bool have_mag_ = false;
  Eigen::Vector3d gravity_lp_ = Eigen::Vector3d::Zero();
  int64_t skipped_ = 0;
};

// The rotation (map_from_north_rad) that best aligns PDR displacements with
// ground-truth displacements in the least-squares sense (2D Procrustes):
// argmin_phi sum_i |gt_i - R(phi) pdr_i|^2 = atan2(sum pdr_i x gt_i, sum pdr_i . gt_i),
// so long segments weigh more. Empty when the sums vanish (no usable pairs).
// Throws std::invalid_argument when the vectors differ in size.
std::optional<double> EstimateHeadingOffsetRad(const std::vector<Eigen::Vector2d>& pdr_displacements_m,
                                               const std::vector<Eigen::Vector2d>& gt_displacements_m);

}  // namespace emloc::odometry
