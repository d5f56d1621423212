#include "emloc/core/json.h"

#include <cmath>
#include <filesystem>

#include <gtest/gtest.h>

#include "tests/testing/test_env.h"

namespace emloc::core {
namespace {

TEST(Json, RealRoundsToSignificantDigitsAndKeepsIntegersIntegral) {
  EXPECT_EQ(Real(0.123456789).dump(), "0.123457");
  EXPECT_EQ(Real(2.0).dump(), "2");
  EXPECT_EQ(Real(1234567.0).dump(), "1234570");
  EXPECT_EQ(Real(-3.5e-7).dump(), "-3.5e-07");
  EXPECT_EQ(Real(std::nan("")).dump(), "null");
  EXPECT_EQ(Real(1.0 / 0.0).dump(), "null");
  EXPECT_EQ(Real(3.14159, 3).dump(), "3.14");
  EXPECT_EQ(Fixed(2.71828, 2).dump(), "2.72");
  EXPECT_EQ(Fixed(2.0, 2).dump(), "2");
}

TEST(Json, DumpKeepsKeyOrderAndWritesAtomically) {
  Json j;
  j["zeta"] = 1;
  j["alpha"] = "two";
  EXPECT_EQ(Dump(j), "{\n  \"zeta\": 1,\n  \"alpha\": \"two\"\n}\n");
  testing::TempDir dir;
  std::string error;
  ASSERT_TRUE(WriteJsonFile(dir.path() / "a.json", j, &error)) << error;
  EXPECT_EQ(testing::ReadFile(dir.path() / "a.json"), Dump(j));
  EXPECT_FALSE(WriteJsonFile(dir.path() / "absent" / "a.json", j, &error));
  EXPECT_FALSE(std::filesystem::exists(dir.path() / "absent"));
}

}  // namespace
}  // namespace emloc::core
