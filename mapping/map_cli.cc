#include "mapping/map_cli.h"

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstdio>
#include <exception>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <fstream>

#include "components/core/map_io.h"
#include "components/core/synthetic_map.h"
#include "components/simulation/simulate.h"
#include "components/simulation/trajectory.h"
#include "mapping/mapping_pipeline.h"

namespace emloc::mapping {
namespace {

constexpr char kUsage[] =
    "usage: emloc_map <command> [options]\n"
    "\n"
    "Inspect and create EM-LOC map files.\n"
    "\n"
    "commands:\n"
    "  info MAP [--json]                  print counts and statistics of a map\n"
    "  verify MAP                         read the whole map, checking every chunk and reference\n"
    "  synth --nodes N --points M OUT     write a SYNTHETIC map (demos, benchmarks, tests)\n"
    "  build --images DIR --workspace WS --out MAP   build a map from images with COLMAP\n"
    "  densify --map IN --workspace WS --out OUT     dense depth + ray-cast visibility for a\n"
    "                                     map built with SfM visibility only\n"
    "  export MAP --ply OUT.ply           write points and camera centres as ASCII PLY\n"
    "  simulate-sidechannels --map IN --out OUT   attach SIMULATED WiFi / magnetic\n"
    "                                     fingerprints to a map's nodes (image-only maps)\n"
    "\n"
    "Run `emloc_map <command> --help` for a command's options.\n"
    "Exit codes: 0 success, 1 runtime error, 2 usage error.\n";

constexpr char kSimulateUsage[] =
    "usage: emloc_map simulate-sidechannels --map IN --out OUT [--metres-per-unit X] [--seed S]\n"
    "\n"
    "Attaches SIMULATED side channels to every node of a map (for image data without radio):\n"
    "a WiFi fingerprint (mean / std per AP over a few simulated scans at the camera centre) and\n"
    "the magnetic magnitude sequence over the 10 m walked before the node, from the sensor\n"
    "simulator (components/simulation, model calibrated on ILC site1/F3). The sensor_sim\n"
    "component with the same --seed walks the same simulated world. The map's provenance\n"
    "records that its side channels are simulated. OUT is written atomically.\n"
    "\n"
    "  --map IN              input map\n"
    "  --out OUT             output map (may not be IN)\n"
    "  --metres-per-unit X   metres per map unit (required unless the map's units are metres)\n"
    "  --seed S              simulated world seed (default 1)\n";

constexpr char kInfoUsage[] =
    "usage: emloc_map info MAP [--json]\n"
    "\n"
    "Prints the map's format version, units, scale source and the numbers of nodes, points,\n"
    "edges, traces and models, the file size in bytes and the mean number of visible points per\n"
    "node. Reads only the header and index (fast on maps of any size); use `verify` to check\n"
    "every chunk.\n"
    "\n"
    "  --json    print one JSON object (keys nodes, points, edges, traces, models, bytes,\n"
    "            mean_visible_points_per_node, scale_source, ...)\n";

constexpr char kVerifyUsage[] =
    "usage: emloc_map verify MAP\n"
    "\n"
    "Reads the whole map into memory and checks every CRC, the index, every value and every\n"
    "reference. Prints \"ok\" and the summary, or the first problem.\n";

constexpr char kSynthUsage[] =
    "usage: emloc_map synth --nodes N --points M [--traces T] [--seed S]\n"
    "                       [--max-visible K] [--no-fingerprints] OUT\n"
    "\n"
    "Writes a SYNTHETIC map to OUT: N nodes along a simulated corridor walk, M points with\n"
    "seeded random SIFT-like descriptors, odometry edges and simulated WiFi / magnetic / BoW\n"
    "fingerprints. No real data is involved; use it for demos, benchmarks and tests.\n"
    "\n"
    "  --nodes N           number of nodes (required, >= 1)\n"
    "  --points M          number of points (required, >= 1)\n"
    "  --traces T          number of traces (default 2, at most N)\n"
    "  --seed S            random seed (default 20261213)\n"
    "  --max-visible K     cap on visible points per node (default 1000)\n"
    "  --no-fingerprints   omit the side-channel fingerprints\n";

constexpr char kBuildUsage[] =
    "usage: emloc_map build --images DIR [--images DIR2 ...] --workspace WS --out MAP\n"
    "                       [--scale none|known:IMG_A,IMG_B,METRES] [--every N]\n"
    "                       [--max-features N] [--peak-threshold X]\n"
    "                       [--matcher auto|sequential|exhaustive] [--overlap N]\n"
    "                       [--vocab-tree FILE] [--init-min-tri-angle DEG]\n"
    "                       [--init-min-num-inliers N] [--camera-model NAME]\n"
    "                       [--camera-params LIST] [--intrinsics auto|refine|fixed-then-refine]\n"
    "                       [--threads N] [--dsp] [--affine] [--colmap PATH] [--no-dense]\n"
    "                       [--dense-width N] [--no-merge]\n"
    "\n"
    "Builds a map from image folders (one folder = one trace, images in file-name order) with\n"
    "the colmap binary (CPU): feature extraction, matching, incremental mapping; then the graph\n"
    "(node per registered image, odometry edges, points with the track-medoid SIFT descriptor,\n"
    "visibility from the SfM observations); then dense depth maps (OpenCV SGBM on neighbouring\n"
    "registered pairs rectified from the SfM poses; colmap's patch_match_stereo needs CUDA) and\n"
    "ray-casting: unoccluded points in a node's frustum join its visible points.\n"
    "When COLMAP splits the scene into sub-models, each is moved into the largest one's frame by\n"
    "a 7-DoF similarity fitted (RANSAC) to the 3D points its verified cross matches link, the\n"
    "linked points are fused and the joined model is bundle-adjusted once; a sub-model with too\n"
    "few agreeing links stays a separate model.\n"
    "COLMAP's database, models and full logs stay in WS (logs in WS/logs/). The map is written\n"
    "atomically: on failure no map file is left.\n"
    "\n"
    "  --images DIR             a trace folder (repeatable)\n"
    "  --workspace WS           work folder (created)\n"
    "  --out MAP                map file to write\n"
    "  --scale S                none (default; units unknown) or known:IMG_A,IMG_B,METRES\n"
    "                           (the two camera centres are METRES apart)\n"
    "  --every N                use every N-th image of each folder (default 1)\n"
    "  --max-features N         SIFT features per image (default 8192)\n"
    "  --peak-threshold X       SIFT peak threshold (default 0.00667; lower for low texture)\n"
    "  --matcher M              auto (exhaustive up to 40 images), sequential or exhaustive\n"
    "  --overlap N              sequential matching overlap (default 10)\n"
    "  --vocab-tree FILE        enables loop detection in sequential matching\n"
    "  --init-min-tri-angle D   initial pair triangulation angle, degrees (default 16)\n"
    "  --init-min-num-inliers N initial pair inliers (default 100)\n"
    "  --camera-model NAME      COLMAP camera model (default SIMPLE_RADIAL)\n"
    "  --camera-params LIST     known intrinsics in COLMAP's order for the model, e.g.\n"
    "                           SIMPLE_RADIAL f,cx,cy,k (default: unknown, COLMAP guesses)\n"
    "  --intrinsics I           refine: COLMAP refines them from the first pair on;\n"
    "                           fixed-then-refine: fixed while mapping, refined once at the end\n"
    "                           (steadier on forward-moving walks); auto (default): refine, and\n"
    "                           when < 90 % of the images register, fixed-then-refine too,\n"
    "                           keeping the run with more images\n"
    "  --threads N              threads per COLMAP stage (default 2)\n"
    "  --dsp, --affine          domain-size pooling / affine-shape SIFT (slower)\n"
    "  --colmap PATH            the colmap executable (default: colmap in PATH)\n"
    "  --no-dense               skip dense stereo and ray-casting (SfM visibility only)\n"
    "  --dense-width N          depth map width cap in pixels (default 320)\n"
    "  --no-merge               keep COLMAP's sub-models apart (each its own frame)\n";

constexpr char kDensifyUsage[] =
    "usage: emloc_map densify --map IN --workspace WS --out OUT [--images DIR]\n"
    "                         [--dense-width N] [--colmap PATH]\n"
    "\n"
    "Adds dense depth and ray-cast visibility to a map built with SfM visibility only (e.g. a\n"
    "`build --no-dense`, or a build from before dense stereo existed), reusing its workspace:\n"
    "node images are read from WS/images/<trace>/<image> (or DIR/<image> with --images).\n"
    "Prints the time of the dense and visibility stages and the mean visible points per node\n"
    "from SfM observations and after ray-casting. OUT is written atomically.\n"
    "\n"
    "  --map IN          the map to densify\n"
    "  --workspace WS    the build's workspace (images, scratch for the patch_match probe)\n"
    "  --out OUT         map file to write (may not be IN)\n"
    "  --images DIR      read every node's image from DIR instead\n"
    "  --dense-width N   depth map width cap in pixels (default 320)\n"
    "  --colmap PATH     the colmap executable probed for CUDA patch_match_stereo\n";

constexpr char kExportUsage[] =
    "usage: emloc_map export MAP --ply OUT.ply\n"
    "\n"
    "Writes the map's points (their colour, grey without one) and the camera centres of its\n"
    "nodes (red) as an ASCII PLY file, viewable in MeshLab.\n";

// A usage error: printed with a hint, exit code 2.
struct UsageError {
  std::string message;
};

int Error(std::ostream& err, const std::string& message, int code) {
  // One line, whatever the message holds.
  std::string line = message;
  for (char& c : line) {
    if (c == '\n' || c == '\r') c = ' ';
  }
  err << "emloc_map: error: " << line << "\n";
  return code;
}

bool IsHelp(const std::string& arg) { return arg == "--help" || arg == "-h"; }

std::string JsonString(const std::string& s) {
  std::string out = "\"";
  for (unsigned char c : s) {
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\t':
        out += "\\t";
        break;
      default:
        if (c < 0x20) {
          char buffer[8];
          std::snprintf(buffer, sizeof(buffer), "\\u%04x", c);
          out += buffer;
        } else {
          out += static_cast<char>(c);
        }
    }
  }
  return out + "\"";
}

std::string FormatDouble(double value) {
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), "%.6g", value);
  return buffer;
}

uint64_t ParseCount(const std::string& flag, const std::string& text, uint64_t max) {
  if (text.empty() || text.find_first_not_of("0123456789") != std::string::npos) {
    throw UsageError{flag + " needs a non-negative integer, got \"" + text + "\""};
  }
  try {
    const unsigned long long value = std::stoull(text);
    if (value > max) throw UsageError{flag + " must be at most " + std::to_string(max)};
    return value;
  } catch (const std::out_of_range&) {
    throw UsageError{flag + " is out of range: " + text};
  }
}

void PrintSummary(const core::MapSummary& s, std::ostream& out) {
  out << "format version:               " << s.format_version << "\n"
      << "units:                        " << s.units << "\n"
      << "scale source:                 " << core::ScaleSourceName(s.scale_source) << " (factor "
      << FormatDouble(s.scale_factor) << ")\n"
      << "nodes:                        " << s.num_nodes << "\n"
      << "points:                       " << s.num_points << "\n"
      << "edges:                        " << s.num_edges << "\n"
      << "fingerprints:                 " << s.num_fingerprints << "\n"
      << "traces:                       " << s.num_traces << "\n"
      << "models:                       " << s.num_models << "\n"
      << "cameras:                      " << s.num_cameras << "\n"
      << "bytes:                        " << s.num_bytes << "\n"
      << "mean visible points per node: " << FormatDouble(s.mean_visible_points_per_node) << "\n";
}

int RunInfo(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  bool json = false;
  std::optional<std::string> path;
  for (const std::string& arg : args) {
    if (IsHelp(arg)) {
      out << kInfoUsage;
      return kExitSuccess;
    }
    if (arg == "--json") {
      json = true;
    } else if (!arg.empty() && arg[0] == '-') {
      throw UsageError{"info: unknown option " + arg};
    } else if (path) {
      throw UsageError{"info: more than one MAP given"};
    } else {
      path = arg;
    }
  }
  if (!path) throw UsageError{"info: missing MAP"};
  core::MapReader reader;
  std::string error;
  if (!reader.Open(*path, &error)) return Error(err, error, kExitRuntimeError);
  const core::MapSummary summary = reader.Summary();
  if (json) {
    out << SummaryToJson(summary, &reader.metadata()) << "\n";
  } else {
    out << "map:                          " << *path << "\n";
    PrintSummary(summary, out);
    out << "made by:                      " << reader.metadata().provenance.tool << " "
        << reader.metadata().provenance.tool_version << "\n";
  }
  return kExitSuccess;
}

int RunVerify(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  std::optional<std::string> path;
  for (const std::string& arg : args) {
    if (IsHelp(arg)) {
      out << kVerifyUsage;
      return kExitSuccess;
    }
    if (!arg.empty() && arg[0] == '-') throw UsageError{"verify: unknown option " + arg};
    if (path) throw UsageError{"verify: more than one MAP given"};
    path = arg;
  }
  if (!path) throw UsageError{"verify: missing MAP"};
  std::string error;
  const std::optional<core::Map> map = core::ReadMap(*path, &error);
  if (!map) return Error(err, error, kExitRuntimeError);
  core::MapSummary summary = core::Summarize(*map);
  std::error_code ec;
  summary.num_bytes = std::filesystem::file_size(*path, ec);
  out << "ok: " << *path << "\n";
  PrintSummary(summary, out);
  return kExitSuccess;
}

int RunSynth(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  core::SyntheticMapOptions options;
  std::optional<uint64_t> nodes, points;
  std::optional<std::string> path;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& arg = args[i];
    if (IsHelp(arg)) {
      out << kSynthUsage;
      return kExitSuccess;
    }
    auto value = [&]() -> const std::string& {
      if (i + 1 >= args.size()) throw UsageError{"synth: " + arg + " needs a value"};
      return args[++i];
    };
    if (arg == "--nodes") {
      nodes = ParseCount(arg, value(), 0xFFFFFFFEull);
    } else if (arg == "--points") {
      points = ParseCount(arg, value(), 0xFFFFFFFEull);
    } else if (arg == "--traces") {
      options.num_traces = static_cast<uint32_t>(ParseCount(arg, value(), 0xFFFFFFFEull));
    } else if (arg == "--seed") {
      options.seed = ParseCount(arg, value(), UINT64_MAX);
    } else if (arg == "--max-visible") {
      options.max_visible_points_per_node =
          static_cast<uint32_t>(ParseCount(arg, value(), 0xFFFFFFFEull));
    } else if (arg == "--no-fingerprints") {
      options.with_fingerprints = false;
    } else if (!arg.empty() && arg[0] == '-') {
      throw UsageError{"synth: unknown option " + arg};
    } else if (path) {
      throw UsageError{"synth: more than one OUT given"};
    } else {
      path = arg;
    }
  }
  if (!nodes || !points) throw UsageError{"synth: --nodes and --points are required"};
  if (!path) throw UsageError{"synth: missing OUT"};
  options.num_nodes = static_cast<uint32_t>(*nodes);
  options.num_points = static_cast<uint32_t>(*points);
  options.num_traces = std::min(options.num_traces, options.num_nodes);
  std::string error;
  if (!options.Check(&error)) throw UsageError{"synth: " + error};
  const auto start = std::chrono::steady_clock::now();
  if (!core::WriteSyntheticMap(options, *path, &error)) {
    return Error(err, error, kExitRuntimeError);
  }
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::error_code ec;
  const uintmax_t bytes = std::filesystem::file_size(*path, ec);
  out << "wrote synthetic map " << *path << ": " << options.num_nodes << " nodes, "
      << options.num_points << " points, " << bytes << " bytes in " << FormatDouble(seconds)
      << " s\n";
  return kExitSuccess;
}

double ParseDouble(const std::string& flag, const std::string& text) {
  char* end = nullptr;
  const double value = std::strtod(text.c_str(), &end);
  if (text.empty() || end != text.c_str() + text.size() || !std::isfinite(value)) {
    throw UsageError{flag + " needs a number, got \"" + text + "\""};
  }
  return value;
}

std::string CommandLine(const std::string& command, const std::vector<std::string>& args) {
  std::string line = "emloc_map " + command;
  for (const std::string& a : args) line += " " + a;
  return line;
}

int RunBuild(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  MappingPipelineOptions options;
  std::string scale_text = "none";
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& arg = args[i];
    if (IsHelp(arg)) {
      out << kBuildUsage;
      return kExitSuccess;
    }
    auto value = [&]() -> const std::string& {
      if (i + 1 >= args.size()) throw UsageError{"build: " + arg + " needs a value"};
      return args[++i];
    };
    auto count = [&](uint64_t max) { return static_cast<int>(ParseCount(arg, value(), max)); };
    if (arg == "--images") {
      options.image_dirs.emplace_back(value());
    } else if (arg == "--workspace") {
      options.workspace = value();
    } else if (arg == "--out") {
      options.output = value();
    } else if (arg == "--scale") {
      scale_text = value();
    } else if (arg == "--every") {
      options.every = count(1000000);
    } else if (arg == "--max-features") {
      options.colmap.max_num_features = count(1000000);
    } else if (arg == "--peak-threshold") {
      options.colmap.peak_threshold = ParseDouble(arg, value());
    } else if (arg == "--matcher") {
      const auto matcher = ColmapMatcherFromName(value());
      if (!matcher) throw UsageError{"build: --matcher must be auto, sequential or exhaustive"};
      options.colmap.matcher = *matcher;
    } else if (arg == "--overlap") {
      options.colmap.sequential_overlap = count(100000);
    } else if (arg == "--vocab-tree") {
      options.colmap.vocab_tree_path = value();
    } else if (arg == "--init-min-tri-angle") {
      options.colmap.init_min_tri_angle = ParseDouble(arg, value());
    } else if (arg == "--init-min-num-inliers") {
      options.colmap.init_min_num_inliers = count(1000000);
    } else if (arg == "--camera-model") {
      options.colmap.camera_model = value();
    } else if (arg == "--camera-params") {
      options.colmap.camera_params = value();
    } else if (arg == "--intrinsics") {
      const auto intrinsics = IntrinsicsFromName(value());
      if (!intrinsics) throw UsageError{"build: --intrinsics must be auto, refine or fixed-then-refine"};
      options.colmap.mapper_intrinsics = *intrinsics;
    } else if (arg == "--threads") {
      options.colmap.num_threads = count(1024);
    } else if (arg == "--dsp") {
      options.colmap.domain_size_pooling = true;
    } else if (arg == "--affine") {
      options.colmap.estimate_affine_shape = true;
    } else if (arg == "--colmap") {
      options.colmap.colmap_binary = value();
    } else if (arg == "--no-dense") {
      options.dense = false;
    } else if (arg == "--no-merge") {
      options.merge_models = false;
    } else if (arg == "--dense-width") {
      options.stereo.max_width = count(100000);
    } else {
      throw UsageError{"build: unknown argument " + arg};
    }
  }
  if (options.image_dirs.empty()) throw UsageError{"build: --images is required"};
  if (options.workspace.empty()) throw UsageError{"build: --workspace is required"};
  if (options.output.empty()) throw UsageError{"build: --out is required"};
  std::string error;
  const auto scale = ParseScaleSpec(scale_text, &error);
  if (!scale) throw UsageError{"build: " + error};
  options.graph.scale = *scale;
  options.graph.command = CommandLine("build", args);
  if (!options.Check(&error)) throw UsageError{"build: " + error};
  const MappingPipelineResult result = RunMappingPipeline(options, out);
  if (!result.ok) return Error(err, "build: " + result.error, kExitRuntimeError);
  out << "built " << options.output.string() << ": " << result.graph.nodes << " nodes ("
      << result.registered_images << "/" << result.input_images << " images registered), "
      << result.graph.points << " points, " << result.graph.edges << " edges, "
      << result.graph.models << " model(s)";
  if (result.dense_done) out << "; " << VisibilitySummary(result.visibility);
  out << "\n";
  return kExitSuccess;
}

int RunDensify(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  std::optional<std::filesystem::path> in, workspace, output, images;
  DenseStereoOptions stereo;
  VisibilityOptions visibility;
  std::string colmap = "colmap";
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& arg = args[i];
    if (IsHelp(arg)) {
      out << kDensifyUsage;
      return kExitSuccess;
    }
    auto value = [&]() -> const std::string& {
      if (i + 1 >= args.size()) throw UsageError{"densify: " + arg + " needs a value"};
      return args[++i];
    };
    if (arg == "--map") {
      in = value();
    } else if (arg == "--workspace") {
      workspace = value();
    } else if (arg == "--out") {
      output = value();
    } else if (arg == "--images") {
      images = value();
    } else if (arg == "--dense-width") {
      stereo.max_width = static_cast<int>(ParseCount(arg, value(), 100000));
    } else if (arg == "--colmap") {
      colmap = value();
    } else {
      throw UsageError{"densify: unknown argument " + arg};
    }
  }
  if (!in || !workspace || !output) {
    throw UsageError{"densify: --map, --workspace and --out are required"};
  }
  std::error_code ec;
  if (std::filesystem::equivalent(*in, *output, ec)) {
    throw UsageError{"densify: --out must differ from --map"};
  }
  std::string error;
  if (!stereo.Check(&error)) throw UsageError{"densify: " + error};
  const auto start = std::chrono::steady_clock::now();
  std::optional<core::Map> map = core::ReadMap(*in, &error);
  if (!map) return Error(err, "densify: " + error, kExitRuntimeError);
  if (!std::filesystem::is_directory(*workspace, ec)) {
    return Error(err, "densify: " + workspace->string() + ": not a folder", kExitRuntimeError);
  }
  auto image_path = [&](const core::Node& node) {
    if (images) return *images / node.image_name;
    return *workspace / "images" / map->traces.at(node.trace_id).name / node.image_name;
  };
  auto say = [&](const std::string& stage, const std::string& message) {
    char elapsed[32];
    std::snprintf(elapsed, sizeof(elapsed), "%.1f s",
                  std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    out << "[" << stage << "] " << message << " (elapsed " << elapsed << ")\n" << std::flush;
  };
  say("read", in->string() + ": " + std::to_string(map->nodes.size()) + " nodes, " +
                  std::to_string(map->points.size()) + " points, " +
                  std::to_string(map->models.size()) + " model(s)");
  std::vector<StageTiming> timings;
  DenseStereoStats stereo_stats;
  VisibilityStats visibility_stats;
  if (!RunDenseVisibility(&*map, image_path, stereo, visibility, colmap, *workspace, say, &timings,
                          &stereo_stats, &visibility_stats, nullptr, &error)) {
    return Error(err, "densify: " + error, kExitRuntimeError);
  }
  map->metadata.provenance.command += " && " + CommandLine("densify", args);
  const auto write_start = std::chrono::steady_clock::now();
  if (!core::WriteMap(*map, *output, &error)) return Error(err, "densify: " + error, kExitRuntimeError);
  timings.push_back({"write",
                     std::chrono::duration<double>(std::chrono::steady_clock::now() - write_start)
                         .count(),
                     std::to_string(std::filesystem::file_size(*output, ec)) + " bytes"});
  PrintStageTable(timings, out);
  out << "densified " << output->string() << ": " << VisibilitySummary(visibility_stats) << "\n";
  return kExitSuccess;
}

int RunExport(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  std::optional<std::string> path, ply;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& arg = args[i];
    if (IsHelp(arg)) {
      out << kExportUsage;
      return kExitSuccess;
    }
    if (arg == "--ply") {
      if (i + 1 >= args.size()) throw UsageError{"export: --ply needs a value"};
      ply = args[++i];
    } else if (!arg.empty() && arg[0] == '-') {
      throw UsageError{"export: unknown option " + arg};
    } else if (path) {
      throw UsageError{"export: more than one MAP given"};
    } else {
      path = arg;
    }
  }
  if (!path) throw UsageError{"export: missing MAP"};
  if (!ply) throw UsageError{"export: --ply OUT.ply is required"};
  std::string error;
  const std::optional<core::Map> map = core::ReadMap(*path, &error);
  if (!map) return Error(err, error, kExitRuntimeError);
  // Written next to the target and renamed, so a failed export leaves no partial file.
  const std::string temporary = *ply + ".tmp";
  {
    std::ofstream file(temporary, std::ios::trunc);
    if (!file) return Error(err, *ply + ": cannot write", kExitRuntimeError);
    file << "ply\nformat ascii 1.0\ncomment EM-LOC map " << *path
         << " (points; camera centres in red)\nelement vertex "
         << map->points.size() + map->nodes.size()
         << "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\n"
            "property uchar green\nproperty uchar blue\nend_header\n";
    char line[160];
    for (const core::Point& p : map->points) {
      const core::Rgb rgb = p.rgb.value_or(core::Rgb{200, 200, 200});
      std::snprintf(line, sizeof(line), "%.7g %.7g %.7g %u %u %u\n", p.point_in_world.x(),
                    p.point_in_world.y(), p.point_in_world.z(), unsigned{rgb.r}, unsigned{rgb.g},
                    unsigned{rgb.b});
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
      return Error(err, *ply + ": write failed", kExitRuntimeError);
    }
  }
  std::error_code ec;
  std::filesystem::rename(temporary, *ply, ec);
  if (ec) {
    std::remove(temporary.c_str());
    return Error(err, *ply + ": cannot rename into place: " + ec.message(), kExitRuntimeError);
  }
  out << "wrote " << *ply << ": " << map->points.size() << " points, " << map->nodes.size()
      << " camera centres\n";
  return kExitSuccess;
}

int RunSimulateSidechannels(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  std::optional<std::string> input, output;
  simulation::TrajectoryOptions options;
  uint64_t seed = 1;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& arg = args[i];
    if (IsHelp(arg)) {
      out << kSimulateUsage;
      return kExitSuccess;
    }
    if (arg == "--map" || arg == "--out" || arg == "--metres-per-unit" || arg == "--seed") {
      if (i + 1 >= args.size()) throw UsageError{"simulate-sidechannels: " + arg + " needs a value"};
      const std::string value = args[++i];
      if (arg == "--map") {
        input = value;
      } else if (arg == "--out") {
        output = value;
      } else if (arg == "--metres-per-unit") {
        char* end = nullptr;
        const double v = std::strtod(value.c_str(), &end);
        if (end == value.c_str() || *end != '\0' || !std::isfinite(v) || v <= 0.0) {
          throw UsageError{"simulate-sidechannels: --metres-per-unit must be a number > 0, got '" + value + "'"};
        }
        options.metres_per_unit = v;
      } else {
        char* end = nullptr;
        const unsigned long long v = std::strtoull(value.c_str(), &end, 10);
        if (end == value.c_str() || *end != '\0' || value[0] == '-') {
          throw UsageError{"simulate-sidechannels: --seed must be a non-negative integer, got '" + value + "'"};
        }
        seed = v;
      }
    } else {
      throw UsageError{"simulate-sidechannels: unknown argument " + arg};
    }
  }
  if (!input || !output) throw UsageError{"simulate-sidechannels: --map and --out are required"};
  if (*input == *output) throw UsageError{"simulate-sidechannels: --out must differ from --map"};
  std::string error;
  std::optional<core::Map> map = core::ReadMap(*input, &error);
  if (!map) return Error(err, error, kExitRuntimeError);
  const std::optional<simulation::Trajectory> path = simulation::TrajectoryFromMap(*map, options, &error);
  if (!path) return Error(err, "simulate-sidechannels: " + error, kExitRuntimeError);
  err << "simulate-sidechannels: scale: " << path->scale_note() << "\n";
  simulation::FingerprintStats stats;
  if (!simulation::AttachSimulatedFingerprints(&*map, path->frame(), simulation::SensorModel{}, seed, &stats, &error)) {
    return Error(err, "simulate-sidechannels: " + error, kExitRuntimeError);
  }
  map->metadata.provenance.source_traces.back() += "; scale: " + path->scale_note();
  if (!map->Validate(&error)) return Error(err, "simulate-sidechannels: " + error, kExitRuntimeError);
  if (!core::WriteMap(*map, *output, &error)) return Error(err, "simulate-sidechannels: " + error, kExitRuntimeError);
  out << "wrote " << *output << ": SIMULATED side channels on " << stats.nodes << " nodes (" << stats.mean_aps_per_node
      << " APs per node on average, " << stats.magnetic_sequences << " magnetic sequences), seed " << seed << "\n";
  return kExitSuccess;
}

}  // namespace

std::string SummaryToJson(const core::MapSummary& s, const core::MapMetadata* metadata) {
  std::ostringstream json;
  json << "{\"nodes\":" << s.num_nodes << ",\"points\":" << s.num_points
       << ",\"edges\":" << s.num_edges << ",\"traces\":" << s.num_traces
       << ",\"models\":" << s.num_models << ",\"bytes\":" << s.num_bytes
       << ",\"mean_visible_points_per_node\":" << FormatDouble(s.mean_visible_points_per_node)
       << ",\"scale_source\":" << JsonString(core::ScaleSourceName(s.scale_source))
       << ",\"scale_factor\":" << FormatDouble(s.scale_factor)
       << ",\"format_version\":" << s.format_version << ",\"units\":" << JsonString(s.units)
       << ",\"cameras\":" << s.num_cameras << ",\"fingerprints\":" << s.num_fingerprints;
  if (metadata) {
    json << ",\"made_by\":"
         << JsonString(metadata->provenance.tool + " " + metadata->provenance.tool_version);
  }
  json << "}";
  return json.str();
}

int RunMapCli(int argc, const char* const* argv, std::ostream& out, std::ostream& err) {
  std::vector<std::string> args;
  for (int i = 1; i < argc; ++i) args.emplace_back(argv[i]);
  try {
    if (args.empty()) return Error(err, "missing command (see emloc_map --help)", kExitUsage);
    const std::string command = args[0];
    const std::vector<std::string> rest(args.begin() + 1, args.end());
    if (IsHelp(command)) {
      out << kUsage;
      return kExitSuccess;
    }
    if (command == "info") return RunInfo(rest, out, err);
    if (command == "verify") return RunVerify(rest, out, err);
    if (command == "synth") return RunSynth(rest, out, err);
    if (command == "build") return RunBuild(rest, out, err);
    if (command == "densify") return RunDensify(rest, out, err);
    if (command == "export") return RunExport(rest, out, err);
    if (command == "simulate-sidechannels") return RunSimulateSidechannels(rest, out, err);
    return Error(err, "unknown command \"" + command + "\" (see emloc_map --help)", kExitUsage);
  } catch (const UsageError& e) {
    return Error(err, e.message + " (see emloc_map --help)", kExitUsage);
  } catch (const std::exception& e) {
    return Error(err, e.what(), kExitRuntimeError);
  }
}

}  // namespace emloc::mapping
