// sensor_recorder: records one device's topics into a session folder (session_writer.h): the
// trace (TRACE_FORMAT.md, version 2) appended and flushed every flush_period_ms, the camera
// frames as files, and summary.json at the end (counts, gaps, dropped samples). A thin adapter:
// the samples pass the runtime's validation (invalid ones are counted per stream), are converted
// by sensor_messages.h and written by emloc::sensing::SessionWriter. A recorder that is killed
// leaves a session that reads up to its last flush (no summary.json then).
//
// Parameters:
//   out_dir              the session folder (required; created; one that already holds a
//                        session is refused, never appended to or overwritten)
//   topic_prefix         default "emloc" (components/runtime/topic_names.h)
//   imu, magnetic, wifi, images, camera_info, odometry, ground_truth
//                        streams to record (default all true)
//   flush_period_ms      how often the trace is flushed to disk (default 2000, 100-60000)
//   max_buffer_kib       records held between flushes before an early flush (default 8192)
//   report_period_ms     progress line period (default 5000; 0 = none)
//   shutdown_when_idle_s end the launch once samples came and then none for this long
//                        (default 0 = never)
//
// The device is the component's device_id; WiFi scans of other devices are ignored.

#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <mutex>
#include <optional>
#include <sstream>

#include "emloc/core/format.h"
#include "emloc/runtime/component.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/registry.h"
#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/runtime/topic_types.h"
#include "emloc/sensing/sensor_messages.h"
#include "emloc/sensing/session_writer.h"
#include "emloc.h"
#include "geometry_msgs.h"
#include "nav_msgs.h"
#include "sensor_msgs.h"

namespace emloc::sensing {
namespace {

namespace fs = std::filesystem;
using runtime::Status;
using Clock = std::chrono::steady_clock;

// Reader queue depths: 10 s of a 100 Hz IMU, 100 s of 2 Hz state streams, 32 frames (a few MB).
constexpr int kRecorderSensorDepth = 1000;
constexpr int kRecorderStateDepth = 200;
constexpr int kRecorderImageDepth = 32;

struct SensorRecorderOptions {
  std::string out_dir;
  std::string topic_prefix = runtime::kDefaultTopicPrefix;
  bool imu = true, magnetic = true, wifi = true, images = true, camera_info = true, odometry = true,
       ground_truth = true;
  int64_t flush_period_ms = 2000;
  int64_t max_buffer_kib = 8192;
  int64_t report_period_ms = 5000;
  double shutdown_when_idle_s = 0.0;

  bool Check(std::string* error) const {
    if (out_dir.empty()) {
      *error = "out_dir must name the session folder";
      return false;
    }
    if (flush_period_ms < 100 || flush_period_ms > 60000) {
      *error = "flush_period_ms must be in [100, 60000]";
      return false;
    }
    if (max_buffer_kib < 64 || max_buffer_kib > 1024 * 1024) {
      *error = "max_buffer_kib must be in [64, 1048576]";
      return false;
    }
    if (report_period_ms < 0) {
      *error = "report_period_ms must be >= 0";
      return false;
    }
    if (!std::isfinite(shutdown_when_idle_s) || shutdown_when_idle_s < 0.0) {
      *error = "shutdown_when_idle_s must be >= 0";
      return false;
    }
    if (!(imu || magnetic || wifi || images || camera_info || odometry || ground_truth)) {
      *error = "no stream to record";
      return false;
    }
    return true;
  }
};

class SensorRecorder : public runtime::Component {
 public:
  using Component::Component;

 protected:
  Status OnConfigure() override {
    auto& p = parameters();
    p.Require("out_dir", &options_.out_dir);
    p.Get("topic_prefix", &options_.topic_prefix);
    p.Get("imu", &options_.imu);
    p.Get("magnetic", &options_.magnetic);
    p.Get("wifi", &options_.wifi);
    p.Get("images", &options_.images);
    p.Get("camera_info", &options_.camera_info);
    p.Get("odometry", &options_.odometry);
    p.Get("ground_truth", &options_.ground_truth);
    p.Get("flush_period_ms", &options_.flush_period_ms);
    p.Get("max_buffer_kib", &options_.max_buffer_kib);
    p.Get("report_period_ms", &options_.report_period_ms);
    p.Get("shutdown_when_idle_s", &options_.shutdown_when_idle_s);
    if (!p.status().ok()) return p.status();
    std::string error;
    if (!options_.Check(&error)) return Status::Error(p.file() + ": component '" + name() + "': " + error);
    if (device_id().empty()) return Status::Error("sensor_recorder '" + name() + "' needs a device_id");
    // Relative to the working directory (a new folder is not looked up beside the launch file).
    out_dir_ = fs::absolute(options_.out_dir);
    if (fs::exists(out_dir_ / kSessionTraceFile)) {
      return Status::Error(out_dir_.string() + ": already holds a recorded session (" + kSessionTraceFile +
                           "); choose another out_dir");
    }
    return Status::Ok();
  }

  // The session starts here: the readers come up with it and go with it in OnDeactivate, so
  // nothing arrives after the summary.
  Status OnActivate() override {
    invalid_ = {};
    SessionWriterOptions writer_options;
    writer_options.max_buffer_bytes = static_cast<size_t>(options_.max_buffer_kib) * 1024;
    std::string error;
    writer_ = SessionWriter::Create(out_dir_, device_id(), writer_options, &error);
    if (!writer_) return Status::Error(error);
    try {
      CreateReaders();
    } catch (const std::exception& e) {
      DestroyReaders();
      writer_.reset();
      return Status::Error(std::string("sensor_recorder: ") + e.what());
    }
    started_ = Clock::now();
    StartTimer(std::chrono::milliseconds(options_.flush_period_ms), [this] { FlushTrace(); });
    if (options_.report_period_ms > 0) {
      StartTimer(std::chrono::milliseconds(options_.report_period_ms), [this] { LogInfo("recording: " + Counts()); });
    }
    if (options_.shutdown_when_idle_s > 0.0) StartTimer(std::chrono::milliseconds(100), [this] { CheckIdle(); });
    LogInfo("recording device '" + device_id() + "' into " + out_dir_.string());
    return Status::Ok();
  }

  Status OnDeactivate() override {
    StopTimers();
    DestroyReaders();  // joins the reader threads (no Add after this), keeping their counts
    if (!writer_) return Status::Ok();
    for (size_t i = 0; i < kNumSessionStreams; ++i) writer_->SetInvalid(static_cast<SessionStream>(i), invalid_[i]);
    core::Json extra;
    extra["device_id"] = device_id();
    extra["topic_prefix"] = options_.topic_prefix;
    extra["recorded_s"] = core::Real(std::chrono::duration<double>(Clock::now() - started_).count());
    extra["simulated_samples"] = simulated_samples_.load();
    std::string error;
    const bool finished = writer_->Finish(extra, &error);
    LogInfo("session " + out_dir_.string() + ": " + Counts());
    writer_.reset();
    if (!finished) return Status::Error("sensor_recorder: " + error);
    return Status::Ok();
  }

  Status OnCleanup() override {
    DestroyReaders();
    writer_.reset();
    return Status::Ok();
  }

 private:
  void CreateReaders() {
    auto& participant = this->participant();
    const std::string& dev = device_id();
    const std::string& prefix = options_.topic_prefix;
    runtime::ReaderOptions own;
    own.dispatch = runtime::Dispatch::kOwnThread;  // disk writes never run on Cyclone's threads
    // The publishers' QoS (a reliable reader would not match a best-effort IMU), with deeper
    // queues than a live consumer's: a recorder wants every sample, not the newest, and a disk
    // that stalls for a moment must not cost any.
    const auto sensor = runtime::QosProfile::Sensor(kRecorderSensorDepth);
    const auto state = runtime::QosProfile::State(kRecorderStateDepth);
    if (options_.imu) {
      imu_reader_.emplace(participant, runtime::RosTopicName(runtime::ImuTopic(prefix, dev)), sensor,
                          [this](const sensor_msgs_msg_dds__Imu_& m, const dds_sample_info_t&) {
                            Arrived(m.header.frame_id);
                            writer_->Add(ImuSampleFrom(m));
                          }, own);
    }
    if (options_.magnetic) {
      mag_reader_.emplace(participant, runtime::RosTopicName(runtime::MagneticTopic(prefix, dev)), sensor,
                          [this](const sensor_msgs_msg_dds__MagneticField_& m, const dds_sample_info_t&) {
                            Arrived(m.header.frame_id);
                            writer_->Add(MagneticSampleFrom(m));
                          }, own);
    }
    if (options_.wifi) {
      wifi_reader_.emplace(participant, runtime::RosTopicName(runtime::WifiTopic(prefix)),
                           state,
                           [this](const emloc_msg_dds__WifiScan_& m, const dds_sample_info_t&) {
                             if (device_id() != m.device_id) return;  // another device's scan
                             Arrived(m.header.frame_id);
                             writer_->Add(WifiScanFrom(m));
                           }, own);
    }
    if (options_.images) {
      image_reader_.emplace(participant, runtime::RosTopicName(runtime::ImageTopic(prefix, dev)),
                            runtime::QosProfile::State(kRecorderImageDepth),
                            [this](const sensor_msgs_msg_dds__CompressedImage_& m, const dds_sample_info_t&) {
                              Arrived(m.header.frame_id);
                              std::string why;
                              if (!writer_->AddImage(runtime::FromRosTime(m.header.stamp), m.data._buffer,
                                                     m.data._length, &why)) {
                                LogWarn("image dropped: " + why);
                              }
                            }, own);
    }
    if (options_.camera_info) {
      info_reader_.emplace(participant, runtime::RosTopicName(runtime::CameraInfoTopic(prefix, dev)), state,
                           [this](const sensor_msgs_msg_dds__CameraInfo_& m, const dds_sample_info_t&) {
                             Arrived(m.header.frame_id);
                             writer_->Add(CameraInfoFrom(m));
                           }, own);
    }
    if (options_.odometry) {
      odom_reader_.emplace(participant, runtime::RosTopicName(runtime::OdometryTopic(prefix, dev)), state,
                           [this](const nav_msgs_msg_dds__Odometry_& m, const dds_sample_info_t&) {
                             Arrived(m.header.frame_id);
                             writer_->Add(OdometrySampleFrom(m));
                           }, own);
    }
    if (options_.ground_truth) {
      gt_reader_.emplace(participant, runtime::RosTopicName(runtime::GroundTruthTopic(prefix, dev)), state,
                         [this](const geometry_msgs_msg_dds__PoseWithCovarianceStamped_& m,
                                const dds_sample_info_t&) {
                           Arrived(m.header.frame_id);
                           writer_->Add(WaypointFrom(m));
                         }, own);
    }
  }

  // Each reader's samples dropped by the runtime's validation, kept in invalid_ before it goes.
  void DestroyReaders() {
    const auto keep = [this](SessionStream stream, const auto& reader) {
      if (reader) invalid_[static_cast<size_t>(stream)] = reader->stats().invalid;
    };
    keep(SessionStream::kImu, imu_reader_);
    keep(SessionStream::kMagnetic, mag_reader_);
    keep(SessionStream::kWifi, wifi_reader_);
    keep(SessionStream::kImage, image_reader_);
    keep(SessionStream::kCameraInfo, info_reader_);
    keep(SessionStream::kOdometry, odom_reader_);
    keep(SessionStream::kGroundTruth, gt_reader_);
    imu_reader_.reset();
    mag_reader_.reset();
    wifi_reader_.reset();
    image_reader_.reset();
    info_reader_.reset();
    odom_reader_.reset();
    gt_reader_.reset();
  }

  // Every sample: when it came (for the idle shutdown), and whether its frame says simulated
  // (sensor_sim marks every stream so): the summary tells a simulated session from a real one.
  void Arrived(const char* frame_id) {
    last_arrival_ns_ = std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch()).count();
    if (frame_id != nullptr && std::string(frame_id).find("simulated") != std::string::npos) ++simulated_samples_;
  }

  void FlushTrace() {
    std::string error;
    if (!writer_->Flush(&error)) LogWarn("cannot flush the trace: " + error);
  }

  void CheckIdle() {
    const int64_t last = last_arrival_ns_.load();
    if (last == 0 || shutdown_requested_) return;
    const int64_t now = std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch()).count();
    if ((now - last) * 1e-9 < options_.shutdown_when_idle_s) return;
    shutdown_requested_ = true;
    RequestShutdown("no sample for " + core::Num(options_.shutdown_when_idle_s) + " s: recording of '" +
                    device_id() + "' ends");
  }

  // "imu 120, magnetic 60, ... (dropped 0, invalid 0)".
  std::string Counts() const {
    std::ostringstream out;
    uint64_t dropped = 0, invalid = 0;
    for (size_t i = 0; i < kNumSessionStreams; ++i) {
      const auto stream = static_cast<SessionStream>(i);
      const StreamSummary s = writer_->Summary(stream);
      dropped += s.dropped;
      invalid += s.invalid;
      out << (i ? ", " : "") << SessionStreamName(stream) << " " << s.recorded;
    }
    out << " (dropped " << dropped << ", invalid " << invalid << ")";
    return out.str();
  }

  SensorRecorderOptions options_;
  fs::path out_dir_;
  std::unique_ptr<SessionWriter> writer_;  // thread-safe; set before the readers, reset after
  std::array<uint64_t, kNumSessionStreams> invalid_{};  // DestroyReaders' copy of the readers' counts
  std::atomic<int64_t> last_arrival_ns_{0};
  std::atomic<uint64_t> simulated_samples_{0};
  bool shutdown_requested_ = false;  // CheckIdle's timer thread only
  Clock::time_point started_;
  std::optional<runtime::Reader<sensor_msgs_msg_dds__Imu_>> imu_reader_;
  std::optional<runtime::Reader<sensor_msgs_msg_dds__MagneticField_>> mag_reader_;
  std::optional<runtime::Reader<emloc_msg_dds__WifiScan_>> wifi_reader_;
  std::optional<runtime::Reader<sensor_msgs_msg_dds__CompressedImage_>> image_reader_;
  std::optional<runtime::Reader<sensor_msgs_msg_dds__CameraInfo_>> info_reader_;
  std::optional<runtime::Reader<nav_msgs_msg_dds__Odometry_>> odom_reader_;
  std::optional<runtime::Reader<geometry_msgs_msg_dds__PoseWithCovarianceStamped_>> gt_reader_;
};

}  // namespace
}  // namespace emloc::sensing

EMLOC_REGISTER_COMPONENT(emloc::sensing::SensorRecorder, "sensor_recorder")
