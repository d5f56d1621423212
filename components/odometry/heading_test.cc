#include "emloc/odometry/heading.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "emloc/odometry/motion.h"
#include "emloc/odometry/synthetic_walk.h"
#include "tests/testing/test_env.h"

namespace emloc::odometry {
namespace {

Eigen::Quaterniond Orientation(double yaw_rad, double pitch_rad) {
  // Yaw about world up, then the phone tilted about its own x axis (screen
  // towards the walker's face as pitch grows to 90 deg).
  return Eigen::Quaterniond(Eigen::AngleAxisd(yaw_rad, Eigen::Vector3d::UnitZ()) *
                            Eigen::AngleAxisd(pitch_rad, Eigen::Vector3d::UnitX()));
}

TEST(HeadingTest, FromKnownQuaternion) {
  // Identity: the flat phone's top edge (+y) points north = 90 deg CCW from east.
  EXPECT_NEAR(*HeadingFromOrientationRad(Eigen::Quaterniond::Identity()), M_PI / 2, 1e-12);
  for (double yaw : {-2.5, -1.0, 0.0, 0.4, 3.0}) {
    for (double pitch : {0.0, 0.5, M_PI / 4, 1.2, M_PI / 2}) {
      const auto h = HeadingFromOrientationRad(Orientation(yaw, pitch));
      ASSERT_TRUE(h.has_value()) << yaw << " " << pitch;
      EXPECT_NEAR(WrapAngleRad(*h - (yaw + M_PI / 2)), 0.0, 1e-9) << "yaw " << yaw << " pitch " << pitch;
    }
  }
  // A rotation vector from a broken file.
  EXPECT_FALSE(HeadingFromOrientationRad(Eigen::Quaterniond(0.0, 0.0, 0.0, 0.0)).has_value());
}

TEST(HeadingTest, MagnetometerMatchesOrientationAtAnyTilt) {
  const Eigen::Vector3d field_world = SyntheticMagneticFieldWorldUt();
  for (double yaw : {-2.0, 0.3, 1.7}) {
    for (double pitch : {0.0, 0.7, 1.4}) {
      const Eigen::Quaterniond q = Orientation(yaw, pitch);
      const Eigen::Vector3d up = q.conjugate() * Eigen::Vector3d::UnitZ();
      const auto h = HeadingFromMagnetometerRad(q.conjugate() * field_world, up);
      ASSERT_TRUE(h.has_value());
      EXPECT_NEAR(WrapAngleRad(*h - *HeadingFromOrientationRad(q)), 0.0, 1e-9);
    }
  }
  EXPECT_FALSE(HeadingFromMagnetometerRad(Eigen::Vector3d(0, 0, 5), Eigen::Vector3d(0, 0, 1)).has_value());
}

TEST(HeadingTest, EstimatorUsesRotationVectorWhenPresent) {
  SyntheticWalkOptions walk;
  walk.duration_s = 5.0;
  walk.world_from_device = Orientation(0.8, 0.6);
  const auto trace = MakeSyntheticWalk(walk);
  HeadingEstimator estimator;
  for (size_t i = 0; i < trace.imu.size(); ++i) {
    estimator.AddMagnetic(trace.magnetic[i]);
    estimator.AddImu(trace.imu[i]);
  }
  ASSERT_TRUE(estimator.heading_world_rad().has_value());
  EXPECT_TRUE(estimator.from_rotation_vector());
  EXPECT_NEAR(WrapAngleRad(*estimator.heading_world_rad() - (0.8 + M_PI / 2)), 0.0, 1e-9);
}

TEST(HeadingTest, GyroTurnCorrectedByMagnetometer) {
  // No rotation vector: the device turns at 0.3 rad/s about up for 5 s, with a
  // gyro bias of 0.02 rad/s; then holds still for 40 s. Gyro alone would drift
  // by 0.8 rad over the still part; the magnetometer pulls it back.
  const double rate_hz = 50.0, turn_radps = 0.3, bias_radps = 0.02;
  const Eigen::Vector3d field_world = SyntheticMagneticFieldWorldUt();
  HeadingEstimator estimator;
  double yaw = 0.2;
  double heading_after_turn = 0.0;
  for (int i = 0; i < static_cast<int>(45 * rate_hz); ++i) {
    const double t = i / rate_hz;
    const bool turning = t < 5.0;
    if (turning && i > 0) yaw += turn_radps / rate_hz;
    const Eigen::Quaterniond q = Orientation(yaw, 0.5);
    core::ImuSample s;
    s.stamp_ns = 1'000'000'000 + static_cast<int64_t>(std::llround(t * 1e9));
    s.linear_acceleration_mps2 = q.conjugate() * Eigen::Vector3d(0, 0, 9.81);
    s.angular_velocity_radps = q.conjugate() * Eigen::Vector3d(0, 0, (turning ? turn_radps : 0.0) + bias_radps);
    s.has_angular_velocity = true;
    estimator.AddMagnetic({s.stamp_ns, q.conjugate() * field_world});
    estimator.AddImu(s);
    if (std::abs(t - 5.0) < 0.5 / rate_hz) heading_after_turn = *estimator.heading_world_rad();
  }
  EXPECT_FALSE(estimator.from_rotation_vector());
  // Right after the turn: the gyro carried the 1.5 rad turn (the magnetometer
  // only nudges it); at the end: back on the magnetometer heading.
  EXPECT_NEAR(WrapAngleRad(heading_after_turn - (0.2 + 1.5 + M_PI / 2)), 0.0, 0.15);
  EXPECT_NEAR(WrapAngleRad(*estimator.heading_world_rad() - (yaw + M_PI / 2)), 0.0, 0.12);
}

TEST(HeadingTest, OffsetEstimateRecoversRotation) {
  std::mt19937 rng(emloc::testing::kRandomSeed);
  std::normal_distribution<double> n(0.0, 0.3);
  std::uniform_real_distribution<double> angle(-M_PI, M_PI), length(2.0, 15.0);
  const double offset = -0.7;
  std::vector<Eigen::Vector2d> pdr, gt;
  for (int i = 0; i < 100; ++i) {
    const double a = angle(rng), l = length(rng);
    const Eigen::Vector2d g(l * std::cos(a), l * std::sin(a));
    gt.push_back(g);
    pdr.push_back(Eigen::Rotation2Dd(-offset) * g + Eigen::Vector2d(n(rng), n(rng)));
  }
  const auto est = EstimateHeadingOffsetRad(pdr, gt);
  ASSERT_TRUE(est.has_value());
  EXPECT_NEAR(*est, offset, 0.01);
  EXPECT_FALSE(EstimateHeadingOffsetRad({}, {}).has_value());
  EXPECT_THROW(EstimateHeadingOffsetRad(pdr, {}), std::invalid_argument);
}

}  // namespace
}  // namespace emloc::odometry
