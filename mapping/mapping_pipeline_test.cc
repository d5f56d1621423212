// RunMappingPipeline's `check` stage without running COLMAP: a fake colmap binary hands the
// pipeline a prepared model of a 100-frame walk (two cameras displaced, one good frame between
// them) and its database; the map must leave the two out and say so.

#include "mapping/mapping_pipeline.h"

#include <gtest/gtest.h>
#include <sqlite3.h>

#include <fstream>
#include <iostream>
#include <sstream>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "components/core/map_io.h"
#include "mapping/camera_checks_testing.h"
#include "mapping/colmap_database_testing.h"
#include "mapping/colmap_model.h"
#include "tests/testing/test_env.h"

namespace emloc::mapping {
namespace {

using namespace testing_walk;  // NOLINT: the synthetic walk helpers

// A COLMAP database for `model`: its images under their ids and names, and one distinct SIFT-like
// descriptor row per 2D point (ComputePointDescriptors reads them).
void WriteDatabase(const ColmapModel& model, const std::filesystem::path& path) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.string().c_str(), &db), SQLITE_OK);
  testing_db::CreateImageTables(db);
  for (const auto& [id, image] : model.images) {
    testing_db::Exec(db, "INSERT INTO images VALUES (" + std::to_string(id) + ", '" + image.name +
                             "', " + std::to_string(image.camera_id) + ")");
    std::vector<uint8_t> rows(image.points2d.size() * core::kSiftDescriptorSize);
    for (size_t i = 0; i < rows.size(); ++i) rows[i] = static_cast<uint8_t>((i * 7 + id) % 251);
    sqlite3_stmt* s = nullptr;
    ASSERT_EQ(sqlite3_prepare_v2(db, "INSERT INTO descriptors VALUES (?, ?, 128, ?)", -1, &s, nullptr),
              SQLITE_OK);
    sqlite3_bind_int64(s, 1, id);
    sqlite3_bind_int64(s, 2, static_cast<int64_t>(image.points2d.size()));
    sqlite3_bind_blob(s, 3, rows.data(), static_cast<int>(rows.size()), SQLITE_TRANSIENT);
    ASSERT_EQ(sqlite3_step(s), SQLITE_DONE);
    sqlite3_finalize(s);
  }
  sqlite3_close(db);
}

// A fake colmap: feature_extractor copies the prepared database into place, mapper the prepared
// model (and reports every image registered, as COLMAP's log does), the other stages do nothing.
std::filesystem::path FakeColmap(const std::filesystem::path& dir, const std::filesystem::path& prepared,
                                 size_t images) {
  const auto fake = dir / "colmap";
  std::ofstream f(fake);
  f << "#!/bin/sh\ncmd=$1; shift\nout=''; db=''\n"
       "while [ $# -gt 0 ]; do\n  case $1 in\n    --output_path) out=$2;;\n"
       "    --database_path) db=$2;;\n  esac\n  shift\ndone\n"
       "if [ \"$cmd\" = feature_extractor ]; then cp '"
    << (prepared / "database.db").string()
    << "' \"$db\"; fi\n"
       "if [ \"$cmd\" = mapper ]; then mkdir -p \"$out/0\"; cp '"
    << (prepared / "sparse").string() << "'/*.bin \"$out/0/\"; echo 'Registering image #1 ("
    << images << ")'; fi\nexit 0\n";
  f.close();
  std::filesystem::permissions(fake, std::filesystem::perms::owner_all);
  return fake;
}

TEST(MappingPipeline, CheckStageDropsDisplacedCamerasBeforeTheGraph) {
  testing::TempDir dir;
  const auto images = dir.path() / "walk";
  std::filesystem::create_directories(images);
  for (size_t i = 0; i < 100; ++i) {
    const std::string leaf = FrameName(i, "walk", ".png").substr(5);
    ASSERT_TRUE(cv::imwrite((images / leaf).string(),
                            cv::Mat(24, 32, CV_8UC1, cv::Scalar(static_cast<double>(i)))));
  }
  ColmapModel model = MakeWalk(StraightWalk(100, kStep), "walk", ".png");
  Displace(&model, 56, Eigen::Vector3d(0.4, 1.65, 0.1));
  Displace(&model, 58, Eigen::Vector3d(-1.2, 1.2, -0.3));
  const auto prepared = dir.path() / "prepared";
  std::string error;
  ASSERT_TRUE(WriteColmapModel(model, prepared / "sparse", &error)) << error;
  WriteDatabase(model, prepared / "database.db");
  ASSERT_FALSE(HasFatalFailure());

  MappingPipelineOptions options;
  options.image_dirs = {images};
  options.workspace = dir.path() / "ws";
  options.output = dir.path() / "walk.emloc";
  options.colmap.colmap_binary = FakeColmap(dir.path(), prepared, 100).string();
  options.dense = false;
  std::ostringstream progress;
  const MappingPipelineResult result = RunMappingPipeline(options, progress);
  std::cout << progress.str();
  ASSERT_TRUE(result.ok) << result.error;

  // The stage, its table line, the progress lines and the warning.
  EXPECT_EQ(result.registered_images, 100u);
  const auto check = std::find_if(result.timings.begin(), result.timings.end(),
                                  [](const StageTiming& t) { return t.stage == "check"; });
  ASSERT_NE(check, result.timings.end());
  EXPECT_EQ(check->detail, "98/100 kept, 2 dropped: 2 chain jump");
  EXPECT_EQ(std::prev(check)->stage, "import");
  EXPECT_EQ(std::next(check)->stage, "graph");
  const std::string text = progress.str();
  EXPECT_NE(text.find("[check] dropped walk/frame00056.png: chain jump: "), std::string::npos) << text;
  EXPECT_NE(text.find("[check] dropped walk/frame00058.png: chain jump: "), std::string::npos) << text;
  EXPECT_NE(text.find("\ncheck "), std::string::npos) << text;  // the stage table
  ASSERT_EQ(result.camera_checks.dropped.size(), 2u);
  EXPECT_TRUE(std::any_of(result.warnings.begin(), result.warnings.end(), [](const std::string& w) {
    return w.find("2 registered camera(s) failed the camera checks and are not in the map: "
                  "walk/frame00056.png (chain jump), walk/frame00058.png (chain jump)") !=
           std::string::npos;
  }));

  // The map: 98 nodes, 57 between 55 and the rest of the walk, the dropped list in provenance.
  const auto map = core::ReadMap(options.output, &error);
  ASSERT_TRUE(map) << error;
  EXPECT_EQ(map->metadata.format_version, core::kMapFormatVersion);
  ASSERT_EQ(map->nodes.size(), 98u);
  for (const core::Node& node : map->nodes) {
    EXPECT_NE(node.image_name, "frame00056.png");
    EXPECT_NE(node.image_name, "frame00058.png");
  }
  EXPECT_EQ(map->nodes[56].image_name, "frame00057.png");
  EXPECT_EQ(map->nodes[56].frame_index, 57u);
  EXPECT_EQ(map->edges.size(), 97u);  // one chain: 55 -> 57 -> 59
  const auto& dropped = map->metadata.provenance.dropped_cameras;
  ASSERT_EQ(dropped.size(), 2u);
  EXPECT_EQ(dropped[0].image_name, "walk/frame00056.png");
  EXPECT_EQ(dropped[1].image_name, "walk/frame00058.png");
  EXPECT_EQ(dropped[0].reason, result.camera_checks.dropped[0].detail);
  EXPECT_EQ(dropped[0].reason.rfind("chain jump: ", 0), 0u) << dropped[0].reason;

  // With the checks off the same input keeps every camera.
  options.check_cameras = false;
  options.output = dir.path() / "unchecked.emloc";
  std::ostringstream quiet;
  const MappingPipelineResult unchecked = RunMappingPipeline(options, quiet);
  ASSERT_TRUE(unchecked.ok) << unchecked.error;
  const auto all = core::ReadMap(options.output, &error);
  ASSERT_TRUE(all) << error;
  EXPECT_EQ(all->nodes.size(), 100u);
  EXPECT_TRUE(all->metadata.provenance.dropped_cameras.empty());
  EXPECT_NE(quiet.str().find("[check] skipped"), std::string::npos);
}

}  // namespace
}  // namespace emloc::mapping
