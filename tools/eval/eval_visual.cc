// emloc_eval visual: the pose matcher on real images (issue 6).
//
//   emloc_eval visual --map MAP --queries DIR [--reference MODEL|PAR.txt] --json OUT
//                     [--every N] [--max-queries N] [--colmap-workspace WS] ...
//
// Queries are the images of DIR that are not map nodes (--leave-one-out: every node image, its node
// and the points only it sees removed from the map in memory for that query). With a reference
// (a COLMAP model of the same images, or Middlebury's templeR_par.txt), each query is localised
// (1) with k = 1, the map node whose reference camera centre is nearest the query's reference
// centre, (2) exhaustively: every node through the per-node matcher, and one global kd-tree,
// (3) as a negative: against one node far away on the walk only. The map frame is aligned to the
// reference frame by a 7-DoF similarity fitted on the map's own node poses (core::AlignCameraPoses; never the
// query's); errors are in reference units and relative to the walk extent (largest distance
// between two reference camera centres). With --colmap-workspace, the same queries are registered
// by COLMAP itself (feature_extractor, matches_importer against the nearest map images,
// image_registrator on a copy of the map's model) for the time and correct-rate comparison.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include <Eigen/Geometry>
#include <Eigen/SVD>

#include "components/core/map_io.h"
#include "tools/eval/eval_cli.h"
#include "mapping/reference_poses.h"
#include "tools/eval/eval_util.h"
#include "components/matcher/features.h"
#include "components/matcher/image_input.h"
#include "components/matcher/localize.h"
#include "mapping/colmap_database.h"
#include "mapping/colmap_driver.h"
#include "mapping/graph_builder.h"
#include "mapping/colmap_model.h"
#include "components/core/time.h"

namespace emloc::eval {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

constexpr const char* kUsage =
    "usage: emloc_eval visual --map MAP --queries DIR [--reference MODEL|PAR.txt] --json OUT\n"
    "                         [--every N] [--max-queries N] [--colmap-workspace WS]\n"
    "                         [--leave-one-out] [--exhaustive both|nodes|global|none]\n"
    "                         [--exhaustive-every N] [--colmap-every N]\n"
    "                         [--solver epnp|ap3p|p3p|usac] [--min-inliers N]\n"
    "                         [--min-inlier-ratio X] [--max-features N] [--contrast-threshold X]\n"
    "                         [--max-image-size N]\n"
    "                         [--correct-rotation-deg D] [--correct-translation-frac F]\n"
    "                         [--colmap-neighbours N] [--colmap-out DIR] [--colmap PATH]\n"
    "                         [--map-from-model MODEL --map-database DB [--map-every N]]\n"
    "  Localises query images against an EM-LOC map with the pose matcher: k = 1 (the true\n"
    "  nearest node by reference pose), exhaustive (every node, and one global index) and\n"
    "  negatives (one node far away on the walk); optionally the same queries through COLMAP.\n"
    "  --map MAP                  map file (emloc_map build)\n"
    "  --queries DIR              query images (.jpg/.jpeg/.png); map node images are skipped\n"
    "  --reference R              COLMAP sparse model folder, or a Middlebury *_par.txt\n"
    "  --json OUT                 results (JSON)\n"
    "  --every N                  every N-th query image (default 1)\n"
    "  --max-queries N            at most N queries (after --every)\n"
    "  --leave-one-out            queries are the map's own images; each query's node and the\n"
    "                             points only it sees are removed from the map for that query\n"
    "  --exhaustive M             both (default), nodes, global or none\n"
    "  --exhaustive-every N       the exhaustive baselines on every N-th query only (default 1)\n"
    "  --solver S                 PnP RANSAC solver (default epnp)\n"
    "  --min-inliers N            success threshold (default 8, the paper)\n"
    "  --min-inlier-ratio X       success also needs inliers/correspondences >= X (default 0)\n"
    "  --max-features N           SIFT features per query (default 4096)\n"
    "  --max-image-size N         queries scaled down to at most N pixels per side (default 1600)\n"
    "  --contrast-threshold X     OpenCV SIFT contrast threshold (default 0.04 = COLMAP's\n"
    "                             peak_threshold 0.00667; 0.012 = COLMAP's 0.002)\n"
    "  --correct-rotation-deg D   correct: rotation error <= D (default 2)\n"
    "  --correct-translation-frac F  ... and position error <= F x walk extent (default 0.01)\n"
    "  --colmap-workspace WS      the map's COLMAP workspace (database.db, sparse/0): run COLMAP's\n"
    "                             registration of the same queries for comparison\n"
    "  --colmap-neighbours N      map images matched per query by COLMAP (default 5, nearest by\n"
    "                             reference pose)\n"
    "  --colmap-every N           COLMAP registers every N-th query only (default 1)\n"
    "  --colmap-out DIR           COLMAP comparison work folder (default OUT.colmap_ws)\n"
    "  --colmap PATH              colmap executable (default colmap)\n"
    "  --map-from-model MODEL     instead of --map: a map from every N-th image (--map-every,\n"
    "                             default 2) of a COLMAP model with the descriptors of DB\n"
    "  --map-database DB          (--map-database, extracted with the model's SIFT settings)\n";

int Usage(std::ostream& err, const std::string& what) { return UsageError(err, "visual", what); }

bool ParseUint(const std::string& text, uint64_t* value) {
  if (text.empty() || text.find_first_not_of("0123456789") != std::string::npos || text.size() > 12) {
    return false;
  }
  *value = std::stoull(text);
  return true;
}

struct Attempt {
  bool ran = false;
  bool found = false;
  bool success = false;
  bool correct = false;
  bool correct_loose = false;
  int correspondences = 0;
  int inliers = 0;
  double inlier_ratio = 0.0;
  double translation_error = std::nan("");
  double rotation_error_deg = std::nan("");
  double match_ms = 0.0;
  double ransac_ms = 0.0;
};

struct QueryRecord {
  std::string name;
  std::string rejected;  // image or feature rejection
  int features = 0;
  double load_ms = 0.0;
  double extract_ms = 0.0;
  uint32_t nearest_node = 0;
  uint32_t negative_node = 0;
  double negative_distance = 0.0;  // reference units
  Attempt k1, nodes, global, negative;
};

struct Bounds {
  double rotation_deg = 2.0;
  double translation = 0.0;  // reference units
  double loose_rotation_deg = 5.0;
  double loose_translation = 0.0;
};

// Fills the error fields of `a` from an estimate of world_from_camera in the map frame.
void Score(const matcher::LocalizationResult& r, const std::optional<core::Sim3d>& ref_from_map,
           const std::optional<core::Rigid3d>& ref_pose, const Bounds& bounds, Attempt* a) {
  a->ran = true;
  a->found = r.pose.found;
  a->success = r.pose.success;
  a->correspondences = r.pose.num_correspondences;
  a->inliers = r.pose.num_inliers;
  a->inlier_ratio = r.pose.inlier_ratio;
  a->match_ms = r.match_ms;
  a->ransac_ms = r.ransac_ms;
  if (!r.pose.found || !ref_from_map || !ref_pose) return;
  const core::Rigid3d estimate = ref_from_map->TransformPose(r.pose.world_from_camera);
  a->translation_error = (estimate.translation - ref_pose->translation).norm();
  a->rotation_error_deg = estimate.rotation.angularDistance(ref_pose->rotation) * 180.0 / M_PI;
  a->correct = a->success && a->rotation_error_deg <= bounds.rotation_deg &&
               a->translation_error <= bounds.translation;
  a->correct_loose = a->success && a->rotation_error_deg <= bounds.loose_rotation_deg &&
                     a->translation_error <= bounds.loose_translation;
}

// The map without node `node_id` and the points that only it sees.
core::Map WithoutNode(const core::Map& map, uint32_t node_id) {
  core::Map out;
  out.metadata = map.metadata;
  out.cameras = map.cameras;
  out.traces = map.traces;
  out.models = map.models;
  std::unordered_set<uint32_t> kept_points;
  for (const core::Node& n : map.nodes) {
    if (n.node_id == node_id) continue;
    out.nodes.push_back(n);
    kept_points.insert(n.visible_point_ids.begin(), n.visible_point_ids.end());
  }
  for (const core::Point& p : map.points) {
    if (kept_points.count(p.point_id)) out.points.push_back(p);
  }
  return out;
}

std::string StageJson(const std::vector<double>& v) {
  return "{\"p50\": " + JsonNumber(Quantile(v, 0.5)) + ", \"p95\": " + JsonNumber(Quantile(v, 0.95)) + "}";
}

struct Summary {
  size_t queries = 0, success = 0, correct = 0, correct_loose = 0;
  std::vector<double> translation, rotation, match, ransac, inliers;
};

Summary Summarise(const std::vector<QueryRecord>& records, Attempt QueryRecord::*which) {
  Summary s;
  for (const QueryRecord& q : records) {
    const Attempt& a = q.*which;
    if (!q.rejected.empty()) {
      ++s.queries;  // a rejected image counts as a failed query
      continue;
    }
    if (!a.ran) continue;
    ++s.queries;
    s.success += a.success;
    s.correct += a.correct;
    s.correct_loose += a.correct_loose;
    if (a.success && std::isfinite(a.translation_error)) {
      s.translation.push_back(a.translation_error);
      s.rotation.push_back(a.rotation_error_deg);
    }
    s.match.push_back(a.match_ms);
    s.ransac.push_back(a.ransac_ms);
    s.inliers.push_back(a.inliers);
  }
  return s;
}

std::string Rate(size_t n, size_t d) { return JsonNumber(d ? static_cast<double>(n) / d : std::nan("")); }

std::string SummaryJson(const Summary& s, const std::vector<double>& extract, double extent,
                        const std::string& indent) {
  std::ostringstream j;
  j << "{\n" << indent << "  \"queries\": " << s.queries << ",\n"
    << indent << "  \"success_rate\": " << Rate(s.success, s.queries) << ",\n"
    << indent << "  \"correct_rate\": " << Rate(s.correct, s.queries) << ",\n"
    << indent << "  \"correct_rate_loose\": " << Rate(s.correct_loose, s.queries) << ",\n"
    << indent << "  \"median_translation_error\": " << JsonNumber(Median(s.translation)) << ",\n"
    << indent << "  \"median_translation_error_frac_extent\": "
    << JsonNumber(Median(s.translation) / extent) << ",\n"
    << indent << "  \"median_rotation_error_deg\": " << JsonNumber(Median(s.rotation)) << ",\n"
    << indent << "  \"median_inliers\": " << JsonNumber(Median(s.inliers)) << ",\n"
    << indent << "  \"ms\": {\"extract\": " << StageJson(extract) << ", \"match\": " << StageJson(s.match)
    << ", \"ransac\": " << StageJson(s.ransac) << "}\n"
    << indent << "}";
  return j.str();
}

struct ColmapComparison {
  bool ran = false;
  std::string error;
  size_t queries = 0, registered = 0, correct = 0, correct_loose = 0;
  double total_ms = 0.0;
  std::vector<double> translation, rotation;
};

// COLMAP's own registration of the queries: a copy of the map's database and model, features of
// the queries into the copy (same camera as the map), matches to the nearest map images, and
// image_registrator. Errors against the reference after aligning the registrator's output model on
// its map images.
ColmapComparison RunColmap(const fs::path& map_ws, const fs::path& work, const std::string& colmap,
                           const std::vector<QueryRecord>& records,
                           const std::map<std::string, core::Rigid3d>& reference,
                           const std::map<std::string, std::vector<std::string>>& neighbours,
                           int max_features, double peak_threshold, const Bounds& bounds,
                           const fs::path& query_dir, const mapping::ColmapModel* model_override,
                           std::ostream& err) {
  ColmapComparison c;
  std::error_code ec;
  fs::remove_all(work, ec);
  fs::create_directories(work / "logs", ec);
  fs::create_directories(work / "images", ec);
  // The map workspace's images (names as in its database), plus the queries in the same folder.
  std::string folder;
  std::string error;
  {
    // Copy the database (checkpointed copy through the files: database + WAL).
    for (const char* f : {"database.db", "database.db-wal", "database.db-shm"}) {
      if (fs::exists(map_ws / f)) fs::copy_file(map_ws / f, work / f, ec);
    }
  }
  std::optional<std::vector<mapping::ColmapModel>> models;
  const mapping::ColmapModel* largest = model_override;
  if (largest == nullptr) {
    models = mapping::ReadColmapModels(map_ws / "sparse", &error);
    if (!models) {
      c.error = error;
      return c;
    }
    largest = &models->front();
    for (const auto& m : *models) {
      if (m.images.size() > largest->images.size()) largest = &m;
    }
  }
  for (const auto& [id, image] : largest->images) {
    folder = fs::path(image.name).parent_path().string();
    break;
  }
  const fs::path image_root = work / "images";
  fs::create_symlink(fs::absolute(map_ws / "images" / folder), image_root / (folder.empty() ? "map" : folder), ec);
  // Queries go into their own folder so their names cannot collide with map images.
  fs::create_directories(image_root / "queries", ec);
  std::ofstream list(work / "query_list.txt");
  std::ofstream pairs(work / "pairs.txt");
  std::vector<std::string> names;
  for (const QueryRecord& q : records) {
    if (!q.rejected.empty()) continue;
    fs::create_symlink(fs::absolute(query_dir / q.name), image_root / "queries" / q.name, ec);
    list << "queries/" << q.name << "\n";
    names.push_back(q.name);
    const auto it = neighbours.find(q.name);
    if (it == neighbours.end()) continue;
    for (const std::string& n : it->second) {
      pairs << "queries/" << q.name << " " << (folder.empty() ? n : folder + "/" + n) << "\n";
    }
  }
  list.close();
  pairs.close();
  if (model_override != nullptr) {
    if (!mapping::WriteColmapModel(*model_override, work / "sparse_in", &error)) {
      c.error = error;
      return c;
    }
  } else {
    fs::copy(largest->name, work / "sparse_in", fs::copy_options::recursive, ec);
  }
  fs::create_directories(work / "sparse_out", ec);
  const std::vector<std::string> env = {"QT_QPA_PLATFORM=offscreen"};
  const std::string db = (work / "database.db").string();
  const std::vector<std::vector<std::string>> stages = {
      {colmap, "feature_extractor", "--database_path", db, "--image_path", image_root.string(),
       "--image_list_path", (work / "query_list.txt").string(), "--ImageReader.existing_camera_id",
       std::to_string(largest->cameras.begin()->first), "--SiftExtraction.use_gpu", "0",
       "--SiftExtraction.num_threads", "2", "--SiftExtraction.max_num_features",
       std::to_string(max_features), "--SiftExtraction.peak_threshold", std::to_string(peak_threshold)},
      {colmap, "matches_importer", "--database_path", db, "--match_list_path",
       (work / "pairs.txt").string(), "--match_type", "pairs", "--SiftMatching.use_gpu", "0",
       "--SiftMatching.num_threads", "2"},
      {colmap, "image_registrator", "--database_path", db, "--input_path",
       (work / "sparse_in").string(), "--output_path", (work / "sparse_out").string()},
  };
  const auto start = Clock::now();
  for (const auto& args : stages) {
    err << "visual: colmap " << args[1] << " on " << names.size() << " queries\n";
    const int rc = mapping::RunLoggedProcess(args, env, work / "logs" / (args[1] + ".log"),
                                             [](const std::string&) {}, &error);
    if (rc != 0) {
      c.error = "colmap " + args[1] + " failed (exit " + std::to_string(rc) + "): see " +
                (work / "logs" / (args[1] + ".log")).string();
      return c;
    }
  }
  c.total_ms = core::MsSince(start);
  c.ran = true;
  c.queries = names.size();
  const auto out = mapping::ReadColmapModel(work / "sparse_out", &error);
  if (!out) {
    c.error = error;
    return c;
  }
  std::vector<core::Rigid3d> src, dst;
  std::map<std::string, core::Rigid3d> registered;
  for (const auto& [id, image] : out->images) {
    const fs::path p(image.name);
    if (p.parent_path() == "queries") {
      registered[p.filename().string()] = image.world_from_camera;
    } else if (reference.count(p.filename().string())) {
      src.push_back(image.world_from_camera);
      dst.push_back(reference.at(p.filename().string()));
    }
  }
  const auto ref_from_model = core::AlignCameraPoses(src, dst);
  for (const auto& [name, pose] : registered) {
    ++c.registered;
    if (!ref_from_model || !reference.count(name)) continue;
    const core::Rigid3d estimate = ref_from_model->TransformPose(pose);
    const double t = (estimate.translation - reference.at(name).translation).norm();
    const double r = estimate.rotation.angularDistance(reference.at(name).rotation) * 180.0 / M_PI;
    c.translation.push_back(t);
    c.rotation.push_back(r);
    c.correct += (r <= bounds.rotation_deg && t <= bounds.translation);
    c.correct_loose += (r <= bounds.loose_rotation_deg && t <= bounds.loose_translation);
  }
  return c;
}

// A map from an existing COLMAP model restricted to every `every`-th of its images (by name) with
// descriptors from a database that holds those images' features: used when a reconstruction of all
// frames exists (the corridor reference) and a database extracted the map frames with the same
// SIFT settings. COLMAP's CPU SIFT is deterministic, so keypoint row i of the database is point2D
// i of the model; this is checked (every point2D within 0.01 px of its keypoint) and the map is
// refused otherwise. The points keep the model's positions (triangulated with all its images).
std::optional<core::Map> MapFromModel(const fs::path& model_dir, const fs::path& database_path,
                                      uint64_t every, std::string* summary, std::string* error,
                                      mapping::ColmapModel* kept_out) {
  auto models = mapping::ReadColmapModels(model_dir, error);
  if (!models) return std::nullopt;
  mapping::ColmapModel model = models->front();
  for (const auto& m : *models) {
    if (m.images.size() > model.images.size()) model = m;
  }
  mapping::ColmapDatabase database;
  if (!database.Open(database_path, error)) return std::nullopt;
  const auto db_images = database.ReadImages(error);
  if (!db_images) return std::nullopt;
  std::map<std::string, mapping::ColmapDatabaseImage> db_by_leaf;
  for (const auto& image : *db_images) db_by_leaf[fs::path(image.name).filename().string()] = image;
  std::vector<std::pair<std::string, uint32_t>> by_name;
  for (const auto& [id, image] : model.images) by_name.emplace_back(fs::path(image.name).filename().string(), id);
  std::sort(by_name.begin(), by_name.end());
  mapping::ColmapModel kept;
  kept.name = model.name;
  kept.cameras = model.cameras;
  std::map<uint32_t, uint32_t> new_id;  // model image id -> database image id
  double worst = 0.0;
  for (size_t i = 0; i < by_name.size(); i += every) {
    const auto db = db_by_leaf.find(by_name[i].first);
    if (db == db_by_leaf.end()) {
      *error = database_path.string() + ": no image " + by_name[i].first;
      return std::nullopt;
    }
    mapping::ColmapImage image = model.images.at(by_name[i].second);
    const auto keypoints = database.ReadKeypoints(db->second.image_id, error);
    if (!keypoints) return std::nullopt;
    if (keypoints->rows != image.points2d.size()) {
      *error = by_name[i].first + ": database has " + std::to_string(keypoints->rows) +
               " keypoints, the model " + std::to_string(image.points2d.size()) +
               " points2D (different SIFT settings?)";
      return std::nullopt;
    }
    for (size_t k = 0; k < image.points2d.size(); ++k) {
      const Eigen::Vector2d xy(keypoints->data[k * keypoints->cols], keypoints->data[k * keypoints->cols + 1]);
      worst = std::max(worst, (xy - image.points2d[k].xy).norm());
    }
    new_id[image.image_id] = db->second.image_id;
    image.image_id = db->second.image_id;
    image.name = db->second.name;
    kept.images[image.image_id] = image;
  }
  if (worst > 0.01) {
    *error = "database keypoints differ from the model's points2D by up to " + std::to_string(worst) + " px";
    return std::nullopt;
  }
  for (auto [id, point] : model.points3d) {
    std::vector<mapping::ColmapTrackElement> track;
    for (const auto& t : point.track) {
      const auto it = new_id.find(t.image_id);
      if (it != new_id.end()) track.push_back({it->second, t.point2d_idx});
    }
    if (track.empty()) continue;
    point.track = track;
    kept.points3d[id] = point;
  }
  if (!mapping::ValidateColmapModel(kept, error)) return std::nullopt;
  // Points whose observations in the kept images were dropped still list them in the images:
  // every points2D of a kept image keeps its point (its track has that observation), so the
  // model is consistent; hand it out for COLMAP's own registration.
  *kept_out = kept;
  mapping::PointDescriptorStats stats;
  auto descriptors = mapping::ComputePointDescriptors(kept, database, error, &stats);
  if (!descriptors) return std::nullopt;
  mapping::GraphBuildInput input;
  input.models.push_back(kept);
  input.descriptors.push_back(std::move(descriptors));
  mapping::GraphBuilderOptions options;
  options.command = "emloc_eval visual --map-from-model " + model_dir.string();
  auto map = mapping::BuildGraph(input, options, error);
  if (map) {
    *summary = std::to_string(kept.images.size()) + " of " + std::to_string(model.images.size()) +
               " model images (every " + std::to_string(every) + "), " + std::to_string(kept.points3d.size()) +
               " points; keypoints identical to the model's (max " + std::to_string(worst) + " px)";
  }
  return map;
}

struct Rule {
  int min_inliers;
  double min_ratio;
};

}  // namespace

int RunVisualEval(const EvalArgs& args, std::ostream& out, std::ostream& err) {
  fs::path map_path, map_model, map_database, query_dir, reference_path, json_path, colmap_ws, colmap_out;
  std::string colmap = "colmap", exhaustive = "both";
  uint64_t every = 1, max_queries = 0, neighbours_per_query = 5, exhaustive_every = 1, colmap_every = 1, map_every = 2;
  bool leave_one_out = false;
  matcher::PoseEstimatorOptions pose_options;
  matcher::FeatureExtractorOptions feature_options;
  Bounds bounds;
  double translation_frac = 0.01;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    std::string v;
    uint64_t n = 0;
    double x = 0.0;
    auto need = [&](const char* what) {
      if (!NextValue(args, &i, &v)) {
        Usage(err, a + " needs " + what);
        return false;
      }
      return true;
    };
    if (a == "-h" || a == "--help") {
      out << kUsage;
      return 0;
    } else if (a == "--map") {
      if (!need("a file")) return 2;
      map_path = v;
    } else if (a == "--queries") {
      if (!need("a folder")) return 2;
      query_dir = v;
    } else if (a == "--reference") {
      if (!need("a model folder or par file")) return 2;
      reference_path = v;
    } else if (a == "--json") {
      if (!need("a file")) return 2;
      json_path = v;
    } else if (a == "--colmap-workspace") {
      if (!need("a folder")) return 2;
      colmap_ws = v;
    } else if (a == "--map-from-model") {
      if (!need("a model folder")) return 2;
      map_model = v;
    } else if (a == "--map-database") {
      if (!need("a database")) return 2;
      map_database = v;
    } else if (a == "--colmap-out") {
      if (!need("a folder")) return 2;
      colmap_out = v;
    } else if (a == "--colmap") {
      if (!need("a path")) return 2;
      colmap = v;
    } else if (a == "--leave-one-out") {
      leave_one_out = true;
    } else if (a == "--exhaustive") {
      if (!need("both|nodes|global|none")) return 2;
      if (v != "both" && v != "nodes" && v != "global" && v != "none") {
        return Usage(err, "--exhaustive must be both, nodes, global or none, got \"" + v + "\"");
      }
      exhaustive = v;
    } else if (a == "--solver") {
      if (!need("a solver")) return 2;
      const auto s = matcher::PnpSolverFromName(v);
      if (!s) return Usage(err, "--solver must be epnp, ap3p, p3p or usac, got \"" + v + "\"");
      pose_options.solver = *s;
    } else if (a == "--every" || a == "--max-queries" || a == "--min-inliers" ||
               a == "--max-features" || a == "--colmap-neighbours" || a == "--exhaustive-every" ||
               a == "--colmap-every" || a == "--map-every" || a == "--max-image-size") {
      if (!need("a count")) return 2;
      if (!ParseUint(v, &n) || (a != "--max-queries" && n == 0)) {
        return Usage(err, a + " needs a positive integer, got \"" + v + "\"");
      }
      if (a == "--every") every = n;
      if (a == "--max-queries") max_queries = n;
      if (a == "--min-inliers") pose_options.min_inliers = static_cast<int>(n);
      if (a == "--max-features") feature_options.max_num_features = static_cast<int>(n);
      if (a == "--colmap-neighbours") neighbours_per_query = n;
      if (a == "--exhaustive-every") exhaustive_every = n;
      if (a == "--colmap-every") colmap_every = n;
      if (a == "--map-every") map_every = n;
      if (a == "--max-image-size") feature_options.max_image_size = static_cast<int>(std::min<uint64_t>(n, 1 << 20));
    } else if (a == "--min-inlier-ratio" || a == "--contrast-threshold" ||
               a == "--correct-rotation-deg" || a == "--correct-translation-frac") {
      if (!need("a number")) return 2;
      if (!ParseFiniteNumber(v, &x) || x < 0.0) return Usage(err, a + " needs a number >= 0, got \"" + v + "\"");
      if (a == "--min-inlier-ratio") pose_options.min_inlier_ratio = x;
      if (a == "--contrast-threshold") feature_options.contrast_threshold = x;
      if (a == "--correct-rotation-deg") bounds.rotation_deg = x;
      if (a == "--correct-translation-frac") translation_frac = x;
    } else {
      return Usage(err, "unknown option " + a);
    }
  }
  if (map_path.empty() == map_model.empty()) return Usage(err, "--map (or --map-from-model) is required");
  if (!map_model.empty() && map_database.empty()) return Usage(err, "--map-from-model needs --map-database");
  if (query_dir.empty()) return Usage(err, "--queries is required");
  if (json_path.empty()) return Usage(err, "--json is required");
  std::string error;
  if (!pose_options.Check(&error)) return Usage(err, error);
  if (!feature_options.Check(&error)) return Usage(err, error);
  if (!colmap_ws.empty() && reference_path.empty()) {
    return Usage(err, "--colmap-workspace needs --reference (to pick pairs and score)");
  }
  if (!fs::is_directory(query_dir)) return Usage(err, "--queries: not a folder: " + query_dir.string());

  std::optional<core::Map> full_map;
  std::string map_source = "file";
  mapping::ColmapModel model_from_map;  // --map-from-model: the map images' model, for COLMAP
  if (!map_model.empty()) {
    err << "visual: building the map from " << map_model << " and " << map_database << "\n";
    std::string summary;
    full_map = MapFromModel(map_model, map_database, map_every, &summary, &error, &model_from_map);
    if (full_map) {
      err << "visual: map: " << summary << "\n";
      map_source = "model " + map_model.string() + " + database " + map_database.string() + ": " + summary;
      map_path = map_model;
    }
  } else {
    err << "visual: reading " << map_path << "\n";
    full_map = core::ReadMap(map_path, &error);
  }
  if (!full_map) {
    err << "emloc_eval: error: visual: " << error << "\n";
    return 1;
  }
  // Only the largest SfM sub-model: poses of different sub-models live in different frames.
  {
    std::map<uint32_t, size_t> per_model;
    for (const core::Node& n : full_map->nodes) ++per_model[n.model_id];
    uint32_t best = 0;
    size_t count = 0;
    for (auto [m, c] : per_model) {
      if (c > count) best = m, count = c;
    }
    if (per_model.size() > 1) {
      core::Map sub = *full_map;
      sub.nodes.clear();
      for (const core::Node& n : full_map->nodes) {
        if (n.model_id == best) sub.nodes.push_back(n);
      }
      std::unordered_set<uint32_t> keep;
      for (const core::Node& n : sub.nodes) keep.insert(n.visible_point_ids.begin(), n.visible_point_ids.end());
      sub.points.clear();
      for (const core::Point& p : full_map->points) {
        if (keep.count(p.point_id)) sub.points.push_back(p);
      }
      err << "visual: using the largest sub-model (" << sub.nodes.size() << " of "
          << full_map->nodes.size() << " nodes)\n";
      full_map = std::move(sub);
    }
  }
  const core::Map& map = *full_map;
  if (map.nodes.empty()) {
    err << "emloc_eval: error: visual: the map has no nodes\n";
    return 1;
  }
  std::unordered_map<std::string, const core::Node*> node_by_name;
  for (const core::Node& n : map.nodes) node_by_name[n.image_name] = &n;

  std::map<std::string, core::Rigid3d> reference;
  if (!reference_path.empty()) {
    auto r = mapping::ReadReferencePoses(reference_path, &error);
    if (!r) {
      err << "emloc_eval: error: visual: " << error << "\n";
      return 1;
    }
    reference = std::move(*r);
  }
  // Walk extent: the largest distance between two reference camera centres.
  double extent = std::nan("");
  if (!reference.empty()) {
    extent = 0.0;
    for (const auto& [a, pa] : reference) {
      for (const auto& [b, pb] : reference) {
        extent = std::max(extent, (pa.translation - pb.translation).norm());
      }
    }
  }
  bounds.translation = translation_frac * extent;
  bounds.loose_translation = 0.05 * extent;

  // Queries.
  std::vector<std::string> query_names;
  for (const auto& e : fs::directory_iterator(query_dir)) {
    std::string ext = e.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
    if (ext != ".jpg" && ext != ".jpeg" && ext != ".png") continue;
    const std::string name = e.path().filename().string();
    const bool is_node = node_by_name.count(name) > 0;
    if (leave_one_out ? !is_node : is_node) continue;
    query_names.push_back(name);
  }
  std::sort(query_names.begin(), query_names.end());
  {
    std::vector<std::string> kept;
    for (size_t i = 0; i < query_names.size(); i += every) kept.push_back(query_names[i]);
    if (max_queries > 0 && kept.size() > max_queries) kept.resize(max_queries);
    query_names = kept;
  }
  if (query_names.empty()) {
    err << "emloc_eval: error: visual: no query images in " << query_dir
        << (leave_one_out ? " that are map nodes" : " that are not map nodes") << "\n";
    return 1;
  }

  // Alignment on the map's own nodes.
  auto align_without = [&](const std::string& skip) -> std::optional<core::Sim3d> {
    std::vector<core::Rigid3d> src, dst;
    for (const core::Node& n : map.nodes) {
      if (n.image_name == skip) continue;
      const auto it = reference.find(n.image_name);
      if (it == reference.end()) continue;
      src.push_back(n.world_from_camera);
      dst.push_back(it->second);
    }
    return core::AlignCameraPoses(src, dst);
  };
  const std::optional<core::Sim3d> ref_from_map = align_without("");
  double alignment_rms = std::nan("");
  // Rotation error of the map's own nodes after the alignment: the floor under any query's error.
  std::vector<double> node_rotation_errors;
  if (ref_from_map) {
    double sum = 0.0;
    size_t count = 0;
    for (const core::Node& n : map.nodes) {
      const auto it = reference.find(n.image_name);
      if (it == reference.end()) continue;
      sum += ((*ref_from_map) * n.world_from_camera.translation - it->second.translation).squaredNorm();
      ++count;
    }
    alignment_rms = std::sqrt(sum / std::max<size_t>(1, count));
    for (const core::Node& n : map.nodes) {
      const auto it = reference.find(n.image_name);
      if (it == reference.end()) continue;
      const core::Rigid3d aligned = ref_from_map->TransformPose(n.world_from_camera);
      node_rotation_errors.push_back(aligned.rotation.angularDistance(it->second.rotation) * 180.0 / M_PI);
    }
  }
  // Nodes in walk order with their reference centres.
  std::vector<const core::Node*> walk;
  for (const core::Node& n : map.nodes) {
    if (reference.count(n.image_name)) walk.push_back(&n);
  }
  std::sort(walk.begin(), walk.end(), [](const core::Node* a, const core::Node* b) {
    return a->image_name < b->image_name;
  });

  err << "visual: " << map.nodes.size() << " nodes, " << map.points.size() << " points, "
      << query_names.size() << " queries" << (leave_one_out ? " (leave-one-out)" : "")
      << ", reference " << (reference.empty() ? "none" : reference_path.string()) << "\n";

  matcher::NodeMatcher shared_matcher(map, {});
  std::vector<QueryRecord> records;
  std::map<std::string, std::vector<std::string>> colmap_neighbours;
  const matcher::ImageInputOptions image_options;
  // For collecting every attempt's raw inliers/ratio under a permissive rule; success is decided
  // by pose_options afterwards and by the rule sweep.
  matcher::PoseEstimatorOptions raw_options = pose_options;
  raw_options.min_inliers = 4;
  raw_options.min_inlier_ratio = 0.0;
  auto accepted = [](const Attempt& a, int min_inliers, double min_ratio) {
    return a.found && a.inliers >= min_inliers && a.inlier_ratio >= min_ratio;
  };
  auto apply_rule = [&](Attempt* a) {
    a->success = accepted(*a, pose_options.min_inliers, pose_options.min_inlier_ratio);
    a->correct = a->correct && a->success;
    a->correct_loose = a->correct_loose && a->success;
  };
  const auto run_start = Clock::now();
  for (size_t qi = 0; qi < query_names.size(); ++qi) {
    QueryRecord q;
    q.name = query_names[qi];
    auto t = Clock::now();
    const auto image = matcher::LoadQueryImage(query_dir / q.name, image_options, &error);
    q.load_ms = core::MsSince(t);
    if (!image) {
      q.rejected = error;
      records.push_back(q);
      err << "visual: query " << qi + 1 << "/" << query_names.size() << " " << q.name
          << ": rejected: " << error << "\n";
      continue;
    }
    t = Clock::now();
    const matcher::QueryFeatures features = matcher::ExtractFeatures(*image, feature_options);
    q.extract_ms = core::MsSince(t);
    q.features = static_cast<int>(features.keypoints.size());

    const auto ref_it = reference.find(q.name);
    const std::optional<core::Rigid3d> ref_pose =
        ref_it == reference.end() ? std::nullopt : std::optional<core::Rigid3d>(ref_it->second);
    // Leave-one-out: the map without this query's node (and the alignment without it).
    std::optional<core::Map> reduced;
    std::optional<matcher::NodeMatcher> reduced_matcher;
    std::optional<core::Sim3d> alignment = ref_from_map;
    const core::Map* m = &map;
    matcher::NodeMatcher* nm = &shared_matcher;
    if (leave_one_out) {
      reduced = WithoutNode(map, node_by_name.at(q.name)->node_id);
      reduced_matcher.emplace(*reduced, matcher::NodeMatcherOptions{});
      m = &*reduced;
      nm = &*reduced_matcher;
      alignment = align_without(q.name);
    }
    // k = 1: the node whose reference centre is nearest the query's.
    const core::Node* nearest = nullptr;
    std::vector<std::pair<double, const core::Node*>> by_distance;
    if (ref_pose) {
      for (const core::Node& n : m->nodes) {
        const auto it = reference.find(n.image_name);
        if (it == reference.end()) continue;
        by_distance.emplace_back((it->second.translation - ref_pose->translation).norm(), &n);
      }
      std::sort(by_distance.begin(), by_distance.end(),
                [](const auto& a, const auto& b) { return a.first < b.first; });
    }
    if (!by_distance.empty()) nearest = by_distance.front().second;
    if (nearest == nullptr) {
      q.rejected = "no reference pose for the query (k = 1 needs one)";
      records.push_back(q);
      continue;
    }
    for (size_t k = 0; k < by_distance.size() && k < neighbours_per_query; ++k) {
      colmap_neighbours[q.name].push_back(by_distance[k].second->image_name);
    }
    q.nearest_node = nearest->node_id;
    const core::Camera& camera = *std::find_if(m->cameras.begin(), m->cameras.end(),
                                               [&](const core::Camera& c) {
                                                 return c.camera_id == nearest->camera_id;
                                               });
    Score(matcher::LocalizeAgainstNodes(*nm, features, {nearest->node_id}, camera, raw_options),
          alignment, ref_pose, bounds, &q.k1);
    apply_rule(&q.k1);
    const bool run_exhaustive = qi % exhaustive_every == 0;
    if (run_exhaustive && (exhaustive == "both" || exhaustive == "nodes")) {
      Score(matcher::LocalizeAgainstNodes(*nm, features, matcher::AllNodeIds(*m), camera, raw_options),
            alignment, ref_pose, bounds, &q.nodes);
      apply_rule(&q.nodes);
    }
    if (run_exhaustive && (exhaustive == "both" || exhaustive == "global")) {
      Score(matcher::LocalizeGlobal(*nm, features, camera, raw_options), alignment, ref_pose, bounds,
            &q.global);
      apply_rule(&q.global);
    }
    // Negative: the node half the walk away (in walk order), matched alone.
    if (walk.size() >= 4) {
      const auto pos = std::find_if(walk.begin(), walk.end(), [&](const core::Node* n) {
        return n->node_id == nearest->node_id;
      });
      size_t index = (pos - walk.begin() + walk.size() / 2) % walk.size();
      if (leave_one_out && walk[index]->image_name == q.name) index = (index + 1) % walk.size();
      const core::Node* far = walk[index];
      q.negative_node = far->node_id;
      q.negative_distance = (reference.at(far->image_name).translation - ref_pose->translation).norm();
      Score(matcher::LocalizeAgainstNodes(*nm, features, {far->node_id}, camera, raw_options),
            alignment, ref_pose, bounds, &q.negative);
      apply_rule(&q.negative);
    }
    err << "visual: query " << qi + 1 << "/" << query_names.size() << " " << q.name << ": "
        << q.features << " features, k=1 " << q.k1.inliers << "/" << q.k1.correspondences
        << " inliers" << (q.k1.correct ? " correct" : q.k1.success ? " wrong" : " failed");
    if (q.k1.success) {
      err << " (" << JsonNumber(q.k1.translation_error) << ", " << JsonNumber(q.k1.rotation_error_deg)
          << " deg)";
    }
    if (q.nodes.ran) err << ", all nodes " << q.nodes.inliers << (q.nodes.correct ? " correct" : "");
    if (q.global.ran) err << ", global " << q.global.inliers << (q.global.correct ? " correct" : "");
    if (q.negative.ran) err << ", negative " << q.negative.inliers << "/" << q.negative.correspondences;
    err << " (" << JsonNumber(core::MsSince(run_start) / 1000.0) << " s)\n";
    records.push_back(q);
  }

  // Stage times and summaries.
  std::vector<double> extract, total_k1;
  for (const QueryRecord& q : records) {
    if (!q.rejected.empty()) continue;
    extract.push_back(q.extract_ms);
    total_k1.push_back(q.load_ms + q.extract_ms + q.k1.match_ms + q.k1.ransac_ms);
  }
  const Summary k1 = Summarise(records, &QueryRecord::k1);
  const Summary nodes = Summarise(records, &QueryRecord::nodes);
  const Summary global = Summarise(records, &QueryRecord::global);
  const Summary negative = Summarise(records, &QueryRecord::negative);
  auto ratio_of = [](const std::vector<double>& a, const std::vector<double>& b) {
    return Median(a) / Median(b);
  };
  std::vector<double> nodes_match_ransac, global_match_ransac, k1_paired, k1_paired_global;
  for (const QueryRecord& q : records) {
    if (!q.rejected.empty()) continue;
    // Ratios on the same queries (the exhaustive baselines may run on a subset).
    if (q.nodes.ran) {
      nodes_match_ransac.push_back(q.nodes.match_ms + q.nodes.ransac_ms);
      k1_paired.push_back(q.k1.match_ms + q.k1.ransac_ms);
    }
    if (q.global.ran) {
      global_match_ransac.push_back(q.global.match_ms + q.global.ransac_ms);
      k1_paired_global.push_back(q.k1.match_ms + q.k1.ransac_ms);
    }
  }

  // Acceptance rules for the negatives: share of negatives accepted vs k = 1 correct rate.
  const std::vector<Rule> rules = {{8, 0.0},   {10, 0.0},  {12, 0.0},  {15, 0.0},  {20, 0.0},
                                   {30, 0.0},  {8, 0.1},   {8, 0.2},   {12, 0.15}, {12, 0.25},
                                   {15, 0.2},  {15, 0.3},  {20, 0.25}, {20, 0.35}, {30, 0.3}};
  std::ostringstream rules_json;
  int chosen = -1;
  double chosen_correct = -1.0;
  std::vector<double> rule_negative(rules.size()), rule_correct(rules.size());
  for (size_t r = 0; r < rules.size(); ++r) {
    size_t neg = 0, neg_n = 0, cor = 0, cor_n = 0;
    for (const QueryRecord& q : records) {
      if (!q.rejected.empty() || !q.negative.ran) continue;
      ++neg_n;
      neg += accepted(q.negative, rules[r].min_inliers, rules[r].min_ratio);
      ++cor_n;
      const bool ok = accepted(q.k1, rules[r].min_inliers, rules[r].min_ratio) &&
                      q.k1.rotation_error_deg <= bounds.rotation_deg &&
                      q.k1.translation_error <= bounds.translation;
      cor += ok;
    }
    rule_negative[r] = neg_n ? double(neg) / neg_n : std::nan("");
    rule_correct[r] = cor_n ? double(cor) / cor_n : std::nan("");
    if (rule_negative[r] <= 0.01 && rule_correct[r] > chosen_correct) {
      chosen = static_cast<int>(r);
      chosen_correct = rule_correct[r];
    }
    rules_json << (r ? ",\n" : "") << "      {\"min_inliers\": " << rules[r].min_inliers
               << ", \"min_inlier_ratio\": " << JsonNumber(rules[r].min_ratio)
               << ", \"negatives_accepted_rate\": " << JsonNumber(rule_negative[r])
               << ", \"k1_correct_rate\": " << JsonNumber(rule_correct[r]) << "}";
  }

  ColmapComparison colmap_result;
  if (!colmap_ws.empty()) {
    if (colmap_out.empty()) colmap_out = json_path.string() + ".colmap_ws";
    std::vector<QueryRecord> subset;
    for (size_t i = 0; i < records.size(); i += colmap_every) subset.push_back(records[i]);
    colmap_result = RunColmap(colmap_ws, colmap_out, colmap, subset, reference, colmap_neighbours,
                              feature_options.max_num_features, feature_options.contrast_threshold / 6.0, bounds, query_dir,
                              map_model.empty() ? nullptr : &model_from_map, err);
    if (!colmap_result.error.empty()) err << "visual: colmap comparison: " << colmap_result.error << "\n";
  }

  std::ostringstream j;
  j << "{\n"
    << "  \"map\": " << JsonString(map_path.string()) << ",\n"
    << "  \"map_source\": " << JsonString(map_source) << ",\n"
    << "  \"queries_dir\": " << JsonString(query_dir.string()) << ",\n"
    << "  \"reference\": " << JsonString(reference_path.string()) << ",\n"
    << "  \"leave_one_out\": " << (leave_one_out ? "true" : "false") << ",\n"
    << "  \"map_nodes\": " << map.nodes.size() << ",\n"
    << "  \"map_points\": " << map.points.size() << ",\n"
    << "  \"solver\": " << JsonString(matcher::PnpSolverName(pose_options.solver)) << ",\n"
    << "  \"success_rule\": {\"min_inliers\": " << pose_options.min_inliers
    << ", \"min_inlier_ratio\": " << JsonNumber(pose_options.min_inlier_ratio) << "},\n"
    << "  \"walk_extent\": " << JsonNumber(extent) << ",\n"
    << "  \"alignment_rms\": " << JsonNumber(alignment_rms) << ",\n"
    << "  \"map_node_median_rotation_error_deg\": " << JsonNumber(Median(node_rotation_errors)) << ",\n"
    << "  \"correct_bounds\": {\"rotation_deg\": " << JsonNumber(bounds.rotation_deg)
    << ", \"translation\": " << JsonNumber(bounds.translation) << ", \"translation_frac_extent\": "
    << JsonNumber(translation_frac) << ", \"loose_rotation_deg\": " << JsonNumber(bounds.loose_rotation_deg)
    << ", \"loose_translation_frac_extent\": 0.05},\n"
    << "  \"queries\": " << k1.queries << ",\n"
    << "  \"rejected_queries\": "
    << std::count_if(records.begin(), records.end(), [](const QueryRecord& q) { return !q.rejected.empty(); })
    << ",\n"
    << "  \"success_rate\": " << Rate(k1.success, k1.queries) << ",\n"
    << "  \"correct_rate\": " << Rate(k1.correct, k1.queries) << ",\n"
    << "  \"correct_rate_loose\": " << Rate(k1.correct_loose, k1.queries) << ",\n"
    << "  \"median_translation_error\": " << JsonNumber(Median(k1.translation)) << ",\n"
    << "  \"median_translation_error_frac_extent\": " << JsonNumber(Median(k1.translation) / extent) << ",\n"
    << "  \"median_rotation_error_deg\": " << JsonNumber(Median(k1.rotation)) << ",\n"
    << "  \"median_inliers\": " << JsonNumber(Median(k1.inliers)) << ",\n"
    << "  \"ms\": {\"extract\": " << StageJson(extract) << ", \"match\": " << StageJson(k1.match)
    << ", \"ransac\": " << StageJson(k1.ransac) << "},\n"
    << "  \"ms_per_query\": " << JsonNumber(Median(total_k1)) << ",\n"
    << "  \"exhaustive\": " << (nodes.queries ? SummaryJson(nodes, extract, extent, "  ") : "null") << ",\n"
    << "  \"exhaustive_global\": " << (global.queries ? SummaryJson(global, extract, extent, "  ") : "null")
    << ",\n"
    << "  \"speedup_match_ransac_k1_vs_exhaustive\": "
    << JsonNumber(nodes_match_ransac.empty() ? std::nan("") : ratio_of(nodes_match_ransac, k1_paired))
    << ",\n"
    << "  \"speedup_match_ransac_k1_vs_exhaustive_global\": "
    << JsonNumber(global_match_ransac.empty() ? std::nan("") : ratio_of(global_match_ransac, k1_paired_global))
    << ",\n"
    << "  \"negatives\": {\"queries\": " << negative.queries << ", \"accepted_rate\": "
    << Rate(negative.success, negative.queries) << ", \"median_inliers\": " << JsonNumber(Median(negative.inliers))
    << ",\n    \"rules\": [\n" << rules_json.str() << "\n    ],\n    \"chosen_rule\": ";
  if (chosen >= 0) {
    j << "{\"min_inliers\": " << rules[chosen].min_inliers << ", \"min_inlier_ratio\": "
      << JsonNumber(rules[chosen].min_ratio) << ", \"negatives_accepted_rate\": "
      << JsonNumber(rule_negative[chosen]) << ", \"k1_correct_rate\": " << JsonNumber(rule_correct[chosen]) << "}";
  } else {
    j << "null";
  }
  j << "},\n  \"colmap\": ";
  if (colmap_result.ran && colmap_result.queries > 0) {
    j << "{\"queries\": " << colmap_result.queries << ", \"registered_rate\": "
      << Rate(colmap_result.registered, colmap_result.queries) << ", \"correct_rate\": "
      << Rate(colmap_result.correct, colmap_result.queries) << ", \"correct_rate_loose\": "
      << Rate(colmap_result.correct_loose, colmap_result.queries) << ", \"ms_per_query\": "
      << JsonNumber(colmap_result.total_ms / colmap_result.queries) << ", \"median_translation_error\": "
      << JsonNumber(Median(colmap_result.translation)) << ", \"median_rotation_error_deg\": "
      << JsonNumber(Median(colmap_result.rotation)) << ", \"speedup_ours_k1\": "
      << JsonNumber(colmap_result.total_ms / colmap_result.queries / Median(total_k1)) << "}";
  } else if (!colmap_result.error.empty()) {
    j << "{\"error\": " << JsonString(colmap_result.error) << "}";
  } else {
    j << "null";
  }
  j << ",\n  \"per_query\": [\n";
  for (size_t i = 0; i < records.size(); ++i) {
    const QueryRecord& q = records[i];
    j << "    {\"name\": " << JsonString(q.name) << ", \"rejected\": " << JsonString(q.rejected)
      << ", \"features\": " << q.features << ", \"nearest_node\": " << q.nearest_node
      << ", \"k1_inliers\": " << q.k1.inliers << ", \"k1_ratio\": " << JsonNumber(q.k1.inlier_ratio)
      << ", \"k1_t_err\": " << JsonNumber(q.k1.translation_error)
      << ", \"k1_r_err_deg\": " << JsonNumber(q.k1.rotation_error_deg)
      << ", \"negative_node\": " << q.negative_node << ", \"negative_inliers\": " << q.negative.inliers
      << ", \"negative_ratio\": " << JsonNumber(q.negative.inlier_ratio) << "}"
      << (i + 1 < records.size() ? "," : "") << "\n";
  }
  j << "  ]\n}\n";
  if (!WriteFileAtomically(json_path, j.str(), &error)) {
    err << "emloc_eval: error: visual: " << error << "\n";
    return 1;
  }
  out << "visual: " << k1.queries << " queries, k=1 success " << Rate(k1.success, k1.queries)
      << ", correct " << Rate(k1.correct, k1.queries) << ", median errors "
      << JsonNumber(Median(k1.translation)) << " / " << JsonNumber(Median(k1.rotation)) << " deg; wrote "
      << json_path.string() << "\n";
  return 0;
}

}  // namespace emloc::eval
