#include "emloc/odometry/step_length.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "tests/testing/test_env.h"

namespace emloc::odometry {
namespace {

std::vector<StepLengthSegment> SyntheticSegments(double alpha, double b, double noise_m, int count,
                                                 std::mt19937* rng) {
  std::uniform_real_distribution<double> mean_f(1.3, 2.3), jitter(-0.1, 0.1);
  std::uniform_int_distribution<int> steps(5, 30);
  std::normal_distribution<double> noise(0.0, noise_m);
  std::vector<StepLengthSegment> segments;
  for (int s = 0; s < count; ++s) {
    StepLengthSegment seg;
    const double f0 = mean_f(*rng);  // each walk segment has its own pace
    const int n = steps(*rng);
    for (int i = 0; i < n; ++i) {
      const double f = f0 + jitter(*rng);
      seg.step_frequencies_hz.push_back(f);
      seg.distance_m += alpha * f + b;
    }
    seg.distance_m += noise(*rng);
    segments.push_back(seg);
  }
  return segments;
}

TEST(StepLengthTest, CalibrationRecoversAlphaAndB) {
  std::mt19937 rng(emloc::testing::kRandomSeed);
  const auto segments = SyntheticSegments(0.35, 0.12, 0.1, 80, &rng);
  const auto c = CalibrateStepLength(segments);
  ASSERT_TRUE(c.has_value());
  EXPECT_NEAR(c->alpha_m_per_hz, 0.35, 0.01);
  EXPECT_NEAR(c->b_m, 0.12, 0.02);
  EXPECT_NEAR(c->rms_error_m, 0.1, 0.03);
  EXPECT_GE(c->segments_used, 75u);
}

TEST(StepLengthTest, OutlierSegmentsAreRejected) {
  std::mt19937 rng(emloc::testing::kRandomSeed + 1);
  auto segments = SyntheticSegments(0.3, 0.2, 0.05, 60, &rng);
  segments[3].distance_m += 25.0;  // a stop or a detour between two waypoints
  segments[17].distance_m *= 0.3;
  const auto c = CalibrateStepLength(segments);
  ASSERT_TRUE(c.has_value());
  EXPECT_NEAR(c->alpha_m_per_hz, 0.3, 0.01);
  EXPECT_NEAR(c->b_m, 0.2, 0.02);
  EXPECT_GE(c->segments_rejected, 2u);
  StepLengthCalibrationOptions no_rejection;
  no_rejection.outlier_factor = 0.0;
  const auto plain = CalibrateStepLength(segments, no_rejection);
  ASSERT_TRUE(plain.has_value());
  EXPECT_GT(plain->rms_error_m, 2.0 * c->rms_error_m);
}

TEST(StepLengthTest, DegenerateInputGivesNoCalibration) {
  EXPECT_FALSE(CalibrateStepLength({}).has_value());
  // Every step at the same frequency: alpha and b cannot be separated.
  std::vector<StepLengthSegment> same;
  for (int n = 5; n < 15; ++n) same.push_back({0.8 * n, std::vector<double>(n, 1.8)});
  EXPECT_FALSE(CalibrateStepLength(same).has_value());
  // Segments too short or with too few steps are ignored.
  std::vector<StepLengthSegment> tiny = {{0.5, {1.5, 1.6, 1.7}}, {10.0, {1.8}}};
  EXPECT_FALSE(CalibrateStepLength(tiny).has_value());
  StepLengthCalibrationOptions bad;
  bad.max_iterations = 0;
  EXPECT_THROW(CalibrateStepLength(same, bad), std::invalid_argument);
}

TEST(StepLengthTest, ModelClampsAndPredicts) {
  StepLengthModel m;
  m.alpha_m_per_hz = 0.4;
  m.b_m = 0.1;
  EXPECT_NEAR(m.LengthM(1.5), 0.7, 1e-12);
  EXPECT_NEAR(m.LengthM(10.0), m.max_length_m, 1e-12);
  EXPECT_NEAR(m.LengthM(-3.0), m.min_length_m, 1e-12);
  EXPECT_NEAR(m.LengthM(std::nan("")), m.min_length_m, 1e-12);
  EXPECT_NEAR(PredictedDistanceM(m, {0.0, {1.5, 1.5, 2.0}}), 0.7 + 0.7 + 0.9, 1e-12);
  std::string error;
  EXPECT_TRUE(m.Check(&error));
  m.max_length_m = 0.1;
  EXPECT_FALSE(m.Check(&error));
}

}  // namespace
}  // namespace emloc::odometry
