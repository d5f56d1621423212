// sensor_sim: one SIMULATED device along a trajectory (a map's cameras or a COLMAP model's),
// publishing IMU, magnetometer, WiFi, odometry (robots), the trajectory's real images with
// CameraInfo, and ground truth, in real time or faster. A thin adapter over emloc::simulation
// (simulate.h); every output is marked simulated where the message allows it:
//   - header.frame_id "<device>/<sensor>/simulated" on imu, magnetic_field, odom, wifi_scan,
//     image/compressed and camera_info; ground truth uses frame_id "map/simulated";
//   - emloc/WifiScan has no flag field: its frame_id says so, and the simulated APs' BSSIDs are
//     locally administered (first octet 0x02) with SSID "emloc-simulated".
// The images themselves are real frames (their bytes as stored, JPEG or PNG).
//
// Parameters:
//   map | colmap_model   map file (emloc_map) or COLMAP binary model folder (one is required)
//   metres_per_unit      metres per map unit (required unless the map's units are metres)
//   speed                replay speed, 1 = real time (default 1)
//   walk_speed_mps       speed assigned along the camera path (default 1.2)
//   min_pose_interval_s  at least this long between consecutive poses (default 0.05, as
//                        TrajectoryOptions): near-duplicate frames then slow the device down,
//                        while a person's simulated cadence stays; 0.001 keeps the speed
//   kind                 person | robot (default person)
//   seed                 world and noise seed (default 1); the same seed as the map's
//                        `emloc_map simulate-sidechannels --seed` gives the same APs and fields
//   noise_seed           the sensors' noise alone (default -1: `seed`): two walks of one world
//                        (the same APs and fields) with independent noise, e.g. a mapping
//                        session and a query walk
//   image_dir            folder of the trajectory's images (optional: no images without it)
//   images_every         publish every N-th frame of the trajectory (default 1)
//   image_offset         start at frame index image_offset of the N (default 0)
//   max_poses            use only the first N poses of the trajectory (default 0: all), e.g.
//                        the bundled 40 corridor frames along the 500-frame reference model;
//                        frames whose image file is missing are skipped with one warning
//   align_to_map         with colmap_model: a map file; the model is aligned to the map on the images
//                        both hold and walked in the map's frame (e.g. a reference reconstruction of
//                        all frames of a walk whose every 2nd frame made the map)
//   wifi_interval_s      WiFi scan interval (default: the calibrated 2.12 s of ILC site1/F3)
//   odometry_scale_error a systematic error on every odometry translation, as a wrong wheel
//                        radius gives (default 0; 0.01: 1 % long; SensorModel::odometry_scale_error)
//   ground_truth         publish ground truth (default true)
//   ground_truth_frame   floor (default: floor metres, z = 0) or world (the camera centre in the
//                        map's / model's world frame and units), to compare with a localiser's poses
//   topic_prefix         default "emloc" (components/runtime/topic_names.h)
//   start_delay_ms       wait before the first sample so subscribers can match (default 500)
//   shutdown_when_done   end the launch after the last sample (default false; not with loop)
//   loop                 walk the trajectory back and forth until the launch stops (default
//                        false): forward, then the reversed path, then forward again, ... with
//                        stamps increasing across laps and the odometry continuing; every lap's
//                        samples are the trajectory's (simulate.h, BackAndForthWalk), the
//                        reversed lap's images in reversed order. For soak tests: a localiser
//                        never sees a teleport, and memory stays that of two simulated laps
//
// Logs at the end (Deactivate) what it published, per stream ("published N simulated samples
// ...: I IMU, ..."), counting only the samples DDS accepted, so a run's published counts can be
// compared with what subscribers received.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "emloc/core/horizontal_frame.h"
#include "emloc/core/map_io.h"
#include "emloc/runtime/component.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/registry.h"
#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/runtime/topic_types.h"
#include "emloc/sensing/sensor_messages.h"
#include "emloc/simulation/simulate.h"
#include "emloc.h"
#include "geometry_msgs.h"
#include "nav_msgs.h"
#include "sensor_msgs.h"

namespace emloc::simulation {
namespace {

namespace fs = std::filesystem;
using runtime::Status;

struct SensorSimOptions {
  std::string map;                     // map file
  std::string colmap_model;            // or COLMAP model folder
  std::string align_to_map;            // with colmap_model: walk it in this map's frame
  std::string ground_truth_frame = "floor";  // floor | world
  double wifi_interval_s = 0.0;        // 0: the model's calibrated interval
  double odometry_scale_error = 0.0;   // SensorModel::odometry_scale_error
  double metres_per_unit = 0.0;        // 0: from the map's units
  double speed = 1.0;                  // replay speed
  double walk_speed_mps = 1.2;         // along the camera path
  double min_pose_interval_s = 0.05;   // TrajectoryOptions::min_interval_s
  std::string kind = "person";         // person | robot
  int64_t seed = 1;                    // world and noise seed
  int64_t noise_seed = -1;             // < 0: seed
  std::string image_dir;               // images of the trajectory (optional)
  int64_t images_every = 1;            // every N-th frame
  int64_t image_offset = 0;            // first frame index (mod images_every)
  int64_t max_poses = 0;               // first N poses only (0: all)
  bool ground_truth = true;            // publish ground truth
  std::string topic_prefix = runtime::kDefaultTopicPrefix;  // ROS 2 namespace
  int64_t start_delay_ms = 500;        // time for subscribers to match first
  bool shutdown_when_done = false;     // end the launch after the last sample
  bool loop = false;                   // back and forth until the launch stops

  bool Check(std::string* error) const {
    if (map.empty() == colmap_model.empty()) {
      *error = "exactly one of map and colmap_model must be given";
      return false;
    }
    if (!std::isfinite(speed) || speed <= 0.0 || speed > 1000.0) {
      *error = "speed must be in (0, 1000]";
      return false;
    }
    if (!DeviceKindFromName(kind)) {
      *error = "kind must be person or robot, got '" + kind + "'";
      return false;
    }
    if (seed < 0) {
      *error = "seed must be >= 0";
      return false;
    }
    if (images_every < 1 || image_offset < 0 || image_offset >= images_every) {
      *error = "images_every must be >= 1 and image_offset in [0, images_every)";
      return false;
    }
    if (!align_to_map.empty() && colmap_model.empty()) {
      *error = "align_to_map needs colmap_model";
      return false;
    }
    if (!std::isfinite(wifi_interval_s) || wifi_interval_s < 0.0 || (wifi_interval_s > 0.0 && wifi_interval_s < 0.1)) {
      *error = "wifi_interval_s must be 0 (calibrated) or >= 0.1";
      return false;
    }
    if (ground_truth_frame != "floor" && ground_truth_frame != "world") {
      *error = "ground_truth_frame must be floor or world, not '" + ground_truth_frame + "'";
      return false;
    }
    if (loop && shutdown_when_done) {
      *error = "loop never finishes: shutdown_when_done needs loop false";
      return false;
    }
    if (max_poses < 0) {
      *error = "max_poses must be >= 0";
      return false;
    }
    if (start_delay_ms < 0 || start_delay_ms > 60000) {
      *error = "start_delay_ms must be in [0, 60000]";
      return false;
    }
    TrajectoryOptions t;
    t.metres_per_unit = metres_per_unit;
    t.walk_speed_mps = walk_speed_mps;
    return t.Check(error);
  }
};

enum class EventKind { kImu, kMagnetic, kWifi, kOdometry, kImage, kGroundTruth };
struct Event {
  int64_t stamp_ns;
  EventKind kind;
  size_t index;
};

class SensorSim : public runtime::Component {
 public:
  using Component::Component;

 protected:
  Status OnConfigure() override {
    auto& p = parameters();
    p.Get("map", &options_.map);
    p.Get("colmap_model", &options_.colmap_model);
    p.Get("align_to_map", &options_.align_to_map);
    p.Get("ground_truth_frame", &options_.ground_truth_frame);
    p.Get("wifi_interval_s", &options_.wifi_interval_s);
    p.Get("odometry_scale_error", &options_.odometry_scale_error);
    p.Get("metres_per_unit", &options_.metres_per_unit);
    p.Get("speed", &options_.speed);
    p.Get("walk_speed_mps", &options_.walk_speed_mps);
    p.Get("min_pose_interval_s", &options_.min_pose_interval_s);
    p.Get("kind", &options_.kind);
    p.Get("seed", &options_.seed);
    p.Get("noise_seed", &options_.noise_seed);
    p.Get("image_dir", &options_.image_dir);
    p.Get("images_every", &options_.images_every);
    p.Get("image_offset", &options_.image_offset);
    p.Get("max_poses", &options_.max_poses);
    p.Get("ground_truth", &options_.ground_truth);
    p.Get("topic_prefix", &options_.topic_prefix);
    p.Get("start_delay_ms", &options_.start_delay_ms);
    p.Get("shutdown_when_done", &options_.shutdown_when_done);
    p.Get("loop", &options_.loop);
    if (!p.status().ok()) return p.status();
    std::string error;
    if (!options_.Check(&error)) return Status::Error(p.file() + ": component '" + name() + "': " + error);
    if (device_id().empty()) return Status::Error("sensor_sim '" + name() + "' needs a device_id");

    TrajectoryOptions topts;
    topts.metres_per_unit = options_.metres_per_unit;
    topts.walk_speed_mps = options_.walk_speed_mps;
    topts.min_interval_s = options_.min_pose_interval_s;
    std::optional<Trajectory> trajectory;
    if (!options_.map.empty()) {
      const fs::path path = ResolveFile(options_.map);
      const std::optional<core::Map> map = core::ReadMap(path, &error);
      if (!map) return Status::Error(path.string() + ": " + error);
      trajectory = TrajectoryFromMap(*map, topts, &error);
    } else if (!options_.align_to_map.empty()) {
      const fs::path path = ResolveFile(options_.align_to_map);
      const std::optional<core::Map> map = core::ReadMap(path, &error);
      if (!map) return Status::Error(path.string() + ": " + error);
      core::RobustAlignment alignment;
      trajectory = TrajectoryFromColmapModelInMap(ResolveFile(options_.colmap_model), *map, topts, &error, nullptr, &alignment);
      if (trajectory) {
        LogInfo("model aligned to the map on " + std::to_string(alignment.num_inliers) + " of " +
                std::to_string(alignment.inliers.size()) + " shared images (robust fit; the others are outliers)");
      }
    } else {
      trajectory = TrajectoryFromColmapModel(ResolveFile(options_.colmap_model), topts, &error);
    }
    if (!trajectory) return Status::Error("sensor_sim '" + name() + "': " + error);
    if (options_.max_poses > 0 && static_cast<size_t>(options_.max_poses) < trajectory->poses().size()) {
      std::vector<TrajectoryPose> first(trajectory->poses().begin(), trajectory->poses().begin() + options_.max_poses);
      // Built apart first: emplace would destroy *trajectory before reading its frame and cameras.
      Trajectory cut(std::move(first), trajectory->frame(), trajectory->source(), trajectory->scale_note(),
                     trajectory->cameras());
      trajectory = std::move(cut);
    }
    LogInfo("SIMULATED " + options_.kind + " along " + trajectory->source() + ": " +
            std::to_string(trajectory->poses().size()) + " poses, " + Fixed(trajectory->LengthM()) + " m, " +
            Fixed(trajectory->DurationS()) + " s; scale: " + trajectory->scale_note());
    SensorModel model;  // calibrated on ILC site1/F3 (README)
    if (options_.wifi_interval_s > 0.0) model.scan_interval_s = options_.wifi_interval_s;
    model.odometry_scale_error = options_.odometry_scale_error;
    if (std::string why; !model.Check(&why)) return Status::Error("sensor_sim '" + name() + "': " + why);
    const uint64_t seed = static_cast<uint64_t>(options_.seed);
    const uint64_t noise_seed = options_.noise_seed < 0 ? seed : static_cast<uint64_t>(options_.noise_seed);
    const DeviceKind kind = *DeviceKindFromName(options_.kind);
    const SimulatedWorld world(model, seed);
    if (options_.loop) {
      walk_.emplace(*trajectory, world, noise_seed, kind);
      trace_ = walk_->Lap(0, nullptr);
    } else {
      trace_ = SimulateTrace(*trajectory, world, noise_seed, kind);
    }
    cameras_ = trajectory->cameras();
    frame_ = trajectory->frame();
    // Which frames to publish, and their cameras.
    if (!options_.image_dir.empty()) {
      image_dir_ = ResolveFile(options_.image_dir);
      std::error_code ec;
      if (!fs::is_directory(image_dir_, ec)) return Status::Error("sensor_sim '" + name() + "': image_dir " + image_dir_.string() + " is not a folder");
      // trace_.images are the trajectory's framed poses, in order, with their stamps.
      image_cameras_.clear();
      size_t frame = 0, missing = 0;
      for (const TrajectoryPose& pose : trajectory->poses()) {
        if (pose.image_name.empty()) continue;
        const core::ImageRef& ref = trace_.images[frame];
        if (static_cast<int64_t>(frame++ % options_.images_every) != options_.image_offset) continue;
        if (!fs::exists(image_dir_ / pose.image_name, ec)) {
          ++missing;
          continue;
        }
        image_cameras_[ref.path] = pose.camera_id;
      }
      if (image_cameras_.empty()) {
        return Status::Error("sensor_sim '" + name() + "': none of the trajectory's images is in " + image_dir_.string());
      }
      if (missing > 0) LogWarn(std::to_string(missing) + " frames without an image file in " + image_dir_.string() + " skipped");
    }
    SelectImages();
    BuildEvents();
    first_ns_ = events_.empty() ? 0 : events_.front().stamp_ns;
    CreateWriters();
    LogInfo("trace: " + std::to_string(trace_.imu.size()) + " IMU, " + std::to_string(trace_.wifi.size()) +
            " WiFi scans, " + std::to_string(trace_.odometry.size()) + " odometry, " +
            std::to_string(published_images_.size()) + " images, " + std::to_string(trace_.waypoints.size()) +
            " ground-truth poses");
    return Status::Ok();
  }

  Status OnActivate() override {
    start_ = std::chrono::steady_clock::now() + std::chrono::milliseconds(options_.start_delay_ms);
    if (walk_ && lap_ != 0) {  // activated again after a run: from the start of the path
      trace_ = walk_->Lap(0, nullptr);
      SelectImages();
      BuildEvents();
    }
    next_ = 0;
    lap_ = 0;
    published_ = {};
    done_reported_ = false;
    StartTimer(std::chrono::milliseconds(2), [this] { Tick(); });
    return Status::Ok();
  }

  Status OnDeactivate() override {
    const Published& n = published_;
    LogInfo("published " + std::to_string(n.imu + n.magnetic + n.wifi + n.odometry + n.images + n.ground_truth) +
            " simulated samples over " + std::to_string(lap_ + 1) + " lap(s): " + std::to_string(n.imu) + " IMU, " +
            std::to_string(n.magnetic) + " magnetic, " + std::to_string(n.wifi) + " WiFi scans, " +
            std::to_string(n.odometry) + " odometry, " + std::to_string(n.images) + " images, " +
            std::to_string(n.ground_truth) + " ground truth");
    return Status::Ok();
  }

  Status OnCleanup() override {
    imu_writer_.reset();
    mag_writer_.reset();
    wifi_writer_.reset();
    odom_writer_.reset();
    image_writer_.reset();
    info_writer_.reset();
    gt_writer_.reset();
    events_.clear();
    trace_ = core::SensorTrace{};
    walk_.reset();
    return Status::Ok();
  }

 private:
  static std::string Fixed(double v) {
    char buf[32];
    std::snprintf(buf, sizeof(buf), "%.1f", v);
    return buf;
  }

  // The frames of the current lap to publish (those picked in Configure), in the lap's order.
  void SelectImages() {
    published_images_.clear();
    image_camera_.clear();
    for (const core::ImageRef& ref : trace_.images) {
      const auto it = image_cameras_.find(ref.path);
      if (it == image_cameras_.end()) continue;
      published_images_.push_back(ref);
      image_camera_.push_back(it->second);
    }
  }

  // Replaces the finished lap's samples with the next lap's; the odometry continues from the
  // last pose published.
  void StartNextLap() {
    const std::optional<core::OdometrySample> last_odometry =
        trace_.odometry.empty() ? std::nullopt : std::optional<core::OdometrySample>(trace_.odometry.back());
    ++lap_;
    trace_ = walk_->Lap(lap_, last_odometry ? &*last_odometry : nullptr);
    SelectImages();
    BuildEvents();
    next_ = 0;
    LogInfo("lap " + std::to_string(lap_) + (lap_ % 2 == 0 ? " (forward)" : " (reversed)") + " after " +
            std::to_string(published_.images) + " images, " + std::to_string(published_.wifi) + " WiFi scans, " +
            std::to_string(published_.odometry) + " odometry published");
  }

  void BuildEvents() {
    events_.clear();
    for (size_t i = 0; i < trace_.imu.size(); ++i) events_.push_back({trace_.imu[i].stamp_ns, EventKind::kImu, i});
    for (size_t i = 0; i < trace_.magnetic.size(); ++i) events_.push_back({trace_.magnetic[i].stamp_ns, EventKind::kMagnetic, i});
    for (size_t i = 0; i < trace_.wifi.size(); ++i) events_.push_back({trace_.wifi[i].stamp_ns, EventKind::kWifi, i});
    for (size_t i = 0; i < trace_.odometry.size(); ++i) events_.push_back({trace_.odometry[i].stamp_ns, EventKind::kOdometry, i});
    for (size_t i = 0; i < published_images_.size(); ++i) events_.push_back({published_images_[i].stamp_ns, EventKind::kImage, i});
    if (options_.ground_truth) {
      for (size_t i = 0; i < trace_.waypoints.size(); ++i) events_.push_back({trace_.waypoints[i].stamp_ns, EventKind::kGroundTruth, i});
    }
    std::stable_sort(events_.begin(), events_.end(), [](const Event& a, const Event& b) { return a.stamp_ns < b.stamp_ns; });
  }

  void CreateWriters() {
    auto& participant = this->participant();
    const std::string& dev = device_id();
    const std::string& prefix = options_.topic_prefix;
    imu_writer_.emplace(participant, runtime::RosTopicName(runtime::ImuTopic(prefix, dev)), runtime::QosProfile::Sensor(runtime::kSensorDepth));
    mag_writer_.emplace(participant, runtime::RosTopicName(runtime::MagneticTopic(prefix, dev)), runtime::QosProfile::Sensor(runtime::kSensorDepth));
    wifi_writer_.emplace(participant, runtime::RosTopicName(runtime::WifiTopic(prefix)), runtime::QosProfile::State(runtime::kWifiDepth));
    if (!trace_.odometry.empty()) {
      odom_writer_.emplace(participant, runtime::RosTopicName(runtime::OdometryTopic(prefix, dev)), runtime::QosProfile::State(runtime::kStateDepth));
    }
    if (!published_images_.empty()) {
      image_writer_.emplace(participant, runtime::RosTopicName(runtime::ImageTopic(prefix, dev)), runtime::QosProfile::State(runtime::kImageDepth));
      info_writer_.emplace(participant, runtime::RosTopicName(runtime::CameraInfoTopic(prefix, dev)), runtime::QosProfile::State(runtime::kStateDepth));
    }
    if (options_.ground_truth) {
      gt_writer_.emplace(participant, runtime::RosTopicName(runtime::GroundTruthTopic(prefix, dev)), runtime::QosProfile::State(runtime::kStateDepth));
    }
  }

  void Tick() {
    const double now_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    if (now_s < 0.0) return;
    // Stamps are relative to lap 0's first sample, so a later lap is due at its shifted stamps.
    for (;;) {
      while (next_ < events_.size() && (events_[next_].stamp_ns - first_ns_) * 1e-9 / options_.speed <= now_s) {
        Publish(events_[next_++]);
      }
      if (next_ < events_.size() || !walk_) break;
      StartNextLap();
    }
    if (next_ == events_.size() && !done_reported_) {
      done_reported_ = true;
      LogInfo("simulation finished: " + std::to_string(next_) + " samples");
      if (options_.shutdown_when_done) RequestShutdown("simulation of " + name() + " finished");
    }
  }

  std::string FrameId(const char* sensor) const { return device_id() + "/" + sensor + "/simulated"; }

  void Publish(const Event& e) {
    switch (e.kind) {
      case EventKind::kImu: return PublishImu(trace_.imu[e.index]);
      case EventKind::kMagnetic: return PublishMagnetic(trace_.magnetic[e.index]);
      case EventKind::kWifi: return PublishWifi(trace_.wifi[e.index]);
      case EventKind::kOdometry: return PublishOdometry(trace_.odometry[e.index]);
      case EventKind::kImage: return PublishImage(e.index);
      case EventKind::kGroundTruth: return PublishGroundTruth(trace_.waypoints[e.index]);
    }
  }

  void PublishImu(const core::ImuSample& s) {
    const std::string frame = FrameId("imu");
    published_.imu += imu_writer_->Write(sensing::ImuMessage(s, frame));
  }

  void PublishMagnetic(const core::MagneticSample& s) {
    const std::string frame = FrameId("magnetometer");
    published_.magnetic += mag_writer_->Write(sensing::MagneticMessage(s, frame));
  }

  void PublishWifi(const core::WifiScan& scan) {
    const std::string frame = FrameId("wifi");
    std::vector<emloc_msg_dds__WifiReading_> readings;
    bool truncated = false;
    published_.wifi += wifi_writer_->Write(sensing::WifiMessage(scan, device_id(), frame, &readings, &truncated));
  }

  void PublishOdometry(const core::OdometrySample& s) {
    const std::string frame = device_id() + "/odom/simulated";
    const std::string child = device_id() + "/base_link";
    nav_msgs_msg_dds__Odometry_ msg = sensing::OdometryMessage(s, frame, child);
    // Dead-reckoned: unknown absolute accuracy, stated large; planar only.
    const Eigen::Matrix<double, 6, 6> cov = SimulatedOdometryCovariance();
    for (int i = 0; i < 36; ++i) msg.pose.covariance[i] = cov(i / 6, i % 6);
    published_.odometry += odom_writer_->Write(msg);
  }

  void PublishImage(size_t i) {
    const core::ImageRef& ref = published_images_[i];
    std::ifstream file(image_dir_ / ref.path, std::ios::binary);
    std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(file)), std::istreambuf_iterator<char>());
    if (bytes.empty()) {
      LogWarn("cannot read image " + (image_dir_ / ref.path).string() + "; skipped");
      return;
    }
    const std::string frame = FrameId("camera");
    const sensor_msgs_msg_dds__CompressedImage_ msg = sensing::CompressedImageMessage(ref.stamp_ns, bytes, frame);
    // CameraInfo first, so a subscriber has the intrinsics when the frame arrives.
    const uint32_t camera_id = image_camera_[i];
    const auto cam = std::find_if(cameras_.begin(), cameras_.end(), [&](const core::Camera& c) { return c.camera_id == camera_id; });
    if (cam != cameras_.end()) {
      // COLMAP's pixel centres at 0.5 become ROS's at 0 (core::ToRosCamera).
      const core::RosCamera ros = core::ToRosCamera(*cam);
      info_writer_->Write(sensing::CameraInfoMessage(ref.stamp_ns, ros, frame));
    }
    published_.images += image_writer_->Write(msg);
  }

  void PublishGroundTruth(const core::Waypoint& w) {
    geometry_msgs_msg_dds__PoseWithCovarianceStamped_ msg{};
    std::string frame = "map/simulated";
    msg.header.stamp = runtime::ToRosTime(w.stamp_ns);
    msg.header.frame_id = frame.data();
    const double h = w.heading_rad.value_or(0.0);
    if (options_.ground_truth_frame == "world") {
      // The camera centre in the world frame (floor position at the camera's height); the heading
      // rotates about the floor's up.
      const Eigen::Vector3d p = frame_.ToWorld(Eigen::Vector3d(w.position_m.x(), w.position_m.y(), w.height_m.value_or(0.0)));
      const Eigen::Quaterniond q(frame_.floor_from_world_rotation.transpose() *
                                 Eigen::AngleAxisd(h, Eigen::Vector3d::UnitZ()).toRotationMatrix());
      msg.pose.pose.position = {p.x(), p.y(), p.z()};
      msg.pose.pose.orientation = {q.x(), q.y(), q.z(), q.w()};
    } else {
      msg.pose.pose.position = {w.position_m.x(), w.position_m.y(), 0.0};
      msg.pose.pose.orientation = {0.0, 0.0, std::sin(0.5 * h), std::cos(0.5 * h)};
    }
    // Exact (it is the simulated truth): tiny variances; roll/pitch not simulated.
    const double var[6] = {1e-6, 1e-6, 1e6, 1e6, 1e6, w.heading_rad ? 1e-6 : 1e6};
    for (int i = 0; i < 6; ++i) msg.pose.covariance[i * 6 + i] = var[i];
    published_.ground_truth += gt_writer_->Write(msg);
  }

  // Samples DDS accepted, per stream, over all laps (Tick's thread only; read after the timers
  // stopped).
  struct Published {
    uint64_t imu = 0, magnetic = 0, wifi = 0, odometry = 0, images = 0, ground_truth = 0;
  };

  SensorSimOptions options_;
  std::optional<BackAndForthWalk> walk_;  // with loop: both directions, simulated once
  core::SensorTrace trace_;               // the current lap's samples
  std::vector<core::Camera> cameras_;
  core::HorizontalFrame frame_;  // the trajectory's floor frame (world ground truth)
  fs::path image_dir_;
  std::map<std::string, uint32_t> image_cameras_;  // frames to publish -> their camera
  std::vector<core::ImageRef> published_images_;  // the current lap's, in its order
  std::vector<uint32_t> image_camera_;
  std::vector<Event> events_;
  int64_t first_ns_ = 0;
  size_t next_ = 0;
  size_t lap_ = 0;
  Published published_;
  std::optional<runtime::Writer<sensor_msgs_msg_dds__Imu_>> imu_writer_;
  std::optional<runtime::Writer<sensor_msgs_msg_dds__MagneticField_>> mag_writer_;
  std::optional<runtime::Writer<emloc_msg_dds__WifiScan_>> wifi_writer_;
  std::optional<runtime::Writer<nav_msgs_msg_dds__Odometry_>> odom_writer_;
  std::optional<runtime::Writer<sensor_msgs_msg_dds__CompressedImage_>> image_writer_;
  std::optional<runtime::Writer<sensor_msgs_msg_dds__CameraInfo_>> info_writer_;
  std::optional<runtime::Writer<geometry_msgs_msg_dds__PoseWithCovarianceStamped_>> gt_writer_;
  std::chrono::steady_clock::time_point start_;
  bool done_reported_ = false;
};

}  // namespace
}  // namespace emloc::simulation

EMLOC_REGISTER_COMPONENT(emloc::simulation::SensorSim, "sensor_sim")
