#pragma once

// A device's path for the sensor simulator: timestamped poses in the horizontal floor frame of a
// camera map (core::HorizontalFrame: x, y metres on the floor, z up, heading counter-clockwise
// from +x). Built from a core::Map's nodes (camera centres) or a COLMAP model folder (frames
// ordered by image name); both go through the same HorizontalFrame, so fingerprints attached to
// a map and a walk simulated along the same cameras live in the same floor coordinates.
//
// Times: the poses are spaced by their horizontal distance / walk_speed_mps (a standing camera
// still advances by min_interval_s), starting at 0 s.
//
// Scale: map units are metres when the map says so (units "m"); otherwise metres_per_unit is
// required (a monocular SfM model has no scale). The assumption made is in `scale_note`.

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "components/core/camera.h"
#include "components/core/horizontal_frame.h"
#include "components/core/map.h"

namespace emloc::simulation {

struct TrajectoryPose {
  double time_s = 0.0;
  Eigen::Vector3d position_m = Eigen::Vector3d::Zero();  // floor frame; z = height
  double heading_rad = 0.0;       // camera viewing direction on the floor, CCW from +x
  std::string image_name;         // the frame at this pose; empty without images
  uint32_t camera_id = 0;         // its camera (CameraInfo), 0 when unknown
};

struct TrajectoryOptions {
  // Metres per map unit; 0 = take it from the map (1 when its units are "m", else an error).
  double metres_per_unit = 0.0;
  double walk_speed_mps = 1.2;    // speed assigned along the camera path
  double min_interval_s = 0.05;   // between poses that do not move
  bool Check(std::string* error) const;
};

class Trajectory {
 public:
  // Throws std::invalid_argument when `poses` is empty, a value is not finite, or times
  // decrease.
  Trajectory(std::vector<TrajectoryPose> poses, core::HorizontalFrame frame, std::string source,
             std::string scale_note = "", std::vector<core::Camera> cameras = {});

  const std::vector<TrajectoryPose>& poses() const { return poses_; }
  const core::HorizontalFrame& frame() const { return frame_; }
  const std::string& source() const { return source_; }
  const std::string& scale_note() const { return scale_note_; }
  const std::vector<core::Camera>& cameras() const { return cameras_; }

  double DurationS() const { return poses_.back().time_s - poses_.front().time_s; }
  // Horizontal path length, metres.
  double LengthM() const { return cumulative_m_.back(); }
  // Interpolated pose at a time (clamped to the ends); heading by the shorter arc.
  TrajectoryPose At(double time_s) const;
  // Walked horizontal distance at a time (clamped).
  double DistanceAt(double time_s) const;
  // Position (x, y) at a walked distance (clamped).
  Eigen::Vector2d PositionAtDistance(double distance_m) const;
  // Walked distance at pose i.
  double DistanceOfPose(size_t i) const { return cumulative_m_[i]; }

 private:
  std::vector<TrajectoryPose> poses_;
  core::HorizontalFrame frame_;
  std::string source_;
  std::string scale_note_;
  std::vector<core::Camera> cameras_;
  std::vector<double> cumulative_m_;
};

// Straight segments through floor points at constant speed (tests and synthetic demos); the
// heading follows the direction of travel. Throws std::invalid_argument on fewer than one point,
// non-finite values or speed <= 0.
Trajectory TrajectoryFromPoints(const std::vector<Eigen::Vector2d>& points_m, double speed_mps,
                                double spacing_m = 0.5);

// From the map's nodes (ordered by trace, then frame index). nullopt with *error for no nodes,
// a non-finite pose, a bad scale or options.
std::optional<Trajectory> TrajectoryFromMap(const core::Map& map, const TrajectoryOptions& options,
                                            std::string* error);

// From a COLMAP binary model folder (sparse/0 or a folder holding sparse/0); frames ordered by
// image name. With `frame`, the poses are expressed in that floor frame (e.g. a map's, to walk
// the reference cameras in the map's coordinates); otherwise the frame is estimated from the
// model's cameras like TrajectoryFromMap does (options.metres_per_unit is then required).
std::optional<Trajectory> TrajectoryFromColmapModel(const std::filesystem::path& model_dir,
                                                    const TrajectoryOptions& options, std::string* error,
                                                    const core::HorizontalFrame* frame = nullptr);

// A COLMAP model's camera path in a map's world and floor frame: the model is aligned to the map by
// a 7-DoF similarity fitted robustly (core::AlignCameraPosesRobust; *alignment: its inliers) on
// the images both hold (same file name; at least 3), then walked in the floor frame of
// TrajectoryFromMap(map, options). For a reference
// reconstruction of a walk whose every 2nd frame made the map, this gives the other frames in the
// map's coordinates. The frames' cameras become the map's (the map was built with that camera; its
// calibration is the one the matcher's points agree with). nullopt with *error when the model
// cannot be read or aligned.
std::optional<Trajectory> TrajectoryFromColmapModelInMap(const std::filesystem::path& model_dir, const core::Map& map,
                                                         const TrajectoryOptions& options, std::string* error,
                                                         core::Sim3d* map_from_model = nullptr,
                                                         core::RobustAlignment* alignment = nullptr);

// The trajectory's poses (in the same order) from a list of (image name, camera pose).
std::optional<Trajectory> TrajectoryFromCameraPoses(const std::vector<core::Node>& nodes, const core::HorizontalFrame& frame,
                                                    const TrajectoryOptions& options, const std::string& source,
                                                    const std::string& scale_note, std::vector<core::Camera> cameras,
                                                    std::string* error);

}  // namespace emloc::simulation
