#include "emloc/mapping/reference_poses.h"

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <vector>

#include "emloc/mapping/colmap_model.h"

namespace emloc::mapping {

namespace fs = std::filesystem;

std::optional<std::map<std::string, core::Rigid3d>> ReadMiddleburyPar(const fs::path& path, std::string* error) {
  std::ifstream file(path);
  if (!file) {
    *error = path.string() + ": cannot open";
    return std::nullopt;
  }
  std::map<std::string, core::Rigid3d> views;
  std::string line;
  size_t number = 0;
  while (std::getline(file, line)) {
    ++number;
    std::istringstream in(line);
    std::vector<std::string> tokens;
    for (std::string t; in >> t;) tokens.push_back(t);
    if (tokens.empty()) continue;
    if (number == 1 && tokens.size() == 1) continue;  // the view count
    const std::string where = path.string() + ":" + std::to_string(number) + ": ";
    if (tokens.size() != 22) {
      *error = where + "expected name and 21 numbers, got " + std::to_string(tokens.size()) + " fields";
      return std::nullopt;
    }
    double v[21];
    for (int i = 0; i < 21; ++i) {
      char* end = nullptr;
      v[i] = std::strtod(tokens[i + 1].c_str(), &end);
      if (end == tokens[i + 1].c_str() || *end != '\0' || !std::isfinite(v[i])) {
        *error = where + "not a number: " + tokens[i + 1];
        return std::nullopt;
      }
    }
    Eigen::Matrix3d camera_from_world;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) camera_from_world(r, c) = v[9 + 3 * r + c];
    }
    if ((camera_from_world * camera_from_world.transpose() - Eigen::Matrix3d::Identity()).norm() > 1e-3 ||
        camera_from_world.determinant() < 0) {
      *error = where + "R is not a rotation";
      return std::nullopt;
    }
    const Eigen::Vector3d t(v[18], v[19], v[20]);
    views[tokens[0]] = core::Rigid3d(Eigen::Quaterniond(camera_from_world.transpose()).normalized(),
                                     -camera_from_world.transpose() * t);
  }
  if (views.empty()) {
    *error = path.string() + ": no views";
    return std::nullopt;
  }
  return views;
}

std::optional<std::map<std::string, core::Rigid3d>> ReadReferencePoses(const fs::path& path, std::string* error) {
  if (path.extension() == ".txt") return ReadMiddleburyPar(path, error);
  const auto models = mapping::ReadColmapModels(path, error);
  if (!models) return std::nullopt;
  if (models->empty()) {
    *error = path.string() + ": no model";
    return std::nullopt;
  }
  const mapping::ColmapModel* largest = &models->front();
  for (const auto& m : *models) {
    if (m.images.size() > largest->images.size()) largest = &m;
  }
  std::map<std::string, core::Rigid3d> poses;
  for (const auto& [id, image] : largest->images) {
    (void)id;
    poses[fs::path(image.name).filename().string()] = image.world_from_camera;
  }
  return poses;
}

}  // namespace emloc::mapping
