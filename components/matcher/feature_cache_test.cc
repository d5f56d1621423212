// FeatureCache: features of the bundled corridor frames round-trip through the file exactly; a
// lookup needs the very same image bytes; corrupt, truncated, foreign and missing files are refused
// with one line, never crash.

#include "emloc/matcher/feature_cache.h"

#include <fstream>

#include <gtest/gtest.h>

#include "emloc/matcher/image_input.h"
#include "tests/testing/test_env.h"

namespace emloc::matcher {
namespace {

namespace fs = std::filesystem;

std::vector<uint8_t> Bytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return std::vector<uint8_t>(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

QueryFeatures Extract(const std::vector<uint8_t>& bytes, const FeatureExtractorOptions& options) {
  std::string error;
  const auto gray = DecodeQueryImage(bytes, {}, &error);
  EXPECT_TRUE(gray) << error;
  return gray ? ExtractFeatures(*gray, options) : QueryFeatures{};
}

class FeatureCacheTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const fs::path sample = testing::SourceDir() / "data/sample/corridor_floor1";
    options_.max_num_features = 300;
    for (const char* name : {"frame00001.jpg", "frame00003.jpg"}) {
      images_.push_back(Bytes(sample / name));
      ASSERT_FALSE(images_.back().empty()) << name;
      cache_.Add(images_.back(), Extract(images_.back(), options_));
    }
  }
  FeatureExtractorOptions options_;
  FeatureCache cache_{options_};
  std::vector<std::vector<uint8_t>> images_;
  testing::TempDir dir_;
};

TEST_F(FeatureCacheTest, RoundTripsExactlyAndFindsByImageBytes) {
  FeatureCache cache(options_);
  for (const auto& image : images_) cache.Add(image, Extract(image, options_));
  const fs::path path = dir_.path() / "features.emfeat";
  std::string error;
  ASSERT_TRUE(cache.Write(path, &error)) << error;
  const auto read = FeatureCache::Read(path, &error);
  ASSERT_TRUE(read) << error;
  EXPECT_EQ(read->size(), 2u);
  EXPECT_EQ(read->options().max_num_features, 300);
  EXPECT_EQ(read->options().contrast_threshold, options_.contrast_threshold);
  for (const auto& image : images_) {
    const QueryFeatures* stored = cache.Find(image);
    const QueryFeatures* got = read->Find(image);
    ASSERT_TRUE(stored && got);
    ASSERT_EQ(got->keypoints.size(), stored->keypoints.size());
    EXPECT_GT(got->keypoints.size(), 100u);
    EXPECT_EQ(got->image_width, 960);
    EXPECT_EQ(got->image_height, 540);
    for (size_t i = 0; i < got->keypoints.size(); ++i) {
      // Stored as float: within float rounding of the extractor's doubles.
      EXPECT_NEAR(got->keypoints[i].x(), stored->keypoints[i].x(), 1e-4);
      EXPECT_NEAR(got->keypoints[i].y(), stored->keypoints[i].y(), 1e-4);
    }
    EXPECT_EQ(cv::norm(got->descriptors, stored->descriptors, cv::NORM_L1), 0.0);
  }
  // Other bytes (one byte changed) are not the same image.
  std::vector<uint8_t> changed = images_[0];
  changed[changed.size() / 2] ^= 1;
  EXPECT_EQ(read->Find(changed), nullptr);
}

TEST_F(FeatureCacheTest, BadFilesAreRefusedInOneLine) {
  const std::string good = cache_.Serialize();
  std::string error;
  ASSERT_TRUE(FeatureCache::Parse(good, &error)) << error;
  auto refused = [&](const std::string& bytes) {
    error.clear();
    const bool ok = FeatureCache::Parse(bytes, &error).has_value();
    EXPECT_FALSE(ok);
    EXPECT_FALSE(error.empty());
    EXPECT_EQ(error.find('\n'), std::string::npos) << error;
    return error;
  };
  EXPECT_EQ(refused(""), "not a feature cache (no EMFEAT01 header)");
  EXPECT_EQ(refused("EMMAP\n" + good.substr(6)), "not a feature cache (no EMFEAT01 header)");
  EXPECT_EQ(refused(good.substr(0, good.size() / 2)), "CRC mismatch (corrupt or truncated feature cache)");
  std::string flipped = good;
  flipped[flipped.size() / 3] ^= 0x40;
  EXPECT_EQ(refused(flipped), "CRC mismatch (corrupt or truncated feature cache)");
  // Every truncation is refused (CRC or structure), none crashes.
  for (size_t n = 0; n < good.size(); n += 997) refused(good.substr(0, n));
  // Missing file: named.
  const auto missing = FeatureCache::Read(dir_.path() / "absent.emfeat", &error);
  EXPECT_FALSE(missing);
  EXPECT_NE(error.find("absent.emfeat: cannot read"), std::string::npos) << error;
}

}  // namespace
}  // namespace emloc::matcher
