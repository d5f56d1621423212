#pragma once

// The monitor's live view, without DDS: what the page at `/` draws and the documents it polls.
//
// Frames and units: devices publish poses in the map's world frame, in map units. The view draws
// everything in the map's horizontal floor frame (core::HorizontalFrame: origin at the mean camera
// centre, z up, lengths in metres through metres_per_unit), so a monocular map with an arbitrary
// rotation still shows its floor plan from above. Without a map the floor frame is the world
// frame's x, y scaled by metres_per_unit.
//
//   /          LiveViewPage(): one self-contained HTML page (inline script and SVG, nothing fetched
//              from elsewhere) that polls /state.json every 400 ms and /map.json once
//   /state.json StateJson(): every device's last pose (world, map units; floor, metres), its 2x2
//              floor covariance ellipse, status, last 6-DoF fix, stamps, and an update counter
//   /map.json  MapJson(): node positions, graph edges and a subsample of the points, floor metres
//
// The map geometry comes from a map file's bytes (MapGeometryFromStream): the file the monitor is
// given (MapGeometryFromFile), or the map a map_server serves, read over DDS through
// server::RemoteMapFile (the component's map_source: server). A radio map (core::MapKind::kRadio)
// is in floor metres already: its frame is the identity. Each geometry the monitor takes gets a new
// revision, which state.json carries, so the page fetches /map.json again when the map changes
// (the map_server's map arrives after the page opened, or a new version of it).

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <istream>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "emloc/core/horizontal_frame.h"
#include "emloc/core/json.h"
#include "emloc/core/map.h"

namespace emloc::monitor {

// What the view draws under the devices, in the floor frame (metres).
struct MapGeometry {
  core::HorizontalFrame frame;            // world (map units) -> floor (metres)
  std::string source;                     // where it came from, shown on the page
  std::vector<uint32_t> node_ids;
  std::vector<Eigen::Vector2d> nodes_m;   // camera centres, same order as node_ids
  std::vector<std::pair<uint32_t, uint32_t>> edges;  // indices into nodes_m
  std::vector<Eigen::Vector2d> points_m;  // a subsample of the map's points
  uint64_t revision = 0;                  // 0: no map yet; set by the monitor, one per geometry taken
};

// No map: the floor frame is the world frame scaled by metres_per_unit; nothing drawn underneath.
MapGeometry GeometryWithoutMap(double metres_per_unit);

// The nodes, edges and at most `max_points` points (every n-th) of `map` in its floor frame (the
// identity frame, scaled by metres_per_unit, for a radio map). False with *error when the floor
// frame cannot be estimated (core::EstimateHorizontalFrame).
std::optional<MapGeometry> GeometryOfMap(const core::Map& map, double metres_per_unit, size_t max_points,
                                         std::string* error);

// The geometry of a map file's bytes in `stream` (core::ReadMap, then GeometryOfMap); `name` says
// where they come from (errors, and `source`: "<name> (N nodes, M points)").
std::optional<MapGeometry> MapGeometryFromStream(std::istream& stream, const std::string& name, double metres_per_unit,
                                                 size_t max_points, std::string* error);
// The same for the map file at `path` (name "map file <file name>").
std::optional<MapGeometry> MapGeometryFromFile(const std::filesystem::path& path, double metres_per_unit,
                                               size_t max_points, std::string* error);

// A covariance ellipse in the floor plane: semi-axes (1 sigma, metres), angle of the major axis
// (rad, CCW from the floor's +x).
struct FloorEllipse {
  double major_m = 0.0, minor_m = 0.0, angle_rad = 0.0;
};

// The floor ellipse of a position covariance in world coordinates (map units squared): rotated
// into the floor frame, scaled to metres, its x-y block's eigen-decomposition. nullopt when the
// covariance is not finite or its x-y block is not positive semi-definite (all zero = unknown
// gives a zero ellipse).
std::optional<FloorEllipse> FloorEllipseOf(const core::HorizontalFrame& frame,
                                           const Eigen::Matrix3d& position_covariance_world);

// One device as the monitor last saw it. Times: stamps are the messages' (ns since the epoch on
// the publisher's clock); receive times are the monitor's wall clock (s since the epoch).
struct DeviceView {
  std::string device_id;
  bool has_pose = false;
  Eigen::Vector3d position_in_world = Eigen::Vector3d::Constant(NAN);  // map units
  Eigen::Matrix3d position_covariance_world = Eigen::Matrix3d::Zero();  // map units squared
  int64_t pose_stamp_ns = 0;
  double pose_received_s = 0.0;
  uint64_t poses = 0;          // poses received
  uint64_t invalid_poses = 0;  // poses dropped by validation (NaN, bad quaternion, ...)
  std::string status = "-";    // localized / coarse / lost / silent, "-" before the first status
  std::string status_message;
  bool has_fix = false;        // a successful 6-DoF match result arrived
  int64_t fix_stamp_ns = 0;
  double fix_received_s = 0.0;
  uint32_t fix_inliers = 0;
  std::vector<uint32_t> fix_node_ids;  // the nodes the fix was matched against
  Eigen::Vector3d fix_position_in_world = Eigen::Vector3d::Constant(NAN);  // camera centre, map units
};

// The /state.json document. `updates` counts every sample the monitor took in (it only grows);
// `now_s` is the monitor's wall clock. A device whose pose is missing or not finite gets
// "pose": null and "pose_problem" saying why; it is listed, not drawn. A fix names the map node
// nearest to its camera centre when the geometry has nodes.
core::Json StateJson(const std::vector<DeviceView>& devices, const MapGeometry& geometry, uint64_t updates,
                     double now_s);

// The /map.json document.
core::Json MapJson(const MapGeometry& geometry);

// The page served at `/`.
const std::string& LiveViewPage();

}  // namespace emloc::monitor
