#pragma once

// Visibility by ray-casting against dense depth maps (DESIGN.md stage 1, step 7; the paper's
// visibility figure). For every node, every map point of the node's model is a candidate when it
// lies in the node's frustum (projects inside the depth map's image) and range
// (0 < z <= max_range). A candidate at pixel (u, v) with depth z along the node's optical axis is
//   - visible when the node has a depth measurement D there and z <= D * (1 + depth_tolerance):
//     nothing measured lies in front of it, the ray from the node centre reaches it;
//   - occluded (not visible) when z > D * (1 + depth_tolerance);
//   - without a measurement at (u, v) (no depth map, or a hole): the nearest measurement within
//     hole_radius pixels stands in (the smallest, so a hole next to an occluder never lets a point
//     through); when there is none, the point is visible only if SfM observed it from one of
//     the node's sfm_neighbor_nodes nearest nodes of the same model (camera-centre distance) and
//     it lies within that neighbourhood's depth range; otherwise it is rejected.
// A node's own SfM observations always stay visible (they were matched in its image). Results are
// merged into Node::visible_point_ids (sorted, unique).
//
// Frames and units: points in the world frame of their model, depth maps in the node's camera
// frame (see dense_stereo.h), all in map units.

#include <cstddef>
#include <string>
#include <vector>

#include "emloc/core/map.h"
#include "emloc/mapping/dense_stereo.h"

namespace emloc::mapping {

struct VisibilityOptions {
  // Relative depth tolerance of the occlusion test (surface noise, depth-map resolution).
  double depth_tolerance = 0.05;
  // Range: largest depth; <= 0 means range_factor x the node's largest (98th percentile) SfM depth.
  double max_range = 0.0;
  // Range when max_range <= 0, as a multiple of the node's SfM depth (98th percentile).
  double range_factor = 1.5;
  // A hole in the depth map borrows the smallest depth within this many pixels (0: none).
  int hole_radius = 1;
  // Without a depth measurement: nearest nodes (same model) whose SfM observations vouch for a
  // point (0: points without a measurement are always rejected).
  int sfm_neighbor_nodes = 4;

  bool Check(std::string* error) const;
};

struct VisibilityStats {
  size_t nodes = 0;
  size_t nodes_with_depth = 0;
  double mean_visible_sfm = 0.0;    // per node, SfM observations only (before)
  double mean_visible_after = 0.0;  // per node, after ray-casting
  size_t candidates = 0;            // in frustum and range, not already SfM-visible
  size_t added_by_depth = 0;        // unoccluded against a depth measurement
  size_t rejected_occluded = 0;
  size_t added_by_sfm_neighbors = 0;  // no measurement; a nearby node's SfM saw it
  size_t rejected_no_depth = 0;
  // Check of the depth maps against SfM: a node's own SfM points (in frustum, with a depth
  // measurement) that the occlusion test would also accept, and their median relative depth error.
  size_t sfm_points_with_depth = 0;
  size_t sfm_points_unoccluded = 0;
  double median_sfm_depth_error = 0.0;
  double seconds = 0.0;
};

// Ray-casts every node of `map` against `depth_maps` (each names its node; nodes without one use
// the no-measurement rule) and adds the visible points to the nodes. Throws std::invalid_argument
// when a depth map names an unknown node or its size does not match its camera.
VisibilityStats RayCastVisibility(core::Map* map, const std::vector<DepthMap>& depth_maps,
                                  const VisibilityOptions& options);

// "mean visible points per node: SfM 123.4, after ray-casting 456.7 (x3.70); ..." for progress
// output and the map's provenance.
std::string VisibilitySummary(const VisibilityStats& stats);

}  // namespace emloc::mapping
