#include "emloc/odometry/motion.h"

#include <cmath>
#include <random>

#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

#include "tests/testing/test_env.h"

namespace emloc::odometry {
namespace {

OdometryPose PlanarPose(int64_t stamp_ns, double x, double y, double yaw) {
  OdometryPose p;
  p.stamp_ns = stamp_ns;
  p.position_m = Eigen::Vector3d(x, y, 0.0);
  p.odom_from_base = Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()));
  return p;
}

TEST(MotionTest, WrapAngle) {
  EXPECT_NEAR(WrapAngleRad(3.0 * M_PI), M_PI, 1e-12);
  EXPECT_NEAR(WrapAngleRad(-M_PI), M_PI, 1e-12);  // (-pi, pi]
  EXPECT_NEAR(WrapAngleRad(-0.5 - 4.0 * M_PI), -0.5, 1e-12);
  EXPECT_NEAR(WrapAngleRad(0.25), 0.25, 1e-15);
}

TEST(MotionTest, IncrementIsInThePreviousBodyFrame) {
  // Facing +y (yaw 90 deg) at (1, 2), moving to (1, 3) and turning left to 180 deg:
  // one metre straight ahead, +90 deg.
  const auto inc = IncrementFromOdometry(PlanarPose(10, 1, 2, M_PI / 2), PlanarPose(20, 1, 3, M_PI),
                                         Eigen::Matrix3d::Identity() * 0.01);
  EXPECT_NEAR(inc.delta_position_m.x(), 1.0, 1e-12);
  EXPECT_NEAR(inc.delta_position_m.y(), 0.0, 1e-12);
  EXPECT_NEAR(inc.delta_heading_rad, M_PI / 2, 1e-12);
  EXPECT_EQ(inc.source, MotionSource::kOdometry);
  EXPECT_EQ(inc.prev_stamp_ns, 10);
  EXPECT_EQ(inc.stamp_ns, 20);
  EXPECT_FALSE(inc.heading_map_rad.has_value());
  // Sideways to the left of a robot facing -x is -y in odom.
  const auto side = IncrementFromOdometry(PlanarPose(0, 0, 0, M_PI), PlanarPose(1, 0, -2, M_PI),
                                          Eigen::Matrix3d::Identity());
  EXPECT_NEAR(side.delta_position_m.x(), 0.0, 1e-12);
  EXPECT_NEAR(side.delta_position_m.y(), 2.0, 1e-12);
}

TEST(MotionTest, RoundTripOfPosesInAnotherFrame) {
  // Increments from one odometry frame, composed from a different start pose,
  // reproduce the trajectory moved rigidly into that frame.
  std::mt19937 rng(emloc::testing::kRandomSeed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<OdometryPose> odom;
  double x = 0, y = 0, yaw = 0;
  for (int i = 0; i < 200; ++i) {
    yaw += 0.5 * u(rng);
    x += std::cos(yaw) * 0.3 + 0.05 * u(rng);
    y += std::sin(yaw) * 0.3 + 0.05 * u(rng);
    auto p = PlanarPose(i * 100, x, y, yaw);
    // A little roll and pitch (a ramp, vibration) must not change the planar result.
    p.odom_from_base = p.odom_from_base * Eigen::AngleAxisd(0.02 * u(rng), Eigen::Vector3d::UnitX());
    odom.push_back(p);
  }
  const Pose2 map_from_odom{Eigen::Vector2d(5.0, -3.0), 2.0};
  Pose2 pose = map_from_odom;
  pose = ComposeIncrement(pose, MotionIncrement{});  // identity increment keeps the pose
  for (size_t i = 1; i < odom.size(); ++i) {
    pose = ComposeIncrement(pose, IncrementFromOdometry(odom[i - 1], odom[i], Eigen::Matrix3d::Identity()));
  }
  // The start pose stands for odom.front(): the rigid map-from-odom rotation is
  // the start yaw minus odom.front()'s yaw.
  const double rot = map_from_odom.yaw_rad - YawFromQuaternion(odom.front().odom_from_base);
  const double c = std::cos(rot), s = std::sin(rot);
  const Eigen::Vector2d d = odom.back().position_m.head<2>() - odom.front().position_m.head<2>();
  const Eigen::Vector2d expected = map_from_odom.position_m + Eigen::Vector2d(c * d.x() - s * d.y(), s * d.x() + c * d.y());
  EXPECT_NEAR((pose.position_m - expected).norm(), 0.0, 1e-9);
  EXPECT_NEAR(WrapAngleRad(pose.yaw_rad - (map_from_odom.yaw_rad + YawFromQuaternion(odom.back().odom_from_base) -
                                           YawFromQuaternion(odom.front().odom_from_base))),
              0.0, 1e-9);
}

TEST(MotionTest, BrokenPreconditionsThrow) {
  const auto a = PlanarPose(100, 0, 0, 0);
  const auto b = PlanarPose(200, 1, 0, 0);
  const Eigen::Matrix3d cov = Eigen::Matrix3d::Identity();
  EXPECT_THROW(IncrementFromOdometry(b, a, cov), std::invalid_argument);  // time goes backwards
  auto bad = b;
  bad.odom_from_base.coeffs() *= 2.0;
  EXPECT_THROW(IncrementFromOdometry(a, bad, cov), std::invalid_argument);
  bad = b;
  bad.position_m.x() = std::nan("");
  EXPECT_THROW(IncrementFromOdometry(a, bad, cov), std::invalid_argument);
  Eigen::Matrix3d asym = cov;
  asym(0, 1) = 0.5;
  EXPECT_THROW(IncrementFromOdometry(a, b, asym), std::invalid_argument);
  EXPECT_THROW(IncrementFromOdometry(a, b, -cov), std::invalid_argument);
  EXPECT_NO_THROW(IncrementFromOdometry(a, b, cov));
}

TEST(MotionTest, IncrementCovarianceFromAccumulatedPoseCovariance) {
  Eigen::Matrix<double, 6, 6> prev = Eigen::Matrix<double, 6, 6>::Identity() * 0.1;
  Eigen::Matrix<double, 6, 6> now = prev;
  now(0, 0) += 0.04;  // odom x grew by 0.04 m^2
  now(5, 5) += 0.01;  // yaw by 0.01 rad^2
  now(2, 2) += 5.0;   // z is not planar: ignored
  // Facing +y, odom x is the body's -y axis.
  const Eigen::Matrix3d inc = IncrementCovarianceFromPoseCovariances(prev, now, M_PI / 2);
  EXPECT_NEAR(inc(0, 0), 0.0, 1e-8);
  EXPECT_NEAR(inc(1, 1), 0.04, 1e-9);
  EXPECT_NEAR(inc(2, 2), 0.01, 1e-9);
  // A covariance that shrank (a loop closure in the odometry source) is clamped, still usable.
  const Eigen::Matrix3d clamped = IncrementCovarianceFromPoseCovariances(now, prev, 0.0, 1e-6);
  EXPECT_GE(Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(clamped).eigenvalues().minCoeff(), 1e-6 - 1e-12);
}

}  // namespace
}  // namespace emloc::odometry
