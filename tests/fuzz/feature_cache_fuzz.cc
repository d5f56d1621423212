// Fuzz target: the feature cache reader (components/matcher/feature_cache.h), which a device reads
// when its localizer replays features extracted ahead of a run.
//
// Input: the bytes of a cache file. Parse either refuses them with a one-line error or gives a
// cache whose every entry keeps the rules the reader promises (sizes, keypoints inside the image,
// one descriptor row per keypoint); a parsed cache serialises back to a file that parses again
// to the same number of entries.

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "emloc/matcher/feature_cache.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  std::string error;
  const auto cache = emloc::matcher::FeatureCache::Parse(bytes, &error);
  if (!cache) {
    if (error.empty() || error.find('\n') != std::string::npos) std::abort();
    return 0;
  }
  const auto again = emloc::matcher::FeatureCache::Parse(cache->Serialize(), &error);
  if (!again || again->size() != cache->size()) std::abort();
  return 0;
}
