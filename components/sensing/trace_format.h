#pragma once

// The project's own recorded-trace format (`.emtrace`, documented in TRACE_FORMAT.md beside this
// file): one walk of one device as UTF-8 text lines, `RECORD stamp_ns values...` separated by
// single spaces, after a `emloc-trace 2` header line (version-1 files read too). Records: IMU,
// MAG, WIFI (one line per access point; lines with one stamp form one scan), IMAGE, GT
// (ground-truth waypoint), ODOM (a robot's planar wheel odometry with its covariance) and CAMINFO
// (camera intrinsics), both new in version 2.
// Readers skip unknown record types (counted) and report malformed lines with file and line
// number (counted, never fatal); the writer is lossless (integers exact, doubles with 17
// significant digits) and atomic (temporary file + rename).

#include <cstdint>
#include <filesystem>
#include <istream>
#include <memory>
#include <ostream>
#include <string>

#include "emloc/core/sensor_trace.h"

namespace emloc::sensing {

// The version the writer writes; the reader reads kMinTraceFormatVersion..kTraceFormatVersion.
constexpr int kTraceFormatVersion = 2;
constexpr int kMinTraceFormatVersion = 1;

// Reads a trace file, plain or gzip-compressed (told from the bytes: `x.emtrace.gz` or any
// name). False with a one-line `error` (and *trace unchanged) when the file cannot be opened,
// lacks the header, has an unsupported version or holds corrupt or truncated compressed data;
// problems with single lines land in trace->stats.
bool ReadTraceFile(const std::filesystem::path& path, core::SensorTrace* trace, std::string* error);

// Parses trace text; `source_name` names the source in problems and errors.
bool ParseTraceText(std::istream& in, const std::string& source_name, core::SensorTrace* trace, std::string* error);

// Writes the trace's records in time order per record kind (IMU, MAG, WIFI, IMAGE, GT, ODOM).
// Throws std::invalid_argument for a value the format cannot hold (non-finite numbers, an image
// path or SSID with a newline).
void WriteTraceText(const core::SensorTrace& trace, std::ostream& out);

// WriteTraceText into `path` atomically; false with `error` when the file cannot be written
// (an existing file is then left unchanged).
bool WriteTraceFile(const core::SensorTrace& trace, const std::filesystem::path& path, std::string* error);

// A trace written while it is recorded (the sensor_recorder): records are formatted into a
// buffer as they come and appended to the file by Flush, which the caller runs every few seconds
// and which writes whole lines and syncs them to disk. A crash therefore leaves a file that reads
// up to the last flush (a line cut off mid-write has no newline and is skipped by the reader).
// Memory: the records since the last flush. Records are in arrival order; the reader sorts them.
// Not thread-safe: one owner, or a lock around every call.
class TraceAppender {
 public:
  // Creates `path` with the header (and `name` as a comment), flushed. Null with a one-line
  // `error` when the file exists (a session is never appended to or overwritten) or cannot be
  // created.
  static std::unique_ptr<TraceAppender> Create(const std::filesystem::path& path, const std::string& name,
                                               std::string* error);
  ~TraceAppender();  // Close
  TraceAppender(const TraceAppender&) = delete;
  TraceAppender& operator=(const TraceAppender&) = delete;

  // Buffers one record (a scan: all its access points); false, and nothing buffered, for a value
  // the format cannot hold (non-finite numbers, a newline in an SSID or path; counted in
  // rejected()).
  bool Add(const core::ImuSample& sample);
  bool Add(const core::MagneticSample& sample);
  bool Add(const core::WifiScan& scan);
  bool Add(const core::ImageRef& image);
  bool Add(const core::Waypoint& waypoint);
  bool Add(const core::OdometrySample& sample);
  bool Add(const core::CameraInfoSample& sample);

  // Appends the buffered lines and syncs the file; false with `error` when the disk refuses (the
  // lines not written stay buffered, so a later Flush may still write them).
  bool Flush(std::string* error);
  // Flush, then close; later calls do nothing and return true.
  bool Close(std::string* error);

  size_t buffered_bytes() const { return buffer_.size(); }
  uint64_t buffered_records() const { return buffered_records_; }
  uint64_t flushed_records() const { return flushed_records_; }
  uint64_t rejected() const { return rejected_; }
  const std::filesystem::path& path() const { return path_; }

 private:
  TraceAppender(std::filesystem::path path, int fd) : path_(std::move(path)), fd_(fd) {}
  template <typename Record>
  bool AddRecord(const Record& record);

  std::filesystem::path path_;
  int fd_ = -1;
  std::string buffer_;
  uint64_t buffered_records_ = 0, flushed_records_ = 0, rejected_ = 0;
};

}  // namespace emloc::sensing
