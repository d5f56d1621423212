#include "components/localizer/device_localizer.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <stdexcept>

#include "components/core/map_io.h"
#include "components/odometry/pdr.h"
#include "components/sensing/ilc_reader.h"
#include "components/sidechannel/floor_protocol.h"
#include "components/sidechannel/radio_graph.h"

namespace emloc::localizer {

namespace fs = std::filesystem;

namespace {

constexpr double kUnknownVariance = 1e6;  // ROS convention for an unobserved pose axis

bool Fail(std::string* error, const std::string& what) {
  *error = what;
  return false;
}

}  // namespace

std::optional<DeviceMap> MakeCameraMap(const core::Map& map, double metres_per_unit,
                                       const sidechannel::WifiFingerprintOptions& wifi, const std::string& map_id,
                                       std::string* error) {
  core::HorizontalFrame frame;
  if (!core::EstimateHorizontalFrame(map.nodes, metres_per_unit, &frame, error)) return std::nullopt;
  DeviceMap out{LocalizerMap::FromMap(map, frame, {}, wifi), frame, {}, std::nullopt, std::nullopt, true, map_id, ""};
  // Camera height of every filter node in the floor frame: a 2D estimate is lifted to the height
  // of its nearest node (a floor plane through the mean camera would put cameras on a sloping or
  // pitched walk metres off in height).
  std::map<uint32_t, double> height_of_map_node;
  for (const core::Node& n : map.nodes) height_of_map_node[n.node_id] = frame.ToFloor3(n.world_from_camera.translation).z();
  out.node_height_m.assign(out.graph.NumNodes(), 0.0);
  for (uint32_t i = 0; i < out.graph.NumNodes(); ++i) {
    const auto it = height_of_map_node.find(out.graph.MapNodeId(i));
    if (it != height_of_map_node.end()) out.node_height_m[i] = it->second;
  }
  out.description = "camera map " + map_id + ": " + std::to_string(out.graph.NumNodes()) + " nodes";
  return out;
}

std::optional<DeviceMap> LoadCameraMap(const fs::path& path, double metres_per_unit,
                                       const sidechannel::WifiFingerprintOptions& wifi, std::string* error) {
  // MakeCameraMap reads the nodes' poses, the edges and the fingerprints: read just those chunks
  // (each CRC-checked), never the point blocks, so the device's memory holds none of the visual map.
  core::MapReader reader;
  if (!reader.Open(path, error)) return std::nullopt;
  core::Map map;
  const std::vector<uint32_t> ids = reader.NodeIds();
  map.nodes.reserve(ids.size());
  for (uint32_t id : ids) {
    std::optional<core::Node> node = reader.LoadNode(id, error);
    if (!node) return std::nullopt;
    std::vector<uint32_t>().swap(node->visible_point_ids);  // the matcher's business, not the filter's
    map.nodes.push_back(std::move(*node));
  }
  std::optional<std::vector<core::Edge>> edges = reader.LoadEdges(error);
  if (!edges) return std::nullopt;
  map.edges = std::move(*edges);
  std::optional<std::vector<core::Fingerprint>> fingerprints = reader.LoadFingerprints(error);
  if (!fingerprints) return std::nullopt;
  map.fingerprints = std::move(*fingerprints);
  std::optional<DeviceMap> out;
  try {
    // The lazy reader checks each chunk, not the references across them (ReadMap does): an edge
    // naming a missing node is refused here (LocalizerMap::FromMap).
    out = MakeCameraMap(map, metres_per_unit, wifi, path.stem().string(), error);
  } catch (const std::invalid_argument& e) {
    *error = e.what();
  }
  if (!out) {
    *error = path.string() + ": " + *error;
    return std::nullopt;
  }
  out->description = "camera map " + path.string() + ": " + std::to_string(out->graph.NumNodes()) + " nodes";
  return out;
}

std::optional<DeviceMap> LoadRadioFloor(const fs::path& dir, const std::vector<std::string>& exclude_walks,
                                        std::string* error) {
  const auto split = sidechannel::SplitFloor(dir, sidechannel::FloorProtocolOptions{}, error);
  if (!split) return std::nullopt;
  const std::set<std::string> excluded(exclude_walks.begin(), exclude_walks.end());
  // An ILC floor (path_data_files/) maps with the protocol's mapping paths; a plain folder of
  // walks maps with all of them (minus the excluded ones).
  std::vector<fs::path> files = split->map_paths;
  std::error_code ec;
  if (!fs::is_directory(dir / "path_data_files", ec)) {
    files.insert(files.end(), split->test_paths.begin(), split->test_paths.end());
    std::sort(files.begin(), files.end());
  }
  std::vector<core::SensorTrace> walks;
  for (const auto& file : files) {
    if (excluded.count(file.filename().string())) continue;
    core::SensorTrace t;
    if (!sensing::ReadIlcPathFile(file, &t, error)) return std::nullopt;
    walks.push_back(std::move(t));
  }
  if (walks.empty()) {
    *error = dir.string() + ": no mapping walk left";
    return std::nullopt;
  }
  const sidechannel::RadioGraphOptions graph_options;
  const sidechannel::RadioGraph graph = sidechannel::BuildRadioGraph(walks, graph_options);
  if (graph.nodes.empty()) {
    *error = dir.string() + ": the mapping walks give no node (no ground-truth waypoints?)";
    return std::nullopt;
  }
  DeviceMap out{LocalizerMap::FromRadioGraph(graph), core::HorizontalFrame{}, {}, graph_options.wifi,
                graph_options.magnetic, false, dir.filename().string(), ""};
  out.description = "radio graph of " + std::to_string(walks.size()) + " mapping walks: " +
                    std::to_string(graph.nodes.size()) + " nodes";
  return out;
}

bool DeviceLocalizerOptions::Check(std::string* error) const {
  if (propose_k < 1 || propose_k > 256) return Fail(error, "propose_k must be in [1, 256]");
  if (min_inliers < 1) return Fail(error, "min_inliers must be >= 1");
  if (!(match_timeout_s > 0.0 && std::isfinite(match_timeout_s))) return Fail(error, "match_timeout_s must be positive");
  if (!(heading_change_sigma_rad >= 0.0) || !(odom_sigma_per_m >= 0.0) || !(odom_yaw_sigma_per_m >= 0.0)) {
    return Fail(error, "sigmas must be >= 0");
  }
  if (odom_heading_offset_rad && !std::isfinite(*odom_heading_offset_rad)) {
    return Fail(error, "odom_heading_offset must be finite");
  }
  return online.Check(error);
}

namespace {

// The loop's options with the map's fingerprint settings.
OnlineLocalizerOptions WithMapSettings(const DeviceMap& map, OnlineLocalizerOptions online) {
  if (map.wifi) online.wifi = *map.wifi;
  if (map.magnetic) online.magnetic = *map.magnetic;
  if (map.neutral_missing_fingerprint) online.filter.neutral_missing_fingerprint = true;
  return online;
}

DeviceLocalizerOptions Checked(DeviceLocalizerOptions options) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("DeviceLocalizerOptions: " + error);
  return options;
}

}  // namespace

DeviceLocalizer::DeviceLocalizer(const DeviceMap& map, DeviceLocalizerOptions options)
    : map_(map), options_(Checked(std::move(options))), online_(map.graph, WithMapSettings(map, options_.online)) {
  options_.online = online_.options();
}

bool DeviceLocalizer::Refuse(std::string* why, const std::string& what) {
  ++stats_.refused;
  *why = what;
  return false;
}

bool DeviceLocalizer::AddStep(const StepInput& step, std::string* why) {
  if (!(step.length_m >= 0.0 && step.length_m < 5.0)) {
    return Refuse(why, "length " + std::to_string(step.length_m) + " m");
  }
  odometry::PdrOptions sigmas;
  if (step.length_variance > 0.0) sigmas.step_length_sigma_m = std::sqrt(step.length_variance);
  if (step.heading_variance > 0.0) sigmas.heading_sigma_rad = std::sqrt(step.heading_variance);
  sigmas.heading_change_sigma_rad = options_.heading_change_sigma_rad;
  const odometry::MotionIncrement inc = odometry::IncrementFromStep(
      step.stamp_ns, prev_step_ns_.value_or(step.stamp_ns), step.length_m, step.heading_rad, prev_heading_, sigmas);
  if (!online_.AddMotion(inc, why)) return false;
  prev_step_ns_ = step.stamp_ns;
  prev_heading_ = step.heading_rad;
  return true;
}

bool DeviceLocalizer::AddOdometry(const OdometryInput& odometry, std::string* why) {
  if (!prev_odom_) {
    prev_odom_ = odometry;
    return true;
  }
  const odometry::OdometryPose& prev = prev_odom_->pose;
  const odometry::OdometryPose& pose = odometry.pose;
  odometry::MotionIncrement inc;
  try {
    Eigen::Matrix3d c;
    const double d = (pose.position_m - prev.position_m).head<2>().norm();
    if (!odometry.covariance.isZero() && !prev_odom_->covariance.isZero()) {
      c = odometry::IncrementCovarianceFromPoseCovariances(prev_odom_->covariance, odometry.covariance,
                                                           odometry::YawFromQuaternion(prev.odom_from_base));
    } else {
      const double sp = options_.odom_sigma_per_m * d + 0.01, sy = options_.odom_yaw_sigma_per_m * d + 0.005;
      c = Eigen::Vector3d(sp * sp, sp * sp, sy * sy).asDiagonal();
    }
    inc = odometry::IncrementFromOdometry(prev, pose, c);
  } catch (const std::invalid_argument& e) {
    prev_odom_.reset();  // start again from the next message
    return Refuse(why, e.what());
  }
  if (options_.odom_heading_offset_rad) {
    inc.heading_map_rad =
        odometry::WrapAngleRad(odometry::YawFromQuaternion(pose.odom_from_base) + *options_.odom_heading_offset_rad);
    inc.heading_variance_rad2 = 0.1 * 0.1;
  }
  prev_odom_ = odometry;
  return online_.AddMotion(inc, why);
}

bool DeviceLocalizer::AddWifiScan(const core::WifiScan& scan, std::string* why) {
  return online_.AddWifiScan(scan, why);
}

bool DeviceLocalizer::AddMagnetic(const core::MagneticSample& sample, std::string* why) {
  return online_.AddMagnetic(sample, why);
}

bool DeviceLocalizer::AddScanWithoutWifi(int64_t stamp_ns, std::string* why) {
  return online_.AddScanWithoutWifi(stamp_ns, why);
}

std::optional<MatchRequestPlan> DeviceLocalizer::PlanMatch(int64_t image_stamp_ns, int64_t now_ns) {
  if (image_stamp_ns <= requested_image_ns_) return std::nullopt;
  const int64_t timeout_ns = static_cast<int64_t>(options_.match_timeout_s * 1e9);
  if (outstanding_ && now_ns - outstanding_->sent_ns < timeout_ns) return std::nullopt;
  const std::vector<NodeBelief> proposal = online_.Propose(static_cast<size_t>(options_.propose_k));
  if (proposal.empty()) return std::nullopt;
  Outstanding r;
  r.id = ++next_request_id_;
  r.sent_ns = now_ns;
  r.image_stamp_ns = image_stamp_ns;
  for (const auto& b : proposal) r.map_node_ids.push_back(map_.graph.MapNodeId(b.node));
  MatchRequestPlan plan{r.id, image_stamp_ns, r.map_node_ids, options_.min_inliers};
  requested_image_ns_ = image_stamp_ns;
  outstanding_ = std::move(r);
  ++stats_.requests;
  return plan;
}

void DeviceLocalizer::CancelMatch(uint64_t request_id) {
  if (!outstanding_ || outstanding_->id != request_id) return;
  requested_image_ns_ = 0;
  outstanding_.reset();
  --stats_.requests;
}

DeviceLocalizer::MatchOutcome DeviceLocalizer::AddMatchResult(uint64_t request_id, bool success,
                                                              const core::Rigid3d& world_from_camera,
                                                              const core::Matrix6d& covariance, std::string* why) {
  if (!outstanding_ || request_id != outstanding_->id) {
    Refuse(why, "request " + std::to_string(request_id) + " is not outstanding");
    return MatchOutcome::kRefused;
  }
  const Outstanding request = *outstanding_;
  outstanding_.reset();
  if (!success) {
    *why = "the matcher found no pose";
    return MatchOutcome::kNoPose;
  }
  // The fix attaches to the candidate node nearest to it that holds particles.
  const Eigen::Vector2d at = map_.frame.CameraPosition(world_from_camera);
  std::vector<std::pair<double, uint32_t>> candidates;
  for (uint32_t id : request.map_node_ids) {
    if (const auto node = map_.graph.NodeOfMapId(id)) {
      candidates.emplace_back((map_.graph.Position(*node) - at).norm(), *node);
    }
  }
  candidates.emplace_back(0.0, map_.graph.NearestNode(at));
  std::sort(candidates.begin(), candidates.end());
  *why = "no candidate node";
  for (const auto& [distance, node] : candidates) {
    PlanarFix fix;
    if (!FixInNodeFrame(map_.frame, map_.graph.Position(node), world_from_camera, covariance, &fix, why)) break;
    if (online_.AddFix(request.image_stamp_ns, node, fix, why)) {
      ++stats_.successes;
      DevicePose pose;
      pose.stamp_ns = request.image_stamp_ns;
      pose.position = world_from_camera.translation;
      pose.rotation = world_from_camera.rotation.normalized();
      pose.covariance_ros = core::CovarianceToRosOrder(covariance);
      pose.from_fix = true;
      last_fix_pose_ = pose;
      return MatchOutcome::kApplied;
    }
  }
  ++stats_.refused;
  return MatchOutcome::kRefused;
}

bool DeviceLocalizer::TakeNewEstimate() {
  if (!online_.started() || online_.applied_stamp_ns() == published_stamp_ns_) return false;
  published_stamp_ns_ = online_.applied_stamp_ns();
  return true;
}

DevicePose DeviceLocalizer::Pose() const {
  const int64_t stamp_ns = online_.applied_stamp_ns();
  const LocalizerEstimate e = online_.Estimate(1);
  const core::HorizontalFrame& frame = map_.frame;
  const Eigen::Matrix3d world_from_floor = frame.floor_from_world_rotation.transpose();
  const double height_m = map_.node_height_m.empty() ? 0.0 : map_.node_height_m[map_.graph.NearestNode(e.position_m)];
  DevicePose pose;
  pose.stamp_ns = stamp_ns;
  pose.position = frame.ToWorld(Eigen::Vector3d(e.position_m.x(), e.position_m.y(), height_m));
  pose.rotation =
      Eigen::Quaterniond(world_from_floor * Eigen::AngleAxisd(e.yaw_rad, Eigen::Vector3d::UnitZ()).toRotationMatrix())
          .normalized();
  const double s2 = 1.0 / (frame.metres_per_unit * frame.metres_per_unit);
  Eigen::Matrix3d pos_floor = Eigen::Matrix3d::Zero();
  // The mixture's spread plus the side channels' error floor (OnlineLocalizer::PositionCovariance).
  pos_floor.topLeftCorner<2, 2>() = online_.PositionCovariance(e, stamp_ns).topLeftCorner<2, 2>() * s2;
  pos_floor(2, 2) = kUnknownVariance;
  core::Matrix6d cov = core::Matrix6d::Zero();
  cov.topLeftCorner<3, 3>() = world_from_floor * pos_floor * world_from_floor.transpose();
  const Eigen::Matrix3d rot_floor = Eigen::Vector3d(kUnknownVariance, kUnknownVariance, e.covariance(2, 2)).asDiagonal();
  cov.bottomRightCorner<3, 3>() = world_from_floor * rot_floor * world_from_floor.transpose();
  pose.covariance_ros = 0.5 * (cov + cov.transpose());
  return pose;
}

DeviceBelief DeviceLocalizer::Belief() const {
  const LocalizerEstimate e = online_.Estimate(static_cast<size_t>(options_.propose_k));
  DeviceBelief belief;
  belief.stamp_ns = online_.applied_stamp_ns();
  double sum = 0.0;
  for (const auto& b : e.top_nodes) {
    const double p = std::clamp(b.probability, 0.0, 1.0);
    if (sum + p > 1.0) break;  // neighbourhood masses can overlap; the topic promises a sum <= 1
    sum += p;
    belief.nodes.emplace_back(map_.graph.MapNodeId(b.node), static_cast<float>(p));
  }
  belief.n_eff = e.n_eff;
  belief.policy_n_eff = online_.filter().update_n_eff();
  belief.particle_count = static_cast<uint32_t>(online_.filter().particles().size());
  return belief;
}

int64_t DeviceLocalizer::Now() const { return std::max(online_.applied_stamp_ns(), prev_step_ns_.value_or(0)); }

DeviceStatusReport DeviceLocalizer::Status() const {
  const int64_t now = Now();
  DeviceStatusReport r;
  r.stamp_ns = std::max<int64_t>(now, 0);
  r.status = online_.Status(now);
  r.n_eff = online_.started() ? online_.filter().NEff() : 0.0;
  r.policy_n_eff = online_.started() ? online_.filter().update_n_eff() : 0.0;
  r.match_attempts = stats_.requests;
  r.match_successes = stats_.successes;
  r.last_fix_ns = online_.last_fix_ns().value_or(0);
  r.message = std::string(DeviceStatusName(r.status)) + "; filter " +
              (online_.started() ? StatusName(online_.Estimate(1).status) : "not started");
  return r;
}

}  // namespace emloc::localizer
