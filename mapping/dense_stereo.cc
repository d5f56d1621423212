#include "emloc/mapping/dense_stereo.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cmath>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>
#include <unordered_map>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "emloc/mapping/colmap_driver.h"

namespace emloc::mapping {
namespace {

constexpr double kPi = 3.14159265358979323846;

bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

double Deg(double rad) { return rad * 180.0 / kPi; }

const core::Camera& CameraOf(const core::Map& map, const core::Node& node) {
  for (const core::Camera& c : map.cameras) {
    if (c.camera_id == node.camera_id) return c;
  }
  throw std::invalid_argument("node " + std::to_string(node.node_id) + ": camera " +
                              std::to_string(node.camera_id) + " is not in the map");
}

Eigen::Vector3d OpticalAxis(const core::Node& node) {
  return node.world_from_camera.rotation * Eigen::Vector3d::UnitZ();
}

// Depths (z in the node's camera) of the node's SfM points, sorted.
std::vector<double> SfmDepths(const core::Map& map, const core::Node& node) {
  std::vector<double> depths;
  const core::Rigid3d camera_from_world = node.world_from_camera.Inverse();
  for (uint32_t id : node.visible_point_ids) {
    // Point ids are dense positions in maps built by the graph builder; fall back to a search.
    const core::Point* p = id < map.points.size() && map.points[id].point_id == id
                               ? &map.points[id]
                               : map.FindPoint(id);
    if (!p) continue;
    const double z = (camera_from_world * p->point_in_world).z();
    if (z > 0.0 && std::isfinite(z)) depths.push_back(z);
  }
  std::sort(depths.begin(), depths.end());
  return depths;
}

double Quantile(const std::vector<double>& sorted, double q) {
  if (sorted.empty()) return 0.0;
  const size_t i = static_cast<size_t>(q * static_cast<double>(sorted.size() - 1) + 0.5);
  return sorted[std::min(i, sorted.size() - 1)];
}

cv::Mat ToGrey(const cv::Mat& image) {
  if (image.channels() == 1) return image;
  cv::Mat grey;
  cv::cvtColor(image, grey, image.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
  return grey;
}

cv::Size ScaledSize(const core::Camera& camera, int max_width) {
  const double s = std::min(1.0, static_cast<double>(max_width) / static_cast<double>(camera.width));
  return cv::Size(std::max(1, static_cast<int>(std::lround(static_cast<double>(camera.width) * s))),
                  std::max(1, static_cast<int>(std::lround(static_cast<double>(camera.height) * s))));
}

cv::Mat EigenToCv(const Eigen::Matrix3d& m) {
  cv::Mat out(3, 3, CV_64F);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) out.at<double>(r, c) = m(r, c);
  }
  return out;
}

Eigen::Matrix3d CvToEigen3(const cv::Mat& m) {
  Eigen::Matrix3d out;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) out(r, c) = m.at<double>(r, c);
  }
  return out;
}

// How the rectified pair is turned so that SGBM's horizontal, positive disparity applies.
struct Orientation {
  bool transpose = false;  // vertical baseline
  bool flip = false;       // disparity sign reversed
};

cv::Mat Orient(const cv::Mat& image, const Orientation& o) {
  cv::Mat out = image;
  if (o.transpose) cv::transpose(image, out);
  if (o.flip) {
    cv::Mat flipped;
    cv::flip(out, flipped, 1);
    out = flipped;
  }
  return out;
}

// Pixel (col a, row b) of an oriented image -> (x, y) of the rectified image of size `size`.
cv::Point2d Unorient(double a, double b, const cv::Size& size, const Orientation& o) {
  // Oriented width before the flip: size.height when transposed.
  const double width = o.transpose ? size.height : size.width;
  if (o.flip) a = width - 1.0 - a;
  return o.transpose ? cv::Point2d(b, a) : cv::Point2d(a, b);
}

// Depth of `reference` from one neighbour, in the reference's depth-map grid (0 = none).
bool PairDepth(const core::Map& map, const core::Node& reference, const cv::Mat& reference_grey,
               const core::Node& neighbor, const cv::Mat& neighbor_grey,
               const std::vector<double>& sfm_depths, const DenseStereoOptions& options,
               const cv::Size& size, cv::Mat* depth, std::string* reason) {
  const core::Camera& cam_r = CameraOf(map, reference);
  const core::Camera& cam_n = CameraOf(map, neighbor);
  const cv::Size size_n = ScaledSize(cam_n, options.max_width);
  cv::Mat k_r, d_r, k_n, d_n;
  OpenCvIntrinsics(cam_r, static_cast<double>(size.width) / static_cast<double>(cam_r.width),
                   static_cast<double>(size.height) / static_cast<double>(cam_r.height), &k_r, &d_r);
  OpenCvIntrinsics(cam_n, static_cast<double>(size_n.width) / static_cast<double>(cam_n.width),
                   static_cast<double>(size_n.height) / static_cast<double>(cam_n.height), &k_n,
                   &d_n);
  cv::Mat small_r, small_n;
  cv::resize(reference_grey, small_r, size, 0, 0, cv::INTER_AREA);
  cv::resize(neighbor_grey, small_n, size_n, 0, 0, cv::INTER_AREA);

  // x_n = R x_r + T (neighbour camera from reference camera).
  const core::Rigid3d n_from_r = neighbor.world_from_camera.Inverse() * reference.world_from_camera;
  const Eigen::Matrix3d rotation = n_from_r.rotation.toRotationMatrix();
  cv::Mat r_cv = EigenToCv(rotation);
  cv::Mat t_cv = (cv::Mat_<double>(3, 1) << n_from_r.translation.x(), n_from_r.translation.y(),
                  n_from_r.translation.z());
  cv::Mat r1, r2, p1, p2, q;
  cv::stereoRectify(k_r, d_r, k_n, d_n, size, r_cv, t_cv, r1, r2, p1, p2, q,
                    cv::CALIB_ZERO_DISPARITY, 0.0);
  const bool vertical = std::abs(p2.at<double>(1, 3)) > std::abs(p2.at<double>(0, 3));
  const double f = p1.at<double>(0, 0);
  const double baseline = n_from_r.translation.norm();
  if (!(f > 0.0) || !(baseline > 0.0)) return SetError(reason, "degenerate rectification");

  // Disparity range from the SfM depth range: d = f B / z along the baseline axis.
  const double z_lo = Quantile(sfm_depths, 0.02) * (1.0 - options.depth_range_margin);
  const double z_hi = Quantile(sfm_depths, 0.98) * (1.0 + options.depth_range_margin);
  if (!(z_lo > 0.0)) return SetError(reason, "no SfM depth range");
  // The sign of the disparity: project the rectified point at the median SfM depth.
  const Eigen::Matrix3d r1_e = CvToEigen3(r1), r2_e = CvToEigen3(r2);
  const double z_mid = Quantile(sfm_depths, 0.5);
  const Eigen::Vector3d x_r(0.0, 0.0, z_mid);  // on the reference's optical axis
  const Eigen::Vector3d in_rect_r = r1_e * x_r;
  const Eigen::Vector3d in_rect_n = r2_e * (rotation * x_r + n_from_r.translation);
  const int axis = vertical ? 1 : 0;
  const double coord_r = f * in_rect_r[axis] / in_rect_r.z();
  const double coord_n = f * in_rect_n[axis] / in_rect_n.z();
  Orientation orientation;
  orientation.transpose = vertical;
  orientation.flip = coord_r - coord_n < 0.0;
  const double d_max = f * baseline / z_lo;
  const double d_min = f * baseline / z_hi;
  const int min_disparity = std::max(0, static_cast<int>(std::floor(d_min)) - 2);
  int num_disparities = static_cast<int>(std::ceil(d_max)) + 2 - min_disparity;
  num_disparities = std::max(16, (num_disparities + 15) / 16 * 16);
  if (num_disparities > options.max_disparities) {
    num_disparities = std::max(16, options.max_disparities / 16 * 16);
  }

  cv::Mat map1_r, map2_r, map1_n, map2_n, rect_r, rect_n;
  cv::initUndistortRectifyMap(k_r, d_r, r1, p1, size, CV_32FC1, map1_r, map2_r);
  cv::initUndistortRectifyMap(k_n, d_n, r2, p2, size, CV_32FC1, map1_n, map2_n);
  cv::remap(small_r, rect_r, map1_r, map2_r, cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
  cv::remap(small_n, rect_n, map1_n, map2_n, cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
  const cv::Mat left = Orient(rect_r, orientation);
  const cv::Mat right = Orient(rect_n, orientation);

  const int block = options.sgbm_block_size;
  cv::Ptr<cv::StereoSGBM> sgbm = cv::StereoSGBM::create(
      min_disparity, num_disparities, block, 8 * block * block, 32 * block * block, 0, 0,
      options.sgbm_uniqueness_ratio, 50, 2, cv::StereoSGBM::MODE_SGBM);
  cv::Mat disparity_left, disparity_right, left_flipped, right_flipped, flipped_disparity;
  sgbm->compute(left, right, disparity_left);
  // The right image's disparity: match the mirrored pair (the mirrored right image as left).
  cv::flip(left, left_flipped, 1);
  cv::flip(right, right_flipped, 1);
  sgbm->compute(right_flipped, left_flipped, flipped_disparity);
  cv::flip(flipped_disparity, disparity_right, 1);

  const double cx = p1.at<double>(0, 2), cy = p1.at<double>(1, 2);
  const Eigen::Matrix3d r_from_rect = r1_e.transpose();
  const double fx = k_r.at<double>(0, 0), fy = k_r.at<double>(1, 1);
  const double kcx = k_r.at<double>(0, 2), kcy = k_r.at<double>(1, 2);
  *depth = cv::Mat::zeros(size, CV_32F);
  const double invalid = (min_disparity - 1) * 16.0;
  const double z_keep_lo = z_lo, z_keep_hi = z_hi;
  for (int b = 0; b < disparity_left.rows; ++b) {
    const int16_t* row = disparity_left.ptr<int16_t>(b);
    const int16_t* row_right = disparity_right.ptr<int16_t>(b);
    for (int a = 0; a < disparity_left.cols; ++a) {
      if (row[a] <= invalid) continue;
      const double d = row[a] / 16.0;
      if (!(d > 0.0)) continue;
      // Left-right consistency.
      const int a_right = static_cast<int>(std::lround(a - d));
      if (a_right < 0 || a_right >= disparity_right.cols) continue;
      if (row_right[a_right] <= invalid) continue;
      if (std::abs(row_right[a_right] / 16.0 - d) > options.lr_max_diff) continue;
      const double z_rect = f * baseline / d;
      const cv::Point2d xy = Unorient(a, b, size, orientation);
      const Eigen::Vector3d in_rect((xy.x - cx) / f * z_rect, (xy.y - cy) / f * z_rect, z_rect);
      const Eigen::Vector3d in_r = r_from_rect * in_rect;
      const double z = in_r.z();
      if (!(z >= z_keep_lo && z <= z_keep_hi)) continue;
      const int u = static_cast<int>(std::lround(fx * in_r.x() / z + kcx));
      const int v = static_cast<int>(std::lround(fy * in_r.y() / z + kcy));
      if (u < 0 || v < 0 || u >= size.width || v >= size.height) continue;
      float& cell = depth->at<float>(v, u);
      if (cell == 0.0f || z < cell) cell = static_cast<float>(z);
    }
  }
  if (cv::countNonZero(*depth) == 0) return SetError(reason, "no consistent disparity");
  return true;
}


// Undistorted, downscaled float image of a node in the pinhole camera `k` (OpenCV convention).
cv::Mat UndistortedFloat(const cv::Mat& grey, const core::Camera& camera, const cv::Size& size,
                         cv::Mat* k) {
  cv::Mat distortion, small, undistorted, out;
  OpenCvIntrinsics(camera, static_cast<double>(size.width) / static_cast<double>(camera.width),
                   static_cast<double>(size.height) / static_cast<double>(camera.height), k,
                   &distortion);
  cv::resize(grey, small, size, 0, 0, cv::INTER_AREA);
  cv::undistort(small, undistorted, *k, distortion, *k);
  undistorted.convertTo(out, CV_32F, 1.0 / 255.0);
  return out;
}

// Plane sweep (see dense_stereo.h): depth of `reference` in its depth-map grid (0 = none).
bool SweepDepth(const core::Map& map, const core::Node& reference, const cv::Mat& reference_grey,
                const std::vector<const core::Node*>& neighbors,
                const std::vector<cv::Mat>& neighbor_greys, const std::vector<double>& sfm_depths,
                const DenseStereoOptions& options, const cv::Size& size, cv::Mat* depth,
                std::string* reason) {
  const core::Camera& cam_r = CameraOf(map, reference);
  cv::Mat k_r;
  const cv::Mat ref = UndistortedFloat(reference_grey, cam_r, size, &k_r);
  const cv::Size window(options.sweep_window, options.sweep_window);
  cv::Mat mean_r, sq_r, var_r;
  cv::boxFilter(ref, mean_r, CV_32F, window);
  cv::boxFilter(ref.mul(ref), sq_r, CV_32F, window);
  var_r = sq_r - mean_r.mul(mean_r);
  const double z_lo = Quantile(sfm_depths, 0.02) * (1.0 - options.depth_range_margin);
  const double z_hi = Quantile(sfm_depths, 0.98) * (1.0 + options.depth_range_margin);
  if (!(z_lo > 0.0) || !(z_hi > z_lo)) return SetError(reason, "no SfM depth range");
  const int planes = options.sweep_planes;
  // Inverse depth of plane k: from 1/z_hi (k = 0) to 1/z_lo (k = planes - 1).
  auto inverse_depth = [&](double k) {
    return 1.0 / z_hi + (1.0 / z_lo - 1.0 / z_hi) * k / (planes - 1);
  };
  const Eigen::Matrix3d k_r_e = CvToEigen3(k_r);
  const Eigen::Matrix3d k_r_inv = k_r_e.inverse();
  const int n_views = static_cast<int>(neighbors.size());
  std::vector<cv::Mat> nb(n_views);
  std::vector<Eigen::Matrix3d> k_n(n_views), rotation(n_views);
  std::vector<Eigen::Vector3d> translation(n_views);
  cv::Mat parallax_ok(size, CV_8U, cv::Scalar(1));
  for (int i = 0; i < n_views; ++i) {
    cv::Mat k;
    nb[i] = UndistortedFloat(neighbor_greys[i], CameraOf(map, *neighbors[i]),
                             ScaledSize(CameraOf(map, *neighbors[i]), options.max_width), &k);
    k_n[i] = CvToEigen3(k);
    const core::Rigid3d n_from_r =
        neighbors[i]->world_from_camera.Inverse() * reference.world_from_camera;
    rotation[i] = n_from_r.rotation.toRotationMatrix();
    translation[i] = n_from_r.translation;
    // Image motion of each pixel between the nearest and the farthest plane.
    for (int v = 0; v < size.height; ++v) {
      uint8_t* ok = parallax_ok.ptr<uint8_t>(v);
      for (int u = 0; u < size.width; ++u) {
        const Eigen::Vector3d ray = k_r_inv * Eigen::Vector3d(u, v, 1.0);
        const Eigen::Vector3d near_p = k_n[i] * (rotation[i] * (ray * z_lo) + translation[i]);
        const Eigen::Vector3d far_p = k_n[i] * (rotation[i] * (ray * z_hi) + translation[i]);
        if (near_p.z() <= 0.0 || far_p.z() <= 0.0 ||
            (near_p.hnormalized() - far_p.hnormalized()).norm() < options.sweep_min_parallax_px) {
          ok[u] = 0;
        }
      }
    }
  }
  const float kNone = -10.0f;
  cv::Mat best(size, CV_32F, cv::Scalar(kNone)), best_k(size, CV_32S, cv::Scalar(-1));
  cv::Mat c_minus(size, CV_32F, cv::Scalar(kNone)), c_plus(size, CV_32F, cv::Scalar(kNone));
  cv::Mat previous(size, CV_32F, cv::Scalar(kNone));
  std::vector<cv::Mat> own_best(n_views), own_k(n_views);
  for (int i = 0; i < n_views; ++i) {
    own_best[i] = cv::Mat(size, CV_32F, cv::Scalar(kNone));
    own_k[i] = cv::Mat(size, CV_32S, cv::Scalar(-1));
  }
  for (int k = 0; k < planes; ++k) {
    const double w = inverse_depth(k);
    cv::Mat total(size, CV_32F, cv::Scalar(0.0f));
    cv::Mat coverage(size, CV_32F, cv::Scalar(1.0f));
    for (int i = 0; i < n_views; ++i) {
      // X_n = (R + T n^T w) X_r on the plane z = 1 / w (n = (0, 0, 1)).
      Eigen::Matrix3d plane = rotation[i];
      plane.col(2) += translation[i] * w;
      const Eigen::Matrix3d h = k_n[i] * plane * k_r_inv;
      const cv::Mat h_cv = EigenToCv(h);
      cv::Mat warped, inside;
      cv::warpPerspective(nb[i], warped, h_cv, size, cv::INTER_LINEAR | cv::WARP_INVERSE_MAP,
                          cv::BORDER_CONSTANT, 0);
      cv::warpPerspective(cv::Mat(nb[i].size(), CV_32F, cv::Scalar(1.0f)), inside, h_cv, size,
                          cv::INTER_NEAREST | cv::WARP_INVERSE_MAP, cv::BORDER_CONSTANT, 0);
      cv::Mat mean_w, sq_w, cross;
      cv::boxFilter(warped, mean_w, CV_32F, window);
      cv::boxFilter(warped.mul(warped), sq_w, CV_32F, window);
      cv::boxFilter(ref.mul(warped), cross, CV_32F, window);
      const cv::Mat var_w = sq_w - mean_w.mul(mean_w);
      const cv::Mat cov = cross - mean_r.mul(mean_w);
      cv::Mat denominator;
      cv::sqrt(cv::max(var_r.mul(var_w), 1e-10), denominator);
      cv::Mat ncc = cov / denominator;
      // Flat patches carry no information.
      ncc.setTo(-1.0f, (var_r < 1e-5) | (var_w < 1e-5) | (inside < 0.5f));
      total += ncc;
      for (int v = 0; v < size.height; ++v) {
        const float* c = ncc.ptr<float>(v);
        float* ob = own_best[i].ptr<float>(v);
        int* ok = own_k[i].ptr<int>(v);
        for (int u = 0; u < size.width; ++u) {
          if (c[u] > ob[u]) ob[u] = c[u], ok[u] = k;
        }
      }
    }
    for (int v = 0; v < size.height; ++v) {
      const float* t = total.ptr<float>(v);
      float* b = best.ptr<float>(v);
      int* bk = best_k.ptr<int>(v);
      float* cm = c_minus.ptr<float>(v);
      float* cp = c_plus.ptr<float>(v);
      float* pr = previous.ptr<float>(v);
      for (int u = 0; u < size.width; ++u) {
        if (t[u] > b[u]) {
          b[u] = t[u], bk[u] = k, cm[u] = pr[u], cp[u] = kNone;
        } else if (bk[u] == k - 1) {
          cp[u] = t[u];
        }
        pr[u] = t[u];
      }
    }
  }
  *depth = cv::Mat::zeros(size, CV_32F);
  for (int v = 0; v < size.height; ++v) {
    for (int u = 0; u < size.width; ++u) {
      const int k = best_k.at<int>(v, u);
      if (k <= 0 || k >= planes - 1) continue;  // at the range's ends: unreliable
      if (!parallax_ok.at<uint8_t>(v, u)) continue;
      if (best.at<float>(v, u) < options.sweep_min_ncc * n_views) continue;
      if (n_views == 2 &&
          std::abs(own_k[0].at<int>(v, u) - own_k[1].at<int>(v, u)) >
              options.sweep_max_plane_disagreement) {
        continue;
      }
      // Parabola through (k-1, k, k+1).
      const double a = c_minus.at<float>(v, u), b = best.at<float>(v, u), c = c_plus.at<float>(v, u);
      double offset = 0.0;
      const double curvature = a - 2.0 * b + c;
      if (a > kNone && c > kNone && curvature < 0.0) offset = std::clamp(0.5 * (a - c) / curvature, -0.5, 0.5);
      const double z = 1.0 / inverse_depth(k + offset);
      depth->at<float>(v, u) = static_cast<float>(z);
    }
  }
  if (cv::countNonZero(*depth) == 0) return SetError(reason, "plane sweep: no confident depth");
  return true;
}

}  // namespace

bool DenseStereoOptions::Check(std::string* error) const {
  if (max_width < 16) return SetError(error, "dense max_width must be >= 16");
  if (num_neighbors < 1 || num_neighbors > 2) return SetError(error, "dense num_neighbors must be 1 or 2");
  if (!(min_triangulation_angle_deg > 0.0) ||
      !(max_triangulation_angle_deg > min_triangulation_angle_deg) ||
      max_triangulation_angle_deg >= 180.0) {
    return SetError(error, "dense triangulation angles need 0 < min < max < 180");
  }
  if (!(max_view_angle_deg > 0.0) || max_view_angle_deg > 180.0) {
    return SetError(error, "dense max_view_angle_deg must be in (0, 180]");
  }
  if (!(min_baseline_axis_angle_deg >= 0.0) || min_baseline_axis_angle_deg > 90.0) {
    return SetError(error, "dense min_baseline_axis_angle_deg must be in [0, 90]");
  }
  if (min_shared_points < 0) return SetError(error, "dense min_shared_points must be >= 0");
  if (sgbm_block_size < 1 || sgbm_block_size % 2 == 0) {
    return SetError(error, "dense sgbm_block_size must be odd and >= 1");
  }
  if (max_disparities < 16) return SetError(error, "dense max_disparities must be >= 16");
  if (sgbm_uniqueness_ratio < 0 || sgbm_uniqueness_ratio > 100) {
    return SetError(error, "dense sgbm_uniqueness_ratio must be in [0, 100]");
  }
  if (!(lr_max_diff >= 0.0)) return SetError(error, "dense lr_max_diff must be >= 0");
  if (!(multiview_tolerance > 0.0)) return SetError(error, "dense multiview_tolerance must be > 0");
  if (!(depth_range_margin >= 0.0) || depth_range_margin >= 1.0) {
    return SetError(error, "dense depth_range_margin must be in [0, 1)");
  }
  if (!(sweep_min_baseline_ratio > 0.0) || !(sweep_max_baseline_ratio > sweep_min_baseline_ratio)) {
    return SetError(error, "dense sweep baseline ratios need 0 < min < max");
  }
  if (sweep_planes < 3) return SetError(error, "dense sweep_planes must be >= 3");
  if (sweep_window < 3 || sweep_window % 2 == 0) {
    return SetError(error, "dense sweep_window must be odd and >= 3");
  }
  if (!(sweep_min_ncc >= -1.0) || sweep_min_ncc > 1.0) {
    return SetError(error, "dense sweep_min_ncc must be in [-1, 1]");
  }
  if (!(sweep_min_parallax_px >= 0.0)) return SetError(error, "dense sweep_min_parallax_px must be >= 0");
  if (sweep_max_plane_disagreement < 0) {
    return SetError(error, "dense sweep_max_plane_disagreement must be >= 0");
  }
  return true;
}

double DepthMap::Coverage() const {
  if (depth.empty()) return 0.0;
  return static_cast<double>(cv::countNonZero(depth)) / static_cast<double>(depth.total());
}

void OpenCvIntrinsics(const core::Camera& camera, double scale_x, double scale_y, cv::Mat* k,
                      cv::Mat* distortion) {
  const std::vector<double>& p = camera.params;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  *distortion = cv::Mat::zeros(1, 4, CV_64F);
  auto d = [&](int i, double v) { distortion->at<double>(0, i) = v; };
  if (p.size() != core::CameraModelNumParams(camera.model)) {
    throw std::invalid_argument("camera " + std::to_string(camera.camera_id) +
                                ": wrong parameter count");
  }
  switch (camera.model) {
    case core::CameraModelId::kSimplePinhole:
      fx = fy = p[0], cx = p[1], cy = p[2];
      break;
    case core::CameraModelId::kPinhole:
      fx = p[0], fy = p[1], cx = p[2], cy = p[3];
      break;
    case core::CameraModelId::kSimpleRadial:
      fx = fy = p[0], cx = p[1], cy = p[2];
      d(0, p[3]);
      break;
    case core::CameraModelId::kRadial:
      fx = fy = p[0], cx = p[1], cy = p[2];
      d(0, p[3]);
      d(1, p[4]);
      break;
    case core::CameraModelId::kOpenCv:
      fx = p[0], fy = p[1], cx = p[2], cy = p[3];
      d(0, p[4]);
      d(1, p[5]);
      d(2, p[6]);
      d(3, p[7]);
      break;
  }
  // COLMAP puts the top-left pixel's centre at (0.5, 0.5), OpenCV at (0, 0).
  *k = (cv::Mat_<double>(3, 3) << fx * scale_x, 0, cx * scale_x - 0.5, 0, fy * scale_y,
        cy * scale_y - 0.5, 0, 0, 1);
}

std::vector<uint32_t> SelectStereoNeighbors(const core::Map& map, const core::Node& node,
                                            const DenseStereoOptions& options) {
  const std::vector<double> depths = SfmDepths(map, node);
  if (depths.empty()) return {};
  const double z_median = Quantile(depths, 0.5);
  const Eigen::Vector3d centre = node.world_from_camera.translation;
  const Eigen::Vector3d axis = OpticalAxis(node);
  std::vector<std::pair<double, uint32_t>> ranked;
  for (const core::Node& other : map.nodes) {
    if (other.node_id == node.node_id || other.model_id != node.model_id) continue;
    const Eigen::Vector3d b = other.world_from_camera.translation - centre;
    const double length = b.norm();
    if (!(length > 0.0)) continue;
    const double tri = Deg(2.0 * std::atan(length / (2.0 * z_median)));
    if (tri < options.min_triangulation_angle_deg || tri > options.max_triangulation_angle_deg) {
      continue;
    }
    const Eigen::Vector3d other_axis = OpticalAxis(other);
    if (Deg(std::acos(std::clamp(axis.dot(other_axis), -1.0, 1.0))) > options.max_view_angle_deg) {
      continue;
    }
    const Eigen::Vector3d direction = b / length;
    const double off_axis = std::min(Deg(std::acos(std::min(1.0, std::abs(direction.dot(axis))))),
                                     Deg(std::acos(std::min(1.0, std::abs(direction.dot(other_axis))))));
    if (off_axis < options.min_baseline_axis_angle_deg) continue;
    std::vector<uint32_t> shared;
    std::set_intersection(node.visible_point_ids.begin(), node.visible_point_ids.end(),
                          other.visible_point_ids.begin(), other.visible_point_ids.end(),
                          std::back_inserter(shared));
    if (static_cast<int>(shared.size()) < options.min_shared_points) continue;
    ranked.emplace_back(std::abs(tri - options.target_triangulation_angle_deg), other.node_id);
  }
  std::sort(ranked.begin(), ranked.end());
  std::vector<uint32_t> ids;
  for (size_t i = 0; i < ranked.size() && static_cast<int>(i) < options.num_neighbors; ++i) {
    ids.push_back(ranked[i].second);
  }
  return ids;
}

std::vector<uint32_t> SelectSweepNeighbors(const core::Map& map, const core::Node& node,
                                           const DenseStereoOptions& options) {
  const std::vector<double> depths = SfmDepths(map, node);
  if (depths.empty()) return {};
  const double z_median = Quantile(depths, 0.5);
  const Eigen::Vector3d centre = node.world_from_camera.translation;
  const Eigen::Vector3d axis = OpticalAxis(node);
  std::vector<std::pair<double, uint32_t>> ranked;
  for (const core::Node& other : map.nodes) {
    if (other.node_id == node.node_id || other.model_id != node.model_id) continue;
    const double ratio = (other.world_from_camera.translation - centre).norm() / z_median;
    if (ratio < options.sweep_min_baseline_ratio || ratio > options.sweep_max_baseline_ratio) {
      continue;
    }
    if (Deg(std::acos(std::clamp(axis.dot(OpticalAxis(other)), -1.0, 1.0))) >
        options.max_view_angle_deg) {
      continue;
    }
    std::vector<uint32_t> shared;
    std::set_intersection(node.visible_point_ids.begin(), node.visible_point_ids.end(),
                          other.visible_point_ids.begin(), other.visible_point_ids.end(),
                          std::back_inserter(shared));
    if (static_cast<int>(shared.size()) < options.min_shared_points) continue;
    ranked.emplace_back(std::abs(std::log(ratio / options.sweep_target_baseline_ratio)),
                        other.node_id);
  }
  std::sort(ranked.begin(), ranked.end());
  std::vector<uint32_t> ids;
  for (size_t i = 0; i < ranked.size() && static_cast<int>(i) < options.num_neighbors; ++i) {
    ids.push_back(ranked[i].second);
  }
  return ids;
}

std::optional<DepthMap> ComputeDepthMap(const core::Map& map, const core::Node& reference,
                                        const cv::Mat& reference_image,
                                        const std::vector<const core::Node*>& neighbors,
                                        const std::vector<cv::Mat>& neighbor_images,
                                        const DenseStereoOptions& options, std::string* reason,
                                        bool plane_sweep) {
  std::string check;
  if (!options.Check(&check)) throw std::invalid_argument(check);
  if (neighbors.empty() || neighbors.size() != neighbor_images.size() || neighbors.size() > 2) {
    throw std::invalid_argument("ComputeDepthMap needs 1 or 2 neighbours, each with an image");
  }
  const core::Camera& camera = CameraOf(map, reference);
  if (reference_image.empty() || reference_image.cols != static_cast<int>(camera.width) ||
      reference_image.rows != static_cast<int>(camera.height)) {
    SetError(reason, "image " + reference.image_name + " is empty or not " +
                         std::to_string(camera.width) + "x" + std::to_string(camera.height));
    return std::nullopt;
  }
  for (size_t i = 0; i < neighbors.size(); ++i) {
    const core::Camera& c = CameraOf(map, *neighbors[i]);
    if (neighbor_images[i].empty() || neighbor_images[i].cols != static_cast<int>(c.width) ||
        neighbor_images[i].rows != static_cast<int>(c.height)) {
      SetError(reason, "image " + neighbors[i]->image_name + " is empty or not " +
                           std::to_string(c.width) + "x" + std::to_string(c.height));
      return std::nullopt;
    }
  }
  const std::vector<double> depths = SfmDepths(map, reference);
  if (depths.size() < 3) {
    SetError(reason, "fewer than 3 SfM points in front of the camera");
    return std::nullopt;
  }
  const cv::Size size = ScaledSize(camera, options.max_width);
  const cv::Mat grey = ToGrey(reference_image);
  std::vector<cv::Mat> pair_depths;
  std::string last_reason;
  if (plane_sweep) {
    std::vector<cv::Mat> greys;
    for (const cv::Mat& image : neighbor_images) greys.push_back(ToGrey(image));
    cv::Mat depth;
    if (!SweepDepth(map, reference, grey, neighbors, greys, depths, options, size, &depth,
                    reason)) {
      return std::nullopt;
    }
    pair_depths.push_back(depth);
  }
  for (size_t i = 0; i < neighbors.size() && !plane_sweep; ++i) {
    cv::Mat depth;
    if (PairDepth(map, reference, grey, *neighbors[i], ToGrey(neighbor_images[i]), depths, options,
                  size, &depth, &last_reason)) {
      pair_depths.push_back(depth);
    }
  }
  if (pair_depths.empty()) {
    SetError(reason, last_reason);
    return std::nullopt;
  }
  DepthMap out;
  out.node_id = reference.node_id;
  out.plane_sweep = plane_sweep;
  for (const core::Node* n : neighbors) out.neighbor_node_ids.push_back(n->node_id);
  const double sx = static_cast<double>(size.width) / static_cast<double>(camera.width);
  const double sy = static_cast<double>(size.height) / static_cast<double>(camera.height);
  cv::Mat k, distortion;
  OpenCvIntrinsics(camera, sx, sy, &k, &distortion);
  out.camera.camera_id = camera.camera_id;
  out.camera.model = core::CameraModelId::kPinhole;
  out.camera.width = static_cast<uint64_t>(size.width);
  out.camera.height = static_cast<uint64_t>(size.height);
  // Back to COLMAP's pixel convention.
  out.camera.params = {k.at<double>(0, 0), k.at<double>(1, 1), k.at<double>(0, 2) + 0.5,
                       k.at<double>(1, 2) + 0.5};
  if (pair_depths.size() == 1) {
    out.depth = pair_depths[0];
  } else {
    // Multi-view consistency: keep a pixel only when both pairs measure the same depth.
    out.depth = cv::Mat::zeros(size, CV_32F);
    for (int v = 0; v < size.height; ++v) {
      const float* a = pair_depths[0].ptr<float>(v);
      const float* b = pair_depths[1].ptr<float>(v);
      float* o = out.depth.ptr<float>(v);
      for (int u = 0; u < size.width; ++u) {
        if (a[u] > 0.0f && b[u] > 0.0f &&
            std::abs(a[u] - b[u]) <= options.multiview_tolerance * std::min(a[u], b[u])) {
          o[u] = 0.5f * (a[u] + b[u]);
        }
      }
    }
    if (cv::countNonZero(out.depth) == 0) {
      SetError(reason, "no pixel consistent across both neighbours");
      return std::nullopt;
    }
  }
  return out;
}

std::vector<DepthMap> ComputeDepthMaps(
    const core::Map& map, const std::function<std::filesystem::path(const core::Node&)>& image_path,
    const DenseStereoOptions& options, DenseStereoStats* stats,
    const std::function<void(const std::string&)>& progress) {
  const auto start = std::chrono::steady_clock::now();
  DenseStereoStats local;
  local.nodes = map.nodes.size();
  std::unordered_map<uint32_t, const core::Node*> by_id;
  for (const core::Node& n : map.nodes) by_id[n.node_id] = &n;
  // Full-resolution grey images, loaded once (a failed load is remembered as empty).
  std::map<uint32_t, cv::Mat> images;
  auto image_of = [&](const core::Node& node) -> const cv::Mat& {
    auto it = images.find(node.node_id);
    if (it != images.end()) return it->second;
    cv::Mat image;
    try {
      image = cv::imread(image_path(node).string(), cv::IMREAD_GRAYSCALE);
    } catch (const cv::Exception&) {
      image.release();
    }
    if (image.empty()) {
      ++local.images_unreadable;
      local.warnings.push_back("dense: cannot read " + image_path(node).string());
    }
    return images.emplace(node.node_id, image).first->second;
  };
  std::vector<DepthMap> out;
  size_t failures = 0;
  std::string first_failure;
  const size_t step = std::max<size_t>(1, map.nodes.size() / 10);
  for (size_t i = 0; i < map.nodes.size(); ++i) {
    const core::Node& node = map.nodes[i];
    std::vector<uint32_t> ids = SelectStereoNeighbors(map, node, options);
    const bool sweep = ids.empty() && options.plane_sweep;
    if (sweep) ids = SelectSweepNeighbors(map, node, options);
    if (ids.empty()) {
      ++local.nodes_without_neighbor;
    } else {
      std::vector<const core::Node*> neighbors;
      std::vector<cv::Mat> neighbor_images;
      for (uint32_t id : ids) {
        const cv::Mat& image = image_of(*by_id.at(id));
        if (image.empty()) continue;
        neighbors.push_back(by_id.at(id));
        neighbor_images.push_back(image);
      }
      const cv::Mat& reference = image_of(node);
      if (!reference.empty() && !neighbors.empty()) {
        std::string reason;
        std::optional<DepthMap> depth =
            ComputeDepthMap(map, node, reference, neighbors, neighbor_images, options, &reason, sweep);
        bool swept = sweep;
        if (!depth && !sweep && options.plane_sweep) {
          // Rectified SGBM found nothing consistent (e.g. a disparity range beyond the cap):
          // the plane sweep handles any relative pose.
          std::vector<const core::Node*> sweep_neighbors;
          std::vector<cv::Mat> sweep_images;
          for (uint32_t id : SelectSweepNeighbors(map, node, options)) {
            const cv::Mat& image = image_of(*by_id.at(id));
            if (image.empty()) continue;
            sweep_neighbors.push_back(by_id.at(id));
            sweep_images.push_back(image);
          }
          if (!sweep_neighbors.empty()) {
            depth = ComputeDepthMap(map, node, reference, sweep_neighbors, sweep_images, options,
                                    &reason, true);
            swept = true;
          }
        }
        if (depth) {
          if (depth->neighbor_node_ids.size() == 1) ++local.nodes_single_neighbor;
          if (swept) ++local.nodes_plane_sweep;
          local.mean_coverage += depth->Coverage();
          out.push_back(std::move(*depth));
        } else {
          if (failures++ == 0) first_failure = node.image_name + ": " + reason;
        }
      }
      // Images of nodes far behind in the walk are rarely needed again.
      if (images.size() > 400) images.clear();
    }
    if (progress && ((i + 1) % step == 0 || i + 1 == map.nodes.size())) {
      progress("depth maps " + std::to_string(i + 1) + "/" + std::to_string(map.nodes.size()) +
               " nodes, " + std::to_string(out.size()) + " with depth");
    }
  }
  if (failures > 0) {
    local.warnings.push_back("dense: " + std::to_string(failures) +
                             " node(s) got no depth map (first: " + first_failure + ")");
  }
  local.depth_maps = out.size();
  if (!out.empty()) local.mean_coverage /= static_cast<double>(out.size());
  local.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  if (stats) *stats = std::move(local);
  return out;
}

bool ColmapHasCudaPatchMatch(const std::string& colmap_binary, const std::filesystem::path& scratch,
                             std::string* detail) {
  std::error_code ec;
  std::filesystem::create_directories(scratch, ec);
  const std::filesystem::path log = scratch / "patch_match_probe.log";
  bool requires_cuda = false;
  std::string error;
  const int code = RunLoggedProcess(
      {colmap_binary, "patch_match_stereo", "--workspace_path", scratch.string()},
      {"QT_QPA_PLATFORM=offscreen"}, log,
      [&](const std::string& line) {
        if (line.find("requires CUDA") != std::string::npos) requires_cuda = true;
      },
      &error);
  if (requires_cuda) {
    SetError(detail, "colmap patch_match_stereo requires CUDA, which this build lacks (" +
                         log.string() + ")");
    return false;
  }
  if (code == 127) {
    SetError(detail, "cannot run " + colmap_binary + ": " + error);
    return false;
  }
  SetError(detail, "colmap patch_match_stereo did not report missing CUDA (exit " +
                       std::to_string(code) + ", " + log.string() + ")");
  return true;
}

}  // namespace emloc::mapping
