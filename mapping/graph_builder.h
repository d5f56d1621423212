#pragma once

// Builds the localisation graph (core::Map) from imported COLMAP sub-models (DESIGN.md stage 1,
// step 5), before dense stereo:
//   - a node per registered image: world_from_camera, its camera, the image name relative to its
//     trace folder, the trace (from the image's folder), the frame index (the image's position in
//     the sorted file listing of its folder, before any --every subsampling);
//   - directed odometry edges between consecutive registered frames of a trace that lie in the
//     same sub-model (frames in different sub-models have no common frame: no edge);
//   - points: xyz, one SIFT descriptor (the track medoid, when a descriptor source is given;
//     otherwise all zeros, counted in the stats), track length, colour;
//   - node visibility = the node's SfM observations only. Ray-casting against dense depth maps
//     (stage 1 step 7, visibility.h, run by the pipeline after this) adds the unoccluded points;
//     the map's provenance says which visibility was used.
// Each sub-model becomes one core::Model (model id = its index) and one connected component.
//
// Frames and units: each sub-model keeps COLMAP's world frame (arbitrary orientation, and scale
// unless a known distance fixes it); cameras are COLMAP's (x right, y down, z forward).

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "emloc/core/map.h"
#include "emloc/mapping/colmap_model.h"

namespace emloc::mapping {

// How the map gets metric scale.
struct ScaleSpec {
  core::ScaleSource source = core::ScaleSource::kNone;
  // kKnownDistance: the camera centres of these two images are `metres` apart. Names are either
  // COLMAP's image names ("trace/frame.jpg") or leaf names when unique.
  std::string image_a, image_b;
  double metres = 0.0;
  // kOdometry or kPdr: metres per SfM unit already fitted from a recorded session
  // (session_scale.h), with its 1-sigma uncertainty (MapMetadata::scale_sigma).
  double fitted_metres_per_unit = 0.0;
  double fitted_sigma = 0.0;
};

// "none" or "known:IMG_A,IMG_B,METRES" (METRES > 0). nullopt with *error otherwise. ("pdr" needs
// trace files, which a later issue adds: rejected with that reason.)
std::optional<ScaleSpec> ParseScaleSpec(const std::string& text, std::string* error);

// One trace: the folder name its images carry in COLMAP's image names ("" when names have no
// folder) and the sorted file names of that folder (frame index = position). When frame_names is
// empty, the sorted registered names are used.
struct TraceInput {
  std::string folder;
  std::string name;  // the trace's display name (default: folder, or "trace0")
  std::vector<std::string> frame_names;
};

struct GraphBuilderOptions {
  ScaleSpec scale;
  // Edge information (heuristic, documented in graph_builder.cc): a single shared point gives a
  // rotation standard deviation of `rotation_sigma_rad` per axis and a translation one of
  // `translation_sigma_fraction` times the baseline (at least the sub-model's median baseline);
  // n shared points divide the variances by n. Both > 0.
  double rotation_sigma_rad = 0.02;
  double translation_sigma_fraction = 0.1;
  // Provenance.
  std::string command;
  std::vector<std::string> source_traces;

  bool Check(std::string* error) const;
};

struct GraphBuildInput {
  std::vector<ColmapModel> models;
  // Per model (same order) the point descriptors (ComputePointDescriptors); empty vector or
  // nullopt entries: no descriptors (zeros).
  std::vector<std::optional<std::map<uint64_t, core::SiftDescriptor>>> descriptors;
  // Empty: one trace per distinct image folder, in name order.
  std::vector<TraceInput> traces;
};

struct GraphBuildStats {
  size_t models = 0;
  size_t nodes = 0;
  size_t points = 0;
  size_t edges = 0;
  size_t points_without_descriptor = 0;
  double mean_visible_points_per_node = 0.0;
  double scale_factor = 1.0;
  std::vector<std::string> warnings;
};

// nullopt with *error naming the reason (an image outside every trace, an unsupported camera
// model, scale images absent / in different sub-models / coincident, ...).
std::optional<core::Map> BuildGraph(const GraphBuildInput& input, const GraphBuilderOptions& options,
                                    std::string* error, GraphBuildStats* stats = nullptr);

}  // namespace emloc::mapping
