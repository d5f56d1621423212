#include "tools/eval/eval_floor.h"

#include <CLI/CLI.hpp>

#include "tools/common/cli.h"

#include "emloc/sensing/ilc_reader.h"

namespace emloc::eval {

void BindFloorAndJson(CLI::App& app, std::filesystem::path* floor, std::filesystem::path* json,
                      const std::string& json_help) {
  app.add_option("--floor", *floor, "ILC floor folder (DIR/path_data_files/*.txt[.gz] or the files in DIR)")
      ->required()
      ->type_name("DIR");
  app.add_option("--json", *json, json_help)->required()->type_name("OUT");
}

void BindPathLimits(CLI::App& app, size_t* max_test_paths, size_t* max_map_paths) {
  app.add_option("--max-test-paths", *max_test_paths, "use only the first N test paths")
      ->check(tools::kPositive)
      ->type_name("N");
  app.add_option("--max-map-paths", *max_map_paths, "use only the first N mapping paths")
      ->check(tools::kPositive)
      ->type_name("N");
}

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
