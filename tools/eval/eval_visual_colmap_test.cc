// End-to-end `emloc_eval visual` on real images: a map of 6 templeRing views built with the real
// colmap binary (emloc_map build), the 5 views between them as queries, Middlebury's ground truth
// as the reference, and COLMAP's own registration of the queries for comparison.

#include <cmath>
#include <fstream>
#include <regex>
#include <sstream>

#include <gtest/gtest.h>

#include "tools/eval/eval_cli.h"
#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc::eval {
namespace {

namespace fs = std::filesystem;
constexpr char kTemple[] = "middlebury/templeRing";

double NumberAfter(const std::string& text, const std::string& key, size_t from = 0) {
  const size_t at = text.find("\"" + key + "\":", from);
  if (at == std::string::npos) return -1e300;
  const std::string rest = text.substr(at + key.size() + 3);
  if (rest.rfind(" null", 0) == 0) return std::nan("");
  return std::stod(rest);
}

TEST(EvalVisualColmapTest, LocalisesHeldOutTempleViewsAgainstGroundTruth) {
  EMLOC_REQUIRE_SHARED_DATA(kTemple);
  testing::TempDir dir;
  const fs::path all = dir.path() / "all", map_images = dir.path() / "map_images";
  fs::create_directories(all);
  fs::create_directories(map_images);
  for (int view = 13; view <= 23; ++view) {
    const std::string name = "templeR00" + std::to_string(view) + ".png";
    fs::copy_file(testing::SharedDataDir() / kTemple / name, all / name);
    if (view % 2 == 1) fs::copy_file(all / name, map_images / name);  // 13, 15, ..., 23
  }
  const fs::path map = dir.path() / "temple.emap", ws = dir.path() / "ws";
  const auto build = testing::RunCommand((testing::BinDir() / "emloc_map").string() + " build --images '" +
                                         map_images.string() + "' --workspace '" + ws.string() +
                                         "' --out '" + map.string() + "' 2>&1");
  ASSERT_EQ(build.exit_code, 0) << build.output;

  const fs::path json = dir.path() / "visual.json";
  std::string out, err;
  const int rc = RunEvalCommand("visual",
                                {"--map", map.string(), "--queries", all.string(), "--reference",
                                 (testing::SharedDataDir() / kTemple / "templeR_par.txt").string(), "--json",
                                 json.string(), "--colmap-workspace", ws.string()},
                                &out, &err);
  ASSERT_EQ(rc, 0) << err;
  EXPECT_NE(err.find("visual: query 5/5"), std::string::npos) << err;  // progress
  std::ifstream in(json);
  std::stringstream s;
  s << in.rdbuf();
  const std::string j = s.str();
  EXPECT_EQ(NumberAfter(j, "queries"), 5);  // the 5 views that are not map nodes
  EXPECT_GE(NumberAfter(j, "correct_rate"), 0.8) << j;
  EXPECT_LT(NumberAfter(j, "median_rotation_error_deg"), 2.0) << j;
  EXPECT_LT(NumberAfter(j, "median_translation_error_frac_extent"), 0.01) << j;
  EXPECT_GT(NumberAfter(j, "ms_per_query"), 0.0);
  const size_t exhaustive = j.find("\"exhaustive\":");
  ASSERT_NE(exhaustive, std::string::npos);
  EXPECT_GE(NumberAfter(j, "correct_rate", exhaustive), 0.8) << j;
  const size_t colmap = j.find("\"colmap\":");
  ASSERT_NE(colmap, std::string::npos);
  EXPECT_EQ(NumberAfter(j, "registered_rate", colmap), 1.0) << j;
  EXPECT_GT(NumberAfter(j, "ms_per_query", colmap), 0.0) << j;
}

}  // namespace
}  // namespace emloc::eval
