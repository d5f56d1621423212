// emloc_eval bowcal: usage errors, a missing folder, and a short run on the real corridor frames
// (the first 60 frames, small vocabulary) whose fit must beat chance and write what it reports.

#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "tools/eval/eval_cli.h"
#include "emloc/sidechannel/bow.h"
#include "tests/testing/test_env.h"

namespace emloc::eval {
namespace {

namespace fs = std::filesystem;

int RunBowcal(std::vector<std::string> args, std::string* out, std::string* err) {
  args.insert(args.begin(), "bowcal");
  std::ostringstream o, e;
  const int rc = RunEvalCli(args, o, e);
  *out = o.str();
  *err = e.str();
  return rc;
}

TEST(EvalBowcalTest, HelpAndUsageErrors) {
  struct Case {
    std::vector<std::string> args;
    int rc;                // 0: help on stdout, 2: one usage line on stderr
    const char* message;   // expected in that output
  };
  const Case cases[] = {
      {{"--help"}, 0, "Usage: emloc_eval bowcal"},
      {{"--json", "x.json"}, 2, "--images is required"},
      {{"--images", "x"}, 2, "--json is required"},
      {{"--images", "x", "--json", "y", "--every", "1"}, 2, "--every: Value 1 not in range 2 to 1000"},
      {{"--images", "x", "--json", "y", "--vocab-size"}, 2, "--vocab-size: 1 required"},
      {{"--images", "x", "--json", "y", "--bogus"}, 2, "not expected: --bogus"},
      {{"--images", "x", "--json", "y", "--max-frames", "1"}, 2, "--max-frames: Value 1 not in range 2 to"},
  };
  for (const Case& c : cases) {
    std::string out, err;
    EXPECT_EQ(RunBowcal(c.args, &out, &err), c.rc) << c.message;
    EXPECT_NE((c.rc == 0 ? out : err).find(c.message), std::string::npos) << out << err;
  }
}

TEST(EvalBowcalTest, MissingOrEmptyFolderIsARuntimeError) {
  testing::TempDir tmp;
  std::string out, err;
  EXPECT_EQ(RunBowcal({"--images", (tmp.path() / "absent").string(), "--json", (tmp.path() / "o.json").string()},
                      &out, &err),
            1);
  EXPECT_NE(err.find("emloc_eval: error: bowcal:"), std::string::npos) << err;
  EXPECT_EQ(RunBowcal({"--images", tmp.path().string(), "--json", (tmp.path() / "o.json").string()}, &out, &err), 1);
  EXPECT_NE(err.find("too few"), std::string::npos) << err;
  EXPECT_FALSE(fs::exists(tmp.path() / "o.json"));
}

// 60 frames (30 map, 30 queries), 64 words from 10 map frames, 200 features at 320 px: a few s.
TEST(EvalBowcalTest, ShortRealWalkBeatsChance) {
  EMLOC_REQUIRE_SHARED_DATA("corridor/floor1");
  testing::TempDir tmp;
  const fs::path json = tmp.path() / "bowcal.json", vocab = tmp.path() / "vocab.bin";
  std::string out, err;
  ASSERT_EQ(RunBowcal({"--images", (testing::SharedDataDir() / "corridor/floor1").string(), "--json", json.string(),
                       "--max-frames", "60", "--vocab-size", "64", "--vocab-frames", "10", "--max-features", "200",
                       "--image-size", "320", "--save-vocab", vocab.string()},
                      &out, &err),
            0)
      << err;
  EXPECT_EQ(testing::ReadFile(json), out);
  EXPECT_EQ(testing::JsonNumber(out, "map_frames"), 30.0);
  EXPECT_EQ(testing::JsonNumber(out, "query_frames"), 30.0);
  const double chance = testing::JsonNumber(out, "chance_top1_hit_rate");
  EXPECT_NEAR(chance, 2.0 / 30.0, 0.01);  // two map frames within +-2 of an odd frame (one at the end)
  EXPECT_GT(testing::JsonNumber(out, "top1_hit_rate"), 5 * chance);
  EXPECT_GE(testing::JsonNumber(out, "top5_hit_rate"), testing::JsonNumber(out, "top1_hit_rate"));
  EXPECT_GT(testing::JsonNumber(out, "temperature"), 0.0);
  // The fit is at least as good as the defaults on its own objective.
  EXPECT_GE(testing::JsonNumber(out, "mean_log_prob_true"), testing::JsonNumber(out, "default_mean_log_prob_true"));
  std::string error;
  const auto v = sidechannel::Vocabulary::Load(vocab, &error);
  ASSERT_TRUE(v) << error;
  EXPECT_EQ(v->NumWords(), 64);
}

}  // namespace
}  // namespace emloc::eval
