#include "emloc/mapping/colmap_driver.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>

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

// A run request over `dir` (no real images: the fake colmap binaries below ignore them).
ColmapRunRequest RequestIn(const std::filesystem::path& dir, size_t num_images) {
  ColmapRunRequest r;
  r.image_root = dir;
  r.workspace = dir / "ws";
  r.num_images = num_images;
  return r;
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
  EXPECT_FALSE(Contains(mapper, "--Mapper.ba_refine_focal_length", "0"));
  const auto fixed = driver.MapperArgs(r, true, "/ws/sparse_fixed");
  EXPECT_TRUE(Contains(fixed, "--Mapper.ba_refine_focal_length", "0"));
  EXPECT_TRUE(Contains(fixed, "--Mapper.ba_refine_extra_params", "0"));
  EXPECT_TRUE(Contains(fixed, "--output_path", "/ws/sparse_fixed"));
  const auto ba = driver.BundleAdjusterArgs("/ws/sparse/0");
  EXPECT_EQ(ba[1], "bundle_adjuster");
  EXPECT_TRUE(Contains(ba, "--input_path", "/ws/sparse/0"));
  EXPECT_TRUE(Contains(ba, "--output_path", "/ws/sparse/0"));
  EXPECT_TRUE(Contains(ba, "--BundleAdjustment.refine_focal_length", "1"));
  EXPECT_FALSE(Contains(fe, "--ImageReader.camera_params", ""));
  o.camera_params = "1306,480,270,0";
  EXPECT_TRUE(Contains(ColmapDriver(o).FeatureExtractorArgs(r), "--ImageReader.camera_params", "1306,480,270,0"));
}

TEST(ColmapDriverOptions, IntrinsicsNamesAndCameraParams) {
  for (auto i : {ColmapDriverOptions::Intrinsics::kRefine, ColmapDriverOptions::Intrinsics::kFixedThenRefine,
                 ColmapDriverOptions::Intrinsics::kAuto, ColmapDriverOptions::Intrinsics::kFixed}) {
    EXPECT_EQ(IntrinsicsFromName(IntrinsicsName(i)), i);
  }
  EXPECT_FALSE(IntrinsicsFromName("fixed-forever").has_value());
  std::string error;
  ColmapDriverOptions o;
  // Held fixed needs the calibration to hold.
  o.mapper_intrinsics = ColmapDriverOptions::Intrinsics::kFixed;
  EXPECT_FALSE(o.Check(&error));
  EXPECT_NE(error.find("needs camera_params"), std::string::npos) << error;
  o.camera_params = "1306.5,480,270,-0.01";
  EXPECT_TRUE(o.Check(&error)) << error;
  o = {};
  for (const char* bad : {"1306,,270", "f,cx", "1306,480,", "nan,1,2"}) {
    o.camera_params = bad;
    EXPECT_FALSE(o.Check(&error)) << bad;
    EXPECT_NE(error.find("camera_params"), std::string::npos) << error;
  }
  o.camera_params = "1306.5,480,270,-0.01";
  EXPECT_TRUE(o.Check(&error)) << error;
  o = {};
  o.retry_below_fraction = 0.0;
  EXPECT_FALSE(o.Check(&error));
  EXPECT_NE(error.find("retry_below_fraction"), std::string::npos);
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
  const std::string log = testing::ReadFile(dir.path() / "stage.log");
  EXPECT_NE(log.find("qt=offscreen"), std::string::npos);
  EXPECT_NE(log.find("[exit code 3]"), std::string::npos);
  EXPECT_EQ(RunLoggedProcess({"/nonexistent/colmap"}, {}, dir.path() / "x.log", nullptr, &error),
            127);
  EXPECT_NE(error.find("cannot start"), std::string::npos);
}

TEST(ColmapDriver, MissingBinaryIsReportedWithStageAndLog) {
  testing::TempDir dir;
  ColmapDriverOptions o;
  o.colmap_binary = "/nonexistent/colmap";
  const ColmapRunRequest r = RequestIn(dir.path(), 2);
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
  const ColmapRunRequest r = RequestIn(dir.path(), 12);
  const ColmapRunResult result = ColmapDriver(o).Run(r);
  EXPECT_FALSE(result.ok);
  EXPECT_TRUE(result.no_initial_pair);
  EXPECT_NE(result.error.find("no good initial image pair"), std::string::npos) << result.error;
  // kAuto tried the fixed-intrinsics mapper too; the error names the last log.
  ASSERT_EQ(result.stages.size(), 4u);
  EXPECT_EQ(result.stages[3].stage, kStageMapperFixed);
  EXPECT_NE(result.error.find("mapper_fixed_intrinsics.log"), std::string::npos) << result.error;
}

// A fake colmap: the mapper registers `refine` images of 12 when the intrinsics are refined and
// `fixed` when they are held (it writes a model whose images.bin says which run made it);
// bundle_adjuster appends "adjusted" to the model's images.bin. refine < 0: the refining run
// registers some images, finds no initial pair for the rest and exits 1 without a model, as
// COLMAP 3.8's mapper does on a hard corridor.
std::filesystem::path FakeMapperColmap(const std::filesystem::path& dir, int refine, int fixed) {
  const auto fake = dir / "colmap";
  std::ofstream f(fake);
  f << R"SH(#!/bin/sh
cmd=$1; shift
out=''; fixed=0; in=''
while [ $# -gt 0 ]; do
  case $1 in
    --output_path) out=$2;;
    --input_path) in=$2;;
    --Mapper.ba_refine_focal_length) [ "$2" = 0 ] && fixed=1;;
  esac
  shift
done
if [ "$cmd" = mapper ]; then
  if [ $fixed = 1 ]; then n=)SH" << fixed << "; tag=fixed; else n=" << refine << R"SH(; tag=refine; fi
  if [ $n -lt 0 ]; then echo "Registering image #1 (5)"; echo 'No good initial image pair found.'; echo 'ERROR: failed to create sparse model'; exit 1; fi
  mkdir -p "$out/0"; echo $tag > "$out/0/images.bin"
  echo "Registering image #1 ($n)"
fi
if [ "$cmd" = bundle_adjuster ]; then echo adjusted >> "$in/images.bin"; fi
exit 0
)SH";
  f.close();
  std::filesystem::permissions(fake, std::filesystem::perms::owner_all);
  return fake;
}

// The driver's run with its progress messages kept as "stage: message".
ColmapRunResult RunKeepingMessages(const ColmapDriverOptions& o, const ColmapRunRequest& r,
                                   std::vector<std::string>* messages) {
  return ColmapDriver(o).Run(
      r, [messages](const std::string& stage, const std::string& m) { messages->push_back(stage + ": " + m); });
}

TEST(ColmapDriver, FixedIntrinsicsRunOnceAndAreNeverRefined) {
  testing::TempDir dir;
  ColmapDriverOptions o;
  o.colmap_binary = FakeMapperColmap(dir.path(), /*refine=*/12, /*fixed=*/11).string();
  o.mapper_intrinsics = ColmapDriverOptions::Intrinsics::kFixed;
  o.camera_params = "1306.5,480,270,-0.33";
  const ColmapRunRequest r = RequestIn(dir.path(), 12);
  const ColmapRunResult result = ColmapDriver(o).Run(r);
  ASSERT_TRUE(result.ok) << result.error;
  EXPECT_EQ(result.intrinsics_used, "fixed");
  EXPECT_EQ(result.max_registered_images, 11u);
  ASSERT_EQ(result.stages.size(), 3u);  // features, matching, the fixed mapper: no bundle_adjuster
  EXPECT_EQ(result.stages[2].stage, kStageMapperFixed);
  EXPECT_EQ(testing::ReadFile(r.workspace / "sparse" / "0" / "images.bin"), "fixed\n");
}

// kAuto retries with the intrinsics fixed when the first run's model is small (3 of 12) or when
// the first run fails outright (exit 1, no model), and keeps the larger run; every attempt is in
// the stage table.
TEST(ColmapDriver, AutoIntrinsicsRetriesWithFixedIntrinsicsAndKeepsTheLargerRun) {
  for (const auto& [refine, message] :
       {std::pair{3, "3/12 images; mapping again with the intrinsics fixed"},
        std::pair{-1, "the first mapper run failed (mapper failed (exit code 1)"}}) {
    SCOPED_TRACE(message);
    testing::TempDir dir;
    ColmapDriverOptions o;
    o.colmap_binary = FakeMapperColmap(dir.path(), refine, /*fixed=*/12).string();
    const ColmapRunRequest r = RequestIn(dir.path(), 12);
    std::vector<std::string> messages;
    const ColmapRunResult result = RunKeepingMessages(o, r, &messages);
    ASSERT_TRUE(result.ok) << result.error;
    EXPECT_EQ(result.intrinsics_used, "fixed-then-refine");
    EXPECT_EQ(result.max_registered_images, 12u);
    ASSERT_EQ(result.stages.size(), 5u);
    EXPECT_EQ(result.stages[2].stage, kStageMapper);
    EXPECT_EQ(result.stages[2].exit_code, refine < 0 ? 1 : 0);
    EXPECT_EQ(result.stages[3].stage, kStageMapperFixed);
    EXPECT_EQ(result.stages[4].stage, kStageBundleAdjuster);
    EXPECT_EQ(result.stages[4].log.filename(), "bundle_adjuster_0.log");
    // The fixed run's model, adjusted, replaced the first run's.
    EXPECT_EQ(testing::ReadFile(r.workspace / "sparse" / "0" / "images.bin"), "fixed\nadjusted\n");
    EXPECT_FALSE(std::filesystem::exists(r.workspace / "sparse_fixed"));
    const bool said = std::any_of(messages.begin(), messages.end(),
                                  [m = std::string(message)](const std::string& line) { return line.find(m) != std::string::npos; });
    EXPECT_TRUE(said);
  }
}

// A failing first run: with the intrinsics refined only, the build's failure naming the log; with
// both runs failing, one error naming both.
TEST(ColmapDriver, AFailedMapperRunIsTheBuildsErrorWhenNothingIsLeftToTry) {
  testing::TempDir dir;
  ColmapDriverOptions o;
  o.colmap_binary = FakeMapperColmap(dir.path(), /*refine=*/-1, /*fixed=*/12).string();
  o.mapper_intrinsics = ColmapDriverOptions::Intrinsics::kRefine;
  const ColmapRunResult refine_only = ColmapDriver(o).Run(RequestIn(dir.path(), 12));
  EXPECT_FALSE(refine_only.ok);
  EXPECT_NE(refine_only.error.find("mapper failed (exit code 1)"), std::string::npos) << refine_only.error;

  testing::TempDir dir2;
  ColmapDriverOptions both;
  both.colmap_binary = FakeMapperColmap(dir2.path(), -1, -1).string();
  const ColmapRunResult failed = ColmapDriver(both).Run(RequestIn(dir2.path(), 12));
  EXPECT_FALSE(failed.ok);
  EXPECT_NE(failed.error.find("mapper failed (exit code 1)"), std::string::npos) << failed.error;
  EXPECT_NE(failed.error.find("; then mapper_fixed_intrinsics failed (exit code 1)"), std::string::npos) << failed.error;
}

TEST(ColmapDriver, AutoIntrinsicsKeepsTheFirstRunWhenTheRetryIsNotLarger) {
  testing::TempDir dir;
  ColmapDriverOptions o;
  o.colmap_binary = FakeMapperColmap(dir.path(), /*refine=*/6, /*fixed=*/5).string();
  const ColmapRunRequest r = RequestIn(dir.path(), 12);
  const ColmapRunResult result = ColmapDriver(o).Run(r);
  ASSERT_TRUE(result.ok) << result.error;
  EXPECT_EQ(result.intrinsics_used, "refine");
  EXPECT_EQ(result.max_registered_images, 6u);
  EXPECT_EQ(result.stages.size(), 4u);
  EXPECT_EQ(testing::ReadFile(r.workspace / "sparse" / "0" / "images.bin"), "refine\n");
  EXPECT_FALSE(std::filesystem::exists(r.workspace / "sparse_fixed"));
}

TEST(ColmapDriver, NoRetryWhenEnoughImagesRegisterOrTheModeIsFixed) {
  testing::TempDir dir;
  ColmapDriverOptions o;
  o.colmap_binary = FakeMapperColmap(dir.path(), /*refine=*/11, /*fixed=*/12).string();
  const ColmapRunRequest r = RequestIn(dir.path(), 12);
  ColmapRunResult result = ColmapDriver(o).Run(r);  // 11/12 >= 0.9
  ASSERT_TRUE(result.ok) << result.error;
  EXPECT_EQ(result.stages.size(), 3u);
  EXPECT_EQ(result.intrinsics_used, "refine");
  o.mapper_intrinsics = ColmapDriverOptions::Intrinsics::kFixedThenRefine;
  result = ColmapDriver(o).Run(r);
  ASSERT_TRUE(result.ok) << result.error;
  ASSERT_EQ(result.stages.size(), 4u);
  EXPECT_EQ(result.stages[2].stage, kStageMapperFixed);
  EXPECT_EQ(result.intrinsics_used, "fixed-then-refine");
  EXPECT_EQ(testing::ReadFile(r.workspace / "sparse" / "0" / "images.bin"), "fixed\nadjusted\n");
}

}  // namespace
}  // namespace emloc::mapping
