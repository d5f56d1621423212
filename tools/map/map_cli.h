#pragma once

// The `emloc_map` command line, as a library so it is tested (COLMAP's exe/ sources):
//   emloc_map info MAP [--json]                 counts and statistics of a map file
//   emloc_map verify MAP                        full read: every CRC, entity and reference
//   emloc_map synth --nodes N --points M OUT    writes a synthetic map (demos, benchmarks)
//   emloc_map build --images DIR ... --workspace WS --out MAP   COLMAP SfM -> map (mapping_pipeline.h)
//   emloc_map densify --map IN --workspace WS --out OUT   dense depth + ray-cast visibility
//   emloc_map export MAP --ply OUT.ply          points + camera centres as ASCII PLY
//   emloc_map simulate-sidechannels --map IN --out OUT   SIMULATED WiFi / magnetic fingerprints
//   emloc_map radio --floor DIR --out OUT       the radio-only map of a floor's mapping walks
// Each command is an options struct with Check(), bound to its flags by CLI11, and a Run function.
// Exit codes: 0 success, 1 runtime error (bad file, I/O), 2 usage error. Errors are one line on
// `err`: "emloc_map: error: <command>: <message>" (tools/common/cli.h).

#include <cstdint>
#include <filesystem>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include "emloc/core/map.h"
#include "emloc/core/synthetic_map.h"
#include "emloc/mapping/mapping_pipeline.h"
#include "tools/common/json.h"

namespace emloc::mapping {

int RunMapCli(int argc, const char* const* argv, std::ostream& out, std::ostream& err);
// The same for `args` = argv without the program name.
int RunMapCli(const std::vector<std::string>& args, std::ostream& out, std::ostream& err);

// The `info --json` object: keys nodes, points, edges, traces, models, bytes,
// mean_visible_points_per_node, scale_source, plus format_version, units, cameras,
// fingerprints, scale_factor; with `metadata`, made_by (tool and version, which states the
// visibility used and, after ray-casting, the SfM-only vs ray-cast mean visible points per node)
// and dropped_cameras ([{image, reason}], the cameras the build's checks left out).
tools::Json SummaryToJson(const core::MapSummary& summary, const core::MapMetadata* metadata = nullptr);

struct MapInfoOptions {
  std::string map;    // the map file
  bool json = false;  // one JSON object (SummaryToJson) instead of the table
  bool Check(std::string* error) const;
};

struct MapVerifyOptions {
  std::string map;  // the map file
  bool Check(std::string* error) const;
};

struct MapSynthOptions {
  uint64_t nodes = 0;                 // number of nodes (required, >= 1)
  uint64_t points = 0;                // number of points (required, >= 1)
  uint64_t traces = 2;                // number of traces (at most nodes)
  uint64_t seed = core::SyntheticMapOptions{}.seed;
  uint64_t max_visible = core::SyntheticMapOptions{}.max_visible_points_per_node;
  bool no_fingerprints = false;       // omit the side-channel fingerprints
  std::string out;                    // the map file to write
  bool Check(std::string* error) const;
  core::SyntheticMapOptions ToSyntheticMapOptions() const;
};

struct MapBuildOptions {
  MappingPipelineOptions pipeline;  // every stage's settings (flags below)
  std::string scale = "none";       // none or known:IMG_A,IMG_B,METRES (graph_builder.h ParseScaleSpec)
  std::string matcher = "auto";     // auto, sequential or exhaustive
  std::string intrinsics = "auto";  // auto, refine or fixed-then-refine
  std::string command_line;         // recorded in the map's provenance
  bool Check(std::string* error) const;
  // The pipeline's options with scale, matcher and intrinsics applied (valid after Check()).
  MappingPipelineOptions Pipeline() const;
};

struct MapDensifyOptions {
  std::filesystem::path map;        // the map to densify
  std::filesystem::path workspace;  // the build's workspace (images, scratch for the probe)
  std::filesystem::path out;        // the map file to write (may not be `map`)
  std::optional<std::filesystem::path> images;  // read every node's image from here instead
  DenseStereoOptions stereo;
  VisibilityOptions visibility;
  std::string colmap = "colmap";    // the colmap executable probed for CUDA patch_match_stereo
  std::string command_line;         // appended to the map's provenance
  bool Check(std::string* error) const;
};

struct MapExportOptions {
  std::string map;  // the map file
  std::string ply;  // the PLY file to write
  bool Check(std::string* error) const;
};

struct MapSimulateOptions {
  std::string map;               // input map
  std::string out;               // output map (may not be `map`)
  double metres_per_unit = 0.0;  // metres per map unit (0: the map's units must be metres)
  uint64_t seed = 1;             // simulated world seed
  bool Check(std::string* error) const;
};

struct MapFeaturesOptions {
  std::string images;            // folder of query images (.jpg / .jpeg / .png)
  std::string out;               // feature cache file (matcher/feature_cache.h)
  int max_features = 4096;       // as the pose_matcher's max_features
  int max_image_size = 1600;     // FeatureExtractorOptions::max_image_size
  bool Check(std::string* error) const;
};

// A radio map file (core::MapKind::kRadio) of an ILC floor's mapping walks: the graph a localizer
// given `floor:` builds (localizer::BuildFloorRadioGraph), written so a map_server can serve it to
// devices without a camera (LoadDeviceMap reads it back as the same DeviceMap).
struct MapRadioOptions {
  std::string floor;                       // an ILC floor folder, or a folder of walks
  std::vector<std::string> exclude_walks;  // walk file names left out
  std::string out;                         // the map file to write
  std::string command_line;                // recorded in the map's provenance
  bool Check(std::string* error) const;
};

int RunMapInfo(const MapInfoOptions& options, std::ostream& out, std::ostream& err);
int RunMapRadio(const MapRadioOptions& options, std::ostream& out, std::ostream& err);
int RunMapVerify(const MapVerifyOptions& options, std::ostream& out, std::ostream& err);
int RunMapFeatures(const MapFeaturesOptions& options, std::ostream& out, std::ostream& err);
int RunMapSynth(const MapSynthOptions& options, std::ostream& out, std::ostream& err);
int RunMapBuild(const MapBuildOptions& options, std::ostream& out, std::ostream& err);
int RunMapDensify(const MapDensifyOptions& options, std::ostream& out, std::ostream& err);
int RunMapExport(const MapExportOptions& options, std::ostream& out, std::ostream& err);
int RunMapSimulateSidechannels(const MapSimulateOptions& options, std::ostream& out, std::ostream& err);

}  // namespace emloc::mapping
