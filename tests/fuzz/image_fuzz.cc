// Fuzz target: guarded query-image decoding (components/matcher/image_input.h).
//
// Input: the bytes of an image file as a camera topic or a file delivers them. ReadImageHeader,
// then DecodeQueryImage with the default options (the pose matcher's), whose header checks must
// keep OpenCV from decoding anything larger than the limits; a decoded image must have the
// header's size.

#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include "emloc/matcher/image_input.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::vector<uint8_t> bytes(data, data + size);
  std::string error;
  const auto header = emloc::matcher::ReadImageHeader(bytes, &error);
  const emloc::matcher::ImageInputOptions options;
  const std::optional<cv::Mat> image = emloc::matcher::DecodeQueryImage(bytes, options, &error);
  if (image) {
    if (!header || image->type() != CV_8UC1 || static_cast<uint32_t>(image->cols) != header->width ||
        static_cast<uint32_t>(image->rows) != header->height ||
        uint64_t{header->width} * header->height > options.max_pixels) {
      std::abort();
    }
  }
  return 0;
}
