#pragma once

// A recorded session: the folder the sensor_recorder component writes while a device walks or
// drives, and that `emloc_map build --session` reads. No DDS here: the component converts its
// samples and calls Add.
//
//   DIR/trace.emtrace   the device's records (TRACE_FORMAT.md, version 2) in arrival order,
//                       appended and flushed to disk every few seconds (TraceAppender), so a
//                       recorder that crashes leaves a trace that reads up to its last flush
//   DIR/images/         the camera frames as they arrived (<stamp_ns>.jpg or .png, told from
//                       the bytes), each written whole (temporary file + rename) before its
//                       IMAGE record, so every IMAGE record names a complete file
//   DIR/summary.json    written when the recording ends (Finish): per stream the samples
//                       recorded, first and last stamps, the median interval, the longest gap,
//                       the gaps, samples out of order and samples dropped, and why
//
// Memory is bounded whatever the session's length: the records since the last flush (an early
// flush when they pass SessionWriterOptions::max_buffer_bytes) and a fixed histogram of
// intervals per stream. Thread-safe: a recorder's reader threads call it concurrently.

#include <array>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <mutex>
#include <string>

#include "emloc/core/json.h"
#include "emloc/core/sensor_trace.h"
#include "emloc/sensing/trace_format.h"

namespace emloc::sensing {

enum class SessionStream { kImu, kMagnetic, kWifi, kImage, kCameraInfo, kOdometry, kGroundTruth };
constexpr size_t kNumSessionStreams = 7;

// "imu", "magnetic", "wifi", "images", "camera_info", "odometry", "ground_truth".
const char* SessionStreamName(SessionStream stream);

// The session folder's files.
inline constexpr const char* kSessionTraceFile = "trace.emtrace";
inline constexpr const char* kSessionImageDir = "images";
inline constexpr const char* kSessionSummaryFile = "summary.json";

// Intervals between consecutive stamps in a fixed log-spaced histogram (1 us to 1000 s, 50 bins
// per decade: a bin is 4.7 % wide), so a median and a gap count cost the same memory for an hour
// as for a minute. Intervals outside the range land in the first or last bin.
class IntervalHistogram {
 public:
  void Add(int64_t interval_ns);
  uint64_t count() const { return count_; }
  // The bin centre holding the median interval; 0 without intervals.
  double MedianSeconds() const;
  // Intervals in bins wholly above `factor` times the median (0 without intervals).
  uint64_t CountAbove(double factor) const;

 private:
  static constexpr int kBinsPerDecade = 50;
  static constexpr int kMinLog10Ns = 3;   // 1 us
  static constexpr int kMaxLog10Ns = 12;  // 1000 s
  static constexpr int kBins = (kMaxLog10Ns - kMinLog10Ns) * kBinsPerDecade;
  static double BinLowerNs(int bin);
  std::array<uint64_t, kBins> bins_{};
  uint64_t count_ = 0;
};

// One stream of a session.
struct StreamSummary {
  uint64_t recorded = 0;       // records written to the trace (a WiFi scan is one)
  uint64_t dropped = 0;        // refused by the writer: a value the format cannot hold, an image
                               // that could not be written, a full buffer the disk would not take
  uint64_t invalid = 0;        // dropped before the writer (the recorder's DDS validation)
  uint64_t out_of_order = 0;   // stamps before the stream's previous one (recorded; readers sort)
  int64_t first_ns = 0, last_ns = 0;
  int64_t max_gap_ns = 0;      // longest interval between consecutive records
  double median_interval_s = 0.0;
  uint64_t gaps = 0;           // intervals longer than kGapFactor x the median interval
  static constexpr double kGapFactor = 4.0;
};

struct SessionWriterOptions {
  size_t max_buffer_bytes = size_t{8} << 20;  // records held between flushes before an early one
};

class SessionWriter {
 public:
  // Creates DIR (and DIR/images) and the trace. Null with a one-line `error` when DIR already
  // holds a trace (a session is never appended to or overwritten) or cannot be created.
  static std::unique_ptr<SessionWriter> Create(const std::filesystem::path& dir, const std::string& name,
                                               const SessionWriterOptions& options, std::string* error);
  ~SessionWriter();  // closes the trace (without a summary when Finish was not called)
  SessionWriter(const SessionWriter&) = delete;
  SessionWriter& operator=(const SessionWriter&) = delete;

  // One record; false (counted as dropped) when it cannot be recorded, or after Finish.
  bool Add(const core::ImuSample& sample);
  bool Add(const core::MagneticSample& sample);
  bool Add(const core::WifiScan& scan);
  bool Add(const core::Waypoint& waypoint);
  bool Add(const core::OdometrySample& sample);
  bool Add(const core::CameraInfoSample& sample);
  // A camera frame as its encoded bytes (JPEG or PNG): written to images/, then its IMAGE
  // record. False with `why` (and counted as dropped) for other bytes or a failed write.
  bool AddImage(int64_t stamp_ns, const uint8_t* data, size_t size, std::string* why);

  // Samples of `stream` dropped before they reached the writer (replaces the earlier count).
  void SetInvalid(SessionStream stream, uint64_t count);

  // Writes the buffered records to the trace and syncs it; false with `error` when the disk
  // refuses (the records stay buffered up to max_buffer_bytes, then new ones are dropped).
  bool Flush(std::string* error);
  // Flush, close the trace, and write summary.json with the streams and `extra` (the recorder's
  // device, topics, ...) merged in. Later Adds are dropped. False with `error` on a failed write.
  bool Finish(const core::Json& extra, std::string* error);

  StreamSummary Summary(SessionStream stream) const;
  // {"streams": {name: {...}}, "records": N, "dropped": N, ...}: what summary.json holds.
  core::Json SummaryJson() const;
  const std::filesystem::path& dir() const { return dir_; }

 private:
  SessionWriter(std::filesystem::path dir, std::unique_ptr<TraceAppender> trace, const SessionWriterOptions& options);

  struct StreamState {
    StreamSummary summary;
    IntervalHistogram intervals;
    int64_t previous_ns = 0;
  };
  template <typename Record>
  bool AddRecord(SessionStream stream, int64_t stamp_ns, const Record& record);
  // Room for another record; flushes early when the buffer is full. Under mutex_.
  bool MakeRoom();
  void Count(SessionStream stream, int64_t stamp_ns);  // under mutex_
  StreamSummary SummaryLocked(SessionStream stream) const;
  core::Json SummaryJsonLocked() const;

  const std::filesystem::path dir_;
  const SessionWriterOptions options_;
  mutable std::mutex mutex_;
  std::unique_ptr<TraceAppender> trace_;  // null after Finish
  std::array<StreamState, kNumSessionStreams> streams_{};
  uint64_t flush_failures_ = 0;
  std::string last_flush_error_;
};

}  // namespace emloc::sensing
