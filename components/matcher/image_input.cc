#include "emloc/matcher/image_input.h"

#include <algorithm>
#include <cctype>
#include <fstream>
#include <stdexcept>

#include <opencv2/imgcodecs.hpp>

namespace emloc::matcher {

namespace {

bool Fail(std::string* error, const std::string& what) {
  if (error) *error = what;
  return false;
}

uint32_t ReadBe16(const uint8_t* p) { return (uint32_t{p[0]} << 8) | p[1]; }
uint32_t ReadBe32(const uint8_t* p) {
  return (uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | p[3];
}

constexpr uint8_t kPngSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};

bool IsPng(const std::vector<uint8_t>& b) {
  if (b.size() < 8) return false;
  for (int i = 0; i < 8; ++i) {
    if (b[i] != kPngSignature[i]) return false;
  }
  return true;
}

bool IsJpeg(const std::vector<uint8_t>& b) { return b.size() >= 3 && b[0] == 0xFF && b[1] == 0xD8; }

std::optional<ImageHeader> PngHeader(const std::vector<uint8_t>& b, std::string* error) {
  // Signature (8), then the IHDR chunk: length (4), "IHDR", width (4), height (4), ...
  if (b.size() < 8 + 8 + 8) {
    Fail(error, "PNG truncated before its IHDR chunk");
    return std::nullopt;
  }
  if (b[12] != 'I' || b[13] != 'H' || b[14] != 'D' || b[15] != 'R') {
    Fail(error, "PNG does not start with an IHDR chunk");
    return std::nullopt;
  }
  ImageHeader header;
  header.format = ImageFormat::kPng;
  header.width = ReadBe32(&b[16]);
  header.height = ReadBe32(&b[20]);
  return header;
}

bool IsSofMarker(uint8_t m) {
  // SOF0..SOF15 except DHT (C4), JPG (C8) and DAC (CC).
  return m >= 0xC0 && m <= 0xCF && m != 0xC4 && m != 0xC8 && m != 0xCC;
}

std::optional<ImageHeader> JpegHeader(const std::vector<uint8_t>& b, std::string* error) {
  size_t i = 2;  // after SOI
  while (true) {
    // Markers are 0xFF followed by a code; extra 0xFF bytes are fill.
    if (i >= b.size() || b[i] != 0xFF) {
      Fail(error, "JPEG: malformed marker at byte " + std::to_string(i));
      return std::nullopt;
    }
    while (i < b.size() && b[i] == 0xFF) ++i;
    if (i >= b.size()) break;
    const uint8_t marker = b[i++];
    if (marker == 0xD8 || marker == 0x01 || (marker >= 0xD0 && marker <= 0xD7)) continue;
    if (marker == 0xD9 || marker == 0xDA) {
      Fail(error, "JPEG: no frame header (SOF) before the image data");
      return std::nullopt;
    }
    if (i + 2 > b.size()) break;
    const uint32_t length = ReadBe16(&b[i]);
    if (length < 2) {
      Fail(error, "JPEG: segment length " + std::to_string(length) + " at byte " + std::to_string(i));
      return std::nullopt;
    }
    if (IsSofMarker(marker)) {
      // length (2), precision (1), height (2), width (2), components (1).
      if (length < 8 || i + 7 > b.size()) break;
      ImageHeader header;
      header.format = ImageFormat::kJpeg;
      header.height = ReadBe16(&b[i + 3]);
      header.width = ReadBe16(&b[i + 5]);
      return header;
    }
    i += length;
  }
  Fail(error, "JPEG truncated before its frame header (SOF)");
  return std::nullopt;
}

bool HasEndMarker(const ImageHeader& header, const std::vector<uint8_t>& b) {
  // Allow trailing padding bytes after the end marker (some writers add zeros).
  size_t end = b.size();
  while (end > 0 && b[end - 1] == 0x00) --end;
  if (header.format == ImageFormat::kJpeg) {
    return end >= 2 && b[end - 2] == 0xFF && b[end - 1] == 0xD9;
  }
  // PNG: the last chunk is IEND (length 0, "IEND", CRC 4 bytes).
  return end >= 12 && b[end - 8] == 'I' && b[end - 7] == 'E' && b[end - 6] == 'N' &&
         b[end - 5] == 'D';
}

}  // namespace

std::optional<ImageHeader> ReadImageHeader(const std::vector<uint8_t>& bytes, std::string* error) {
  if (bytes.empty()) {
    Fail(error, "empty image file");
    return std::nullopt;
  }
  if (IsPng(bytes)) return PngHeader(bytes, error);
  if (IsJpeg(bytes)) return JpegHeader(bytes, error);
  Fail(error, "not a PNG or JPEG image (unknown signature)");
  return std::nullopt;
}

bool ImageInputOptions::Check(std::string* error) const {
  if (min_dimension < 1) return Fail(error, "min_dimension must be >= 1");
  if (max_dimension < min_dimension) return Fail(error, "max_dimension must be >= min_dimension");
  if (max_pixels < uint64_t{min_dimension} * min_dimension) {
    return Fail(error, "max_pixels must be >= min_dimension^2");
  }
  if (max_file_bytes < 16) return Fail(error, "max_file_bytes must be >= 16");
  if (!(min_stddev >= 0.0)) return Fail(error, "min_stddev must be >= 0");
  return true;
}

std::optional<cv::Mat> DecodeQueryImage(const std::vector<uint8_t>& bytes,
                                        const ImageInputOptions& options, std::string* error) {
  std::string why;
  if (!options.Check(&why)) throw std::invalid_argument("ImageInputOptions: " + why);
  if (bytes.size() > options.max_file_bytes) {
    Fail(error, "image file of " + std::to_string(bytes.size()) + " bytes exceeds the limit of " +
                    std::to_string(options.max_file_bytes));
    return std::nullopt;
  }
  const std::optional<ImageHeader> header = ReadImageHeader(bytes, error);
  if (!header) return std::nullopt;
  const std::string size = std::to_string(header->width) + "x" + std::to_string(header->height);
  if (header->width < options.min_dimension || header->height < options.min_dimension) {
    Fail(error, "image " + size + " is smaller than the minimum " +
                    std::to_string(options.min_dimension) + " pixels per side");
    return std::nullopt;
  }
  if (header->width > options.max_dimension || header->height > options.max_dimension ||
      uint64_t{header->width} * header->height > options.max_pixels) {
    Fail(error, "image " + size + " exceeds the limit (" + std::to_string(options.max_dimension) +
                    " pixels per side, " + std::to_string(options.max_pixels) +
                    " pixels); not decoded");
    return std::nullopt;
  }
  if (!HasEndMarker(*header, bytes)) {
    Fail(error, std::string(header->format == ImageFormat::kJpeg ? "JPEG" : "PNG") +
                    " truncated or corrupt (no end-of-image marker)");
    return std::nullopt;
  }
  cv::Mat image;
  try {
    const cv::Mat buffer(1, static_cast<int>(bytes.size()), CV_8UC1,
                         const_cast<uint8_t*>(bytes.data()));
    image = cv::imdecode(buffer, cv::IMREAD_GRAYSCALE);
  } catch (const cv::Exception& e) {
    Fail(error, std::string("image decoding failed: ") + e.what());
    return std::nullopt;
  }
  if (image.empty()) {
    Fail(error, "image decoding failed (corrupt " +
                    std::string(header->format == ImageFormat::kJpeg ? "JPEG" : "PNG") + " data)");
    return std::nullopt;
  }
  if (static_cast<uint32_t>(image.cols) != header->width ||
      static_cast<uint32_t>(image.rows) != header->height) {
    Fail(error, "decoded size " + std::to_string(image.cols) + "x" + std::to_string(image.rows) +
                    " differs from the header's " + size);
    return std::nullopt;
  }
  cv::Scalar mean, stddev;
  cv::meanStdDev(image, mean, stddev);
  if (stddev[0] < options.min_stddev) {
    Fail(error, "image has no contrast (grey-level std " + std::to_string(stddev[0]) +
                    ", mean " + std::to_string(mean[0]) + "), e.g. all black");
    return std::nullopt;
  }
  return image;
}

bool HasQueryImageExtension(const std::filesystem::path& path) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext == ".jpg" || ext == ".jpeg" || ext == ".png";
}

std::optional<cv::Mat> LoadQueryImage(const std::filesystem::path& path,
                                      const ImageInputOptions& options, std::string* error) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    Fail(error, path.string() + ": cannot open");
    return std::nullopt;
  }
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  in.seekg(0, std::ios::beg);
  if (size < 0) {
    Fail(error, path.string() + ": cannot read");
    return std::nullopt;
  }
  if (static_cast<uint64_t>(size) > options.max_file_bytes) {
    Fail(error, path.string() + ": file of " + std::to_string(size) +
                    " bytes exceeds the limit of " + std::to_string(options.max_file_bytes));
    return std::nullopt;
  }
  std::vector<uint8_t> bytes(static_cast<size_t>(size));
  if (size > 0 && !in.read(reinterpret_cast<char*>(bytes.data()), size)) {
    Fail(error, path.string() + ": read failed");
    return std::nullopt;
  }
  std::string why;
  std::optional<cv::Mat> image = DecodeQueryImage(bytes, options, &why);
  if (!image) Fail(error, path.string() + ": " + why);
  return image;
}

}  // namespace emloc::matcher
