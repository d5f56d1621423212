// pdr: pedestrian dead reckoning of one device over DDS. A thin adapter over
// emloc::odometry::Pdr (step detector, step length l = alpha f + b, heading).
//
// Reads   <prefix>/<device>/imu             sensor_msgs/Imu
//         <prefix>/<device>/magnetic_field  sensor_msgs/MagneticField
// Writes  <prefix>/steps                    emloc/StepEvent (key device_id), one per step
//
// Parameters:
//   topic_prefix        default "emloc"
//   alpha_m_per_hz, b_m step-length model (defaults: odometry::StepLengthModel)
//   map_from_north_deg  map heading = east-north-up heading + this (default 0)
//   calibration_walks   list of ILC path files or folders of them, with ground truth: alpha, b
//                       and map_from_north are calibrated on them at configure
//                       (odometry::CalibratePdr, as emloc_eval sidechannel does), replacing the
//                       three values above
//   step_length_sigma_m, heading_sigma_rad   go into each StepEvent's covariance
//
// Samples older than the newest of their stream are dropped with a rate-limited log line (the
// step detector needs time order); invalid samples are dropped by the Reader (validate.h). A
// device clock that jumps back (odometry::SampleOrder: three samples in a row more than 10 s
// behind) restarts the PDR on the new clock, so steps go on with the device's stamps (the
// localizer re-bases them with the device's other streams).

#include <cstdio>
#include <filesystem>
#include <mutex>
#include <optional>

#include "emloc/odometry/pdr.h"
#include "emloc/odometry/sample_order.h"
#include "emloc/runtime/component.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/registry.h"
#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/runtime/topic_types.h"
#include "emloc/sensing/ilc_reader.h"
#include "emloc/sensing/sensor_messages.h"
#include "emloc/sidechannel/floor_protocol.h"
#include "emloc.h"
#include "sensor_msgs.h"

namespace emloc::odometry {
namespace {

namespace fs = std::filesystem;
using runtime::Status;

constexpr double kDegToRad = M_PI / 180.0;

class PdrComponent : public runtime::Component {
 public:
  using Component::Component;

 protected:
  Status OnConfigure() override {
    auto& p = parameters();
    double map_from_north_deg = 0.0;
    std::vector<std::string> walks;
    p.Get("topic_prefix", &prefix_);
    p.Get("alpha_m_per_hz", &options_.step_length.alpha_m_per_hz);
    p.Get("b_m", &options_.step_length.b_m);
    p.Get("map_from_north_deg", &map_from_north_deg);
    p.Get("step_length_sigma_m", &options_.step_length_sigma_m);
    p.Get("heading_sigma_rad", &options_.heading_sigma_rad);
    p.Get("calibration_walks", &walks);
    if (!p.status().ok()) return p.status();
    options_.map_from_north_rad = map_from_north_deg * kDegToRad;
    if (device_id().empty()) return Status::Error("pdr '" + name() + "' needs a device_id");
    std::string error;
    if (!walks.empty()) {
      std::vector<core::SensorTrace> traces;
      if (!ReadWalks(walks, &traces, &error)) return Status::Error(p.file() + ": component '" + name() + "': " + error);
      const PdrCalibration c = CalibratePdr(traces, options_);
      options_ = c.options;
      LogInfo("calibrated on " + std::to_string(traces.size()) + " walks: alpha " +
              std::to_string(options_.step_length.alpha_m_per_hz) + " m/Hz, b " + std::to_string(options_.step_length.b_m) +
              " m, map_from_north " + std::to_string(options_.map_from_north_rad / kDegToRad) + " deg" +
              (c.step_length_calibrated ? "" : " (step-length fit failed: default model)"));
    }
    if (!options_.Check(&error)) return Status::Error(p.file() + ": component '" + name() + "': " + error);
    pdr_.emplace(options_);

    auto& participant = this->participant();
    const std::string& dev = device_id();
    step_writer_.emplace(participant, runtime::RosTopicName(runtime::StepTopic(prefix_)),
                         runtime::QosProfile::State(runtime::kStateDepth));
    runtime::ReaderOptions own;
    own.dispatch = runtime::Dispatch::kOwnThread;
    imu_reader_.emplace(
        participant, runtime::RosTopicName(runtime::ImuTopic(prefix_, dev)), runtime::QosProfile::Sensor(runtime::kSensorDepth),
        [this](const sensor_msgs_msg_dds__Imu_& m, const dds_sample_info_t&) { OnImu(m); }, own);
    mag_reader_.emplace(
        participant, runtime::RosTopicName(runtime::MagneticTopic(prefix_, dev)),
        runtime::QosProfile::Sensor(runtime::kSensorDepth),
        [this](const sensor_msgs_msg_dds__MagneticField_& m, const dds_sample_info_t&) { OnMagnetic(m); }, own);
    return Status::Ok();
  }

  Status OnDeactivate() override {
    std::lock_guard<std::mutex> lock(mutex_);
    LogInfo("published " + std::to_string(steps_) + " steps (" + std::to_string(dropped_steps_ + pdr_->dropped_steps()) +
            " dropped before a heading, " + std::to_string(out_of_order_) + " samples out of order, " +
            std::to_string(clock_jumps_) + " clock jumps back)");
    return Status::Ok();
  }

  Status OnCleanup() override {
    imu_reader_.reset();
    mag_reader_.reset();
    step_writer_.reset();
    pdr_.reset();
    return Status::Ok();
  }

 private:
  bool ReadWalks(const std::vector<std::string>& entries, std::vector<core::SensorTrace>* traces, std::string* error) {
    std::vector<fs::path> files;
    for (const auto& e : entries) {
      const fs::path path = ResolveFile(e);
      std::error_code ec;
      if (fs::is_directory(path, ec)) {
        // Every path file of the folder is a calibration walk.
        const auto listed = sidechannel::ListPathFiles(path, error);
        if (!listed) return false;
        files.insert(files.end(), listed->begin(), listed->end());
      } else {
        files.push_back(path);
      }
    }
    for (const auto& f : files) {
      core::SensorTrace t;
      if (!sensing::ReadIlcPathFile(f, &t, error)) return false;
      traces->push_back(std::move(t));
    }
    if (traces->empty()) {
      *error = "calibration_walks names no walk";
      return false;
    }
    return true;
  }


  // False when the sample is to be dropped. A confirmed jump back of either stream restarts the
  // PDR (its filters hold the old clock) and the other stream's order.
  bool InOrder(int64_t stamp, SampleOrder* order, SampleOrder* other, const char* what) {
    switch (order->Add(stamp)) {
      case SampleOrder::Verdict::kInOrder:
        return true;
      case SampleOrder::Verdict::kOutOfOrder:
        ++out_of_order_;
        log_.Log(runtime::LogLevel::kWarn, what, name(), std::string(what) + " sample older than the previous one dropped");
        return false;
      case SampleOrder::Verdict::kClockJump:
        ++clock_jumps_;
        dropped_steps_ += pdr_->dropped_steps();
        pdr_.emplace(options_);
        other->Reset();
        char back[32];
        std::snprintf(back, sizeof(back), "%.1f s", static_cast<double>(order->last_jump_ns()) * 1e-9);
        log_.Log(runtime::LogLevel::kWarn, "clock_jump", name(),
                 std::string(what) + " clock jumped back " + back + ": PDR restarted on the new clock");
        return true;
    }
    return false;
  }

  void OnMagnetic(const sensor_msgs_msg_dds__MagneticField_& m) {
    std::lock_guard<std::mutex> lock(mutex_);
    const core::MagneticSample s = sensing::MagneticSampleFrom(m);
    if (!InOrder(s.stamp_ns, &mag_order_, &imu_order_, "magnetic")) return;
    pdr_->AddMagnetic(s);
  }

  void OnImu(const sensor_msgs_msg_dds__Imu_& m) {
    std::lock_guard<std::mutex> lock(mutex_);
    const core::ImuSample s = sensing::ImuSampleFrom(m);
    if (!InOrder(s.stamp_ns, &imu_order_, &mag_order_, "imu")) return;
    const std::optional<PdrStep> step = pdr_->AddImu(s);
    if (!step) return;
    emloc_msg_dds__StepEvent_ msg{};
    runtime::CopyBounded(device_id(), msg.device_id);
    std::string frame = "map";
    msg.header.stamp = runtime::ToRosTime(step->increment.stamp_ns);
    msg.header.frame_id = frame.data();
    msg.step_index = static_cast<uint32_t>(steps_);
    msg.length_m = step->length_m;
    msg.frequency_hz = step->event.frequency_hz;
    msg.heading_rad = step->heading_map_rad;
    msg.covariance[0] = options_.step_length_sigma_m * options_.step_length_sigma_m;
    msg.covariance[3] = options_.heading_sigma_rad * options_.heading_sigma_rad;
    msg.simulated = false;
    step_writer_->Write(msg);
    ++steps_;
  }

  std::string prefix_ = runtime::kDefaultTopicPrefix;
  PdrOptions options_;
  std::mutex mutex_;  // the two readers' threads
  std::optional<Pdr> pdr_;
  std::optional<runtime::Writer<emloc_msg_dds__StepEvent_>> step_writer_;
  std::optional<runtime::Reader<sensor_msgs_msg_dds__Imu_>> imu_reader_;
  std::optional<runtime::Reader<sensor_msgs_msg_dds__MagneticField_>> mag_reader_;
  SampleOrder imu_order_, mag_order_;
  size_t steps_ = 0, out_of_order_ = 0, clock_jumps_ = 0;
  int64_t dropped_steps_ = 0;  // by PDRs before the last restart
  runtime::RateLimitedLog log_;
};

}  // namespace
}  // namespace emloc::odometry

EMLOC_REGISTER_COMPONENT(emloc::odometry::PdrComponent, "pdr")
