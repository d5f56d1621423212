#include "components/core/statistics.h"

#include <cmath>

#include "tests/testing/test_env.h"

namespace emloc::core {
namespace {

TEST(StatisticsTest, Median) {
  EXPECT_DOUBLE_EQ(Median({3, 1, 2}), 2.0);
  EXPECT_DOUBLE_EQ(Median({4, 1, 3, 2}), 2.5);
  EXPECT_DOUBLE_EQ(Median({7}), 7.0);
  EXPECT_DOUBLE_EQ(Median({5, 5, 1, 9}), 5.0);
  EXPECT_TRUE(std::isnan(Median({})));
}

}  // namespace
}  // namespace emloc::core
