#pragma once

// What the ILC floor evaluations (pdr, ranking, colocation, sidechannel, simcal) share: their
// --floor / --json flags, and reading a floor's path files with progress on `err` and malformed
// lines reported per file.

#include <filesystem>
#include <ostream>
#include <string>
#include <vector>

#include "emloc/core/sensor_trace.h"

namespace CLI {
class App;
}

namespace emloc::eval {

// Binds --floor DIR (an ILC floor folder: DIR/path_data_files/*.txt[.gz] or the files in DIR)
// and --json OUT (`json_help` says what is written there), both required.
void BindFloorAndJson(CLI::App& app, std::filesystem::path* floor, std::filesystem::path* json,
                      const std::string& json_help = "where to write the results (JSON)");

// Binds --max-test-paths N and --max-map-paths N (> 0; the first N of each split are used).
void BindPathLimits(CLI::App& app, size_t* max_test_paths, size_t* max_map_paths);

// Reads each path file (plain or .gz) into `out`, naming the trace by its file name. Progress
// lines start with `command`. False with `error` on the first unreadable file.
bool ReadFloorPaths(const std::vector<std::filesystem::path>& paths, const std::string& command, const char* what,
                    std::vector<core::SensorTrace>* out, std::ostream& err, std::string* error);

}  // namespace emloc::eval
