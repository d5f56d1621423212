// Camera self-checks: synthetic corridor walks with displaced, fast, blind and turned cameras; the
// bundled corridor reference model (data/sample) and the shared 500-frame reference model, each
// with two cameras displaced one frame apart.

#include "mapping/camera_checks.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <set>

#include "mapping/camera_checks_testing.h"
#include "tests/testing/test_env.h"

namespace emloc::mapping {
namespace {

using namespace testing_walk;  // NOLINT: the synthetic walk helpers

constexpr char kSharedReference[] = "corridor/floor1_reference";
std::set<std::string> DroppedNames(const CameraCheckResult& result) {
  std::set<std::string> names;
  for (const DroppedCamera& d : result.dropped) names.insert(d.image_name);
  return names;
}

TEST(CameraCheckOptions, DefaultsAreValidAndBadValuesAreExplained) {
  std::string error;
  EXPECT_TRUE(CameraCheckOptions{}.Check(&error)) << error;
  CameraCheckOptions o;
  o.jump_factor = 1.0;
  EXPECT_FALSE(o.Check(&error));
  EXPECT_NE(error.find("jump_factor"), std::string::npos);
  o = {};
  o.max_run = 9;  // anchors 10 frames apart: a normal walk would pass as close
  EXPECT_FALSE(o.Check(&error));
  EXPECT_NE(error.find("max_run"), std::string::npos);
  o = {};
  o.max_behind_fraction = 1.0;
  EXPECT_FALSE(o.Check(&error));
  EXPECT_NE(error.find("max_behind_fraction"), std::string::npos);
}

TEST(CameraChecks, CleanWalkKeepsEveryCamera) {
  const ColmapModel model = MakeWalk(StraightWalk(100, kStep));
  ASSERT_TRUE(ValidateColmapModel(model, nullptr));
  const CameraCheckResult result = CheckCameras({model}, {});
  EXPECT_EQ(result.checked, 100u);
  EXPECT_EQ(result.chains, 1u);
  EXPECT_TRUE(result.dropped.empty()) << result.dropped.front().detail;
  EXPECT_EQ(CameraCheckSummary(result), "100/100 kept, 0 dropped");
}

TEST(CameraChecks, TwoDisplacedCamerasAroundAGoodFrameAreChainJumps) {
  // Frames 56 and 58 about 1.7 units off a walk of 0.064 steps; 57 between them is good.
  ColmapModel model = MakeWalk(StraightWalk(100, kStep));
  Displace(&model, 56, Eigen::Vector3d(0.4, 1.65, 0.1));
  Displace(&model, 58, Eigen::Vector3d(-1.2, 1.2, -0.3));
  const CameraCheckResult result = CheckCameras({model}, {});
  ASSERT_EQ(result.dropped.size(), 2u);
  EXPECT_EQ(DroppedNames(result), (std::set<std::string>{FrameName(56), FrameName(58)}));
  for (const DroppedCamera& d : result.dropped) {
    EXPECT_EQ(d.reason, CameraDropReason::kChainJump) << d.detail;
    EXPECT_EQ(d.detail.rfind("chain jump: ", 0), 0u) << d.detail;
    EXPECT_NE(d.detail.find("median step 0.064"), std::string::npos) << d.detail;
  }
  EXPECT_NE(result.dropped[0].detail.find("from frame00055.jpg and frame00057.jpg"),
            std::string::npos)
      << result.dropped[0].detail;
  EXPECT_EQ(result.chain_jumps, 2u);
  EXPECT_EQ(CameraCheckSummary(result), "98/100 kept, 2 dropped: 2 chain jump");
}

TEST(CameraChecks, FastStretchesAndRegistrationGapsAreNotJumps) {
  // Speed doubles for frames 40..60.
  std::vector<Eigen::Vector3d> doubled;
  double x = 0.0;
  for (size_t i = 0; i < 100; ++i) {
    doubled.emplace_back(x, 0.0, 0.0);
    x += (i >= 40 && i < 60) ? 2 * kStep : kStep;
  }
  EXPECT_TRUE(CheckCameras({MakeWalk(doubled)}, {}).dropped.empty());

  // Fifteen times the median step for five frames (each step beyond the 10 x limit), turning.
  std::vector<Eigen::Vector3d> burst;
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < 100; ++i) {
    burst.push_back(c);
    const bool fast = i >= 50 && i < 55;
    c += (fast ? 15 * kStep : kStep) * Eigen::Vector3d(1.0, fast ? 0.3 : 0.0, 0.0).normalized();
  }
  const CameraCheckResult fast = CheckCameras({MakeWalk(burst)}, {});
  EXPECT_TRUE(fast.dropped.empty()) << fast.dropped.front().detail;

  // Frames 30..49 and 97, 98 not registered: long steps, one side at a time.
  ColmapModel gaps = MakeWalk(StraightWalk(100, kStep));
  for (uint32_t id = 31; id <= 50; ++id) gaps.images.erase(id);
  gaps.images.erase(98);
  gaps.images.erase(99);
  const CameraCheckResult gap = CheckCameras({gaps}, {});
  EXPECT_TRUE(gap.dropped.empty()) << gap.dropped.front().detail;
}

TEST(CameraChecks, ConsecutiveDisplacedCamerasAndChainEndsAreCaught) {
  ColmapModel model = MakeWalk(StraightWalk(100, kStep));
  Displace(&model, 30, Eigen::Vector3d(0, 1.7, 0));  // two in a row, to one wrong place
  Displace(&model, 31, Eigen::Vector3d(0, 1.7, 0));
  Displace(&model, 70, Eigen::Vector3d(0, 1.5, 0));  // three in a row, scattered
  Displace(&model, 71, Eigen::Vector3d(0, -1.5, 0));
  Displace(&model, 72, Eigen::Vector3d(0, 0, 2.0));
  Displace(&model, 0, Eigen::Vector3d(0, -1.7, 0));  // both ends
  Displace(&model, 99, Eigen::Vector3d(0, 0, 1.7));
  const CameraCheckResult result = CheckCameras({model}, {});
  EXPECT_EQ(DroppedNames(result),
            (std::set<std::string>{FrameName(0), FrameName(30), FrameName(31), FrameName(70),
                                   FrameName(71), FrameName(72), FrameName(99)}));
  for (const DroppedCamera& d : result.dropped) {
    EXPECT_EQ(d.reason, CameraDropReason::kChainJump) << d.detail;
  }

  // Four in a row is beyond max_run (3): not a chain jump.
  ColmapModel four = MakeWalk(StraightWalk(100, kStep));
  for (size_t i = 40; i < 44; ++i) Displace(&four, i, Eigen::Vector3d(0, 1.7, 0));
  EXPECT_TRUE(CheckCameras({four}, {}).dropped.empty());
}

TEST(CameraChecks, ChainsArePerTraceFolderAndPerModel) {
  // Two traces in one model, far apart: the step between their last and first frames is no jump,
  // and each trace's chain is checked on its own.
  ColmapModel model = MakeWalk(StraightWalk(60, kStep));
  for (auto& [id, image] : model.images) {
    if (id > 30) image.name = "other/" + image.name.substr(image.name.find('/') + 1);
  }
  Displace(&model, 40, Eigen::Vector3d(0, 2.0, 0));
  const CameraCheckResult result = CheckCameras({model, MakeWalk(StraightWalk(20, kStep))}, {});
  EXPECT_EQ(result.chains, 3u);
  EXPECT_EQ(result.checked, 80u);
  ASSERT_EQ(result.dropped.size(), 1u);
  EXPECT_EQ(result.dropped[0].image_name, "other/frame00040.jpg");
  EXPECT_EQ(result.dropped[0].model_index, 0u);
}

TEST(CameraChecks, CameraWithTooFewObservationsIsDropped) {
  ColmapModel model = MakeWalk(StraightWalk(100, kStep));
  KeepObservations(&model, 20, 14);
  KeepObservations(&model, 21, 15);  // exactly the minimum: kept
  ASSERT_TRUE(ValidateColmapModel(model, nullptr));
  const CameraCheckResult result = CheckCameras({model}, {});
  ASSERT_EQ(result.dropped.size(), 1u);
  EXPECT_EQ(result.dropped[0].image_name, FrameName(20));
  EXPECT_EQ(result.dropped[0].reason, CameraDropReason::kTooFewObservations);
  EXPECT_NE(result.dropped[0].detail.find("14 registered 3D points observed (minimum 15)"),
            std::string::npos)
      << result.dropped[0].detail;
  EXPECT_EQ(CameraCheckSummary(result), "99/100 kept, 1 dropped: 1 too few observations");
}

TEST(CameraChecks, CameraFacingAwayFromItsPointsIsDropped) {
  // Camera 70 turned round in place (looking along -x) while keeping its observations: every
  // point it observes is behind it; its centre is where it should be, so it is no chain jump.
  ColmapModel model = MakeWalk(StraightWalk(100, kStep));
  ColmapImage& image = model.images.at(71);
  core::Rigid3d turned = image.world_from_camera;
  turned.rotation = Eigen::Quaterniond(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitZ())) *
                    turned.rotation;
  SetPose(&image, turned);
  // A camera with a few points behind (12 of about 200, 6 %) stays.
  ColmapImage& few = model.images.at(11);
  size_t moved = 0;
  for (const ColmapPoint2D& obs : few.points2d) {
    if (obs.point3d_id == kColmapInvalidPoint3dId || moved >= 12) continue;
    ++moved;
    model.points3d.at(obs.point3d_id).xyz.x() = few.world_from_camera.translation.x() - 0.1;
  }
  const CameraCheckResult result = CheckCameras({model}, {});
  ASSERT_EQ(result.dropped.size(), 1u) << result.dropped.back().detail;
  EXPECT_EQ(result.dropped[0].image_name, FrameName(70));
  EXPECT_EQ(result.dropped[0].reason, CameraDropReason::kPointsBehind);
  EXPECT_NE(result.dropped[0].detail.find("(100 %, limit 10 %)"), std::string::npos)
      << result.dropped[0].detail;
}

TEST(CameraChecks, SeveralFailedChecksAreOneDropWithEveryReason) {
  ColmapModel model = MakeWalk(StraightWalk(100, kStep));
  KeepObservations(&model, 56, 5);
  Displace(&model, 56, Eigen::Vector3d(0, 1.7, 0));
  const CameraCheckResult result = CheckCameras({model}, {});
  ASSERT_EQ(result.dropped.size(), 1u);
  EXPECT_EQ(result.dropped[0].reason, CameraDropReason::kChainJump);
  EXPECT_NE(result.dropped[0].detail.find("; also too few observations: 5"), std::string::npos)
      << result.dropped[0].detail;
}

TEST(DropCameras, RemovesImagesObservationsAndOrphanedPoints) {
  std::vector<ColmapModel> models = {MakeWalk(StraightWalk(100, kStep)),
                                     MakeWalk(StraightWalk(5, kStep))};
  Displace(&models[0], 56, Eigen::Vector3d(0, 1.7, 0));
  Displace(&models[0], 58, Eigen::Vector3d(0, -1.7, 0));
  CameraCheckResult result = CheckCameras(models, {});
  ASSERT_EQ(result.dropped.size(), 2u);
  // Every camera of the second model goes as well.
  for (const auto& [id, image] : models[1].images) {
    result.dropped.push_back({1, id, image.name, CameraDropReason::kTooFewObservations, ""});
  }
  const size_t points_before = models[0].points3d.size();
  EXPECT_EQ(DropCameras(result.dropped, &models), (std::vector<size_t>{1}));
  ASSERT_EQ(models.size(), 1u);
  const ColmapModel& model = models[0];
  EXPECT_EQ(model.images.size(), 98u);
  EXPECT_FALSE(model.images.count(57));
  EXPECT_FALSE(model.images.count(59));
  EXPECT_TRUE(model.images.count(58));
  EXPECT_LE(model.points3d.size(), points_before);
  for (const auto& [pid, p] : model.points3d) {
    EXPECT_GE(p.track.size(), 2u);
    for (const ColmapTrackElement& e : p.track) EXPECT_TRUE(model.images.count(e.image_id));
  }
  std::string error;
  EXPECT_TRUE(ValidateColmapModel(model, &error)) << error;
  EXPECT_TRUE(CheckCameras(models, {}).dropped.empty());
}

TEST(DropCameras, PointsLeftWithOneViewGoAndTheirReferencesAreCleared) {
  // Three cameras one unit apart; the points seen by camera 2 and one other lose camera 2.
  std::vector<ColmapModel> models = {MakeWalk(StraightWalk(3, 1.0))};
  ColmapModel& model = models[0];
  size_t two_views_with_2 = 0;
  for (const auto& [pid, p] : model.points3d) {
    const bool has_2 = std::any_of(p.track.begin(), p.track.end(),
                                   [](const ColmapTrackElement& e) { return e.image_id == 2; });
    if (has_2 && p.track.size() == 2) ++two_views_with_2;
  }
  ASSERT_GT(two_views_with_2, 0u);
  const size_t before = model.points3d.size();
  DropCameras({{0, 2, FrameName(1), CameraDropReason::kChainJump, ""}}, &models);
  EXPECT_EQ(models[0].points3d.size() + two_views_with_2, before);
  for (const auto& [id, image] : models[0].images) {
    for (const ColmapPoint2D& obs : image.points2d) {
      if (obs.point3d_id != kColmapInvalidPoint3dId) {
        EXPECT_TRUE(models[0].points3d.count(obs.point3d_id)) << obs.point3d_id;
      }
    }
  }
  std::string error;
  EXPECT_TRUE(ValidateColmapModel(models[0], &error)) << error;
}

// Two stored COLMAP models, written and read back through the binary format, then two cameras one
// frame apart moved off the walk by most of its extent: exactly those two are dropped.
void ExpectDisplacedPairFlagged(ColmapModel model, const CameraCheckOptions& options,
                                const std::string& a_name, const std::string& b_name) {
  uint32_t a = 0, b = 0;
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = -lo;
  for (const auto& [id, image] : model.images) {
    if (image.name == a_name) a = id;
    if (image.name == b_name) b = id;
    lo = lo.cwiseMin(image.world_from_camera.translation);
    hi = hi.cwiseMax(image.world_from_camera.translation);
  }
  ASSERT_NE(a, 0u) << a_name;
  ASSERT_NE(b, 0u) << b_name;
  const double extent = (hi - lo).norm();
  for (const auto& [id, fraction] : {std::pair{a, 0.8}, {b, 0.95}}) {
    ColmapImage& image = model.images.at(id);
    core::Rigid3d pose = image.world_from_camera;
    // Across the walk's main direction, the worst place for a camera that should be on it.
    const Eigen::Vector3d along = (hi - lo).normalized();
    Eigen::Index axis = 0;
    along.cwiseAbs().minCoeff(&axis);
    const Eigen::Vector3d across = along.cross(Eigen::Vector3d::Unit(axis)).normalized();
    pose.translation += fraction * extent * (id == a ? across : -across);
    SetPose(&image, pose);
  }
  testing::TempDir dir;
  std::string error;
  ASSERT_TRUE(WriteColmapModel(model, dir.path() / "model", &error)) << error;
  const auto stored = ReadColmapModel(dir.path() / "model", &error);
  ASSERT_TRUE(stored) << error;
  const CameraCheckResult result = CheckCameras({*stored}, options);
  EXPECT_EQ(DroppedNames(result), (std::set<std::string>{a_name, b_name}));
  for (const DroppedCamera& d : result.dropped) {
    EXPECT_EQ(d.reason, CameraDropReason::kChainJump) << d.detail;
    std::cout << d.image_name << ": " << d.detail << "\n";
  }
}

TEST(CameraChecksOnStoredModels, BundledCorridorReferenceWithTwoDisplacedCameras) {
  // data/sample/corridor_floor1/reference: the real poses of the walk's first 40 frames, as a
  // COLMAP binary model without points (so only the chain check applies).
  const auto dir = testing::SourceDir() / "data/sample/corridor_floor1/reference";
  std::string error;
  const auto model = ReadColmapModel(dir, &error);
  ASSERT_TRUE(model) << error;
  ASSERT_EQ(model->images.size(), 40u);
  CameraCheckOptions options;
  options.check_observations = false;
  options.check_points_behind = false;
  const CameraCheckResult clean = CheckCameras({*model}, options);
  EXPECT_EQ(clean.chains, 1u);
  EXPECT_TRUE(clean.dropped.empty()) << clean.dropped.front().detail;
  std::string a, b;
  for (const auto& [id, image] : model->images) {
    if (image.name.find("frame00016.jpg") != std::string::npos) a = image.name;
    if (image.name.find("frame00018.jpg") != std::string::npos) b = image.name;
  }
  ExpectDisplacedPairFlagged(*model, options, a, b);
}

TEST(CameraChecksOnStoredModels, SharedCorridorReferenceWithTwoDisplacedCameras) {
  // The COLMAP 3.8 reconstruction of all 500 corridor frames, with its 16,685 points: every check
  // at its default threshold.
  EMLOC_REQUIRE_SHARED_DATA(kSharedReference);
  std::string error;
  const auto models =
      ReadColmapModels(testing::SharedDataDir() / kSharedReference / "sparse", &error);
  ASSERT_TRUE(models) << error;
  ASSERT_EQ(models->size(), 1u);
  const CameraCheckResult clean = CheckCameras(*models, {});
  EXPECT_EQ(clean.checked, 500u);
  EXPECT_TRUE(clean.dropped.empty()) << clean.dropped.front().image_name << ": "
                                     << clean.dropped.front().detail;
  // How far the real cameras are from the observation and depth limits.
  size_t fewest = SIZE_MAX;
  double most_behind = 0.0;
  for (const auto& [id, image] : models->front().images) {
    size_t observed = 0, behind = 0;
    for (const ColmapPoint2D& p : image.points2d) {
      if (p.point3d_id == kColmapInvalidPoint3dId) continue;
      ++observed;
      if (!((image.cam_from_world * models->front().points3d.at(p.point3d_id).xyz).z() > 0)) ++behind;
    }
    fewest = std::min(fewest, observed);
    if (observed) most_behind = std::max(most_behind, double(behind) / double(observed));
  }
  std::cout << "shared reference: fewest observations " << fewest << ", largest share behind "
            << most_behind << "\n";
  ExpectDisplacedPairFlagged(models->front(), {}, "frame00056.jpg", "frame00058.jpg");
}

}  // namespace
}  // namespace emloc::mapping
