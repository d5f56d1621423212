#include "emloc/matcher/features.h"

#include <algorithm>
#include <cmath>
#include <mutex>
#include <stdexcept>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

namespace emloc::matcher {

namespace {

// OpenCV SIFT keypoint coordinate -> COLMAP convention, in pixels of the extraction image.
constexpr double kOpenCvToColmapPx = 0.25;

// OpenCV's SIFT allocates its whole scale space on every call: the 2x upsampled first octave and
// all later ones, 6 Gaussian and 5 difference images each, in floats, about 240 bytes per pixel of
// the extraction image (124 MB for 960 x 540), and frees it on return. glibc hands freed memory at
// the top of the heap back to the kernel once it exceeds M_TRIM_THRESHOLD (by default twice the
// dynamic mmap threshold, at most 64 MB), so every extraction page-faults its 124 MB in again, and
// the pages are zeroed by the kernel. Measured with `emloc_eval visual` on the corridor: extraction
// p50 252 ms with glibc's defaults, 58 ms with this (the same features, the same results). So the
// first extraction of a size raises the trim threshold to twice its working set and fixes the
// mmap threshold at glibc's largest (32 MB, which also stops glibc from moving it); the process
// keeps that much freed memory mapped for the next extraction. Other allocators ignore this.
constexpr double kSiftBytesPerPixel = 240.0;

void RetainExtractionMemory(const cv::Size& extraction_size) {
#if defined(__GLIBC__)
  static std::mutex mutex;
  static double retained_bytes = 0.0;
  const double wanted = std::max(64.0 * (1 << 20), 2.0 * kSiftBytesPerPixel * extraction_size.area());
  std::lock_guard<std::mutex> lock(mutex);
  if (wanted <= retained_bytes) return;
  // mallopt wants an int; beyond 1 GiB nothing is gained for any image this extractor accepts.
  const int trim = static_cast<int>(std::min(wanted, 1024.0 * (1 << 20)));
  mallopt(M_MMAP_THRESHOLD, 32 << 20);
  mallopt(M_TRIM_THRESHOLD, trim);
  // The arenas of other threads (the pose_matcher's workers) are 64 MB heaps that glibc deletes
  // once empty and shrinks with MADV_DONTNEED, checking M_TOP_PAD rather than the trim threshold:
  // a pad above the heap size keeps them (measured: 5,000-8,000 faults per extraction on a worker
  // thread without it, see features_test).
  mallopt(M_TOP_PAD, trim);
  retained_bytes = wanted;
#else
  (void)extraction_size;
#endif
}

}  // namespace

bool FeatureExtractorOptions::Check(std::string* error) const {
  auto fail = [&](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  if (max_image_size < 32) return fail("max_image_size must be >= 32");
  if (max_num_features < 1) return fail("max_num_features must be >= 1");
  if (!(contrast_threshold > 0.0)) return fail("contrast_threshold must be > 0");
  if (!(edge_threshold > 0.0)) return fail("edge_threshold must be > 0");
  return true;
}

core::SiftDescriptor ColmapDescriptor(const float* d, size_t size) {
  if (size != core::kSiftDescriptorSize) {
    throw std::invalid_argument("ColmapDescriptor: descriptor size " + std::to_string(size) +
                                " != 128");
  }
  double l1 = 0.0;
  for (size_t i = 0; i < size; ++i) l1 += std::abs(d[i]);
  core::SiftDescriptor out{};
  if (l1 <= 0.0) return out;
  for (size_t i = 0; i < size; ++i) {
    // L1-root, then COLMAP's FeatureDescriptorsToUnsignedByte: round(512 x), clamp to 255.
    const double root = std::sqrt(std::abs(d[i]) / l1);
    out[i] = static_cast<uint8_t>(std::min(255.0, std::round(512.0 * root)));
  }
  return out;
}

QueryFeatures ExtractFeatures(const cv::Mat& gray, const FeatureExtractorOptions& options) {
  std::string why;
  if (!options.Check(&why)) throw std::invalid_argument("FeatureExtractorOptions: " + why);
  if (gray.empty() || gray.type() != CV_8UC1) {
    throw std::invalid_argument("ExtractFeatures: needs a non-empty 8-bit single-channel image");
  }
  QueryFeatures features;
  features.image_width = gray.cols;
  features.image_height = gray.rows;
  cv::Mat image = gray;
  const int longer = std::max(gray.cols, gray.rows);
  if (longer > options.max_image_size) {
    features.scale = static_cast<double>(options.max_image_size) / longer;
    cv::resize(gray, image, cv::Size(), features.scale, features.scale, cv::INTER_AREA);
  }
  RetainExtractionMemory(image.size());
  cv::Ptr<cv::SIFT> sift = cv::SIFT::create(options.max_num_features, 3, options.contrast_threshold,
                                            options.edge_threshold, 1.6);
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;
  sift->detectAndCompute(image, cv::noArray(), keypoints, descriptors);
  // OpenCV may return a few more than nfeatures (ties in response); keep the bound strict.
  if (static_cast<int>(keypoints.size()) > options.max_num_features) {
    keypoints.resize(options.max_num_features);
    descriptors = descriptors.rowRange(0, options.max_num_features).clone();
  }
  features.keypoints.reserve(keypoints.size());
  features.descriptors.create(static_cast<int>(keypoints.size()), 128, CV_8U);
  for (size_t i = 0; i < keypoints.size(); ++i) {
    // OpenCV puts the top-left pixel centre at (0, 0), COLMAP at (0.5, 0.5); OpenCV's SIFT also
    // maps keypoints from its 2x upsampled first octave back by halving, which shifts them by
    // +0.25 px. Measured against COLMAP's keypoints of the same image (features_test): +0.25.
    features.keypoints.emplace_back((keypoints[i].pt.x + kOpenCvToColmapPx) / features.scale,
                                    (keypoints[i].pt.y + kOpenCvToColmapPx) / features.scale);
    const core::SiftDescriptor d = ColmapDescriptor(descriptors.ptr<float>(static_cast<int>(i)));
    std::copy(d.begin(), d.end(), features.descriptors.ptr<uint8_t>(static_cast<int>(i)));
  }
  return features;
}

}  // namespace emloc::matcher
