// emloc_eval sidechannel on real ILC data (site1/F3, first 16 path files: 12 map paths, 4 test
// paths), plus its usage errors.
#include <algorithm>
#include <cmath>
#include <fstream>
#include <optional>
#include <sstream>

#include <gtest/gtest.h>

#include "tools/common/json.h"
#include "tools/eval/eval_cli.h"
#include "tests/testing/test_env.h"

namespace emloc::eval {
namespace {

namespace fs = std::filesystem;

double NumberAfter(const std::string& text, const std::string& key, size_t from = 0) {
  const size_t at = text.find("\"" + key + "\":", from);
  if (at == std::string::npos) return -1e300;
  const std::string rest = text.substr(at + key.size() + 3);
  if (rest.rfind(" null", 0) == 0) return std::nan("");
  return std::stod(rest);
}

int RunSidechannel(const std::vector<std::string>& args, std::string* out, std::string* err) {
  return RunEvalCommand("sidechannel", args, out, err);
}

TEST(EvalSidechannelTest, ReplaysRealTestPathsAndWritesTheReport) {
  EMLOC_REQUIRE_SHARED_DATA("ilc/site1/F3");
  testing::TempDir tmp;
  const fs::path json = tmp.path() / "sidechannel.json";
  const fs::path plots = tmp.path() / "plots";
  std::string out, err;
  ASSERT_EQ(RunSidechannel({"--floor", (testing::SharedDataDir() / "ilc/site1/F3").string(), "--json", json.string(),
                 "--max-map-paths", "40", "--max-test-paths", "4", "--particles", "500", "--plots", plots.string()},
                &out, &err),
            0)
      << err;
  EXPECT_NE(err.find("sidechannel: test path 4/4"), std::string::npos) << err;
  const std::string j = testing::ReadFile(json);
  EXPECT_EQ(NumberAfter(j, "paths"), 4);
  const double coverage = NumberAfter(j, "coverage");
  EXPECT_GT(coverage, 0.0);
  EXPECT_LE(coverage, 1.0);
  for (const char* key : {"median_error_m", "p75_error_m", "converge_s", "uncovered_localised"}) {
    EXPECT_NE(j.find(std::string("\"") + key + "\""), std::string::npos) << key;
  }
  const double median = NumberAfter(j, "median_error_m"), p75 = NumberAfter(j, "p75_error_m");
  if (std::isfinite(median)) {
    EXPECT_GE(median, 0.0);
    EXPECT_GE(p75, median);
    // A filter that ignores its inputs would sit ~50 m off on a 240 x 180 m floor.
    EXPECT_LT(median, 30.0);
  }
  const size_t hit = j.find("\"proposal_hit\"");
  ASSERT_NE(hit, std::string::npos);
  for (const char* m : {"emloc", "A2", "A3"}) {
    const size_t at = j.find(std::string("\"") + m + "\"", hit);
    ASSERT_NE(at, std::string::npos) << m;
    const double h1 = NumberAfter(j, "1", at), h10 = NumberAfter(j, "10", at);
    EXPECT_GE(h1, 0.0);
    EXPECT_LE(h1, h10) << m;  // hits at k are monotone in k
    EXPECT_LE(h10, 1.0);
  }
  const size_t cons = j.find("\"covariance_consistency\"");
  ASSERT_NE(cons, std::string::npos);
  for (const char* key : {"localised", "coarse", "mixture_localised", "mixture_coarse"}) {
    const double share = NumberAfter(j, key, cons);
    if (std::isnan(share)) continue;  // no scan with that status
    EXPECT_GE(share, 0.0) << key;
    EXPECT_LE(share, 1.0) << key;
  }
  // The floor only widens the ellipses.
  const double loc = NumberAfter(j, "localised", cons), mix = NumberAfter(j, "mixture_localised", cons);
  if (std::isfinite(loc) && std::isfinite(mix)) {
    EXPECT_GE(loc, mix);
  }
  const size_t kid = j.find("\"kidnapping\"");
  ASSERT_NE(kid, std::string::npos);
  // The A2 reference counts a subset of the judged splices, and "both" a subset of it and of
  // EM-LOC's own 5 m recoveries.
  const double judged = NumberAfter(j, "judged_splices", kid), em = NumberAfter(j, "judged_recovered_5m_within_20s", kid);
  const double a2 = NumberAfter(j, "judged_A2_recovered_5m_within_20s", kid);
  const double both = NumberAfter(j, "judged_both_recovered_5m_within_20s", kid);
  EXPECT_GE(both, 0.0);
  EXPECT_LE(both, std::min(a2, em));
  EXPECT_LE(std::max(a2, em), judged);
  EXPECT_NE(j.find("\"wifi_outage\""), std::string::npos);
  // The static k-NN baseline on the same scans (and on all covered / all scans, more of them).
  const size_t knn = j.find("\"baseline_knn\"");
  ASSERT_NE(knn, std::string::npos);
  const double knn_median = NumberAfter(j, "median_error_m", knn), knn_p75 = NumberAfter(j, "p75_error_m", knn);
  ASSERT_TRUE(std::isfinite(knn_median)) << j.substr(knn, 400);
  EXPECT_GE(knn_p75, knn_median);
  EXPECT_LT(knn_median, 30.0);
  const double knn_scans = NumberAfter(j, "scans", knn);
  const double all_scans = NumberAfter(j, "scans", j.find("\"all_scans\"", knn));
  EXPECT_GT(knn_scans, 0.0);
  EXPECT_GE(all_scans, knn_scans);
  EXPECT_GT(NumberAfter(j, "runtime_s"), 0.0);
  EXPECT_TRUE(fs::file_size(plots / "error_cdf.png") > 1000);
  EXPECT_TRUE(fs::file_size(plots / "path.png") > 1000);
}

// A floor folder of the first 16 path files of site1/F3 (12 mapping walks, 4 test paths: the
// files with index % 4 == 3). With `test_from` set, every test path's file holds the content of
// that mapping walk instead (same name, so the split is the same).
fs::path SmallFloor(const fs::path& dir, std::optional<size_t> test_from = std::nullopt) {
  const fs::path source = testing::SharedDataDir() / "ilc/site1/F3/path_data_files";
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(source)) files.push_back(e.path());
  std::sort(files.begin(), files.end());
  files.resize(std::min<size_t>(files.size(), 16));
  fs::create_directories(dir / "path_data_files");
  for (size_t i = 0; i < files.size(); ++i) {
    const fs::path& from = test_from && i % 4 == 3 ? files[*test_from] : files[i];
    fs::create_symlink(from, dir / "path_data_files" / files[i].filename());
  }
  return dir;
}

tools::Json ReadJson(const fs::path& file) {
  std::ifstream in(file);
  return tools::Json::parse(in, nullptr, /*allow_exceptions=*/false);
}

// --calibrate fits from the mapping walks alone: replacing every test path leaves the fitted
// values and every held-out score unchanged (while the test-path report changes), and a key
// given with --set is kept as given.
TEST(EvalSidechannelTest, CalibrationReadsNoTestPath) {
  EMLOC_REQUIRE_SHARED_DATA("ilc/site1/F3");
  testing::TempDir tmp;
  const fs::path real = SmallFloor(tmp.path() / "real"), swapped = SmallFloor(tmp.path() / "swapped", 0);
  std::string out, err;
  auto run = [&](const fs::path& floor, const fs::path& json, std::vector<std::string> extra) {
    std::vector<std::string> args = {"--floor", floor.string(), "--json", json.string(), "--particles", "200",
                                     "--calibrate"};
    args.insert(args.end(), extra.begin(), extra.end());
    return RunSidechannel(args, &out, &err);
  };
  ASSERT_EQ(run(real, tmp.path() / "real.json", {"--set", "temper=0.5"}), 0) << err;
  EXPECT_NE(err.find("sidechannel: calibration chose distance_scale_m = "), std::string::npos) << err;
  ASSERT_EQ(run(swapped, tmp.path() / "swapped.json", {"--set", "temper=0.5"}), 0) << err;
  tools::Json a = ReadJson(tmp.path() / "real.json"), b = ReadJson(tmp.path() / "swapped.json");
  ASSERT_TRUE(a.contains("calibration")) << a.dump();
  ASSERT_TRUE(b.contains("calibration")) << b.dump();
  tools::Json ca = a["calibration"], cb = b["calibration"];
  EXPECT_EQ(ca["folds"], 12);  // leave-one-walk-out over the 12 mapping walks
  EXPECT_NE(ca["method"].get<std::string>().find("leave-one-walk-out"), std::string::npos) << ca["method"];
  for (const char* key : {"distance_scale_m", "attach_sigma_m", "tau_eff", "coarse_sigma_floor_m"}) {
    ASSERT_TRUE(ca["fitted"].contains(key)) << key << " " << ca.dump();
  }
  EXPECT_FALSE(ca["fitted"].contains("temper"));  // given by --set
  ca.erase("runtime_s");
  cb.erase("runtime_s");
  EXPECT_EQ(ca.dump(), cb.dump());
  // The test paths themselves did change, so the reports differ outside the calibration.
  for (tools::Json* j : {&a, &b}) {
    for (const char* key : {"calibration", "runtime_s", "floor"}) j->erase(key);
  }
  EXPECT_NE(a.dump(), b.dump());
}

TEST(EvalSidechannelTest, UsageErrorsAreOneLineWithExitCode2) {
  std::string out, err;
  EXPECT_EQ(RunSidechannel({"--help"}, &out, &err), 0);
  EXPECT_NE(out.find("Usage: emloc_eval sidechannel"), std::string::npos) << out;
  for (const char* flag : {"--floor", "--json", "--plots", "--max-test-paths", "--max-map-paths", "--particles",
                           "--seed", "--set KEY=VALUE", "temper", "coarse_sigma_floor_m", "--calibrate",
                           "--calibrate-folds"}) {
    EXPECT_NE(out.find(flag), std::string::npos) << flag;
  }
  const std::vector<std::vector<std::string>> bad = {
      {},
      {"--floor", "x"},
      {"--json", "y"},
      {"--floor", "x", "--json", "y", "--particles", "0"},
      {"--floor", "x", "--json", "y", "--particles", "abc"},
      {"--floor", "x", "--json", "y", "--set", "temper=2"},
      {"--floor", "x", "--json", "y", "--set", "nonsense=1"},
      {"--floor", "x", "--json", "y", "--set", "temper=nan"},
      {"--floor", "x", "--json", "y", "--set", "temper"},
      {"--floor", "x", "--json", "y", "--set", "temper=0.5", "jitter_scale=1"},  // one key=value per --set
      {"--floor", "x", "--json", "y", "--seed", "-3"},
      {"--floor", "x", "--json", "y", "--calibrate", "--calibrate-folds", "-1"},
      {"--floor", "x", "--json", "y", "--bogus"},
  };
  for (const auto& args : bad) {
    EXPECT_EQ(RunSidechannel(args, &out, &err), 2) << (args.empty() ? "" : args.back());
    EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
    EXPECT_NE(err.find("emloc_eval: error: sidechannel:"), std::string::npos) << err;
  }
  // A missing floor folder is a runtime error (exit 1), not a crash.
  testing::TempDir tmp;
  EXPECT_EQ(RunSidechannel({"--floor", (tmp.path() / "missing").string(), "--json", (tmp.path() / "o.json").string()}, &out, &err), 1);
  EXPECT_NE(err.find("emloc_eval: error: sidechannel:"), std::string::npos) << err;
}

}  // namespace
}  // namespace emloc::eval
