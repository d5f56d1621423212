// LocalizerMap::FromMap and the 6-DoF fix conversion (online_localizer.h): where the camera map
// meets the planar filter, through core::HorizontalFrame.
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <unordered_map>

#include <Eigen/Eigenvalues>

#include "emloc/localizer/localizer.h"
#include "emloc/localizer/online_localizer.h"

namespace emloc::localizer {

LocalizerMap LocalizerMap::FromMap(const core::Map& map, const core::HorizontalFrame& frame,
                                   const LocalizerMapOptions& options,
                                   const sidechannel::WifiFingerprintOptions& wifi_options) {
  if (map.nodes.empty()) throw std::invalid_argument("LocalizerMap::FromMap: the map has no nodes");
  std::vector<Eigen::Vector2d> positions;
  std::vector<uint32_t> ids;
  std::unordered_map<uint32_t, uint32_t> index_of;
  for (const core::Node& node : map.nodes) {
    if (!index_of.emplace(node.node_id, static_cast<uint32_t>(positions.size())).second) {
      throw std::invalid_argument("LocalizerMap::FromMap: duplicate node id " + std::to_string(node.node_id));
    }
    positions.push_back(frame.CameraPosition(node.world_from_camera));
    ids.push_back(node.node_id);
  }
  std::vector<std::pair<uint32_t, uint32_t>> edges;
  for (const core::Edge& e : map.edges) {
    const auto a = index_of.find(e.from_node_id), b = index_of.find(e.to_node_id);
    if (a == index_of.end() || b == index_of.end()) {
      throw std::invalid_argument("LocalizerMap::FromMap: edge " + std::to_string(e.edge_id) + " names a missing node");
    }
    edges.emplace_back(a->second, b->second);  // the constructor adds both directions
  }
  std::vector<sidechannel::WifiFingerprint> wifi(positions.size());
  std::vector<std::vector<float>> magnetic(positions.size());
  const float min_variance = static_cast<float>(wifi_options.min_variance_db2);
  for (const core::Fingerprint& f : map.fingerprints) {
    if (f.owner != core::FingerprintOwner::kNode) continue;
    const auto it = index_of.find(f.owner_id);
    if (it == index_of.end()) continue;
    sidechannel::WifiFingerprint& fp = wifi[it->second];
    for (const core::WifiMeasurement& m : f.wifi) {
      if (!std::isfinite(m.mean_rssi_dbm) || !std::isfinite(m.std_rssi_dbm)) continue;
      sidechannel::ApDistribution ap;
      ap.bssid = m.mac;
      ap.mean_dbm = m.mean_rssi_dbm;
      ap.variance_db2 = std::max(min_variance, m.std_rssi_dbm * m.std_rssi_dbm);
      ap.count = std::max<uint32_t>(1, m.count);
      fp.aps.push_back(ap);
    }
    std::sort(fp.aps.begin(), fp.aps.end(), [](const auto& x, const auto& y) { return x.bssid < y.bssid; });
    fp.aps.erase(std::unique(fp.aps.begin(), fp.aps.end(), [](const auto& x, const auto& y) { return x.bssid == y.bssid; }),
                 fp.aps.end());
    magnetic[it->second] = f.magnetic.magnitudes_ut;
  }
  LocalizerMap out(std::move(positions), edges, std::move(wifi), std::move(magnetic), options);
  out.map_node_ids_ = std::move(ids);
  return out;
}

std::optional<uint32_t> LocalizerMap::NodeOfMapId(uint32_t map_node_id) const {
  if (map_node_ids_.empty()) {
    if (map_node_id < positions_m_.size()) return map_node_id;
    return std::nullopt;
  }
  const auto it = std::find(map_node_ids_.begin(), map_node_ids_.end(), map_node_id);
  if (it == map_node_ids_.end()) return std::nullopt;
  return static_cast<uint32_t>(it - map_node_ids_.begin());
}

bool FixInNodeFrame(const core::HorizontalFrame& frame, const Eigen::Vector2d& node_position_m,
                    const core::Rigid3d& world_from_camera, const core::Matrix6d& covariance,
                    PlanarFix* fix, std::string* error) {
  auto fail = [&](const std::string& why) {
    if (error) *error = "6-DoF fix: " + why;
    return false;
  };
  if (!world_from_camera.IsValid()) return fail("pose not finite or quaternion not unit");
  if (!covariance.allFinite()) return fail("covariance not finite");
  if (!covariance.isApprox(covariance.transpose(), 1e-6) && !covariance.isZero()) return fail("covariance not symmetric");
  if ((covariance.diagonal().array() < 0.0).any()) return fail("covariance has a negative variance");
  // Position: camera centre in the floor, relative to the node (node frames share the floor axes).
  fix->node_from_device.position_m = frame.CameraPosition(world_from_camera) - node_position_m;
  fix->node_from_device.yaw_rad = frame.CameraHeading(world_from_camera);
  // Covariance (matcher order: rotation xyz [rad] in world, centre xyz [map units]) -> (x, y, yaw)
  // in floor metres: positions rotated into the floor and scaled; yaw = the rotation about up.
  const Eigen::Matrix3d r = frame.floor_from_world_rotation;
  const double s = frame.metres_per_unit;
  Eigen::Matrix<double, 3, 6> j = Eigen::Matrix<double, 3, 6>::Zero();
  j.block<2, 3>(0, 3) = s * r.topRows<2>();
  j.block<1, 3>(2, 0) = frame.up_in_world().transpose();
  Eigen::Matrix3d planar = j * covariance * j.transpose();
  planar = 0.5 * (planar + planar.transpose());
  // An unknown (zero) or degenerate covariance gets floors: 5 cm and 1 deg.
  planar(0, 0) = std::max(planar(0, 0), 0.05 * 0.05);
  planar(1, 1) = std::max(planar(1, 1), 0.05 * 0.05);
  planar(2, 2) = std::max(planar(2, 2), std::pow(M_PI / 180.0, 2));
  if (Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(planar).eigenvalues().minCoeff() <= 0.0) {
    planar = Eigen::Matrix3d(planar.diagonal().asDiagonal());
  }
  fix->covariance = planar;
  return true;
}

}  // namespace emloc::localizer
