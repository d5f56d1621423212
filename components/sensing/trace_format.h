#pragma once

// The project's own recorded-trace format (`.emtrace`, documented in TRACE_FORMAT.md beside this
// file): one walk of one device as UTF-8 text lines, `RECORD stamp_ns values...` separated by
// single spaces, after a `emloc-trace 2` header line (version-1 files read too). Records: IMU,
// MAG, WIFI (one line per access point; lines with one stamp form one scan), IMAGE, GT
// (ground-truth waypoint), ODOM (a robot's planar wheel odometry with its covariance; version 2).
// Readers skip unknown record types (counted) and report malformed lines with file and line
// number (counted, never fatal); the writer is lossless (integers exact, doubles with 17
// significant digits) and atomic (temporary file + rename).

#include <filesystem>
#include <istream>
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

}  // namespace emloc::sensing
