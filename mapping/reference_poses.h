#pragma once

// Reference camera poses for the image evaluations (mapping, visual): Middlebury's `*_par.txt`
// (real calibrated ground truth) or a COLMAP sparse model (pseudo ground truth).

#include <filesystem>
#include <map>
#include <optional>
#include <string>

#include "emloc/core/geometry.h"

namespace emloc::mapping {

// world_from_camera by image name from a Middlebury par file: an optional first line with the
// view count, then `name k11..k33 r11..r33 t1 t2 t3` with projection K [R | t] (world ->
// camera). nullopt with `error` naming file and line for a short line, a non-number, a
// non-rotation R, or a file without views.
std::optional<std::map<std::string, core::Rigid3d>> ReadMiddleburyPar(const std::filesystem::path& path,
                                                                      std::string* error);

// `path` ending in .txt: ReadMiddleburyPar; otherwise a COLMAP sparse model folder (its
// largest sub-model), keyed by the images' file names (the leaf).
std::optional<std::map<std::string, core::Rigid3d>> ReadReferencePoses(const std::filesystem::path& path,
                                                                       std::string* error);

}  // namespace emloc::mapping
