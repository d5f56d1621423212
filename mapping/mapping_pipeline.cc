#include "emloc/mapping/mapping_pipeline.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <set>

#include <opencv2/imgcodecs.hpp>

#include "emloc/core/map_io.h"
#include "emloc/mapping/colmap_database.h"
#include "emloc/mapping/colmap_model.h"

namespace emloc::mapping {
namespace {

using Clock = std::chrono::steady_clock;

bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

double Since(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

std::string Seconds(double s) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.1f s", s);
  return buffer;
}

std::string Lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string JoinNames(const std::vector<std::string>& names, size_t max = 5) {
  std::string out;
  for (size_t i = 0; i < names.size() && i < max; ++i) out += (i ? ", " : "") + names[i];
  if (names.size() > max) out += ", ... (" + std::to_string(names.size()) + " in all)";
  return out;
}

// "images without overlap (no verified match with any other image): a.png, b.png", or "" when
// every image has a verified partner or the database cannot be read.
std::string IsolatedImages(const std::filesystem::path& database_path) {
  std::error_code ec;
  if (!std::filesystem::exists(database_path, ec)) return "";
  ColmapDatabase database;
  std::string error;
  if (!database.Open(database_path, &error)) return "";
  const auto images = database.ReadImages(&error);
  const auto partners = database.ReadVerifiedPartnerCounts(&error);
  if (!images || !partners) return "";
  std::vector<std::string> isolated;
  for (const ColmapDatabaseImage& image : *images) {
    if (!partners->count(image.image_id)) isolated.push_back(image.name);
  }
  if (isolated.empty()) return "";
  return std::to_string(isolated.size()) + " of " + std::to_string(images->size()) +
         " images without overlap (no verified match with any other image): " +
         JoinNames(isolated, 10);
}

}  // namespace

bool MappingPipelineOptions::Check(std::string* error) const {
  if (image_dirs.empty() && session_dirs.empty()) return SetError(error, "no --images folder or --session given");
  if (workspace.empty()) return SetError(error, "no --workspace given");
  if (output.empty()) return SetError(error, "no --out map given");
  if (every < 1) return SetError(error, "--every must be >= 1");
  if (!colmap.Check(error)) return false;
  if (!stereo.Check(error) || !visibility.Check(error)) return false;
  if (merge_models && !merge.Check(error)) return false;
  if (check_cameras && !camera_checks.Check(error)) return false;
  if (!session_dirs.empty() && !session_fingerprints.Check(error)) return false;
  return graph.Check(error);
}

bool RunDenseVisibility(core::Map* map,
                        const std::function<std::filesystem::path(const core::Node&)>& image_path,
                        const DenseStereoOptions& stereo, const VisibilityOptions& visibility,
                        const std::string& colmap_binary, const std::filesystem::path& workspace,
                        const std::function<void(const std::string&, const std::string&)>& say,
                        std::vector<StageTiming>* timings, DenseStereoStats* stereo_stats,
                        VisibilityStats* visibility_stats, std::vector<std::string>* warnings,
                        std::string* error) {
  std::string& version = map->metadata.provenance.tool_version;
  if (version.find(kRayCastMarker) != std::string::npos) {
    return SetError(error, "the map already has ray-cast visibility (" + version + ")");
  }
  Clock::time_point start = Clock::now();
  std::string probe;
  if (ColmapHasCudaPatchMatch(colmap_binary, workspace / "dense", &probe)) {
    say("dense", probe + "; its CUDA path is not wired in, using CPU SGBM");
  } else {
    say("dense", probe + ": using CPU SGBM on pose-rectified neighbour pairs");
  }
  say("dense", "depth maps for " + std::to_string(map->nodes.size()) + " nodes (width <= " +
                   std::to_string(stereo.max_width) + " px, " +
                   std::to_string(stereo.num_neighbors) + " neighbour(s) each)");
  const std::vector<DepthMap> depth_maps = ComputeDepthMaps(
      *map, image_path, stereo, stereo_stats, [&](const std::string& line) { say("dense", line); });
  for (const std::string& w : stereo_stats->warnings) {
    if (warnings) warnings->push_back(w);
    say("dense", "warning: " + w);
  }
  char detail[160];
  std::snprintf(detail, sizeof(detail), "%zu/%zu depth maps, mean coverage %.0f %%",
                stereo_stats->depth_maps, stereo_stats->nodes, 100.0 * stereo_stats->mean_coverage);
  say("dense", std::string("done: ") + detail + " (" + std::to_string(stereo_stats->nodes_without_neighbor) +
                   " without a stereo neighbour, " +
                   std::to_string(stereo_stats->nodes_single_neighbor) + " with one; " +
                   std::to_string(stereo_stats->nodes_plane_sweep) + " by plane sweep, " +
                   std::to_string(stereo_stats->depth_maps - stereo_stats->nodes_plane_sweep) +
                   " by rectified SGBM; " + Seconds(stereo_stats->seconds) + ")");
  timings->push_back({"dense", Since(start), detail});
  if (depth_maps.empty()) {
    return SetError(error, "dense: no depth map could be computed (" +
                               std::to_string(stereo_stats->nodes_without_neighbor) + " of " +
                               std::to_string(stereo_stats->nodes) +
                               " nodes have no stereo neighbour" +
                               (stereo_stats->warnings.empty() ? "" : "; " + stereo_stats->warnings[0]) +
                               ")");
  }

  start = Clock::now();
  *visibility_stats = RayCastVisibility(map, depth_maps, visibility);
  const std::string summary = VisibilitySummary(*visibility_stats);
  say("visibility", summary);
  const size_t open = version.find(" (");
  const std::string base = open == std::string::npos ? version : version.substr(0, open);
  version = base + " (graph: COLMAP SfM; " + kRayCastMarker + " against CPU stereo depth maps (SGBM / plane sweep); " +
            summary + ")";
  char ratio[96];
  std::snprintf(ratio, sizeof(ratio), "SfM %.1f -> %.1f points per node",
                visibility_stats->mean_visible_sfm, visibility_stats->mean_visible_after);
  timings->push_back({"visibility", Since(start), ratio});
  std::string reason;
  if (!map->Validate(&reason)) return SetError(error, "visibility: the map is invalid: " + reason);
  return true;
}

void PrintStageTable(const std::vector<StageTiming>& timings, std::ostream& progress) {
  int width = 18;  // the stage column fits the longest name ("mapper_fixed_intrinsics")
  for (const StageTiming& t : timings) width = std::max(width, static_cast<int>(t.stage.size()));
  char line[512];
  std::snprintf(line, sizeof(line), "\n%-*s %10s  detail\n", width, "stage", "time");
  progress << line;
  double total = 0.0;
  for (const StageTiming& t : timings) {
    std::snprintf(line, sizeof(line), "%-*s %8.1f s  %s\n", width, t.stage.c_str(), t.seconds,
                  t.detail.c_str());
    progress << line;
    total += t.seconds;
  }
  std::snprintf(line, sizeof(line), "%-*s %8.1f s\n", width, "total", total);
  progress << line << std::flush;
}

std::vector<std::string> ListImageFiles(const std::filesystem::path& dir, std::string* error) {
  static const std::set<std::string> kExtensions = {".jpg", ".jpeg", ".png", ".bmp",
                                                    ".tif", ".tiff", ".pgm", ".ppm"};
  std::vector<std::string> names;
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) {
    SetError(error, dir.string() + ": not a folder");
    return names;
  }
  for (std::filesystem::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    if (!it->is_regular_file(ec)) continue;
    if (kExtensions.count(Lower(it->path().extension().string()))) {
      names.push_back(it->path().filename().string());
    }
  }
  if (ec) SetError(error, dir.string() + ": cannot list: " + ec.message());
  std::sort(names.begin(), names.end());
  return names;
}

MappingPipelineResult RunMappingPipeline(const MappingPipelineOptions& options,
                                         std::ostream& progress) {
  MappingPipelineResult result;
  const Clock::time_point pipeline_start = Clock::now();
  auto say = [&](const std::string& stage, const std::string& message) {
    progress << "[" << stage << "] " << message << " (elapsed " << Seconds(Since(pipeline_start))
             << ")\n"
             << std::flush;
  };
  auto warn = [&](const std::string& message) {
    result.warnings.push_back(message);
    progress << "warning: " << message << "\n" << std::flush;
  };
  auto fail = [&](const std::string& message) {
    result.error = message;
    return result;
  };
  if (!options.Check(&result.error)) return result;

  // --- scan ---------------------------------------------------------------------------------
  Clock::time_point start = Clock::now();
  // Sessions first: a bad one fails before any image is linked.
  std::vector<SessionInput> sessions;
  for (const std::filesystem::path& dir : options.session_dirs) {
    SessionInput session;
    std::string error;
    if (!LoadSession(dir, &session, &error)) return fail("scan: " + error);
    const core::TraceReadStats& stats = session.trace.stats;
    say("scan", dir.string() + ": session of " + std::to_string(stats.records) + " records, " +
                    std::to_string(session.trace.images.size()) + " frames, " +
                    std::to_string(session.trace.wifi.size()) + " WiFi scans, " +
                    std::to_string(session.trace.odometry.size()) + " odometry, " +
                    std::to_string(session.trace.imu.size()) + " IMU");
    if (stats.malformed > 0) {
      warn(dir.string() + ": " + std::to_string(stats.malformed) + " malformed trace line(s) skipped" +
           (stats.problems.empty() ? "" : " (first: " + stats.problems.front() + ")"));
    }
    if (session.images_missing > 0) {
      warn(dir.string() + ": " + std::to_string(session.images_missing) + " IMAGE record(s) without their file skipped");
    }
    sessions.push_back(std::move(session));
  }
  // Every input folder: the image folders, then the sessions' images (named after the session).
  std::vector<std::pair<std::filesystem::path, std::string>> folders;
  for (const std::filesystem::path& dir : options.image_dirs) folders.push_back({dir, ""});
  for (const SessionInput& s : sessions) {
    folders.push_back({SessionImageDir(s.dir), std::filesystem::absolute(s.dir).lexically_normal().filename().string()});
  }
  say("scan", "checking images in " + std::to_string(folders.size()) + " folder(s)");
  const std::filesystem::path image_root = options.workspace / "images";
  std::error_code ec;
  std::filesystem::create_directories(options.workspace, ec);
  if (ec) return fail("scan: cannot create workspace " + options.workspace.string() + ": " +
                      ec.message());
  std::filesystem::remove_all(image_root, ec);
  std::vector<TraceInput> traces;
  std::set<std::string> folder_names;
  for (size_t f = 0; f < folders.size(); ++f) {
    const std::filesystem::path& dir = folders[f].first;
    std::string error;
    const std::vector<std::string> files = ListImageFiles(dir, &error);
    if (!error.empty()) return fail("scan: " + error);
    if (files.empty()) return fail("scan: " + dir.string() + ": no images (jpg, png, ...) in it");
    TraceInput trace;
    // The trace's folder name under WS/images: the input folder's name, made unique.
    std::string folder = folders[f].second.empty()
                             ? std::filesystem::absolute(dir).lexically_normal().filename().string()
                             : folders[f].second;
    if (folder.empty()) folder = std::filesystem::absolute(dir).parent_path().filename().string();
    if (folder.empty()) folder = "trace";
    const std::string base = folder;
    for (int k = 1; folder_names.count(folder); ++k) folder = base + "_" + std::to_string(k);
    folder_names.insert(folder);
    if (f >= options.image_dirs.size()) sessions[f - options.image_dirs.size()].folder = folder;
    trace.folder = folder;
    trace.name = folder;
    trace.frame_names = files;
    std::filesystem::create_directories(image_root / folder, ec);
    if (ec) return fail("scan: cannot create " + (image_root / folder).string() + ": " + ec.message());
    size_t kept = 0;
    for (size_t i = 0; i < files.size(); i += static_cast<size_t>(options.every)) {
      const std::filesystem::path path = std::filesystem::absolute(dir / files[i]);
      // A reduced decode is enough to tell a readable image from a broken one.
      cv::Mat image;
      try {
        image = cv::imread(path.string(), cv::IMREAD_REDUCED_GRAYSCALE_4);
      } catch (const cv::Exception&) {
        image.release();
      }
      if (image.empty()) {
        result.skipped_images.push_back(path.string());
        continue;
      }
      std::filesystem::create_symlink(path, image_root / folder / files[i], ec);
      if (ec) return fail("scan: cannot link " + path.string() + ": " + ec.message());
      ++kept;
    }
    result.input_images += kept;
    say("scan", dir.string() + ": " + std::to_string(files.size()) + " images, " +
                    std::to_string(kept) + " kept (every " + std::to_string(options.every) + ")");
    traces.push_back(std::move(trace));
  }
  if (!result.skipped_images.empty()) {
    warn("skipped " + std::to_string(result.skipped_images.size()) +
         " unreadable or corrupt image(s): " + JoinNames(result.skipped_images));
  }
  if (result.input_images < 2) {
    return fail("scan: " + std::to_string(result.input_images) +
                " readable image(s) in total; SfM needs at least 2" +
                (result.skipped_images.empty()
                     ? std::string()
                     : " (unreadable: " + JoinNames(result.skipped_images) + ")"));
  }
  result.timings.push_back({"scan", Since(start), std::to_string(result.input_images) + " images"});

  // --- COLMAP -------------------------------------------------------------------------------
  ColmapDriverOptions colmap_options = options.colmap;
  // A session's camera publishes its calibration: the map keeps it (mapping_pipeline.h).
  if (!sessions.empty() && options.image_dirs.empty() && colmap_options.camera_params.empty() &&
      !options.ignore_session_camera) {
    std::string why;
    if (const std::optional<SessionCamera> camera = SessionColmapCamera(sessions, &why)) {
      colmap_options.camera_model = camera->model;
      colmap_options.camera_params = camera->params;
      colmap_options.mapper_intrinsics = ColmapDriverOptions::Intrinsics::kFixed;
      say("scan", "camera: " + camera->detail + ", held fixed (--no-session-camera: COLMAP calibrates it)");
    } else {
      say("scan", "camera: COLMAP calibrates it (" + why + ")");
    }
  }
  ColmapDriver driver(colmap_options);
  ColmapRunRequest request;
  request.image_root = image_root;
  request.num_images = result.input_images;
  request.workspace = options.workspace;
  say(kStageFeatures, "running COLMAP on " + std::to_string(result.input_images) +
                          " images, matcher " +
                          ColmapMatcherName(driver.ChooseMatcher(result.input_images)) +
                          ", logs in " + (options.workspace / "logs").string());
  const ColmapRunResult colmap = driver.Run(request, say);
  for (const ColmapStageResult& s : colmap.stages) {
    std::string detail = "exit " + std::to_string(s.exit_code);
    if (s.stage == kStageFeatures) detail = std::to_string(colmap.num_features_images) + " images";
    if (s.stage == kStageMatching) detail = ColmapMatcherName(colmap.matcher_used);
    if (!s.detail.empty()) detail = s.detail;
    result.timings.push_back({s.stage, s.seconds, detail});
    say(s.stage, "done: " + detail + " in " + Seconds(s.seconds));
  }
  if (colmap.ok) say(kStageMapper, "models kept from the " + colmap.intrinsics_used + " intrinsics run");
  if (!colmap.ok) {
    // Name the images that overlap with no other image (the usual cause of a failed mapper).
    std::string isolated = IsolatedImages(colmap.database);
    return fail(colmap.error + (isolated.empty() ? "" : "; " + isolated));
  }

  // --- import -------------------------------------------------------------------------------
  start = Clock::now();
  std::string error;
  auto models = ReadColmapModels(colmap.sparse_dir, &error);
  if (!models) return fail("import: " + error);
  ColmapDatabase database;
  if (!database.Open(colmap.database, &error)) return fail("import: " + error);
  if (options.merge_models && models->size() > 1) {
    const size_t before = models->size();
    auto merged = MergeColmapModels(std::move(*models), database, options.merge, &error,
                                    [&](const std::string& line) { say("merge", line); });
    if (!merged) return fail("merge: " + error);
    *models = std::move(merged->models);
    result.merges = merged->merges;
    say("merge", std::to_string(before) + " sub-models -> " + std::to_string(models->size()));
    if (!result.merges.empty()) {
      // One bundle adjustment of the joined model: the fused points tie its parts together.
      const auto merged_dir = options.workspace / "sparse_merged";
      const auto log = options.workspace / "logs" / "bundle_adjuster_merged.log";
      say("merge", "bundle adjustment of the merged model, log " + log.string());
      if (auto adjusted = BundleAdjustModel(models->front(), driver, merged_dir, log, &error)) {
        models->front() = std::move(*adjusted);
      } else {
        warn("merge: " + error + "; the merged model keeps its unadjusted poses");
      }
    }
  }
  GraphBuildInput input;
  uint64_t observations = 0;
  for (const ColmapModel& model : *models) {
    PointDescriptorStats stats;
    auto descriptors = ComputePointDescriptors(model, database, &error, &stats);
    if (!descriptors) return fail("import: " + error);
    observations += stats.observations;
    input.descriptors.push_back(std::move(*descriptors));
    result.registered_images += model.images.size();
  }
  input.models = std::move(*models);
  input.traces = traces;
  const double registered_fraction =
      static_cast<double>(result.registered_images) / static_cast<double>(result.input_images);
  say("import", std::to_string(input.models.size()) + " sub-model(s), " +
                    std::to_string(result.registered_images) + "/" +
                    std::to_string(result.input_images) + " images registered (" +
                    std::to_string(static_cast<int>(100.0 * registered_fraction + 0.5)) + " %), " +
                    std::to_string(observations) + " observations");
  if (registered_fraction < 0.8) {
    warn("only " + std::to_string(result.registered_images) + " of " +
         std::to_string(result.input_images) + " images registered; see " +
         (options.workspace / "logs" / "mapper.log").string());
  }
  if (result.registered_images < result.input_images) {
    const std::string isolated = IsolatedImages(colmap.database);
    if (!isolated.empty()) warn(isolated);
  }
  result.timings.push_back({"import", Since(start),
                            std::to_string(result.registered_images) + "/" +
                                std::to_string(result.input_images) + " registered"});

  // --- check --------------------------------------------------------------------------------
  if (options.check_cameras) {
    start = Clock::now();
    result.camera_checks = CheckCameras(input.models, options.camera_checks);
    const CameraCheckResult& checks = result.camera_checks;
    for (const DroppedCamera& d : checks.dropped) say("check", "dropped " + d.image_name + ": " + d.detail);
    const std::string check_detail = CameraCheckSummary(checks);
    say("check", check_detail + " (" + std::to_string(checks.chains) + " chain(s) checked)");
    if (!checks.dropped.empty()) {
      std::vector<std::string> named;
      for (const DroppedCamera& d : checks.dropped) {
        named.push_back(d.image_name + " (" + CameraDropReasonName(d.reason) + ")");
      }
      warn(std::to_string(checks.dropped.size()) +
           " registered camera(s) failed the camera checks and are not in the map: " +
           JoinNames(named, 10));
      const std::vector<size_t> emptied = DropCameras(checks.dropped, &input.models);
      for (auto k = emptied.rbegin(); k != emptied.rend(); ++k) {
        input.descriptors.erase(input.descriptors.begin() + static_cast<std::ptrdiff_t>(*k));
      }
      if (input.models.empty()) {
        return fail("check: every registered camera failed the camera checks (" + check_detail + ")");
      }
    }
    result.timings.push_back({"check", Since(start), check_detail});
  } else {
    say("check", "skipped (--no-camera-checks)");
  }

  // --- scale (sessions) ----------------------------------------------------------------------
  GraphBuilderOptions graph_options = options.graph;
  if (!sessions.empty()) {
    start = Clock::now();
    if (graph_options.scale.source != core::ScaleSource::kNone) {
      say("scale", "from --scale (" + core::ScaleSourceName(graph_options.scale.source) + "), not from the sessions");
    } else if (auto fit = FitSessionScale(input.models, sessions, options.session_scale, options.session_pdr, &error)) {
      graph_options.scale = fit->spec;
      result.session_scale = fit->detail;
      say("scale", fit->detail);
      result.timings.push_back({"scale", Since(start), core::ScaleSourceName(fit->spec.source)});
    } else {
      warn("scale: " + error + "; the map has no metric scale and no measured fingerprints");
      result.timings.push_back({"scale", Since(start), "none"});
    }
  }

  // --- graph --------------------------------------------------------------------------------
  start = Clock::now();
  for (const auto& dir : options.image_dirs) graph_options.source_traces.push_back(dir.string());
  for (const auto& dir : options.session_dirs) graph_options.source_traces.push_back("session " + dir.string());
  auto map = BuildGraph(input, graph_options, &error, &result.graph);
  if (!map) return fail("graph: " + error);
  for (const DroppedCamera& d : result.camera_checks.dropped) {
    map->metadata.provenance.dropped_cameras.push_back({d.image_name, d.detail});
  }
  for (const std::string& w : result.graph.warnings) warn(w);
  const std::string graph_detail =
      std::to_string(result.graph.nodes) + " nodes, " + std::to_string(result.graph.points) +
      " points, " + std::to_string(result.graph.edges) + " edges, " +
      std::to_string(result.graph.models) + " model(s)";
  const int mean_visible = static_cast<int>(result.graph.mean_visible_points_per_node + 0.5);
  say("graph", graph_detail + "; visibility from SfM observations, mean " +
                   std::to_string(mean_visible) + " points per node");
  result.timings.push_back({"graph", Since(start), graph_detail});

  // --- fingerprints (sessions) ---------------------------------------------------------------
  if (!sessions.empty() && map->metadata.units == "m") {
    start = Clock::now();
    SessionFingerprintOptions fingerprint_options = options.session_fingerprints;
    if (!fingerprint_options.bridge_pdr) fingerprint_options.bridge_pdr = options.session_pdr;
    if (!AttachSessionFingerprints(&*map, sessions, fingerprint_options, &result.session_fingerprints,
                                   &error)) {
      return fail("fingerprints: " + error);
    }
    say("fingerprints", result.session_fingerprints.detail);
    result.timings.push_back({"fingerprints", Since(start),
                              std::to_string(result.session_fingerprints.nodes_with_wifi) + " nodes with WiFi"});
  }

  // --- dense + visibility -------------------------------------------------------------------
  if (options.dense) {
    auto image_path = [&](const core::Node& node) {
      return image_root / map->traces.at(node.trace_id).name / node.image_name;
    };
    // Dense stereo is an improvement over a valid SfM map: when it yields nothing, the map keeps
    // SfM visibility (with a warning) rather than the build failing.
    core::Map dense_map = *map;
    if (RunDenseVisibility(&dense_map, image_path, options.stereo, options.visibility,
                           options.colmap.colmap_binary, options.workspace, say, &result.timings,
                           &result.stereo, &result.visibility, &result.warnings, &error)) {
      *map = std::move(dense_map);
      result.dense_done = true;
    } else {
      warn(error + "; the map keeps visibility from SfM observations");
    }
  } else {
    say("dense", "skipped (--no-dense): visibility from SfM observations only");
  }

  // --- write --------------------------------------------------------------------------------
  start = Clock::now();
  if (!core::WriteMap(*map, options.output, &error)) return fail("write: " + error);
  const uintmax_t bytes = std::filesystem::file_size(options.output, ec);
  say("write", "wrote " + options.output.string() + " (" + std::to_string(bytes) + " bytes)");
  result.timings.push_back({"write", Since(start), std::to_string(bytes) + " bytes"});

  PrintStageTable(result.timings, progress);
  result.ok = true;
  return result;
}

}  // namespace emloc::mapping
