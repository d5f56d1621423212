#include "emloc/matcher/feature_cache.h"

#include <cmath>
#include <cstring>
#include <fstream>
#include <iterator>
#include <system_error>

#include "emloc/core/file_util.h"
#include "emloc/core/hash.h"
#include "emloc/core/map_format.h"

namespace emloc::matcher {

namespace {

constexpr char kMagic[] = "EMFEAT01";
constexpr size_t kMagicSize = 8;
// Larger files are refused before they are read (a cache of 500 images at 4096 features is
// about 280 MB).
constexpr uintmax_t kMaxFileBytes = uintmax_t{4} << 30;

template <typename T>
void Append(T value, std::string* out) {
  char bytes[sizeof(T)];
  std::memcpy(bytes, &value, sizeof(T));
  out->append(bytes, sizeof(T));
}

// Bounds-checked little-endian reads over the file's bytes.
class Cursor {
 public:
  Cursor(const std::string& bytes, size_t end) : bytes_(bytes), end_(end) {}
  template <typename T>
  bool Get(T* value) {
    if (end_ - pos_ < sizeof(T)) return false;
    std::memcpy(value, bytes_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return true;
  }
  bool Skip(size_t n) {
    if (end_ - pos_ < n) return false;
    pos_ += n;
    return true;
  }
  const char* Here() const { return bytes_.data() + pos_; }
  size_t left() const { return end_ - pos_; }

 private:
  const std::string& bytes_;
  size_t end_, pos_ = 0;
};

bool Fail(std::string* error, const std::string& what) {
  if (error) *error = what;
  return false;
}

}  // namespace

uint64_t FeatureCache::Key(const uint8_t* data, size_t size) { return core::Fnv1a64(data, size); }

void FeatureCache::Add(const std::vector<uint8_t>& image_bytes, QueryFeatures features) {
  entries_[Key(image_bytes.data(), image_bytes.size())] = std::move(features);
}

const QueryFeatures* FeatureCache::Find(const std::vector<uint8_t>& image_bytes) const {
  const auto it = entries_.find(Key(image_bytes.data(), image_bytes.size()));
  return it == entries_.end() ? nullptr : &it->second;
}

std::string FeatureCache::Serialize() const {
  std::string out(kMagic, kMagicSize);
  Append<uint32_t>(static_cast<uint32_t>(options_.max_num_features), &out);
  Append<uint32_t>(static_cast<uint32_t>(options_.max_image_size), &out);
  Append<double>(options_.contrast_threshold, &out);
  Append<double>(options_.edge_threshold, &out);
  Append<uint32_t>(static_cast<uint32_t>(entries_.size()), &out);
  for (const auto& [key, f] : entries_) {
    Append<uint64_t>(key, &out);
    Append<uint32_t>(static_cast<uint32_t>(f.image_width), &out);
    Append<uint32_t>(static_cast<uint32_t>(f.image_height), &out);
    Append<uint32_t>(static_cast<uint32_t>(f.keypoints.size()), &out);
    for (const Eigen::Vector2d& k : f.keypoints) {
      Append<float>(static_cast<float>(k.x()), &out);
      Append<float>(static_cast<float>(k.y()), &out);
    }
    out.append(reinterpret_cast<const char*>(f.descriptors.data), f.descriptors.total());
  }
  Append<uint32_t>(core::Crc32(out.data(), out.size()), &out);
  return out;
}

bool FeatureCache::Write(const std::filesystem::path& path, std::string* error) const {
  return core::WriteFileAtomically(path, Serialize(), error);
}

std::optional<FeatureCache> FeatureCache::Read(const std::filesystem::path& path, std::string* error) {
  std::error_code ec;
  const uintmax_t size = std::filesystem::file_size(path, ec);
  if (ec) {
    Fail(error, path.string() + ": cannot read (" + ec.message() + ")");
    return std::nullopt;
  }
  if (size > kMaxFileBytes) {
    Fail(error, path.string() + ": " + std::to_string(size) + " bytes (a feature cache is at most 4 GiB)");
    return std::nullopt;
  }
  std::ifstream in(path, std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (!in.eof() && in.fail()) {
    Fail(error, path.string() + ": cannot read");
    return std::nullopt;
  }
  std::string why;
  std::optional<FeatureCache> cache = Parse(bytes, &why);
  if (!cache) Fail(error, path.string() + ": " + why);
  return cache;
}

std::optional<FeatureCache> FeatureCache::Parse(const std::string& bytes, std::string* error) {
  constexpr size_t kHeader = kMagicSize + 4 + 4 + 8 + 8 + 4;
  if (bytes.size() < kHeader + 4 || bytes.compare(0, kMagicSize, kMagic, kMagicSize) != 0) {
    Fail(error, "not a feature cache (no EMFEAT01 header)");
    return std::nullopt;
  }
  const size_t body = bytes.size() - 4;
  if (core::Crc32(bytes.data(), body) != core::DecodeU32(bytes.data() + body)) {
    Fail(error, "CRC mismatch (corrupt or truncated feature cache)");
    return std::nullopt;
  }
  Cursor c(bytes, body);
  c.Skip(kMagicSize);
  uint32_t max_features = 0, max_size = 0, count = 0;
  FeatureExtractorOptions options;
  c.Get(&max_features);
  c.Get(&max_size);
  c.Get(&options.contrast_threshold);
  c.Get(&options.edge_threshold);
  c.Get(&count);
  options.max_num_features = static_cast<int>(std::min<uint32_t>(max_features, 1u << 30));
  options.max_image_size = static_cast<int>(std::min<uint32_t>(max_size, 1u << 30));
  std::string why;
  if (!options.Check(&why)) {
    Fail(error, "extractor options: " + why);
    return std::nullopt;
  }
  FeatureCache cache(options);
  for (uint32_t e = 0; e < count; ++e) {
    const std::string entry = "entry " + std::to_string(e) + ": ";
    uint64_t key = 0;
    uint32_t width = 0, height = 0, n = 0;
    if (!c.Get(&key) || !c.Get(&width) || !c.Get(&height) || !c.Get(&n)) {
      Fail(error, entry + "truncated header");
      return std::nullopt;
    }
    if (width == 0 || height == 0 || width > (1u << 20) || height > (1u << 20)) {
      Fail(error, entry + "image size " + std::to_string(width) + "x" + std::to_string(height));
      return std::nullopt;
    }
    if (n > max_features) {
      Fail(error, entry + std::to_string(n) + " features (the options allow " + std::to_string(max_features) + ")");
      return std::nullopt;
    }
    if (c.left() / (8 + 128) < n) {
      Fail(error, entry + std::to_string(n) + " features but " + std::to_string(c.left()) + " bytes left");
      return std::nullopt;
    }
    QueryFeatures f;
    f.image_width = static_cast<int>(width);
    f.image_height = static_cast<int>(height);
    const int longer = static_cast<int>(std::max(width, height));
    f.scale = longer > options.max_image_size ? static_cast<double>(options.max_image_size) / longer : 1.0;
    f.keypoints.reserve(n);
    for (uint32_t i = 0; i < n; ++i) {
      float x = 0, y = 0;
      c.Get(&x);
      c.Get(&y);
      if (!std::isfinite(x) || !std::isfinite(y) || x < 0.0f || y < 0.0f || x > width || y > height) {
        Fail(error, entry + "keypoint " + std::to_string(i) + " is not finite or outside the " +
                        std::to_string(width) + "x" + std::to_string(height) + " image");
        return std::nullopt;
      }
      f.keypoints.emplace_back(x, y);
    }
    f.descriptors = cv::Mat(static_cast<int>(n), 128, CV_8U);
    if (n > 0) std::memcpy(f.descriptors.data, c.Here(), size_t{n} * 128);
    c.Skip(size_t{n} * 128);
    if (!cache.entries_.emplace(key, std::move(f)).second) {
      Fail(error, entry + "the same image twice");
      return std::nullopt;
    }
  }
  if (c.left() != 0) {
    Fail(error, std::to_string(c.left()) + " bytes after the last entry");
    return std::nullopt;
  }
  return cache;
}

}  // namespace emloc::matcher
