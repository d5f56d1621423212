#pragma once

// Guarded decoding of query images. A query image comes from outside (a camera topic, a file), so
// its size is read from the file header first (PNG IHDR, JPEG SOF, parsed here byte by byte) and a
// too large, too small or malformed image is rejected before the full image is decoded; a decoded
// image without contrast (all black, uniform) is rejected too. Nothing here throws on file
// contents: every rejection is a std::nullopt with a one-line reason.

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace emloc::matcher {

enum class ImageFormat { kPng, kJpeg };

struct ImageHeader {
  ImageFormat format = ImageFormat::kJpeg;
  uint32_t width = 0;   // pixels
  uint32_t height = 0;  // pixels
};

// Width and height from the PNG IHDR chunk or the first JPEG SOFn segment. nullopt with *error for
// anything else (empty, unknown signature, truncated header, no SOF before the scan data).
std::optional<ImageHeader> ReadImageHeader(const std::vector<uint8_t>& bytes, std::string* error);

struct ImageInputOptions {
  // Smallest accepted width and height (pixels); SIFT needs some room.
  uint32_t min_dimension = 32;
  // Largest accepted width or height (pixels).
  uint32_t max_dimension = 8192;
  // Largest accepted pixel count (width * height), checked before decoding.
  uint64_t max_pixels = 40'000'000;
  // Largest accepted file size (bytes).
  uint64_t max_file_bytes = 64ull << 20;
  // A decoded image whose grey-level standard deviation is below this is rejected (no contrast).
  double min_stddev = 2.0;

  bool Check(std::string* error) const;
};

// Decodes bytes into an 8-bit grey image after the header checks. Also rejects a JPEG without its
// end-of-image marker or a PNG without IEND (truncated files decode to partly grey images
// otherwise), and a decoded size that differs from the header's.
std::optional<cv::Mat> DecodeQueryImage(const std::vector<uint8_t>& bytes,
                                        const ImageInputOptions& options, std::string* error);

// True for the file names query folders hold: extension .jpg, .jpeg or .png, any case.
bool HasQueryImageExtension(const std::filesystem::path& path);

// Reads the file (at most options.max_file_bytes) and decodes it as above.
std::optional<cv::Mat> LoadQueryImage(const std::filesystem::path& path,
                                      const ImageInputOptions& options, std::string* error);

}  // namespace emloc::matcher
