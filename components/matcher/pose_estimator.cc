#include "emloc/matcher/pose_estimator.h"
#include "emloc/core/time.h"

#include <chrono>
#include <cmath>
#include <optional>
#include <stdexcept>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

namespace emloc::matcher {

namespace {

// Pixel residuals (2 per inlier) of world_from_camera = (R_wc, c) against normalised image points,
// scaled by the focal length so they are (approximately, for small distortion) pixels.
Eigen::VectorXd Residuals(const Eigen::Matrix3d& world_from_camera_rotation,
                          const Eigen::Vector3d& centre,
                          const std::vector<Eigen::Vector3d>& points_in_world,
                          const std::vector<Eigen::Vector2d>& normalised, double focal) {
  const Eigen::Matrix3d camera_from_world = world_from_camera_rotation.transpose();
  Eigen::VectorXd r(2 * points_in_world.size());
  for (size_t i = 0; i < points_in_world.size(); ++i) {
    const Eigen::Vector3d p = camera_from_world * (points_in_world[i] - centre);
    r(2 * i) = focal * (p.x() / p.z() - normalised[i].x());
    r(2 * i + 1) = focal * (p.y() / p.z() - normalised[i].y());
  }
  return r;
}

}  // namespace

std::optional<PnpSolver> PnpSolverFromName(const std::string& name) {
  if (name == "epnp") return PnpSolver::kEpnp;
  if (name == "ap3p") return PnpSolver::kAp3p;
  if (name == "p3p") return PnpSolver::kP3p;
  if (name == "usac") return PnpSolver::kUsac;
  return std::nullopt;
}

std::string PnpSolverName(PnpSolver solver) {
  switch (solver) {
    case PnpSolver::kEpnp: return "epnp";
    case PnpSolver::kAp3p: return "ap3p";
    case PnpSolver::kP3p: return "p3p";
    case PnpSolver::kUsac: return "usac";
  }
  return "unknown";
}

bool PoseEstimatorOptions::Check(std::string* error) const {
  auto fail = [&](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  if (!(max_reprojection_error_px > 0.0)) return fail("max_reprojection_error_px must be > 0");
  if (max_iterations < 1) return fail("max_iterations must be >= 1");
  if (!(confidence > 0.0 && confidence < 1.0)) return fail("confidence must be in (0, 1)");
  if (min_inliers < 4) return fail("min_inliers must be >= 4 (PnP needs 4 points)");
  if (!(min_inlier_ratio >= 0.0 && min_inlier_ratio <= 1.0)) {
    return fail("min_inlier_ratio must be in [0, 1]");
  }
  return true;
}

PoseEstimate EstimatePose(const std::vector<Correspondence>& correspondences,
                          const core::Camera& camera, const PoseEstimatorOptions& options) {
  std::string why;
  if (!options.Check(&why)) throw std::invalid_argument("PoseEstimatorOptions: " + why);
  if (!camera.Check(&why)) throw std::invalid_argument("EstimatePose: camera: " + why);
  PoseEstimate result;
  result.num_correspondences = static_cast<int>(correspondences.size());
  // EPnP's RANSAC samples 5 points, the P3P family 4 (plus OpenCV's check point).
  const int min_points = std::max(options.min_inliers, 6);
  if (result.num_correspondences < min_points) {
    result.failure = "too few correspondences (" + std::to_string(result.num_correspondences) +
                     " < " + std::to_string(min_points) + ")";
    return result;
  }
  const double focal = camera.MeanFocalLength();
  std::vector<cv::Point3d> object;
  std::vector<cv::Point2d> image;
  std::vector<Eigen::Vector2d> normalised;
  object.reserve(correspondences.size());
  image.reserve(correspondences.size());
  for (const Correspondence& c : correspondences) {
    const Eigen::Vector2d n = camera.CamFromImg(c.point_in_image);
    normalised.push_back(n);
    image.emplace_back(n.x(), n.y());
    object.emplace_back(c.point_in_world.x(), c.point_in_world.y(), c.point_in_world.z());
  }
  const cv::Mat identity = cv::Mat::eye(3, 3, CV_64F);
  cv::Mat rvec, tvec;
  std::vector<int> inliers;
  const double threshold = options.max_reprojection_error_px / focal;
  auto start = std::chrono::steady_clock::now();
  bool found = false;
  try {
    if (options.solver == PnpSolver::kUsac) {
      cv::UsacParams params;
      params.threshold = threshold;
      params.confidence = options.confidence;
      params.maxIterations = options.max_iterations;
      params.sampler = cv::SAMPLING_UNIFORM;
      params.score = cv::SCORE_METHOD_MAGSAC;
      params.loMethod = cv::LOCAL_OPTIM_INNER_LO;
      // USAC's thresholds and scoring work in pixels: give it undistorted pixels of an ideal
      // pinhole with the mean focal length.
      const cv::Mat pinhole = (cv::Mat_<double>(3, 3) << focal, 0, 0, 0, focal, 0, 0, 0, 1);
      std::vector<cv::Point2d> pixels;
      pixels.reserve(image.size());
      for (const cv::Point2d& p : image) pixels.emplace_back(focal * p.x, focal * p.y);
      params.threshold = options.max_reprojection_error_px;
      found = cv::solvePnPRansac(object, pixels, pinhole, cv::noArray(), rvec, tvec, inliers, params);
    } else {
      const int flag = options.solver == PnpSolver::kEpnp   ? cv::SOLVEPNP_EPNP
                       : options.solver == PnpSolver::kAp3p ? cv::SOLVEPNP_AP3P
                                                            : cv::SOLVEPNP_P3P;
      found = cv::solvePnPRansac(object, image, identity, cv::noArray(), rvec, tvec, false,
                                 options.max_iterations, static_cast<float>(threshold),
                                 options.confidence, inliers, flag);
    }
  } catch (const cv::Exception& e) {
    // Degenerate configurations (e.g. all points collinear) can trip OpenCV's internal checks.
    result.ransac_ms = core::MsSince(start);
    result.failure = std::string("PnP failed: ") + e.what();
    return result;
  }
  result.ransac_ms = core::MsSince(start);
  if (!found || inliers.empty() || rvec.empty() || tvec.empty()) {
    result.failure = "RANSAC found no pose";
    return result;
  }
  result.found = true;
  result.inliers = inliers;
  result.num_inliers = static_cast<int>(inliers.size());
  result.inlier_ratio = static_cast<double>(result.num_inliers) / result.num_correspondences;

  start = std::chrono::steady_clock::now();
  std::vector<cv::Point3d> inlier_object;
  std::vector<cv::Point2d> inlier_image;
  std::vector<Eigen::Vector3d> inlier_world;
  std::vector<Eigen::Vector2d> inlier_normalised;
  for (int i : inliers) {
    inlier_object.push_back(object[i]);
    inlier_image.push_back(image[i]);
    inlier_world.push_back(correspondences[i].point_in_world);
    inlier_normalised.push_back(normalised[i]);
  }
  rvec.convertTo(rvec, CV_64F);
  tvec.convertTo(tvec, CV_64F);
  if (options.refine && inliers.size() >= 4) {
    try {
      cv::solvePnPRefineLM(inlier_object, inlier_image, identity, cv::noArray(), rvec, tvec);
    } catch (const cv::Exception&) {
      // Keep the RANSAC pose; the covariance below still describes it.
    }
  }
  cv::Mat rotation_cv;
  cv::Rodrigues(rvec, rotation_cv);
  Eigen::Matrix3d camera_from_world_rotation;
  Eigen::Vector3d camera_from_world_translation;
  cv::cv2eigen(rotation_cv, camera_from_world_rotation);
  cv::cv2eigen(tvec, camera_from_world_translation);
  const Eigen::Matrix3d rotation = camera_from_world_rotation.transpose();
  const Eigen::Vector3d centre = -rotation * camera_from_world_translation;
  result.world_from_camera = core::Rigid3d(Eigen::Quaterniond(rotation).normalized(), centre);

  // Jacobian of the pixel residuals by central differences in (dr, dc).
  const Eigen::VectorXd r0 = Residuals(rotation, centre, inlier_world, inlier_normalised, focal);
  const int n = static_cast<int>(inlier_world.size());
  result.rms_reprojection_error_px = std::sqrt(r0.squaredNorm() / std::max(1, n));
  if (n > 3) {
    Eigen::MatrixXd jacobian(2 * n, 6);
    const double scale = std::max(1.0, centre.norm());
    for (int k = 0; k < 6; ++k) {
      const double h = k < 3 ? 1e-6 : 1e-6 * scale;
      Eigen::Vector3d dr = Eigen::Vector3d::Zero(), dc = Eigen::Vector3d::Zero();
      (k < 3 ? dr : dc)(k % 3) = h;
      auto perturbed = [&](double sign) {
        const Eigen::Matrix3d r =
            Eigen::AngleAxisd(sign * dr.norm(), dr.norm() > 0 ? dr.normalized() : Eigen::Vector3d::UnitX())
                .toRotationMatrix() *
            rotation;
        return Residuals(r, centre + sign * dc, inlier_world, inlier_normalised, focal);
      };
      jacobian.col(k) = (perturbed(1.0) - perturbed(-1.0)) / (2.0 * h);
    }
    const Eigen::Matrix<double, 6, 6> jtj = jacobian.transpose() * jacobian;
    const double sigma2 = r0.squaredNorm() / std::max(1, 2 * n - 6);
    Eigen::FullPivLU<Eigen::Matrix<double, 6, 6>> lu(jtj);
    if (lu.isInvertible()) result.covariance = lu.inverse() * sigma2;
  }
  result.refine_ms = core::MsSince(start);

  if (result.num_inliers < options.min_inliers) {
    result.failure = "too few inliers (" + std::to_string(result.num_inliers) + " < " +
                     std::to_string(options.min_inliers) + ")";
  } else if (result.inlier_ratio < options.min_inlier_ratio) {
    result.failure = "inlier ratio " + std::to_string(result.inlier_ratio) + " below " +
                     std::to_string(options.min_inlier_ratio);
  } else {
    result.success = true;
  }
  return result;
}

}  // namespace emloc::matcher
