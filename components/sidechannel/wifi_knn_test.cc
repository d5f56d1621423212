#include "emloc/sidechannel/wifi_knn.h"

#include <gtest/gtest.h>

namespace emloc::sidechannel {
namespace {

constexpr int64_t kS = 1'000'000'000;

core::WifiScan Scan(int64_t stamp_ns, const std::vector<std::pair<uint64_t, float>>& readings, int64_t age_ns = 0) {
  core::WifiScan scan;
  scan.stamp_ns = stamp_ns;
  for (const auto& [bssid, rssi] : readings) {
    core::WifiObservation o;
    o.bssid = bssid;
    o.rssi_dbm = rssi;
    o.last_seen_ns = stamp_ns - age_ns;
    scan.observations.push_back(o);
  }
  return scan;
}

// Three APs along a 10 m line; a reference every metre, RSSI falling 5 dB per metre from each AP.
std::vector<std::pair<core::WifiScan, Eigen::Vector2d>> Line() {
  std::vector<std::pair<core::WifiScan, Eigen::Vector2d>> refs;
  for (int x = 0; x <= 10; ++x) {
    refs.push_back({Scan(x * kS, {{1, static_cast<float>(-40 - 5 * x)}, {2, static_cast<float>(-40 - 5 * std::abs(x - 5))},
                                  {3, static_cast<float>(-40 - 5 * (10 - x))}}),
                    Eigen::Vector2d(x, 0.0)});
  }
  return refs;
}

TEST(WifiKnnTest, PlacesAScanAtItsNeighboursMean) {
  WifiKnnOptions options;
  options.k = 1;
  const WifiKnn knn(Line(), options);
  EXPECT_EQ(knn.NumReferences(), 11u);
  EXPECT_EQ(knn.NumAps(), 3u);
  // A scan as heard at x = 3 (and an AP the map never heard, ignored).
  const auto at3 = knn.Locate(Scan(100 * kS, {{1, -55}, {2, -50}, {3, -75}, {99, -30}}));
  ASSERT_TRUE(at3);
  EXPECT_NEAR(at3->x(), 3.0, 1e-9);
  options.k = 3;
  const WifiKnn three(Line(), options);
  const auto mean = three.Locate(Scan(100 * kS, {{1, -55}, {2, -50}, {3, -75}}));
  ASSERT_TRUE(mean);
  EXPECT_NEAR(mean->x(), 3.0, 1e-9);  // 2, 3 and 4
  options.k = 50;  // more neighbours than references: all of them
  const auto all = WifiKnn(Line(), options).Locate(Scan(100 * kS, {{1, -55}}));
  ASSERT_TRUE(all);
  EXPECT_NEAR(all->x(), 5.0, 1e-9);
}

TEST(WifiKnnTest, StaleAndMissingReadings) {
  WifiKnnOptions options;
  options.k = 1;
  const WifiKnn knn(Line(), options);
  // Only AP 1, cached 5 s ago: dropped, nothing fresh is left.
  EXPECT_FALSE(knn.Locate(Scan(100 * kS, {{1, -40}}, 5 * kS)));
  // Only an unknown AP.
  EXPECT_FALSE(knn.Locate(Scan(100 * kS, {{77, -40}})));
  // AP 1 alone at -40 dBm (APs 2 and 3 count as -100 in the query): the x = 0 reference, which
  // hears AP 1 at -40 and AP 3 at -90, is nearest.
  const auto near0 = knn.Locate(Scan(100 * kS, {{1, -40}}));
  ASSERT_TRUE(near0);
  EXPECT_NEAR(near0->x(), 0.0, 1e-9);
  // Heard twice: the strongest reading counts.
  const auto twice = knn.Locate(Scan(100 * kS, {{1, -90}, {1, -40}}));
  ASSERT_TRUE(twice);
  EXPECT_NEAR(twice->x(), 0.0, 1e-9);
  EXPECT_FALSE(WifiKnn({}, options).Locate(Scan(0, {{1, -40}})));
  options.k = 0;
  EXPECT_THROW(WifiKnn(Line(), options), std::invalid_argument);
}

}  // namespace
}  // namespace emloc::sidechannel
