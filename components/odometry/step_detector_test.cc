#include "emloc/odometry/step_detector.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include <gtest/gtest.h>

#include "emloc/odometry/synthetic_walk.h"
#include "tests/testing/test_env.h"

namespace emloc::odometry {
namespace {

Eigen::Quaterniond RandomOrientation(std::mt19937* rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  Eigen::Quaterniond q(n(*rng), n(*rng), n(*rng), n(*rng));
  return q.normalized();
}

std::vector<StepEvent> Detect(const core::SensorTrace& trace, StepDetector* detector) {
  std::vector<StepEvent> steps;
  for (const auto& s : trace.imu) {
    if (auto e = detector->Add(s)) steps.push_back(*e);
  }
  return steps;
}

double MedianFrequency(const std::vector<StepEvent>& steps) {
  std::vector<double> f;
  for (const auto& s : steps) {
    if (!s.first_of_walk) f.push_back(s.frequency_hz);
  }
  if (f.empty()) return 0.0;
  std::nth_element(f.begin(), f.begin() + f.size() / 2, f.end());
  return f[f.size() / 2];
}

struct WalkCase {
  double frequency_hz;
  bool with_rotation_vector;
};

class SyntheticWalkTest : public ::testing::TestWithParam<WalkCase> {};

TEST_P(SyntheticWalkTest, CountAndFrequencyAnyOrientation) {
  std::mt19937 rng(emloc::testing::kRandomSeed);
  for (int trial = 0; trial < 5; ++trial) {
    SyntheticWalkOptions walk;
    walk.duration_s = 30.0;
    walk.step_frequency_hz = GetParam().frequency_hz;
    walk.with_rotation_vector = GetParam().with_rotation_vector;
    walk.world_from_device = RandomOrientation(&rng);
    walk.accel_noise_mps2 = 0.3;
    walk.seed = rng();
    const auto trace = MakeSyntheticWalk(walk);
    StepDetector detector;
    const auto steps = Detect(trace, &detector);
    // One peak per period; the first period is partly lost while the filters settle.
    const double truth = walk.duration_s * walk.step_frequency_hz;
    EXPECT_NEAR(static_cast<double>(steps.size()), truth, 2.0) << "trial " << trial;
    EXPECT_NEAR(MedianFrequency(steps), walk.step_frequency_hz, 0.05 * walk.step_frequency_hz)
        << "trial " << trial;
    EXPECT_EQ(detector.stats().steps, static_cast<int64_t>(steps.size()));
  }
}

INSTANTIATE_TEST_SUITE_P(Frequencies, SyntheticWalkTest,
                         ::testing::Values(WalkCase{1.4, true}, WalkCase{1.8, true}, WalkCase{2.3, true},
                                           WalkCase{1.4, false}, WalkCase{1.8, false},
                                           WalkCase{2.3, false}));

// A heel strike often gives two peaks ~0.1 s apart; only the first is a step.
core::SensorTrace DoublePeakTrace(int cycles, double period_s, double rate_hz) {
  core::SensorTrace trace;
  const int per_cycle = static_cast<int>(period_s * rate_hz);
  const int rest = static_cast<int>(2.0 * rate_hz);  // standing first: the filters settle
  for (int i = 0; i < rest + cycles * per_cycle; ++i) {
    const int k = (i - rest) % per_cycle;
    const double t_in = k / rate_hz;
    double v = 0.0;
    if (i < rest) {
      v = 0.0;
    } else if (t_in < 0.04) {
      v = 3.0;  // first peak
    } else if (t_in < 0.08) {
      v = -3.0;  // dip below the low threshold
    } else if (t_in < 0.12) {
      v = 3.0;  // second peak, 0.08 s later
    } else if (t_in < 0.16) {
      v = -3.0;
    }
    core::ImuSample s;
    s.stamp_ns = 1'000'000'000 + static_cast<int64_t>(std::llround(i / rate_hz * 1e9));
    s.linear_acceleration_mps2 = Eigen::Vector3d(0.0, 0.0, 9.81 + v);
    trace.imu.push_back(s);
  }
  return trace;
}

TEST(StepDetectorTest, MinIntervalRejectsDoublePeaks) {
  const int cycles = 20;
  const auto trace = DoublePeakTrace(cycles, 0.6, 200.0);
  StepDetectorOptions options;
  options.lowpass_cutoff_hz = 30.0;  // keep the 0.04 s pulses apart
  StepDetector detector(options);
  const auto steps = Detect(trace, &detector);
  EXPECT_NEAR(static_cast<double>(steps.size()), cycles, 1.0);
  EXPECT_GE(detector.stats().rejected_double_peaks, cycles - 2);
  for (size_t i = 1; i < steps.size(); ++i) {
    EXPECT_NEAR((steps[i].stamp_ns - steps[i - 1].stamp_ns) * 1e-9, 0.6, 0.02);
  }
  // The same signal without the minimum interval counts both peaks: the
  // rejection above is the option's doing, not the filter's.
  options.min_step_interval_s = 0.02;
  StepDetector permissive(options);
  EXPECT_GE(Detect(trace, &permissive).size(), static_cast<size_t>(2 * cycles - 2));
}

TEST(StepDetectorTest, StandingStillGivesNoSteps) {
  std::mt19937 rng(emloc::testing::kRandomSeed);
  for (bool rv : {true, false}) {
    SyntheticWalkOptions still;
    still.duration_s = 60.0;
    still.vertical_amplitude_mps2 = 0.0;
    still.accel_noise_mps2 = 0.15;  // several times a phone accelerometer's noise
    still.world_from_device = RandomOrientation(&rng);
    still.with_rotation_vector = rv;
    StepDetector detector;
    EXPECT_TRUE(Detect(MakeSyntheticWalk(still), &detector).empty());
    EXPECT_FALSE(detector.walking(still.start_ns + 60'000'000'000));
  }
}

TEST(StepDetectorTest, PauseEndsTheWalk) {
  SyntheticWalkOptions walk;
  walk.duration_s = 10.0;
  auto first = MakeSyntheticWalk(walk);
  walk.start_ns += 15'000'000'000;  // 5 s standing (no samples) after the first walk
  walk.seed = 7;
  const auto second = MakeSyntheticWalk(walk);
  StepDetector detector;
  auto steps = Detect(first, &detector);
  ASSERT_FALSE(steps.empty());
  EXPECT_TRUE(steps.front().first_of_walk);
  EXPECT_TRUE(detector.walking(steps.back().stamp_ns + 1'000'000'000));
  EXPECT_FALSE(detector.walking(steps.back().stamp_ns + 3'000'000'000));
  const auto more = Detect(second, &detector);
  ASSERT_FALSE(more.empty());
  EXPECT_TRUE(more.front().first_of_walk);
  EXPECT_DOUBLE_EQ(more.front().frequency_hz, StepDetectorOptions().default_step_frequency_hz);
  EXPECT_EQ(more.front().index, static_cast<int64_t>(steps.size()));
  EXPECT_EQ(detector.stats().gaps, 1);
}

TEST(StepDetectorTest, MalformedInputNeverCrashes) {
  SyntheticWalkOptions walk;
  walk.duration_s = 20.0;
  auto trace = MakeSyntheticWalk(walk);
  std::vector<core::ImuSample> bad;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (size_t i = 0; i < trace.imu.size(); ++i) {
    bad.push_back(trace.imu[i]);
    if (i % 10 == 3) {  // a NaN sample between two good ones
      core::ImuSample s = trace.imu[i];
      s.stamp_ns += 1000;
      s.linear_acceleration_mps2.x() = nan;
      bad.push_back(s);
    }
    if (i % 25 == 7) bad.push_back(trace.imu[i - 3]);  // a stamp from the past
    if (i % 40 == 11) {  // a broken orientation: falls back to gravity
      core::ImuSample s = trace.imu[i];
      s.stamp_ns += 2000;
      s.world_from_device = Eigen::Quaterniond(2.0, 0.0, 0.0, 0.0);
      bad.push_back(s);
    }
  }
  StepDetector detector;
  std::vector<StepEvent> steps;
  for (const auto& s : bad) {
    if (auto e = detector.Add(s)) steps.push_back(*e);
  }
  const auto& st = detector.stats();
  EXPECT_EQ(st.skipped_non_finite, static_cast<int64_t>((trace.imu.size() + 6) / 10));
  EXPECT_GT(st.skipped_non_monotonic, 0);
  EXPECT_GT(st.ignored_orientation, 0);
  EXPECT_NEAR(static_cast<double>(steps.size()), walk.duration_s * walk.step_frequency_hz, 2.0);
  for (size_t i = 1; i < steps.size(); ++i) EXPECT_GT(steps[i].stamp_ns, steps[i - 1].stamp_ns);

  StepDetector empty;
  EXPECT_TRUE(Detect(core::SensorTrace{}, &empty).empty());
  EXPECT_EQ(empty.stats().samples, 0);
}

TEST(StepDetectorTest, OptionsAreChecked) {
  StepDetectorOptions options;
  std::string error;
  EXPECT_TRUE(options.Check(&error)) << error;
  options.low_threshold_mps2 = options.high_threshold_mps2 + 1.0;
  EXPECT_FALSE(options.Check(&error));
  EXPECT_NE(error.find("threshold"), std::string::npos);
  EXPECT_THROW(StepDetector{options}, std::invalid_argument);
  options = {};
  options.max_step_interval_s = 0.1;  // below min_step_interval_s
  EXPECT_FALSE(options.Check(&error));
  options = {};
  options.lowpass_cutoff_hz = std::nan("");
  EXPECT_FALSE(options.Check(&error));
}

}  // namespace
}  // namespace emloc::odometry
