#include "components/core/geometry.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "components/core/time.h"
#include "tests/testing/test_env.h"

namespace emloc::core {
namespace {

Rigid3d RandomRigid(std::mt19937* rng) {
  std::normal_distribution<double> normal(0.0, 1.0);
  const Eigen::Quaterniond q =
      Eigen::Quaterniond(normal(*rng), normal(*rng), normal(*rng), normal(*rng)).normalized();
  return Rigid3d(q, Eigen::Vector3d(normal(*rng), normal(*rng), normal(*rng)));
}

TEST(Rigid3d, IdentityLeavesPointsUnchanged) {
  const Rigid3d identity;
  const Eigen::Vector3d point(1.0, -2.0, 3.0);
  EXPECT_EQ(identity * point, point);
  EXPECT_TRUE(identity.IsValid());
}

TEST(Rigid3d, KnownRotationAndTranslation) {
  // 90 degrees about z, then +1 in x: (1, 0, 0) -> (0, 1, 0) + (1, 0, 0).
  const Rigid3d world_from_camera(
      Eigen::Quaterniond(Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ())),
      Eigen::Vector3d(1.0, 0.0, 0.0));
  const Eigen::Vector3d point_in_world = world_from_camera * Eigen::Vector3d(1.0, 0.0, 0.0);
  EXPECT_NEAR(point_in_world.x(), 1.0, 1e-12);
  EXPECT_NEAR(point_in_world.y(), 1.0, 1e-12);
  EXPECT_NEAR(point_in_world.z(), 0.0, 1e-12);
}

TEST(Rigid3d, InverseAndCompositionAgreeWithMatrices) {
  std::mt19937 rng(testing::kRandomSeed);
  for (int trial = 0; trial < 50; ++trial) {
    const Rigid3d a_from_b = RandomRigid(&rng);
    const Rigid3d b_from_c = RandomRigid(&rng);
    const Eigen::Vector3d point_in_c(0.3, -1.2, 2.5);
    const Rigid3d a_from_c = a_from_b * b_from_c;
    EXPECT_LT((a_from_c * point_in_c - a_from_b * (b_from_c * point_in_c)).norm(), 1e-12);
    EXPECT_LT((a_from_b.Inverse() * (a_from_b * point_in_c) - point_in_c).norm(), 1e-12);
    Eigen::Matrix4d ma = Eigen::Matrix4d::Identity(), mb = Eigen::Matrix4d::Identity();
    ma.topRows<3>() = a_from_b.ToMatrix();
    mb.topRows<3>() = b_from_c.ToMatrix();
    EXPECT_LT(((ma * mb).topRows<3>() - a_from_c.ToMatrix()).norm(), 1e-12);
    EXPECT_TRUE(ApproxEqual(a_from_b * a_from_b.Inverse(), Rigid3d(), 1e-12, 1e-12));
  }
}

TEST(Rigid3d, ValidityChecks) {
  Rigid3d t;
  t.rotation = Eigen::Quaterniond(2.0, 0.0, 0.0, 0.0);
  EXPECT_FALSE(t.IsValid());
  EXPECT_FALSE(IsUnitQuaternion(t.rotation));
  t.rotation = Eigen::Quaterniond::Identity();
  t.translation.x() = std::nan("");
  EXPECT_FALSE(t.AllFinite());
  EXPECT_FALSE(t.IsValid());
  t.translation.x() = 0.0;
  EXPECT_TRUE(t.IsValid());
}

TEST(Sim3d, InverseCompositionAndPose) {
  std::mt19937 rng(testing::kRandomSeed + 1);
  const Rigid3d r = RandomRigid(&rng);
  const Sim3d a_from_b(2.5, r.rotation, r.translation);
  const Eigen::Vector3d point(1.0, 2.0, 3.0);
  EXPECT_LT((a_from_b * point - (2.5 * (r.rotation * point) + r.translation)).norm(), 1e-12);
  EXPECT_LT((a_from_b.Inverse() * (a_from_b * point) - point).norm(), 1e-12);
  const Sim3d twice = a_from_b * a_from_b;
  EXPECT_NEAR(twice.scale, 6.25, 1e-12);
  EXPECT_LT((twice * point - a_from_b * (a_from_b * point)).norm(), 1e-9);
  // A camera centre moves like a point; its orientation turns with the rotation.
  const Rigid3d b_from_camera = RandomRigid(&rng);
  const Rigid3d a_from_camera = a_from_b.TransformPose(b_from_camera);
  EXPECT_LT((a_from_camera.translation - a_from_b * b_from_camera.translation).norm(), 1e-12);
  EXPECT_LT(a_from_camera.rotation.angularDistance(r.rotation * b_from_camera.rotation), 1e-12);
  EXPECT_TRUE(a_from_b.IsValid());
  EXPECT_FALSE(Sim3d(-1.0, r.rotation, r.translation).IsValid());
  Eigen::Matrix3d expected = 2.5 * r.rotation.toRotationMatrix();
  EXPECT_LT((a_from_b.ToMatrix().leftCols<3>() - expected).norm(), 1e-12);
}

TEST(Timestamp, SecNanosecRoundTrip) {
  const Timestamp t = Timestamp::FromSecNanosec(1765584000, 123456789);
  EXPECT_EQ(t.nanoseconds(), 1765584000123456789LL);
  EXPECT_EQ(t.Seconds(), 1765584000);
  EXPECT_EQ(t.Nanosec(), 123456789u);
  const RosTime ros = t.ToRosTime();
  EXPECT_EQ(ros.sec, 1765584000);
  EXPECT_EQ(ros.nanosec, 123456789u);
  EXPECT_EQ(Timestamp::FromRosTime(ros), t);
  EXPECT_NEAR(t.ToSeconds(), 1765584000.123456789, 1e-6);
  EXPECT_EQ(Timestamp::FromSeconds(1.5).nanoseconds(), 1500000000LL);
}

TEST(Timestamp, NegativeTimesKeepNanosecPositive) {
  // -0.25 s is sec = -1, nanosec = 0.75e9, as in builtin_interfaces/Time.
  const Timestamp t(-250000000);
  EXPECT_EQ(t.Seconds(), -1);
  EXPECT_EQ(t.Nanosec(), 750000000u);
  EXPECT_EQ(Timestamp::FromSecNanosec(-1, 750000000), t);
  EXPECT_EQ(Timestamp(-1000000000).Seconds(), -1);
  EXPECT_EQ(Timestamp(-1000000000).Nanosec(), 0u);
}

TEST(Timestamp, RejectsOutOfRange) {
  EXPECT_THROW(Timestamp::FromSecNanosec(0, 1000000000u), std::invalid_argument);
  EXPECT_THROW(Timestamp::FromSeconds(std::nan("")), std::invalid_argument);
  EXPECT_THROW(Timestamp(int64_t{5000000000} * kNanosecondsPerSecond).ToRosTime(),
               std::invalid_argument);
  EXPECT_LT(Timestamp(1), Timestamp(2));
  EXPECT_EQ(Timestamp(7) - Timestamp(2), 5);
}

TEST(AlignCameraPosesTest, RecoversASimilarityFromCameraPoses) {
  const Sim3d target_from_source(2.5, Eigen::Quaterniond(Eigen::AngleAxisd(0.8, Eigen::Vector3d(1, -2, 0.5).normalized())),
                                 Eigen::Vector3d(3, -1, 4));
  std::vector<Rigid3d> source, target;
  for (int i = 0; i < 6; ++i) {
    // A straight walk with a slight wobble: the case where centres alone leave the roll open.
    const Rigid3d pose(Eigen::Quaterniond(Eigen::AngleAxisd(0.05 * i, Eigen::Vector3d::UnitY())),
                       Eigen::Vector3d(0.0, 0.0, static_cast<double>(i)));
    source.push_back(pose);
    target.push_back(target_from_source.TransformPose(pose));
  }
  const auto fit = AlignCameraPoses(source, target);
  ASSERT_TRUE(fit.has_value());
  EXPECT_NEAR(fit->scale, 2.5, 1e-9);
  EXPECT_NEAR(fit->rotation.angularDistance(target_from_source.rotation), 0.0, 1e-9);
  EXPECT_LT((fit->translation - target_from_source.translation).norm(), 1e-9);
  EXPECT_FALSE(AlignCameraPoses({source[0], source[1]}, {target[0], target[1]}).has_value());
  // All centres on one spot: no scale.
  std::vector<Rigid3d> spot(3, Rigid3d());
  EXPECT_FALSE(AlignCameraPoses(spot, spot).has_value());
}

// The case that made every query "wrong": a 100-camera walk whose cameras 56 and 58 SfM put far
// away. The plain fit is dragged off; the robust one finds the 98 and reports the two.
TEST(AlignCameraPosesRobustTest, TwoMisregisteredCamerasDoNotMoveTheFrame) {
  const Sim3d target_from_source(0.3, Eigen::Quaterniond(Eigen::AngleAxisd(1.1, Eigen::Vector3d(0.2, 1, -0.4).normalized())),
                                 Eigen::Vector3d(-2, 5, 1));
  std::vector<Rigid3d> source, target;
  for (int i = 0; i < 100; ++i) {
    const Rigid3d pose(Eigen::Quaterniond(Eigen::AngleAxisd(0.02 * i, Eigen::Vector3d::UnitY())),
                       Eigen::Vector3d(0.01 * std::sin(0.3 * i), 0.0, 0.064 * i));
    source.push_back(pose);
    Rigid3d t = target_from_source.TransformPose(pose);
    if (i == 56 || i == 58) t.translation += Eigen::Vector3d(0.0, 0.0, 1.7);  // ~90 % of the extent
    target.push_back(t);
  }
  const auto plain = AlignCameraPoses(source, target);
  ASSERT_TRUE(plain);
  double plain_worst = 0.0;
  for (int i = 0; i < 100; ++i) {
    if (i == 56 || i == 58) continue;
    plain_worst = std::max(plain_worst, (plain->TransformPose(source[i]).translation - target[i].translation).norm());
  }
  const auto robust = AlignCameraPosesRobust(source, target);
  ASSERT_TRUE(robust);
  EXPECT_EQ(robust->num_inliers, 98u);
  EXPECT_FALSE(robust->inliers[56]);
  EXPECT_FALSE(robust->inliers[58]);
  EXPECT_TRUE(robust->inliers[57]);
  EXPECT_LT(robust->rms_inlier_error, 1e-9);
  EXPECT_NEAR(robust->target_from_source.scale, 0.3, 1e-9);
  EXPECT_LT((robust->target_from_source.translation - target_from_source.translation).norm(), 1e-9);
  // The plain fit moves good cameras past the 1 %-of-extent correctness bound (what "correct
  // rate 0.00" came from); the bound is 2 % of the extent.
  EXPECT_GT(plain_worst, 0.5 * robust->inlier_bound);
  // No outliers: the robust fit is the plain one.
  const std::vector<Rigid3d> clean(target.begin(), target.begin() + 50);
  const std::vector<Rigid3d> clean_source(source.begin(), source.begin() + 50);
  const auto all = AlignCameraPosesRobust(clean_source, clean);
  ASSERT_TRUE(all);
  EXPECT_EQ(all->num_inliers, 50u);
  const auto plain_clean = AlignCameraPoses(clean_source, clean);
  EXPECT_NEAR(all->target_from_source.scale, plain_clean->scale, 1e-12);
  EXPECT_FALSE(AlignCameraPosesRobust({source[0], source[1]}, {target[0], target[1]}).has_value());
}

}  // namespace
}  // namespace emloc::core
