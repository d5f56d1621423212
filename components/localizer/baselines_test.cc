// Baselines A2 (product ranking) and A3 (SVM ranking) on a SIMULATED floor (synthetic_floor.h).
#include <random>

#include <gtest/gtest.h>

#include "emloc/localizer/product_ranking.h"
#include "emloc/localizer/svm_ranking.h"
#include "emloc/localizer/synthetic_floor.h"
#include "tests/testing/test_env.h"

namespace emloc::localizer {
namespace {

TEST(ProductRankingTest, RanksTheScanPlaceFirst) {
  const SyntheticFloor floor = MakeSyntheticFloor({});
  const LocalizerMap map = floor.MakeMap();
  const ProductRanking a2(map, {});
  std::mt19937 rng(testing::kRandomSeed);
  int hits = 0;
  for (uint32_t n = 0; n < map.NumNodes(); n += 7) {
    SideChannelObservation obs;
    obs.wifi = floor.Observe(map.Position(n), &rng);
    const auto top = a2.Rank(obs, 5);
    ASSERT_EQ(top.size(), 5u);
    hits += (map.Position(top[0]) - map.Position(n)).norm() <= 3.0;
  }
  EXPECT_GT(hits, static_cast<int>(map.NumNodes() / 7) / 2);
  EXPECT_TRUE(a2.Rank(SideChannelObservation{}, 5).empty());
  SideChannelObservation bad;
  bad.magnetic = {std::numeric_limits<float>::quiet_NaN()};
  EXPECT_THROW(a2.Rank(bad, 5), std::invalid_argument);
  ProductRankingOptions o;
  o.wifi_scale = 0.0;
  EXPECT_THROW(ProductRanking(map, o), std::invalid_argument);
}

TEST(SvmRankingTest, TrainsOnMapScansAndRanksCells) {
  const SyntheticFloor floor = MakeSyntheticFloor({});
  const LocalizerMap map = floor.MakeMap();
  std::mt19937 rng(testing::kRandomSeed);
  std::vector<SvmTrainingSample> train;
  for (int rep = 0; rep < 3; ++rep) {
    for (uint32_t n = 0; n < map.NumNodes(); ++n) train.push_back({floor.Observe(map.Position(n), &rng), map.Position(n)});
  }
  const SvmRanking a3(map, train, {});
  EXPECT_GT(a3.NumCells(), 10u);
  int hits1 = 0, hits5 = 0, total = 0;
  for (uint32_t n = 3; n < map.NumNodes(); n += 5) {
    SideChannelObservation obs;
    obs.wifi = floor.Observe(map.Position(n), &rng);
    const auto top = a3.Rank(obs, 5);
    ASSERT_EQ(top.size(), 5u);
    ++total;
    hits1 += (map.Position(top[0]) - map.Position(n)).norm() <= 5.0;
    for (uint32_t t : top) {
      if ((map.Position(t) - map.Position(n)).norm() <= 5.0) {
        ++hits5;
        break;
      }
    }
  }
  EXPECT_GT(hits1, total / 2);
  EXPECT_GE(hits5, hits1);
  EXPECT_TRUE(a3.Rank(SideChannelObservation{}, 5).empty());
  // Too little training data, bad options.
  EXPECT_THROW(SvmRanking(map, {train[0]}, {}), std::invalid_argument);
  SvmRankingOptions o;
  o.cell_size_m = -1;
  EXPECT_THROW(SvmRanking(map, train, o), std::invalid_argument);
}

}  // namespace
}  // namespace emloc::localizer
