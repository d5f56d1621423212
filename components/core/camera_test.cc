#include "emloc/core/camera.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <random>

#include "tests/testing/test_env.h"

namespace emloc::core {
namespace {

Camera MakeCamera(CameraModelId model) {
  Camera camera = Camera::Create(1, model, 500.0, 640, 480);
  switch (model) {
    case CameraModelId::kSimpleRadial:
      camera.params[3] = -0.08;
      break;
    case CameraModelId::kRadial:
      camera.params[3] = -0.1;
      camera.params[4] = 0.02;
      break;
    case CameraModelId::kOpenCv:
      camera.params[1] = 510.0;
      camera.params[4] = -0.12;
      camera.params[5] = 0.03;
      camera.params[6] = 0.001;
      camera.params[7] = -0.0015;
      break;
    default:
      break;
  }
  return camera;
}

TEST(Camera, ModelNamesAndIdsMatchColmap) {
  EXPECT_EQ(CameraModelName(CameraModelId::kSimplePinhole), "SIMPLE_PINHOLE");
  EXPECT_EQ(CameraModelName(CameraModelId::kPinhole), "PINHOLE");
  EXPECT_EQ(CameraModelName(CameraModelId::kSimpleRadial), "SIMPLE_RADIAL");
  EXPECT_EQ(CameraModelName(CameraModelId::kRadial), "RADIAL");
  EXPECT_EQ(CameraModelName(CameraModelId::kOpenCv), "OPENCV");
  EXPECT_EQ(static_cast<int>(*CameraModelFromName("OPENCV")), 4);
  EXPECT_EQ(static_cast<int>(*CameraModelFromName("SIMPLE_RADIAL")), 2);
  EXPECT_FALSE(CameraModelFromName("FISHEYE_BOGUS").has_value());
  EXPECT_FALSE(CameraModelFromId(42).has_value());
  EXPECT_EQ(CameraModelNumParams(CameraModelId::kOpenCv), 8u);
  EXPECT_EQ(CameraModelNumParams(CameraModelId::kSimplePinhole), 3u);
}

TEST(Camera, PinholeProjectionIsExact) {
  const Camera camera = MakeCamera(CameraModelId::kPinhole);
  const auto pixel = camera.ImgFromCam(Eigen::Vector3d(1.0, -0.5, 2.0));
  ASSERT_TRUE(pixel.has_value());
  EXPECT_DOUBLE_EQ(pixel->x(), 500.0 * 0.5 + 320.0);
  EXPECT_DOUBLE_EQ(pixel->y(), 500.0 * -0.25 + 240.0);
  EXPECT_FALSE(camera.ImgFromCam(Eigen::Vector3d(0.0, 0.0, -1.0)).has_value());
  EXPECT_FALSE(camera.ImgFromCam(Eigen::Vector3d(1.0, 0.0, 0.0)).has_value());
}

TEST(Camera, DistortionMovesPixels) {
  const Camera pinhole = MakeCamera(CameraModelId::kPinhole);
  const Camera radial = MakeCamera(CameraModelId::kRadial);
  const Eigen::Vector3d point(0.4, 0.3, 1.0);
  // Barrel distortion (k1 < 0) pulls off-centre pixels towards the principal point.
  const Eigen::Vector2d centre(320, 240);
  EXPECT_LT((*radial.ImgFromCam(point) - centre).norm(),
            (*pinhole.ImgFromCam(point) - centre).norm() - 1.0);
}

TEST(Camera, ProjectUnprojectRoundTripAllModels) {
  std::mt19937 rng(testing::kRandomSeed);
  std::uniform_real_distribution<double> u(10.0, 630.0), v(10.0, 470.0);
  for (CameraModelId model :
       {CameraModelId::kSimplePinhole, CameraModelId::kPinhole, CameraModelId::kSimpleRadial,
        CameraModelId::kRadial, CameraModelId::kOpenCv}) {
    const Camera camera = MakeCamera(model);
    std::string error;
    ASSERT_TRUE(camera.Check(&error)) << error;
    for (int i = 0; i < 200; ++i) {
      const Eigen::Vector2d pixel(u(rng), v(rng));
      const Eigen::Vector2d normalized = camera.CamFromImg(pixel);
      const auto reprojected = camera.ImgFromCam(3.0 * Eigen::Vector3d(normalized.homogeneous()));
      ASSERT_TRUE(reprojected.has_value());
      EXPECT_LT((*reprojected - pixel).norm(), 1e-6) << CameraModelName(model);
      const Eigen::Vector3d ray = camera.RayFromImg(pixel);
      EXPECT_NEAR(ray.norm(), 1.0, 1e-12);
      EXPECT_LT((*camera.ImgFromCam(ray) - pixel).norm(), 1e-6);
    }
  }
}

TEST(Camera, CheckRejectsBadCameras) {
  std::string error;
  Camera camera = MakeCamera(CameraModelId::kOpenCv);
  camera.params.pop_back();
  EXPECT_FALSE(camera.Check(&error));
  EXPECT_NE(error.find("needs 8 params"), std::string::npos) << error;
  EXPECT_THROW(camera.ImgFromCam(Eigen::Vector3d(0, 0, 1)), std::invalid_argument);

  camera = MakeCamera(CameraModelId::kPinhole);
  camera.params[0] = -1.0;
  EXPECT_FALSE(camera.Check(&error));
  EXPECT_NE(error.find("focal length"), std::string::npos) << error;

  camera = MakeCamera(CameraModelId::kPinhole);
  camera.width = 0;
  EXPECT_FALSE(camera.Check(&error));

  camera = MakeCamera(CameraModelId::kPinhole);
  camera.params[2] = std::nan("");
  EXPECT_FALSE(camera.Check(&error));
  EXPECT_NE(error.find("not finite"), std::string::npos) << error;
}

}  // namespace
}  // namespace emloc::core
