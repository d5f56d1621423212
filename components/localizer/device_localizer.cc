#include "emloc/localizer/device_localizer.h"

#include <algorithm>
#include <cstdio>
#include <cmath>
#include <iterator>
#include <limits>
#include <map>
#include <set>
#include <stdexcept>
#include <unordered_map>

#include "emloc/core/map_io.h"
#include "emloc/odometry/pdr.h"
#include "emloc/sensing/ilc_reader.h"
#include "emloc/sidechannel/floor_protocol.h"
#include "emloc/sidechannel/radio_graph.h"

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

std::optional<DeviceMap> MakeRadioMap(const core::Map& map, const std::string& map_id, std::string* error) {
  if (map.metadata.kind != core::MapKind::kRadio) {
    *error = "not a radio map (kind " + core::MapKindName(map.metadata.kind) + ")";
    return std::nullopt;
  }
  if (map.nodes.empty()) {
    *error = "the radio map has no nodes";
    return std::nullopt;
  }
  // The settings its fingerprints were made with; a map without them was made with the defaults
  // LoadRadioFloor uses.
  const sidechannel::RadioGraphOptions defaults;
  sidechannel::WifiFingerprintOptions wifi = defaults.wifi;
  sidechannel::MagneticSegmentOptions magnetic = defaults.magnetic;
  if (const auto& f = map.metadata.fingerprint_settings) {
    wifi.max_staleness_ns = f->wifi_max_staleness_ns;
    wifi.min_variance_db2 = f->wifi_min_variance_db2;
    wifi.min_rssi_dbm = f->wifi_min_rssi_dbm;
    magnetic.length = f->magnetic_length;
    magnetic.spacing = f->magnetic_spacing;
    magnetic.min_samples = f->magnetic_min_samples;
    magnetic.subtract_mean = f->magnetic_subtract_mean;
  }
  // Nodes at (x, y, 0) floor metres: the identity frame keeps them where they are.
  const core::HorizontalFrame floor;
  DeviceMap out{LocalizerMap::FromMap(map, floor, {}, wifi), floor, {}, wifi, magnetic, false, map_id, ""};
  out.kind = core::MapKind::kRadio;
  out.description = "radio map " + map_id + ": " + std::to_string(out.graph.NumNodes()) + " nodes";
  return out;
}

namespace {

// MakeCameraMap (MakeRadioMap) reads the nodes' poses, the edges and the fingerprints: read just
// those chunks (each CRC-checked), never the point blocks, so the device's memory holds none of the
// visual map. `any_kind`: a radio map too (its metres_per_unit must be 1).
std::optional<DeviceMap> LoadMapFrom(core::MapReader& reader, const std::string& name, const std::string& map_id,
                                     double metres_per_unit, const sidechannel::WifiFingerprintOptions& wifi,
                                     bool any_kind, std::string* error) {
  const bool radio = reader.metadata().kind == core::MapKind::kRadio;
  if (radio && !any_kind) {
    *error = name + ": a radio map (no camera poses): not a camera map";
    return std::nullopt;
  }
  if (radio && metres_per_unit != 1.0) {
    *error = name + ": a radio map is in metres: metres_per_unit must be 1";
    return std::nullopt;
  }
  core::Map map;
  map.metadata = reader.metadata();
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
    out = radio ? MakeRadioMap(map, map_id, error) : MakeCameraMap(map, metres_per_unit, wifi, map_id, error);
  } catch (const std::invalid_argument& e) {
    *error = e.what();
  }
  if (!out) {
    *error = name + ": " + *error;
    return std::nullopt;
  }
  out->description = name + ": " + (radio ? "radio" : "camera") + " map, " + std::to_string(out->graph.NumNodes()) + " nodes";
  return out;
}

}  // namespace

std::optional<DeviceMap> LoadCameraMap(const fs::path& path, double metres_per_unit,
                                       const sidechannel::WifiFingerprintOptions& wifi, std::string* error) {
  core::MapReader reader;
  if (!reader.Open(path, error)) return std::nullopt;
  return LoadMapFrom(reader, path.string(), path.stem().string(), metres_per_unit, wifi, false, error);
}

std::optional<DeviceMap> LoadCameraMap(std::unique_ptr<std::istream> stream, const std::string& name,
                                       const std::string& map_id, double metres_per_unit,
                                       const sidechannel::WifiFingerprintOptions& wifi, std::string* error) {
  core::MapReader reader;
  if (!reader.Open(std::move(stream), name, error)) return std::nullopt;
  return LoadMapFrom(reader, name, map_id, metres_per_unit, wifi, false, error);
}

std::optional<DeviceMap> LoadDeviceMap(const fs::path& path, double metres_per_unit,
                                       const sidechannel::WifiFingerprintOptions& wifi, std::string* error) {
  core::MapReader reader;
  if (!reader.Open(path, error)) return std::nullopt;
  return LoadMapFrom(reader, path.string(), path.stem().string(), metres_per_unit, wifi, true, error);
}

std::optional<DeviceMap> LoadDeviceMap(std::unique_ptr<std::istream> stream, const std::string& name,
                                       const std::string& map_id, double metres_per_unit,
                                       const sidechannel::WifiFingerprintOptions& wifi, std::string* error) {
  core::MapReader reader;
  if (!reader.Open(std::move(stream), name, error)) return std::nullopt;
  return LoadMapFrom(reader, name, map_id, metres_per_unit, wifi, true, error);
}

std::vector<Particle> CarryParticles(const DeviceMap& from, const std::vector<Particle>& particles,
                                     const DeviceMap& to, size_t* moved) {
  // The angle of `from`'s floor x axis in `to`'s floor frame: turns offsets, yaws, covariances.
  const Eigen::Vector3d from_x_in_world = from.frame.floor_from_world_rotation.row(0).transpose();
  const Eigen::Vector3d from_x_in_to = to.frame.floor_from_world_rotation * from_x_in_world;
  const double turn = std::atan2(from_x_in_to.y(), from_x_in_to.x());
  const Eigen::Matrix2d r = Eigen::Rotation2Dd(turn).toRotationMatrix();
  Eigen::Matrix3d t = Eigen::Matrix3d::Identity();
  t.topLeftCorner<2, 2>() = r;
  std::unordered_map<uint32_t, uint32_t> to_index;  // map node id -> filter node of `to`
  for (uint32_t i = 0; i < to.graph.NumNodes(); ++i) to_index[to.graph.MapNodeId(i)] = i;
  size_t changed = 0;
  std::vector<Particle> out;
  out.reserve(particles.size());
  for (const Particle& p : particles) {
    Particle q = p;
    q.mean.head<2>() = r * p.mean.head<2>();
    q.mean.z() = p.mean.z() + turn;
    q.covariance = t * p.covariance * t.transpose();
    const auto kept = to_index.find(from.graph.MapNodeId(p.node));
    if (kept != to_index.end()) {
      q.node = kept->second;
    } else {
      // Its position in the world, in `to`'s floor frame, at the nearest node of `to`.
      const Eigen::Vector2d floor_from = from.graph.Position(p.node) + p.mean.head<2>();
      const double height = from.node_height_m.empty() ? 0.0 : from.node_height_m[p.node];
      const Eigen::Vector3d world = from.frame.ToWorld(Eigen::Vector3d(floor_from.x(), floor_from.y(), height));
      const Eigen::Vector2d floor_to = to.frame.ToFloor(world);
      uint32_t best = 0;
      double best_d2 = std::numeric_limits<double>::infinity();
      for (uint32_t i = 0; i < to.graph.NumNodes(); ++i) {
        const double d2 = (to.graph.Position(i) - floor_to).squaredNorm();
        if (d2 < best_d2) {
          best_d2 = d2;
          best = i;
        }
      }
      q.node = best;
      q.mean.head<2>() = floor_to - to.graph.Position(best);
      ++changed;
    }
    out.push_back(q);
  }
  if (moved != nullptr) *moved = changed;
  return out;
}

std::optional<sidechannel::RadioGraph> BuildFloorRadioGraph(const fs::path& dir, const std::vector<std::string>& exclude_walks,
                                                            size_t* walks_used, std::string* error) {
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
  sidechannel::RadioGraph graph = sidechannel::BuildRadioGraph(walks, sidechannel::RadioGraphOptions{});
  if (graph.nodes.empty()) {
    *error = dir.string() + ": the mapping walks give no node (no ground-truth waypoints?)";
    return std::nullopt;
  }
  if (walks_used != nullptr) *walks_used = walks.size();
  return graph;
}

std::optional<DeviceMap> LoadRadioFloor(const fs::path& dir, const std::vector<std::string>& exclude_walks,
                                        std::string* error) {
  size_t walks = 0;
  const std::optional<sidechannel::RadioGraph> graph = BuildFloorRadioGraph(dir, exclude_walks, &walks, error);
  if (!graph) return std::nullopt;
  const sidechannel::RadioGraphOptions graph_options;
  DeviceMap out{LocalizerMap::FromRadioGraph(*graph), core::HorizontalFrame{}, {}, graph_options.wifi,
                graph_options.magnetic, false, dir.filename().string(), ""};
  out.kind = core::MapKind::kRadio;
  out.description = "radio graph of " + std::to_string(walks) + " mapping walks: " +
                    std::to_string(graph->nodes.size()) + " nodes";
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
  if (!(clock_jump_s > online.max_scan_wait_s) || !std::isfinite(clock_jump_s)) {
    return Fail(error, "clock_jump_s must be finite and exceed max_scan_wait_s");
  }
  if (clock_jump_confirm < 1) return Fail(error, "clock_jump_confirm must be >= 1");
  if (!(stream_silence_s > 0.0)) return Fail(error, "stream_silence_s must be positive");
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

namespace {

constexpr const char* kStreamNames[] = {"motion", "wifi", "magnetometer", "images"};

std::string Seconds(int64_t ns) {
  char text[32];
  std::snprintf(text, sizeof(text), "%.1f s", static_cast<double>(ns) * 1e-9);
  return text;
}

}  // namespace

bool DeviceLocalizer::Timeline(Stream stream, int64_t device_ns, int64_t* timeline_ns, std::string* why) {
  int64_t t = device_ns + clock_offset_ns_;
  const auto jump_ns = static_cast<int64_t>(options_.clock_jump_s * 1e9);
  if (newest_ns_ > 0 && t < newest_ns_ - jump_ns) {
    // Further behind than any late input can be: a device clock that jumped back, once a run of
    // such inputs (in order among themselves) confirms it; one stale input alone is dropped.
    if (jump_run_ > 0 && device_ns == jump_last_device_ns_) {
      return Refuse(why, std::string(kStreamNames[stream]) + " stamp " + Seconds(newest_ns_ - t) +
                             " behind the newest input (clock jump back?)");
    }
    if (jump_run_ > 0 && device_ns > jump_last_device_ns_) {
      ++jump_run_;
    } else {
      jump_run_ = 1;
      jump_first_device_ns_ = device_ns;
    }
    jump_last_device_ns_ = device_ns;
    if (jump_run_ < options_.clock_jump_confirm) {
      return Refuse(why, std::string(kStreamNames[stream]) + " stamp " + Seconds(newest_ns_ - t) +
                             " behind the newest input (clock jump back? " + std::to_string(jump_run_) + "/" +
                             std::to_string(options_.clock_jump_confirm) + ")");
    }
    // Re-based: the first input of the run lands just after the newest one.
    const int64_t offset = newest_ns_ + 1 - jump_first_device_ns_;
    ++stats_.clock_jumps;
    stats_.last_jump_ns = offset - clock_offset_ns_;
    clock_offset_ns_ = offset;
    jump_run_ = 0;
    t = device_ns + clock_offset_ns_;
  } else {
    jump_run_ = 0;
  }
  if (t < stream_newest_ns_[stream]) {
    ++stats_.out_of_order;
    return Refuse(why, std::string(kStreamNames[stream]) + " stamp " + Seconds(stream_newest_ns_[stream] - t) +
                           " older than the previous " + kStreamNames[stream] + " input (out of order)");
  }
  *timeline_ns = t;
  return true;
}

void DeviceLocalizer::Seen(Stream stream, int64_t timeline_ns) {
  stream_newest_ns_[stream] = std::max(stream_newest_ns_[stream], timeline_ns);
  newest_ns_ = std::max(newest_ns_, timeline_ns);
}

size_t DeviceLocalizer::CarryFrom(const DeviceLocalizer& old) {
  // The device's clock and its motion references: stamps and odometry deltas continue.
  clock_offset_ns_ = old.clock_offset_ns_;
  newest_ns_ = old.newest_ns_;
  std::copy(std::begin(old.stream_newest_ns_), std::end(old.stream_newest_ns_), std::begin(stream_newest_ns_));
  jump_run_ = 0;
  prev_step_ns_ = old.prev_step_ns_;
  prev_heading_ = old.prev_heading_;
  prev_odom_ = old.prev_odom_;
  published_stamp_ns_ = old.published_stamp_ns_;
  next_request_id_ = old.next_request_id_;  // ids never repeat: an old request's answer is unknown
  requested_image_ns_ = old.requested_image_ns_;
  last_fix_pose_ = old.last_fix_pose_;
  stats_ = old.stats_;
  if (!old.online_.started()) return 0;
  size_t moved = 0;
  online_.Seed(CarryParticles(old.map_, old.online_.filter().particles(), map_, &moved),
               old.online_.applied_stamp_ns(), old.online_.last_fix_ns());
  return moved;
}

bool DeviceLocalizer::AddStep(const StepInput& device_step, std::string* why) {
  if (!(device_step.length_m >= 0.0 && device_step.length_m < 5.0)) {
    return Refuse(why, "length " + std::to_string(device_step.length_m) + " m");
  }
  StepInput step = device_step;
  if (!Timeline(kMotion, device_step.stamp_ns, &step.stamp_ns, why)) return false;
  odometry::PdrOptions sigmas;
  if (step.length_variance > 0.0) sigmas.step_length_sigma_m = std::sqrt(step.length_variance);
  if (step.heading_variance > 0.0) sigmas.heading_sigma_rad = std::sqrt(step.heading_variance);
  sigmas.heading_change_sigma_rad = options_.heading_change_sigma_rad;
  const odometry::MotionIncrement inc = odometry::IncrementFromStep(
      step.stamp_ns, prev_step_ns_.value_or(step.stamp_ns), step.length_m, step.heading_rad, prev_heading_, sigmas);
  if (!online_.AddMotion(inc, why)) return false;
  Seen(kMotion, step.stamp_ns);
  prev_step_ns_ = step.stamp_ns;
  prev_heading_ = step.heading_rad;
  return true;
}

bool DeviceLocalizer::AddOdometry(const OdometryInput& device_odometry, std::string* why) {
  OdometryInput odometry = device_odometry;
  if (!Timeline(kMotion, device_odometry.pose.stamp_ns, &odometry.pose.stamp_ns, why)) return false;
  if (!prev_odom_) {
    prev_odom_ = odometry;
    Seen(kMotion, odometry.pose.stamp_ns);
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
  if (!online_.AddMotion(inc, why)) return false;
  Seen(kMotion, odometry.pose.stamp_ns);
  return true;
}

bool DeviceLocalizer::AddWifiScan(const core::WifiScan& device_scan, std::string* why) {
  int64_t t = 0;
  if (!Timeline(kWifi, device_scan.stamp_ns, &t, why)) return false;
  const int64_t shift = t - device_scan.stamp_ns;
  bool ok = false;
  if (shift == 0) {
    ok = online_.AddWifiScan(device_scan, why);
  } else {
    core::WifiScan scan = device_scan;
    scan.stamp_ns = t;
    for (auto& o : scan.observations) {
      if (o.last_seen_ns != 0) o.last_seen_ns += shift;
    }
    ok = online_.AddWifiScan(scan, why);
  }
  if (ok) Seen(kWifi, t);
  return ok;
}

bool DeviceLocalizer::AddMagnetic(const core::MagneticSample& device_sample, std::string* why) {
  core::MagneticSample sample = device_sample;
  if (!Timeline(kMagnetic, device_sample.stamp_ns, &sample.stamp_ns, why)) return false;
  if (!online_.AddMagnetic(sample, why)) return false;
  Seen(kMagnetic, sample.stamp_ns);
  return true;
}

bool DeviceLocalizer::AddScanWithoutWifi(int64_t device_ns, std::string* why) {
  int64_t t = 0;
  if (!Timeline(kWifi, device_ns, &t, why)) return false;
  if (!online_.AddScanWithoutWifi(t, why)) return false;
  Seen(kWifi, t);
  return true;
}

std::optional<MatchRequestPlan> DeviceLocalizer::PlanMatch(int64_t device_image_ns, int64_t now_ns) {
  // Callers offer their newest image after every input: each image is placed on the timeline
  // (and counted) once.
  if (device_image_ns != image_device_ns_) {
    image_device_ns_ = device_image_ns;
    std::string why;
    image_on_timeline_ = Timeline(kImages, device_image_ns, &image_timeline_ns_, &why);
    if (image_on_timeline_) Seen(kImages, image_timeline_ns_);
  }
  if (!image_on_timeline_) return std::nullopt;
  const int64_t image_stamp_ns = image_timeline_ns_;
  if (image_stamp_ns <= requested_image_ns_) return std::nullopt;
  const int64_t timeout_ns = static_cast<int64_t>(options_.match_timeout_s * 1e9);
  if (outstanding_ && now_ns - outstanding_->sent_ns < timeout_ns) return std::nullopt;
  const std::vector<NodeBelief> proposal = online_.Propose(static_cast<size_t>(options_.propose_k));
  if (proposal.empty()) return std::nullopt;
  Outstanding r;
  r.id = ++next_request_id_;
  r.sent_ns = now_ns;
  r.image_stamp_ns = image_stamp_ns;
  r.image_device_ns = device_image_ns;
  for (const auto& b : proposal) r.map_node_ids.push_back(map_.graph.MapNodeId(b.node));
  // The matcher finds the image by the device's own stamp.
  MatchRequestPlan plan{r.id, device_image_ns, r.map_node_ids, options_.min_inliers};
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
      pose.stamp_ns = request.image_device_ns;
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
  pose.stamp_ns = stamp_ns - clock_offset_ns_;  // the device's clock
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
  belief.stamp_ns = online_.applied_stamp_ns() - clock_offset_ns_;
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
  r.stamp_ns = std::max<int64_t>(now - clock_offset_ns_, 0);
  r.status = online_.Status(now);
  r.n_eff = online_.started() ? online_.filter().NEff() : 0.0;
  r.policy_n_eff = online_.started() ? online_.filter().update_n_eff() : 0.0;
  r.match_attempts = stats_.requests;
  r.match_successes = stats_.successes;
  r.last_fix_ns = online_.last_fix_ns() ? *online_.last_fix_ns() - clock_offset_ns_ : 0;
  r.message = std::string(DeviceStatusName(r.status)) + "; filter " +
              (online_.started() ? StatusName(online_.Estimate(1).status) : "not started");
  // Streams that stopped while others went on.
  const auto silence_ns = static_cast<int64_t>(options_.stream_silence_s * 1e9);
  for (int i = 0; i < kNumStreams; ++i) {
    const int64_t last = stream_newest_ns_[i];
    if (last > 0 && newest_ns_ - last > silence_ns) {
      r.message += std::string("; no ") + kStreamNames[i] + " for " + Seconds(newest_ns_ - last);
    }
  }
  if (stats_.out_of_order > 0) r.message += "; " + std::to_string(stats_.out_of_order) + " out-of-order inputs dropped";
  if (stats_.clock_jumps > 0) {
    r.message += "; device clock jumped back " + Seconds(stats_.last_jump_ns) + ", re-based (" +
                 std::to_string(stats_.clock_jumps) + "x)";
  }
  return r;
}

}  // namespace emloc::localizer
