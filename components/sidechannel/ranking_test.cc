#include "emloc/sidechannel/ranking.h"

#include <cmath>
#include <limits>

#include "emloc/sensing/ilc_reader.h"
#include "tests/testing/test_env.h"

namespace emloc::sidechannel {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

TEST(RankingTest, TopKOrdersFiniteFirstAndBreaksTiesByIndex) {
  const std::vector<double> v = {3.0, kInf, 1.0, 1.0, NAN, 0.5};
  EXPECT_EQ(TopK(v, 3), (std::vector<uint32_t>{5, 2, 3}));
  EXPECT_EQ(TopK(v, 10).size(), 6u);
  EXPECT_EQ(TopK(v, 10)[4], 1u);  // non-finite last, by index
  EXPECT_TRUE(TopK({}, 5).empty());
}

TEST(RankingTest, FusionIsTheSumOfScaledDivergences) {
  std::vector<double> fused;
  FuseDivergences({1.0, 2.0, kInf}, 2.0, {4.0, kInf, 1.0}, 0.5, &fused);
  ASSERT_EQ(fused.size(), 3u);
  EXPECT_DOUBLE_EQ(fused[0], 0.5 + 8.0);
  EXPECT_DOUBLE_EQ(fused[1], 1.0 + 8.0);  // missing magnetic -> worst finite (4)
  EXPECT_DOUBLE_EQ(fused[2], 1.0 + 2.0);  // missing wifi -> worst finite (2)
  // A modality with no data at all is dropped, not allowed to make everything +inf.
  FuseDivergences({1.0, 2.0}, 1.0, {kInf, kInf}, 1.0, &fused);
  EXPECT_DOUBLE_EQ(fused[0], 1.0);
  EXPECT_DOUBLE_EQ(fused[1], 2.0);
  // Ranking by the sum is ranking by the product of exp(-D/s).
  FuseDivergences({1.0, 2.0}, 1.0, {3.0, 1.0}, 1.0, &fused);
  EXPECT_EQ(TopK(fused, 1)[0], std::exp(-1.0) * std::exp(-3.0) > std::exp(-2.0) * std::exp(-1.0) ? 0u : 1u);
  EXPECT_THROW(FuseDivergences({1.0}, 1.0, {}, 1.0, &fused), std::invalid_argument);
}

TEST(RankingTest, MedianAndAccumulate) {
  EXPECT_DOUBLE_EQ(Median({3, 1, 2}), 2.0);
  EXPECT_DOUBLE_EQ(Median({4, 1, 3, 2}), 2.5);
  EXPECT_TRUE(std::isnan(Median({})));
  RankingResult a, b, total;
  a.scans = 3;
  a.covered = 2;
  b.scans = 1;
  b.covered = 1;
  for (auto* r : {&a, &b}) {
    for (auto& m : r->modality) m.hits = {1, 1, 1};
  }
  Accumulate(a, &total);
  Accumulate(b, &total);
  EXPECT_EQ(total.scans, 4u);
  EXPECT_DOUBLE_EQ(total.HitRate(kWifi, 0), 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(total.Coverage(), 0.75);
  EXPECT_DOUBLE_EQ(RankingResult{}.HitRate(kWifi, 0), 0.0);  // nothing covered, no crash
  RankingOptions bad;
  bad.ks = {0};
  std::string error;
  EXPECT_FALSE(bad.Check(&error));
}

TEST(RankingTest, EmptyGraphAndEmptyQueriesDoNotCrash) {
  core::SensorTrace query;
  query.waypoints = {{0, Eigen::Vector2d(0, 0)}, {10'000'000'000, Eigen::Vector2d(10, 0)}};
  query.wifi.resize(2);  // scans with no APs
  query.wifi[0].stamp_ns = 1'000'000'000;
  query.wifi[1].stamp_ns = 20'000'000'000;  // after the last waypoint: no ground truth
  const Coverage coverage({query.waypoints}, 3.0);
  const RankingResult r = EvaluateRanking(RadioGraph{}, {query, core::SensorTrace{}}, coverage,
                                          RankingOptions{});
  EXPECT_EQ(r.scans, 1u);
  EXPECT_EQ(r.covered, 1u);
  EXPECT_EQ(r.no_magnetic, 1u);
  EXPECT_DOUBLE_EQ(r.HitRate(kProduct, 0), 0.0);
  EXPECT_TRUE(std::isnan(r.MedianError(kWifi)));
}

// A few paths of the real floor under the fixed protocol: the first 12 mapping paths and 3 test
// paths. WiFi and the product must beat random ranking clearly at k = 10.
TEST(RankingTest, SharedSite1F3FewPaths) {
  EMLOC_REQUIRE_SHARED_DATA("ilc/site1/F3");
  std::string error;
  auto split = SplitFloor(testing::SharedDataDir() / "ilc/site1/F3", FloorProtocolOptions{}, &error);
  ASSERT_TRUE(split) << error;
  ASSERT_GE(split->map_paths.size(), 12u);
  ASSERT_GE(split->test_paths.size(), 3u);
  auto read = [&](const std::vector<std::filesystem::path>& paths, size_t n) {
    std::vector<core::SensorTrace> out;
    for (size_t i = 0; i < n; ++i) {
      core::SensorTrace t;
      EXPECT_TRUE(sensing::ReadIlcPathFile(paths[i], &t, &error)) << error;
      t.name = paths[i].filename().string();
      out.push_back(std::move(t));
    }
    return out;
  };
  const auto map_traces = read(split->map_paths, 12);
  const auto test_traces = read(split->test_paths, 3);
  const RadioGraph graph = BuildRadioGraph(map_traces, RadioGraphOptions{});
  std::vector<std::vector<core::Waypoint>> walks;
  for (const auto& t : map_traces) walks.push_back(t.waypoints);
  const Coverage coverage(walks, 3.0);
  const RankingResult r = EvaluateRanking(graph, test_traces, coverage, RankingOptions{});
  ASSERT_GT(r.covered, 5u) << "scans " << r.scans;
  double random = 0.0;  // expected random top-10 hit rate over the same covered scans
  for (const auto& t : test_traces) {
    for (const auto& scan : t.wifi) {
      const auto truth = InterpolateGroundTruth(t.waypoints, scan.stamp_ns);
      if (!truth || !coverage.Covered(*truth)) continue;
      size_t good = 0;
      for (const RadioNode& n : graph.nodes) good += (n.position_m - *truth).norm() <= 3.0;
      double miss = 1.0;
      for (size_t i = 0; i < 10; ++i) {
        miss *= double(graph.nodes.size() - good - i) / double(graph.nodes.size() - i);
      }
      random += 1.0 - miss;
    }
  }
  random /= double(r.covered);
  EXPECT_GT(r.HitRate(kWifi, 2), 2.0 * random) << "random " << random;
  EXPECT_GT(r.HitRate(kProduct, 2), 2.0 * random) << "random " << random;
  EXPECT_LT(r.MedianError(kProduct), 15.0);
}

}  // namespace
}  // namespace emloc::sidechannel
