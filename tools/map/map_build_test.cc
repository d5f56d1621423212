// End-to-end `emloc_map build` with the real colmap binary on a small real subset (8 templeRing
// views, about a minute on 2 cores), plus bad input that must fail before COLMAP runs.

#include <gtest/gtest.h>

#include <fstream>
#include <set>
#include <sstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "components/core/map_io.h"
#include "mapping/colmap_database.h"
#include "mapping/colmap_model.h"
#include "mapping/mapping_pipeline.h"
#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc::mapping {
namespace {

constexpr char kTemple[] = "middlebury/templeRing";

std::string EmlocMap() { return (testing::BinDir() / "emloc_map").string(); }

std::string Quote(const std::filesystem::path& p) { return "'" + p.string() + "'"; }

TEST(MappingBuild, TempleRingSubsetEndToEnd) {
  EMLOC_REQUIRE_SHARED_DATA(kTemple);
  testing::TempDir dir;
  const auto images = dir.path() / "temple";
  std::filesystem::create_directories(images);
  // Every 2nd view of 13..27: 8 views about 15 degrees apart around the temple.
  for (int view = 13; view <= 27; view += 2) {
    const std::string name = "templeR00" + std::to_string(view) + ".png";
    std::filesystem::copy_file(testing::SharedDataDir() / kTemple / name, images / name);
  }
  const auto map_path = dir.path() / "temple.emloc";
  const auto ws = dir.path() / "ws";
  const auto result = testing::RunCommand(
      EmlocMap() + " build --images " + Quote(images) + " --workspace " + Quote(ws) + " --out " +
      Quote(map_path) + " --max-features 4000 --scale known:templeR0013.png,templeR0015.png,0.1 2>&1");
  std::cout << result.output;
  ASSERT_EQ(result.exit_code, 0) << result.output;
  EXPECT_NE(result.output.find("[feature_extractor]"), std::string::npos);
  EXPECT_NE(result.output.find("total"), std::string::npos);  // the timing table
  // The camera checks ran; eight well-spaced views of a ring pass them.
  EXPECT_NE(result.output.find("\ncheck "), std::string::npos) << result.output;
  EXPECT_NE(result.output.find(" kept, 0 dropped"), std::string::npos) << result.output;
  for (const char* log : {"feature_extractor.log", "matcher.log", "mapper.log"}) {
    EXPECT_TRUE(std::filesystem::file_size(ws / "logs" / log) > 0) << log;
  }

  std::string error;
  const auto map = core::ReadMap(map_path, &error);
  ASSERT_TRUE(map) << error;
  EXPECT_GE(map->nodes.size(), 7u);  // >= 80 % of 8
  EXPECT_GT(map->points.size(), 100u);
  EXPECT_EQ(map->metadata.units, "m");
  EXPECT_EQ(map->metadata.scale_source, core::ScaleSource::kKnownDistance);
  for (const core::Point& p : map->points) {
    ASSERT_TRUE(std::any_of(p.descriptor.begin(), p.descriptor.end(), [](uint8_t v) { return v; }))
        << "point " << p.point_id << " has an all-zero descriptor";
    EXPECT_GE(p.track_length, 2u);
  }
  EXPECT_EQ(map->edges.size() + map->models.size(), map->nodes.size());

  // The descriptors are the medoids of the database's track descriptors.
  const auto models = ReadColmapModels(ws / "sparse", &error);
  ASSERT_TRUE(models) << error;
  ColmapDatabase database;
  ASSERT_TRUE(database.Open(ws / "database.db", &error)) << error;
  const auto images_in_db = database.ReadImages(&error);
  ASSERT_TRUE(images_in_db) << error;
  EXPECT_EQ(images_in_db->size(), 8u);
  const auto keypoints = database.ReadKeypoints(images_in_db->front().image_id, &error);
  ASSERT_TRUE(keypoints) << error;
  EXPECT_GT(keypoints->rows, 100u);
  const ColmapModel& model = models->front();
  const auto descriptors = ComputePointDescriptors(model, database, &error);
  ASSERT_TRUE(descriptors) << error;
  const ColmapPoint3D& point = model.points3d.begin()->second;
  std::vector<core::SiftDescriptor> track;
  for (const auto& e : point.track) {
    const auto rows = database.ReadDescriptors(e.image_id, &error);
    ASSERT_TRUE(rows) << error;
    core::SiftDescriptor d;
    std::copy_n(rows->Row(e.point2d_idx), d.size(), d.begin());
    track.push_back(d);
  }
  std::vector<const uint8_t*> pointers;
  for (const auto& d : track) pointers.push_back(d.data());
  EXPECT_EQ(descriptors->at(point.point3d_id), track[MedoidIndex(pointers)]);

  // Dense stereo and ray-casting ran: every node has more visible points than its SfM
  // observations give, and the provenance says which visibility was used.
  EXPECT_NE(result.output.find("[dense] done: "), std::string::npos);
  EXPECT_NE(result.output.find("[visibility] mean visible points per node: SfM"), std::string::npos);
  EXPECT_NE(map->metadata.provenance.tool_version.find(kRayCastMarker), std::string::npos)
      << map->metadata.provenance.tool_version;
  size_t sfm_total = 0, visible_total = 0;
  for (const core::Node& node : map->nodes) {
    const ColmapImage* image = nullptr;
    for (const auto& [id, i] : model.images) {
      if (i.name.substr(i.name.rfind('/') + 1) == node.image_name) image = &i;
    }
    ASSERT_NE(image, nullptr) << node.image_name;
    std::set<uint64_t> observed;
    for (const ColmapPoint2D& p : image->points2d) {
      if (p.point3d_id != kColmapInvalidPoint3dId) observed.insert(p.point3d_id);
    }
    EXPECT_GE(node.visible_point_ids.size(), observed.size()) << node.image_name;
    sfm_total += observed.size();
    visible_total += node.visible_point_ids.size();
  }
  EXPECT_GT(visible_total, sfm_total);

  const auto info = testing::RunCommand(EmlocMap() + " info --json " + Quote(map_path));
  ASSERT_EQ(info.exit_code, 0) << info.output;
  EXPECT_NE(info.output.find("after ray-casting"), std::string::npos) << info.output;
  EXPECT_NE(info.output.find("\"nodes\":" + std::to_string(map->nodes.size())),
            std::string::npos)
      << info.output;

  const auto ply = dir.path() / "temple.ply";
  const auto exported =
      testing::RunCommand(EmlocMap() + " export " + Quote(map_path) + " --ply " + Quote(ply));
  ASSERT_EQ(exported.exit_code, 0) << exported.output;
  std::ifstream file(ply);
  std::string first;
  std::getline(file, first);
  EXPECT_EQ(first, "ply");
  std::stringstream all;
  all << file.rdbuf();
  EXPECT_NE(all.str().find("element vertex " +
                           std::to_string(map->points.size() + map->nodes.size())),
            std::string::npos);
}

// Runs a build that must fail before COLMAP: exit 1, one error line naming `expected`, no map.
void ExpectBadInput(const std::filesystem::path& images, const std::string& expected) {
  testing::TempDir dir;
  const auto map_path = dir.path() / "bad.emloc";
  const auto result = testing::RunCommand(EmlocMap() + " build --images " + Quote(images) +
                                          " --workspace " + Quote(dir.path() / "ws") + " --out " +
                                          Quote(map_path) + " 2>&1");
  EXPECT_EQ(result.exit_code, 1) << result.output;
  EXPECT_NE(result.output.find("emloc_map: error: build: "), std::string::npos) << result.output;
  EXPECT_NE(result.output.find(expected), std::string::npos) << result.output;
  EXPECT_FALSE(std::filesystem::exists(map_path));
  EXPECT_FALSE(std::filesystem::exists(dir.path() / "ws" / "logs" / "mapper.log"));
  for (const auto& entry : std::filesystem::directory_iterator(dir.path())) {
    EXPECT_EQ(entry.path().filename().string().find("bad.emloc"), std::string::npos)
        << entry.path();
  }
}

TEST(MappingBuild, EmptyFolderFails) {
  testing::TempDir dir;
  ExpectBadInput(dir.path(), "no images");
}

TEST(MappingBuild, SingleImageFails) {
  EMLOC_REQUIRE_SHARED_DATA(kTemple);
  testing::TempDir dir;
  std::filesystem::copy_file(testing::SharedDataDir() / kTemple / "templeR0013.png",
                             dir.path() / "templeR0013.png");
  ExpectBadInput(dir.path(), "1 readable image(s)");
}

TEST(MappingBuild, CorruptImageIsNamed) {
  EMLOC_REQUIRE_SHARED_DATA(kTemple);
  testing::TempDir dir;
  std::filesystem::copy_file(testing::SharedDataDir() / kTemple / "templeR0013.png",
                             dir.path() / "a_good.png");
  {
    std::ofstream broken(dir.path() / "b_broken.jpg", std::ios::binary);
    broken << "\xFF\xD8\xFF\xE0 this is not a JPEG";
  }
  ExpectBadInput(dir.path(), "b_broken.jpg");
}

// Two unrelated images (independent random textures, same size): COLMAP extracts features but
// verifies no match, the mapper finds no initial pair; the error names both images and no map
// file is left.
TEST(MappingBuild, ImagesWithoutOverlapAreNamed) {
  testing::TempDir dir;
  const auto images = dir.path() / "unrelated";
  std::filesystem::create_directories(images);
  cv::RNG rng(static_cast<uint64_t>(testing::kRandomSeed));
  for (const char* name : {"first_room.png", "second_room.png"}) {
    cv::Mat noise(480, 640, CV_8U), image;
    rng.fill(noise, cv::RNG::UNIFORM, 0, 256);
    cv::GaussianBlur(noise, image, cv::Size(0, 0), 2.0);
    cv::normalize(image, image, 0, 255, cv::NORM_MINMAX);
    ASSERT_TRUE(cv::imwrite((images / name).string(), image));
  }
  const auto map_path = dir.path() / "unrelated.emloc";
  const auto result = testing::RunCommand(EmlocMap() + " build --images " + Quote(images) +
                                          " --workspace " + Quote(dir.path() / "ws") + " --out " +
                                          Quote(map_path) + " --max-features 2000 2>&1");
  EXPECT_EQ(result.exit_code, 1) << result.output;
  EXPECT_NE(result.output.find("emloc_map: error: build: mapper"), std::string::npos)
      << result.output;
  EXPECT_NE(result.output.find("without overlap"), std::string::npos) << result.output;
  EXPECT_NE(result.output.find("first_room.png"), std::string::npos) << result.output;
  EXPECT_NE(result.output.find("second_room.png"), std::string::npos) << result.output;
  EXPECT_FALSE(std::filesystem::exists(map_path));
  for (const auto& entry : std::filesystem::directory_iterator(dir.path())) {
    EXPECT_EQ(entry.path().filename().string().find("unrelated.emloc"), std::string::npos)
        << entry.path();
  }
}

TEST(MappingBuild, MissingFolderAndUsage) {
  testing::TempDir dir;
  ExpectBadInput(dir.path() / "does_not_exist", "not a folder");
  const auto usage = testing::RunCommand(EmlocMap() + " build --images x 2>&1");
  EXPECT_EQ(usage.exit_code, 2) << usage.output;
  const auto bad_scale = testing::RunCommand(EmlocMap() + " build --images x --workspace w --out m "
                                             "--scale known:a,b,-2 2>&1");
  EXPECT_EQ(bad_scale.exit_code, 2) << bad_scale.output;
  EXPECT_NE(bad_scale.output.find("METRES"), std::string::npos) << bad_scale.output;
}

}  // namespace
}  // namespace emloc::mapping
