#include <fstream>
#include <regex>
#include <sstream>

#include "tools/eval/eval_cli.h"
#include "tests/testing/test_env.h"

namespace emloc::eval {
namespace {

namespace fs = std::filesystem;

// The number after "key": within `text` (first occurrence after `from`).
double NumberAfter(const std::string& text, const std::string& key, size_t from = 0) {
  const size_t at = text.find("\"" + key + "\":", from);
  if (at == std::string::npos) return -1e300;
  return std::stod(text.substr(at + key.size() + 3));
}

int RunRanking(const std::vector<std::string>& args, std::string* out, std::string* err) {
  return RunEvalCommand("ranking", args, out, err);
}

// The bundled sample (3 walks) in a floor folder, plus a copy of the second walk named to sort
// fourth, so the fixed split (index % 4 == 3 -> test) has one test path that a map walk covers.
TEST(EvalRankingTest, WritesTheReportOnTheBundledSample) {
  testing::TempDir tmp;
  const fs::path src = testing::SourceDir() / "data/sample/ilc/site1_F3";
  const fs::path dst = tmp.path() / "floor" / "path_data_files";
  fs::create_directories(dst);
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(src)) {
    if (e.path().extension() == ".gz") files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  ASSERT_EQ(files.size(), 3u);
  for (const auto& f : files) fs::copy_file(f, dst / f.filename());
  fs::copy_file(files[1], dst / "zz_repeat_of_walk2.txt.gz");

  std::string out, err;
  const fs::path json = tmp.path() / "ranking.json";
  ASSERT_EQ(RunRanking({"--floor", (tmp.path() / "floor").string(), "--json", json.string()}, &out, &err), 0)
      << err;
  EXPECT_NE(err.find("ranking: test path 1/1"), std::string::npos) << err;  // progress to err
  const std::string j = testing::ReadFile(json);
  EXPECT_NE(j.find("\"data\": \"real (ILC)\""), std::string::npos) << j;
  EXPECT_EQ(NumberAfter(j, "map_paths"), 3);
  EXPECT_EQ(NumberAfter(j, "test_paths"), 1);
  EXPECT_GT(NumberAfter(j, "nodes"), 50);
  EXPECT_GE(NumberAfter(j, "scans"), 10);
  EXPECT_DOUBLE_EQ(NumberAfter(j, "coverage"), 1.0);  // the walk itself is in the map
  const size_t hit = j.find("\"hit_rate\"");
  ASSERT_NE(hit, std::string::npos);
  for (const char* m : {"wifi", "magnetic", "product"}) {
    const size_t at = j.find(std::string("\"") + m + "\"", hit);
    ASSERT_NE(at, std::string::npos) << m;
    double last = 0.0;
    for (const char* k : {"1", "5", "10"}) {
      const double v = NumberAfter(j, k, at);
      EXPECT_GE(v, last) << m << "@" << k;  // hit rate is non-decreasing in k
      EXPECT_LE(v, 1.0) << m << "@" << k;
      last = v;
    }
  }
  // The query walk is one of the map walks: WiFi finds itself.
  EXPECT_GT(NumberAfter(j, "10", j.find("\"wifi\"", hit)), 0.9);
  for (const char* key : {"median_error_m", "ms_per_scan"}) {
    const size_t at = j.find(std::string("\"") + key + "\"");
    ASSERT_NE(at, std::string::npos) << key;
    EXPECT_GE(NumberAfter(j, "wifi", at), 0.0) << key;
    EXPECT_GE(NumberAfter(j, "product", at), 0.0) << key;
  }
}

TEST(EvalRankingTest, UsageAndDataErrors) {
  std::string out, err;
  EXPECT_EQ(RunRanking({"--help"}, &out, &err), 0);
  EXPECT_NE(out.find("--floor"), std::string::npos);
  EXPECT_NE(out.find("--calibrate"), std::string::npos);
  EXPECT_NE(out.find("magnetic_both_directions"), std::string::npos);  // the --set keys
  EXPECT_EQ(RunRanking({"--json", "x.json"}, &out, &err), 2);
  EXPECT_NE(err.find("--floor is required"), std::string::npos);
  EXPECT_EQ(RunRanking({"--floor", "x", "--json", "y", "--max-test-paths", "-3"}, &out, &err), 2);
  EXPECT_EQ(RunRanking({"--bogus"}, &out, &err), 2);
  // --set is checked before any data is read (here the floor does not exist).
  EXPECT_EQ(RunRanking({"--floor", "x", "--json", "y", "--set", "nonsense=1"}, &out, &err), 2);
  EXPECT_NE(err.find("--set: unknown key 'nonsense'"), std::string::npos) << err;
  EXPECT_EQ(RunRanking({"--floor", "x", "--json", "y", "--set", "dtw_band=x"}, &out, &err), 2);
  EXPECT_NE(err.find("--set dtw_band: not a number"), std::string::npos) << err;
  testing::TempDir tmp;
  EXPECT_EQ(RunRanking({"--floor", (tmp.path() / "none").string(), "--json", (tmp.path() / "o.json").string()},
                &out, &err),
            1);
  EXPECT_NE(err.find("emloc_eval: error: ranking:"), std::string::npos);
}

}  // namespace
}  // namespace emloc::eval
