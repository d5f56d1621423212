#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "tools/eval/eval_cli.h"
#include "tests/testing/test_env.h"

namespace emloc::eval {
namespace {

namespace fs = std::filesystem;

int RunPdr(const std::vector<std::string>& args, std::string* out, std::string* err) {
  return RunEvalCommand("pdr", args, out, err);
}

TEST(EvalPdrTest, CalibratesAndScoresTheBundledSample) {
  // A floor folder made of the three real walks bundled with the project.
  emloc::testing::TempDir tmp;
  const fs::path floor = tmp.path() / "floor";
  fs::create_directories(floor / "path_data_files");
  for (const auto& e : fs::directory_iterator(emloc::testing::SourceDir() / "data/sample/ilc/site1_F3")) {
    if (e.path().string().find(".txt") != std::string::npos) {
      fs::copy_file(e.path(), floor / "path_data_files" / e.path().filename());
    }
  }
  const fs::path json_path = tmp.path() / "pdr.json";
  std::string out, err;
  ASSERT_EQ(RunPdr({"--floor", floor.string(), "--json", json_path.string()}, &out, &err), 0) << err;
  std::ifstream f(json_path);
  std::stringstream buffer;
  buffer << f.rdbuf();
  const std::string json = buffer.str();
  EXPECT_NE(json.find("\"data\": \"real (ILC)\""), std::string::npos) << json;
  EXPECT_NE(err.find("pdr: [3/3]"), std::string::npos);  // progress goes to err
  EXPECT_EQ(testing::JsonNumber(json, "paths"), 3.0);
  EXPECT_EQ(testing::JsonNumber(json, "test_paths"), 1.0);  // fewer than 4 paths: the last one
  EXPECT_GT(testing::JsonNumber(json, "steps"), 30.0);
  const double alpha = testing::JsonNumber(json, "alpha"), b = testing::JsonNumber(json, "b");
  ASSERT_TRUE(std::isfinite(alpha) && std::isfinite(b)) << json;
  const double step_at_1_8_hz = alpha * 1.8 + b;  // a walker's step
  EXPECT_GT(step_at_1_8_hz, 0.45) << json;
  EXPECT_LT(step_at_1_8_hz, 0.95) << json;
  const double f_median = testing::JsonNumber(json, "step_frequency_hz_median");
  EXPECT_GT(f_median, 1.2);
  EXPECT_LT(f_median, 2.5);
  EXPECT_GE(testing::JsonNumber(json, "distance_error_pct"), 0.0);
  EXPECT_LT(testing::JsonNumber(json, "distance_error_pct"), 30.0) << json;
  EXPECT_GE(testing::JsonNumber(json, "step_length_rms_m"), 0.0);
  EXPECT_LT(testing::JsonNumber(json, "step_length_rms_m"), 3.0);
  EXPECT_GE(testing::JsonNumber(json, "heading_error_deg_median"), 0.0);
  EXPECT_LT(testing::JsonNumber(json, "heading_error_deg_median"), 30.0) << json;
  EXPECT_TRUE(std::isfinite(testing::JsonNumber(json, "map_from_north_deg")));
  EXPECT_EQ(out, json);  // the same JSON on stdout
}

TEST(EvalPdrTest, MaxPathsKeepsTheFirstFiles) {
  emloc::testing::TempDir tmp;
  const fs::path json_path = tmp.path() / "pdr.json";
  std::string out, err;
  // The sample folder holds the path files directly (no path_data_files/).
  ASSERT_EQ(RunPdr({"--floor", (emloc::testing::SourceDir() / "data/sample/ilc/site1_F3").string(), "--json",
                    json_path.string(), "--max-paths", "2"},
                   &out, &err),
            0)
      << err;
  EXPECT_EQ(testing::JsonNumber(out, "paths"), 2.0);
  EXPECT_EQ(testing::JsonNumber(out, "map_paths"), 1.0);
  EXPECT_EQ(err.find("ddba028"), std::string::npos);  // the third file was not read
}

TEST(EvalPdrTest, RealFloorSite1F3) {
  // The whole floor (real ILC data, 97 paths, ~2 s): a regression guard on the
  // numbers reported for issue 5.
  EMLOC_REQUIRE_SHARED_DATA("ilc/site1/F3");
  emloc::testing::TempDir tmp;
  std::string out, err;
  ASSERT_EQ(RunPdr({"--floor", (emloc::testing::SharedDataDir() / "ilc/site1/F3").string(), "--json",
                    (tmp.path() / "pdr.json").string()},
                   &out, &err),
            0)
      << err;
  EXPECT_GE(testing::JsonNumber(out, "test_paths"), 20.0);
  EXPECT_GT(testing::JsonNumber(out, "steps"), 1000.0);
  EXPECT_LT(testing::JsonNumber(out, "distance_error_pct"), 15.0) << out;
  EXPECT_LT(testing::JsonNumber(out, "heading_error_deg_median"), 15.0) << out;
  EXPECT_GT(testing::JsonNumber(out, "step_frequency_hz_median"), 1.6);
  EXPECT_LT(testing::JsonNumber(out, "step_frequency_hz_median"), 2.2);
  EXPECT_LT(std::abs(testing::JsonNumber(out, "map_from_north_deg")), 20.0) << out;
}

TEST(EvalPdrTest, UsageErrors) {
  std::string out, err;
  EXPECT_EQ(RunPdr({"--help"}, &out, &err), 0);
  EXPECT_NE(out.find("--floor DIR"), std::string::npos);
  EXPECT_EQ(RunPdr({"--json", "/tmp/x.json"}, &out, &err), 2);
  EXPECT_NE(err.find("emloc_eval: error: pdr: --floor is required"), std::string::npos) << err;
  EXPECT_EQ(RunPdr({"--floor", "/x", "--json", "/tmp/x.json", "--max-paths", "zero"}, &out, &err), 2);
  EXPECT_EQ(RunPdr({"--floor", "/x", "--bogus"}, &out, &err), 2);
  emloc::testing::TempDir tmp;
  EXPECT_EQ(RunPdr({"--floor", (tmp.path() / "absent").string(), "--json", (tmp.path() / "o.json").string()},
                &out, &err),
            1);
  EXPECT_FALSE(fs::exists(tmp.path() / "o.json"));
}

}  // namespace
}  // namespace emloc::eval
