// localizer: the EM-LOC localiser of one device (`device_id`) over DDS. A thin adapter over
// emloc::localizer::OnlineLocalizer (the same loop `emloc_eval sidechannel` replays offline).
//
// Reads   <prefix>/steps                    emloc/StepEvent (this device; people)
//         <prefix>/<device>/odom            nav_msgs/Odometry (robots)
//         <prefix>/wifi_scan                emloc/WifiScan (this device)
//         <prefix>/<device>/magnetic_field  sensor_msgs/MagneticField
//         <prefix>/match_result             emloc/MatchResult (this device, the outstanding request)
//         <prefix>/<device>/image/compressed, camera_info   (camera: true)
// Writes  <prefix>/<device>/pose            geometry_msgs/PoseWithCovarianceStamped (ROS 2 name
//                                           rt/<prefix>/<device>/pose), frame "map"
//         <prefix>/node_belief              emloc/NodeBelief (n_eff: current weights; policy_n_eff:
//                                           the last update's, before its resampling, which the
//                                           policy compares with tau_eff * particle_count)
//         <prefix>/localization_status      emloc/LocalizationStatus (the same two N_effs)
//         <prefix>/match_request            emloc/MatchRequest (camera: true)
//
// Parameters (one of map / floor):
//   map, metres_per_unit   an .emap with node fingerprints; nodes = camera centres in its
//                          horizontal floor frame (core::HorizontalFrame); poses are published in
//                          the map's world frame (map units)
//   floor, exclude_walks   an ILC floor folder: the radio-only graph of its mapping paths
//                          (sidechannel::SplitFloor, as emloc_eval sidechannel); a folder without
//                          path_data_files/ is a folder of walks, all mapping walks except the file
//                          names listed in exclude_walks; poses are in floor metres (z = 0)
//   map_id                 MapInfo / MatchRequest map id (default: the file or folder name)
//   num_particles, seed, tau_eff, temper, wifi_scale, magnetic_scale, use_magnetic   filter
//   propose_k (10), min_inliers (8), match_timeout_s (2, wall clock), fix_valid_s (5, sensor time)
//   coarse_sigma_floor_m (2.5)  added in quadrature to the published x / y sigma while no fix is
//                          valid (OnlineLocalizerOptions)
//   camera (false)         subscribe images and send match requests (paper Alg. 1)
//   heading_change_sigma_rad (0.1)  step increments (StepEvent carries length and heading sigmas)
//   odom_sigma_per_m (0.05), odom_yaw_sigma_per_m (0.02)  odometry increment noise when the
//                          Odometry messages carry no covariance
//   odom_heading_offset_deg  when set: map heading = odometry yaw + this (an odom frame aligned
//                          with the map, e.g. a compass-backed robot); otherwise the yaw is unknown
//   topic_prefix ("emloc"), status_period_ms (1000)
//
// Every input runs on its reader's own thread (Dispatch::kOwnThread) under one mutex; pose and
// node belief are published after each input that moved the filter, the status on a timer too.
// Refused inputs (OnlineLocalizer::Add* false, unknown match results, odometry that does not
// compose) are counted and logged rate-limited.

#include <chrono>
#include <filesystem>
#include <mutex>
#include <optional>
#include <set>

#include "components/core/horizontal_frame.h"
#include "components/core/map_io.h"
#include "components/localizer/online_localizer.h"
#include "components/odometry/pdr.h"
#include "components/runtime/component.h"
#include "components/runtime/dds.h"
#include "components/runtime/qos.h"
#include "components/runtime/registry.h"
#include "components/runtime/stamp.h"
#include "components/runtime/topic_names.h"
#include "components/runtime/topic_types.h"
#include "components/sensing/ilc_reader.h"
#include "components/sidechannel/floor_protocol.h"
#include "components/sidechannel/radio_graph.h"
#include "emloc.h"
#include "geometry_msgs.h"
#include "nav_msgs.h"
#include "sensor_msgs.h"

namespace emloc::localizer {
namespace {

namespace fs = std::filesystem;
using runtime::Status;

constexpr double kNsPerS = 1e9;
constexpr double kUnknownVariance = 1e6;  // ROS convention for an unobserved pose axis

struct LocalizerComponentOptions {
  std::string map_file, floor_dir, map_id, prefix = runtime::kDefaultTopicPrefix;
  std::vector<std::string> exclude_walks;
  double metres_per_unit = 1.0;
  OnlineLocalizerOptions online;
  int propose_k = 10;
  int min_inliers = 8;
  double match_timeout_s = 2.0;
  bool camera = false;
  double heading_change_sigma_rad = 0.1;
  double odom_sigma_per_m = 0.05;
  double odom_yaw_sigma_per_m = 0.02;
  std::optional<double> odom_heading_offset_rad;
  int64_t status_period_ms = 1000;

  bool Check(std::string* error) const {
    if (map_file.empty() == floor_dir.empty()) return Fail(error, "give exactly one of map and floor");
    if (!(metres_per_unit > 0.0 && std::isfinite(metres_per_unit))) return Fail(error, "metres_per_unit must be positive");
    if (propose_k < 1 || propose_k > 256) return Fail(error, "propose_k must be in [1, 256]");
    if (min_inliers < 1) return Fail(error, "min_inliers must be >= 1");
    if (!(match_timeout_s > 0.0 && std::isfinite(match_timeout_s))) return Fail(error, "match_timeout_s must be positive");
    if (!(heading_change_sigma_rad >= 0.0) || !(odom_sigma_per_m >= 0.0) || !(odom_yaw_sigma_per_m >= 0.0)) {
      return Fail(error, "sigmas must be >= 0");
    }
    if (status_period_ms < 10) return Fail(error, "status_period_ms must be >= 10");
    std::string sub;
    if (!online.Check(&sub)) return Fail(error, sub);
    return true;
  }
  static bool Fail(std::string* error, const std::string& what) {
    *error = what;
    return false;
  }
};

class LocalizerComponent : public runtime::Component {
 public:
  using Component::Component;

 protected:
  Status OnConfigure() override {
    auto& p = parameters();
    auto& o = options_;
    auto& f = o.online.filter;
    int64_t seed = f.seed;
    double offset_deg = 0.0;
    p.Get("map", &o.map_file);
    p.Get("metres_per_unit", &o.metres_per_unit);
    p.Get("floor", &o.floor_dir);
    p.Get("exclude_walks", &o.exclude_walks);
    p.Get("map_id", &o.map_id);
    p.Get("topic_prefix", &o.prefix);
    p.Get("num_particles", &f.num_particles);
    if (p.Get("seed", &seed)) f.seed = static_cast<uint32_t>(seed);
    p.Get("tau_eff", &f.tau_eff);
    p.Get("temper", &f.temper);
    p.Get("wifi_scale", &f.wifi_scale);
    p.Get("magnetic_scale", &f.magnetic_scale);
    p.Get("use_magnetic", &o.online.use_magnetic);
    p.Get("propose_k", &o.propose_k);
    p.Get("min_inliers", &o.min_inliers);
    p.Get("match_timeout_s", &o.match_timeout_s);
    p.Get("fix_valid_s", &o.online.fix_valid_s);
    p.Get("coarse_sigma_floor_m", &o.online.coarse_sigma_floor_m);
    p.Get("camera", &o.camera);
    p.Get("heading_change_sigma_rad", &o.heading_change_sigma_rad);
    p.Get("odom_sigma_per_m", &o.odom_sigma_per_m);
    p.Get("odom_yaw_sigma_per_m", &o.odom_yaw_sigma_per_m);
    if (p.Get("odom_heading_offset_deg", &offset_deg)) o.odom_heading_offset_rad = offset_deg * M_PI / 180.0;
    p.Get("status_period_ms", &o.status_period_ms);
    if (!p.status().ok()) return p.status();
    if (device_id().empty()) return Status::Error("localizer '" + name() + "' needs a device_id");
    std::string error;
    const std::string where = p.file() + ": component '" + name() + "': ";
    if (!o.Check(&error)) return Status::Error(where + error);
    if (!o.map_file.empty()) {
      if (!LoadMap(&error)) return Status::Error(where + error);
    } else if (!LoadFloor(&error)) {
      return Status::Error(where + error);
    }
    online_.emplace(*map_, o.online);

    auto& participant = this->participant();
    const std::string& dev = device_id();
    const std::string& prefix = o.prefix;
    const auto state = runtime::QosProfile::State(runtime::kStateDepth);
    pose_writer_.emplace(participant, runtime::RosTopicName(runtime::PoseTopic(prefix, dev)), state);
    belief_writer_.emplace(participant, runtime::RosTopicName(runtime::NodeBeliefTopic(prefix)), state);
    status_writer_.emplace(participant, runtime::RosTopicName(runtime::StatusTopic(prefix)), state);
    runtime::ReaderOptions own;
    own.dispatch = runtime::Dispatch::kOwnThread;
    step_reader_.emplace(participant, runtime::RosTopicName(runtime::StepTopic(prefix)), state,
                         [this](const emloc_msg_dds__StepEvent_& m, const dds_sample_info_t&) { OnStep(m); }, own);
    odom_reader_.emplace(participant, runtime::RosTopicName(runtime::OdometryTopic(prefix, dev)), state,
                         [this](const nav_msgs_msg_dds__Odometry_& m, const dds_sample_info_t&) { OnOdometry(m); }, own);
    wifi_reader_.emplace(participant, runtime::RosTopicName(runtime::WifiTopic(prefix)),
                         runtime::QosProfile::State(runtime::kWifiDepth),
                         [this](const emloc_msg_dds__WifiScan_& m, const dds_sample_info_t&) { OnWifi(m); }, own);
    mag_reader_.emplace(
        participant, runtime::RosTopicName(runtime::MagneticTopic(prefix, dev)), runtime::QosProfile::Sensor(runtime::kSensorDepth),
        [this](const sensor_msgs_msg_dds__MagneticField_& m, const dds_sample_info_t&) { OnMagnetic(m); }, own);
    if (o.camera) {
      request_writer_.emplace(participant, runtime::RosTopicName(runtime::MatchRequestTopic(prefix)), state);
      result_reader_.emplace(participant, runtime::RosTopicName(runtime::MatchResultTopic(prefix)), state,
                             [this](const emloc_msg_dds__MatchResult_& m, const dds_sample_info_t&) { OnMatchResult(m); },
                             own);
      image_reader_.emplace(
          participant, runtime::RosTopicName(runtime::ImageTopic(prefix, dev)), runtime::QosProfile::State(runtime::kImageDepth),
          [this](const sensor_msgs_msg_dds__CompressedImage_& m, const dds_sample_info_t&) { OnImage(m); }, own);
      info_reader_.emplace(participant, runtime::RosTopicName(runtime::CameraInfoTopic(prefix, dev)), state,
                           [this](const sensor_msgs_msg_dds__CameraInfo_& m, const dds_sample_info_t&) { OnCameraInfo(m); },
                           own);
    }
    LogInfo("map '" + o.map_id + "': " + std::to_string(map_->NumNodes()) + " nodes, " +
            std::to_string(f.num_particles) + " particles" + (o.camera ? ", camera on" : ", no camera"));
    return Status::Ok();
  }

  Status OnActivate() override {
    StartTimer(std::chrono::milliseconds(options_.status_period_ms), [this] {
      std::lock_guard<std::mutex> lock(mutex_);
      PublishStatus();
    });
    return Status::Ok();
  }

  Status OnDeactivate() override {
    std::lock_guard<std::mutex> lock(mutex_);
    const OnlineStats& s = online_->stats();
    LogInfo("steps/odometry " + std::to_string(s.motions) + ", scans " + std::to_string(s.scans) + ", observations " +
            std::to_string(s.observations) + ", refused " + std::to_string(s.rejected + ignored_) + ", match requests " +
            std::to_string(attempts_) + ", successes " + std::to_string(successes_) + ", poses " + std::to_string(poses_));
    return Status::Ok();
  }

  Status OnCleanup() override {
    step_reader_.reset();
    odom_reader_.reset();
    wifi_reader_.reset();
    mag_reader_.reset();
    result_reader_.reset();
    image_reader_.reset();
    info_reader_.reset();
    pose_writer_.reset();
    belief_writer_.reset();
    status_writer_.reset();
    request_writer_.reset();
    online_.reset();
    map_.reset();
    return Status::Ok();
  }

 private:
  bool LoadMap(std::string* error) {
    const fs::path path = ResolveFile(options_.map_file);
    const std::optional<core::Map> map = core::ReadMap(path, error);
    if (!map) return false;
    if (!core::EstimateHorizontalFrame(map->nodes, options_.metres_per_unit, &frame_, error)) return false;
    map_.emplace(LocalizerMap::FromMap(*map, frame_, {}, options_.online.wifi));
    // Camera height of every filter node in the floor frame: a 2D estimate is lifted to the height
    // of its nearest node (a floor plane through the mean camera would put cameras on a sloping
    // or pitched walk metres off in height).
    std::map<uint32_t, double> height_of_map_node;
    for (const core::Node& n : map->nodes) height_of_map_node[n.node_id] = frame_.ToFloor3(n.world_from_camera.translation).z();
    node_height_m_.assign(map_->NumNodes(), 0.0);
    for (uint32_t i = 0; i < map_->NumNodes(); ++i) {
      const auto it = height_of_map_node.find(map_->MapNodeId(i));
      if (it != height_of_map_node.end()) node_height_m_[i] = it->second;
    }
    options_.online.filter.neutral_missing_fingerprint = true;
    if (options_.map_id.empty()) options_.map_id = path.stem().string();
    return true;
  }

  bool LoadFloor(std::string* error) {
    const fs::path dir = ResolveFile(options_.floor_dir);
    const auto split = sidechannel::SplitFloor(dir, sidechannel::FloorProtocolOptions{}, error);
    if (!split) return false;
    const std::set<std::string> excluded(options_.exclude_walks.begin(), options_.exclude_walks.end());
    // An ILC floor (path_data_files/) maps with the protocol's mapping paths; a plain folder of
    // walks maps with all of them (minus exclude_walks), as the parameter documentation says.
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
      if (!sensing::ReadIlcPathFile(file, &t, error)) return false;
      walks.push_back(std::move(t));
    }
    if (walks.empty()) {
      *error = dir.string() + ": no mapping walk left";
      return false;
    }
    const sidechannel::RadioGraphOptions graph_options;
    const sidechannel::RadioGraph graph = sidechannel::BuildRadioGraph(walks, graph_options);
    if (graph.nodes.empty()) {
      *error = dir.string() + ": the mapping walks give no node (no ground-truth waypoints?)";
      return false;
    }
    options_.online.wifi = graph_options.wifi;
    options_.online.magnetic = graph_options.magnetic;
    map_.emplace(LocalizerMap::FromRadioGraph(graph));
    frame_ = core::HorizontalFrame{};  // floor metres = world
    node_height_m_.clear();
    if (options_.map_id.empty()) options_.map_id = dir.filename().string();
    LogInfo("radio graph of " + std::to_string(walks.size()) + " mapping walks: " + std::to_string(graph.nodes.size()) +
            " nodes");
    return true;
  }

  bool Mine(const char* device) const { return device_id() == device; }

  void Refused(const std::string& key, const std::string& why) {
    log_.Log(runtime::LogLevel::kWarn, key, name(), key + " refused: " + why);
  }

  void OnStep(const emloc_msg_dds__StepEvent_& m) {
    if (!Mine(m.device_id)) return;
    std::lock_guard<std::mutex> lock(mutex_);
    odometry::PdrOptions sigmas;
    sigmas.step_length_sigma_m = m.covariance[0] > 0.0 ? std::sqrt(m.covariance[0]) : sigmas.step_length_sigma_m;
    sigmas.heading_sigma_rad = m.covariance[3] > 0.0 ? std::sqrt(m.covariance[3]) : sigmas.heading_sigma_rad;
    sigmas.heading_change_sigma_rad = options_.heading_change_sigma_rad;
    const int64_t stamp = runtime::FromRosTime(m.header.stamp);
    if (!(m.length_m >= 0.0 && m.length_m < 5.0)) {
      ++ignored_;
      return Refused("step", "length " + std::to_string(m.length_m) + " m");
    }
    const odometry::MotionIncrement inc = odometry::IncrementFromStep(stamp, prev_step_ns_.value_or(stamp), m.length_m,
                                                                      m.heading_rad, prev_heading_, sigmas);
    std::string why;
    if (!online_->AddMotion(inc, &why)) return Refused("step", why);
    prev_step_ns_ = stamp;
    prev_heading_ = m.heading_rad;
    AfterInput();
  }

  void OnOdometry(const nav_msgs_msg_dds__Odometry_& m) {
    std::lock_guard<std::mutex> lock(mutex_);
    odometry::OdometryPose pose;
    pose.stamp_ns = runtime::FromRosTime(m.header.stamp);
    const auto& q = m.pose.pose.orientation;
    pose.position_m = Eigen::Vector3d(m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z);
    pose.odom_from_base = Eigen::Quaterniond(q.w, q.x, q.y, q.z);
    Eigen::Matrix<double, 6, 6> cov;
    for (int i = 0; i < 36; ++i) cov(i / 6, i % 6) = m.pose.covariance[i];
    if (!prev_odom_) {
      prev_odom_ = pose;
      prev_odom_cov_ = cov;
      return;
    }
    odometry::MotionIncrement inc;
    try {
      Eigen::Matrix3d c;
      const double d = (pose.position_m - prev_odom_->position_m).head<2>().norm();
      if (!cov.isZero() && !prev_odom_cov_.isZero()) {
        c = odometry::IncrementCovarianceFromPoseCovariances(prev_odom_cov_, cov,
                                                             odometry::YawFromQuaternion(prev_odom_->odom_from_base));
      } else {
        const double sp = options_.odom_sigma_per_m * d + 0.01, sy = options_.odom_yaw_sigma_per_m * d + 0.005;
        c = Eigen::Vector3d(sp * sp, sp * sp, sy * sy).asDiagonal();
      }
      inc = odometry::IncrementFromOdometry(*prev_odom_, pose, c);
    } catch (const std::invalid_argument& e) {
      ++ignored_;
      prev_odom_.reset();  // start again from the next message
      return Refused("odometry", e.what());
    }
    if (options_.odom_heading_offset_rad) {
      inc.heading_map_rad = odometry::WrapAngleRad(odometry::YawFromQuaternion(pose.odom_from_base) + *options_.odom_heading_offset_rad);
      inc.heading_variance_rad2 = 0.1 * 0.1;
    }
    prev_odom_ = pose;
    prev_odom_cov_ = cov;
    std::string why;
    if (!online_->AddMotion(inc, &why)) return Refused("odometry", why);
    AfterInput();
  }

  void OnWifi(const emloc_msg_dds__WifiScan_& m) {
    if (!Mine(m.device_id)) return;
    std::lock_guard<std::mutex> lock(mutex_);
    core::WifiScan scan;
    scan.stamp_ns = runtime::FromRosTime(m.header.stamp);
    for (uint32_t i = 0; i < m.readings._length; ++i) {
      const auto& r = m.readings._buffer[i];
      core::WifiObservation o;
      o.bssid = r.bssid;
      o.rssi_dbm = r.rssi_dbm;
      o.frequency_mhz = r.frequency_mhz;
      o.last_seen_ns = r.last_seen_ns;
      scan.observations.push_back(o);
    }
    std::string why;
    if (!online_->AddWifiScan(scan, &why)) return Refused("wifi_scan", why);
    AfterInput();
  }

  void OnMagnetic(const sensor_msgs_msg_dds__MagneticField_& m) {
    std::lock_guard<std::mutex> lock(mutex_);
    core::MagneticSample s;
    s.stamp_ns = runtime::FromRosTime(m.header.stamp);
    s.field_ut = Eigen::Vector3d(m.magnetic_field.x, m.magnetic_field.y, m.magnetic_field.z) * 1e6;  // T -> uT
    std::string why;
    if (!online_->AddMagnetic(s, &why)) return Refused("magnetic_field", why);
    AfterInput();
  }

  void OnImage(const sensor_msgs_msg_dds__CompressedImage_& m) {
    std::lock_guard<std::mutex> lock(mutex_);
    image_stamp_ns_ = runtime::FromRosTime(m.header.stamp);
    image_format_ = m.format ? m.format : "";
    image_bytes_.assign(m.data._buffer, m.data._buffer + m.data._length);
    image_frame_ = m.header.frame_id ? m.header.frame_id : "";
    MaybeRequest();
  }

  void OnCameraInfo(const sensor_msgs_msg_dds__CameraInfo_& m) {
    std::lock_guard<std::mutex> lock(mutex_);
    camera_info_ = m;
    // Keep the strings and sequences: the sample's buffers belong to the reader.
    info_frame_ = m.header.frame_id ? m.header.frame_id : "";
    info_model_ = m.distortion_model ? m.distortion_model : "";
    info_d_.assign(m.d._buffer, m.d._buffer + m.d._length);
    camera_info_->header.frame_id = nullptr;
    camera_info_->distortion_model = nullptr;
    camera_info_->d = {};
  }

  void OnMatchResult(const emloc_msg_dds__MatchResult_& m) {
    if (!Mine(m.device_id)) return;
    std::lock_guard<std::mutex> lock(mutex_);
    if (!outstanding_ || m.request_id != outstanding_->id) {
      ++ignored_;
      return Refused("match_result", "request " + std::to_string(m.request_id) + " is not outstanding");
    }
    const Outstanding request = *outstanding_;
    outstanding_.reset();
    if (!m.success) return;
    const auto& pw = m.world_from_camera.pose;
    core::Rigid3d world_from_camera(Eigen::Quaterniond(pw.orientation.w, pw.orientation.x, pw.orientation.y, pw.orientation.z),
                                    Eigen::Vector3d(pw.position.x, pw.position.y, pw.position.z));
    // ROS order (x, y, z, rx, ry, rz) -> the matcher's (rotation, centre).
    core::Matrix6d ros, cov;
    for (int i = 0; i < 36; ++i) ros(i / 6, i % 6) = m.world_from_camera.covariance[i];
    cov << ros.block<3, 3>(3, 3), ros.block<3, 3>(3, 0), ros.block<3, 3>(0, 3), ros.block<3, 3>(0, 0);
    // The fix attaches to the candidate node nearest to it that holds particles.
    const Eigen::Vector2d at = frame_.CameraPosition(world_from_camera);
    std::vector<std::pair<double, uint32_t>> candidates;
    for (uint32_t id : request.nodes) {
      if (const auto node = map_->NodeOfMapId(id)) candidates.emplace_back((map_->Position(*node) - at).norm(), *node);
    }
    candidates.emplace_back(0.0, map_->NearestNode(at));
    std::sort(candidates.begin(), candidates.end());
    std::string why = "no candidate node";
    for (const auto& [distance, node] : candidates) {
      PlanarFix fix;
      if (!FixInNodeFrame(frame_, map_->Position(node), world_from_camera, cov, &fix, &why)) break;
      if (online_->AddFix(request.image_stamp_ns, node, fix, &why)) {
        ++successes_;
        PublishPose(request.image_stamp_ns, &world_from_camera, &ros);
        PublishStatus();
        return;
      }
    }
    Refused("match_result", why);
  }

  // After any input: publish when the filter moved, then maybe ask the matcher.
  void AfterInput() {
    if (online_->applied_stamp_ns() != published_stamp_ns_ && online_->started()) {
      published_stamp_ns_ = online_->applied_stamp_ns();
      PublishPose(online_->applied_stamp_ns(), nullptr, nullptr);
      PublishBelief();
    }
    MaybeRequest();
  }

  void MaybeRequest() {
    if (!options_.camera || !camera_info_ || image_bytes_.empty() || image_stamp_ns_ <= requested_image_ns_) return;
    const auto now = std::chrono::steady_clock::now();
    if (outstanding_ && now - outstanding_->sent < std::chrono::duration<double>(options_.match_timeout_s)) return;
    const std::vector<NodeBelief> proposal = online_->Propose(static_cast<size_t>(options_.propose_k));
    if (proposal.empty()) return;
    Outstanding r;
    r.id = ++next_request_id_;
    r.sent = now;
    r.image_stamp_ns = image_stamp_ns_;
    for (const auto& b : proposal) r.nodes.push_back(map_->MapNodeId(b.node));
    emloc_msg_dds__MatchRequest_ msg{};
    runtime::CopyBounded(device_id(), msg.device_id);
    msg.request_id = r.id;
    std::string frame = image_frame_;
    msg.header.stamp = runtime::ToRosTime(image_stamp_ns_);
    msg.header.frame_id = frame.data();
    runtime::CopyBounded(options_.map_id, msg.map_id);
    msg.node_ids._buffer = r.nodes.data();
    msg.node_ids._length = msg.node_ids._maximum = static_cast<uint32_t>(r.nodes.size());
    msg.image.header = msg.header;
    msg.image.format = image_format_.data();
    msg.image.data._buffer = image_bytes_.data();
    msg.image.data._length = msg.image.data._maximum = static_cast<uint32_t>(image_bytes_.size());
    msg.camera_info = *camera_info_;
    msg.camera_info.header.frame_id = info_frame_.data();
    msg.camera_info.distortion_model = info_model_.data();
    msg.camera_info.d._buffer = info_d_.data();
    msg.camera_info.d._length = msg.camera_info.d._maximum = static_cast<uint32_t>(info_d_.size());
    msg.min_inliers = static_cast<uint32_t>(options_.min_inliers);
    if (request_writer_->Write(msg)) {
      ++attempts_;
      requested_image_ns_ = image_stamp_ns_;
      outstanding_ = std::move(r);
    }
  }

  int64_t Now() const { return std::max(online_->applied_stamp_ns(), prev_step_ns_.value_or(0)); }

  // The 2D estimate lifted into the map's world frame, or (fix) the matched 6-DoF pose.
  void PublishPose(int64_t stamp_ns, const core::Rigid3d* fix, const core::Matrix6d* fix_cov_ros) {
    geometry_msgs_msg_dds__PoseWithCovarianceStamped_ msg{};
    std::string frame = "map";
    msg.header.frame_id = frame.data();
    const LocalizerEstimate e = online_->Estimate(1);
    msg.header.stamp = runtime::ToRosTime(stamp_ns);
    Eigen::Vector3d position;
    Eigen::Quaterniond rotation;
    core::Matrix6d cov = core::Matrix6d::Zero();
    if (fix) {
      position = fix->translation;
      rotation = fix->rotation;
      cov = *fix_cov_ros;
    } else {
      const Eigen::Matrix3d world_from_floor = frame_.floor_from_world_rotation.transpose();
      const double height_m = node_height_m_.empty() ? 0.0 : node_height_m_[map_->NearestNode(e.position_m)];
      position = frame_.ToWorld(Eigen::Vector3d(e.position_m.x(), e.position_m.y(), height_m));
      rotation = Eigen::Quaterniond(world_from_floor * Eigen::AngleAxisd(e.yaw_rad, Eigen::Vector3d::UnitZ()).toRotationMatrix());
      const double s2 = 1.0 / (frame_.metres_per_unit * frame_.metres_per_unit);
      Eigen::Matrix3d pos_floor = Eigen::Matrix3d::Zero();
      // The mixture's spread plus the side channels' error floor (OnlineLocalizer::PositionCovariance).
      pos_floor.topLeftCorner<2, 2>() = online_->PositionCovariance(e, stamp_ns).topLeftCorner<2, 2>() * s2;
      pos_floor(2, 2) = kUnknownVariance;
      cov.topLeftCorner<3, 3>() = world_from_floor * pos_floor * world_from_floor.transpose();
      Eigen::Matrix3d rot_floor = Eigen::Vector3d(kUnknownVariance, kUnknownVariance, e.covariance(2, 2)).asDiagonal();
      cov.bottomRightCorner<3, 3>() = world_from_floor * rot_floor * world_from_floor.transpose();
      cov = 0.5 * (cov + cov.transpose());
    }
    rotation.normalize();
    msg.pose.pose.position = {position.x(), position.y(), position.z()};
    msg.pose.pose.orientation = {rotation.x(), rotation.y(), rotation.z(), rotation.w()};
    for (int i = 0; i < 36; ++i) msg.pose.covariance[i] = cov(i / 6, i % 6);
    if (pose_writer_->WriteChecked(msg)) ++poses_;
  }

  void PublishBelief() {
    const LocalizerEstimate e = online_->Estimate(static_cast<size_t>(options_.propose_k));
    std::vector<emloc_msg_dds__NodeProbability_> nodes;
    double sum = 0.0;
    for (const auto& b : e.top_nodes) {
      const double p = std::clamp(b.probability, 0.0, 1.0);
      if (sum + p > 1.0) break;  // neighbourhood masses can overlap; the topic promises a sum <= 1
      sum += p;
      nodes.push_back({map_->MapNodeId(b.node), static_cast<float>(p)});
    }
    emloc_msg_dds__NodeBelief_ msg{};
    runtime::CopyBounded(device_id(), msg.device_id);
    std::string frame = "map";
    msg.header.stamp = runtime::ToRosTime(online_->applied_stamp_ns());
    msg.header.frame_id = frame.data();
    runtime::CopyBounded(options_.map_id, msg.map_id);
    msg.n_eff = static_cast<float>(e.n_eff);
    msg.policy_n_eff = static_cast<float>(online_->filter().update_n_eff());
    msg.particle_count = static_cast<uint32_t>(online_->filter().particles().size());
    msg.nodes._buffer = nodes.data();
    msg.nodes._length = msg.nodes._maximum = static_cast<uint32_t>(nodes.size());
    belief_writer_->WriteChecked(msg);
  }

  void PublishStatus() {
    if (!online_) return;
    const int64_t now = Now();
    const DeviceStatus status = online_->Status(now);
    emloc_msg_dds__LocalizationStatus_ msg{};
    runtime::CopyBounded(device_id(), msg.device_id);
    std::string frame = "map";
    msg.header.stamp = runtime::ToRosTime(std::max<int64_t>(now, 0));
    msg.header.frame_id = frame.data();
    msg.status = static_cast<uint8_t>(status);
    msg.n_eff = online_->started() ? static_cast<float>(online_->filter().NEff()) : 0.0f;
    msg.policy_n_eff = online_->started() ? static_cast<float>(online_->filter().update_n_eff()) : 0.0f;
    msg.match_attempts = static_cast<uint32_t>(attempts_);
    msg.match_successes = static_cast<uint32_t>(successes_);
    msg.last_fix_stamp = runtime::ToRosTime(online_->last_fix_ns().value_or(0));
    std::string text = std::string(DeviceStatusName(status)) + "; filter " +
                       (online_->started() ? StatusName(online_->Estimate(1).status) : "not started");
    runtime::CopyBounded(text, msg.message);
    status_writer_->WriteChecked(msg);
  }

  struct Outstanding {
    uint64_t id = 0;
    std::chrono::steady_clock::time_point sent;
    int64_t image_stamp_ns = 0;
    std::vector<uint32_t> nodes;
  };

  LocalizerComponentOptions options_;
  std::optional<LocalizerMap> map_;
  core::HorizontalFrame frame_;
  std::vector<double> node_height_m_;  // per filter node, floor frame (map mode); empty for floor:
  std::mutex mutex_;  // every callback and the status timer
  std::optional<OnlineLocalizer> online_;
  std::optional<int64_t> prev_step_ns_;
  std::optional<double> prev_heading_;
  std::optional<odometry::OdometryPose> prev_odom_;
  Eigen::Matrix<double, 6, 6> prev_odom_cov_ = Eigen::Matrix<double, 6, 6>::Zero();
  int64_t published_stamp_ns_ = -1;
  // Camera and matching.
  std::vector<uint8_t> image_bytes_;
  std::string image_format_, image_frame_;
  int64_t image_stamp_ns_ = 0, requested_image_ns_ = 0;
  std::optional<sensor_msgs_msg_dds__CameraInfo_> camera_info_;
  std::string info_frame_, info_model_;
  std::vector<double> info_d_;
  std::optional<Outstanding> outstanding_;
  uint64_t next_request_id_ = 0;
  size_t attempts_ = 0, successes_ = 0, poses_ = 0, ignored_ = 0;
  runtime::RateLimitedLog log_;
  std::optional<runtime::Writer<geometry_msgs_msg_dds__PoseWithCovarianceStamped_>> pose_writer_;
  std::optional<runtime::Writer<emloc_msg_dds__NodeBelief_>> belief_writer_;
  std::optional<runtime::Writer<emloc_msg_dds__LocalizationStatus_>> status_writer_;
  std::optional<runtime::Writer<emloc_msg_dds__MatchRequest_>> request_writer_;
  std::optional<runtime::Reader<emloc_msg_dds__StepEvent_>> step_reader_;
  std::optional<runtime::Reader<nav_msgs_msg_dds__Odometry_>> odom_reader_;
  std::optional<runtime::Reader<emloc_msg_dds__WifiScan_>> wifi_reader_;
  std::optional<runtime::Reader<sensor_msgs_msg_dds__MagneticField_>> mag_reader_;
  std::optional<runtime::Reader<emloc_msg_dds__MatchResult_>> result_reader_;
  std::optional<runtime::Reader<sensor_msgs_msg_dds__CompressedImage_>> image_reader_;
  std::optional<runtime::Reader<sensor_msgs_msg_dds__CameraInfo_>> info_reader_;
};

}  // namespace
}  // namespace emloc::localizer

EMLOC_REGISTER_COMPONENT(emloc::localizer::LocalizerComponent, "localizer")
