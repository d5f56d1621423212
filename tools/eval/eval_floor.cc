#include "tools/eval/eval_floor.h"

#include "components/sensing/ilc_reader.h"

namespace emloc::eval {

bool ReadFloorPaths(const std::vector<std::filesystem::path>& paths, const std::string& command, const char* what,
                    std::vector<core::SensorTrace>* out, std::ostream& err, std::string* error) {
  for (size_t i = 0; i < paths.size(); ++i) {
    core::SensorTrace trace;
    if (!sensing::ReadIlcPathFile(paths[i], &trace, error)) return false;
    trace.name = paths[i].filename().string();
    if (trace.stats.malformed > 0) {
      err << command << ": " << trace.name << ": " << trace.stats.malformed << " malformed line(s) skipped\n";
    }
    out->push_back(std::move(trace));
    if ((i + 1) % 10 == 0 || i + 1 == paths.size()) {
      err << command << ": read " << (i + 1) << "/" << paths.size() << " " << what << " paths\n";
    }
  }
  return true;
}

}  // namespace emloc::eval
