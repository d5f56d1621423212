#pragma once

// The fixed protocol of every ILC experiment (issue 4): a floor folder's path files sorted by
// name, index % 4 == 3 are test paths and the rest build the map; ground truth at any time by
// linear interpolation of the waypoints; a test position is "covered" when it lies within 3 m of
// a mapping walk (the polyline through that walk's waypoints). Positions are floor metres.

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "emloc/core/sensor_trace.h"

namespace emloc::sidechannel {

struct FloorProtocolOptions {
  int test_modulo = 4;             // index % test_modulo == test_remainder -> test path
  int test_remainder = 3;          // see test_modulo
  double coverage_radius_m = 3.0;  // a position is covered within this distance of a mapping walk
  bool Check(std::string* error) const;
};

struct FloorSplit {
  std::vector<std::filesystem::path> map_paths;   // sorted by file name
  std::vector<std::filesystem::path> test_paths;  // sorted by file name
};

// Lists `floor_dir`/path_data_files/*.txt and *.txt.gz (or `floor_dir` itself when it has no
// path_data_files folder, so a folder of path files works too), sorted by file name. Returns
// nullopt with `error` when the folder is missing, cannot be listed or holds no path file.
std::optional<std::vector<std::filesystem::path>> ListPathFiles(const std::filesystem::path& floor_dir,
                                                                std::string* error);

// ListPathFiles, split by the protocol. Returns nullopt with `error` as ListPathFiles does.
std::optional<FloorSplit> SplitFloor(const std::filesystem::path& floor_dir,
                                     const FloorProtocolOptions& options, std::string* error);

// Ground-truth position at `stamp_ns` by linear interpolation in time between the two
// surrounding waypoints. nullopt outside [first, last] waypoint stamp (no extrapolation) or
// without waypoints. Waypoints must be sorted by stamp (throws std::invalid_argument otherwise).
std::optional<Eigen::Vector2d> InterpolateGroundTruth(const std::vector<core::Waypoint>& waypoints,
                                                      int64_t stamp_ns);

// Walked distance (metres along the waypoint polyline) at `stamp_ns`, interpolated like
// InterpolateGroundTruth; nullopt outside the waypoints' time span. It stands in for the
// distance PDR would measure.
std::optional<double> WalkedDistanceAt(const std::vector<core::Waypoint>& waypoints,
                                       int64_t stamp_ns);

// Distance from positions to the union of the mapping walks' polylines.
class Coverage {
 public:
  // One polyline per mapping walk (its waypoints in order); a single waypoint is a point.
  Coverage(const std::vector<std::vector<core::Waypoint>>& walks, double radius_m);

  // Shortest distance to any walk; +inf when there are no walks.
  double DistanceToMap(const Eigen::Vector2d& position_m) const;
  bool Covered(const Eigen::Vector2d& position_m) const {
    return DistanceToMap(position_m) <= radius_m_;
  }
  size_t NumSegments() const { return segments_.size(); }

 private:
  struct Segment {
    Eigen::Vector2d a, b;
  };
  std::vector<Segment> segments_;
  double radius_m_;
};

}  // namespace emloc::sidechannel
