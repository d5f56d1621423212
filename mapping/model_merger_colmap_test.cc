// Sub-model merging on real COLMAP output: 19 templeRing views (13-31), one database (features,
// exhaustive matching), then two mapper runs on disjoint image lists (13-21 and 22-31), so each
// sub-model has its own arbitrary 7-DoF frame and no image in common. The merge must join them
// through the database's cross matches, and the merged camera centres must fit Middlebury's
// calibrated ground truth with ONE similarity to within 1 % of the views' span (measured: 0.43 %,
// against 0.09-0.10 % for each half fitted alone, and 32 % when joined without the similarity),
// and a bundle adjustment of the merged model (fused points) must bring it closer (0.25 %).

#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>

#include "emloc/core/geometry.h"
#include "emloc/mapping/reference_poses.h"
#include "emloc/mapping/colmap_database.h"
#include "emloc/mapping/colmap_driver.h"
#include "emloc/mapping/colmap_model.h"
#include "emloc/mapping/model_merger.h"
#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc::mapping {
namespace {

constexpr char kTemple[] = "middlebury/templeRing";

std::string Quote(const std::filesystem::path& p) { return "'" + p.string() + "'"; }

void Colmap(const std::string& args, const std::filesystem::path& log) {
  const auto r = testing::RunCommand("QT_QPA_PLATFORM=offscreen colmap " + args + " > " + Quote(log) + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << args << "\n" << testing::ReadFile(log);
}

// Camera centres (world) by image name from Middlebury's par file.
std::map<std::string, Eigen::Vector3d> TrueCentres(const std::filesystem::path& par) {
  std::string error;
  const auto poses = ReadMiddleburyPar(par, &error);
  EXPECT_TRUE(poses) << error;
  std::map<std::string, Eigen::Vector3d> out;
  if (poses) {
    for (const auto& [name, world_from_camera] : *poses) out[name] = world_from_camera.translation;
  }
  return out;
}

// RMS centre error after one 7-DoF fit of the model's centres to the truth.
double AlignedRms(const ColmapModel& model, const std::map<std::string, Eigen::Vector3d>& truth) {
  Eigen::Matrix3Xd src(3, static_cast<long>(model.images.size())), dst(3, static_cast<long>(model.images.size()));
  long i = 0;
  for (const auto& [id, image] : model.images) {
    src.col(i) = image.world_from_camera.translation;
    dst.col(i) = truth.at(image.name);
    ++i;
  }
  const Eigen::Matrix4d t = Eigen::umeyama(src, dst, true);
  const Eigen::Matrix3Xd moved = (t.topLeftCorner<3, 3>() * src).colwise() + t.topRightCorner<3, 1>();
  return std::sqrt((moved - dst).colwise().squaredNorm().mean());
}

TEST(ModelMergerColmap, TempleRingHalvesMappedApartAreJoined) {
  EMLOC_REQUIRE_SHARED_DATA(kTemple);
  testing::TempDir dir;
  const auto images = dir.path() / "images";
  std::filesystem::create_directories(images);
  std::ofstream list_a(dir.path() / "a.txt"), list_b(dir.path() / "b.txt");
  for (int view = 13; view <= 31; ++view) {
    const std::string name = "templeR00" + std::to_string(view) + ".png";
    std::filesystem::copy_file(testing::SharedDataDir() / kTemple / name, images / name);
    (view <= 21 ? list_a : list_b) << name << "\n";
  }
  list_a.close();
  list_b.close();
  const auto db = dir.path() / "database.db";
  Colmap("feature_extractor --database_path " + Quote(db) + " --image_path " + Quote(images) +
             " --ImageReader.single_camera 1 --SiftExtraction.use_gpu 0 --SiftExtraction.max_num_features 4000",
         dir.path() / "features.log");
  Colmap("exhaustive_matcher --database_path " + Quote(db) + " --SiftMatching.use_gpu 0", dir.path() / "matcher.log");
  std::vector<ColmapModel> halves;
  for (const char* half : {"a", "b"}) {
    const auto out = dir.path() / (std::string("sparse_") + half);
    std::filesystem::create_directories(out);
    Colmap("mapper --database_path " + Quote(db) + " --image_path " + Quote(images) + " --output_path " + Quote(out) +
               " --image_list_path " + Quote(dir.path() / (std::string(half) + ".txt")) +
               " --Mapper.min_model_size 5 --Mapper.multiple_models 1 --Mapper.init_min_tri_angle 4",
           dir.path() / (std::string("mapper_") + half + ".log"));
    std::string error;
    auto models = ReadColmapModels(out, &error);
    ASSERT_TRUE(models) << error;
    ASSERT_FALSE(models->empty()) << testing::ReadFile(dir.path() / (std::string("mapper_") + half + ".log"));
    // The largest sub-model of the half (COLMAP's matching RANSAC is multi-threaded, so the
    // database differs from run to run: with multiple_models 0 one run kept a 2-image model
    // of an initial pair that registered nothing more; with 1, models under min_model_size are
    // dropped and the mapper tries the next initial pair, as the mapping pipeline does).
    auto largest = std::max_element(models->begin(), models->end(), [](const ColmapModel& x, const ColmapModel& y) {
      return x.images.size() < y.images.size();
    });
    largest->name = std::string("half_") + half;
    halves.push_back(std::move(*largest));
  }
  const size_t registered = halves[0].images.size() + halves[1].images.size();
  ASSERT_GE(halves[0].images.size(), 5u);
  ASSERT_GE(halves[1].images.size(), 5u);
  for (const auto& [id, image] : halves[1].images) ASSERT_FALSE(halves[0].images.count(id)) << "images overlap";

  ColmapDatabase database;
  std::string error;
  ASSERT_TRUE(database.Open(db, &error)) << error;
  std::vector<std::string> lines;
  const auto result = MergeColmapModels(halves, database, ModelMergeOptions{}, &error,
                                        [&](const std::string& l) { lines.push_back(l); });
  ASSERT_TRUE(result) << error;
  for (const std::string& l : lines) std::cout << "merge: " << l << "\n";
  ASSERT_EQ(result->models.size(), 1u);
  ASSERT_EQ(result->merges.size(), 1u);
  const ColmapModel& merged = result->models.front();
  EXPECT_EQ(merged.images.size(), registered);
  // The halves' frames differ (COLMAP picks each one's frame from its initial pair): joined
  // without the fitted similarity they do not fit the truth.
  ColmapModel naive = halves[0];
  AppendModel(halves[1], core::Sim3d(), &naive);

  const auto truth = TrueCentres(testing::SharedDataDir() / kTemple / "templeR_par.txt");
  ASSERT_GE(truth.size(), 19u);
  const double rms_a = AlignedRms(halves[0], truth), rms_b = AlignedRms(halves[1], truth);
  const double rms_merged = AlignedRms(merged, truth), rms_naive = AlignedRms(naive, truth);
  // Scale of the ring: the spread of the true centres of the 19 views.
  double extent = 0.0;
  for (const auto& [id1, i1] : merged.images) {
    for (const auto& [id2, i2] : merged.images) extent = std::max(extent, (truth.at(i1.name) - truth.at(i2.name)).norm());
  }
  std::cout << "centre rms after one 7-DoF fit: half a " << rms_a << " m, half b " << rms_b << " m, merged "
            << rms_merged << " m, joined without the similarity " << rms_naive << " m (views span " << extent
            << " m)\n";
  EXPECT_LT(rms_merged, 0.01 * extent);
  EXPECT_GT(rms_naive, 5.0 * rms_merged);

  // One bundle adjustment of the merged model: the fused points tie the halves together.
  EXPECT_GT(result->merges[0].fused_points, 100u);
  const ColmapDriver driver{ColmapDriverOptions{}};
  const auto adjusted = BundleAdjustModel(merged, driver, dir.path() / "sparse_merged", dir.path() / "ba.log", &error);
  ASSERT_TRUE(adjusted) << error;
  EXPECT_EQ(adjusted->images.size(), merged.images.size());
  const double rms_adjusted = AlignedRms(*adjusted, truth);
  std::cout << "after the bundle adjustment: " << rms_adjusted << " m\n";
  EXPECT_LT(rms_adjusted, rms_merged);
}

}  // namespace
}  // namespace emloc::mapping
