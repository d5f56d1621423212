#include "emloc/mapping/visibility.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>
#include <unordered_map>

namespace emloc::mapping {
namespace {

bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

// 98th percentile of the depths of `ids` in the camera `camera_from_world`; 0 when none.
double FarSfmDepth(const core::Map& map, const std::vector<uint32_t>& ids,
                   const core::Rigid3d& camera_from_world) {
  std::vector<double> depths;
  depths.reserve(ids.size());
  for (uint32_t id : ids) {
    const double z = (camera_from_world * map.points[id].point_in_world).z();
    if (z > 0.0) depths.push_back(z);
  }
  if (depths.empty()) return 0.0;
  const size_t i = static_cast<size_t>(0.98 * static_cast<double>(depths.size() - 1));
  std::nth_element(depths.begin(), depths.begin() + i, depths.end());
  return depths[i];
}

// The depth at (u, v), or the smallest within `radius` when (u, v) has none; 0 when none at all.
float LookupDepth(const cv::Mat& depth, int u, int v, int radius) {
  const float centre = depth.at<float>(v, u);
  if (centre > 0.0f) return centre;
  float best = 0.0f;
  for (int dv = -radius; dv <= radius; ++dv) {
    const int y = v + dv;
    if (y < 0 || y >= depth.rows) continue;
    for (int du = -radius; du <= radius; ++du) {
      const int x = u + du;
      if (x < 0 || x >= depth.cols) continue;
      const float d = depth.at<float>(y, x);
      if (d > 0.0f && (best == 0.0f || d < best)) best = d;
    }
  }
  return best;
}

}  // namespace

bool VisibilityOptions::Check(std::string* error) const {
  if (!(depth_tolerance >= 0.0) || !std::isfinite(depth_tolerance)) {
    return SetError(error, "visibility depth_tolerance must be >= 0");
  }
  if (!std::isfinite(max_range)) return SetError(error, "visibility max_range must be finite");
  if (!(range_factor > 0.0) || !std::isfinite(range_factor)) {
    return SetError(error, "visibility range_factor must be > 0");
  }
  if (hole_radius < 0) return SetError(error, "visibility hole_radius must be >= 0");
  if (sfm_neighbor_nodes < 0) return SetError(error, "visibility sfm_neighbor_nodes must be >= 0");
  return true;
}

VisibilityStats RayCastVisibility(core::Map* map, const std::vector<DepthMap>& depth_maps,
                                  const VisibilityOptions& options) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument(error);
  if (!map) throw std::invalid_argument("RayCastVisibility: no map");
  const auto start = std::chrono::steady_clock::now();
  VisibilityStats stats;
  stats.nodes = map->nodes.size();
  // Points by dense position; the graph builder numbers them 0..n-1, other maps are remapped.
  std::unordered_map<uint32_t, size_t> point_index;
  for (size_t i = 0; i < map->points.size(); ++i) point_index[map->points[i].point_id] = i;
  std::unordered_map<uint32_t, size_t> node_index;
  for (size_t i = 0; i < map->nodes.size(); ++i) node_index[map->nodes[i].node_id] = i;
  std::vector<const DepthMap*> depth_of(map->nodes.size(), nullptr);
  for (const DepthMap& d : depth_maps) {
    const auto it = node_index.find(d.node_id);
    if (it == node_index.end()) {
      throw std::invalid_argument("depth map of unknown node " + std::to_string(d.node_id));
    }
    if (d.depth.type() != CV_32F || d.depth.cols != static_cast<int>(d.camera.width) ||
        d.depth.rows != static_cast<int>(d.camera.height)) {
      throw std::invalid_argument("depth map of node " + std::to_string(d.node_id) +
                                  " does not match its camera size or is not CV_32F");
    }
    std::string reason;
    if (!d.camera.Check(&reason)) {
      throw std::invalid_argument("depth map of node " + std::to_string(d.node_id) + ": " + reason);
    }
    depth_of[it->second] = &d;
  }
  // SfM visibility as positions into map->points, and the per-model point lists.
  std::vector<std::vector<uint32_t>> sfm(map->nodes.size());
  double sum_before = 0.0;
  for (size_t i = 0; i < map->nodes.size(); ++i) {
    for (uint32_t id : map->nodes[i].visible_point_ids) {
      const auto it = point_index.find(id);
      if (it == point_index.end()) {
        throw std::invalid_argument("node " + std::to_string(map->nodes[i].node_id) +
                                    " sees unknown point " + std::to_string(id));
      }
      sfm[i].push_back(static_cast<uint32_t>(it->second));
    }
    std::sort(sfm[i].begin(), sfm[i].end());
    sum_before += static_cast<double>(sfm[i].size());
  }
  // A point belongs to the model of the nodes that observe it (points are per sub-model).
  std::vector<uint32_t> point_model(map->points.size(), core::kInvalidId);
  for (size_t i = 0; i < map->nodes.size(); ++i) {
    for (uint32_t p : sfm[i]) point_model[p] = map->nodes[i].model_id;
  }

  double sum_after = 0.0;
  std::vector<double> sfm_errors;
  for (size_t i = 0; i < map->nodes.size(); ++i) {
    core::Node& node = map->nodes[i];
    const core::Rigid3d camera_from_world = node.world_from_camera.Inverse();
    const DepthMap* depth = depth_of[i];
    if (depth) ++stats.nodes_with_depth;
    const double far = FarSfmDepth(*map, sfm[i], camera_from_world);
    const double range = options.max_range > 0.0 ? options.max_range : options.range_factor * far;
    // The projection: the depth map's camera, or (without one) the node's own camera.
    const core::Camera* camera = depth ? &depth->camera : nullptr;
    if (!camera) {
      for (const core::Camera& c : map->cameras) {
        if (c.camera_id == node.camera_id) camera = &c;
      }
    }
    // The SfM neighbourhood for points without a measurement.
    std::vector<uint32_t> vouched;
    if (options.sfm_neighbor_nodes > 0) {
      std::vector<std::pair<double, size_t>> nearest;
      for (size_t j = 0; j < map->nodes.size(); ++j) {
        if (j == i || map->nodes[j].model_id != node.model_id) continue;
        nearest.emplace_back(
            (map->nodes[j].world_from_camera.translation - node.world_from_camera.translation)
                .squaredNorm(),
            j);
      }
      const size_t k = std::min(nearest.size(), static_cast<size_t>(options.sfm_neighbor_nodes));
      std::partial_sort(nearest.begin(), nearest.begin() + k, nearest.end());
      for (size_t n = 0; n < k; ++n) {
        const auto& ids = sfm[nearest[n].second];
        vouched.insert(vouched.end(), ids.begin(), ids.end());
      }
      std::sort(vouched.begin(), vouched.end());
      vouched.erase(std::unique(vouched.begin(), vouched.end()), vouched.end());
    }
    std::vector<uint32_t> visible = sfm[i];
    if (depth) {
      // The depth map against the node's own SfM points.
      for (uint32_t p : sfm[i]) {
        const Eigen::Vector3d in_camera = camera_from_world * map->points[p].point_in_world;
        const std::optional<Eigen::Vector2d> pixel = depth->camera.ImgFromCam(in_camera);
        if (!pixel) continue;
        const int u = static_cast<int>(std::floor(pixel->x()));
        const int v = static_cast<int>(std::floor(pixel->y()));
        if (u < 0 || v < 0 || u >= depth->depth.cols || v >= depth->depth.rows) continue;
        const float measured = depth->depth.at<float>(v, u);
        if (!(measured > 0.0f)) continue;
        ++stats.sfm_points_with_depth;
        if (in_camera.z() <= measured * (1.0 + options.depth_tolerance)) ++stats.sfm_points_unoccluded;
        sfm_errors.push_back(std::abs(measured - in_camera.z()) / in_camera.z());
      }
    }
    if (camera && range > 0.0) {
      const int width = static_cast<int>(camera->width);
      const int height = static_cast<int>(camera->height);
      for (size_t p = 0; p < map->points.size(); ++p) {
        if (point_model[p] != node.model_id && point_model[p] != core::kInvalidId) continue;
        if (std::binary_search(sfm[i].begin(), sfm[i].end(), static_cast<uint32_t>(p))) continue;
        const Eigen::Vector3d in_camera = camera_from_world * map->points[p].point_in_world;
        const double z = in_camera.z();
        if (!(z > 0.0) || z > range) continue;
        const std::optional<Eigen::Vector2d> pixel = camera->ImgFromCam(in_camera);
        if (!pixel) continue;
        // COLMAP pixels: pixel (u, v) covers [u, u + 1) x [v, v + 1).
        const int u = static_cast<int>(std::floor(pixel->x()));
        const int v = static_cast<int>(std::floor(pixel->y()));
        if (u < 0 || v < 0 || u >= width || v >= height) continue;
        ++stats.candidates;
        const float measured = depth ? LookupDepth(depth->depth, u, v, options.hole_radius) : 0.0f;
        if (measured > 0.0f) {
          if (z <= static_cast<double>(measured) * (1.0 + options.depth_tolerance)) {
            visible.push_back(static_cast<uint32_t>(p));
            ++stats.added_by_depth;
          } else {
            ++stats.rejected_occluded;
          }
        } else if (std::binary_search(vouched.begin(), vouched.end(), static_cast<uint32_t>(p))) {
          visible.push_back(static_cast<uint32_t>(p));
          ++stats.added_by_sfm_neighbors;
        } else {
          ++stats.rejected_no_depth;
        }
      }
    }
    std::sort(visible.begin(), visible.end());
    node.visible_point_ids.clear();
    node.visible_point_ids.reserve(visible.size());
    for (uint32_t p : visible) node.visible_point_ids.push_back(map->points[p].point_id);
    std::sort(node.visible_point_ids.begin(), node.visible_point_ids.end());
    sum_after += static_cast<double>(visible.size());
  }
  if (!map->nodes.empty()) {
    stats.mean_visible_sfm = sum_before / static_cast<double>(map->nodes.size());
    stats.mean_visible_after = sum_after / static_cast<double>(map->nodes.size());
  }
  if (!sfm_errors.empty()) {
    std::nth_element(sfm_errors.begin(), sfm_errors.begin() + sfm_errors.size() / 2,
                     sfm_errors.end());
    stats.median_sfm_depth_error = sfm_errors[sfm_errors.size() / 2];
  }
  stats.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return stats;
}

std::string VisibilitySummary(const VisibilityStats& s) {
  char buffer[768];
  const double ratio = s.mean_visible_sfm > 0.0 ? s.mean_visible_after / s.mean_visible_sfm : 0.0;
  std::snprintf(buffer, sizeof(buffer),
                "mean visible points per node: SfM %.1f, after ray-casting %.1f (x%.2f); %zu/%zu "
                "nodes with a depth map; added %zu by depth, %zu by nearby SfM; rejected %zu "
                "occluded, %zu without depth; depth maps vs own SfM points: %.0f %% of %zu "
                "unoccluded, median depth error %.1f %%",
                s.mean_visible_sfm, s.mean_visible_after, ratio, s.nodes_with_depth, s.nodes,
                s.added_by_depth, s.added_by_sfm_neighbors, s.rejected_occluded,
                s.rejected_no_depth,
                s.sfm_points_with_depth ? 100.0 * static_cast<double>(s.sfm_points_unoccluded) /
                                              static_cast<double>(s.sfm_points_with_depth)
                                        : 0.0,
                s.sfm_points_with_depth, 100.0 * s.median_sfm_depth_error);
  return buffer;
}

}  // namespace emloc::mapping
