#pragma once

// Reader of the Indoor Location Competition 2.0 path files (Microsoft, MIT
// licence): '#' header lines, then tab-separated `timestamp_ms TYPE values...`.
// Used records: TYPE_ACCELEROMETER, TYPE_GYROSCOPE, TYPE_MAGNETIC_FIELD,
// TYPE_ROTATION_VECTOR, TYPE_WIFI (lines with one timestamp form one scan),
// TYPE_WAYPOINT. Every other record type is counted and skipped. Malformed lines
// are counted and reported with file and line number; they never fail the read.

#include <filesystem>
#include <istream>
#include <string>

#include "emloc/core/sensor_trace.h"

namespace emloc::sensing {

// Reads a path file, plain text or gzip-compressed (detected from the bytes, not
// the name). Returns false with a one-line `error` only when the file cannot be
// opened or decompressed; a file without usable records is an empty trace.
bool ReadIlcPathFile(const std::filesystem::path& path, core::SensorTrace* trace, std::string* error);

// Parses already-decompressed text; `source_name` names the source in problems.
void ParseIlcPathText(std::istream& in, const std::string& source_name, core::SensorTrace* trace);

}  // namespace emloc::sensing
