#include "emloc/monitor/live_view.h"

#include <algorithm>
#include <cmath>
#include <map>

#include <Eigen/Eigenvalues>

#include "emloc/core/map_io.h"

namespace emloc::monitor {
namespace {

using core::Fixed;
using core::Json;

Json Xy(const Eigen::Vector2d& v) { return Json::array({Fixed(v.x(), 3), Fixed(v.y(), 3)}); }

double Seconds(int64_t ns) { return static_cast<double>(ns) * 1e-9; }

}  // namespace

MapGeometry GeometryWithoutMap(double metres_per_unit) {
  MapGeometry g;
  g.frame.metres_per_unit = metres_per_unit;
  g.source = "no map (world x, y)";
  return g;
}

std::optional<MapGeometry> GeometryOfMap(const core::Map& map, double metres_per_unit, size_t max_points,
                                         std::string* error) {
  MapGeometry g;
  if (map.metadata.kind == core::MapKind::kRadio) {
    g.frame.metres_per_unit = metres_per_unit;  // floor metres already: x, y as they are
  } else if (!core::EstimateHorizontalFrame(map.nodes, metres_per_unit, &g.frame, error)) {
    return std::nullopt;
  }
  std::map<uint32_t, uint32_t> index_of;
  for (const core::Node& node : map.nodes) {
    index_of[node.node_id] = static_cast<uint32_t>(g.nodes_m.size());
    g.node_ids.push_back(node.node_id);
    g.nodes_m.push_back(g.frame.CameraPosition(node.world_from_camera));
  }
  for (const core::Edge& edge : map.edges) {
    const auto from = index_of.find(edge.from_node_id);
    const auto to = index_of.find(edge.to_node_id);
    if (from != index_of.end() && to != index_of.end()) g.edges.emplace_back(from->second, to->second);
  }
  if (max_points > 0 && !map.points.empty()) {
    const size_t step = (map.points.size() + max_points - 1) / max_points;
    for (size_t i = 0; i < map.points.size(); i += step) g.points_m.push_back(g.frame.ToFloor(map.points[i].point_in_world));
  }
  return g;
}

namespace {

// GeometryOfMap of a map read from `name`, which also labels the errors and the source line.
std::optional<MapGeometry> GeometryOfMapFrom(const std::optional<core::Map>& map, const std::string& name,
                                             double metres_per_unit, size_t max_points, std::string* error) {
  if (!map) return std::nullopt;
  std::optional<MapGeometry> g = GeometryOfMap(*map, metres_per_unit, max_points, error);
  if (!g) {
    *error = name + ": " + *error;
    return std::nullopt;
  }
  g->source = name + " (" + std::to_string(map->nodes.size()) + " nodes, " + std::to_string(map->points.size()) +
              " points" + (map->metadata.kind == core::MapKind::kRadio ? ", radio map" : "") + ")";
  return g;
}

}  // namespace

std::optional<MapGeometry> MapGeometryFromStream(std::istream& stream, const std::string& name, double metres_per_unit,
                                                 size_t max_points, std::string* error) {
  return GeometryOfMapFrom(core::ReadMap(stream, error, name), name, metres_per_unit, max_points, error);
}

std::optional<MapGeometry> MapGeometryFromFile(const std::filesystem::path& path, double metres_per_unit,
                                               size_t max_points, std::string* error) {
  return GeometryOfMapFrom(core::ReadMap(path, error), "map file " + path.filename().string(), metres_per_unit,
                           max_points, error);
}

std::optional<FloorEllipse> FloorEllipseOf(const core::HorizontalFrame& frame,
                                           const Eigen::Matrix3d& position_covariance_world) {
  if (!position_covariance_world.allFinite()) return std::nullopt;
  const Eigen::Matrix3d& r = frame.floor_from_world_rotation;
  const double s2 = frame.metres_per_unit * frame.metres_per_unit;
  const Eigen::Matrix2d c = (r * position_covariance_world * r.transpose()).topLeftCorner<2, 2>() * s2;
  const Eigen::Matrix2d sym = 0.5 * (c + c.transpose());
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(sym);
  if (eig.info() != Eigen::Success) return std::nullopt;
  // Eigenvalues ascending; a tiny negative one from rounding counts as zero.
  const Eigen::Vector2d values = eig.eigenvalues();
  const double tolerance = 1e-9 * std::max(1.0, std::abs(values(1)));
  if (values(0) < -tolerance) return std::nullopt;
  FloorEllipse e;
  e.major_m = std::sqrt(std::max(0.0, values(1)));
  e.minor_m = std::sqrt(std::max(0.0, values(0)));
  const Eigen::Vector2d major = eig.eigenvectors().col(1);
  e.angle_rad = std::atan2(major.y(), major.x());
  return e;
}

Json StateJson(const std::vector<DeviceView>& devices, const MapGeometry& geometry, uint64_t updates, double now_s) {
  Json j;
  j["updates"] = updates;
  j["now_s"] = Fixed(now_s, 3);
  j["metres_per_unit"] = Fixed(geometry.frame.metres_per_unit, 6);
  j["map_revision"] = geometry.revision;  // the page fetches /map.json again when it changes
  Json list = Json::array();
  for (const DeviceView& d : devices) {
    Json v;
    v["device"] = d.device_id;
    v["status"] = d.status;
    v["status_message"] = d.status_message;
    v["poses"] = d.poses;
    v["invalid_poses"] = d.invalid_poses;
    std::string problem;
    if (!d.has_pose) {
      problem = "no pose yet";
    } else if (!d.position_in_world.allFinite()) {
      problem = "last pose not finite";
    }
    if (problem.empty()) {
      Json pose;
      const Eigen::Vector3d& p = d.position_in_world;
      pose["world_units"] = Json::array({Fixed(p.x(), 4), Fixed(p.y(), 4), Fixed(p.z(), 4)});
      pose["floor_m"] = Xy(geometry.frame.ToFloor(p));
      pose["stamp_ns"] = std::to_string(d.pose_stamp_ns);  // a string: JSON numbers are doubles
      pose["stamp_s"] = Fixed(Seconds(d.pose_stamp_ns), 3);
      pose["received_s"] = Fixed(d.pose_received_s, 3);
      pose["age_s"] = Fixed(now_s - d.pose_received_s, 3);
      const std::optional<FloorEllipse> e = FloorEllipseOf(geometry.frame, d.position_covariance_world);
      if (e) {
        pose["ellipse_m"] = {{"major", Fixed(e->major_m, 4)}, {"minor", Fixed(e->minor_m, 4)},
                             {"angle_rad", Fixed(e->angle_rad, 4)}};
      } else {
        pose["ellipse_m"] = nullptr;
      }
      v["pose"] = std::move(pose);
    } else {
      v["pose"] = nullptr;
      v["pose_problem"] = problem;
    }
    if (d.has_fix) {
      Json fix;
      fix["stamp_s"] = Fixed(Seconds(d.fix_stamp_ns), 3);
      fix["received_s"] = Fixed(d.fix_received_s, 3);
      fix["age_s"] = Fixed(now_s - d.fix_received_s, 3);
      fix["inliers"] = d.fix_inliers;
      fix["matched_nodes"] = d.fix_node_ids;
      Json nearest = nullptr;
      if (!geometry.nodes_m.empty() && d.fix_position_in_world.allFinite()) {
        const Eigen::Vector2d at = geometry.frame.ToFloor(d.fix_position_in_world);
        size_t best = 0;
        for (size_t i = 1; i < geometry.nodes_m.size(); ++i) {
          if ((geometry.nodes_m[i] - at).squaredNorm() < (geometry.nodes_m[best] - at).squaredNorm()) best = i;
        }
        nearest = geometry.node_ids[best];
      }
      fix["nearest_node"] = nearest;
      v["last_fix"] = std::move(fix);
    } else {
      v["last_fix"] = nullptr;
    }
    list.push_back(std::move(v));
  }
  j["devices"] = std::move(list);
  return j;
}

Json MapJson(const MapGeometry& geometry) {
  Json j;
  j["source"] = geometry.source;
  j["revision"] = geometry.revision;
  j["metres_per_unit"] = Fixed(geometry.frame.metres_per_unit, 6);
  Json nodes = Json::array();
  for (size_t i = 0; i < geometry.nodes_m.size(); ++i) {
    nodes.push_back({{"id", geometry.node_ids[i]}, {"xy_m", Xy(geometry.nodes_m[i])}});
  }
  j["nodes"] = std::move(nodes);
  Json edges = Json::array();
  for (const auto& [from, to] : geometry.edges) edges.push_back(Json::array({from, to}));
  j["edges"] = std::move(edges);  // indices into "nodes"
  Json points = Json::array();
  for (const Eigen::Vector2d& p : geometry.points_m) points.push_back(Xy(p));
  j["points_m"] = std::move(points);
  return j;
}

}  // namespace emloc::monitor
