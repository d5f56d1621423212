#include "components/simulation/trajectory.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <sstream>
#include <stdexcept>

#include "components/odometry/motion.h"
#include "mapping/colmap_model.h"

namespace emloc::simulation {

namespace {

bool Fail(std::string* error, const std::string& what) {
  if (error) *error = what;
  return false;
}

std::string Format(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

}  // namespace

bool TrajectoryOptions::Check(std::string* error) const {
  if (!std::isfinite(metres_per_unit) || metres_per_unit < 0.0) {
    return Fail(error, "metres_per_unit must be > 0 (or 0 to take it from the map's units)");
  }
  if (!std::isfinite(walk_speed_mps) || walk_speed_mps <= 0.0 || walk_speed_mps > 20.0) {
    return Fail(error, "walk_speed_mps must be in (0, 20]");
  }
  if (!std::isfinite(min_interval_s) || min_interval_s <= 0.0) return Fail(error, "min_interval_s must be > 0");
  return true;
}

Trajectory::Trajectory(std::vector<TrajectoryPose> poses, core::HorizontalFrame frame, std::string source,
                       std::string scale_note, std::vector<core::Camera> cameras)
    : poses_(std::move(poses)),
      frame_(std::move(frame)),
      source_(std::move(source)),
      scale_note_(std::move(scale_note)),
      cameras_(std::move(cameras)) {
  if (poses_.empty()) throw std::invalid_argument("Trajectory: empty trajectory (no poses)");
  cumulative_m_.assign(poses_.size(), 0.0);
  for (size_t i = 0; i < poses_.size(); ++i) {
    const TrajectoryPose& p = poses_[i];
    if (!std::isfinite(p.time_s) || !p.position_m.allFinite() || !std::isfinite(p.heading_rad)) {
      throw std::invalid_argument("Trajectory: pose " + std::to_string(i) + " is not finite (NaN or Inf)");
    }
    if (i > 0) {
      if (p.time_s < poses_[i - 1].time_s) {
        throw std::invalid_argument("Trajectory: pose " + std::to_string(i) + ": time decreases");
      }
      cumulative_m_[i] = cumulative_m_[i - 1] + (p.position_m - poses_[i - 1].position_m).head<2>().norm();
    }
  }
}

TrajectoryPose Trajectory::At(double time_s) const {
  if (time_s <= poses_.front().time_s) return poses_.front();
  if (time_s >= poses_.back().time_s) return poses_.back();
  const auto it = std::upper_bound(poses_.begin(), poses_.end(), time_s,
                                   [](double t, const TrajectoryPose& p) { return t < p.time_s; });
  const TrajectoryPose& b = *it;
  const TrajectoryPose& a = *(it - 1);
  const double span = b.time_s - a.time_s;
  const double u = span > 0.0 ? (time_s - a.time_s) / span : 1.0;
  TrajectoryPose out = u < 0.5 ? a : b;  // image name and camera of the nearer pose
  out.time_s = time_s;
  out.position_m = a.position_m + u * (b.position_m - a.position_m);
  out.heading_rad = odometry::WrapAngleRad(a.heading_rad + u * odometry::WrapAngleRad(b.heading_rad - a.heading_rad));
  return out;
}

double Trajectory::DistanceAt(double time_s) const {
  if (time_s <= poses_.front().time_s) return 0.0;
  if (time_s >= poses_.back().time_s) return cumulative_m_.back();
  const auto it = std::upper_bound(poses_.begin(), poses_.end(), time_s,
                                   [](double t, const TrajectoryPose& p) { return t < p.time_s; });
  const size_t j = static_cast<size_t>(it - poses_.begin());
  const double span = poses_[j].time_s - poses_[j - 1].time_s;
  const double u = span > 0.0 ? (time_s - poses_[j - 1].time_s) / span : 1.0;
  return cumulative_m_[j - 1] + u * (cumulative_m_[j] - cumulative_m_[j - 1]);
}

Eigen::Vector2d Trajectory::PositionAtDistance(double distance_m) const {
  if (distance_m <= 0.0) return poses_.front().position_m.head<2>();
  if (distance_m >= cumulative_m_.back()) return poses_.back().position_m.head<2>();
  const auto it = std::upper_bound(cumulative_m_.begin(), cumulative_m_.end(), distance_m);
  const size_t j = static_cast<size_t>(it - cumulative_m_.begin());
  const double span = cumulative_m_[j] - cumulative_m_[j - 1];
  const double u = span > 0.0 ? (distance_m - cumulative_m_[j - 1]) / span : 1.0;
  return (poses_[j - 1].position_m + u * (poses_[j].position_m - poses_[j - 1].position_m)).head<2>();
}

Trajectory TrajectoryFromPoints(const std::vector<Eigen::Vector2d>& points_m, double speed_mps, double spacing_m) {
  if (points_m.empty()) throw std::invalid_argument("TrajectoryFromPoints: empty trajectory (no points)");
  if (!std::isfinite(speed_mps) || speed_mps <= 0.0) throw std::invalid_argument("TrajectoryFromPoints: speed must be > 0");
  if (!std::isfinite(spacing_m) || spacing_m <= 0.0) throw std::invalid_argument("TrajectoryFromPoints: spacing must be > 0");
  for (const auto& p : points_m) {
    if (!p.allFinite()) throw std::invalid_argument("TrajectoryFromPoints: point is not finite (NaN or Inf)");
  }
  std::vector<TrajectoryPose> poses;
  double t = 0.0;
  double heading = 0.0;
  if (points_m.size() > 1) {
    const Eigen::Vector2d d = points_m[1] - points_m[0];
    heading = std::atan2(d.y(), d.x());
  }
  poses.push_back({0.0, Eigen::Vector3d(points_m[0].x(), points_m[0].y(), 0.0), heading, "", 0});
  for (size_t i = 1; i < points_m.size(); ++i) {
    const Eigen::Vector2d d = points_m[i] - points_m[i - 1];
    const double len = d.norm();
    if (len <= 0.0) continue;
    heading = std::atan2(d.y(), d.x());
    const int n = std::max(1, static_cast<int>(std::ceil(len / spacing_m)));
    // The turn happens at the corner: a pose there with the new heading.
    poses.back().heading_rad = heading;
    for (int k = 1; k <= n; ++k) {
      const Eigen::Vector2d p = points_m[i - 1] + d * (static_cast<double>(k) / n);
      t += len / n / speed_mps;
      poses.push_back({t, Eigen::Vector3d(p.x(), p.y(), 0.0), heading, "", 0});
    }
  }
  return Trajectory(std::move(poses), core::HorizontalFrame{}, "points", "floor metres given directly");
}

std::optional<Trajectory> TrajectoryFromCameraPoses(const std::vector<core::Node>& nodes, const core::HorizontalFrame& frame,
                                                    const TrajectoryOptions& options, const std::string& source,
                                                    const std::string& scale_note, std::vector<core::Camera> cameras,
                                                    std::string* error) {
  if (!options.Check(error)) return std::nullopt;
  if (nodes.empty()) {
    Fail(error, source + ": empty trajectory (no camera poses)");
    return std::nullopt;
  }
  std::vector<TrajectoryPose> poses;
  poses.reserve(nodes.size());
  double t = 0.0;
  for (size_t i = 0; i < nodes.size(); ++i) {
    const core::Rigid3d& pose = nodes[i].world_from_camera;
    if (!pose.translation.allFinite() || !pose.rotation.coeffs().allFinite()) {
      Fail(error, source + ": camera pose of '" + nodes[i].image_name + "' is not finite (NaN or Inf)");
      return std::nullopt;
    }
    TrajectoryPose p;
    p.position_m = frame.ToFloor3(pose.translation);
    p.heading_rad = frame.CameraHeading(pose);
    p.image_name = nodes[i].image_name;
    p.camera_id = nodes[i].camera_id;
    if (i > 0) {
      const double d = (p.position_m - poses.back().position_m).head<2>().norm();
      t += std::max(d / options.walk_speed_mps, options.min_interval_s);
    }
    p.time_s = t;
    poses.push_back(std::move(p));
  }
  try {
    return Trajectory(std::move(poses), frame, source, scale_note, std::move(cameras));
  } catch (const std::invalid_argument& e) {
    Fail(error, source + ": " + e.what());
    return std::nullopt;
  }
}

std::optional<Trajectory> TrajectoryFromMap(const core::Map& map, const TrajectoryOptions& options, std::string* error) {
  if (!options.Check(error)) return std::nullopt;
  if (map.nodes.empty()) {
    Fail(error, "map: empty trajectory (the map has no nodes)");
    return std::nullopt;
  }
  double mpu = options.metres_per_unit;
  std::string note;
  if (mpu == 0.0) {
    if (map.metadata.units != "m") {
      Fail(error, "map units are '" + map.metadata.units + "', not metres: metres_per_unit is required");
      return std::nullopt;
    }
    mpu = 1.0;
    note = "map units are metres (metres_per_unit 1)";
  } else {
    note = "assumed " + Format(mpu) + " metres per map unit (map units '" + map.metadata.units + "')";
  }
  std::vector<core::Node> nodes = map.nodes;
  std::stable_sort(nodes.begin(), nodes.end(), [](const core::Node& a, const core::Node& b) {
    return a.trace_id != b.trace_id ? a.trace_id < b.trace_id : a.frame_index < b.frame_index;
  });
  core::HorizontalFrame frame;
  if (!core::EstimateHorizontalFrame(nodes, mpu, &frame, error)) return std::nullopt;
  return TrajectoryFromCameraPoses(nodes, frame, options, "map", note, map.cameras, error);
}

namespace {

// The cameras of a COLMAP binary model folder (sparse/0 or a folder holding sparse/0 or 0/), as
// nodes ordered by image name, and its cameras.
bool ReadModelCameraPoses(const std::filesystem::path& model_dir, std::vector<core::Node>* nodes,
                          std::vector<core::Camera>* cameras, std::filesystem::path* dir_out, std::string* error) {
  std::error_code ec;
  std::filesystem::path dir = model_dir;
  if (!std::filesystem::exists(dir / "images.bin", ec) && std::filesystem::exists(dir / "sparse" / "0" / "images.bin", ec)) {
    dir = dir / "sparse" / "0";
  } else if (!std::filesystem::exists(dir / "images.bin", ec) && std::filesystem::exists(dir / "0" / "images.bin", ec)) {
    dir = dir / "0";
  }
  *dir_out = dir;
  const std::optional<mapping::ColmapModel> model = mapping::ReadColmapModel(dir, error);
  if (!model) return false;
  for (const auto& [id, image] : model->images) {
    core::Node n;
    n.node_id = id;
    n.image_name = image.name;
    n.camera_id = image.camera_id;
    n.world_from_camera = image.world_from_camera;
    nodes->push_back(std::move(n));
  }
  std::sort(nodes->begin(), nodes->end(), [](const core::Node& a, const core::Node& b) { return a.image_name < b.image_name; });
  for (const auto& [id, c] : model->cameras) {
    const std::optional<core::CameraModelId> m = core::CameraModelFromId(c.model_id);
    if (!m) continue;  // unsupported model: no CameraInfo for its frames
    core::Camera camera;
    camera.camera_id = id;
    camera.model = *m;
    camera.width = c.width;
    camera.height = c.height;
    camera.params = c.params;
    cameras->push_back(std::move(camera));
  }
  return true;
}

}  // namespace

std::optional<Trajectory> TrajectoryFromColmapModel(const std::filesystem::path& model_dir,
                                                    const TrajectoryOptions& options, std::string* error,
                                                    const core::HorizontalFrame* given_frame) {
  if (!options.Check(error)) return std::nullopt;
  std::vector<core::Node> nodes;
  std::vector<core::Camera> cameras;
  std::filesystem::path dir;
  if (!ReadModelCameraPoses(model_dir, &nodes, &cameras, &dir, error)) return std::nullopt;
  core::HorizontalFrame frame;
  std::string note;
  if (given_frame) {
    frame = *given_frame;
    note = "the given floor frame (" + Format(frame.metres_per_unit) + " metres per unit)";
  } else {
    if (options.metres_per_unit <= 0.0) {
      Fail(error, dir.string() + ": a COLMAP model has no metric scale: metres_per_unit is required");
      return std::nullopt;
    }
    if (!core::EstimateHorizontalFrame(nodes, options.metres_per_unit, &frame, error)) return std::nullopt;
    note = "assumed " + Format(options.metres_per_unit) + " metres per COLMAP unit";
  }
  return TrajectoryFromCameraPoses(nodes, frame, options, dir.string(), note, std::move(cameras), error);
}

std::optional<Trajectory> TrajectoryFromColmapModelInMap(const std::filesystem::path& model_dir, const core::Map& map,
                                                         const TrajectoryOptions& options, std::string* error,
                                                         core::Sim3d* map_from_model, core::RobustAlignment* alignment) {
  const std::optional<Trajectory> along_map = TrajectoryFromMap(map, options, error);
  if (!along_map) return std::nullopt;
  std::vector<core::Node> nodes;
  std::vector<core::Camera> cameras;
  std::filesystem::path dir;
  if (!ReadModelCameraPoses(model_dir, &nodes, &cameras, &dir, error)) return std::nullopt;
  std::map<std::string, const core::Node*> map_node_of_image;
  for (const core::Node& n : map.nodes) {
    if (!n.image_name.empty()) map_node_of_image[std::filesystem::path(n.image_name).filename().string()] = &n;
  }
  std::vector<core::Rigid3d> model_poses, map_poses;
  for (const core::Node& n : nodes) {
    const auto it = map_node_of_image.find(std::filesystem::path(n.image_name).filename().string());
    if (it == map_node_of_image.end()) continue;
    model_poses.push_back(n.world_from_camera);
    map_poses.push_back(it->second->world_from_camera);
  }
  // Robust: a misregistered map camera (or model image) must not move the frame.
  const std::optional<core::RobustAlignment> robust = core::AlignCameraPosesRobust(model_poses, map_poses);
  if (!robust) {
    Fail(error, dir.string() + ": cannot align the model to the map: " + std::to_string(model_poses.size()) +
                    " image(s) in common (at least 3 with distinct camera centres are needed)");
    return std::nullopt;
  }
  const std::optional<core::Sim3d> fit = robust->target_from_source;
  if (alignment) *alignment = *robust;
  for (core::Node& n : nodes) n.world_from_camera = fit->TransformPose(n.world_from_camera);
  if (map_from_model) *map_from_model = *fit;
  // The frames come from the camera the map was built with, so their calibration is the map's
  // (SfM self-calibrates: the model's own focal length can differ by 10-20 %, which moves a
  // PnP pose along the viewing direction). With one map camera every frame gets it; otherwise a
  // frame keeps the camera of the map node with its name, or the map's first camera.
  if (!map.cameras.empty()) {
    std::map<std::string, uint32_t> camera_of_image;
    for (const core::Node& n : map.nodes) camera_of_image[std::filesystem::path(n.image_name).filename().string()] = n.camera_id;
    for (core::Node& n : nodes) {
      const auto it = camera_of_image.find(std::filesystem::path(n.image_name).filename().string());
      n.camera_id = map.cameras.size() == 1 || it == camera_of_image.end() ? map.cameras.front().camera_id : it->second;
    }
    cameras = map.cameras;
  }
  const std::string note = along_map->scale_note() + "; model aligned to the map on " +
                           std::to_string(model_poses.size()) + " shared images (scale " + Format(fit->scale) + ")";
  return TrajectoryFromCameraPoses(nodes, along_map->frame(), options, dir.string() + " (in the map's frame)", note,
                                   std::move(cameras), error);
}

}  // namespace emloc::simulation
