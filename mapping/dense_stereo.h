#pragma once

// Dense depth on CPU for image-only mapping (DESIGN.md stage 1, step 3). COLMAP's PatchMatch
// stereo needs CUDA (Debian's colmap has none), so each registered image (the reference) is
// paired with 1-2 neighbouring registered images of the same sub-model, chosen from the SfM poses:
//   - triangulation angle at the reference's median SfM depth within [min, max],
//   - optical axes at most max_view_angle apart,
//   - the baseline at least min_baseline_axis_angle away from both optical axes (forward motion
//     puts the epipole inside the image, where rectification degenerates),
//   - at least min_shared_points SfM points seen by both.
// Per pair: both images are downscaled (width <= max_width), rectified from the SfM poses with
// cv::stereoRectify on the undistorted intrinsics, matched with cv::StereoSGBM in both directions
// (left-right consistency: |d_left(x) - d_right(x - d_left(x))| <= lr_max_diff), triangulated and
// rotated back into the reference camera. With two neighbours a pixel is kept only when both
// pairs agree within multiview_tolerance (relative depth): the point seen with neighbour 1
// re-projects to the same depth with neighbour 2. With one neighbour only the left-right check
// applies (counted in the stats).
//
// Forward motion (a walk along a corridor) leaves no rectifiable pair. Nodes without one fall back
// to a plane sweep (Collins 1996) in the reference view: fronto-parallel planes uniform in inverse
// depth over the SfM depth range; each neighbour (same model, view angle and shared points as
// above, baseline / median depth within [sweep_min_baseline_ratio, sweep_max_baseline_ratio]) is
// warped onto each plane by its homography and scored with ZNCC; the plane with the best summed
// score wins (parabolic refinement in inverse depth). Kept only when the mean ZNCC is at least
// sweep_min_ncc, the pixel's image motion over the depth range is at least sweep_min_parallax_px
// in every neighbour (no depth near the epipole), and, with two neighbours, both neighbours' own
// best planes agree within sweep_max_plane_disagreement planes (multi-view consistency).
//
// Frames and units: a depth map lives in the reference node's camera frame (x right, y down,
// z forward); depth = z, in map units; 0 = no measurement. Its pixel grid is `camera`, an
// undistorted PINHOLE camera at the downscaled resolution (COLMAP pixel convention).

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "emloc/core/map.h"

namespace emloc::mapping {

struct DenseStereoOptions {
  // Depth maps (and the stereo matching) at most this many pixels wide.
  int max_width = 320;
  // Neighbours per reference image (1 or 2).
  int num_neighbors = 2;
  // Triangulation angle at the reference's median SfM depth, degrees.
  double min_triangulation_angle_deg = 3.0;
  double max_triangulation_angle_deg = 40.0;
  // Preferred triangulation angle when ranking candidates, degrees.
  double target_triangulation_angle_deg = 10.0;
  // Largest angle between the two optical axes, degrees.
  double max_view_angle_deg = 45.0;
  // Smallest angle between the baseline and either optical axis, degrees.
  double min_baseline_axis_angle_deg = 50.0;
  // SfM points both images must observe.
  int min_shared_points = 15;
  // SGBM matching block size (odd, >= 1).
  int sgbm_block_size = 5;
  // SGBM disparity range cap (pixels at the downscaled resolution, rounded up to 16).
  int max_disparities = 128;
  // SGBM uniqueness ratio (percent).
  int sgbm_uniqueness_ratio = 10;
  // Left-right consistency: largest disparity difference, pixels.
  double lr_max_diff = 1.0;
  // Multi-view consistency: largest relative depth difference between the two pairs.
  double multiview_tolerance = 0.03;
  // Depths outside [min, max] x the reference's SfM depth range are discarded as outliers.
  double depth_range_margin = 0.25;
  // Plane-sweep fallback for nodes without a rectifiable neighbour.
  bool plane_sweep = true;
  // Baseline / median SfM depth of plane-sweep neighbours.
  double sweep_min_baseline_ratio = 0.02;
  double sweep_max_baseline_ratio = 0.6;
  // Preferred baseline / median depth when ranking plane-sweep neighbours.
  double sweep_target_baseline_ratio = 0.12;
  // Depth planes (uniform in inverse depth).
  int sweep_planes = 64;
  // ZNCC window (odd, pixels).
  int sweep_window = 7;
  // Smallest mean ZNCC of the winning plane.
  double sweep_min_ncc = 0.6;
  // Smallest image motion of a pixel over the whole depth range, pixels (downscaled image).
  double sweep_min_parallax_px = 4.0;
  // Largest difference (planes) between the two neighbours' own best planes.
  int sweep_max_plane_disagreement = 2;

  bool Check(std::string* error) const;
};

struct DepthMap {
  uint32_t node_id = 0;
  core::Camera camera;  // PINHOLE, undistorted, downscaled: the depth map's pixel grid
  cv::Mat depth;        // CV_32F, rows = camera.height, cols = camera.width; z, 0 = none
  std::vector<uint32_t> neighbor_node_ids;
  bool plane_sweep = false;  // made by the plane-sweep fallback (else rectified SGBM)
  // Fraction of pixels with a depth.
  double Coverage() const;
};

struct DenseStereoStats {
  size_t nodes = 0;
  size_t depth_maps = 0;            // nodes with a depth map
  size_t nodes_without_neighbor = 0;
  size_t nodes_single_neighbor = 0;  // only the left-right check applied
  size_t nodes_plane_sweep = 0;      // depth maps from the plane-sweep fallback
  size_t images_unreadable = 0;
  double mean_coverage = 0.0;        // over the depth maps
  double seconds = 0.0;
  std::vector<std::string> warnings;
};

// Neighbours for stereo (node ids, best first, at most options.num_neighbors) of `node` among
// the map's nodes of the same model, by the criteria above. `node` must belong to `map`.
std::vector<uint32_t> SelectStereoNeighbors(const core::Map& map, const core::Node& node,
                                            const DenseStereoOptions& options);

// Plane-sweep neighbours of `node` (fallback when SelectStereoNeighbors finds none).
std::vector<uint32_t> SelectSweepNeighbors(const core::Map& map, const core::Node& node,
                                           const DenseStereoOptions& options);

// Pinhole intrinsics (fx, fy, cx, cy in OpenCV's pixel convention, centre of the top-left pixel at
// 0) and OpenCV distortion (k1, k2, p1, p2) of a map camera whose image is resized by
// (scale_x, scale_y). Throws std::invalid_argument on a wrong parameter count.
void OpenCvIntrinsics(const core::Camera& camera, double scale_x, double scale_y, cv::Mat* k,
                      cv::Mat* distortion);

// The depth map of `reference` from stereo (rectified SGBM, or with `plane_sweep` the sweep) with
// `neighbors` (1 or 2; their images given in the
// same order). Images are 8-bit grey or colour at the cameras' full resolution. nullopt (with
// *reason) when nothing survives or an input is unusable; throws std::invalid_argument when the
// nodes' cameras are missing from the map.
std::optional<DepthMap> ComputeDepthMap(const core::Map& map, const core::Node& reference,
                                        const cv::Mat& reference_image,
                                        const std::vector<const core::Node*>& neighbors,
                                        const std::vector<cv::Mat>& neighbor_images,
                                        const DenseStereoOptions& options, std::string* reason,
                                        bool plane_sweep = false);

// Depth maps of every node whose image `image_path(node)` can be read and has a neighbour.
// `progress` (may be empty) gets a line every ~10 % of the nodes.
std::vector<DepthMap> ComputeDepthMaps(
    const core::Map& map, const std::function<std::filesystem::path(const core::Node&)>& image_path,
    const DenseStereoOptions& options, DenseStereoStats* stats,
    const std::function<void(const std::string&)>& progress = {});

// Whether the colmap binary at `colmap_binary` offers patch_match_stereo with CUDA (it prints
// "requires CUDA" on Debian's build). *detail receives the reason.
bool ColmapHasCudaPatchMatch(const std::string& colmap_binary, const std::filesystem::path& scratch,
                             std::string* detail);

}  // namespace emloc::mapping
