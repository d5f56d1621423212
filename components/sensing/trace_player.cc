#include "emloc/sensing/trace_player.h"

#include <algorithm>
#include <cmath>

namespace emloc::sensing {

const char* TraceEventKindName(TraceEventKind kind) {
  switch (kind) {
    case TraceEventKind::kImu: return "imu";
    case TraceEventKind::kMagnetic: return "magnetic";
    case TraceEventKind::kWifi: return "wifi";
    case TraceEventKind::kWaypoint: return "waypoint";
    case TraceEventKind::kOdometry: return "odometry";
    case TraceEventKind::kCameraInfo: return "camera_info";
    case TraceEventKind::kImage: return "image";
  }
  return "?";
}

bool TracePlayerOptions::Check(std::string* error) const {
  if (!std::isfinite(speed) || speed <= 0.0) {
    *error = "speed must be a finite number > 0, got " + std::to_string(speed);
    return false;
  }
  if (!imu && !magnetic && !wifi && !waypoints && !odometry && !images) {
    *error = "no stream selected (imu, magnetic, wifi, waypoints, odometry and images are all off)";
    return false;
  }
  return true;
}

TracePlayer::TracePlayer(const core::SensorTrace& trace, const TracePlayerOptions& options)
    : trace_(trace), options_(options) {
  auto add = [this](TraceEventKind kind, const auto& records, bool enabled) {
    if (!enabled) return;
    for (size_t i = 0; i < records.size(); ++i) {
      events_.push_back({kind, i, records[i].stamp_ns});
    }
  };
  add(TraceEventKind::kImu, trace_.imu, options_.imu);
  add(TraceEventKind::kMagnetic, trace_.magnetic, options_.magnetic);
  add(TraceEventKind::kWifi, trace_.wifi, options_.wifi);
  add(TraceEventKind::kWaypoint, trace_.waypoints, options_.waypoints);
  add(TraceEventKind::kOdometry, trace_.odometry, options_.odometry);
  add(TraceEventKind::kCameraInfo, trace_.camera_info, options_.images);
  add(TraceEventKind::kImage, trace_.images, options_.images);
  // Stable: records of one stamp keep their kind order (IMU before WiFi, a frame's camera info
  // before the frame).
  std::stable_sort(events_.begin(), events_.end(),
                   [](const TraceEvent& a, const TraceEvent& b) { return a.stamp_ns < b.stamp_ns; });
  start_ns_ = events_.empty() ? 0 : events_.front().stamp_ns;
}

double TracePlayer::DueSeconds(const TraceEvent& event) const {
  return static_cast<double>(event.stamp_ns - start_ns_) * 1e-9 / options_.speed;
}

double TracePlayer::DurationSeconds() const {
  return events_.empty() ? 0.0 : DueSeconds(events_.back());
}

}  // namespace emloc::sensing
