// The simulated world: path loss, smooth deterministic fields, AP placement independent of where
// one looks, and model checks.

#include <cmath>
#include <map>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "emloc/simulation/calibration.h"
#include "emloc/simulation/sensor_model.h"
#include "tests/testing/test_env.h"

namespace emloc::simulation {
namespace {

TEST(SensorModelTest, DefaultsPassCheckAndBadValuesAreRejected) {
  std::string error;
  EXPECT_TRUE(SensorModel{}.Check(&error)) << error;
  SensorModel m;
  m.path_loss_exponent = 0.0;
  EXPECT_FALSE(m.Check(&error));
  EXPECT_NE(error.find("path_loss_exponent"), std::string::npos);
  m = SensorModel{};
  m.scan_interval_s = std::nan("");
  EXPECT_FALSE(m.Check(&error));
  EXPECT_NE(error.find("scan_interval_s"), std::string::npos);
  m = SensorModel{};
  m.detection_floor_dbm = m.tx_power_dbm + 1.0;
  EXPECT_FALSE(m.Check(&error));
  m = SensorModel{};
  m.odometry_scale_error = 0.5;
  EXPECT_FALSE(m.Check(&error));
  EXPECT_NE(error.find("odometry_scale_error"), std::string::npos);
  m.odometry_scale_error = std::nan("");
  EXPECT_FALSE(m.Check(&error));
  m.odometry_scale_error = -0.01;
  EXPECT_TRUE(m.Check(&error)) << error;
  m = SensorModel{};
  m.magnetic_correlation_m = -1.0;
  EXPECT_THROW(SimulatedWorld(m, 1), std::invalid_argument);
}

TEST(SensorModelTest, PathLossIsMonotoneOnAverage) {
  // A denser AP layout so every distance bin is well populated (same law as site1/F3).
  SensorModel model;
  model.ap_density_per_100m2 = 3.0;
  const SimulatedWorld world(model, testing::kRandomSeed);
  // Mean RSSI over all APs near the origin, binned by distance: decreasing with distance.
  std::map<int, std::pair<double, int>> bins;  // 10 m bins
  for (double x = -20.0; x <= 20.0; x += 10.0) {
    for (double y = -20.0; y <= 20.0; y += 10.0) {
      const Eigen::Vector2d p(x, y);
      for (const SimulatedAp* ap : world.ApsNear(p)) {
        const double d = (ap->position_m - p).norm();
        if (d > 80.0) continue;
        auto& b = bins[static_cast<int>(d / 10.0)];
        b.first += world.MeanRssiDbm(*ap, p);
        b.second += 1;
      }
    }
  }
  ASSERT_GE(bins.size(), 6u);
  double prev = 1e9;
  for (const auto& [bin, sum] : bins) {
    ASSERT_GT(sum.second, 20) << "bin " << bin;
    const double mean = sum.first / sum.second;
    EXPECT_LT(mean, prev) << "bin " << bin;
    prev = mean;
  }
}

TEST(SensorModelTest, FieldsAreDeterministicPerSeedAndSmooth) {
  const SensorModel model;
  const SimulatedWorld a(model, 7), b(model, 7), c(model, 8);
  const Eigen::Vector2d p(3.3, -12.0);
  EXPECT_EQ(a.MagneticMagnitudeUt(p), b.MagneticMagnitudeUt(p));
  EXPECT_NE(a.MagneticMagnitudeUt(p), c.MagneticMagnitudeUt(p));
  // Smooth: 5 cm apart differ far less than points several correlation lengths apart.
  double near_sq = 0.0, far_sq = 0.0, mean = 0.0, sq = 0.0;
  const int n = 400;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d q(0.37 * i, 0.11 * i);
    const double v = a.MagneticMagnitudeUt(q);
    mean += v;
    sq += v * v;
    near_sq += std::pow(v - a.MagneticMagnitudeUt(q + Eigen::Vector2d(0.05, 0.0)), 2);
    far_sq += std::pow(v - a.MagneticMagnitudeUt(q + Eigen::Vector2d(5.0 * model.magnetic_correlation_m, 0.0)), 2);
  }
  mean /= n;
  const double std = std::sqrt(sq / n - mean * mean);
  EXPECT_LT(std::sqrt(near_sq / n), 0.1 * std::sqrt(far_sq / n));
  // The field has the model's mean and spread (within sampling error of a smooth field).
  EXPECT_NEAR(mean, model.magnetic_mean_ut, 0.5 * model.magnetic_std_ut);
  EXPECT_NEAR(std, model.magnetic_std_ut, 0.4 * model.magnetic_std_ut);
}

TEST(SensorModelTest, ScansAreDeterministicAndApsDoNotDependOnWhereOneLooksFirst) {
  const SensorModel model;
  const Eigen::Vector2d p(10.0, 5.0);
  const SimulatedWorld a(model, 3);
  SimulatedWorld b(model, 3);
  b.Scan(Eigen::Vector2d(500.0, -300.0), 1);  // b generates other tiles first
  const auto sa = a.Scan(p, 42), sb = b.Scan(p, 42);
  ASSERT_EQ(sa.size(), sb.size());
  ASSERT_FALSE(sa.empty());
  for (size_t i = 0; i < sa.size(); ++i) {
    EXPECT_EQ(sa[i].first->bssid, sb[i].first->bssid);
    EXPECT_EQ(sa[i].second, sb[i].second);
    EXPECT_GE(sa[i].second, model.detection_floor_dbm);
    EXPECT_EQ(sa[i].first->bssid >> 40, 0x02u);  // locally administered: simulated
  }
  EXPECT_LE(sa.size(), static_cast<size_t>(model.max_aps_per_scan));
  // Another noise stream changes the values, not the APs' positions.
  const auto other = a.Scan(p, 43);
  bool differs = false;
  for (size_t i = 0; i < std::min(sa.size(), other.size()); ++i) differs |= sa[i].second != other[i].second;
  EXPECT_TRUE(differs);
  EXPECT_THROW(a.Scan(Eigen::Vector2d(std::nan(""), 0.0), 1), std::invalid_argument);
}

TEST(SensorModelTest, ExpectedApsPerScanMatchesSimulatedScans) {
  const SensorModel model;
  const SimulatedWorld world(model, 11);
  double total = 0.0;
  int n = 0;
  for (int i = 0; i < 60; ++i, ++n) {
    total += world.Scan(Eigen::Vector2d(7.0 * i, -3.0 * i), i).size();
  }
  const double expected = std::min<double>(ExpectedApsPerScan(model), model.max_aps_per_scan);
  EXPECT_NEAR(total / n, expected, 0.25 * expected);
}

}  // namespace
}  // namespace emloc::simulation
