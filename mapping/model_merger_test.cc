// Sub-model merging on hand-made models and a hand-made COLMAP database (the layout of COLMAP
// 3.8's two_view_geometries); model_merger_colmap_test runs it on real COLMAP output.

#include "emloc/mapping/model_merger.h"

#include <gtest/gtest.h>
#include <sqlite3.h>

#include <random>

#include "emloc/mapping/colmap_database_testing.h"
#include "tests/testing/test_env.h"

namespace emloc::mapping {
namespace {

using testing_db::CreateImageTables;
using testing_db::Exec;
using testing_db::PairId;

// A database with the given verified matches (image_id1 < image_id2, columns in that order);
// `bytes_short` truncates the first blob to make it malformed.
std::filesystem::path WriteDatabase(const std::filesystem::path& dir, const std::vector<ColmapVerifiedMatches>& pairs,
                                    bool bytes_short = false) {
  const auto path = dir / "database.db";
  sqlite3* db = nullptr;
  EXPECT_EQ(sqlite3_open(path.string().c_str(), &db), SQLITE_OK);
  CreateImageTables(db);
  Exec(db, "CREATE TABLE two_view_geometries (pair_id INTEGER PRIMARY KEY, rows INTEGER, cols INTEGER, data BLOB)");
  for (size_t p = 0; p < pairs.size(); ++p) {
    std::vector<uint32_t> raw;
    for (const auto& [a, b] : pairs[p].point2d_idx) {
      raw.push_back(a);
      raw.push_back(b);
    }
    sqlite3_stmt* s = nullptr;
    EXPECT_EQ(sqlite3_prepare_v2(db, "INSERT INTO two_view_geometries VALUES (?, ?, 2, ?)", -1, &s, nullptr), SQLITE_OK);
    sqlite3_bind_int64(s, 1, PairId(pairs[p].image_id1, pairs[p].image_id2));
    sqlite3_bind_int64(s, 2, static_cast<int64_t>(pairs[p].point2d_idx.size()));
    const int bytes = static_cast<int>(raw.size() * sizeof(uint32_t)) - ((bytes_short && p == 0) ? 4 : 0);
    sqlite3_bind_blob(s, 3, raw.data(), bytes, SQLITE_TRANSIENT);
    EXPECT_EQ(sqlite3_step(s), SQLITE_DONE);
    sqlite3_finalize(s);
  }
  sqlite3_close(db);
  return path;
}

core::Sim3d TrueBFromA() {
  return core::Sim3d(0.4, Eigen::Quaterniond(Eigen::AngleAxisd(0.7, Eigen::Vector3d(0.3, -1.0, 0.2).normalized())),
                     Eigen::Vector3d(2.0, -1.0, 0.5));
}

// A scene of 100 points seen by images 1..5 (camera centres along x); model A holds images 1-3
// and points 0-69, model B images 4-5 and points 30-99 in its own frame (b_from_a). Keypoint k of
// an image observes its model's k-th point.
struct Scene {
  std::vector<Eigen::Vector3d> world;
  ColmapModel a, b;
};

ColmapModel MakeModel(const std::string& name, const std::vector<uint32_t>& image_ids, int first, int last,
                      uint64_t id_base, const core::Sim3d& frame_from_world, const std::vector<Eigen::Vector3d>& world) {
  ColmapModel m;
  m.name = name;
  ColmapCamera camera;
  camera.camera_id = 1;
  m.cameras.emplace(1, camera);
  for (uint32_t id : image_ids) {
    ColmapImage image;
    image.image_id = id;
    image.camera_id = 1;
    image.name = "im" + std::to_string(id) + ".png";
    image.world_from_camera.rotation = frame_from_world.rotation;
    image.world_from_camera.translation = frame_from_world * Eigen::Vector3d(0.2 * id, 0.0, 0.0);
    image.cam_from_world = image.world_from_camera.Inverse();
    for (int k = first; k <= last; ++k) {
      ColmapPoint2D p;
      p.point3d_id = id_base + static_cast<uint64_t>(k);
      image.points2d.push_back(p);
    }
    m.images.emplace(id, image);
  }
  for (int k = first; k <= last; ++k) {
    ColmapPoint3D p;
    p.point3d_id = id_base + static_cast<uint64_t>(k);
    p.xyz = frame_from_world * world[static_cast<size_t>(k)];
    for (uint32_t id : image_ids) p.track.push_back({id, static_cast<uint32_t>(k - first)});
    m.points3d.emplace(p.point3d_id, p);
  }
  return m;
}

Scene MakeScene() {
  Scene s;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int k = 0; k < 100; ++k) s.world.emplace_back(u(rng), u(rng), 4.0 + u(rng));
  s.a = MakeModel("sparse/0", {1, 2, 3}, 0, 69, 1000, core::Sim3d(), s.world);
  s.b = MakeModel("sparse/1", {4, 5}, 30, 99, 5000, TrueBFromA(), s.world);
  return s;
}

// Matches of image 3 (model A, keypoint k = point k) with image 4 (model B, keypoint k - 30):
// the 40 shared points, plus `wrong` matches to other points.
ColmapVerifiedMatches CrossMatches(int wrong) {
  ColmapVerifiedMatches m;
  m.image_id1 = 3;
  m.image_id2 = 4;
  for (uint32_t k = 30; k < 70; ++k) m.point2d_idx.emplace_back(k, k - 30);
  for (int w = 0; w < wrong; ++w) {
    m.point2d_idx.emplace_back(static_cast<uint32_t>(w % 30), static_cast<uint32_t>(69 - (w * 7) % 40));
  }
  return m;
}

TEST(FitSimilarityRansac, RecoversTheTransformDespite30PercentOutliers) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-5.0, 5.0);
  std::normal_distribution<double> noise(0.0, 0.002);
  const core::Sim3d truth = TrueBFromA();
  std::vector<Eigen::Vector3d> src, dst;
  std::vector<bool> is_inlier;
  for (int i = 0; i < 300; ++i) {
    const Eigen::Vector3d p(u(rng), u(rng), u(rng));
    src.push_back(p);
    const bool inlier = i % 10 >= 3;
    is_inlier.push_back(inlier);
    dst.push_back(inlier ? Eigen::Vector3d(truth * p + Eigen::Vector3d(noise(rng), noise(rng), noise(rng)))
                         : Eigen::Vector3d(u(rng), u(rng), u(rng)));
  }
  const auto fit = FitSimilarityRansac(src, dst, std::vector<double>(src.size(), 0.02), 500, 1);
  ASSERT_TRUE(fit);
  EXPECT_NEAR(fit->target_from_source.scale, truth.scale, 1e-3);
  EXPECT_LT(fit->target_from_source.rotation.angularDistance(truth.rotation), 1e-3);
  EXPECT_LT((fit->target_from_source.translation - truth.translation).norm(), 5e-3);
  size_t true_found = 0, false_found = 0;
  for (size_t i = 0; i < src.size(); ++i) {
    if (fit->inliers[i]) (is_inlier[i] ? true_found : false_found)++;
  }
  EXPECT_EQ(true_found, 210u);
  EXPECT_LE(false_found, 1u);  // a random outlier may land within 2 cm by chance
  EXPECT_EQ(fit->num_inliers, true_found + false_found);
  EXPECT_LT(fit->rms_inlier_error, 0.01);
}

TEST(FitSimilarityRansac, DegenerateAndBadInput) {
  std::vector<Eigen::Vector3d> line, two = {Eigen::Vector3d::Zero(), Eigen::Vector3d::Ones()};
  for (int i = 0; i < 20; ++i) line.emplace_back(i, 2.0 * i, 0.0);  // collinear: no unique rotation
  const std::vector<double> r20(20, 0.1), r2(2, 0.1);
  EXPECT_FALSE(FitSimilarityRansac(line, line, r20, 200, 1));
  EXPECT_FALSE(FitSimilarityRansac(two, two, r2, 200, 1));
  std::vector<Eigen::Vector3d> nan = line;
  nan[3].x() = std::nan("");
  EXPECT_THROW(FitSimilarityRansac(nan, line, r20, 200, 1), std::invalid_argument);
  EXPECT_THROW(FitSimilarityRansac(line, two, r20, 200, 1), std::invalid_argument);
  EXPECT_THROW(FitSimilarityRansac(line, line, r2, 200, 1), std::invalid_argument);
  EXPECT_THROW(FitSimilarityRansac(line, line, std::vector<double>(20, 0.0), 200, 1), std::invalid_argument);
}

TEST(ColmapDatabase, ReadsVerifiedMatchesOfTheWantedPairs) {
  testing::TempDir dir;
  ColmapVerifiedMatches other{1, 2, {{0, 1}}};
  const auto path = WriteDatabase(dir.path(), {CrossMatches(0), other});
  ColmapDatabase database;
  std::string error;
  ASSERT_TRUE(database.Open(path, &error)) << error;
  const auto matches = database.ReadVerifiedMatches([](uint32_t a, uint32_t b) { return a == 3 && b == 4; }, &error);
  ASSERT_TRUE(matches) << error;
  ASSERT_EQ(matches->size(), 1u);
  EXPECT_EQ(matches->front().image_id1, 3u);
  EXPECT_EQ(matches->front().image_id2, 4u);
  EXPECT_EQ(matches->front().point2d_idx, CrossMatches(0).point2d_idx);
}

TEST(ColmapDatabase, MalformedMatchBlobIsAnError) {
  testing::TempDir dir;
  const auto path = WriteDatabase(dir.path(), {CrossMatches(0)}, /*bytes_short=*/true);
  ColmapDatabase database;
  std::string error;
  ASSERT_TRUE(database.Open(path, &error)) << error;
  EXPECT_FALSE(database.ReadVerifiedMatches([](uint32_t, uint32_t) { return true; }, &error));
  EXPECT_NE(error.find("two_view_geometries of images 3 and 4"), std::string::npos) << error;
  // The merge reports it rather than merging on partial data.
  const Scene scene = MakeScene();
  EXPECT_FALSE(MergeColmapModels({scene.a, scene.b}, database, ModelMergeOptions{}, &error));
  EXPECT_NE(error.find("bytes"), std::string::npos) << error;
}

TEST(MergeColmapModels, JoinsTheSubModelInOneFrameAndKeepsAnUnlinkedOneApart) {
  const Scene scene = MakeScene();
  ColmapModel lonely = MakeModel("sparse/2", {7, 8}, 0, 9, 9000, core::Sim3d(), scene.world);
  testing::TempDir dir;
  const auto path = WriteDatabase(dir.path(), {CrossMatches(15)});  // 40 right, 15 wrong links
  ColmapDatabase database;
  std::string error;
  ASSERT_TRUE(database.Open(path, &error)) << error;

  const auto links = FindPointLinks(scene.b, scene.a, database, &error);
  ASSERT_TRUE(links) << error;
  EXPECT_EQ(links->size(), 55u);

  std::vector<std::string> lines;
  const auto result = MergeColmapModels({scene.b, lonely, scene.a}, database, ModelMergeOptions{}, &error,
                                        [&](const std::string& l) { lines.push_back(l); });
  ASSERT_TRUE(result) << error;
  ASSERT_EQ(result->models.size(), 2u);
  ASSERT_EQ(result->merges.size(), 1u);
  EXPECT_EQ(result->merges[0].links, 55u);
  EXPECT_EQ(result->merges[0].inliers, 40u);
  EXPECT_NEAR(result->merges[0].scale, 1.0 / TrueBFromA().scale, 1e-6);
  ASSERT_EQ(result->unmerged.size(), 1u);
  EXPECT_NE(result->unmerged[0].find("sparse/2: 0 links"), std::string::npos) << result->unmerged[0];
  EXPECT_EQ(lines.size(), 2u);

  const ColmapModel& merged = result->models[0];
  EXPECT_EQ(merged.name, "sparse/0+sparse/1");
  ASSERT_EQ(merged.images.size(), 5u);
  for (const auto& [id, image] : merged.images) {  // every camera centre in A's (the world) frame
    EXPECT_LT((image.world_from_camera.translation - Eigen::Vector3d(0.2 * id, 0.0, 0.0)).norm(), 1e-9) << id;
    EXPECT_LT(image.world_from_camera.rotation.angularDistance(Eigen::Quaterniond::Identity()), 1e-9) << id;
  }
  // The 40 shared points are fused: A's point keeps its id and gains B's two observations.
  EXPECT_EQ(merged.points3d.size(), 70u + 30u);
  EXPECT_EQ(result->merges[0].fused_points, 40u);
  const ColmapPoint3D& shared = merged.points3d.at(1000 + 50);
  EXPECT_EQ(shared.track.size(), 5u);
  EXPECT_EQ(merged.images.at(4).points2d.at(50 - 30).point3d_id, 1050u);
  EXPECT_EQ(merged.images.at(5).points2d.at(50 - 30).point3d_id, 1050u);
  for (const auto& [id, image] : merged.images) {
    for (const ColmapPoint2D& p : image.points2d) {
      ASSERT_TRUE(merged.points3d.count(p.point3d_id)) << "image " << id << " references a missing point";
    }
  }
  for (const auto& [id, point] : merged.points3d) {  // A's points unchanged
    if (id < 1070) {
      EXPECT_LT((point.xyz - scene.world[static_cast<size_t>(id - 1000)]).norm(), 1e-12) << id;
    }
  }
  // Moved points: each lies on its world point (their track's first keypoint says which).
  for (const auto& [id, point] : merged.points3d) {
    if (id < 1070) continue;
    const int k = 30 + static_cast<int>(point.track.front().point2d_idx);
    EXPECT_LT((point.xyz - scene.world[static_cast<size_t>(k)]).norm(), 1e-9) << id;
  }
}

TEST(MergeColmapModels, WithoutFusingTheSharedPointsAreKeptTwice) {
  const Scene scene = MakeScene();
  testing::TempDir dir;
  const auto path = WriteDatabase(dir.path(), {CrossMatches(15)});
  ColmapDatabase database;
  std::string error;
  ASSERT_TRUE(database.Open(path, &error)) << error;
  ModelMergeOptions options;
  options.fuse_points = false;
  const auto result = MergeColmapModels({scene.a, scene.b}, database, options, &error);
  ASSERT_TRUE(result) << error;
  ASSERT_EQ(result->models.size(), 1u);
  EXPECT_EQ(result->models[0].points3d.size(), 70u + 70u);
  EXPECT_EQ(result->merges[0].fused_points, 0u);
  EXPECT_EQ(result->models[0].points3d.at(1050).track.size(), 3u);
}

TEST(MergeColmapModels, TooFewAgreeingLinksKeepsModelsApart) {
  const Scene scene = MakeScene();
  testing::TempDir dir;
  ColmapVerifiedMatches few = CrossMatches(0);
  few.point2d_idx.resize(10);  // 10 right links < min_inliers 20
  const auto path = WriteDatabase(dir.path(), {few});
  ColmapDatabase database;
  std::string error;
  ASSERT_TRUE(database.Open(path, &error)) << error;
  const auto result = MergeColmapModels({scene.a, scene.b}, database, ModelMergeOptions{}, &error);
  ASSERT_TRUE(result) << error;
  EXPECT_EQ(result->models.size(), 2u);
  EXPECT_TRUE(result->merges.empty());
  // Both models unchanged.
  EXPECT_EQ(result->models[0].points3d.size(), 70u);
  EXPECT_EQ(result->models[1].images.begin()->second.world_from_camera.translation,
            scene.b.images.begin()->second.world_from_camera.translation);

  ModelMergeOptions bad;
  bad.min_inliers = 2;
  EXPECT_FALSE(MergeColmapModels({scene.a, scene.b}, database, bad, &error));
  EXPECT_NE(error.find("min_inliers"), std::string::npos);
}

TEST(MergeColmapModels, MatchIndexBeyondTheModelIsAnError) {
  const Scene scene = MakeScene();
  testing::TempDir dir;
  ColmapVerifiedMatches bad = CrossMatches(0);
  bad.point2d_idx.emplace_back(500, 0);  // image 3 has 70 keypoints in the model
  const auto path = WriteDatabase(dir.path(), {bad});
  ColmapDatabase database;
  std::string error;
  ASSERT_TRUE(database.Open(path, &error)) << error;
  EXPECT_FALSE(MergeColmapModels({scene.a, scene.b}, database, ModelMergeOptions{}, &error));
  EXPECT_NE(error.find("exceeds"), std::string::npos) << error;
}

}  // namespace
}  // namespace emloc::mapping
