#pragma once

// Absolute pose from 2D-3D correspondences: PnP inside RANSAC (OpenCV), then Levenberg-Marquardt
// refinement on the inliers and a 6x6 covariance from the refinement's Jacobian.
//
// Solvers: EPnP (Lepetit, Moreno-Noguer, Fua 2009; the paper's choice), AP3P (Ke & Roumeliotis
// 2017), P3P (Gao et al. 2003) as minimal solvers in OpenCV's RANSAC, or OpenCV's USAC (MAGSAC++
// scoring, P3P minimal solver). Image points are undistorted with the map camera's model first, so
// every camera model of core::Camera works; thresholds are in pixels of that camera.
//
// Success: at least min_inliers inliers (the paper: 8) and inliers / correspondences at least
// min_inlier_ratio. The covariance (order: rotation xyz [rad], camera centre xyz [map units]) is
// that of world_from_camera perturbed as R' = Exp(dr) R (world-frame rotation) and c' = c + dc, from
// (J^T J)^-1 sigma^2 with pixel residuals and sigma^2 = sum r^2 / (2 n - 6).

#include <optional>
#include <string>
#include <vector>

#include "emloc/core/camera.h"
#include "emloc/core/geometry.h"
#include "emloc/matcher/node_matcher.h"

namespace emloc::matcher {

enum class PnpSolver { kEpnp, kAp3p, kP3p, kUsac };

// "epnp", "ap3p", "p3p", "usac"; nullopt for anything else.
std::optional<PnpSolver> PnpSolverFromName(const std::string& name);
std::string PnpSolverName(PnpSolver solver);

struct PoseEstimatorOptions {
  // Minimal solver / RANSAC flavour.
  PnpSolver solver = PnpSolver::kEpnp;
  // RANSAC inlier threshold on the reprojection error (pixels).
  double max_reprojection_error_px = 8.0;
  // RANSAC iterations (upper bound; OpenCV stops earlier at `confidence`).
  int max_iterations = 1000;
  // RANSAC confidence in (0, 1).
  double confidence = 0.999;
  // Success needs at least this many inliers (the paper: 8).
  int min_inliers = 8;
  // ... and at least this inlier ratio (inliers / correspondences), in [0, 1].
  double min_inlier_ratio = 0.0;
  // Levenberg-Marquardt refinement on the inliers.
  bool refine = true;

  bool Check(std::string* error) const;
};

struct PoseEstimate {
  // RANSAC found a pose (its inlier counts are then meaningful, even when not accepted).
  bool found = false;
  // found, with >= min_inliers inliers and inlier ratio >= min_inlier_ratio.
  bool success = false;
  core::Rigid3d world_from_camera;
  core::Matrix6d covariance = core::Matrix6d::Zero();  // see the header comment; zero when unknown
  int num_correspondences = 0;
  int num_inliers = 0;
  double inlier_ratio = 0.0;
  double rms_reprojection_error_px = 0.0;  // over the inliers, after refinement
  std::vector<int> inliers;                // indices into the correspondences
  double ransac_ms = 0.0;
  double refine_ms = 0.0;                  // refinement and covariance
  std::string failure;                     // why not success (empty on success)
};

// Throws std::invalid_argument for invalid options or camera; a failure to find a pose is
// reported in the result, never thrown.
PoseEstimate EstimatePose(const std::vector<Correspondence>& correspondences,
                          const core::Camera& camera, const PoseEstimatorOptions& options);

}  // namespace emloc::matcher
