#include "emloc/sidechannel/floor_protocol.h"

#include <fstream>

#include "tests/testing/test_env.h"

namespace emloc::sidechannel {
namespace {

namespace fs = std::filesystem;

core::Waypoint Wp(int64_t ms, double x, double y) {
  core::Waypoint w;
  w.stamp_ns = ms * 1'000'000;
  w.position_m = Eigen::Vector2d(x, y);
  return w;
}

TEST(FloorProtocolTest, SplitsSortedFilesByIndexModuloFour) {
  testing::TempDir tmp;
  const fs::path dir = tmp.path() / "path_data_files";
  fs::create_directories(dir);
  // Written out of order; names sort as p00..p08.
  for (int i : {5, 0, 8, 3, 1, 7, 2, 6, 4}) {
    const std::string ext = i % 2 ? ".txt" : ".txt.gz";
    std::ofstream(dir / ("p0" + std::to_string(i) + ext)) << "# header\n";
  }
  std::ofstream(dir / "notes.json") << "{}";
  std::string error;
  const auto split = SplitFloor(tmp.path(), FloorProtocolOptions{}, &error);
  ASSERT_TRUE(split) << error;
  ASSERT_EQ(split->test_paths.size(), 2u);
  EXPECT_EQ(split->test_paths[0].filename().string(), "p03.txt");
  EXPECT_EQ(split->test_paths[1].filename().string(), "p07.txt");
  ASSERT_EQ(split->map_paths.size(), 7u);
  EXPECT_EQ(split->map_paths[0].filename().string(), "p00.txt.gz");
  EXPECT_EQ(split->map_paths[3].filename().string(), "p04.txt.gz");
  EXPECT_EQ(split->map_paths[6].filename().string(), "p08.txt.gz");
}

TEST(FloorProtocolTest, MissingOrEmptyFolderIsAnError) {
  testing::TempDir tmp;
  std::string error;
  EXPECT_FALSE(SplitFloor(tmp.path() / "nope", FloorProtocolOptions{}, &error));
  EXPECT_NE(error.find("nope"), std::string::npos);
  EXPECT_FALSE(SplitFloor(tmp.path(), FloorProtocolOptions{}, &error));
  FloorProtocolOptions bad;
  bad.test_remainder = 4;
  EXPECT_FALSE(bad.Check(&error));
  EXPECT_THROW(SplitFloor(tmp.path(), bad, &error), std::invalid_argument);
}

TEST(FloorProtocolTest, InterpolatesWithoutExtrapolating) {
  const std::vector<core::Waypoint> wps = {Wp(1000, 0, 0), Wp(2000, 10, 0), Wp(4000, 10, 20)};
  auto p = InterpolateGroundTruth(wps, 1'500'000'000);
  ASSERT_TRUE(p);
  EXPECT_NEAR(p->x(), 5.0, 1e-9);
  EXPECT_NEAR(p->y(), 0.0, 1e-9);
  p = InterpolateGroundTruth(wps, 3'000'000'000);
  ASSERT_TRUE(p);
  EXPECT_NEAR(p->x(), 10.0, 1e-9);
  EXPECT_NEAR(p->y(), 10.0, 1e-9);
  EXPECT_TRUE(InterpolateGroundTruth(wps, 4'000'000'000));  // last waypoint itself
  EXPECT_TRUE(InterpolateGroundTruth(wps, 1'000'000'000));
  EXPECT_FALSE(InterpolateGroundTruth(wps, 999'999'999));
  EXPECT_FALSE(InterpolateGroundTruth(wps, 4'000'000'001));
  EXPECT_FALSE(InterpolateGroundTruth({}, 0));
  const auto d = WalkedDistanceAt(wps, 3'000'000'000);
  ASSERT_TRUE(d);
  EXPECT_NEAR(*d, 20.0, 1e-9);
  EXPECT_THROW(InterpolateGroundTruth({Wp(2, 0, 0), Wp(1, 0, 0)}, 1), std::invalid_argument);
}

TEST(FloorProtocolTest, CoverageIsDistanceToWalkPolylines) {
  const Coverage coverage({{Wp(0, 0, 0), Wp(1, 10, 0)}, {Wp(0, 50, 50)}}, 3.0);
  EXPECT_EQ(coverage.NumSegments(), 2u);
  EXPECT_NEAR(coverage.DistanceToMap(Eigen::Vector2d(5, 2.5)), 2.5, 1e-9);
  EXPECT_TRUE(coverage.Covered(Eigen::Vector2d(5, 2.5)));
  EXPECT_FALSE(coverage.Covered(Eigen::Vector2d(5, 3.5)));
  EXPECT_NEAR(coverage.DistanceToMap(Eigen::Vector2d(14, 3)), 5.0, 1e-9);  // past the end
  EXPECT_TRUE(coverage.Covered(Eigen::Vector2d(51, 51)));                   // single waypoint
  EXPECT_TRUE(std::isinf(Coverage({}, 3.0).DistanceToMap(Eigen::Vector2d(0, 0))));
}

}  // namespace
}  // namespace emloc::sidechannel
