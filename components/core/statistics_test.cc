#include "emloc/core/statistics.h"

#include <cmath>

#include "tests/testing/test_env.h"

namespace emloc::core {
namespace {

TEST(StatisticsTest, QuantileInterpolatesBetweenOrderStatistics) {
  EXPECT_DOUBLE_EQ(Quantile({4, 1, 3, 2}, 0.5), Median({4, 1, 3, 2}));
  EXPECT_DOUBLE_EQ(Quantile({4, 1, 3, 2}, 0.0), 1.0);
  EXPECT_DOUBLE_EQ(Quantile({4, 1, 3, 2}, 1.0), 4.0);
  EXPECT_DOUBLE_EQ(Quantile({0, 10, 20, 30, 40}, 0.75), 30.0);
  EXPECT_DOUBLE_EQ(Quantile({0, 10}, 0.25), 2.5);
  EXPECT_TRUE(std::isnan(Quantile({}, 0.5)));
}

TEST(StatisticsTest, Median) {
  EXPECT_DOUBLE_EQ(Median({3, 1, 2}), 2.0);
  EXPECT_DOUBLE_EQ(Median({4, 1, 3, 2}), 2.5);
  EXPECT_DOUBLE_EQ(Median({7}), 7.0);
  EXPECT_DOUBLE_EQ(Median({5, 5, 1, 9}), 5.0);
  EXPECT_TRUE(std::isnan(Median({})));
}

}  // namespace
}  // namespace emloc::core
