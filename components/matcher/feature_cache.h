#pragma once

// Query features extracted ahead of a run, keyed by the compressed image bytes they came from, so
// that a device replaying them sends the features without extracting (scripts/load_test.sh
// --features: the devices run on the same machine as the server, and their extraction must not eat
// the server's cores). The features are exactly what ExtractFeatures gives for that image with the
// options stored in the file; a device given an image the cache does not hold extracts it itself.
//
// File (little-endian):
//   "EMFEAT01" | u32 max_num_features | u32 max_image_size | f64 contrast_threshold |
//   f64 edge_threshold | u32 entry count |
//   per entry: u64 key (FNV-1a 64 of the image bytes) | u32 image width | u32 image height |
//              u32 n | n x (f32 x, f32 y) | n x 128 u8 descriptors |
//   u32 CRC-32 (zlib) of everything before it.
// Reading checks every count against the bytes left, the CRC, the options (FeatureExtractorOptions::
// Check), n <= max_num_features, image sizes > 0 and every keypoint finite and inside its image; the
// first problem is a one-line error. Written atomically (core::WriteFileAtomically).

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <unordered_map>
#include <vector>

#include "emloc/matcher/features.h"

namespace emloc::matcher {

class FeatureCache {
 public:
  explicit FeatureCache(const FeatureExtractorOptions& options = {}) : options_(options) {}

  static std::optional<FeatureCache> Read(const std::filesystem::path& path, std::string* error);
  static std::optional<FeatureCache> Parse(const std::string& bytes, std::string* error);
  bool Write(const std::filesystem::path& path, std::string* error) const;
  std::string Serialize() const;

  // FNV-1a 64 of the compressed image bytes.
  static uint64_t Key(const uint8_t* data, size_t size);

  // Stores the features of the image `image_bytes` (replacing any before).
  void Add(const std::vector<uint8_t>& image_bytes, QueryFeatures features);
  // The features of exactly these bytes, or nullptr.
  const QueryFeatures* Find(const std::vector<uint8_t>& image_bytes) const;

  const FeatureExtractorOptions& options() const { return options_; }
  size_t size() const { return entries_.size(); }

 private:
  FeatureExtractorOptions options_;
  std::unordered_map<uint64_t, QueryFeatures> entries_;
};

}  // namespace emloc::matcher
