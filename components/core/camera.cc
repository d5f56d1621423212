#include "emloc/core/camera.h"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace emloc::core {
namespace {

[[noreturn]] void ThrowInvalid(const char* file, int line, const std::string& what) {
  throw std::invalid_argument(std::string(file) + ":" + std::to_string(line) + ": " + what);
}

struct ModelInfo {
  CameraModelId id;
  const char* name;
  size_t num_params;
};

constexpr ModelInfo kModels[] = {
    {CameraModelId::kSimplePinhole, "SIMPLE_PINHOLE", 3},
    {CameraModelId::kPinhole, "PINHOLE", 4},
    {CameraModelId::kSimpleRadial, "SIMPLE_RADIAL", 4},
    {CameraModelId::kRadial, "RADIAL", 5},
    {CameraModelId::kOpenCv, "OPENCV", 8},
};

const ModelInfo& Info(CameraModelId model) {
  for (const ModelInfo& info : kModels) {
    if (info.id == model) return info;
  }
  ThrowInvalid(__FILE__, __LINE__, "unknown camera model id " + std::to_string(int(model)));
}

// Focal lengths, principal point and distortion coefficients unpacked from the model's order.
struct Intrinsics {
  double fx, fy, cx, cy;
  double k1 = 0, k2 = 0, p1 = 0, p2 = 0;
};

Intrinsics Unpack(const Camera& camera) {
  const std::vector<double>& p = camera.params;
  if (p.size() != Info(camera.model).num_params) {
    ThrowInvalid(__FILE__, __LINE__,
                 "camera " + std::to_string(camera.camera_id) + " has " + std::to_string(p.size()) +
                     " params, model " + CameraModelName(camera.model) + " needs " +
                     std::to_string(Info(camera.model).num_params));
  }
  Intrinsics in{};
  switch (camera.model) {
    case CameraModelId::kSimplePinhole:
      in = {p[0], p[0], p[1], p[2]};
      break;
    case CameraModelId::kPinhole:
      in = {p[0], p[1], p[2], p[3]};
      break;
    case CameraModelId::kSimpleRadial:
      in = {p[0], p[0], p[1], p[2]};
      in.k1 = p[3];
      break;
    case CameraModelId::kRadial:
      in = {p[0], p[0], p[1], p[2]};
      in.k1 = p[3];
      in.k2 = p[4];
      break;
    case CameraModelId::kOpenCv:
      in = {p[0], p[1], p[2], p[3]};
      in.k1 = p[4];
      in.k2 = p[5];
      in.p1 = p[6];
      in.p2 = p[7];
      break;
  }
  return in;
}

// Distorted normalised coordinates (OpenCV's radial + tangential model; the simpler models are
// the special cases with the other coefficients zero, as in COLMAP).
Eigen::Vector2d Distort(const Intrinsics& in, const Eigen::Vector2d& u) {
  const double x = u.x(), y = u.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + in.k1 * r2 + in.k2 * r2 * r2;
  return Eigen::Vector2d(x * radial + 2.0 * in.p1 * x * y + in.p2 * (r2 + 2.0 * x * x),
                         y * radial + in.p1 * (r2 + 2.0 * y * y) + 2.0 * in.p2 * x * y);
}

}  // namespace

std::string CameraModelName(CameraModelId model) { return Info(model).name; }

std::optional<CameraModelId> CameraModelFromName(const std::string& name) {
  for (const ModelInfo& info : kModels) {
    if (name == info.name) return info.id;
  }
  return std::nullopt;
}

std::optional<CameraModelId> CameraModelFromId(int id) {
  for (const ModelInfo& info : kModels) {
    if (static_cast<int>(info.id) == id) return info.id;
  }
  return std::nullopt;
}

size_t CameraModelNumParams(CameraModelId model) { return Info(model).num_params; }

Camera Camera::Create(uint32_t camera_id, CameraModelId model, double focal_length, uint64_t width,
                      uint64_t height) {
  Camera camera;
  camera.camera_id = camera_id;
  camera.model = model;
  camera.width = width;
  camera.height = height;
  const double cx = width / 2.0, cy = height / 2.0;
  switch (model) {
    case CameraModelId::kSimplePinhole:
      camera.params = {focal_length, cx, cy};
      break;
    case CameraModelId::kPinhole:
      camera.params = {focal_length, focal_length, cx, cy};
      break;
    case CameraModelId::kSimpleRadial:
      camera.params = {focal_length, cx, cy, 0.0};
      break;
    case CameraModelId::kRadial:
      camera.params = {focal_length, cx, cy, 0.0, 0.0};
      break;
    case CameraModelId::kOpenCv:
      camera.params = {focal_length, focal_length, cx, cy, 0.0, 0.0, 0.0, 0.0};
      break;
  }
  return camera;
}

bool Camera::Check(std::string* error) const {
  auto fail = [&](const std::string& what) {
    if (error != nullptr) *error = "camera " + std::to_string(camera_id) + ": " + what;
    return false;
  };
  if (!CameraModelFromId(static_cast<int>(model))) {
    return fail("unknown model id " + std::to_string(static_cast<int>(model)));
  }
  if (params.size() != CameraModelNumParams(model)) {
    return fail("model " + CameraModelName(model) + " needs " +
                std::to_string(CameraModelNumParams(model)) + " params, got " +
                std::to_string(params.size()));
  }
  if (width == 0 || height == 0) return fail("width and height must be positive");
  for (double p : params) {
    if (!std::isfinite(p)) return fail("parameter not finite");
  }
  const Intrinsics in = Unpack(*this);
  if (!(in.fx > 0.0) || !(in.fy > 0.0)) return fail("focal length must be positive");
  return true;
}

double Camera::MeanFocalLength() const {
  const Intrinsics in = Unpack(*this);
  return 0.5 * (in.fx + in.fy);
}

std::optional<Eigen::Vector2d> Camera::ImgFromCam(const Eigen::Vector3d& point_in_camera) const {
  const Intrinsics in = Unpack(*this);
  if (!(point_in_camera.z() > 0.0)) return std::nullopt;
  const Eigen::Vector2d distorted = Distort(in, point_in_camera.hnormalized());
  return Eigen::Vector2d(in.fx * distorted.x() + in.cx, in.fy * distorted.y() + in.cy);
}

Eigen::Vector2d Camera::CamFromImg(const Eigen::Vector2d& point_in_image) const {
  const Intrinsics in = Unpack(*this);
  const Eigen::Vector2d distorted((point_in_image.x() - in.cx) / in.fx,
                                  (point_in_image.y() - in.cy) / in.fy);
  if (in.k1 == 0.0 && in.k2 == 0.0 && in.p1 == 0.0 && in.p2 == 0.0) return distorted;
  // Newton iterations on Distort(u) = distorted with a central-difference Jacobian, as in
  // COLMAP's IterativeUndistortion; converges in a few steps for realistic distortion.
  constexpr int kMaxIterations = 100;
  constexpr double kMaxStepNorm = 1e-10;
  constexpr double kRelativeStep = 1e-6;
  Eigen::Vector2d u = distorted;
  for (int i = 0; i < kMaxIterations; ++i) {
    const double step_x =
        std::max(std::numeric_limits<double>::epsilon(), std::abs(u.x() * kRelativeStep));
    const double step_y =
        std::max(std::numeric_limits<double>::epsilon(), std::abs(u.y() * kRelativeStep));
    Eigen::Matrix2d jacobian;
    jacobian.col(0) = (Distort(in, u + Eigen::Vector2d(step_x, 0)) -
                       Distort(in, u - Eigen::Vector2d(step_x, 0))) /
                      (2 * step_x);
    jacobian.col(1) = (Distort(in, u + Eigen::Vector2d(0, step_y)) -
                       Distort(in, u - Eigen::Vector2d(0, step_y))) /
                      (2 * step_y);
    const Eigen::Vector2d residual = Distort(in, u) - distorted;
    const Eigen::Vector2d step = jacobian.partialPivLu().solve(residual);
    u -= step;
    if (!u.allFinite()) break;
    if (step.squaredNorm() < kMaxStepNorm * kMaxStepNorm) break;
  }
  return u;
}

Eigen::Vector3d Camera::RayFromImg(const Eigen::Vector2d& point_in_image) const {
  return CamFromImg(point_in_image).homogeneous().normalized();
}

RosCamera ToRosCamera(const Camera& c) {
  RosCamera ros;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  ros.d.assign(5, 0.0);
  ros.distortion_model = "plumb_bob";
  const auto& p = c.params;
  switch (c.model) {
    case CameraModelId::kSimplePinhole: fx = fy = p[0]; cx = p[1]; cy = p[2]; break;
    case CameraModelId::kPinhole: fx = p[0]; fy = p[1]; cx = p[2]; cy = p[3]; break;
    case CameraModelId::kSimpleRadial: fx = fy = p[0]; cx = p[1]; cy = p[2]; ros.d[0] = p[3]; break;
    case CameraModelId::kRadial: fx = fy = p[0]; cx = p[1]; cy = p[2]; ros.d[0] = p[3]; ros.d[1] = p[4]; break;
    case CameraModelId::kOpenCv:
      fx = p[0]; fy = p[1]; cx = p[2]; cy = p[3];
      ros.d[0] = p[4]; ros.d[1] = p[5]; ros.d[2] = p[6]; ros.d[3] = p[7];
      break;
    default: fx = fy = c.MeanFocalLength(); cx = 0.5 * c.width; cy = 0.5 * c.height; break;
  }
  ros.width = static_cast<uint32_t>(c.width);
  ros.height = static_cast<uint32_t>(c.height);
  const double k[9] = {fx, 0, cx - 0.5, 0, fy, cy - 0.5, 0, 0, 1};
  std::copy(k, k + 9, ros.k);
  return ros;
}

}  // namespace emloc::core
