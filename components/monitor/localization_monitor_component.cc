// localization_monitor: watches the localisation outputs of a set of devices
// and prints live poses and a summary: localisation rate, position error against
// the devices' ground truth, pose-matcher time per stage, image -> 6-DoF fix
// latency, and the counts of every stream it received (to check for loss on the
// reliable topics). It is the demo's and the load test's eyes; it changes nothing.
// With `http_port` it also serves a live view (live_view.h): one page on this machine that draws
// every device's pose, covariance ellipse, status and last fix over the map's nodes and points,
// polling the monitor's state.
//
// Definitions (also in the final table):
//   localised share  poses received while the device's last LocalizationStatus
//                    said "localized" (a 6-DoF fix is recent), over all poses
//   error            distance between a pose and the device's ground truth at the
//                    pose's stamp (linear interpolation between the two nearest
//                    ground-truth samples, within `gt_max_gap_s`), in map units
//                    times `metres_per_unit`; separately for localised and coarse
//   latency          arrival of a MatchResult minus the arrival of the image whose
//                    stamp the result carries (both on this process's clock)
//   stage times      the pose matcher's own extract / match / RANSAC timings
//
// Parameters:
//   devices              device ids to watch (required)
//   topic_prefix         default "emloc"
//   report_period_ms     live line period (default 1000; 0 = only the final table)
//   metres_per_unit      scale of the map's units for the error (default 1)
//   gt_max_gap_s         ground truth farther than this from a pose's stamp is not
//                        used (default 1.0)
//   summary_json         write the final summary here as JSON (default: none)
//   shutdown_when_idle_s end the launch when every device sent poses and then went
//                        quiet this long (default 0 = never)
//   camera               also subscribe the devices' images for the latency (default true)
//   silent_after_s       a device whose last pose arrived longer ago than this is reported
//                        as "silent" (its localiser is down or stuck), not by its last status
//                        (default 3.0)
//   series_json          write a time series here (default: none), JSON Lines: a first line
//                        {"series_period_s": P}, then every series_period_s one record per line,
//                        appended and flushed (nothing is kept in memory, so a soak of days
//                        costs no memory; a killed run leaves every complete line), and a last,
//                        shorter record at deactivation
//   series_period_s      its period (default 60)
//   drain_s              at deactivation, wait up to this long until every match request
//                        received has its result before the summary is taken (default 0). The
//                        launcher tears a process down in reverse order, so list the monitor
//                        before the localisers it watches: they stop requesting first, and the
//                        server's answers to their last requests are still counted
//   http_port            serve the live view on this TCP port (0 = an ephemeral port, logged;
//                        default -1 = no view)
//   http_bind            IPv4 address the view listens on (default 127.0.0.1: this machine only)
//   map                  map file whose nodes, edges and points the view draws, in the map's floor
//                        frame; needs http_port (default: none; poses drawn at their world x, y)
//   map_source ("file")  file: `map` above; server: the map a map_server serves (map_id: its id,
//                        empty: the first announced), read over DDS once active
//                        (server::RemoteMapFile) and again for every new version it announces; the
//                        page draws it when it arrives (state.json's map_revision). Needs http_port
//   map_wait_s (30)      map_source: server: one wait for the map_server, then tried again
//   map_points           at most this many map points drawn (default 4000; 0 = none)
//
// Series record (one per period): t_s (seconds since activation), period_s, and per device and
// over all devices the samples received per stream in the period and since activation (images,
// wifi, odometry, ground_truth, poses, requests, results), the image -> result latency of the
// period (count, p50, p95, max in ms; over all devices also the samples, 0.1 ms) and the period's
// localised share (null without poses).

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>
#include <fstream>
#include <istream>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <sstream>
#include <thread>
#include <vector>

#include <Eigen/Core>

#include "emloc/core/file_util.h"
#include "emloc/core/format.h"
#include "emloc/core/hash.h"
#include "emloc/core/json.h"
#include "emloc/core/statistics.h"
#include "emloc/http/http_server.h"
#include "emloc/monitor/live_view.h"
#include "emloc/runtime/component.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/registry.h"
#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/runtime/topic_types.h"
#include "emloc/server/map_client.h"
#include "emloc.h"
#include "geometry_msgs.h"
#include "nav_msgs.h"
#include "sensor_msgs.h"

namespace emloc::monitor {
namespace {

using runtime::Status;
using Clock = std::chrono::steady_clock;
using PoseStamped = geometry_msgs_msg_dds__PoseWithCovarianceStamped_;

// Ground truth kept per device (OnGroundTruth): this much sensor time, at most this many samples.
constexpr int64_t kGroundTruthWindowNs = 120'000'000'000;
constexpr size_t kMaxGroundTruth = 100000;

struct LocalizationMonitorOptions {
  std::vector<std::string> devices;
  std::string topic_prefix = runtime::kDefaultTopicPrefix;
  int64_t report_period_ms = 1000;
  double metres_per_unit = 1.0;
  double gt_max_gap_s = 1.0;
  std::string summary_json;
  double shutdown_when_idle_s = 0.0;
  bool camera = true;
  double silent_after_s = 3.0;
  std::string series_json;
  double series_period_s = 60.0;
  double drain_s = 0.0;
  int64_t http_port = -1;
  std::string http_bind = "127.0.0.1";
  std::string map;
  int64_t map_points = 4000;
  bool map_from_server = false;  // map_source: server
  std::string map_id;            // map_source: server; empty: the first announced
  double map_wait_s = 30.0;

  bool Check(std::string* error) const {
    if (devices.empty()) {
      *error = "devices must list at least one device id";
      return false;
    }
    if (report_period_ms < 0) {
      *error = "report_period_ms must be >= 0";
      return false;
    }
    if (!(metres_per_unit > 0.0) || !std::isfinite(metres_per_unit)) {
      *error = "metres_per_unit must be positive";
      return false;
    }
    if (!(gt_max_gap_s > 0.0) || !std::isfinite(gt_max_gap_s)) {
      *error = "gt_max_gap_s must be positive";
      return false;
    }
    if (!(silent_after_s > 0.0) || !std::isfinite(silent_after_s)) {
      *error = "silent_after_s must be positive";
      return false;
    }
    if (!std::isfinite(shutdown_when_idle_s) || shutdown_when_idle_s < 0.0) {
      *error = "shutdown_when_idle_s must be >= 0";
      return false;
    }
    if (!std::isfinite(series_period_s) || series_period_s < 0.1) {
      *error = "series_period_s must be >= 0.1";
      return false;
    }
    if (!std::isfinite(drain_s) || drain_s < 0.0 || drain_s > 600.0) {
      *error = "drain_s must be in [0, 600]";
      return false;
    }
    if (http_port < -1 || http_port > 65535) {
      *error = "http_port must be -1 (no view), 0 (ephemeral) or a port up to 65535";
      return false;
    }
    if (map_points < 0) {
      *error = "map_points must be >= 0";
      return false;
    }
    if (!map.empty() && http_port < 0) {
      *error = "map is drawn by the live view only: set http_port too";
      return false;
    }
    if (map_from_server && (!map.empty() || http_port < 0)) {
      *error = "map_source: server takes no map, and needs http_port (the live view draws it)";
      return false;
    }
    if (!(map_wait_s > 0.0) || !std::isfinite(map_wait_s) || map_wait_s > 3600.0) {
      *error = "map_wait_s must be in (0, 3600]";
      return false;
    }
    return true;
  }
};

// What one device's streams delivered up to a moment; a period's counts are the difference of two.
struct StreamCounts {
  uint64_t images = 0, wifi = 0, odometry = 0, ground_truth = 0, poses = 0, poses_localized = 0;
  uint64_t requests = 0, results = 0;

  StreamCounts operator-(const StreamCounts& o) const {
    return {images - o.images,
            wifi - o.wifi,
            odometry - o.odometry,
            ground_truth - o.ground_truth,
            poses - o.poses,
            poses_localized - o.poses_localized,
            requests - o.requests,
            results - o.results};
  }
  StreamCounts& operator+=(const StreamCounts& o) {
    images += o.images;
    wifi += o.wifi;
    odometry += o.odometry;
    ground_truth += o.ground_truth;
    poses += o.poses;
    poses_localized += o.poses_localized;
    requests += o.requests;
    results += o.results;
    return *this;
  }
  core::Json ToJson() const {
    core::Json j;
    j["images"] = images;
    j["wifi"] = wifi;
    j["odometry"] = odometry;
    j["ground_truth"] = ground_truth;
    j["poses"] = poses;
    j["requests"] = requests;
    j["results"] = results;
    return j;
  }
};

struct GroundTruthSample {
  int64_t stamp_ns;
  double x, y, z;
};

// What one device produced; guarded by LocalizationMonitor::mutex_.
struct DeviceRecord {
  uint64_t poses = 0, poses_localized = 0, poses_coarse = 0, poses_lost = 0;
  uint64_t ground_truth = 0, images = 0, wifi = 0, odometry = 0, statuses = 0, beliefs = 0;
  uint64_t requests = 0, results = 0, successes = 0;
  uint8_t status = emloc_msg_dds__kStatusLost;
  bool have_status = false;
  double x = NAN, y = NAN, z = NAN;
  std::deque<GroundTruthSample> gt;  // by stamp
  std::vector<double> error_localized_m, error_coarse_m;
  std::vector<double> extract_ms, match_ms, ransac_ms, latency_ms;
  std::map<int64_t, Clock::time_point> image_arrival;  // recent images by stamp
  std::optional<Clock::time_point> last_pose_arrival;
  double last_error_m = NAN;
  StreamCounts at_series_record;          // Counts() when the last series record was taken
  std::vector<double> period_latency_ms;  // latencies since then (with series_json only)

  StreamCounts Counts() const {
    return {images, wifi, odometry, ground_truth, poses, poses_localized, requests, results};
  }
  // For the live view.
  Eigen::Matrix3d position_covariance = Eigen::Matrix3d::Zero();  // world, map units squared
  int64_t pose_stamp_ns = 0;
  double pose_received_s = 0.0;  // wall clock
  std::string status_message;
  bool have_fix = false;
  int64_t fix_stamp_ns = 0;
  double fix_received_s = 0.0;
  uint32_t fix_inliers = 0;
  std::vector<uint32_t> fix_node_ids;
  Eigen::Vector3d fix_position = Eigen::Vector3d::Constant(NAN);

  std::optional<Eigen::Vector3d> GroundTruthAt(int64_t stamp_ns, double max_gap_s) const {
    if (gt.empty()) return std::nullopt;
    auto after = std::lower_bound(gt.begin(), gt.end(), stamp_ns,
                                  [](const GroundTruthSample& s, int64_t t) { return s.stamp_ns < t; });
    const int64_t max_gap_ns = static_cast<int64_t>(max_gap_s * 1e9);
    auto vec = [](const GroundTruthSample& s) { return Eigen::Vector3d(s.x, s.y, s.z); };
    if (after == gt.end()) {
      const auto& last = gt.back();
      if (stamp_ns - last.stamp_ns > max_gap_ns) return std::nullopt;
      return vec(last);
    }
    if (after == gt.begin()) {
      if (after->stamp_ns - stamp_ns > max_gap_ns) return std::nullopt;
      return vec(*after);
    }
    const auto before = std::prev(after);
    if (stamp_ns - before->stamp_ns > max_gap_ns && after->stamp_ns - stamp_ns > max_gap_ns) return std::nullopt;
    const double span = static_cast<double>(after->stamp_ns - before->stamp_ns);
    const double a = span > 0 ? static_cast<double>(stamp_ns - before->stamp_ns) / span : 0.0;
    return (1.0 - a) * vec(*before) + a * vec(*after);
  }
};

const char* StatusName(uint8_t status) {
  switch (status) {
    case emloc_msg_dds__kStatusLocalized: return "localized";
    case emloc_msg_dds__kStatusCoarse: return "coarse";
    default: return "lost";
  }
}

double WallSeconds() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

double MedianOrNan(std::vector<double> v) { return v.empty() ? NAN : core::Median(std::move(v)); }
double QuantileOrNan(std::vector<double> v, double q) { return v.empty() ? NAN : core::Quantile(std::move(v), q); }

class LocalizationMonitor : public runtime::Component {
 public:
  using Component::Component;
  ~LocalizationMonitor() override { map_follower_.reset(); }

 protected:
  Status OnConfigure() override {
    auto& p = parameters();
    p.Require("devices", &options_.devices);
    p.Get("topic_prefix", &options_.topic_prefix);
    p.Get("report_period_ms", &options_.report_period_ms);
    p.Get("metres_per_unit", &options_.metres_per_unit);
    p.Get("gt_max_gap_s", &options_.gt_max_gap_s);
    p.Get("summary_json", &options_.summary_json);
    p.Get("shutdown_when_idle_s", &options_.shutdown_when_idle_s);
    p.Get("camera", &options_.camera);
    p.Get("silent_after_s", &options_.silent_after_s);
    p.Get("series_json", &options_.series_json);
    p.Get("series_period_s", &options_.series_period_s);
    p.Get("drain_s", &options_.drain_s);
    p.Get("http_port", &options_.http_port);
    p.Get("http_bind", &options_.http_bind);
    p.Get("map", &options_.map);
    p.Get("map_points", &options_.map_points);
    std::string map_source = "file";
    p.Get("map_source", &map_source);
    p.Get("map_id", &options_.map_id);
    p.Get("map_wait_s", &options_.map_wait_s);
    if (!p.status().ok()) return p.status();
    if (map_source != "file" && map_source != "server") {
      return Status::Error(p.file() + ": component '" + name() + "': map_source must be file or server, got '" +
                           map_source + "'");
    }
    options_.map_from_server = map_source == "server";
    std::string error;
    if (!options_.Check(&error)) return Status::Error(p.file() + ": component '" + name() + "': " + error);
    if (options_.http_port >= 0) {
      http_options_.bind_address = options_.http_bind;
      http_options_.port = static_cast<int>(options_.http_port);
      if (!http_options_.Check(&error)) return Status::Error(p.file() + ": component '" + name() + "': " + error);
      std::optional<MapGeometry> geometry = GeometryWithoutMap(options_.metres_per_unit);
      if (!options_.map.empty()) {
        geometry = MapGeometryFromFile(ResolveFile(options_.map), options_.metres_per_unit,
                                       static_cast<size_t>(options_.map_points), &error);
        if (!geometry) return Status::Error(p.file() + ": component '" + name() + "': map: " + error);
      }
      if (options_.map_from_server) {
        geometry->source = "waiting for " + ServedMapName(options_.map_id) + " (poses drawn at their world x, y)";
        server::RemoteMapOptions remote;
        remote.topic_prefix = options_.topic_prefix;
        remote.device_id = "monitor:" + name();
        remote.map_id = options_.map_id;
        remote.info_timeout = std::chrono::milliseconds(static_cast<int64_t>(options_.map_wait_s * 1000.0));
        if (!remote.Check(&error)) return Status::Error(p.file() + ": component '" + name() + "': " + error);
        remote_options_ = remote;
      }
      SetGeometry(std::move(*geometry));
    }

    auto& participant = this->participant();
    const std::string& prefix = options_.topic_prefix;
    const auto state = runtime::QosProfile::State(runtime::kStateDepth);
    for (const std::string& dev : options_.devices) {
      records_[dev];
      pose_readers_.push_back(std::make_unique<runtime::Reader<PoseStamped>>(
          participant, runtime::RosTopicName(runtime::PoseTopic(prefix, dev)), state,
          [this, dev](const PoseStamped& m, const dds_sample_info_t&) { OnPose(dev, m); }));
      gt_readers_.push_back(std::make_unique<runtime::Reader<PoseStamped>>(
          participant, runtime::RosTopicName(runtime::GroundTruthTopic(prefix, dev)), state,
          [this, dev](const PoseStamped& m, const dds_sample_info_t&) { OnGroundTruth(dev, m); }));
      odometry_readers_.push_back(std::make_unique<runtime::Reader<nav_msgs_msg_dds__Odometry_>>(
          participant, runtime::RosTopicName(runtime::OdometryTopic(prefix, dev)), state,
          [this, dev](const nav_msgs_msg_dds__Odometry_&, const dds_sample_info_t&) {
            std::lock_guard<std::mutex> lock(mutex_);
            ++records_[dev].odometry;
          }));
      if (options_.camera) {
        image_readers_.push_back(std::make_unique<runtime::Reader<sensor_msgs_msg_dds__CompressedImage_>>(
            participant, runtime::RosTopicName(runtime::ImageTopic(prefix, dev)),
            runtime::QosProfile::State(runtime::kImageDepth),
            [this, dev](const sensor_msgs_msg_dds__CompressedImage_& m, const dds_sample_info_t&) {
              std::lock_guard<std::mutex> lock(mutex_);
              auto& r = records_[dev];
              ++r.images;
              r.image_arrival[runtime::FromRosTime(m.header.stamp)] = Clock::now();
              while (r.image_arrival.size() > 256) r.image_arrival.erase(r.image_arrival.begin());
            }));
      }
    }
    status_reader_ = std::make_unique<runtime::Reader<emloc_msg_dds__LocalizationStatus_>>(
        participant, runtime::RosTopicName(runtime::StatusTopic(prefix)), state,
        [this](const emloc_msg_dds__LocalizationStatus_& m, const dds_sample_info_t&) {
          std::lock_guard<std::mutex> lock(mutex_);
          auto it = records_.find(m.device_id);
          if (it == records_.end()) return;
          ++it->second.statuses;
          it->second.status = m.status;
          it->second.have_status = true;
          it->second.status_message = m.message;
          ++updates_;
        });
    belief_reader_ = std::make_unique<runtime::Reader<emloc_msg_dds__NodeBelief_>>(
        participant, runtime::RosTopicName(runtime::NodeBeliefTopic(prefix)), state,
        [this](const emloc_msg_dds__NodeBelief_& m, const dds_sample_info_t&) {
          std::lock_guard<std::mutex> lock(mutex_);
          auto it = records_.find(m.device_id);
          if (it != records_.end()) ++it->second.beliefs;
        });
    wifi_reader_ = std::make_unique<runtime::Reader<emloc_msg_dds__WifiScan_>>(
        participant, runtime::RosTopicName(runtime::WifiTopic(prefix)),
        runtime::QosProfile::State(runtime::kWifiDepth),
        [this](const emloc_msg_dds__WifiScan_& m, const dds_sample_info_t&) {
          std::lock_guard<std::mutex> lock(mutex_);
          auto it = records_.find(m.device_id);
          if (it != records_.end()) ++it->second.wifi;
        });
    request_reader_ = std::make_unique<runtime::Reader<emloc_msg_dds__MatchRequest_>>(
        participant, runtime::RosTopicName(runtime::MatchRequestTopic(prefix)), state,
        [this](const emloc_msg_dds__MatchRequest_& m, const dds_sample_info_t&) {
          std::lock_guard<std::mutex> lock(mutex_);
          auto it = records_.find(m.device_id);
          if (it != records_.end()) ++it->second.requests;
        });
    result_reader_ = std::make_unique<runtime::Reader<emloc_msg_dds__MatchResult_>>(
        participant, runtime::RosTopicName(runtime::MatchResultTopic(prefix)), state,
        [this](const emloc_msg_dds__MatchResult_& m, const dds_sample_info_t&) { OnResult(m); });
    return Status::Ok();
  }

  Status OnActivate() override {
    activated_ = Clock::now();
    if (options_.http_port >= 0) {
      std::string error;
      if (!http_.Start(http_options_, [this](const http::HttpRequest& r) { return Serve(r); }, &error)) {
        return Status::Error("component '" + name() + "': live view: " + error);
      }
      LogInfo("live view at http://" + options_.http_bind + ":" + std::to_string(http_.port()) + "/ (" +
              Geometry()->source + ")");
    }
    if (remote_options_) {
      server::MapFollower::Callbacks callbacks;
      callbacks.read = [this](server::RemoteMapFile& file, const server::RemoteMapInfo& info, std::string* error) {
        return TakeServedMap(file, info, error);
      };
      callbacks.info = [this](const std::string& line) { LogInfo("live view: " + line); };
      callbacks.warn = [this](const std::string& line) { LogWarn(line); };
      map_follower_.emplace(participant(), *remote_options_, "live view: " + ServedMapName(options_.map_id),
                            std::move(callbacks));
    }
    if (options_.report_period_ms > 0) {
      StartTimer(std::chrono::milliseconds(options_.report_period_ms), [this] { Report(); });
    }
    if (options_.shutdown_when_idle_s > 0.0) {
      StartTimer(std::chrono::milliseconds(100), [this] { CheckIdle(); });
    }
    if (!options_.series_json.empty()) {
      series_out_.open(options_.series_json, std::ios::out | std::ios::trunc);
      if (!series_out_) return Status::Error("localization_monitor: cannot write series_json " + options_.series_json);
      core::Json header;
      header["series_period_s"] = core::Fixed(options_.series_period_s, 3);
      series_out_ << header.dump() << '\n' << std::flush;
      last_series_record_ = activated_;
      {
        std::lock_guard<std::mutex> lock(mutex_);
        for (auto& [dev, r] : records_) {
          r.at_series_record = r.Counts();
          r.period_latency_ms.clear();
        }
      }
      StartTimer(std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::duration<double>(options_.series_period_s)),
                 [this] { AppendSeriesRecord(); });
    }
    return Status::Ok();
  }

  Status OnDeactivate() override {
    map_follower_.reset();  // ends a wait for the server or a transfer in progress
    if (options_.drain_s > 0.0) Drain();
    if (!options_.series_json.empty()) AppendSeriesRecord();
    http_.Stop();
    LogInfo("final summary\n" + Table());
    if (!options_.summary_json.empty()) {
      std::string error;
      if (!WriteJson(options_.summary_json, &error)) LogError(error);
    }
    return Status::Ok();
  }

  Status OnCleanup() override {
    http_.Stop();
    map_follower_.reset();
    pose_readers_.clear();
    gt_readers_.clear();
    odometry_readers_.clear();
    image_readers_.clear();
    status_reader_.reset();
    belief_reader_.reset();
    wifi_reader_.reset();
    request_reader_.reset();
    result_reader_.reset();
    std::lock_guard<std::mutex> lock(mutex_);
    records_.clear();
    return Status::Ok();
  }

 private:
  void OnPose(const std::string& dev, const PoseStamped& m) {
    std::lock_guard<std::mutex> lock(mutex_);
    auto& r = records_[dev];
    ++r.poses;
    ++updates_;
    r.last_pose_arrival = Clock::now();
    const auto& p = m.pose.pose.position;
    r.x = p.x;
    r.y = p.y;
    r.z = p.z;
    for (int i = 0; i < 3; ++i) {
      for (int k = 0; k < 3; ++k) r.position_covariance(i, k) = m.pose.covariance[i * 6 + k];
    }
    r.pose_stamp_ns = runtime::FromRosTime(m.header.stamp);
    r.pose_received_s = WallSeconds();
    const bool localized = r.have_status && r.status == emloc_msg_dds__kStatusLocalized;
    const bool coarse = r.have_status && r.status == emloc_msg_dds__kStatusCoarse;
    if (localized) {
      ++r.poses_localized;
    } else if (coarse) {
      ++r.poses_coarse;
    } else {
      ++r.poses_lost;
    }
    const auto gt = r.GroundTruthAt(runtime::FromRosTime(m.header.stamp), options_.gt_max_gap_s);
    if (!gt) return;
    const double error_m = (Eigen::Vector3d(p.x, p.y, p.z) - *gt).norm() * options_.metres_per_unit;
    r.last_error_m = error_m;
    if (localized) r.error_localized_m.push_back(error_m);
    if (coarse) r.error_coarse_m.push_back(error_m);
  }

  void OnGroundTruth(const std::string& dev, const PoseStamped& m) {
    std::lock_guard<std::mutex> lock(mutex_);
    auto& r = records_[dev];
    ++r.ground_truth;
    const auto& p = m.pose.pose.position;
    const GroundTruthSample s{runtime::FromRosTime(m.header.stamp), p.x, p.y, p.z};
    // Kept: the last kGroundTruthWindowNs of stamps (a pose is far more recent than that when it
    // arrives), so a device that runs for days costs minutes of samples. A sample older than the
    // window starts the series again (a replay restarted).
    if (!r.gt.empty() && s.stamp_ns < r.gt.back().stamp_ns - kGroundTruthWindowNs) r.gt.clear();
    if (!r.gt.empty() && s.stamp_ns <= r.gt.back().stamp_ns) {
      // Out of order: insert in place.
      auto at = std::lower_bound(r.gt.begin(), r.gt.end(), s.stamp_ns,
                                 [](const GroundTruthSample& g, int64_t t) { return g.stamp_ns < t; });
      r.gt.insert(at, s);
    } else {
      r.gt.push_back(s);
    }
    while (r.gt.front().stamp_ns < r.gt.back().stamp_ns - kGroundTruthWindowNs || r.gt.size() > kMaxGroundTruth) {
      r.gt.pop_front();
    }
  }

  void OnResult(const emloc_msg_dds__MatchResult_& m) {
    const auto now = Clock::now();
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = records_.find(m.device_id);
    if (it == records_.end()) return;
    auto& r = it->second;
    ++r.results;
    ++updates_;
    if (m.success) {
      ++r.successes;
      r.have_fix = true;
      r.fix_stamp_ns = runtime::FromRosTime(m.header.stamp);
      r.fix_received_s = WallSeconds();
      r.fix_inliers = m.num_inliers;
      r.fix_node_ids.assign(m.node_ids._buffer, m.node_ids._buffer + m.node_ids._length);
      const auto& c = m.world_from_camera.pose.position;
      r.fix_position = Eigen::Vector3d(c.x, c.y, c.z);
    }
    r.extract_ms.push_back(m.extract_ms);
    r.match_ms.push_back(m.match_ms);
    r.ransac_ms.push_back(m.ransac_ms);
    const auto image = r.image_arrival.find(runtime::FromRosTime(m.header.stamp));
    if (image != r.image_arrival.end()) {
      r.latency_ms.push_back(std::chrono::duration<double, std::milli>(now - image->second).count());
      if (!options_.series_json.empty()) r.period_latency_ms.push_back(r.latency_ms.back());
    }
  }

  static std::string ServedMapName(const std::string& map_id) {
    return (map_id.empty() ? std::string("the first map announced") : "map '" + map_id + "'") + " of the map_server";
  }

  // The view's map from now on, with the next revision (the page fetches it again).
  void SetGeometry(MapGeometry geometry) {
    std::lock_guard<std::mutex> lock(geometry_mutex_);
    geometry.revision = ++geometry_revisions_;
    auto shared = std::make_shared<const MapGeometry>(std::move(geometry));
    map_json_ = std::make_shared<const std::string>(core::Dump(MapJson(*shared)));
    geometry_ = std::move(shared);
  }

  std::shared_ptr<const MapGeometry> Geometry() const {
    std::lock_guard<std::mutex> lock(geometry_mutex_);
    return geometry_;
  }

  // map_source: server, on the MapFollower's thread: `info`'s version of the served map becomes
  // the view's; false with *error when it does not read.
  bool TakeServedMap(server::RemoteMapFile& file, const server::RemoteMapInfo& info, std::string* error) {
    const auto start = std::chrono::steady_clock::now();
    std::unique_ptr<std::istream> stream = file.Open(info);
    std::optional<MapGeometry> g = MapGeometryFromStream(*stream, "map '" + info.map_id + "' of the map_server",
                                                         options_.metres_per_unit,
                                                         static_cast<size_t>(options_.map_points), error);
    if (!g) return false;
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    LogInfo("live view: " + g->source + ", version " + core::HexId(info.version) + ", read in " +
            std::to_string(static_cast<int64_t>(ms)) + " ms");
    SetGeometry(std::move(*g));
    return true;
  }

  // The live view's documents (on the HTTP server's thread).
  std::optional<http::HttpResponse> Serve(const http::HttpRequest& request) {
    if (request.path == "/" || request.path == "/index.html") {
      return http::HttpResponse{200, "text/html; charset=utf-8", LiveViewPage()};
    }
    if (request.path == "/map.json") {
      std::lock_guard<std::mutex> lock(geometry_mutex_);
      return http::HttpResponse{200, "application/json", *map_json_};
    }
    if (request.path != "/state.json") return std::nullopt;
    std::vector<DeviceView> views;
    uint64_t updates = 0;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      const auto now = Clock::now();
      for (size_t i = 0; i < options_.devices.size(); ++i) {
        const std::string& dev = options_.devices[i];
        const auto it = records_.find(dev);
        if (it == records_.end()) continue;
        const DeviceRecord& r = it->second;
        DeviceView v;
        v.device_id = dev;
        v.has_pose = r.last_pose_arrival.has_value();
        v.position_in_world = Eigen::Vector3d(r.x, r.y, r.z);
        v.position_covariance_world = r.position_covariance;
        v.pose_stamp_ns = r.pose_stamp_ns;
        v.pose_received_s = r.pose_received_s;
        v.poses = r.poses;
        v.invalid_poses = i < pose_readers_.size() ? pose_readers_[i]->stats().invalid : 0;
        const bool silent = r.last_pose_arrival &&
                            std::chrono::duration<double>(now - *r.last_pose_arrival).count() > options_.silent_after_s;
        v.status = silent ? "silent" : (r.have_status ? StatusName(r.status) : "-");
        v.status_message = r.status_message;
        v.has_fix = r.have_fix;
        v.fix_stamp_ns = r.fix_stamp_ns;
        v.fix_received_s = r.fix_received_s;
        v.fix_inliers = r.fix_inliers;
        v.fix_node_ids = r.fix_node_ids;
        v.fix_position_in_world = r.fix_position;
        views.push_back(std::move(v));
      }
      updates = updates_;
    }
    return http::HttpResponse{200, "application/json", core::Dump(StateJson(views, *Geometry(), updates, WallSeconds()))};
  }

  void Report() {
    std::ostringstream line;
    std::lock_guard<std::mutex> lock(mutex_);
    const double t = std::chrono::duration<double>(Clock::now() - activated_).count();
    char head[32];
    std::snprintf(head, sizeof(head), "t=%5.1fs", t);
    line << head;
    const auto now = Clock::now();
    for (const auto& [dev, r] : records_) {
      const double since_pose_s =
          r.last_pose_arrival ? std::chrono::duration<double>(now - *r.last_pose_arrival).count() : 0.0;
      const bool silent = r.last_pose_arrival && since_pose_s > options_.silent_after_s;
      char buf[240];
      std::snprintf(buf, sizeof(buf), " | %s %s (%.2f, %.2f, %.2f) err %s m, fixes %llu/%llu", dev.c_str(),
                    silent ? "silent" : (r.have_status ? StatusName(r.status) : "-"), r.x, r.y, r.z,
                    core::NumFixed(r.last_error_m, 2).c_str(), static_cast<unsigned long long>(r.successes),
                    static_cast<unsigned long long>(r.results));
      line << buf;
      if (silent) line << ", no pose for " << core::NumFixed(since_pose_s, 1) << " s";
    }
    LogInfo(line.str());
  }

  void CheckIdle() {
    std::lock_guard<std::mutex> lock(mutex_);
    if (shutdown_requested_) return;
    const auto now = Clock::now();
    for (const auto& [dev, r] : records_) {
      if (!r.last_pose_arrival) return;
      if (std::chrono::duration<double>(now - *r.last_pose_arrival).count() < options_.shutdown_when_idle_s) return;
    }
    shutdown_requested_ = true;
    RequestShutdown("all " + std::to_string(records_.size()) + " devices sent no pose for " +
                    core::NumFixed(options_.shutdown_when_idle_s, 1) + " s");
  }

  // Waits (up to drain_s) for the results of the requests already received: the server still
  // answers after the devices stopped asking, and a result counted late is not a lost one.
  void Drain() {
    const auto start = Clock::now();
    const auto deadline = start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(options_.drain_s));
    uint64_t unanswered = 0;
    for (;;) {
      unanswered = 0;
      {
        std::lock_guard<std::mutex> lock(mutex_);
        for (const auto& [dev, r] : records_) unanswered += r.requests > r.results ? r.requests - r.results : 0;
      }
      if (unanswered == 0 || Clock::now() >= deadline) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    const double waited_s = std::chrono::duration<double>(Clock::now() - start).count();
    if (unanswered == 0) {
      LogInfo("drained: every match request answered after " + core::NumFixed(waited_s, 2) + " s");
    } else {
      LogWarn("drain: " + std::to_string(unanswered) + " match requests still without a result after " +
              core::NumFixed(waited_s, 2) + " s");
    }
  }

  static core::Json LatencyJson(std::vector<double> latency_ms) {
    core::Json j;
    j["count"] = latency_ms.size();
    const double max_ms = latency_ms.empty() ? NAN : *std::max_element(latency_ms.begin(), latency_ms.end());
    j["p50"] = core::Fixed(QuantileOrNan(latency_ms, 0.5), 2);
    j["p95"] = core::Fixed(QuantileOrNan(std::move(latency_ms), 0.95), 2);
    j["max"] = core::Fixed(max_ms, 2);
    return j;
  }

  static core::Json LocalizedShare(const StreamCounts& period) {
    return period.poses ? core::Fixed(static_cast<double>(period.poses_localized) / period.poses, 4) : core::Json();
  }

  // One series record for the time since the previous one, appended as one line. Runs on the
  // series timer, or in OnDeactivate after the timers stopped, so series_out_ has one user at a
  // time.
  void AppendSeriesRecord() {
    const auto now = Clock::now();
    core::Json record;
    record["t_s"] = core::Fixed(std::chrono::duration<double>(now - activated_).count(), 3);
    record["period_s"] = core::Fixed(std::chrono::duration<double>(now - last_series_record_).count(), 3);
    last_series_record_ = now;
    core::Json devices = core::Json::object();
    StreamCounts all_period, all_cumulative;
    std::vector<double> all_latency;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      for (auto& [dev, r] : records_) {
        const StreamCounts cumulative = r.Counts();
        const StreamCounts period = cumulative - r.at_series_record;
        core::Json d;
        d["period"] = period.ToJson();
        d["cumulative"] = cumulative.ToJson();
        d["latency_ms"] = LatencyJson(r.period_latency_ms);
        d["localized_share"] = LocalizedShare(period);
        devices[dev] = std::move(d);
        all_period += period;
        all_cumulative += cumulative;
        all_latency.insert(all_latency.end(), r.period_latency_ms.begin(), r.period_latency_ms.end());
        r.at_series_record = cumulative;
        r.period_latency_ms.clear();
      }
    }
    core::Json all;
    all["period"] = all_period.ToJson();
    all["cumulative"] = all_cumulative.ToJson();
    all["latency_ms"] = LatencyJson(all_latency);
    // The period's latencies themselves, so a p95 over several periods can be computed exactly.
    core::Json samples = core::Json::array();
    for (double ms : all_latency) samples.push_back(core::Fixed(ms, 1));
    all["latency_ms"]["samples"] = std::move(samples);
    all["localized_share"] = LocalizedShare(all_period);
    record["devices"] = std::move(devices);
    record["all"] = std::move(all);
    series_out_ << record.dump() << '\n' << std::flush;
    if (!series_out_) LogError("cannot append to series_json " + options_.series_json);
  }

  uint64_t InvalidSamples() const {
    uint64_t invalid = 0;
    for (const auto& r : pose_readers_) invalid += r->stats().invalid;
    for (const auto& r : gt_readers_) invalid += r->stats().invalid;
    for (const auto& r : odometry_readers_) invalid += r->stats().invalid;
    for (const auto& r : image_readers_) invalid += r->stats().invalid;
    if (status_reader_) invalid += status_reader_->stats().invalid;
    if (belief_reader_) invalid += belief_reader_->stats().invalid;
    if (wifi_reader_) invalid += wifi_reader_->stats().invalid;
    if (request_reader_) invalid += request_reader_->stats().invalid;
    if (result_reader_) invalid += result_reader_->stats().invalid;
    return invalid;
  }

  std::string Table() {
    std::ostringstream out;
    char buf[320];
    std::snprintf(buf, sizeof(buf), "  %-10s %6s %6s %6s %9s %9s %9s %8s %8s %8s %9s %9s %6s %5s\n", "device",
                  "poses", "loc%", "coarse%", "err_loc_m", "err_crs_m", "fixes", "ext_ms", "match_ms", "rnsc_ms",
                  "lat_p50", "lat_p95", "images", "wifi");
    out << buf;
    std::lock_guard<std::mutex> lock(mutex_);
    for (const auto& [dev, r] : records_) {
      const double n = r.poses ? static_cast<double>(r.poses) : 1.0;
      const std::string fixes = std::to_string(r.successes) + "/" + std::to_string(r.results);
      std::snprintf(buf, sizeof(buf), "  %-10s %6llu %6.1f %6.1f %9s %9s %9s %8s %8s %8s %9s %9s %6llu %5llu\n",
                    dev.c_str(), static_cast<unsigned long long>(r.poses), 100.0 * r.poses_localized / n,
                    100.0 * r.poses_coarse / n, core::NumFixed(MedianOrNan(r.error_localized_m), 3).c_str(),
                    core::NumFixed(MedianOrNan(r.error_coarse_m), 2).c_str(), fixes.c_str(),
                    core::NumFixed(MedianOrNan(r.extract_ms), 1).c_str(), core::NumFixed(MedianOrNan(r.match_ms), 1).c_str(),
                    core::NumFixed(MedianOrNan(r.ransac_ms), 1).c_str(), core::NumFixed(MedianOrNan(r.latency_ms), 1).c_str(),
                    core::NumFixed(QuantileOrNan(r.latency_ms, 0.95), 1).c_str(), static_cast<unsigned long long>(r.images),
                    static_cast<unsigned long long>(r.wifi));
      out << buf;
    }
    out << "  err_*: median position error vs ground truth (x metres_per_unit = " << core::NumFixed(options_.metres_per_unit, 3)
        << ") while localized / coarse; fixes: successful / answered match requests;\n"
        << "  *_ms: pose-matcher stage medians; lat: image arrival -> match result arrival (ms);\n"
        << "  invalid samples dropped: " << InvalidSamples();
    return out.str();
  }

  bool WriteJson(const std::string& path, std::string* error) {
    using core::Fixed;
    std::lock_guard<std::mutex> lock(mutex_);
    core::Json j;
    j["metres_per_unit"] = Fixed(options_.metres_per_unit, 6);
    core::Json devices = core::Json::object();
    for (const auto& [dev, r] : records_) {
      core::Json d;
      d["poses"] = r.poses;
      d["poses_localized"] = r.poses_localized;
      d["poses_coarse"] = r.poses_coarse;
      d["poses_lost"] = r.poses_lost;
      d["median_error_localized_m"] = Fixed(MedianOrNan(r.error_localized_m), 4);
      d["median_error_coarse_m"] = Fixed(MedianOrNan(r.error_coarse_m), 4);
      d["errors_localized"] = r.error_localized_m.size();
      d["errors_coarse"] = r.error_coarse_m.size();
      d["requests"] = r.requests;
      d["results"] = r.results;
      d["successes"] = r.successes;
      d["median_extract_ms"] = Fixed(MedianOrNan(r.extract_ms), 2);
      d["median_match_ms"] = Fixed(MedianOrNan(r.match_ms), 2);
      d["median_ransac_ms"] = Fixed(MedianOrNan(r.ransac_ms), 2);
      d["latency_ms_p50"] = Fixed(MedianOrNan(r.latency_ms), 2);
      d["latency_ms_p95"] = Fixed(QuantileOrNan(r.latency_ms, 0.95), 2);
      d["latency_samples"] = r.latency_ms.size();
      d["images"] = r.images;
      d["wifi"] = r.wifi;
      d["odometry"] = r.odometry;
      d["ground_truth"] = r.ground_truth;
      d["statuses"] = r.statuses;
      d["beliefs"] = r.beliefs;
      devices[dev] = std::move(d);
    }
    j["devices"] = std::move(devices);
    // Over all devices: the latency distribution of every answered request, and totals.
    std::vector<double> latency_all;
    uint64_t requests = 0, results = 0, successes = 0, images = 0, wifi = 0, odometry = 0, poses = 0;
    for (const auto& [dev, r] : records_) {
      latency_all.insert(latency_all.end(), r.latency_ms.begin(), r.latency_ms.end());
      requests += r.requests;
      results += r.results;
      successes += r.successes;
      images += r.images;
      wifi += r.wifi;
      odometry += r.odometry;
      poses += r.poses;
    }
    core::Json all;
    all["devices"] = records_.size();
    all["poses"] = poses;
    all["images"] = images;
    all["wifi"] = wifi;
    all["odometry"] = odometry;
    all["requests"] = requests;
    all["results"] = results;
    all["successes"] = successes;
    all["latency_ms_p50"] = Fixed(MedianOrNan(latency_all), 2);
    all["latency_ms_p95"] = Fixed(QuantileOrNan(latency_all, 0.95), 2);
    all["latency_samples"] = latency_all.size();
    j["all"] = std::move(all);
    j["invalid_samples"] = InvalidSamples();
    // Temp file + rename: a crash mid-write never leaves a truncated summary.
    return core::WriteJsonFile(path, j, error);
  }

  LocalizationMonitorOptions options_;
  http::HttpServerOptions http_options_;
  // The view's map: set in Configure, replaced by the MapFollower (map_source: server); a reader takes
  // the shared pointers under geometry_mutex_ and uses them without it.
  mutable std::mutex geometry_mutex_;
  std::shared_ptr<const MapGeometry> geometry_;
  std::shared_ptr<const std::string> map_json_;
  uint64_t geometry_revisions_ = 0;
  // map_source: server: the served map, followed while active.
  std::optional<server::RemoteMapOptions> remote_options_;
  std::optional<server::MapFollower> map_follower_;
  std::mutex mutex_;
  uint64_t updates_ = 0;  // samples taken in (poses, statuses, match results); guarded by mutex_
  std::map<std::string, DeviceRecord> records_;
  bool shutdown_requested_ = false;
  Clock::time_point activated_;
  Clock::time_point last_series_record_;
  std::ofstream series_out_;  // series_json (AppendSeriesRecord)
  std::vector<std::unique_ptr<runtime::Reader<PoseStamped>>> pose_readers_, gt_readers_;
  std::vector<std::unique_ptr<runtime::Reader<nav_msgs_msg_dds__Odometry_>>> odometry_readers_;
  std::vector<std::unique_ptr<runtime::Reader<sensor_msgs_msg_dds__CompressedImage_>>> image_readers_;
  std::unique_ptr<runtime::Reader<emloc_msg_dds__LocalizationStatus_>> status_reader_;
  std::unique_ptr<runtime::Reader<emloc_msg_dds__NodeBelief_>> belief_reader_;
  std::unique_ptr<runtime::Reader<emloc_msg_dds__WifiScan_>> wifi_reader_;
  std::unique_ptr<runtime::Reader<emloc_msg_dds__MatchRequest_>> request_reader_;
  std::unique_ptr<runtime::Reader<emloc_msg_dds__MatchResult_>> result_reader_;
  // Last member: destroyed (stopped) first, before the state its handler reads.
  http::HttpServer http_;
};

}  // namespace
}  // namespace emloc::monitor

EMLOC_REGISTER_COMPONENT(emloc::monitor::LocalizationMonitor, "localization_monitor")
