// localizer: the EM-LOC localiser of one device (`device_id`) over DDS. A thin adapter over
// emloc::localizer::DeviceLocalizer (device_localizer.h: map loading, the online loop, match
// requests, fix attachment, the 6-DoF pose), the same class the replay driver runs offline.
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
// Parameters (one of map / floor / map_source: server):
//   map_source ("file")    file: the map or floor below; server: the map a map_server serves
//                          (MapInfo, then the byte ranges LoadDeviceMap reads, over DDS:
//                          server::RemoteMapFile), of map_id (empty: the first one announced),
//                          waiting up to map_wait_s (30) for the server; no map file on the device
//   map, metres_per_unit   a camera map with node fingerprints; nodes = camera centres in its
//                          horizontal floor frame (core::HorizontalFrame); poses are published in
//                          the map's world frame (map units). Or a radio map (emloc_map radio: the
//                          floor below written as a file; metres_per_unit 1, camera: false)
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
//   match_input ("image")  image: the request carries the compressed image; features: the device
//                          decodes it and extracts the features itself (matcher::ExtractFeatures,
//                          the pose matcher's extractor and defaults) and sends those instead, so
//                          the matcher only matches and solves. The extraction runs on the
//                          component's extraction thread once a request is planned (about 50 ms
//                          at 960 x 540), so the inputs keep flowing in their order meanwhile
//   max_features (4096)    match_input: features: at most this many (the pose_matcher refuses
//                          more than its own max_features)
//   features_cache         match_input: features: a file of features extracted ahead of the run
//                          (`emloc_map features`, matcher/feature_cache.h); an image whose bytes
//                          it holds is sent with those features, any other image is extracted.
//                          Its extractor options replace max_features. For load tests, where the
//                          devices share the server's machine
//   heading_change_sigma_rad (0.1)  step increments (StepEvent carries length and heading sigmas)
//   odom_sigma_per_m (0.05), odom_yaw_sigma_per_m (0.02)  odometry increment noise when the
//                          Odometry messages carry no covariance
//   odom_heading_offset_deg  when set: map heading = odometry yaw + this (an odom frame aligned
//                          with the map, e.g. a compass-backed robot); otherwise the yaw is unknown
//   topic_prefix ("emloc"), status_period_ms (1000)
//   clock ("wall")         wall: match_timeout_s on the steady wall clock (live); sensor: on the
//                          inputs' stamps, so a run is reproducible by the replay driver
//   match_latency_s (-1)   with clock: sensor, >= 0: a matcher's answer is held until the first
//                          input stamped later than its request + this, as the replay driver
//                          applies a fixed latency (components/replay); -1: applied on arrival.
//                          An answer that arrives after that point is applied at once and counted
//                          as late (the deactivate log says how many)
//
// Every input runs on its reader's own thread (Dispatch::kOwnThread) under one mutex; pose and
// node belief are published after each input that moved the filter, the status on a timer too.
// Refused inputs (OnlineLocalizer::Add* false, unknown match results, odometry that does not
// compose) are counted and logged rate-limited.

#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>

#include "emloc/core/hash.h"
#include "emloc/localizer/device_localizer.h"
#include "emloc/matcher/feature_cache.h"
#include "emloc/matcher/features.h"
#include "emloc/matcher/image_input.h"
#include "emloc/runtime/component.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/registry.h"
#include "emloc/runtime/stamp.h"
#include "emloc/server/map_client.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/runtime/topic_types.h"
#include "emloc/sensing/sensor_messages.h"
#include "emloc.h"
#include "geometry_msgs.h"
#include "nav_msgs.h"
#include "sensor_msgs.h"

namespace emloc::localizer {
namespace {

namespace fs = std::filesystem;
using runtime::Status;

struct LocalizerComponentOptions {
  std::string map_file, floor_dir, map_id, prefix = runtime::kDefaultTopicPrefix;
  bool map_from_server = false;    // map_source: server
  double map_wait_s = 30.0;
  std::vector<std::string> exclude_walks;
  double metres_per_unit = 1.0;
  DeviceLocalizerOptions device;
  bool camera = false;
  bool send_features = false;      // match_input: features
  matcher::FeatureExtractorOptions extractor;
  std::string features_cache;      // file; empty: extract every image
  int64_t status_period_ms = 1000;
  bool sensor_clock = false;       // clock: sensor
  double match_latency_s = -1.0;   // < 0: answers applied on arrival

  bool Check(std::string* error) const {
    if (map_from_server) {
      if (!map_file.empty() || !floor_dir.empty()) return Fail(error, "map_source: server takes no map or floor");
      if (!(map_wait_s > 0.0 && map_wait_s <= 3600.0)) return Fail(error, "map_wait_s must be in (0, 3600]");
    } else if (map_file.empty() == floor_dir.empty()) {
      return Fail(error, "give exactly one of map and floor (or map_source: server)");
    }
    if (match_latency_s >= 0.0 && !sensor_clock) return Fail(error, "match_latency_s needs clock: sensor");
    if (!std::isfinite(match_latency_s)) return Fail(error, "match_latency_s must be finite");
    if (!(metres_per_unit > 0.0 && std::isfinite(metres_per_unit))) return Fail(error, "metres_per_unit must be positive");
    if (status_period_ms < 10) return Fail(error, "status_period_ms must be >= 10");
    if (send_features && !camera) return Fail(error, "match_input: features needs camera: true");
    if (!features_cache.empty() && !send_features) return Fail(error, "features_cache needs match_input: features");
    if (extractor.max_num_features > static_cast<int>(emloc_msg_dds__kMaxQueryFeatures)) {
      return Fail(error, "max_features must be <= " + std::to_string(emloc_msg_dds__kMaxQueryFeatures));
    }
    if (!extractor.Check(error)) return false;
    return device.Check(error);
  }
  static bool Fail(std::string* error, const std::string& what) {
    *error = what;
    return false;
  }
};

int64_t SteadyNowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

class LocalizerComponent : public runtime::Component {
 public:
  using Component::Component;
  ~LocalizerComponent() override {
    map_follower_.reset();  // its thread uses the members below
    StopExtraction();
  }

 protected:
  Status OnConfigure() override {
    auto& p = parameters();
    auto& o = options_;
    auto& d = o.device;
    auto& f = d.online.filter;
    int64_t seed = f.seed;
    double offset_deg = 0.0;
    std::string map_source = "file";
    p.Get("map_source", &map_source);
    p.Get("map_wait_s", &o.map_wait_s);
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
    p.Get("use_magnetic", &d.online.use_magnetic);
    p.Get("propose_k", &d.propose_k);
    p.Get("min_inliers", &d.min_inliers);
    p.Get("match_timeout_s", &d.match_timeout_s);
    p.Get("fix_valid_s", &d.online.fix_valid_s);
    p.Get("coarse_sigma_floor_m", &d.online.coarse_sigma_floor_m);
    p.Get("camera", &o.camera);
    p.Get("heading_change_sigma_rad", &d.heading_change_sigma_rad);
    p.Get("odom_sigma_per_m", &d.odom_sigma_per_m);
    p.Get("odom_yaw_sigma_per_m", &d.odom_yaw_sigma_per_m);
    if (p.Get("odom_heading_offset_deg", &offset_deg)) d.odom_heading_offset_rad = offset_deg * M_PI / 180.0;
    p.Get("status_period_ms", &o.status_period_ms);
    std::string clock = "wall";
    p.Get("clock", &clock);
    p.Get("match_latency_s", &o.match_latency_s);
    std::string match_input = "image";
    p.Get("match_input", &match_input);
    p.Get("max_features", &o.extractor.max_num_features);
    p.Get("features_cache", &o.features_cache);
    if (!p.status().ok()) return p.status();
    if (match_input != "image" && match_input != "features") {
      return Status::Error(p.file() + ": component '" + name() + "': match_input must be image or features, got '" +
                           match_input + "'");
    }
    o.send_features = match_input == "features";
    if (map_source != "file" && map_source != "server") {
      return Status::Error(p.file() + ": component '" + name() + "': map_source must be file or server, got '" +
                           map_source + "'");
    }
    o.map_from_server = map_source == "server";
    if (clock != "wall" && clock != "sensor") {
      return Status::Error(p.file() + ": component '" + name() + "': clock must be wall or sensor, got '" + clock + "'");
    }
    o.sensor_clock = clock == "sensor";
    if (device_id().empty()) return Status::Error("localizer '" + name() + "' needs a device_id");
    std::string error;
    const std::string where = p.file() + ": component '" + name() + "': ";
    if (!o.Check(&error)) return Status::Error(where + error);
    if (!o.map_from_server) {
      std::optional<DeviceMap> map = o.map_file.empty()
                                         ? LoadRadioFloor(ResolveFile(o.floor_dir), o.exclude_walks, &error)
                                         : LoadDeviceMap(ResolveFile(o.map_file), o.metres_per_unit, d.online.wifi, &error);
      if (!map) return Status::Error(where + error);
      WarnIfNoCameraPoses(*map);
      if (!o.map_id.empty()) map->map_id = o.map_id;
      map_ = std::make_unique<DeviceMap>(std::move(*map));
    }
    if (!o.features_cache.empty()) {
      feature_cache_ = matcher::FeatureCache::Read(ResolveFile(o.features_cache), &error);
      if (!feature_cache_) return Status::Error(where + "features_cache: " + error);
      o.extractor = feature_cache_->options();
      LogInfo("features_cache: features of " + std::to_string(feature_cache_->size()) + " images (at most " +
              std::to_string(o.extractor.max_num_features) + " each)");
    }
    auto& participant = this->participant();
    const std::string& dev = device_id();
    const std::string& prefix = o.prefix;
    const auto state = runtime::QosProfile::State(runtime::kStateDepth);
    pose_writer_.emplace(participant, runtime::RosTopicName(runtime::PoseTopic(prefix, dev)), state);
    belief_writer_.emplace(participant, runtime::RosTopicName(runtime::NodeBeliefTopic(prefix)), state);
    status_writer_.emplace(participant, runtime::RosTopicName(runtime::StatusTopic(prefix)), state);
    if (o.map_from_server) {
      // The map is read when the component is active (the map_server may come later, and in one
      // launch it announces its map only once it is active itself); inputs are read from then on.
      server::RemoteMapOptions remote;
      remote.topic_prefix = o.prefix;
      remote.device_id = device_id();
      remote.map_id = o.map_id;
      remote.info_timeout = std::chrono::milliseconds(static_cast<int64_t>(o.map_wait_s * 1000.0));
      std::string bad;
      if (!remote.Check(&bad)) return Status::Error(where + bad);
      remote_options_ = remote;
      LogInfo("map: from the map_server (" + (o.map_id.empty() ? std::string("the first map announced") : "map '" + o.map_id + "'") +
              "), read once active");
      return Status::Ok();
    }
    Start();
    return Status::Ok();
  }

  // With the map in map_: the device's localiser and its input readers. Under mutex_ when the
  // readers may already deliver (map_source: server).
  void Start() {
    auto& o = options_;
    auto& f = o.device.online.filter;
    device_ = std::make_unique<DeviceLocalizer>(*map_, o.device);
    LogInfo(map_->description);
    auto& participant = this->participant();
    const std::string& dev = device_id();
    const std::string& prefix = o.prefix;
    const auto state = runtime::QosProfile::State(runtime::kStateDepth);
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
    if (o.send_features && !extract_thread_.joinable()) extract_thread_ = std::thread([this] { ExtractLoop(); });
    LogInfo("map '" + map_->map_id + "': " + std::to_string(map_->graph.NumNodes()) + " nodes, " +
            std::to_string(f.num_particles) + " particles" +
            (o.camera ? (o.send_features ? ", camera on (sends features)" : ", camera on") : ", no camera"));
  }

  // camera: true on a radio map: its requests name radio nodes, which no pose matcher's camera map
  // holds (allowed: e.g. a drill of the camera stream without a matcher).
  void WarnIfNoCameraPoses(const DeviceMap& map) {
    if (!options_.camera || map.kind != core::MapKind::kRadio) return;
    LogWarn(map.description + ": a radio map, no camera poses: camera: true sends match requests for its nodes, "
            "which a pose matcher's camera map does not hold");
  }

  // map_source: server: `info`'s version of the served map, read over DDS through `file` as
  // LoadDeviceMap reads a file; nullptr with *error.
  std::unique_ptr<DeviceMap> ReadServedMap(server::RemoteMapFile& file, const server::RemoteMapInfo& info,
                                           std::string* error) {
    const auto start = std::chrono::steady_clock::now();
    const server::RemoteMapStats before = file.stats();
    const std::string name = "map '" + info.map_id + "' of the map_server";
    std::optional<DeviceMap> map =
        LoadDeviceMap(file.Open(info), name, info.map_id, options_.metres_per_unit, options_.device.online.wifi, error);
    if (!map) return nullptr;
    WarnIfNoCameraPoses(*map);
    if (!options_.map_id.empty()) map->map_id = options_.map_id;
    const server::RemoteMapStats stats = file.stats();
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    LogInfo("map '" + info.map_id + "' version " + core::HexId(info.version) + " from the map_server: " +
            std::to_string(stats.bytes_received - before.bytes_received) + " of its " + std::to_string(info.bytes) +
            " bytes in " + std::to_string(stats.requests - before.requests) + " request(s) (" +
            std::to_string(stats.retries - before.retries) + " resent), read in " +
            std::to_string(static_cast<int64_t>(ms)) + " ms");
    return std::make_unique<DeviceMap>(std::move(*map));
  }

  // map_source: server, on the MapFollower's thread while active: the first version read becomes
  // the map the device starts on; a later one is read beside the current map and the device's
  // estimate carried over to it (SwitchMap).
  bool TakeServedMap(server::RemoteMapFile& file, const server::RemoteMapInfo& info, std::string* error) {
    std::unique_ptr<DeviceMap> map = ReadServedMap(file, info, error);
    if (!map) return false;
    std::unique_lock<std::mutex> lock(mutex_);
    if (!device_) {
      map_ = std::move(map);
      map_version_ = info.version;
      Start();
      return true;
    }
    lock.unlock();
    SwitchMap(std::move(map), info.version);
    return true;
  }

  // A new version of the served map: a DeviceLocalizer on it takes over the current one's
  // estimate (DeviceLocalizer::CarryFrom: particles by map node id, the device clock, the last
  // fix), then replaces it; the readers stay.
  void SwitchMap(std::unique_ptr<DeviceMap> map, uint64_t version) {
    std::lock_guard<std::mutex> lock(mutex_);
    auto next = std::make_unique<DeviceLocalizer>(*map, options_.device);
    const size_t particles = device_->online().filter().particles().size();
    const size_t moved = next->CarryFrom(*device_);
    const uint64_t was = map_version_;
    device_ = std::move(next);  // the old localiser goes before its map
    map_ = std::move(map);
    map_version_ = version;
    ++map_switches_;
    LogInfo("switched to map version " + core::HexId(version) + " (was " + core::HexId(was) + "): " +
            std::to_string(map_->graph.NumNodes()) + " nodes; " + std::to_string(particles - moved) + " of " +
            std::to_string(particles) + " particles kept their node, " + std::to_string(moved) +
            " moved to the nearest node of the new version");
    PublishStatus();
  }

  Status OnActivate() override {
    StartTimer(std::chrono::milliseconds(options_.status_period_ms), [this] {
      std::lock_guard<std::mutex> lock(mutex_);
      PublishStatus();
    });
    if (remote_options_ && !device_) {
      server::MapFollower::Callbacks callbacks;
      callbacks.read = [this](server::RemoteMapFile& file, const server::RemoteMapInfo& info, std::string* error) {
        return TakeServedMap(file, info, error);
      };
      callbacks.info = [this](const std::string& line) { LogInfo(line); };
      callbacks.warn = [this](const std::string& line) { LogWarn(line); };
      map_follower_.emplace(participant(), *remote_options_, "map from the map_server", std::move(callbacks));
    }
    return Status::Ok();
  }

  Status OnDeactivate() override {
    map_follower_.reset();  // ends a wait for the server or a transfer in progress
    std::lock_guard<std::mutex> lock(mutex_);
    if (!device_) {
      LogInfo("stopped before the map arrived from the map_server");
      return Status::Ok();
    }
    const OnlineStats& s = device_->online().stats();
    const DeviceStats& d = device_->stats();
    LogInfo("steps/odometry " + std::to_string(s.motions) + ", scans " + std::to_string(s.scans) + ", observations " +
            std::to_string(s.observations) + ", refused " + std::to_string(s.rejected + d.refused) + ", match requests " +
            std::to_string(d.requests) + ", successes " + std::to_string(d.successes) + ", poses " + std::to_string(poses_) +
            (options_.match_latency_s >= 0.0 ? ", late answers " + std::to_string(late_answers_) : "") +
            (options_.send_features ? ", features extracted on the device " + std::to_string(feature_extractions_.load()) +
                                          ", replayed from features_cache " + std::to_string(features_replayed_.load())
                                    : "") +
            (remote_options_ ? ", map version switches " + std::to_string(map_switches_) : ""));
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
    StopExtraction();  // after the readers: none plans a request any more
    pose_writer_.reset();
    belief_writer_.reset();
    status_writer_.reset();
    request_writer_.reset();
    device_.reset();
    map_.reset();
    return Status::Ok();
  }

 private:
  bool Mine(const char* device) const { return device_id() == device; }

  void Refused(const std::string& key, const std::string& why) {
    log_.Log(runtime::LogLevel::kWarn, key, name(), key + " refused: " + why);
  }

  void OnStep(const emloc_msg_dds__StepEvent_& m) {
    if (!Mine(m.device_id)) return;
    std::lock_guard<std::mutex> lock(mutex_);
    StepInput step;
    step.stamp_ns = runtime::FromRosTime(m.header.stamp);
    BeforeInput(step.stamp_ns);
    step.length_m = m.length_m;
    step.heading_rad = m.heading_rad;
    step.length_variance = m.covariance[0];
    step.heading_variance = m.covariance[3];
    std::string why;
    if (!device_->AddStep(step, &why)) return Refused("step", why);
    AfterInput(step.stamp_ns);
  }

  void OnOdometry(const nav_msgs_msg_dds__Odometry_& m) {
    std::lock_guard<std::mutex> lock(mutex_);
    OdometryInput odometry;
    odometry.pose.stamp_ns = runtime::FromRosTime(m.header.stamp);
    BeforeInput(odometry.pose.stamp_ns);
    const auto& q = m.pose.pose.orientation;
    odometry.pose.position_m = Eigen::Vector3d(m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z);
    odometry.pose.odom_from_base = Eigen::Quaterniond(q.w, q.x, q.y, q.z);
    for (int i = 0; i < 36; ++i) odometry.covariance(i / 6, i % 6) = m.pose.covariance[i];
    std::string why;
    if (!device_->AddOdometry(odometry, &why)) return Refused("odometry", why);
    AfterInput(odometry.pose.stamp_ns);
  }

  void OnWifi(const emloc_msg_dds__WifiScan_& m) {
    if (!Mine(m.device_id)) return;
    std::lock_guard<std::mutex> lock(mutex_);
    const core::WifiScan scan = sensing::WifiScanFrom(m);
    BeforeInput(scan.stamp_ns);
    std::string why;
    if (!device_->AddWifiScan(scan, &why)) return Refused("wifi_scan", why);
    AfterInput(scan.stamp_ns);
  }

  void OnMagnetic(const sensor_msgs_msg_dds__MagneticField_& m) {
    std::lock_guard<std::mutex> lock(mutex_);
    const core::MagneticSample s = sensing::MagneticSampleFrom(m);
    BeforeInput(s.stamp_ns);
    std::string why;
    if (!device_->AddMagnetic(s, &why)) return Refused("magnetic_field", why);
    AfterInput(s.stamp_ns);
  }

  void OnImage(const sensor_msgs_msg_dds__CompressedImage_& m) {
    std::lock_guard<std::mutex> lock(mutex_);
    image_stamp_ns_ = runtime::FromRosTime(m.header.stamp);
    BeforeInput(image_stamp_ns_);
    image_format_ = m.format ? m.format : "";
    image_bytes_ = std::make_shared<const std::vector<uint8_t>>(m.data._buffer, m.data._buffer + m.data._length);
    image_frame_ = m.header.frame_id ? m.header.frame_id : "";
    MaybeRequest(image_stamp_ns_);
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

  struct Answer {
    uint64_t request_id = 0;
    bool success = false;
    core::Rigid3d world_from_camera;
    core::Matrix6d covariance = core::Matrix6d::Zero();  // estimator order
    int64_t due_ns = 0;                                   // held answers: applied after this stamp
  };

  void OnMatchResult(const emloc_msg_dds__MatchResult_& m) {
    if (!Mine(m.device_id)) return;
    std::lock_guard<std::mutex> lock(mutex_);
    const auto& pw = m.world_from_camera.pose;
    Answer a;
    a.request_id = m.request_id;
    a.success = m.success;
    a.world_from_camera = core::Rigid3d(
        Eigen::Quaterniond(pw.orientation.w, pw.orientation.x, pw.orientation.y, pw.orientation.z),
        Eigen::Vector3d(pw.position.x, pw.position.y, pw.position.z));
    core::Matrix6d ros;
    for (int i = 0; i < 36; ++i) ros(i / 6, i % 6) = m.world_from_camera.covariance[i];
    a.covariance = core::CovarianceFromRosOrder(ros);
    const auto sent = sent_ns_.find(m.request_id);
    if (options_.match_latency_s < 0.0 || sent == sent_ns_.end()) return ApplyAnswer(a);
    a.due_ns = sent->second + static_cast<int64_t>(std::llround(options_.match_latency_s * 1e9));
    sent_ns_.erase(sent);
    if (newest_input_ns_ > a.due_ns) {
      // Inputs past its due time were applied already: the fixed latency was not kept.
      ++late_answers_;
      return ApplyAnswer(a);
    }
    held_.push_back(a);
  }

  // Held answers due before an input stamped `stamp_ns` are applied first, as the replay driver
  // applies an answer at its arrival before later inputs.
  void BeforeInput(int64_t stamp_ns) {
    while (!held_.empty() && held_.front().due_ns < stamp_ns) {
      const Answer a = held_.front();
      held_.pop_front();
      ApplyAnswer(a);
    }
    newest_input_ns_ = std::max(newest_input_ns_, stamp_ns);
  }

  void ApplyAnswer(const Answer& a) {
    std::string why;
    switch (device_->AddMatchResult(a.request_id, a.success, a.world_from_camera, a.covariance, &why)) {
      case DeviceLocalizer::MatchOutcome::kApplied:
        PublishPose(*device_->last_fix_pose());
        PublishStatus();
        return;
      case DeviceLocalizer::MatchOutcome::kNoPose:
        return;
      case DeviceLocalizer::MatchOutcome::kRefused:
        return Refused("match_result", why);
    }
  }

  // After any input: publish when the filter moved, then maybe ask the matcher.
  void AfterInput(int64_t stamp_ns) {
    if (device_->TakeNewEstimate()) {
      PublishPose(device_->Pose());
      PublishBelief();
    }
    MaybeRequest(stamp_ns);
  }

  // A planned request and everything its message carries, copied: with match_input: features
  // the extraction thread builds the message after the lock is released.
  struct RequestJob {
    MatchRequestPlan plan;
    std::shared_ptr<const std::vector<uint8_t>> image;
    std::string image_format, image_frame, map_id, info_frame, info_model;
    std::vector<double> info_d;
    sensor_msgs_msg_dds__CameraInfo_ camera_info{};  // its strings and sequence: the fields above
  };

  // The features a request carries instead of the image (match_input: features).
  struct RequestFeatures {
    uint32_t width = 0, height = 0;
    std::vector<float> keypoints;      // x0, y0, x1, y1, ...
    std::vector<uint8_t> descriptors;  // 128 per keypoint
  };

  // `input_stamp_ns`: the stamp of the input being handled (the clock: sensor).
  void MaybeRequest(int64_t input_stamp_ns) {
    if (!options_.camera || !camera_info_ || !image_bytes_ || image_bytes_->empty()) return;
    const int64_t now_ns = options_.sensor_clock ? input_stamp_ns : SteadyNowNs();
    std::optional<MatchRequestPlan> plan = device_->PlanMatch(image_stamp_ns_, now_ns);
    if (!plan) return;
    if (options_.match_latency_s >= 0.0) sent_ns_[plan->request_id] = now_ns;
    RequestJob job{*plan, image_bytes_, image_format_, image_frame_, map_->map_id, info_frame_, info_model_, info_d_, *camera_info_};
    if (options_.send_features) {
      // Extracted and sent on the extraction thread: the readers go on meanwhile, so the inputs
      // reach the filter in the order they arrive, as in a run that sends the image.
      std::lock_guard<std::mutex> lock(extract_mutex_);
      extract_queue_.push_back(std::move(job));
      extract_cv_.notify_one();
      return;
    }
    if (!WriteRequest(job, nullptr)) ForgetRequest(plan->request_id);
  }

  // A request that was not sent: the device plans the next image.
  void ForgetRequest(uint64_t request_id) {
    device_->CancelMatch(request_id);
    sent_ns_.erase(request_id);
  }

  // The request's message, with the image or with `features`; false when the write failed.
  bool WriteRequest(const RequestJob& job, const RequestFeatures* features) {
    emloc_msg_dds__MatchRequest_ msg{};
    runtime::CopyBounded(device_id(), msg.device_id);
    msg.request_id = job.plan.request_id;
    std::string frame = job.image_frame;
    msg.header.stamp = runtime::ToRosTime(job.plan.image_stamp_ns);
    msg.header.frame_id = frame.data();
    runtime::CopyBounded(job.map_id, msg.map_id);
    runtime::BorrowSequence(job.plan.map_node_ids, &msg.node_ids);
    msg.image.header = msg.header;
    std::string format = job.image_format;
    msg.image.format = format.data();
    if (features != nullptr) {
      msg.features.image_width = features->width;
      msg.features.image_height = features->height;
      runtime::BorrowSequence(features->keypoints, &msg.features.keypoints);
      runtime::BorrowSequence(features->descriptors, &msg.features.descriptors);
    } else {
      runtime::BorrowSequence(*job.image, &msg.image.data);
    }
    std::string info_frame = job.info_frame, info_model = job.info_model;
    msg.camera_info = job.camera_info;
    msg.camera_info.header.frame_id = info_frame.data();
    msg.camera_info.distortion_model = info_model.data();
    runtime::BorrowSequence(job.info_d, &msg.camera_info.d);
    msg.min_inliers = static_cast<uint32_t>(job.plan.min_inliers);
    return request_writer_->Write(msg);
  }

  // match_input: features, on its own thread while the component runs: extracts the features of
  // each planned request's image (once per image) and sends the request; a request whose image
  // gives none, or whose write fails, is forgotten under the lock.
  void ExtractLoop() {
    std::unique_lock<std::mutex> lock(extract_mutex_);
    for (;;) {
      extract_cv_.wait(lock, [this] { return extract_stop_ || !extract_queue_.empty(); });
      if (extract_stop_) return;
      const RequestJob job = std::move(extract_queue_.front());
      extract_queue_.pop_front();
      lock.unlock();
      std::string why;
      const bool sent = ExtractImageFeatures(job, &why) && WriteRequest(job, &features_);
      if (!sent) {
        std::lock_guard<std::mutex> device_lock(mutex_);
        if (!why.empty()) Refused("image", "no features: " + why);
        ForgetRequest(job.plan.request_id);
      }
      lock.lock();
    }
  }

  // Ends the extraction thread (a queued request is dropped: the component stops).
  void StopExtraction() {
    if (!extract_thread_.joinable()) return;
    {
      std::lock_guard<std::mutex> lock(extract_mutex_);
      extract_stop_ = true;
    }
    extract_cv_.notify_all();
    extract_thread_.join();
  }

  // The features of the job's image in features_ (extracted once per image, or replayed from
  // features_cache). False with *why for an image that does not decode or has none.
  bool ExtractImageFeatures(const RequestJob& job, std::string* why) {
    if (features_stamp_ns_ == job.plan.image_stamp_ns) {
      if (features_.keypoints.empty()) *why = "SIFT found no keypoint";
      return !features_.keypoints.empty();
    }
    features_stamp_ns_ = job.plan.image_stamp_ns;
    features_ = {};
    const matcher::QueryFeatures* cached = feature_cache_ ? feature_cache_->Find(*job.image) : nullptr;
    matcher::QueryFeatures extracted;
    if (cached == nullptr) {
      const std::optional<cv::Mat> gray = matcher::DecodeQueryImage(*job.image, matcher::ImageInputOptions{}, why);
      if (!gray) return false;
      extracted = matcher::ExtractFeatures(*gray, options_.extractor);
      ++feature_extractions_;
    } else {
      ++features_replayed_;
    }
    const matcher::QueryFeatures& f = cached != nullptr ? *cached : extracted;
    if (f.keypoints.empty()) {
      *why = "SIFT found no keypoint";
      return false;
    }
    features_.width = static_cast<uint32_t>(f.image_width);
    features_.height = static_cast<uint32_t>(f.image_height);
    for (const Eigen::Vector2d& k : f.keypoints) {
      features_.keypoints.push_back(static_cast<float>(k.x()));
      features_.keypoints.push_back(static_cast<float>(k.y()));
    }
    features_.descriptors.assign(f.descriptors.data, f.descriptors.data + f.descriptors.total());
    return true;
  }

  void PublishPose(const DevicePose& pose) {
    geometry_msgs_msg_dds__PoseWithCovarianceStamped_ msg{};
    std::string frame = "map";
    msg.header.frame_id = frame.data();
    msg.header.stamp = runtime::ToRosTime(pose.stamp_ns);
    msg.pose.pose.position = {pose.position.x(), pose.position.y(), pose.position.z()};
    msg.pose.pose.orientation = {pose.rotation.x(), pose.rotation.y(), pose.rotation.z(), pose.rotation.w()};
    for (int i = 0; i < 36; ++i) msg.pose.covariance[i] = pose.covariance_ros(i / 6, i % 6);
    if (pose_writer_->WriteChecked(msg)) ++poses_;
  }

  void PublishBelief() {
    const DeviceBelief belief = device_->Belief();
    std::vector<emloc_msg_dds__NodeProbability_> nodes;
    for (const auto& [id, p] : belief.nodes) nodes.push_back({id, p});
    emloc_msg_dds__NodeBelief_ msg{};
    runtime::CopyBounded(device_id(), msg.device_id);
    std::string frame = "map";
    msg.header.stamp = runtime::ToRosTime(belief.stamp_ns);
    msg.header.frame_id = frame.data();
    runtime::CopyBounded(map_->map_id, msg.map_id);
    msg.n_eff = static_cast<float>(belief.n_eff);
    msg.policy_n_eff = static_cast<float>(belief.policy_n_eff);
    msg.particle_count = belief.particle_count;
    msg.nodes._buffer = nodes.data();
    msg.nodes._length = msg.nodes._maximum = static_cast<uint32_t>(nodes.size());
    belief_writer_->WriteChecked(msg);
  }

  void PublishStatus() {
    DeviceStatusReport r;
    if (device_) {
      r = device_->Status();
    } else if (remote_options_) {
      // map_source: server, the map not read yet: lost, and why.
      r.stamp_ns = SteadyNowNs();
      r.message = "waiting for the map from the map_server";
    } else {
      return;
    }
    emloc_msg_dds__LocalizationStatus_ msg{};
    runtime::CopyBounded(device_id(), msg.device_id);
    std::string frame = "map";
    msg.header.stamp = runtime::ToRosTime(r.stamp_ns);
    msg.header.frame_id = frame.data();
    msg.status = static_cast<uint8_t>(r.status);
    msg.n_eff = static_cast<float>(r.n_eff);
    msg.policy_n_eff = static_cast<float>(r.policy_n_eff);
    msg.match_attempts = static_cast<uint32_t>(r.match_attempts);
    msg.match_successes = static_cast<uint32_t>(r.match_successes);
    msg.last_fix_stamp = runtime::ToRosTime(r.last_fix_ns);
    runtime::CopyBounded(r.message, msg.message);
    status_writer_->WriteChecked(msg);
  }

  LocalizerComponentOptions options_;
  std::optional<server::RemoteMapOptions> remote_options_;  // map_source: server
  std::optional<server::MapFollower> map_follower_;          // map_source: server, while active
  uint64_t map_version_ = 0;                                 // map_source: server: the version in map_
  uint64_t map_switches_ = 0;
  std::unique_ptr<DeviceMap> map_;  // device_ refers to it: replaced only together (SwitchMap)
  std::mutex mutex_;                // every callback, the status timer, map_ and device_
  std::unique_ptr<DeviceLocalizer> device_;
  // The newest image and camera info (the request carries them).
  std::shared_ptr<const std::vector<uint8_t>> image_bytes_;
  std::string image_format_, image_frame_;
  int64_t image_stamp_ns_ = 0;
  // match_input: features: the extraction thread, its queue of planned requests, and (its own)
  // the features of the image stamped features_stamp_ns_.
  std::thread extract_thread_;
  std::mutex extract_mutex_;
  std::condition_variable extract_cv_;
  std::deque<RequestJob> extract_queue_;
  bool extract_stop_ = false;
  int64_t features_stamp_ns_ = -1;
  RequestFeatures features_;
  std::atomic<size_t> feature_extractions_{0}, features_replayed_{0};
  std::optional<matcher::FeatureCache> feature_cache_;
  std::optional<sensor_msgs_msg_dds__CameraInfo_> camera_info_;
  std::string info_frame_, info_model_;
  std::vector<double> info_d_;
  size_t poses_ = 0;
  // Fixed matcher latency (match_latency_s): when each request was planned (sensor time), the
  // answers held until due, the newest input stamp seen, and answers that came too late.
  std::map<uint64_t, int64_t> sent_ns_;
  std::deque<Answer> held_;
  int64_t newest_input_ns_ = 0;
  size_t late_answers_ = 0;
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
