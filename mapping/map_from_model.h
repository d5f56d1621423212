#pragma once

// A map from an existing COLMAP reconstruction restricted to every N-th of its images, with the
// point descriptors from a COLMAP database that holds those images' features. Used when a
// reconstruction of all frames exists (a reference model of a walk) and a database extracted the
// map frames with the same SIFT settings: the map is then a subset of the reference, not a new
// reconstruction.
//
// COLMAP's CPU SIFT is deterministic, so keypoint row i of the database is point2D i of the
// model; this is checked (every point2D within 0.01 px of its keypoint) and the map is refused
// otherwise. The points keep the model's positions (triangulated with all its images); a point
// whose track has no kept image is dropped. Frames and units are the model's (COLMAP's world
// frame, arbitrary scale).

#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>

#include "emloc/core/map.h"
#include "emloc/mapping/colmap_model.h"

namespace emloc::mapping {

struct MapFromModelResult {
  core::Map map;
  // The kept images' model (image ids and names as in the database), consistent on its own: the
  // input of COLMAP's registration against the same map.
  ColmapModel model;
  // "K of M model images (every N), P points; keypoints identical to the model's (max E px)".
  std::string summary;
};

// The largest sub-model of the COLMAP sparse folder `model_dir` (sparse/<k>), restricted to
// every `every`-th image in file-name order (the leaf of the image name), the database images
// matched by that leaf. `command` is recorded in the map's provenance. nullopt with *error when
// the model or database cannot be read, a kept image is absent from the database, its keypoints
// differ from the model's points2D, or the graph cannot be built. Throws std::invalid_argument
// for every == 0.
std::optional<MapFromModelResult> MapFromModel(const std::filesystem::path& model_dir,
                                               const std::filesystem::path& database_path, size_t every,
                                               const std::string& command, std::string* error);

}  // namespace emloc::mapping
