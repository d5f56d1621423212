#pragma once

// Plays a SensorTrace back in time order: merges its streams into one sequence
// of events and tells, for a replay speed, when each event is due. No DDS and
// no clock inside: the replay component sleeps until NextDue() and publishes.

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "emloc/core/sensor_trace.h"

namespace emloc::sensing {

enum class TraceEventKind { kImu, kMagnetic, kWifi, kWaypoint, kOdometry, kCameraInfo, kImage };

const char* TraceEventKindName(TraceEventKind kind);

struct TraceEvent {
  TraceEventKind kind = TraceEventKind::kImu;
  size_t index = 0;       // into the trace's vector of that kind
  int64_t stamp_ns = 0;   // the record's own stamp
};

struct TracePlayerOptions {
  // Replay speed: 1 = real time, 4 = four times faster. Must be > 0.
  double speed = 1.0;
  // Which streams to play.
  bool imu = true;
  bool magnetic = true;
  bool wifi = true;
  bool waypoints = true;
  bool odometry = true;
  bool images = true;  // the IMAGE records and the CAMINFO records (each before its frame)

  bool Check(std::string* error) const;
};

class TracePlayer {
 public:
  // Keeps a reference to `trace`, which must outlive the player.
  TracePlayer(const core::SensorTrace& trace, const TracePlayerOptions& options);

  const std::vector<TraceEvent>& events() const { return events_; }
  bool Done() const { return next_ >= events_.size(); }
  const TraceEvent& Peek() const { return events_[next_]; }
  const TraceEvent& Pop() { return events_[next_++]; }
  size_t Played() const { return next_; }

  // Seconds after the start of the replay at which `event` is due.
  double DueSeconds(const TraceEvent& event) const;
  // Duration of the whole replay at the chosen speed, in seconds.
  double DurationSeconds() const;

 private:
  const core::SensorTrace& trace_;
  TracePlayerOptions options_;
  std::vector<TraceEvent> events_;
  size_t next_ = 0;
  int64_t start_ns_ = 0;
};

}  // namespace emloc::sensing
