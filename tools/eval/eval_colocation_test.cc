#include <cmath>
#include <fstream>
#include <iostream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "tools/eval/eval_cli.h"
#include "tests/testing/test_env.h"

namespace emloc::eval {
namespace {

namespace fs = std::filesystem;

double NumberAfter(const std::string& text, const std::string& key) {
  const size_t at = text.find("\"" + key + "\":");
  if (at == std::string::npos) return -1e300;
  const std::string rest = text.substr(at + key.size() + 3);
  if (rest.rfind(" null", 0) == 0) return std::nan("");
  return std::stod(rest);
}

int RunColocation(const std::vector<std::string>& args, std::string* out, std::string* err) {
  return RunEvalCommand("colocation", args, out, err);
}

// Runs colocation on `floor` with `extra` options into a temporary JSON file and returns its
// text (a failure is recorded when the command does not exit 0).
std::string ColocationReport(const fs::path& floor, const std::vector<std::string>& extra, std::string* err) {
  testing::TempDir tmp;
  const fs::path json = tmp.path() / "coloc.json";
  std::vector<std::string> args = {"--floor", floor.string(), "--json", json.string()};
  args.insert(args.end(), extra.begin(), extra.end());
  std::string out;
  EXPECT_EQ(RunColocation(args, &out, err), 0) << *err;
  return testing::ReadFile(json);
}

// Fewer than four path files: all are mapping paths (index % 4 != 3), so the bundled sample's
// three walks of one floor are linked among themselves.
TEST(EvalColocationTest, WritesTheReportAndThePlotOnTheBundledSample) {
  testing::TempDir tmp;
  const fs::path json = tmp.path() / "coloc.json", png = tmp.path() / "coloc.png";
  std::string out, err;
  ASSERT_EQ(RunColocation({"--floor", (testing::SourceDir() / "data/sample/ilc/site1_F3").string(), "--json", json.string(),
                 "--plot", png.string(), "--sweep", "3"},
                &out, &err),
            0)
      << err;
  const std::string j = testing::ReadFile(json);
  EXPECT_EQ(NumberAfter(j, "map_paths"), 3);
  EXPECT_GT(NumberAfter(j, "nodes"), 50);
  for (const char* key : {"links", "precision", "recall", "candidates", "meeting_pairs", "curve"}) {
    EXPECT_NE(j.find(std::string("\"") + key + "\""), std::string::npos) << key;
  }
  const double links = NumberAfter(j, "links"), candidates = NumberAfter(j, "candidates");
  EXPECT_LE(links, candidates);
  const double p = NumberAfter(j, "precision");
  if (links > 0) {
    EXPECT_TRUE(p >= 0 && p <= 1) << p;
  }
  const std::string png_bytes = testing::ReadFile(png);
  ASSERT_GT(png_bytes.size(), 1000u);
  EXPECT_EQ(png_bytes.substr(1, 3), "PNG");
  EXPECT_NE(out.find("colocation: "), std::string::npos);
}

// The bundled sample's three walks with the second one's waypoints withheld: it is placed by
// PDR + links (or not, with too few links); the placement block is always written.
TEST(EvalColocationTest, UnsurveyedPathIsScoredAgainstItsWithheldGroundTruth) {
  std::string out, err;
  const std::string j = ColocationReport(testing::SourceDir() / "data/sample/ilc/site1_F3",
                                         {"--sweep", "0", "--unsurveyed-every", "2", "--tau-divergence", "8"}, &err);
  EXPECT_EQ(NumberAfter(j, "unsurveyed_every"), 2);
  EXPECT_EQ(NumberAfter(j, "unsurveyed_paths"), 1);
  const double placed = NumberAfter(j, "placed_paths");
  EXPECT_TRUE(placed == 0 || placed == 1) << placed;
  if (placed == 1) {
    EXPECT_GT(NumberAfter(j, "placed_nodes"), 10);
    const double e = NumberAfter(j, "node_error_median_m");
    EXPECT_TRUE(e >= 0 && e < 30) << e;  // on the floor, not in the PDR frame
  }
  EXPECT_NE(err.find("unsurveyed paths"), std::string::npos) << err;
  EXPECT_EQ(RunColocation({"--floor", "/x", "--json", "/tmp/x.json", "--unsurveyed-every", "1"}, &out, &err), 2);
}

// Real floor, 16 mapping paths, every 4th without its waypoints (about 1 s): the PDR-tracked
// paths land on the floor within a few metres (in their PDR frames they start at the origin,
// tens of metres away from where they were walked).
TEST(EvalColocationTest, UnsurveyedPathsOnRealSite1F3ArePlacedNearTheirWalks) {
  EMLOC_REQUIRE_SHARED_DATA("ilc/site1/F3");
  std::string err;
  const std::string j = ColocationReport(
      testing::SharedDataDir() / "ilc/site1/F3",
      {"--max-map-paths", "16", "--sweep", "0", "--unsurveyed-every", "4", "--tau-divergence", "8"}, &err);
  EXPECT_EQ(NumberAfter(j, "unsurveyed_paths"), 4);
  EXPECT_GE(NumberAfter(j, "placed_paths"), 2);
  const double median = NumberAfter(j, "node_error_median_m");
  std::cout << "[colocation] placed " << NumberAfter(j, "placed_paths") << "/4 unsurveyed paths, node error median "
            << median << " m, p75 " << NumberAfter(j, "node_error_p75_m") << " m\n";
  EXPECT_LT(median, 8.0);
}

TEST(EvalColocationTest, BadArgumentsAreOneLineUsageErrors) {
  std::string out, err;
  EXPECT_EQ(RunColocation({"--json", "/tmp/x.json"}, &out, &err), 2);
  EXPECT_NE(err.find("--floor is required"), std::string::npos) << err;
  EXPECT_EQ(RunColocation({"--floor", "/x", "--json", "/tmp/x.json", "--tau-divergence", "nan"}, &out, &err), 2);
  EXPECT_EQ(RunColocation({"--floor", "/nonexistent/floor", "--json", "/tmp/x.json"}, &out, &err), 1);
  EXPECT_NE(err.find("emloc_eval: error: colocation:"), std::string::npos) << err;
  EXPECT_EQ(RunColocation({"--help"}, &out, &err), 0);
  EXPECT_NE(out.find("Usage: emloc_eval colocation"), std::string::npos) << out;
  for (const char* flag : {"--plot", "--max-map-paths", "--tau-divergence", "--sequence-half-length", "--sweep",
                           "--magnetic-scale", "--consensus-radius", "--unsurveyed-every"}) {
    EXPECT_NE(out.find(flag), std::string::npos) << flag;
  }
  EXPECT_EQ(RunColocation({"--floor", "/x", "--json", "/tmp/x.json", "--sweep", "51"}, &out, &err), 2);
  EXPECT_NE(err.find("--sweep: Value 51 not in range 0 to 50"), std::string::npos) << err;
}

// Real floor, first 12 mapping paths (about 10 s): the tightest links are far more often right
// than all candidates (side channels carry location information; the values are in the JSON).
TEST(EvalColocationTest, TightLinksOnRealSite1F3AreMoreOftenRightThanAll) {
  EMLOC_REQUIRE_SHARED_DATA("ilc/site1/F3");
  testing::TempDir tmp;
  const fs::path json = tmp.path() / "coloc.json";
  std::string out, err;
  ASSERT_EQ(RunColocation({"--floor", (testing::SharedDataDir() / "ilc/site1/F3").string(), "--json",
                           json.string(), "--max-map-paths", "12", "--sweep", "4"},
                          &out, &err),
            0)
      << err;
  const std::string j = testing::ReadFile(json);
  EXPECT_EQ(NumberAfter(j, "map_paths"), 12);
  EXPECT_GT(NumberAfter(j, "meeting_pairs"), 5) << j;
  // Curve rows, tightest first: {"tau_divergence": D, "before": {"links": L, "correct": C, ...}, ...}.
  std::vector<std::pair<double, double>> rows;
  const nlohmann::json report = nlohmann::json::parse(j);
  for (const auto& row : report.at("curve")) {
    rows.push_back({row.at("before").at("links").get<double>(), row.at("before").at("correct").get<double>()});
  }
  ASSERT_EQ(rows.size(), 4u) << j;
  ASSERT_GT(rows.front().first, 0);
  ASSERT_GT(rows.back().first, rows.front().first);
  const double tight = rows.front().second / rows.front().first, all = rows.back().second / rows.back().first;
  EXPECT_GT(tight, 2.0 * all) << j;
}

}  // namespace
}  // namespace emloc::eval
