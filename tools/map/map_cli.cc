#include "tools/map/map_cli.h"

#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "emloc/core/format.h"
#include "emloc/core/map_io.h"
#include "emloc/core/synthetic_map.h"
#include "emloc/localizer/device_localizer.h"
#include "emloc/matcher/feature_cache.h"
#include "emloc/matcher/image_input.h"
#include "emloc/simulation/simulate.h"
#include "emloc/simulation/trajectory.h"
#include "emloc/mapping/mapping_pipeline.h"
#include "tools/common/cli.h"

namespace emloc::mapping {
namespace {

namespace fs = std::filesystem;
using core::Num;
using tools::kExitSuccess;

constexpr uint64_t kMaxCount = 0xFFFFFFFEull;  // node, point and trace ids are uint32

// A runtime error of a command (bad file, I/O): exit code 1.
[[noreturn]] void Fail(const std::string& message) { throw std::runtime_error(message); }

void PrintSummary(const core::MapSummary& s, std::ostream& out) {
  out << "format version:               " << s.format_version << "\n"
      << "kind:                         " << core::MapKindName(s.kind) << "\n"
      << "units:                        " << s.units << "\n"
      << "scale source:                 " << core::ScaleSourceName(s.scale_source) << " (factor "
      << Num(s.scale_factor) << (s.scale_sigma > 0.0 ? " +- " + Num(s.scale_sigma) + " (1 sigma)" : std::string()) << ")\n"
      << "nodes:                        " << s.num_nodes << "\n"
      << "points:                       " << s.num_points << "\n"
      << "edges:                        " << s.num_edges << "\n"
      << "fingerprints:                 " << s.num_fingerprints;
  if (const auto& by = s.fingerprints_by_source) {
    out << " (measured " << (*by)[2] << ", simulated " << (*by)[1] << ", source unknown " << (*by)[0] << ")";
  }
  out << "\n"
      << "traces:                       " << s.num_traces << "\n"
      << "models:                       " << s.num_models << "\n"
      << "cameras:                      " << s.num_cameras << "\n"
      << "bytes:                        " << s.num_bytes << "\n"
      << "mean visible points per node: " << Num(s.mean_visible_points_per_node) << "\n";
}

double SecondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// --- flags ---------------------------------------------------------------------------------------

void BindInfo(CLI::App& app, MapInfoOptions& o) {
  app.add_option("MAP", o.map, "the map file")->required();
  app.add_flag("--json", o.json,
               "print one JSON object (keys nodes, points, edges, traces, models, bytes, "
               "mean_visible_points_per_node, scale_source, ...)");
  app.footer(
      "Prints the map's format version, units, scale source (with its uncertainty when estimated) and the "
      "numbers of nodes, points, edges, fingerprints (measured, simulated or of unknown source), traces "
      "and models, the file size in bytes, the mean number of visible points per node and the "
      "cameras the build dropped (name: reason). Reads "
      "only the header, index and fingerprints (fast on maps of any size); use `verify` to check every chunk.");
}

void BindVerify(CLI::App& app, MapVerifyOptions& o) {
  app.add_option("MAP", o.map, "the map file")->required();
  app.footer(
      "Reads the whole map into memory and checks every CRC, the index, every value and every "
      "reference. Prints \"ok\" and the summary, or the first problem.");
}

void BindSynth(CLI::App& app, MapSynthOptions& o) {
  app.add_option("--nodes", o.nodes, "number of nodes (>= 1)")->required()->check(tools::kNonNegative)->type_name("N");
  app.add_option("--points", o.points, "number of points (>= 1)")->required()->check(tools::kNonNegative)->type_name("M");
  app.add_option("--traces", o.traces, "number of traces (at most N)")
      ->capture_default_str()
      ->check(tools::kNonNegative)
      ->type_name("T");
  app.add_option("--seed", o.seed, "random seed")->capture_default_str()->check(tools::kNonNegative)->type_name("S");
  app.add_option("--max-visible", o.max_visible, "cap on visible points per node")
      ->capture_default_str()
      ->check(tools::kNonNegative)
      ->type_name("K");
  app.add_flag("--no-fingerprints", o.no_fingerprints, "omit the side-channel fingerprints");
  app.add_option("OUT", o.out, "the map file to write")->required();
  app.footer(
      "Writes a SYNTHETIC map to OUT: N nodes along a simulated corridor walk, M points with seeded "
      "random SIFT-like descriptors, odometry edges and simulated WiFi / magnetic / BoW fingerprints. No "
      "real data is involved; use it for demos, benchmarks and tests.");
}

void BindBuild(CLI::App& app, MapBuildOptions& o) {
  MappingPipelineOptions& p = o.pipeline;
  ColmapDriverOptions& c = p.colmap;
  app.add_option("--images", p.image_dirs, "a trace folder (repeatable; images in file-name order)")
      ->type_name("DIR");
  app.add_option("--session", p.session_dirs,
                 "a recorded session (the sensor_recorder's folder: trace.emtrace + images/; "
                 "repeatable): its images are a trace, its odometry or steps give the scale, its WiFi "
                 "and magnetometer the nodes' MEASURED fingerprints")
      ->type_name("DIR");
  app.add_option("--workspace", p.workspace, "work folder (created)")->required()->type_name("WS");
  app.add_option("--out", p.output, "map file to write")->required()->type_name("MAP");
  app.add_option("--step-alpha", p.session_pdr.step_length.alpha_m_per_hz,
                 "a walking session's step-length model l = alpha f + b: alpha, m/Hz (default: calibrated on "
                 "ILC site1/F3's map paths)")
      ->capture_default_str()
      ->type_name("A");
  app.add_option("--step-b", p.session_pdr.step_length.b_m, "the model's b, metres (default: ILC site1/F3)")
      ->capture_default_str()
      ->type_name("B");
  app.add_option("--scale", o.scale,
                 "none (units unknown; with --session: fitted to the session's odometry or steps) or "
                 "known:IMG_A,IMG_B,METRES (the two camera centres are METRES apart)")
      ->capture_default_str();
  app.add_option("--every", p.every, "use every N-th image of each folder")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000000))
      ->type_name("N");
  app.add_option("--max-features", c.max_num_features, "SIFT features per image")
      ->capture_default_str()
      ->check(CLI::Range(0, 1000000))
      ->type_name("N");
  app.add_option("--peak-threshold", c.peak_threshold, "SIFT peak threshold (lower for low texture)")
      ->capture_default_str()
      ->type_name("X");
  app.add_option("--matcher", o.matcher, "auto (exhaustive up to 40 images), sequential or exhaustive")
      ->capture_default_str()
      ->check(CLI::IsMember({"auto", "sequential", "exhaustive"}));
  app.add_option("--overlap", c.sequential_overlap, "sequential matching overlap")
      ->capture_default_str()
      ->check(CLI::Range(0, 100000))
      ->type_name("N");
  app.add_option("--vocab-tree", c.vocab_tree_path, "enables loop detection in sequential matching")
      ->type_name("FILE");
  app.add_option("--init-min-tri-angle", c.init_min_tri_angle, "initial pair triangulation angle, degrees")
      ->capture_default_str()
      ->type_name("DEG");
  app.add_option("--init-min-num-inliers", c.init_min_num_inliers, "initial pair inliers")
      ->capture_default_str()
      ->check(CLI::Range(0, 1000000))
      ->type_name("N");
  app.add_option("--camera-model", c.camera_model, "COLMAP camera model")->capture_default_str()->type_name("NAME");
  app.add_option("--camera-params", c.camera_params,
                 "known intrinsics in COLMAP's order for the model, e.g. SIMPLE_RADIAL f,cx,cy,k "
                 "(default: unknown, COLMAP guesses)")
      ->type_name("LIST");
  app.add_flag("--no-session-camera", o.pipeline.ignore_session_camera,
               "with --session: let COLMAP calibrate the camera instead of holding the sessions' recorded "
               "CameraInfo fixed");
  app.add_option("--intrinsics", o.intrinsics,
                 "refine: COLMAP refines them from the first pair on; fixed-then-refine: fixed while "
                 "mapping, refined once at the end (steadier on forward-moving walks); auto: refine, and "
                 "when < 90 % of the images register (or the run fails), fixed-then-refine too, keeping the run "
                 "with more images; fixed: --camera-params held, never refined (a calibrated camera; a "
                 "session's recorded CameraInfo is used so by default)")
      ->capture_default_str()
      ->check(CLI::IsMember({"auto", "refine", "fixed-then-refine", "fixed"}));
  app.add_option("--threads", c.num_threads, "threads per COLMAP stage")
      ->capture_default_str()
      ->check(CLI::Range(0, 1024))
      ->type_name("N");
  app.add_flag("--dsp", c.domain_size_pooling, "domain-size pooling SIFT (slower)");
  app.add_flag("--affine", c.estimate_affine_shape, "affine-shape SIFT (slower)");
  app.add_option("--colmap", c.colmap_binary, "the colmap executable (default: colmap in PATH)")
      ->type_name("PATH");
  app.add_flag("--no-dense{false}", p.dense, "skip dense stereo and ray-casting (SfM visibility only)");
  app.add_option("--dense-width", p.stereo.max_width, "depth map width cap in pixels")
      ->capture_default_str()
      ->check(CLI::Range(0, 100000))
      ->type_name("N");
  app.add_flag("--no-merge{false}", p.merge_models, "keep COLMAP's sub-models apart (each its own frame)");
  app.add_flag("--no-camera-checks{false}", p.check_cameras,
               "keep every registered camera (no chain-jump, observation or depth checks)");
  app.footer(
      "Builds a map from image folders (one folder = one trace, images in file-name order) with the "
      "colmap binary (CPU): feature extraction, matching, incremental mapping; then the graph (node per "
      "registered image, odometry edges, points with the track-medoid SIFT descriptor, visibility from "
      "the SfM observations); then dense depth maps (OpenCV SGBM on neighbouring registered pairs "
      "rectified from the SfM poses; colmap's patch_match_stereo needs CUDA) and ray-casting: "
      "unoccluded points in a node's frustum join its visible points.\n"
      "When COLMAP splits the scene into sub-models, each is moved into the largest one's frame by a "
      "7-DoF similarity fitted (RANSAC) to the 3D points its verified cross matches link, the linked "
      "points are fused and the joined model is bundle-adjusted once; a sub-model with too few "
      "agreeing links stays a separate model.\n"
      "Before the graph every registered camera is checked (stage `check`): a camera, or a run of up to "
      "3, more than 10 median steps of its trace's chain from both neighbours that are close to each "
      "other (chain jump), fewer than 15 observed 3D points, or more than 10 % of its observed points "
      "behind it is dropped, named with its reason in the output and in the map's provenance "
      "(`emloc_map info`).\n"
      "A --session (a folder the sensor_recorder wrote) is a trace of its images/ too; then, unless "
      "--scale is given, the metres per SfM unit are fitted to the session's wheel odometry (or to the "
      "PDR steps of its IMU) over its registered frames, robustly, and stored with their uncertainty "
      "(stage `scale`); and its WiFi scans and magnetometer samples are placed on the registered frames "
      "by their stamps and attached to the nodes as MEASURED fingerprints (stage `fingerprints`; "
      "`emloc_map info` counts them).\n"
      "COLMAP's database, models and full logs stay in WS (logs in WS/logs/). The map is written "
      "atomically: on failure no map file is left.");
}

void BindDensify(CLI::App& app, MapDensifyOptions& o) {
  app.add_option("--map", o.map, "the map to densify")->required()->type_name("IN");
  app.add_option("--workspace", o.workspace, "the build's workspace (images, scratch for the patch_match probe)")
      ->required()
      ->type_name("WS");
  app.add_option("--out", o.out, "map file to write (may not be IN)")->required()->type_name("OUT");
  app.add_option("--images", o.images, "read every node's image from DIR instead")->type_name("DIR");
  app.add_option("--dense-width", o.stereo.max_width, "depth map width cap in pixels")
      ->capture_default_str()
      ->check(CLI::Range(0, 100000))
      ->type_name("N");
  app.add_option("--colmap", o.colmap, "the colmap executable probed for CUDA patch_match_stereo")
      ->type_name("PATH");
  app.footer(
      "Adds dense depth and ray-cast visibility to a map built with SfM visibility only (e.g. a `build "
      "--no-dense`, or a build from before dense stereo existed), reusing its workspace: node images "
      "are read from WS/images/<trace>/<image> (or DIR/<image> with --images). Prints the time of the "
      "dense and visibility stages and the mean visible points per node from SfM observations and "
      "after ray-casting. OUT is written atomically.");
}

void BindExport(CLI::App& app, MapExportOptions& o) {
  app.add_option("MAP", o.map, "the map file")->required();
  app.add_option("--ply", o.ply, "the PLY file to write")->required()->type_name("OUT.ply");
  app.footer(
      "Writes the map's points (their colour, grey without one) and the camera centres of its nodes "
      "(red) as an ASCII PLY file, viewable in MeshLab.");
}

void BindSimulate(CLI::App& app, MapSimulateOptions& o) {
  app.add_option("--map", o.map, "input map")->required()->type_name("IN");
  app.add_option("--out", o.out, "output map (may not be IN)")->required()->type_name("OUT");
  app.add_option("--metres-per-unit", o.metres_per_unit,
                 "metres per map unit (required unless the map's units are metres)")
      ->check(tools::kPositive)
      ->type_name("X");
  app.add_option("--seed", o.seed, "simulated world seed")->capture_default_str()->check(tools::kNonNegative)->type_name("S");
  app.footer(
      "Attaches SIMULATED side channels to every node of a map (for image data without radio): a WiFi "
      "fingerprint (mean / std per AP over a few simulated scans at the camera centre) and the magnetic "
      "magnitude sequence over the 10 m walked before the node, from the sensor simulator "
      "(components/simulation, model calibrated on ILC site1/F3). The sensor_sim component with the "
      "same --seed walks the same simulated world. The map's provenance records that its side "
      "channels are simulated. OUT is written atomically.");
}

void BindFeatures(CLI::App& app, MapFeaturesOptions& o) {
  app.add_option("--images", o.images, "folder of query images (.jpg, .jpeg, .png)")->required()->type_name("DIR");
  app.add_option("--out", o.out, "feature cache to write")->required()->type_name("FILE");
  app.add_option("--max-features", o.max_features, "SIFT features per image (the pose_matcher's max_features)")
      ->capture_default_str()
      ->check(CLI::Range(1, 8192))
      ->type_name("N");
  app.add_option("--max-image-size", o.max_image_size, "images scaled down to at most N pixels per side")
      ->capture_default_str()
      ->check(CLI::Range(32, 1 << 20))
      ->type_name("N");
  app.footer(
      "Extracts the query features of every image in DIR exactly as a device with `match_input: features` "
      "does (matcher::ExtractFeatures, the pose matcher's extractor) and writes them to FILE, keyed by the "
      "image file's bytes (components/matcher/feature_cache.h). A localizer given the file as "
      "`features_cache` sends these features for an image with the same bytes instead of extracting it "
      "(scripts/load_test.sh --features: device extraction ahead of the run, off the server's cores). "
      "Unreadable images are named and skipped. FILE is written atomically.");
}

void BindRadio(CLI::App& app, MapRadioOptions& o) {
  app.add_option("--floor", o.floor, "an ILC floor folder (path_data_files/ ...) or a folder of walks")
      ->required()
      ->type_name("DIR");
  app.add_option("--out", o.out, "the radio map to write")->required()->type_name("FILE");
  app.add_option("--exclude", o.exclude_walks, "walk file names to leave out (e.g. the walk a test replays)")
      ->type_name("NAME");
  app.footer(
      "Builds the radio-only graph of the floor's mapping walks (nodes every metre along the surveyed "
      "walks, WiFi fingerprints and magnetic segments; the protocol's mapping paths of an ILC floor, every "
      "walk of a plain folder) exactly as a localizer given `floor: DIR` builds it, and writes it as a map "
      "file of kind radio (floor metres, no camera poses, no points). A map_server serves it to devices "
      "without a camera (`map_source: server`); a localizer may also read it as `map:`. OUT is written "
      "atomically.");
}

}  // namespace

// --- checks --------------------------------------------------------------------------------------

bool MapInfoOptions::Check(std::string* error) const {
  if (map.empty()) *error = "MAP is empty";
  return !map.empty();
}

bool MapVerifyOptions::Check(std::string* error) const {
  if (map.empty()) *error = "MAP is empty";
  return !map.empty();
}

bool MapSynthOptions::Check(std::string* error) const {
  if (nodes > kMaxCount || points > kMaxCount || traces > kMaxCount || max_visible > kMaxCount) {
    *error = "--nodes, --points, --traces and --max-visible must be at most " + std::to_string(kMaxCount);
    return false;
  }
  return ToSyntheticMapOptions().Check(error);
}

core::SyntheticMapOptions MapSynthOptions::ToSyntheticMapOptions() const {
  core::SyntheticMapOptions o;
  o.num_nodes = static_cast<uint32_t>(nodes);
  o.num_points = static_cast<uint32_t>(points);
  o.num_traces = std::min(static_cast<uint32_t>(traces), o.num_nodes);
  o.seed = seed;
  o.max_visible_points_per_node = static_cast<uint32_t>(max_visible);
  o.with_fingerprints = !no_fingerprints;
  return o;
}

MappingPipelineOptions MapBuildOptions::Pipeline() const {
  MappingPipelineOptions p = pipeline;
  std::string error;
  if (const auto m = ColmapMatcherFromName(matcher)) p.colmap.matcher = *m;
  if (const auto i = IntrinsicsFromName(intrinsics)) p.colmap.mapper_intrinsics = *i;
  if (const auto s = ParseScaleSpec(scale, &error)) p.graph.scale = *s;
  p.graph.command = command_line;
  return p;
}

bool MapBuildOptions::Check(std::string* error) const {
  if (!ColmapMatcherFromName(matcher)) {
    *error = "--matcher must be auto, sequential or exhaustive";
    return false;
  }
  if (!IntrinsicsFromName(intrinsics)) {
    *error = "--intrinsics must be auto, refine, fixed-then-refine or fixed";
    return false;
  }
  if (!ParseScaleSpec(scale, error)) return false;
  return Pipeline().Check(error);
}

bool MapDensifyOptions::Check(std::string* error) const {
  std::error_code ec;
  if (fs::equivalent(map, out, ec)) {
    *error = "--out must differ from --map";
    return false;
  }
  return stereo.Check(error);
}

bool MapExportOptions::Check(std::string* error) const {
  if (map.empty() || ply.empty()) *error = "MAP and --ply must not be empty";
  return !map.empty() && !ply.empty();
}

bool MapRadioOptions::Check(std::string* error) const {
  if (!fs::is_directory(floor)) {
    *error = "--floor: not a folder: " + floor;
    return false;
  }
  return true;
}

bool MapFeaturesOptions::Check(std::string* error) const {
  if (!fs::is_directory(images)) {
    *error = "--images: not a folder: " + images;
    return false;
  }
  return true;
}

bool MapSimulateOptions::Check(std::string* error) const {
  if (map == out) {
    *error = "--out must differ from --map";
    return false;
  }
  return true;
}

// --- commands ------------------------------------------------------------------------------------

tools::Json SummaryToJson(const core::MapSummary& s, const core::MapMetadata* metadata) {
  tools::Json j;
  j["nodes"] = s.num_nodes;
  j["points"] = s.num_points;
  j["edges"] = s.num_edges;
  j["traces"] = s.num_traces;
  j["models"] = s.num_models;
  j["bytes"] = s.num_bytes;
  j["mean_visible_points_per_node"] = tools::Real(s.mean_visible_points_per_node);
  j["scale_source"] = core::ScaleSourceName(s.scale_source);
  j["scale_factor"] = tools::Real(s.scale_factor);
  j["scale_sigma"] = tools::Real(s.scale_sigma);
  j["format_version"] = s.format_version;
  j["kind"] = core::MapKindName(s.kind);
  j["units"] = s.units;
  j["cameras"] = s.num_cameras;
  j["fingerprints"] = s.num_fingerprints;
  if (const auto& by = s.fingerprints_by_source) {
    j["fingerprint_sources"] = {{"measured", (*by)[2]}, {"simulated", (*by)[1]}, {"unknown", (*by)[0]}};
  }
  if (metadata) {
    j["made_by"] = metadata->provenance.tool + " " + metadata->provenance.tool_version;
    tools::Json dropped = tools::Json::array();
    for (const core::DroppedCamera& d : metadata->provenance.dropped_cameras) {
      dropped.push_back({{"image", d.image_name}, {"reason", d.reason}});
    }
    j["dropped_cameras"] = dropped;
  }
  return j;
}

int RunMapInfo(const MapInfoOptions& o, std::ostream& out, std::ostream&) {
  core::MapReader reader;
  std::string error;
  if (!reader.Open(o.map, &error)) Fail(error);
  core::MapSummary summary = reader.Summary();
  const std::optional<std::vector<core::Fingerprint>> fingerprints = reader.LoadFingerprints(&error);
  if (!fingerprints) Fail(error);
  summary.fingerprints_by_source = core::CountFingerprintSources(*fingerprints);
  if (o.json) {
    out << SummaryToJson(summary, &reader.metadata()).dump(-1, ' ', false, tools::Json::error_handler_t::replace)
        << "\n";
    return kExitSuccess;
  }
  out << "map:                          " << o.map << "\n";
  PrintSummary(summary, out);
  out << "made by:                      " << reader.metadata().provenance.tool << " "
      << reader.metadata().provenance.tool_version << "\n";
  const auto& dropped = reader.metadata().provenance.dropped_cameras;
  out << "dropped cameras:              " << dropped.size() << "\n";
  for (const core::DroppedCamera& d : dropped) out << "  " << d.image_name << ": " << d.reason << "\n";
  return kExitSuccess;
}

int RunMapVerify(const MapVerifyOptions& o, std::ostream& out, std::ostream&) {
  std::string error;
  const std::optional<core::Map> map = core::ReadMap(o.map, &error);
  if (!map) Fail(error);
  core::MapSummary summary = core::Summarize(*map);
  std::error_code ec;
  summary.num_bytes = fs::file_size(o.map, ec);
  out << "ok: " << o.map << "\n";
  PrintSummary(summary, out);
  return kExitSuccess;
}

int RunMapSynth(const MapSynthOptions& o, std::ostream& out, std::ostream&) {
  const core::SyntheticMapOptions options = o.ToSyntheticMapOptions();
  const auto start = std::chrono::steady_clock::now();
  std::string error;
  if (!core::WriteSyntheticMap(options, o.out, &error)) Fail(error);
  const double seconds = SecondsSince(start);
  std::error_code ec;
  const uintmax_t bytes = fs::file_size(o.out, ec);
  out << "wrote synthetic map " << o.out << ": " << options.num_nodes << " nodes, " << options.num_points
      << " points, " << bytes << " bytes in " << Num(seconds) << " s\n";
  return kExitSuccess;
}

int RunMapBuild(const MapBuildOptions& o, std::ostream& out, std::ostream&) {
  const MappingPipelineOptions options = o.Pipeline();
  const MappingPipelineResult result = RunMappingPipeline(options, out);
  if (!result.ok) Fail(result.error);
  out << "built " << options.output.string() << ": " << result.graph.nodes << " nodes ("
      << result.registered_images << "/" << result.input_images << " images registered), "
      << result.graph.points << " points, " << result.graph.edges << " edges, " << result.graph.models
      << " model(s)";
  if (result.dense_done) out << "; " << VisibilitySummary(result.visibility);
  out << "\n";
  if (!result.session_scale.empty()) out << "scale: " << result.session_scale << "\n";
  if (!result.session_fingerprints.detail.empty()) out << "fingerprints: " << result.session_fingerprints.detail << "\n";
  return kExitSuccess;
}

int RunMapDensify(const MapDensifyOptions& o, std::ostream& out, std::ostream&) {
  const auto start = std::chrono::steady_clock::now();
  std::string error;
  std::optional<core::Map> map = core::ReadMap(o.map, &error);
  if (!map) Fail(error);
  std::error_code ec;
  if (!fs::is_directory(o.workspace, ec)) Fail(o.workspace.string() + ": not a folder");
  auto image_path = [&](const core::Node& node) {
    if (o.images) return *o.images / node.image_name;
    return o.workspace / "images" / map->traces.at(node.trace_id).name / node.image_name;
  };
  auto say = [&](const std::string& stage, const std::string& message) {
    char elapsed[32];
    std::snprintf(elapsed, sizeof(elapsed), "%.1f s", SecondsSince(start));
    out << "[" << stage << "] " << message << " (elapsed " << elapsed << ")\n" << std::flush;
  };
  say("read", o.map.string() + ": " + std::to_string(map->nodes.size()) + " nodes, " +
                  std::to_string(map->points.size()) + " points, " + std::to_string(map->models.size()) +
                  " model(s)");
  std::vector<StageTiming> timings;
  DenseStereoStats stereo_stats;
  VisibilityStats visibility_stats;
  if (!RunDenseVisibility(&*map, image_path, o.stereo, o.visibility, o.colmap, o.workspace, say, &timings,
                          &stereo_stats, &visibility_stats, nullptr, &error)) {
    Fail(error);
  }
  map->metadata.provenance.command += " && " + o.command_line;
  const auto write_start = std::chrono::steady_clock::now();
  if (!core::WriteMap(*map, o.out, &error)) Fail(error);
  timings.push_back({"write", SecondsSince(write_start), std::to_string(fs::file_size(o.out, ec)) + " bytes"});
  PrintStageTable(timings, out);
  out << "densified " << o.out.string() << ": " << VisibilitySummary(visibility_stats) << "\n";
  return kExitSuccess;
}

int RunMapExport(const MapExportOptions& o, std::ostream& out, std::ostream&) {
  std::string error;
  const std::optional<core::Map> map = core::ReadMap(o.map, &error);
  if (!map) Fail(error);
  // Written next to the target and renamed, so a failed export leaves no partial file.
  const std::string temporary = o.ply + ".tmp";
  {
    std::ofstream file(temporary, std::ios::trunc);
    if (!file) Fail(o.ply + ": cannot write");
    file << "ply\nformat ascii 1.0\ncomment EM-LOC map " << o.map
         << " (points; camera centres in red)\nelement vertex " << map->points.size() + map->nodes.size()
         << "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\n"
            "property uchar green\nproperty uchar blue\nend_header\n";
    char line[160];
    for (const core::Point& p : map->points) {
      const core::Rgb rgb = p.rgb.value_or(core::Rgb{200, 200, 200});
      std::snprintf(line, sizeof(line), "%.7g %.7g %.7g %u %u %u\n", p.point_in_world.x(), p.point_in_world.y(),
                    p.point_in_world.z(), unsigned{rgb.r}, unsigned{rgb.g}, unsigned{rgb.b});
      file << line;
    }
    for (const core::Node& n : map->nodes) {
      const Eigen::Vector3d& c = n.world_from_camera.translation;
      std::snprintf(line, sizeof(line), "%.7g %.7g %.7g 255 0 0\n", c.x(), c.y(), c.z());
      file << line;
    }
    file.flush();
    if (!file) {
      std::remove(temporary.c_str());
      Fail(o.ply + ": write failed");
    }
  }
  std::error_code ec;
  fs::rename(temporary, o.ply, ec);
  if (ec) {
    std::remove(temporary.c_str());
    Fail(o.ply + ": cannot rename into place: " + ec.message());
  }
  out << "wrote " << o.ply << ": " << map->points.size() << " points, " << map->nodes.size()
      << " camera centres\n";
  return kExitSuccess;
}

int RunMapSimulateSidechannels(const MapSimulateOptions& o, std::ostream& out, std::ostream& err) {
  std::string error;
  std::optional<core::Map> map = core::ReadMap(o.map, &error);
  if (!map) Fail(error);
  simulation::TrajectoryOptions options;
  options.metres_per_unit = o.metres_per_unit;
  const std::optional<simulation::Trajectory> path = simulation::TrajectoryFromMap(*map, options, &error);
  if (!path) Fail(error);
  err << "simulate-sidechannels: scale: " << path->scale_note() << "\n";
  simulation::FingerprintStats stats;
  if (!simulation::AttachSimulatedFingerprints(&*map, path->frame(), simulation::SensorModel{}, o.seed, &stats,
                                               &error)) {
    Fail(error);
  }
  map->metadata.provenance.source_traces.back() += "; scale: " + path->scale_note();
  if (!map->Validate(&error)) Fail(error);
  if (!core::WriteMap(*map, o.out, &error)) Fail(error);
  out << "wrote " << o.out << ": SIMULATED side channels on " << stats.nodes << " nodes ("
      << stats.mean_aps_per_node << " APs per node on average, " << stats.magnetic_sequences
      << " magnetic sequences), seed " << o.seed << "\n";
  return kExitSuccess;
}

int RunMapRadio(const MapRadioOptions& o, std::ostream& out, std::ostream& err) {
  std::string error;
  size_t walks = 0;
  err << "radio: reading the mapping walks of " << o.floor << "\n";
  const auto start = std::chrono::steady_clock::now();
  const std::optional<sidechannel::RadioGraph> graph =
      localizer::BuildFloorRadioGraph(o.floor, o.exclude_walks, &walks, &error);
  if (!graph) Fail(error);
  core::Map map = sidechannel::ToCoreMap(*graph, sidechannel::RadioGraphOptions{});
  // The surveyed walks' own scans and magnetometer samples at their ground-truth waypoints.
  for (core::Fingerprint& f : map.fingerprints) f.source = core::FingerprintSource::kMeasured;
  map.metadata.provenance.tool = "emloc_map";
  map.metadata.provenance.tool_version = "0.1.0 (radio graph of surveyed mapping walks)";
  map.metadata.provenance.command = o.command_line;
  map.metadata.provenance.created = core::Timestamp::FromNanoseconds(
      std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch()).count());
  if (!map.Validate(&error)) Fail(error);
  if (!core::WriteMap(map, o.out, &error)) Fail(error);
  size_t with_wifi = 0;
  for (const sidechannel::RadioNode& n : graph->nodes) with_wifi += !n.wifi.aps.empty();
  out << "wrote " << o.out << ": radio map of " << walks << " mapping walks, " << graph->nodes.size() << " nodes ("
      << with_wifi << " with WiFi), " << graph->edges.size() << " edges, in " << Num(SecondsSince(start)) << " s\n";
  return kExitSuccess;
}

int RunMapFeatures(const MapFeaturesOptions& o, std::ostream& out, std::ostream& err) {
  matcher::FeatureExtractorOptions options;
  options.max_num_features = o.max_features;
  options.max_image_size = o.max_image_size;
  std::vector<fs::path> images;
  for (const auto& entry : fs::directory_iterator(o.images)) {
    if (entry.is_regular_file() && matcher::HasQueryImageExtension(entry.path())) images.push_back(entry.path());
  }
  std::sort(images.begin(), images.end());
  if (images.empty()) Fail("no .jpg, .jpeg or .png image in " + o.images);
  matcher::FeatureCache cache(options);
  const matcher::ImageInputOptions input;
  size_t skipped = 0, features = 0;
  const auto start = std::chrono::steady_clock::now();
  for (size_t i = 0; i < images.size(); ++i) {
    std::ifstream in(images[i], std::ios::binary);
    const std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::string error;
    const std::optional<cv::Mat> gray = matcher::DecodeQueryImage(bytes, input, &error);
    if (!gray) {
      err << "features: " << images[i].filename().string() << ": skipped: " << error << "\n";
      ++skipped;
      continue;
    }
    matcher::QueryFeatures f = matcher::ExtractFeatures(*gray, options);
    features += f.keypoints.size();
    cache.Add(bytes, std::move(f));
    if ((i + 1) % 50 == 0 || i + 1 == images.size()) {
      err << "features: " << i + 1 << "/" << images.size() << " images (" << Num(SecondsSince(start)) << " s)\n";
    }
  }
  std::string error;
  if (!cache.Write(o.out, &error)) Fail(error);
  out << "wrote " << o.out << ": features of " << cache.size() << " images (" << features << " in all, at most "
      << o.max_features << " per image), " << skipped << " skipped\n";
  return kExitSuccess;
}

int RunMapCli(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  CLI::App app("Inspect and create EM-LOC map files. Exit codes: 0 success, 1 runtime error, 2 usage error.",
               "emloc_map");
  tools::UseConventions(app);
  app.require_subcommand(1);
  // The command line as given, for the map's provenance.
  std::string command_line = "emloc_map";
  for (const std::string& a : args) command_line += " " + a;
  tools::CommandRun selected;
  tools::AddCommand(app, "info", "print counts and statistics of a map", BindInfo, RunMapInfo, &selected);
  tools::AddCommand(app, "verify", "read the whole map, checking every chunk and reference", BindVerify,
                    RunMapVerify, &selected);
  tools::AddCommand(app, "synth", "write a SYNTHETIC map (demos, benchmarks, tests)", BindSynth, RunMapSynth,
                    &selected);
  tools::AddCommand<MapBuildOptions>(
      app, "build", "build a map from images with COLMAP",
      [&](CLI::App& a, MapBuildOptions& o) {
        BindBuild(a, o);
        o.command_line = command_line;
      },
      RunMapBuild, &selected);
  tools::AddCommand<MapDensifyOptions>(
      app, "densify", "dense depth + ray-cast visibility for a map built with SfM visibility only",
      [&](CLI::App& a, MapDensifyOptions& o) {
        BindDensify(a, o);
        o.command_line = command_line;
      },
      RunMapDensify, &selected);
  tools::AddCommand(app, "export", "write points and camera centres as ASCII PLY", BindExport, RunMapExport,
                    &selected);
  tools::AddCommand(app, "features", "extract query features of images ahead of a run (a device's feature cache)",
                    BindFeatures, RunMapFeatures, &selected);
  tools::AddCommand<MapRadioOptions>(
      app, "radio", "write the radio-only map of a floor's mapping walks (devices without a camera)",
      [&](CLI::App& a, MapRadioOptions& o) {
        BindRadio(a, o);
        o.command_line = command_line;
      },
      RunMapRadio, &selected);
  tools::AddCommand(app, "simulate-sidechannels",
                    "attach SIMULATED WiFi / magnetic fingerprints to a map's nodes (image-only maps)",
                    BindSimulate, RunMapSimulateSidechannels, &selected);
  return tools::ParseAndRun(app, args, selected, out, err);
}

int RunMapCli(int argc, const char* const* argv, std::ostream& out, std::ostream& err) {
  return RunMapCli(tools::Args(argc, argv), out, err);
}

}  // namespace emloc::mapping
