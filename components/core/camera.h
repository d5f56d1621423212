#pragma once

// Camera models with COLMAP's ids, names and parameter orders, so COLMAP's cameras.bin maps
// one to one. Frames: the camera frame is x right, y down, z forward; image coordinates are pixels
// with COLMAP's convention that the centre of the top-left pixel is (0.5, 0.5).
// Parameters (pixels, distortion coefficients unitless):
//   SIMPLE_PINHOLE (0): f, cx, cy
//   PINHOLE        (1): fx, fy, cx, cy
//   SIMPLE_RADIAL  (2): f, cx, cy, k
//   RADIAL         (3): f, cx, cy, k1, k2
//   OPENCV         (4): fx, fy, cx, cy, k1, k2, p1, p2

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace emloc::core {

enum class CameraModelId : int {
  kSimplePinhole = 0,
  kPinhole = 1,
  kSimpleRadial = 2,
  kRadial = 3,
  kOpenCv = 4,
};

// "SIMPLE_PINHOLE", ...; throws std::invalid_argument for an unknown id.
std::string CameraModelName(CameraModelId model);
// Inverse of CameraModelName; nullopt for an unknown name.
std::optional<CameraModelId> CameraModelFromName(const std::string& name);
// nullopt for an id this build does not know.
std::optional<CameraModelId> CameraModelFromId(int id);
// Number of parameters of the model.
size_t CameraModelNumParams(CameraModelId model);

struct Camera {
  uint32_t camera_id = 0;
  CameraModelId model = CameraModelId::kPinhole;
  uint64_t width = 0;   // pixels
  uint64_t height = 0;  // pixels
  std::vector<double> params;

  // A camera of the given model with focal length(s) f, principal point (cx, cy) and zero
  // distortion.
  static Camera Create(uint32_t camera_id, CameraModelId model, double focal_length, uint64_t width,
                       uint64_t height);

  // Correct parameter count, finite values, positive size and focal lengths.
  bool Check(std::string* error) const;

  double MeanFocalLength() const;

  // Pixel of a point in the camera frame; nullopt behind (or on) the image plane (z <= 0).
  // Throws std::invalid_argument when the parameter count is wrong for the model.
  std::optional<Eigen::Vector2d> ImgFromCam(const Eigen::Vector3d& point_in_camera) const;
  // The point on the normalised plane z = 1 whose projection is the pixel (distortion inverted
  // iteratively, as COLMAP does).
  Eigen::Vector2d CamFromImg(const Eigen::Vector2d& point_in_image) const;
  // Unit ray in the camera frame through the pixel.
  Eigen::Vector3d RayFromImg(const Eigen::Vector2d& point_in_image) const;

  bool operator==(const Camera& other) const {
    return camera_id == other.camera_id && model == other.model && width == other.width &&
           height == other.height && params == other.params;
  }
  bool operator!=(const Camera& other) const { return !(*this == other); }
};

// The fields of a sensor_msgs/CameraInfo a matcher needs (ROS conventions: K row-major, the
// centre of the top-left pixel at (0, 0)).
struct RosCamera {
  uint32_t width = 0;   // 0: take the image's
  uint32_t height = 0;
  double k[9] = {0, 0, 0, 0, 0, 0, 0, 0, 1};
  std::string distortion_model;
  std::vector<double> d;
};

// `camera` as a CameraInfo: plumb_bob with k1 (SIMPLE_RADIAL), k1 k2 (RADIAL) or k1 k2 p1 p2
// (OPENCV) and k3 = 0; the principal point moved by half a pixel (COLMAP puts pixel centres at
// 0.5, ROS at 0). Other models: the mean focal length at the image centre, no distortion.
RosCamera ToRosCamera(const Camera& camera);

}  // namespace emloc::core
