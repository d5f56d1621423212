#include "emloc/matcher/pose_estimator.h"

#include <random>

#include <Eigen/Dense>

#include <gtest/gtest.h>

#include "tests/testing/test_env.h"

namespace emloc::matcher {
namespace {

struct Scene {
  core::Camera camera;
  core::Rigid3d world_from_camera;
  std::vector<Correspondence> correspondences;
};

// Points 2..8 m in front of a camera, projected with 0.5 px noise; `outlier_fraction` of the image
// points replaced by uniform random pixels.
Scene MakeScene(int num_points, double outlier_fraction, uint32_t seed) {
  std::mt19937 rng(seed);
  Scene s;
  s.camera = core::Camera::Create(1, core::CameraModelId::kSimpleRadial, 500.0, 640, 480);
  s.camera.params[3] = 0.02;  // some radial distortion, undistorted by the estimator
  s.world_from_camera = core::Rigid3d(
      Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d(0.2, 1.0, 0.1).normalized())),
      Eigen::Vector3d(1.0, -0.5, 2.0));
  std::uniform_real_distribution<double> unit(-1.0, 1.0), depth(2.0, 8.0), u01(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.5);
  while (static_cast<int>(s.correspondences.size()) < num_points) {
    const double z = depth(rng);
    const Eigen::Vector3d point_in_camera(unit(rng) * 0.6 * z, unit(rng) * 0.45 * z, z);
    const auto pixel = s.camera.ImgFromCam(point_in_camera);
    if (!pixel || pixel->x() < 0 || pixel->y() < 0 || pixel->x() > 640 || pixel->y() > 480) continue;
    Correspondence c;
    c.point_id = static_cast<uint32_t>(s.correspondences.size());
    c.point_in_world = s.world_from_camera * point_in_camera;
    c.point_in_image = *pixel + Eigen::Vector2d(noise(rng), noise(rng));
    if (u01(rng) < outlier_fraction) c.point_in_image = Eigen::Vector2d(640 * u01(rng), 480 * u01(rng));
    s.correspondences.push_back(c);
  }
  return s;
}

double RotationErrorDeg(const core::Rigid3d& a, const core::Rigid3d& b) {
  return a.rotation.angularDistance(b.rotation) * 180.0 / M_PI;
}

TEST(PoseEstimatorTest, EverySolverRecoversThePoseWithOutliers) {
  const Scene scene = MakeScene(200, 0.4, ::emloc::testing::kRandomSeed);
  for (PnpSolver solver : {PnpSolver::kEpnp, PnpSolver::kAp3p, PnpSolver::kP3p, PnpSolver::kUsac}) {
    PoseEstimatorOptions options;
    options.solver = solver;
    const PoseEstimate pose = EstimatePose(scene.correspondences, scene.camera, options);
    ASSERT_TRUE(pose.success) << PnpSolverName(solver) << ": " << pose.failure;
    EXPECT_LT(RotationErrorDeg(pose.world_from_camera, scene.world_from_camera), 0.3)
        << PnpSolverName(solver);
    EXPECT_LT((pose.world_from_camera.translation - scene.world_from_camera.translation).norm(), 0.05)
        << PnpSolverName(solver);
    // About 60 % are inliers; a few outliers land within the threshold by chance.
    EXPECT_GT(pose.inlier_ratio, 0.5) << PnpSolverName(solver);
    EXPECT_LT(pose.inlier_ratio, 0.75) << PnpSolverName(solver);
    EXPECT_LT(pose.rms_reprojection_error_px, 2.0) << PnpSolverName(solver);
  }
}

TEST(PoseEstimatorTest, CovarianceIsSymmetricPositiveAndShrinksWithMorePoints) {
  PoseEstimatorOptions options;
  const PoseEstimate few = EstimatePose(MakeScene(30, 0.0, 1).correspondences, MakeScene(30, 0.0, 1).camera, options);
  const Scene many_scene = MakeScene(400, 0.0, 2);
  const PoseEstimate many = EstimatePose(many_scene.correspondences, many_scene.camera, options);
  ASSERT_TRUE(few.success && many.success);
  for (const PoseEstimate* p : {&few, &many}) {
    EXPECT_LT((p->covariance - p->covariance.transpose()).norm(), 1e-9 * p->covariance.norm());
    Eigen::SelfAdjointEigenSolver<core::Matrix6d> eig(p->covariance);
    EXPECT_GT(eig.eigenvalues().minCoeff(), 0.0);
  }
  // Position standard deviation (m) at 0.5 px noise: small, and smaller with 13x the points.
  const double sigma_few = std::sqrt(few.covariance.bottomRightCorner<3, 3>().trace());
  const double sigma_many = std::sqrt(many.covariance.bottomRightCorner<3, 3>().trace());
  EXPECT_LT(sigma_many, sigma_few);
  EXPECT_LT(sigma_few, 0.2);
  // The actual error is consistent with the covariance (within a generous 5 sigma).
  const double error = (many.world_from_camera.translation - many_scene.world_from_camera.translation).norm();
  EXPECT_LT(error, 5.0 * sigma_many + 1e-6);
}

TEST(PoseEstimatorTest, TooFewCorrespondencesOrInliersFailWithoutThrowing) {
  const Scene scene = MakeScene(7, 0.0, 3);
  PoseEstimate pose = EstimatePose(scene.correspondences, scene.camera, {});
  EXPECT_FALSE(pose.success);
  EXPECT_NE(pose.failure.find("too few correspondences"), std::string::npos) << pose.failure;
  EXPECT_FALSE(EstimatePose({}, scene.camera, {}).success);

  // Pure noise: RANSAC may find something, but not 8 consistent inliers with a 25 % ratio.
  const Scene noise = MakeScene(100, 1.0, 4);
  PoseEstimatorOptions strict;
  strict.min_inlier_ratio = 0.25;
  pose = EstimatePose(noise.correspondences, noise.camera, strict);
  EXPECT_FALSE(pose.success);
  EXPECT_FALSE(pose.failure.empty());
}

TEST(PoseEstimatorTest, InlierRatioBoundRejectsAPoseThatHasEnoughInliers) {
  const Scene scene = MakeScene(200, 0.4, 5);
  PoseEstimatorOptions options;
  options.min_inlier_ratio = 0.9;
  const PoseEstimate pose = EstimatePose(scene.correspondences, scene.camera, options);
  EXPECT_TRUE(pose.found);
  EXPECT_GE(pose.num_inliers, 8);
  EXPECT_FALSE(pose.success);
  EXPECT_NE(pose.failure.find("inlier ratio"), std::string::npos) << pose.failure;
}

TEST(PoseEstimatorTest, InvalidOptionsAndCameraThrow) {
  const Scene scene = MakeScene(20, 0.0, 6);
  PoseEstimatorOptions options;
  options.min_inliers = 3;
  EXPECT_THROW(EstimatePose(scene.correspondences, scene.camera, options), std::invalid_argument);
  options = {};
  options.confidence = 1.0;
  EXPECT_THROW(EstimatePose(scene.correspondences, scene.camera, options), std::invalid_argument);
  core::Camera broken = scene.camera;
  broken.params.pop_back();
  EXPECT_THROW(EstimatePose(scene.correspondences, broken, {}), std::invalid_argument);
  EXPECT_EQ(PnpSolverFromName("ap3p"), PnpSolver::kAp3p);
  EXPECT_FALSE(PnpSolverFromName("dlt"));
}

}  // namespace
}  // namespace emloc::matcher
