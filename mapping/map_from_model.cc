#include "emloc/mapping/map_from_model.h"

#include <algorithm>
#include <map>
#include <stdexcept>
#include <utility>
#include <vector>

#include "emloc/mapping/colmap_database.h"
#include "emloc/mapping/graph_builder.h"

namespace emloc::mapping {

namespace {

namespace fs = std::filesystem;

constexpr double kMaxKeypointOffsetPx = 0.01;  // same SIFT run: identical up to float noise

// The kept images of `model`, renumbered to their database ids and names; *worst_px the largest
// distance between a database keypoint and the model's point2D of the same index.
std::optional<ColmapModel> KeepImages(const ColmapModel& model, const ColmapDatabase& database,
                                      const fs::path& database_path, size_t every,
                                      std::map<uint32_t, uint32_t>* database_id, double* worst_px,
                                      std::string* error) {
  const auto db_images = database.ReadImages(error);
  if (!db_images) return std::nullopt;
  std::map<std::string, ColmapDatabaseImage> db_by_leaf;
  for (const auto& image : *db_images) db_by_leaf[fs::path(image.name).filename().string()] = image;
  std::vector<std::pair<std::string, uint32_t>> by_name;
  for (const auto& [id, image] : model.images) by_name.emplace_back(fs::path(image.name).filename().string(), id);
  std::sort(by_name.begin(), by_name.end());
  ColmapModel kept;
  kept.name = model.name;
  kept.cameras = model.cameras;
  *worst_px = 0.0;
  for (size_t i = 0; i < by_name.size(); i += every) {
    const auto db = db_by_leaf.find(by_name[i].first);
    if (db == db_by_leaf.end()) {
      *error = database_path.string() + ": no image " + by_name[i].first;
      return std::nullopt;
    }
    ColmapImage image = model.images.at(by_name[i].second);
    const auto keypoints = database.ReadKeypoints(db->second.image_id, error);
    if (!keypoints) return std::nullopt;
    if (keypoints->rows != image.points2d.size()) {
      *error = by_name[i].first + ": database has " + std::to_string(keypoints->rows) + " keypoints, the model " +
               std::to_string(image.points2d.size()) + " points2D (different SIFT settings?)";
      return std::nullopt;
    }
    for (size_t k = 0; k < image.points2d.size(); ++k) {
      const Eigen::Vector2d xy(keypoints->data[k * keypoints->cols], keypoints->data[k * keypoints->cols + 1]);
      *worst_px = std::max(*worst_px, (xy - image.points2d[k].xy).norm());
    }
    (*database_id)[image.image_id] = db->second.image_id;
    image.image_id = db->second.image_id;
    image.name = db->second.name;
    kept.images[image.image_id] = image;
  }
  return kept;
}

// The points of `model` with their tracks restricted to the kept images (database ids); a point
// without a kept observation is dropped. Every points2D of a kept image keeps its point, so the
// restricted model stays consistent.
void KeepPoints(const ColmapModel& model, const std::map<uint32_t, uint32_t>& database_id, ColmapModel* kept) {
  for (auto [id, point] : model.points3d) {
    std::vector<ColmapTrackElement> track;
    for (const auto& t : point.track) {
      const auto it = database_id.find(t.image_id);
      if (it != database_id.end()) track.push_back({it->second, t.point2d_idx});
    }
    if (track.empty()) continue;
    point.track = track;
    kept->points3d[id] = point;
  }
}

}  // namespace

std::optional<MapFromModelResult> MapFromModel(const fs::path& model_dir, const fs::path& database_path,
                                               size_t every, const std::string& command, std::string* error) {
  if (every == 0) throw std::invalid_argument("MapFromModel: every must be >= 1");
  auto models = ReadColmapModels(model_dir, error);
  if (!models) return std::nullopt;
  const ColmapModel* model = &models->front();
  for (const auto& m : *models) {
    if (m.images.size() > model->images.size()) model = &m;
  }
  ColmapDatabase database;
  if (!database.Open(database_path, error)) return std::nullopt;
  std::map<uint32_t, uint32_t> database_id;  // model image id -> database image id
  double worst_px = 0.0;
  std::optional<ColmapModel> kept = KeepImages(*model, database, database_path, every, &database_id, &worst_px, error);
  if (!kept) return std::nullopt;
  if (worst_px > kMaxKeypointOffsetPx) {
    *error = "database keypoints differ from the model's points2D by up to " + std::to_string(worst_px) + " px";
    return std::nullopt;
  }
  KeepPoints(*model, database_id, &*kept);
  if (!ValidateColmapModel(*kept, error)) return std::nullopt;
  auto descriptors = ComputePointDescriptors(*kept, database, error);
  if (!descriptors) return std::nullopt;
  GraphBuildInput input;
  input.models.push_back(*kept);
  input.descriptors.push_back(std::move(descriptors));
  GraphBuilderOptions options;
  options.command = command;
  auto map = BuildGraph(input, options, error);
  if (!map) return std::nullopt;
  MapFromModelResult result;
  result.map = std::move(*map);
  result.summary = std::to_string(kept->images.size()) + " of " + std::to_string(model->images.size()) +
                   " model images (every " + std::to_string(every) + "), " + std::to_string(kept->points3d.size()) +
                   " points; keypoints identical to the model's (max " + std::to_string(worst_px) + " px)";
  result.model = std::move(*kept);
  return result;
}

}  // namespace emloc::mapping
