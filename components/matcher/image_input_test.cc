#include "emloc/matcher/image_input.h"

#include <random>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "tests/testing/test_env.h"

namespace emloc::matcher {
namespace {

std::vector<uint8_t> Encode(const cv::Mat& image, const std::string& ext) {
  std::vector<uint8_t> bytes;
  EXPECT_TRUE(cv::imencode(ext, image, bytes));
  return bytes;
}

cv::Mat Textured(int width, int height) {
  cv::Mat image(height, width, CV_8UC1);
  cv::RNG rng(::emloc::testing::kRandomSeed);
  rng.fill(image, cv::RNG::UNIFORM, 0, 256);
  return image;
}

TEST(ImageInputTest, DecodesValidJpegAndPngWithHeaderSize) {
  for (const std::string ext : {".jpg", ".png"}) {
    const std::vector<uint8_t> bytes = Encode(Textured(320, 200), ext);
    std::string error;
    const auto header = ReadImageHeader(bytes, &error);
    ASSERT_TRUE(header) << ext << ": " << error;
    EXPECT_EQ(header->width, 320u);
    EXPECT_EQ(header->height, 200u);
    EXPECT_EQ(header->format, ext == ".png" ? ImageFormat::kPng : ImageFormat::kJpeg);
    const auto image = DecodeQueryImage(bytes, {}, &error);
    ASSERT_TRUE(image) << ext << ": " << error;
    EXPECT_EQ(image->cols, 320);
    EXPECT_EQ(image->rows, 200);
    EXPECT_EQ(image->type(), CV_8UC1);
  }
}

TEST(ImageInputTest, RejectsEmptyInput) {
  std::string error;
  EXPECT_FALSE(DecodeQueryImage({}, {}, &error));
  EXPECT_EQ(error, "empty image file");
}

TEST(ImageInputTest, RejectsAllBlackImage) {
  for (const std::string ext : {".jpg", ".png"}) {
    const std::vector<uint8_t> bytes = Encode(cv::Mat::zeros(480, 640, CV_8UC1), ext);
    std::string error;
    EXPECT_FALSE(DecodeQueryImage(bytes, {}, &error)) << ext;
    EXPECT_NE(error.find("no contrast"), std::string::npos) << error;
  }
}

TEST(ImageInputTest, RejectsOnePixelImage) {
  const std::vector<uint8_t> bytes = Encode(cv::Mat(1, 1, CV_8UC1, cv::Scalar(128)), ".png");
  std::string error;
  EXPECT_FALSE(DecodeQueryImage(bytes, {}, &error));
  EXPECT_NE(error.find("1x1 is smaller"), std::string::npos) << error;
}

// 20000 x 20000 would need 400 MB decoded: the size comes from the header and nothing is decoded
// (the pixel data of these files is far too short to decode anyway).
TEST(ImageInputTest, RejectsHugeImageFromTheHeader) {
  std::vector<uint8_t> png = Encode(Textured(64, 64), ".png");
  // IHDR width and height, big-endian, at bytes 16..23.
  const uint32_t huge = 20000;
  for (int k = 0; k < 2; ++k) {
    png[16 + 4 * k] = 0;
    png[17 + 4 * k] = 0;
    png[18 + 4 * k] = static_cast<uint8_t>(huge >> 8);
    png[19 + 4 * k] = static_cast<uint8_t>(huge & 0xFF);
  }
  std::string error;
  EXPECT_FALSE(DecodeQueryImage(png, {}, &error));
  EXPECT_NE(error.find("20000x20000 exceeds the limit"), std::string::npos) << error;

  std::vector<uint8_t> jpeg = Encode(Textured(64, 64), ".jpg");
  bool patched = false;
  for (size_t i = 2; i + 9 < jpeg.size(); ++i) {
    if (jpeg[i] == 0xFF && jpeg[i + 1] == 0xC0) {  // baseline SOF0: len(2) prec(1) h(2) w(2)
      jpeg[i + 5] = jpeg[i + 7] = static_cast<uint8_t>(huge >> 8);
      jpeg[i + 6] = jpeg[i + 8] = static_cast<uint8_t>(huge & 0xFF);
      patched = true;
      break;
    }
  }
  ASSERT_TRUE(patched);
  const auto header = ReadImageHeader(jpeg, &error);
  ASSERT_TRUE(header) << error;
  EXPECT_EQ(header->width, huge);
  EXPECT_EQ(header->height, huge);
  EXPECT_FALSE(DecodeQueryImage(jpeg, {}, &error));
  EXPECT_NE(error.find("20000x20000 exceeds the limit"), std::string::npos) << error;
}

TEST(ImageInputTest, RejectsCorruptJpeg) {
  const std::vector<uint8_t> good = Encode(Textured(320, 240), ".jpg");
  std::string error;
  // Truncated in the middle of the scan data.
  std::vector<uint8_t> truncated(good.begin(), good.begin() + good.size() / 2);
  EXPECT_FALSE(DecodeQueryImage(truncated, {}, &error));
  EXPECT_NE(error.find("JPEG truncated or corrupt"), std::string::npos) << error;
  // A broken marker right after SOI.
  std::vector<uint8_t> broken = good;
  broken[2] = 0x12;
  EXPECT_FALSE(DecodeQueryImage(broken, {}, &error));
  EXPECT_NE(error.find("JPEG: malformed marker"), std::string::npos) << error;
  // SOI + EOI only.
  EXPECT_FALSE(DecodeQueryImage({0xFF, 0xD8, 0xFF, 0xD9}, {}, &error));
  EXPECT_NE(error.find("no frame header"), std::string::npos) << error;
  // Only SOI.
  EXPECT_FALSE(DecodeQueryImage({0xFF, 0xD8, 0xFF}, {}, &error));
  EXPECT_NE(error.find("JPEG"), std::string::npos) << error;
  // Scan data overwritten with garbage (the markers kept): rejected or decoded, never a crash.
  std::vector<uint8_t> garbled = good;
  std::mt19937 rng(::emloc::testing::kRandomSeed);
  for (size_t i = garbled.size() / 3; i + 2 < garbled.size(); ++i) garbled[i] = rng() & 0xFF;
  const auto maybe = DecodeQueryImage(garbled, {}, &error);
  if (maybe) {
    EXPECT_EQ(maybe->cols, 320);
  }
}

TEST(ImageInputTest, RejectsUnknownFormatAndMissingFile) {
  std::string error;
  EXPECT_FALSE(DecodeQueryImage({'G', 'I', 'F', '8', '9', 'a', 0, 0}, {}, &error));
  EXPECT_NE(error.find("unknown signature"), std::string::npos) << error;
  EXPECT_FALSE(LoadQueryImage("/nonexistent/query.jpg", {}, &error));
  EXPECT_NE(error.find("cannot open"), std::string::npos) << error;
}

TEST(ImageInputTest, InvalidOptionsThrow) {
  ImageInputOptions options;
  options.max_dimension = 1;
  std::string error;
  EXPECT_FALSE(options.Check(&error));
  EXPECT_THROW(DecodeQueryImage({0xFF}, options, &error), std::invalid_argument);
}

TEST(ImageInputTest, LoadsRealCorridorFrame) {
  EMLOC_REQUIRE_SHARED_DATA("corridor/floor1/frame00001.jpg");
  std::string error;
  const auto image = LoadQueryImage(::emloc::testing::SharedDataDir() / "corridor/floor1/frame00001.jpg",
                                    {}, &error);
  ASSERT_TRUE(image) << error;
  EXPECT_EQ(image->cols, 960);
  EXPECT_EQ(image->rows, 540);
}

}  // namespace
}  // namespace emloc::matcher
