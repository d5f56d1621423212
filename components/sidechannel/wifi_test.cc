#include "emloc/sidechannel/wifi.h"

#include <cmath>
#include <random>

#include "tests/testing/test_env.h"

namespace emloc::sidechannel {
namespace {

WifiFingerprint Fp(std::vector<std::pair<uint64_t, float>> aps, float var = 16.0f) {
  WifiFingerprint fp;
  for (auto [b, m] : aps) fp.aps.push_back({b, m, var, 1});
  return fp;
}

TEST(WifiTest, KlOfIdenticalIsZeroAndGrowsWithMeanShift) {
  EXPECT_NEAR(GaussianKl(-60, 16, -60, 16), 0.0, 1e-12);
  WifiLikelihoodOptions options;
  const WifiFingerprint a = Fp({{1, -60}, {2, -70}, {3, -80}});
  EXPECT_NEAR(WifiDivergence(a, a, options), 0.0, 1e-9);
  EXPECT_NEAR(WifiLikelihood(a, a, options), 1.0, 1e-9);
  double last = 0.0;
  for (float shift : {2.0f, 5.0f, 10.0f, 20.0f}) {
    const WifiFingerprint b = Fp({{1, -60 + shift}, {2, -70 + shift}, {3, -80 + shift}});
    const double d = WifiDivergence(a, b, options);
    EXPECT_GT(d, last);
    // Equal variances: KL = shift^2 / (2 var) per AP, averaged over the union.
    EXPECT_NEAR(d, shift * shift / 32.0, 1e-5);
    last = d;
  }
}

TEST(WifiTest, OneSidedApsUseTheNotSeenDistributionAndUnionNormalisation) {
  WifiLikelihoodOptions options;
  const WifiFingerprint query = Fp({{1, -60}, {2, -90}});
  const WifiFingerprint node = Fp({{1, -60}});
  // AP 2 only in the query: KL(query AP || not-seen), averaged over the union of 2 APs.
  const double mv = options.missing_variance_db2;
  const double expected = GaussianKl(-90, 16, -100, mv) / 2.0;
  EXPECT_NEAR(WifiDivergence(query, node, options), expected, 1e-9);
  // A strong AP missing on one side costs more than a weak one.
  const WifiFingerprint strong_missing = Fp({{1, -60}, {2, -40}});
  EXPECT_GT(WifiDivergence(strong_missing, node, options), WifiDivergence(query, node, options));
  // A node sharing one AP with the query is not better than one that matches all of them.
  const WifiFingerprint q3 = Fp({{1, -60}, {2, -65}, {3, -70}});
  const WifiFingerprint full = Fp({{1, -62}, {2, -66}, {3, -71}});
  const WifiFingerprint partial = Fp({{1, -60}});
  EXPECT_LT(WifiDivergence(q3, full, options), WifiDivergence(q3, partial, options));
  // Node-only AP: KL(not-seen || node AP).
  EXPECT_NEAR(WifiDivergence(node, query, options), GaussianKl(-100, mv, -90, 16) / 2.0, 1e-9);
  // With the default "not seen" variance (= the floor) the cost is symmetric: 10 dB below
  // the floor's mean gives 10^2 / (2 * 16) either way, averaged over the union of 2.
  EXPECT_NEAR(WifiDivergence(query, node, options), 100.0 / 32.0 / 2.0, 1e-9);
  EXPECT_NEAR(WifiDivergence(node, query, options), 100.0 / 32.0 / 2.0, 1e-9);
}

TEST(WifiTest, BuildDropsStaleAndAggregatesWindow) {
  std::vector<core::WifiScan> scans(2);
  scans[0].stamp_ns = 10'000'000'000;
  scans[1].stamp_ns = 12'000'000'000;
  auto obs = [](uint64_t b, float rssi, int64_t seen) {
    core::WifiObservation o;
    o.bssid = b;
    o.rssi_dbm = rssi;
    o.last_seen_ns = seen;
    return o;
  };
  scans[0].observations = {obs(1, -50, 10'000'000'000), obs(2, -70, 6'000'000'000)};  // 2 stale
  scans[1].observations = {obs(1, -60, 11'900'000'000), obs(3, NAN, 12'000'000'000)};
  WifiFingerprintOptions options;
  const WifiFingerprint fp = BuildWifiFingerprint(scans, 0, 20'000'000'000, options);
  ASSERT_EQ(fp.aps.size(), 1u);
  EXPECT_EQ(fp.aps[0].bssid, 1u);
  EXPECT_EQ(fp.aps[0].count, 2u);
  EXPECT_NEAR(fp.aps[0].mean_dbm, -55.0, 1e-5);
  EXPECT_NEAR(fp.aps[0].variance_db2, 25.0, 1e-4);  // above the 16 dB^2 floor
  const WifiFingerprint one = BuildWifiFingerprint(scans, 11'000'000'000, 13'000'000'000, options);
  ASSERT_EQ(one.aps.size(), 1u);
  EXPECT_FLOAT_EQ(one.aps[0].variance_db2, 16.0f);  // the floor
  EXPECT_TRUE(BuildWifiFingerprint(scans, 0, 1, options).Empty());
}

TEST(WifiTest, EmptyScansAndFingerprintsDoNotCrash) {
  WifiLikelihoodOptions options;
  const WifiFingerprint empty;
  EXPECT_TRUE(std::isinf(WifiDivergence(empty, empty, options)));
  EXPECT_GT(WifiDivergence(empty, Fp({{1, -60}}), options), 0.0);
  std::vector<core::WifiScan> scans(1);  // a scan with no APs
  EXPECT_TRUE(BuildWifiFingerprint(scans, -1, 1, WifiFingerprintOptions{}).Empty());
  WifiIndex index({empty, Fp({{1, -60}})}, options);
  std::vector<double> d;
  index.Score(empty, &d);
  ASSERT_EQ(d.size(), 2u);
  EXPECT_TRUE(std::isinf(d[0]));
  EXPECT_TRUE(std::isinf(WifiIndex({}, options).Score(Fp({{1, -60}}), &d)));  // no nodes
  EXPECT_TRUE(d.empty());
  WifiLikelihoodOptions bad;
  bad.scale = 0;
  std::string error;
  EXPECT_FALSE(bad.Check(&error));
  EXPECT_THROW(WifiIndex({}, bad), std::invalid_argument);
}

TEST(WifiTest, BatchScoreEqualsPerNodeDivergence) {
  std::mt19937 rng(testing::kRandomSeed);
  std::uniform_int_distribution<int> ap(0, 60);
  std::uniform_real_distribution<float> rssi(-95, -40), var(16, 60);
  auto random_fp = [&]() {
    std::vector<ApDistribution> aps;
    for (int k = 0; k < 20; ++k) aps.push_back({static_cast<uint64_t>(ap(rng)), rssi(rng), var(rng), 1});
    std::sort(aps.begin(), aps.end(), [](auto& a, auto& b) { return a.bssid < b.bssid; });
    aps.erase(std::unique(aps.begin(), aps.end(), [](auto& a, auto& b) { return a.bssid == b.bssid; }),
              aps.end());
    return WifiFingerprint{aps};
  };
  std::vector<WifiFingerprint> nodes;
  for (int i = 0; i < 200; ++i) nodes.push_back(random_fp());
  nodes.push_back(WifiFingerprint{});
  WifiLikelihoodOptions options;
  WifiIndex index(nodes, options);
  std::vector<double> d;
  for (int q = 0; q < 10; ++q) {
    const WifiFingerprint query = random_fp();
    const double best = index.Score(query, &d);
    ASSERT_EQ(d.size(), nodes.size());
    EXPECT_EQ(best, *std::min_element(d.begin(), d.end()));
    for (size_t i = 0; i < nodes.size(); ++i) {
      ASSERT_NEAR(d[i], WifiDivergence(query, nodes[i], options), 1e-6 * (1 + d[i])) << i;
    }
  }
}

}  // namespace
}  // namespace emloc::sidechannel
