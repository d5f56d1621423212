#include "emloc/odometry/pdr.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <vector>

#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

#include "emloc/odometry/synthetic_walk.h"
#include "emloc/sensing/ilc_reader.h"
#include "tests/testing/test_env.h"

namespace emloc::odometry {
namespace {

namespace fs = std::filesystem;

TEST(PdrTest, SyntheticStraightWalkComposesToALine) {
  SyntheticWalkOptions walk;
  walk.duration_s = 30.0;
  walk.step_frequency_hz = 2.0;
  // Phone held in front, tilted 40 deg, walker facing 30 deg north of east
  // (the device's +y is 90 deg CCW of its x; yaw = heading - 90 deg).
  const double heading_world = 30.0 * M_PI / 180.0;
  walk.world_from_device = Eigen::Quaterniond(Eigen::AngleAxisd(heading_world - M_PI / 2, Eigen::Vector3d::UnitZ()) *
                                              Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitX()));
  PdrOptions options;
  options.map_from_north_rad = 0.25;
  options.step_length.alpha_m_per_hz = 0.3;
  options.step_length.b_m = 0.1;
  const auto steps = RunPdr(MakeSyntheticWalk(walk), options);
  ASSERT_NEAR(static_cast<double>(steps.size()), 60.0, 2.0);

  Pose2 pose;  // composed in the first step's body frame
  pose.yaw_rad = steps.front().heading_map_rad;
  Eigen::Vector2d sum = Eigen::Vector2d::Zero();
  double length = 0.0;
  for (const PdrStep& s : steps) {
    EXPECT_EQ(s.increment.source, MotionSource::kPdr);
    ASSERT_TRUE(s.increment.heading_map_rad.has_value());
    EXPECT_NEAR(WrapAngleRad(s.heading_map_rad - (heading_world + 0.25)), 0.0, 1e-6);
    const Eigen::Matrix3d& c = s.increment.covariance;
    EXPECT_LT((c - c.transpose()).norm(), 1e-12);
    EXPECT_GT(Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(c).eigenvalues().minCoeff(), 0.0);
    EXPECT_NEAR(c(0, 0), options.step_length_sigma_m * options.step_length_sigma_m, 1e-6);  // straight ahead
    pose = ComposeIncrement(pose, s.increment);
    sum += s.displacement_map_m;
    length += s.length_m;
    if (!s.event.first_of_walk) {
      EXPECT_NEAR(s.length_m, 0.3 * 2.0 + 0.1, 0.02);
    }
  }
  // Composing body-frame increments reproduces the map-frame displacement sum.
  EXPECT_NEAR((pose.position_m - sum).norm(), 0.0, 1e-6);
  EXPECT_NEAR(sum.norm(), length, 1e-6);
  EXPECT_NEAR(std::atan2(sum.y(), sum.x()), heading_world + 0.25, 1e-6);
}

TEST(PdrTest, EmptyAndBrokenTracesGiveNoSteps) {
  EXPECT_TRUE(RunPdr(core::SensorTrace{}, PdrOptions{}).empty());
  core::SensorTrace junk;
  for (int i = 0; i < 500; ++i) {
    core::ImuSample s;
    s.stamp_ns = (i % 7) * 1'000'000;  // time jumping back and forth
    s.linear_acceleration_mps2 = Eigen::Vector3d::Constant(i % 3 == 0 ? std::nan("") : 9.81);
    s.world_from_device = Eigen::Quaterniond(0, 0, 0, 0);
    junk.imu.push_back(s);
  }
  EXPECT_TRUE(RunPdr(junk, PdrOptions{}).empty());
  PdrOptions bad;
  bad.step_length_sigma_m = -1.0;
  EXPECT_THROW(Pdr{bad}, std::invalid_argument);
}

// Ground-truth walked distance between the first and last waypoint, and the
// PDR distance of the steps in between.
struct WalkDistance {
  double gt_m = 0.0, pdr_m = 0.0;
};

WalkDistance Distances(const std::vector<PdrSegment>& segments) {
  WalkDistance d;
  for (const PdrSegment& s : segments) {
    d.gt_m += s.gt_displacement_m.norm();
    d.pdr_m += s.pdr_distance_m;
  }
  return d;
}

TEST(PdrTest, BundledRealSampleLeaveOneOut) {
  // Real data (ILC site1 F3, three walks bundled with the project): calibrate
  // on two walks, check the third.
  const fs::path dir = emloc::testing::SourceDir() / "data/sample/ilc/site1_F3";
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (e.path().string().find(".txt") != std::string::npos) files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  ASSERT_EQ(files.size(), 3u);
  std::vector<core::SensorTrace> traces(files.size());
  std::vector<std::vector<PdrStep>> steps;
  for (size_t i = 0; i < files.size(); ++i) {
    std::string error;
    ASSERT_TRUE(sensing::ReadIlcPathFile(files[i], &traces[i], &error)) << error;
    ASSERT_GE(traces[i].waypoints.size(), 3u);
    steps.push_back(RunPdr(traces[i], PdrOptions{}));
  }
  for (size_t test = 0; test < files.size(); ++test) {
    std::vector<StepLengthSegment> calib;
    for (size_t i = 0; i < files.size(); ++i) {
      if (i == test) continue;
      for (const PdrSegment& s : SegmentsFromWaypoints(steps[i], traces[i].waypoints)) {
        calib.push_back({s.gt_displacement_m.norm(), s.step_frequencies_hz});
      }
    }
    const auto c = CalibrateStepLength(calib);
    ASSERT_TRUE(c.has_value()) << "test walk " << test;
    PdrOptions options;
    options.step_length.alpha_m_per_hz = c->alpha_m_per_hz;
    options.step_length.b_m = c->b_m;
    const auto test_steps = RunPdr(traces[test], options);
    std::vector<double> f;
    for (const PdrStep& s : test_steps) {
      if (!s.event.first_of_walk) f.push_back(s.event.frequency_hz);
    }
    ASSERT_GT(f.size(), 20u);
    std::nth_element(f.begin(), f.begin() + f.size() / 2, f.end());
    const double median_f = f[f.size() / 2];
    EXPECT_GT(median_f, 1.2) << "test walk " << test;
    EXPECT_LT(median_f, 2.5) << "test walk " << test;
    const WalkDistance d = Distances(SegmentsFromWaypoints(test_steps, traces[test].waypoints));
    ASSERT_GT(d.gt_m, 10.0);
    RecordProperty("walk" + std::to_string(test) + "_distance_ratio", std::to_string(d.pdr_m / d.gt_m));
    RecordProperty("walk" + std::to_string(test) + "_median_frequency_hz", std::to_string(median_f));
    EXPECT_LT(std::abs(d.pdr_m - d.gt_m) / d.gt_m, 0.25)
        << "test walk " << test << ": pdr " << d.pdr_m << " m, ground truth " << d.gt_m << " m";
  }
}

TEST(PdrTest, BundledRealSampleWithoutRotationVector) {
  // Real data: the same walks with the phone's rotation vector ignored. Up
  // then comes from the gravity low-pass and heading from gyro + magnetometer;
  // both must agree with the rotation-vector pipeline.
  const fs::path dir = emloc::testing::SourceDir() / "data/sample/ilc/site1_F3";
  for (const auto& e : fs::directory_iterator(dir)) {
    if (e.path().string().find(".txt") == std::string::npos) continue;
    core::SensorTrace trace;
    std::string error;
    ASSERT_TRUE(sensing::ReadIlcPathFile(e.path(), &trace, &error)) << error;
    PdrOptions no_rv;
    no_rv.step.use_rotation_vector = false;
    no_rv.heading.use_rotation_vector = false;
    const auto with = RunPdr(trace, PdrOptions{});
    const auto without = RunPdr(trace, no_rv);
    ASSERT_FALSE(with.empty());
    EXPECT_NEAR(static_cast<double>(without.size()), static_cast<double>(with.size()), 0.05 * with.size() + 1)
        << e.path().filename();
    // Heading of the nearest step in time, after the first 5 s (the
    // complementary filter starts on the raw magnetometer heading).
    std::vector<double> diff_deg;
    size_t j = 0;
    for (const PdrStep& s : with) {
      if (s.event.stamp_ns < with.front().event.stamp_ns + 5'000'000'000) continue;
      while (j + 1 < without.size() && without[j + 1].event.stamp_ns <= s.event.stamp_ns) ++j;
      if (j < without.size()) {
        diff_deg.push_back(std::abs(WrapAngleRad(without[j].heading_map_rad - s.heading_map_rad)) * 180.0 / M_PI);
      }
    }
    ASSERT_GT(diff_deg.size(), 10u);
    std::nth_element(diff_deg.begin(), diff_deg.begin() + diff_deg.size() / 2, diff_deg.end());
    RecordProperty(e.path().filename().string() + "_heading_diff_deg", std::to_string(diff_deg[diff_deg.size() / 2]));
    EXPECT_LT(diff_deg[diff_deg.size() / 2], 10.0) << e.path().filename();
  }
}

}  // namespace
}  // namespace emloc::odometry
