#pragma once

// Reading a floor's ILC path files for the floor evaluations (ranking, colocation, ...), with
// progress on `err` and malformed lines reported per file.

#include <filesystem>
#include <ostream>
#include <string>
#include <vector>

#include "components/core/sensor_trace.h"

namespace emloc::eval {

// Reads each path file (plain or .gz) into `out`, naming the trace by its file name. Progress
// lines start with `command`. False with `error` on the first unreadable file.
bool ReadFloorPaths(const std::vector<std::filesystem::path>& paths, const std::string& command, const char* what,
                    std::vector<core::SensorTrace>* out, std::ostream& err, std::string* error);

}  // namespace emloc::eval
