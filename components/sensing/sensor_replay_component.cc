// sensor_replay: publishes a recorded trace (an ILC path file or an .emtrace) as one device, in
// real time or faster. A thin adapter: the reader and the player are
// emloc::sensing; this file converts their records to DDS samples.
//
// Parameters:
//   file               ILC path file, plain or .gz, or a .emtrace (TRACE_FORMAT.md) (required; relative paths are
//                      tried against the working directory, then the launch file's)
//   speed              replay speed, 1 = real time (default 1)
//   topic_prefix       default "emloc" (topics in components/runtime/topic_names.h)
//   imu, magnetic, wifi, ground_truth, odometry, images
//                      streams to publish (default all true); images: a .emtrace's IMAGE records
//                      as sensor_msgs/CompressedImage (the file's bytes, JPEG or PNG; paths
//                      relative to the trace's folder) with its CAMINFO records as CameraInfo, so
//                      a session the sensor_recorder wrote replays as it was recorded
//   start_delay_ms     wait before the first sample so subscribers can match (default 500)
//   shutdown_when_done end the launch after the last sample (default false)

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <memory>
#include <mutex>
#include <optional>

#include "emloc/runtime/component.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/registry.h"
#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/runtime/topic_types.h"
#include "emloc/sensing/ilc_reader.h"
#include "emloc/sensing/sensor_messages.h"
#include "emloc/sensing/sensor_topics.h"
#include "emloc/sensing/trace_format.h"
#include "emloc/sensing/trace_player.h"
#include "emloc.h"
#include "geometry_msgs.h"
#include "nav_msgs.h"
#include "sensor_msgs.h"

namespace emloc::sensing {
namespace {

namespace fs = std::filesystem;
using runtime::Status;

struct SensorReplayOptions {
  std::string file;                   // ILC path file to replay
  std::string topic_prefix = "emloc";  // ROS 2 namespace of the topics
  TracePlayerOptions player;          // speed and streams
  int64_t start_delay_ms = 500;       // time for subscribers to match first
  bool shutdown_when_done = false;    // end the launch after the last sample

  bool Check(std::string* error) const {
    if (file.empty()) {
      *error = "file must name a trace file";
      return false;
    }
    if (start_delay_ms < 0 || start_delay_ms > 60000) {
      *error = "start_delay_ms must be in [0, 60000]";
      return false;
    }
    return player.Check(error);
  }
};

class SensorReplay : public runtime::Component {
 public:
  using Component::Component;

 protected:
  Status OnConfigure() override {
    auto& p = parameters();
    p.Require("file", &options_.file);
    p.Get("topic_prefix", &options_.topic_prefix);
    p.Get("speed", &options_.player.speed);
    p.Get("imu", &options_.player.imu);
    p.Get("magnetic", &options_.player.magnetic);
    p.Get("wifi", &options_.player.wifi);
    p.Get("ground_truth", &options_.player.waypoints);
    p.Get("odometry", &options_.player.odometry);
    p.Get("images", &options_.player.images);
    p.Get("start_delay_ms", &options_.start_delay_ms);
    p.Get("shutdown_when_done", &options_.shutdown_when_done);
    if (!p.status().ok()) return p.status();
    std::string error;
    if (!options_.Check(&error)) return Status::Error(p.file() + ": component '" + name() + "': " + error);
    if (device_id().empty()) return Status::Error("sensor_replay '" + name() + "' needs a device_id");

    const fs::path path = ResolveFile(options_.file);
    // The project's own format (.emtrace, TRACE_FORMAT.md) or an ILC path file (plain or .gz).
    const bool emtrace = path.extension() == ".emtrace";
    if (!(emtrace ? ReadTraceFile(path, &trace_, &error) : ReadIlcPathFile(path, &trace_, &error))) {
      return Status::Error(error);
    }
    trace_dir_ = path.parent_path();
    if (options_.player.images) {
      size_t missing = 0;
      std::error_code ec;
      for (const core::ImageRef& image : trace_.images) missing += !fs::exists(ImagePath(image), ec);
      if (missing > 0) {
        LogWarn(std::to_string(missing) + " of " + std::to_string(trace_.images.size()) +
                " image files are missing; they are skipped");
      }
    }
    if (trace_.Empty()) return Status::Error(path.string() + ": no usable records");
    for (const auto& problem : trace_.stats.problems) LogWarn(problem);
    player_ = std::make_unique<TracePlayer>(trace_, options_.player);

    auto& participant = this->participant();
    const std::string& dev = device_id();
    const std::string& prefix = options_.topic_prefix;
    imu_writer_.emplace(participant, runtime::RosTopicName(ImuTopic(prefix, dev)),
                        runtime::QosProfile::Sensor(kSensorDepth));
    mag_writer_.emplace(participant, runtime::RosTopicName(MagneticTopic(prefix, dev)),
                        runtime::QosProfile::Sensor(kSensorDepth));
    gt_writer_.emplace(participant, runtime::RosTopicName(GroundTruthTopic(prefix, dev)),
                       runtime::QosProfile::State(10));
    wifi_writer_.emplace(participant, runtime::RosTopicName(WifiTopic(prefix)),
                         runtime::QosProfile::State(kWifiDepth));
    if (options_.player.odometry && !trace_.odometry.empty()) {
      odom_writer_.emplace(participant, runtime::RosTopicName(runtime::OdometryTopic(prefix, dev)),
                           runtime::QosProfile::State(runtime::kStateDepth));
    }
    if (options_.player.images && !trace_.images.empty()) {
      image_writer_.emplace(participant, runtime::RosTopicName(runtime::ImageTopic(prefix, dev)),
                            runtime::QosProfile::State(runtime::kImageDepth));
      info_writer_.emplace(participant, runtime::RosTopicName(runtime::CameraInfoTopic(prefix, dev)),
                           runtime::QosProfile::State(runtime::kStateDepth));
    }
    LogInfo("loaded " + path.filename().string() + ": " + std::to_string(trace_.imu.size()) +
            " IMU, " + std::to_string(trace_.magnetic.size()) + " magnetometer, " +
            std::to_string(trace_.wifi.size()) + " WiFi scans, " +
            std::to_string(trace_.waypoints.size()) + " waypoints, " +
            std::to_string(trace_.odometry.size()) + " odometry, " + std::to_string(trace_.images.size()) +
            " images; " +
            FormatSeconds(player_->DurationSeconds()) + " at speed " +
            FormatSeconds(options_.player.speed).substr(0, 4));
    return Status::Ok();
  }

  Status OnActivate() override {
    start_ = std::chrono::steady_clock::now() + std::chrono::milliseconds(options_.start_delay_ms);
    done_reported_ = false;
    images_skipped_ = 0;
    StartTimer(std::chrono::milliseconds(2), [this] { Tick(); });
    return Status::Ok();
  }

  Status OnDeactivate() override {
    LogInfo("published " + std::to_string(player_->Played() - images_skipped_) + " of " +
            std::to_string(player_->events().size()) + " samples" +
            (images_skipped_ ? " (" + std::to_string(images_skipped_) + " image files missing or unreadable)" : ""));
    return Status::Ok();
  }

  Status OnCleanup() override {
    imu_writer_.reset();
    mag_writer_.reset();
    gt_writer_.reset();
    wifi_writer_.reset();
    odom_writer_.reset();
    image_writer_.reset();
    info_writer_.reset();
    player_.reset();
    trace_ = core::SensorTrace{};
    return Status::Ok();
  }

 private:
  static std::string FormatSeconds(double s) {
    char buf[32];
    std::snprintf(buf, sizeof(buf), "%.1f s", s);
    return buf;
  }

  void Tick() {
    const double now_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    if (now_s < 0.0) return;
    while (!player_->Done() && player_->DueSeconds(player_->Peek()) <= now_s) {
      Publish(player_->Pop());
    }
    if (player_->Done() && !done_reported_) {
      done_reported_ = true;
      LogInfo("replay finished: " + std::to_string(player_->Played()) + " samples");
      if (options_.shutdown_when_done) RequestShutdown("replay of " + name() + " finished");
    }
  }

  std::string FrameId(const char* sensor) const { return device_id() + "/" + sensor; }

  void Publish(const TraceEvent& event) {
    switch (event.kind) {
      case TraceEventKind::kImu: return PublishImu(trace_.imu[event.index]);
      case TraceEventKind::kMagnetic: return PublishMagnetic(trace_.magnetic[event.index]);
      case TraceEventKind::kWifi: return PublishWifi(trace_.wifi[event.index]);
      case TraceEventKind::kWaypoint: return PublishWaypoint(trace_.waypoints[event.index]);
      case TraceEventKind::kOdometry: return PublishOdometry(trace_.odometry[event.index]);
      case TraceEventKind::kCameraInfo: return PublishCameraInfo(trace_.camera_info[event.index]);
      case TraceEventKind::kImage: return PublishImage(trace_.images[event.index]);
    }
  }

  fs::path ImagePath(const core::ImageRef& image) const {
    const fs::path p(image.path);
    return p.is_absolute() ? p : trace_dir_ / p;
  }

  void PublishOdometry(const core::OdometrySample& s) {
    const std::string frame = FrameId("odom");
    const std::string child = device_id() + "/base_link";
    odom_writer_->Write(OdometryMessage(s, frame, child));
  }

  void PublishCameraInfo(const core::CameraInfoSample& s) {
    const std::string frame = FrameId("camera");
    info_writer_->Write(CameraInfoMessage(s.stamp_ns, s.camera, frame));
  }

  // The frame's bytes as they are stored; a missing or unreadable file is skipped (counted in
  // the configure warning).
  void PublishImage(const core::ImageRef& image) {
    std::ifstream file(ImagePath(image), std::ios::binary);
    std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(file)), std::istreambuf_iterator<char>());
    if (bytes.empty()) {
      ++images_skipped_;
      return;
    }
    const std::string frame = FrameId("camera");
    image_writer_->Write(CompressedImageMessage(image.stamp_ns, bytes, frame));
  }

  void PublishImu(const core::ImuSample& s) {
    const std::string frame = FrameId("imu");
    imu_writer_->Write(ImuMessage(s, frame));
  }

  void PublishMagnetic(const core::MagneticSample& s) {
    const std::string frame = FrameId("magnetometer");
    mag_writer_->Write(MagneticMessage(s, frame));
  }

  void PublishWifi(const core::WifiScan& scan) {
    const std::string frame = FrameId("wifi");
    std::vector<emloc_msg_dds__WifiReading_> readings;
    bool truncated = false;
    const emloc_msg_dds__WifiScan_ msg = WifiMessage(scan, device_id(), frame, &readings, &truncated);
    if (truncated) {
      LogWarn("scan with " + std::to_string(scan.observations.size()) + " APs truncated to " +
              std::to_string(readings.size()));
    }
    wifi_writer_->Write(msg);
  }

  void PublishWaypoint(const core::Waypoint& w) {
    geometry_msgs_msg_dds__PoseWithCovarianceStamped_ msg{};
    std::string frame = "map";
    msg.header.stamp = runtime::ToRosTime(w.stamp_ns);
    msg.header.frame_id = frame.data();
    msg.pose.pose.position = {w.position_m.x(), w.position_m.y(), 0.0};
    msg.pose.pose.orientation = {0.0, 0.0, 0.0, 1.0};
    // Surveyed waypoints: ~0.1 m horizontal; height and orientation unknown.
    const double var[6] = {0.01, 0.01, 1e6, 1e6, 1e6, 1e6};
    for (int i = 0; i < 6; ++i) msg.pose.covariance[i * 6 + i] = var[i];
    gt_writer_->Write(msg);
  }

  SensorReplayOptions options_;
  core::SensorTrace trace_;
  std::unique_ptr<TracePlayer> player_;
  std::optional<runtime::Writer<sensor_msgs_msg_dds__Imu_>> imu_writer_;
  std::optional<runtime::Writer<sensor_msgs_msg_dds__MagneticField_>> mag_writer_;
  std::optional<runtime::Writer<geometry_msgs_msg_dds__PoseWithCovarianceStamped_>> gt_writer_;
  std::optional<runtime::Writer<emloc_msg_dds__WifiScan_>> wifi_writer_;
  std::optional<runtime::Writer<nav_msgs_msg_dds__Odometry_>> odom_writer_;
  std::optional<runtime::Writer<sensor_msgs_msg_dds__CompressedImage_>> image_writer_;
  std::optional<runtime::Writer<sensor_msgs_msg_dds__CameraInfo_>> info_writer_;
  fs::path trace_dir_;  // image paths are relative to it
  size_t images_skipped_ = 0;  // the timer thread's; read after it stopped
  std::chrono::steady_clock::time_point start_;
  bool done_reported_ = false;
};

}  // namespace
}  // namespace emloc::sensing

EMLOC_REGISTER_COMPONENT(emloc::sensing::SensorReplay, "sensor_replay")
