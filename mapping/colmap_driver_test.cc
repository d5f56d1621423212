#include "mapping/colmap_driver.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <sstream>

#include "tests/testing/test_env.h"

namespace emloc::mapping {
namespace {

bool Contains(const std::vector<std::string>& args, const std::string& flag,
              const std::string& value) {
  for (size_t i = 0; i + 1 < args.size(); ++i) {
    if (args[i] == flag && args[i + 1] == value) return true;
  }
  return false;
}

TEST(ColmapDriverOptions, CheckExplainsTheProblem) {
  std::string error;
  EXPECT_TRUE(ColmapDriverOptions{}.Check(&error)) << error;
  ColmapDriverOptions o;
  o.peak_threshold = 0.0;
  EXPECT_FALSE(o.Check(&error));
  EXPECT_NE(error.find("peak_threshold"), std::string::npos);
  o = {};
  o.camera_model = "OPENCV_FISHEYE";
  EXPECT_FALSE(o.Check(&error));
  EXPECT_NE(error.find("camera_model"), std::string::npos);
  o = {};
  o.init_min_num_inliers = 3;
  EXPECT_FALSE(o.Check(&error));
  o = {};
  o.vocab_tree_path = "/nonexistent/tree.bin";
  EXPECT_FALSE(o.Check(&error));
  EXPECT_THROW(ColmapDriver{o}, std::invalid_argument);
}

TEST(ColmapDriver, StageArguments) {
  ColmapDriverOptions o;
  o.max_num_features = 4000;
  o.init_min_tri_angle = 4;
  o.init_min_num_inliers = 50;
  o.domain_size_pooling = true;
  const ColmapDriver driver(o);
  ColmapRunRequest r;
  r.image_root = "/ws/images";
  r.workspace = "/ws";
  EXPECT_EQ(driver.ChooseMatcher(40), ColmapMatcher::kExhaustive);
  EXPECT_EQ(driver.ChooseMatcher(41), ColmapMatcher::kSequential);
  const auto fe = driver.FeatureExtractorArgs(r);
  EXPECT_EQ(fe[1], "feature_extractor");
  EXPECT_TRUE(Contains(fe, "--SiftExtraction.use_gpu", "0"));
  EXPECT_TRUE(Contains(fe, "--SiftExtraction.max_num_features", "4000"));
  EXPECT_TRUE(Contains(fe, "--SiftExtraction.domain_size_pooling", "1"));
  EXPECT_TRUE(Contains(fe, "--database_path", "/ws/database.db"));
  const auto seq = driver.MatcherArgs(r, ColmapMatcher::kSequential);
  EXPECT_EQ(seq[1], "sequential_matcher");
  EXPECT_TRUE(Contains(seq, "--SequentialMatching.loop_detection", "0"));
  EXPECT_TRUE(Contains(seq, "--SiftMatching.use_gpu", "0"));
  EXPECT_EQ(driver.MatcherArgs(r, ColmapMatcher::kExhaustive)[1], "exhaustive_matcher");
  const auto mapper = driver.MapperArgs(r);
  EXPECT_TRUE(Contains(mapper, "--Mapper.init_min_tri_angle", "4"));
  EXPECT_TRUE(Contains(mapper, "--Mapper.init_min_num_inliers", "50"));
  EXPECT_TRUE(Contains(mapper, "--output_path", "/ws/sparse"));
}

TEST(RunLoggedProcess, LogsOutputEnvironmentAndExitCode) {
  testing::TempDir dir;
  std::vector<std::string> lines;
  std::string error;
  const int code = RunLoggedProcess(
      {"sh", "-c", "echo one; echo \"qt=$QT_QPA_PLATFORM\" >&2; exit 3"},
      {"QT_QPA_PLATFORM=offscreen"}, dir.path() / "stage.log",
      [&](const std::string& line) { lines.push_back(line); }, &error);
  EXPECT_EQ(code, 3);
  EXPECT_EQ(lines, (std::vector<std::string>{"one", "qt=offscreen"}));
  std::ifstream log(dir.path() / "stage.log");
  std::stringstream s;
  s << log.rdbuf();
  EXPECT_NE(s.str().find("qt=offscreen"), std::string::npos);
  EXPECT_NE(s.str().find("[exit code 3]"), std::string::npos);
  EXPECT_EQ(RunLoggedProcess({"/nonexistent/colmap"}, {}, dir.path() / "x.log", nullptr, &error),
            127);
  EXPECT_NE(error.find("cannot start"), std::string::npos);
}

TEST(ColmapDriver, MissingBinaryIsReportedWithStageAndLog) {
  testing::TempDir dir;
  ColmapDriverOptions o;
  o.colmap_binary = "/nonexistent/colmap";
  ColmapRunRequest r;
  r.image_root = dir.path();
  r.workspace = dir.path() / "ws";
  r.num_images = 2;
  const ColmapRunResult result = ColmapDriver(o).Run(r);
  EXPECT_FALSE(result.ok);
  EXPECT_NE(result.error.find("feature_extractor failed"), std::string::npos) << result.error;
  EXPECT_NE(result.error.find("logs/feature_extractor.log"), std::string::npos) << result.error;
}

TEST(ColmapDriver, NoInitialPairIsDetected) {
  // A fake colmap whose mapper prints COLMAP's message and writes no model.
  testing::TempDir dir;
  const auto fake = dir.path() / "colmap";
  {
    std::ofstream f(fake);
    f << "#!/bin/sh\nif [ \"$1\" = mapper ]; then echo 'No good initial image pair found.'; fi\n"
         "exit 0\n";
  }
  std::filesystem::permissions(fake, std::filesystem::perms::owner_all);
  ColmapDriverOptions o;
  o.colmap_binary = fake.string();
  ColmapRunRequest r;
  r.image_root = dir.path();
  r.workspace = dir.path() / "ws";
  r.num_images = 12;
  const ColmapRunResult result = ColmapDriver(o).Run(r);
  EXPECT_FALSE(result.ok);
  EXPECT_TRUE(result.no_initial_pair);
  EXPECT_NE(result.error.find("no good initial image pair"), std::string::npos) << result.error;
  EXPECT_NE(result.error.find("mapper.log"), std::string::npos) << result.error;
  EXPECT_EQ(result.stages.size(), 3u);
}

}  // namespace
}  // namespace emloc::mapping
