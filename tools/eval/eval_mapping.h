#pragma once

// emloc_eval mapping: SfM accuracy of image-only map building against Middlebury ground truth.
//
// Without --map it builds the map from the image folder with `emloc_map build`'s pipeline
// (COLMAP, graph, dense stereo, ray-casting) in the workspace (default: the JSON's folder /
// mapping_ws). The views are the folder's images that the PAR file lists; a node is matched to its
// view by image name. The map's camera centres are aligned to the ground-truth centres with a
// 7-DoF similarity fitted robustly (RANSAC over 3-view samples, a view an inlier within 2 % of the
// extent, then Umeyama 1991 on the inliers; the report lists inliers and outliers), then per
// view (outliers too):
//   centre error   |s R c_map + t - c_gt| / extent, extent = the largest distance between two
//                  ground-truth centres of the views;
//   rotation error the angle of R_gt_cam_from_world * (R_map_cam_from_world * R^T)^T, degrees.
// Middlebury's projection is K [R | t] (world -> camera): c_gt = -R^T t.

#include <filesystem>
#include <ostream>
#include <string>

namespace CLI {
class App;
}

namespace emloc::eval {

struct MappingEvalOptions {
  std::filesystem::path images;         // the views (images listed in the PAR file; others ignored)
  std::filesystem::path gt_middlebury;  // Middlebury *_par.txt: name k11..k33 r11..r33 t1 t2 t3
  std::filesystem::path json;           // where the results are written (JSON)
  std::filesystem::path map;            // evaluate this map instead of building one (empty: build)
  std::filesystem::path workspace;      // build workspace (empty: the JSON's folder / mapping_ws)
  int max_features = 8192;              // SIFT features per image when building
  bool dense = true;                    // build with dense stereo and ray-casting

  bool Check(std::string* error) const;
};

void BindMappingEvalOptions(CLI::App& app, MappingEvalOptions& options);

// Writes the JSON report (keys views, registered, median_center_error_rel, ..., per_view) to
// options.json; the build's progress and a summary on `out`. Throws std::runtime_error for an
// unreadable PAR file or map, fewer than 3 views or registered views, or a failed build.
int RunMappingEval(const MappingEvalOptions& options, std::ostream& out, std::ostream& err);

}  // namespace emloc::eval
