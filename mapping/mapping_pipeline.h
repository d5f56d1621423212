#pragma once

// `emloc_map build`: image folders in, a map file out (DESIGN.md stage 1). Stages, each timed and
// reported:
//   scan      list each folder's images (sorted), keep every N-th, check each with cv::imread
//             (unreadable/corrupt ones are skipped with a warning naming them; fewer than 2 left
//             is an error), link them into WS/images/<trace>/ (one sub-folder per trace)
//   feature_extractor, matcher, mapper   COLMAP (ColmapDriver), logs in WS/logs/
//   import    read every sub-model WS/sparse/<k> (merged, model_merger.h) and the track-medoid
//             descriptors from the database
//   check     CheckCameras (camera_checks.h) on every registered camera: chain jumps (a camera,
//             or a run of up to 3, far from both its chain neighbours that are close to each
//             other), too few observed points, points behind the camera. Each dropped camera is
//             named with its reason, they leave the models before the graph (no node, no
//             observations), one warning counts them, and the map's provenance lists them
//   scale     with sessions and no --scale: metres per SfM unit fitted to each session's wheel
//             odometry or PDR steps over its registered frames (session_build.h)
//   graph     BuildGraph (nodes, odometry edges, points, SfM visibility, scale)
//   fingerprints  with sessions: their WiFi scans and magnetometer samples placed on their
//             registered frames by stamp, attached to the nodes as MEASURED fingerprints
//   dense     depth maps per node (dense_stereo.h; CPU SGBM; colmap's patch_match_stereo is probed
//             and, lacking CUDA in Debian's build, not used), kept in memory only
//   visibility  ray-casting against the depth maps (visibility.h); the SfM-only and ray-cast mean
//             visible points per node are printed and recorded in the map's provenance (when
//             no depth map can be made, a warning, and the map keeps SfM visibility)
//   write     WriteMap (temporary + fsync + rename: no partial map file on failure)

#include <filesystem>
#include <ostream>
#include <string>
#include <vector>

#include <functional>

#include "emloc/mapping/camera_checks.h"
#include "emloc/mapping/colmap_driver.h"
#include "emloc/mapping/dense_stereo.h"
#include "emloc/mapping/graph_builder.h"
#include "emloc/mapping/model_merger.h"
#include "emloc/mapping/session_build.h"
#include "emloc/mapping/visibility.h"

namespace emloc::mapping {

struct MappingPipelineOptions {
  // One folder per trace (an ordered walk); at least one folder or session in all.
  std::vector<std::filesystem::path> image_dirs;
  // Recorded sessions (the sensor_recorder's folders): each is a trace of its images/, and gives
  // the scale (when graph.scale is none) and measured fingerprints.
  std::vector<std::filesystem::path> session_dirs;
  SessionScaleOptions session_scale;
  // A walking session's PDR (its steps give the scale): the step-length model calibrated on ILC
  // unless the caller has the walker's own.
  odometry::PdrOptions session_pdr = DefaultSessionPdr();
  SessionFingerprintOptions session_fingerprints;
  // Sessions only, without camera_params: the sessions' recorded CameraInfo (all alike) becomes
  // the known intrinsics, held fixed (ColmapDriverOptions::Intrinsics::kFixed), so that the map's
  // points agree with the intrinsics the device sends with its queries (SessionColmapCamera).
  // true: COLMAP calibrates the camera as for an image folder.
  bool ignore_session_camera = false;
  // Work folder (created); COLMAP's database, models and logs live here.
  std::filesystem::path workspace;
  // The map file to write.
  std::filesystem::path output;
  // Keep every N-th image of each folder (in sorted order); >= 1.
  int every = 1;
  ColmapDriverOptions colmap;
  // Join COLMAP's sub-models into one frame before the graph (model_merger.h); those that do not
  // align stay separate models.
  bool merge_models = true;
  ModelMergeOptions merge;
  // Drop registered cameras that fail the self-checks (camera_checks.h) before the graph.
  bool check_cameras = true;
  CameraCheckOptions camera_checks;
  GraphBuilderOptions graph;
  // Dense stereo + ray-casting visibility after the graph (false: SfM visibility only).
  bool dense = true;
  DenseStereoOptions stereo;
  VisibilityOptions visibility;

  bool Check(std::string* error) const;
};

struct StageTiming {
  std::string stage;
  double seconds = 0.0;
  std::string detail;  // counts, e.g. "38/40 images registered"
};

struct MappingPipelineResult {
  bool ok = false;
  std::string error;  // one line: the stage and the reason
  std::vector<StageTiming> timings;
  std::vector<std::string> warnings;
  std::vector<std::string> skipped_images;  // unreadable or corrupt (paths)
  size_t input_images = 0;                  // after --every and the readability check
  size_t registered_images = 0;             // over all sub-models
  std::vector<ModelMergeStep> merges;       // sub-models joined into another's frame
  CameraCheckResult camera_checks;          // the dropped cameras and why (stage `check`)
  GraphBuildStats graph;
  std::string session_scale;         // the fitted scale, one line (empty: none fitted)
  SessionFingerprintSummary session_fingerprints;
  bool dense_done = false;
  DenseStereoStats stereo;
  VisibilityStats visibility;
};

// The dense + visibility stages on a built map (used by `build` and by `densify`, which reuses a
// finished SfM workspace): depth maps from the images `image_path(node)`, ray-casting, provenance
// updated. `say(stage, message)` gets progress. False with *error when the map already has
// ray-cast visibility (its SfM-only numbers would be lost) or no depth map could be made.
bool RunDenseVisibility(core::Map* map,
                        const std::function<std::filesystem::path(const core::Node&)>& image_path,
                        const DenseStereoOptions& stereo, const VisibilityOptions& visibility,
                        const std::string& colmap_binary, const std::filesystem::path& workspace,
                        const std::function<void(const std::string&, const std::string&)>& say,
                        std::vector<StageTiming>* timings, DenseStereoStats* stereo_stats,
                        VisibilityStats* visibility_stats, std::vector<std::string>* warnings,
                        std::string* error);

// The map provenance marker of ray-cast visibility.
constexpr char kRayCastMarker[] = "visibility: SfM observations + dense ray-casting";

// Image files (by extension: jpg, jpeg, png, bmp, tif, tiff, pgm, ppm; any case) in `dir`,
// sorted by name. Not recursive.
std::vector<std::string> ListImageFiles(const std::filesystem::path& dir, std::string* error);

// Runs every stage, printing progress to `progress` ("[stage] message (elapsed 12.3 s)") and, at
// the end, the table of time per stage. Never throws on bad input or COLMAP failures.
MappingPipelineResult RunMappingPipeline(const MappingPipelineOptions& options,
                                         std::ostream& progress);

// Prints the table of time per stage.
void PrintStageTable(const std::vector<StageTiming>& timings, std::ostream& progress);

}  // namespace emloc::mapping
