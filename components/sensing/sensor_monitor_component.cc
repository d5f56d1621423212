// sensor_monitor: watches the sensing streams of a set of devices and prints a
// live summary (rates, magnetic magnitude, APs per scan, last ground truth) and
// a final table. Every sample passes the runtime's validation first; dropped
// samples are counted per topic. With `shutdown_when_idle_s`, it ends the
// launch once every expected device has sent data and then gone quiet.
//
// Parameters:
//   devices              device ids to watch (required)
//   topic_prefix         default "emloc"
//   report_period_ms     live summary period (default 1000; 0 = only the final table)
//   shutdown_when_idle_s end the launch when all devices were silent this long (default 0 = never)

#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <sstream>

#include "emloc/runtime/component.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/registry.h"
#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_types.h"
#include "emloc/sensing/sensor_topics.h"
#include "emloc.h"
#include "geometry_msgs.h"
#include "sensor_msgs.h"

namespace emloc::sensing {
namespace {

using runtime::Status;
using Clock = std::chrono::steady_clock;

struct SensorMonitorOptions {
  std::vector<std::string> devices;     // device ids to watch
  std::string topic_prefix = "emloc";   // ROS 2 namespace of the topics
  int64_t report_period_ms = 1000;      // live summary period; 0 = final table only
  double shutdown_when_idle_s = 0.0;    // 0 = never end the launch

  bool Check(std::string* error) const {
    if (devices.empty()) {
      *error = "devices must list at least one device id";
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
    return true;
  }
};

// What one device sent; guarded by SensorMonitor::mutex_.
struct DeviceStats {
  uint64_t imu = 0, magnetic = 0, wifi = 0, ground_truth = 0;
  uint64_t access_points = 0;
  double magnetic_ut_sum = 0.0;
  int64_t first_stamp_ns = 0, last_stamp_ns = 0;
  std::optional<Clock::time_point> last_arrival;
  double gt_x = NAN, gt_y = NAN;

  void Stamp(int64_t ns) {
    if (first_stamp_ns == 0 || ns < first_stamp_ns) first_stamp_ns = ns;
    if (ns > last_stamp_ns) last_stamp_ns = ns;
    last_arrival = Clock::now();
  }
  uint64_t Total() const { return imu + magnetic + wifi + ground_truth; }
};

class SensorMonitor : public runtime::Component {
 public:
  using Component::Component;

 protected:
  Status OnConfigure() override {
    auto& p = parameters();
    p.Require("devices", &options_.devices);
    p.Get("topic_prefix", &options_.topic_prefix);
    p.Get("report_period_ms", &options_.report_period_ms);
    p.Get("shutdown_when_idle_s", &options_.shutdown_when_idle_s);
    if (!p.status().ok()) return p.status();
    std::string error;
    if (!options_.Check(&error)) return Status::Error(p.file() + ": component '" + name() + "': " + error);

    auto& participant = this->participant();
    const std::string& prefix = options_.topic_prefix;
    for (const std::string& dev : options_.devices) {
      stats_[dev];
      imu_readers_.push_back(std::make_unique<runtime::Reader<sensor_msgs_msg_dds__Imu_>>(
          participant, runtime::RosTopicName(ImuTopic(prefix, dev)),
          runtime::QosProfile::Sensor(kSensorDepth),
          [this, dev](const sensor_msgs_msg_dds__Imu_& m, const dds_sample_info_t&) {
            std::lock_guard<std::mutex> lock(mutex_);
            auto& s = stats_[dev];
            ++s.imu;
            s.Stamp(runtime::FromRosTime(m.header.stamp));
          }));
      mag_readers_.push_back(std::make_unique<runtime::Reader<sensor_msgs_msg_dds__MagneticField_>>(
          participant, runtime::RosTopicName(MagneticTopic(prefix, dev)),
          runtime::QosProfile::Sensor(kSensorDepth),
          [this, dev](const sensor_msgs_msg_dds__MagneticField_& m, const dds_sample_info_t&) {
            const auto& f = m.magnetic_field;
            const double ut = std::sqrt(f.x * f.x + f.y * f.y + f.z * f.z) * 1e6;
            std::lock_guard<std::mutex> lock(mutex_);
            auto& s = stats_[dev];
            ++s.magnetic;
            s.magnetic_ut_sum += ut;
            s.Stamp(runtime::FromRosTime(m.header.stamp));
          }));
      gt_readers_.push_back(
          std::make_unique<runtime::Reader<geometry_msgs_msg_dds__PoseWithCovarianceStamped_>>(
              participant, runtime::RosTopicName(GroundTruthTopic(prefix, dev)),
              runtime::QosProfile::State(10),
              [this, dev](const geometry_msgs_msg_dds__PoseWithCovarianceStamped_& m,
                          const dds_sample_info_t&) {
                std::lock_guard<std::mutex> lock(mutex_);
                auto& s = stats_[dev];
                ++s.ground_truth;
                s.gt_x = m.pose.pose.position.x;
                s.gt_y = m.pose.pose.position.y;
                s.Stamp(runtime::FromRosTime(m.header.stamp));
              }));
    }
    wifi_reader_ = std::make_unique<runtime::Reader<emloc_msg_dds__WifiScan_>>(
        participant, runtime::RosTopicName(WifiTopic(prefix)), runtime::QosProfile::State(kWifiDepth),
        [this](const emloc_msg_dds__WifiScan_& m, const dds_sample_info_t&) {
          std::lock_guard<std::mutex> lock(mutex_);
          auto it = stats_.find(m.device_id);
          if (it == stats_.end()) return;  // a device we do not watch
          ++it->second.wifi;
          it->second.access_points += m.readings._length;
          it->second.Stamp(runtime::FromRosTime(m.header.stamp));
        });
    return Status::Ok();
  }

  Status OnActivate() override {
    activated_ = Clock::now();
    if (options_.report_period_ms > 0) {
      StartTimer(std::chrono::milliseconds(options_.report_period_ms), [this] { Report(); });
    }
    if (options_.shutdown_when_idle_s > 0.0) {
      StartTimer(std::chrono::milliseconds(100), [this] { CheckIdle(); });
    }
    return Status::Ok();
  }

  Status OnDeactivate() override {
    LogInfo("final summary\n" + Table());
    return Status::Ok();
  }

  Status OnCleanup() override {
    wifi_reader_.reset();
    imu_readers_.clear();
    mag_readers_.clear();
    gt_readers_.clear();
    std::lock_guard<std::mutex> lock(mutex_);
    stats_.clear();
    return Status::Ok();
  }

 private:
  void Report() {
    std::ostringstream line;
    std::lock_guard<std::mutex> lock(mutex_);
    const double t = std::chrono::duration<double>(Clock::now() - activated_).count();
    char head[32];
    std::snprintf(head, sizeof(head), "t=%5.1fs", t);
    line << head;
    for (const auto& [dev, s] : stats_) {
      char buf[160];
      std::snprintf(buf, sizeof(buf), " | %s: imu %llu mag %llu wifi %llu gt (%.1f, %.1f)",
                    dev.c_str(), static_cast<unsigned long long>(s.imu),
                    static_cast<unsigned long long>(s.magnetic),
                    static_cast<unsigned long long>(s.wifi), s.gt_x, s.gt_y);
      line << buf;
    }
    LogInfo(line.str());
  }

  void CheckIdle() {
    std::lock_guard<std::mutex> lock(mutex_);
    if (shutdown_requested_) return;
    const auto now = Clock::now();
    for (const auto& [dev, s] : stats_) {
      if (!s.last_arrival) return;  // not heard from yet
      if (std::chrono::duration<double>(now - *s.last_arrival).count() < options_.shutdown_when_idle_s) {
        return;
      }
    }
    shutdown_requested_ = true;
    RequestShutdown("all " + std::to_string(stats_.size()) + " devices idle for " +
                    std::to_string(options_.shutdown_when_idle_s).substr(0, 4) + " s");
  }

  std::string Table() {
    uint64_t invalid = wifi_reader_ ? wifi_reader_->stats().invalid : 0;
    for (const auto& r : imu_readers_) invalid += r->stats().invalid;
    for (const auto& r : mag_readers_) invalid += r->stats().invalid;
    for (const auto& r : gt_readers_) invalid += r->stats().invalid;
    std::ostringstream out;
    char buf[200];
    std::snprintf(buf, sizeof(buf), "  %-12s %8s %8s %8s %8s %9s %9s %8s\n", "device", "imu", "imu_hz",
                  "mag", "|B|_uT", "wifi", "APs/scan", "gt");
    out << buf;
    std::lock_guard<std::mutex> lock(mutex_);
    for (const auto& [dev, s] : stats_) {
      const double span_s = (s.last_stamp_ns - s.first_stamp_ns) * 1e-9;
      std::snprintf(buf, sizeof(buf), "  %-12s %8llu %8.1f %8llu %8.1f %9llu %9.1f %8llu\n",
                    dev.c_str(), static_cast<unsigned long long>(s.imu),
                    span_s > 0 ? (s.imu > 1 ? (s.imu - 1) / span_s : 0.0) : 0.0,
                    static_cast<unsigned long long>(s.magnetic),
                    s.magnetic ? s.magnetic_ut_sum / s.magnetic : 0.0,
                    static_cast<unsigned long long>(s.wifi),
                    s.wifi ? static_cast<double>(s.access_points) / s.wifi : 0.0,
                    static_cast<unsigned long long>(s.ground_truth));
      out << buf;
    }
    out << "  invalid samples dropped: " << invalid;
    return out.str();
  }

  SensorMonitorOptions options_;
  std::mutex mutex_;
  std::map<std::string, DeviceStats> stats_;
  bool shutdown_requested_ = false;
  Clock::time_point activated_;
  std::vector<std::unique_ptr<runtime::Reader<sensor_msgs_msg_dds__Imu_>>> imu_readers_;
  std::vector<std::unique_ptr<runtime::Reader<sensor_msgs_msg_dds__MagneticField_>>> mag_readers_;
  std::vector<std::unique_ptr<runtime::Reader<geometry_msgs_msg_dds__PoseWithCovarianceStamped_>>>
      gt_readers_;
  std::unique_ptr<runtime::Reader<emloc_msg_dds__WifiScan_>> wifi_reader_;
};

}  // namespace
}  // namespace emloc::sensing

EMLOC_REGISTER_COMPONENT(emloc::sensing::SensorMonitor, "sensor_monitor")
