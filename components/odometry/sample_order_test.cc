#include "emloc/odometry/sample_order.h"

#include <stdexcept>

#include <gtest/gtest.h>

namespace emloc::odometry {
namespace {

constexpr int64_t kS = 1'000'000'000;
constexpr int64_t kT0 = 1'574'000'000 * kS;
using Verdict = SampleOrder::Verdict;

TEST(SampleOrderTest, OlderSamplesAreOutOfOrderAndTheStreamGoesOn) {
  SampleOrder order;
  EXPECT_EQ(order.Add(kT0), Verdict::kInOrder);
  EXPECT_EQ(order.Add(kT0 + kS), Verdict::kInOrder);
  EXPECT_EQ(order.Add(kT0 + kS), Verdict::kInOrder);  // an equal stamp is not older
  EXPECT_EQ(order.Add(kT0 + kS / 2), Verdict::kOutOfOrder);
  // Many late samples within clock_jump_s are never a jump.
  for (int i = 0; i < 10; ++i) EXPECT_EQ(order.Add(kT0 - 5 * kS + i * kS / 10), Verdict::kOutOfOrder) << i;
  EXPECT_EQ(order.newest_ns(), kT0 + kS);
  EXPECT_EQ(order.Add(kT0 + 2 * kS), Verdict::kInOrder);
  EXPECT_EQ(order.last_jump_ns(), 0);
}

TEST(SampleOrderTest, ABackwardsJumpIsConfirmedByARunInOrder) {
  SampleOrder order;  // 10 s, 3 in a row
  for (int i = 0; i <= 20; ++i) ASSERT_EQ(order.Add(kT0 + i * kS), Verdict::kInOrder);
  // One stale sample an hour back, then the stream goes on: dropped, no jump.
  EXPECT_EQ(order.Add(kT0 - 3600 * kS), Verdict::kOutOfOrder);
  EXPECT_EQ(order.Add(kT0 + 21 * kS), Verdict::kInOrder);
  // The clock jumps back an hour: the third sample of the run confirms it, later ones are used.
  const int64_t jumped = kT0 - 3600 * kS;
  EXPECT_EQ(order.Add(jumped), Verdict::kOutOfOrder);
  EXPECT_EQ(order.Add(jumped + kS / 50), Verdict::kOutOfOrder);
  EXPECT_EQ(order.Add(jumped + 2 * kS / 50), Verdict::kClockJump);
  EXPECT_EQ(order.last_jump_ns(), kT0 + 21 * kS - (jumped + 2 * kS / 50));
  EXPECT_EQ(order.newest_ns(), jumped + 2 * kS / 50);
  for (int i = 3; i < 100; ++i) EXPECT_EQ(order.Add(jumped + i * kS / 50), Verdict::kInOrder) << i;
  // On the new clock the usual rule holds.
  EXPECT_EQ(order.Add(jumped + 2 * kS), Verdict::kInOrder);
  EXPECT_EQ(order.Add(jumped + kS), Verdict::kOutOfOrder);
}

TEST(SampleOrderTest, ARunNotInOrderStartsAgain) {
  SampleOrderOptions options;
  options.clock_jump_confirm = 2;
  SampleOrder order(options);
  ASSERT_EQ(order.Add(kT0), Verdict::kInOrder);
  const int64_t back = kT0 - 60 * kS;
  EXPECT_EQ(order.Add(back + kS), Verdict::kOutOfOrder);
  EXPECT_EQ(order.Add(back), Verdict::kOutOfOrder);  // older than the run's last: a new run
  EXPECT_EQ(order.Add(kT0), Verdict::kInOrder);      // an in-order sample ends the run
  EXPECT_EQ(order.Add(back + 2 * kS), Verdict::kOutOfOrder);
  EXPECT_EQ(order.Add(back + 3 * kS), Verdict::kClockJump);
  EXPECT_EQ(order.last_jump_ns(), 57 * kS);
}

TEST(SampleOrderTest, ResetAcceptsTheNextSample) {
  SampleOrder order;
  ASSERT_EQ(order.Add(kT0), Verdict::kInOrder);
  order.Reset();
  EXPECT_EQ(order.newest_ns(), 0);
  EXPECT_EQ(order.Add(kT0 - 3600 * kS), Verdict::kInOrder);
  EXPECT_EQ(order.Add(kT0 - 3601 * kS), Verdict::kOutOfOrder);
}

TEST(SampleOrderTest, OptionsAreChecked) {
  std::string error;
  SampleOrderOptions options;
  EXPECT_TRUE(options.Check(&error)) << error;
  options.clock_jump_confirm = 0;
  EXPECT_FALSE(options.Check(&error));
  EXPECT_NE(error.find("clock_jump_confirm"), std::string::npos) << error;
  options = {};
  options.clock_jump_s = 0.0;
  EXPECT_FALSE(options.Check(&error));
  EXPECT_THROW(SampleOrder{options}, std::invalid_argument);
}

}  // namespace
}  // namespace emloc::odometry
