#pragma once

// Query features: OpenCV SIFT on a bounded image with a bounded feature count, with descriptors
// converted to COLMAP's stored convention so they can be matched against map descriptors that
// COLMAP extracted (the track medoids in core::Point::descriptor).
//
// COLMAP 3.8 CPU SIFT (VLFeat) stores, per keypoint, the L2-normalised, 0.2-clipped, renormalised
// SIFT vector, L1-normalised and square-rooted (RootSIFT, "L1_ROOT", COLMAP's default), times 512,
// rounded and truncated to [0, 255]. OpenCV's SIFT returns the same histogram (in Lowe's bin
// order, which COLMAP also converts VLFeat's to) scaled to [0, 255] units; ColmapDescriptor applies
// the L1-root and the 512 scaling. features_test checks this against COLMAP's own descriptors of
// the same image.
//
// Keypoint coordinates are in pixels of the original image in COLMAP's convention (the centre of
// the top-left pixel is (0.5, 0.5)), so they project with core::Camera directly. Measured on
// templeRing (features_test): co-located keypoints of the two extractors agree to < 0.01 px median
// and their descriptors are 45 apart (L2, uint8 units) against 440 for unrelated ones.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "emloc/core/map.h"

namespace emloc::matcher {

struct FeatureExtractorOptions {
  // The longer image side is scaled down to at most this many pixels before extraction.
  int max_image_size = 1600;
  // At most this many features (the strongest by response).
  int max_num_features = 4096;
  // OpenCV SIFT contrast threshold; 0.04 equals COLMAP's peak_threshold 0.00667 (OpenCV divides
  // by the 3 octave layers and halves it), 0.012 equals COLMAP's 0.002.
  double contrast_threshold = 0.04;
  // OpenCV SIFT edge threshold (COLMAP's edge_threshold, same meaning).
  double edge_threshold = 10.0;

  bool Check(std::string* error) const;
};

struct QueryFeatures {
  // Keypoint positions, original image pixels, COLMAP convention.
  std::vector<Eigen::Vector2d> keypoints;
  // keypoints.size() x 128, CV_8U, COLMAP's descriptor convention.
  cv::Mat descriptors;
  int image_width = 0;   // original image size (pixels)
  int image_height = 0;
  double scale = 1.0;    // extraction image size / original size
};

// SIFT on an 8-bit grey image. Throws std::invalid_argument for an empty or non-8-bit image or
// invalid options.
QueryFeatures ExtractFeatures(const cv::Mat& gray, const FeatureExtractorOptions& options);

// One OpenCV SIFT descriptor (128 floats, as cv::SIFT computes them) in COLMAP's uint8 RootSIFT
// convention. Throws std::invalid_argument when the size is not 128.
core::SiftDescriptor ColmapDescriptor(const float* opencv_descriptor, size_t size = 128);

}  // namespace emloc::matcher
