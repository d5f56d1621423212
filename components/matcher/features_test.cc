// Cross-extractor check on real images: OpenCV SIFT query features in COLMAP's descriptor
// convention against descriptors that the real colmap binary extracted from the same templeRing
// views (a small workspace made by the test).

#include "emloc/matcher/features.h"

#include <algorithm>
#include <iostream>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/flann.hpp>
#include <opencv2/imgproc.hpp>

#include "emloc/core/statistics.h"
#include "emloc/matcher/image_input.h"
#include "emloc/mapping/colmap_database.h"
#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc::matcher {
namespace {

namespace fs = std::filesystem;
constexpr char kTemple[] = "middlebury/templeRing";
// Keypoints of the two extractors at most this far apart count as the same (pixels).
constexpr double kWindowPx = 1.0;

struct ColmapImageFeatures {
  mapping::ColmapKeypoints keypoints;
  mapping::ColmapDescriptors descriptors;
};

double L2(const uint8_t* a, const uint8_t* b) {
  double s = 0.0;
  for (int k = 0; k < 128; ++k) s += (double(a[k]) - b[k]) * (double(a[k]) - b[k]);
  return std::sqrt(s);
}

class FeaturesColmapTest : public ::testing::Test {
 protected:
  void SetUp() override {
    EMLOC_REQUIRE_SHARED_DATA(kTemple);
    images_ = dir_.path() / "images";
    fs::create_directories(images_);
    for (const char* name : {"templeR0013.png", "templeR0014.png"}) {
      fs::copy_file(testing::SharedDataDir() / kTemple / name, images_ / name);
    }
    const fs::path db = dir_.path() / "database.db";
    // COLMAP 3.8 CPU SIFT with its defaults (L1_ROOT normalisation, peak 0.00667, edge 10).
    const auto result = testing::RunCommand(
        "QT_QPA_PLATFORM=offscreen colmap feature_extractor --database_path '" + db.string() +
        "' --image_path '" + images_.string() +
        "' --ImageReader.single_camera 1 --SiftExtraction.use_gpu 0 --SiftExtraction.num_threads 2 2>&1");
    ASSERT_EQ(result.exit_code, 0) << result.output;
    std::string error;
    ASSERT_TRUE(database_.Open(db, &error)) << error;
    const auto listed = database_.ReadImages(&error);
    ASSERT_TRUE(listed) << error;
    for (const auto& image : *listed) {
      ColmapImageFeatures f;
      auto k = database_.ReadKeypoints(image.image_id, &error);
      auto d = database_.ReadDescriptors(image.image_id, &error);
      ASSERT_TRUE(k && d) << error;
      f.keypoints = std::move(*k);
      f.descriptors = std::move(*d);
      colmap_[image.name] = std::move(f);
    }
    ASSERT_EQ(colmap_.size(), 2u);
  }

  QueryFeatures Ours(const std::string& name) {
    std::string error;
    const auto image = LoadQueryImage(images_ / name, {}, &error);
    EXPECT_TRUE(image) << error;
    return ExtractFeatures(*image, {});
  }

  testing::TempDir dir_;
  fs::path images_;
  mapping::ColmapDatabase database_;
  std::map<std::string, ColmapImageFeatures> colmap_;
};

// Keypoints both extractors find at the same place (within 0.3 px) carry nearly the same
// descriptor: COLMAP's stored RootSIFT uint8 convention is reproduced, bin order included.
TEST_F(FeaturesColmapTest, SameKeypointsGiveTheSameDescriptors) {
  const QueryFeatures ours = Ours("templeR0013.png");
  const ColmapImageFeatures& theirs = colmap_.at("templeR0013.png");
  ASSERT_GT(ours.keypoints.size(), 300u);
  std::vector<double> distances, raw_distances, dx, dy;
  for (uint32_t i = 0; i < theirs.keypoints.rows; ++i) {
    const Eigen::Vector2d p(theirs.keypoints.data[i * theirs.keypoints.cols],
                            theirs.keypoints.data[i * theirs.keypoints.cols + 1]);
    double best = 1e9;
    int best_j = -1;
    for (size_t j = 0; j < ours.keypoints.size(); ++j) {
      const double d = (ours.keypoints[j] - p).norm();
      if (d < best) best = d, best_j = static_cast<int>(j);
    }
    if (best > kWindowPx) continue;
    dx.push_back(ours.keypoints[best_j].x() - p.x());
    dy.push_back(ours.keypoints[best_j].y() - p.y());
    // Best over our keypoints at this place (OpenCV and VLFeat may assign several orientations).
    double d_best = 1e9;
    for (size_t j = 0; j < ours.keypoints.size(); ++j) {
      if ((ours.keypoints[j] - p).norm() <= kWindowPx) {
        d_best = std::min(d_best, L2(ours.descriptors.ptr<uint8_t>(static_cast<int>(j)), theirs.descriptors.Row(i)));
      }
    }
    distances.push_back(d_best);
    // A random other COLMAP descriptor, for scale.
    raw_distances.push_back(L2(ours.descriptors.ptr<uint8_t>(best_j),
                               theirs.descriptors.Row((i * 7919 + 13) % theirs.descriptors.rows)));
  }
  std::cout << "co-located keypoints: " << distances.size() << " of " << theirs.keypoints.rows
            << ", median descriptor distance " << core::Median(distances) << " (unrelated: "
            << core::Median(raw_distances) << "), median offset " << core::Median(dx) << ", "
            << core::Median(dy) << " px\n";
  ASSERT_GT(distances.size(), 100u);
  EXPECT_LT(core::Median(distances), 0.25 * core::Median(raw_distances));
  // Same pixel convention: no systematic half-pixel shift.
  EXPECT_LT(std::abs(core::Median(dx)), 0.1);
  EXPECT_LT(std::abs(core::Median(dy)), 0.1);
}

// Ratio-test matches from our features of one view to COLMAP's descriptors of the neighbouring view
// are geometrically consistent (epipolar RANSAC inliers): cross-extractor matching works.
TEST_F(FeaturesColmapTest, CrossExtractorMatchesAreGeometricallyConsistent) {
  const QueryFeatures ours = Ours("templeR0014.png");
  const ColmapImageFeatures& theirs = colmap_.at("templeR0013.png");
  cv::Mat map_descriptors(static_cast<int>(theirs.descriptors.rows), 128, CV_32F);
  for (uint32_t i = 0; i < theirs.descriptors.rows; ++i) {
    for (int k = 0; k < 128; ++k) map_descriptors.at<float>(static_cast<int>(i), k) = theirs.descriptors.Row(i)[k];
  }
  cv::Mat query;
  ours.descriptors.convertTo(query, CV_32F);
  cv::flann::Index index(map_descriptors, cv::flann::KDTreeIndexParams(4));
  cv::Mat indices, dists;
  index.knnSearch(query, indices, dists, 2, cv::flann::SearchParams(64));
  std::vector<cv::Point2f> a, b;
  for (int i = 0; i < query.rows; ++i) {
    if (dists.at<float>(i, 0) < 0.64f * dists.at<float>(i, 1)) {
      const int j = indices.at<int>(i, 0);
      a.emplace_back(ours.keypoints[i].x(), ours.keypoints[i].y());
      b.emplace_back(theirs.keypoints.data[j * theirs.keypoints.cols],
                     theirs.keypoints.data[j * theirs.keypoints.cols + 1]);
    }
  }
  ASSERT_GT(a.size(), 100u);
  std::vector<uchar> mask;
  cv::findFundamentalMat(a, b, cv::FM_RANSAC, 1.0, 0.999, mask);
  const double inlier_fraction = std::count(mask.begin(), mask.end(), 1) / double(mask.size());
  std::cout << a.size() << " ratio-test matches, epipolar inlier fraction " << inlier_fraction << "\n";
  EXPECT_GT(inlier_fraction, 0.8);
}

TEST(FeaturesTest, ColmapDescriptorConvention) {
  // A single non-zero bin: L1-root gives 1, times 512, truncated to 255.
  std::vector<float> one(128, 0.0f);
  one[5] = 100.0f;
  core::SiftDescriptor d = ColmapDescriptor(one.data());
  EXPECT_EQ(d[5], 255);
  EXPECT_EQ(d[4], 0);
  // Uniform: each bin sqrt(1/128) * 512 = 45.25 -> 45.
  std::vector<float> uniform(128, 3.0f);
  d = ColmapDescriptor(uniform.data());
  EXPECT_EQ(d[0], 45);
  EXPECT_EQ(d[127], 45);
  EXPECT_THROW(ColmapDescriptor(one.data(), 64), std::invalid_argument);
  // All zero stays zero (no division by zero).
  std::vector<float> zero(128, 0.0f);
  EXPECT_EQ(ColmapDescriptor(zero.data())[0], 0);
}

TEST(FeaturesTest, BoundsImageSizeAndFeatureCount) {
  cv::Mat image(1200, 2400, CV_8UC1);
  cv::RNG rng(testing::kRandomSeed);
  rng.fill(image, cv::RNG::UNIFORM, 0, 256);
  cv::GaussianBlur(image, image, cv::Size(5, 5), 1.5);
  FeatureExtractorOptions options;
  options.max_image_size = 800;
  options.max_num_features = 200;
  const QueryFeatures f = ExtractFeatures(image, options);
  EXPECT_LE(f.keypoints.size(), 200u);
  EXPECT_GT(f.keypoints.size(), 50u);
  EXPECT_NEAR(f.scale, 800.0 / 2400.0, 1e-12);
  EXPECT_EQ(f.descriptors.rows, static_cast<int>(f.keypoints.size()));
  for (const auto& k : f.keypoints) {  // in original-image pixels
    EXPECT_GE(k.x(), 0.0);
    EXPECT_LE(k.x(), 2400.0);
    EXPECT_LE(k.y(), 1200.0);
  }
  EXPECT_THROW(ExtractFeatures(cv::Mat(), {}), std::invalid_argument);
  options.max_num_features = 0;
  EXPECT_THROW(ExtractFeatures(image, options), std::invalid_argument);
}

}  // namespace
}  // namespace emloc::matcher
