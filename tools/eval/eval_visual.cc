// emloc_eval visual: see eval_visual.h.

#include "tools/eval/eval_visual.h"

#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include "emloc/core/format.h"
#include "emloc/core/geometry.h"
#include "emloc/core/map_io.h"
#include "emloc/core/process.h"
#include "emloc/core/statistics.h"
#include "emloc/core/time.h"
#include "emloc/matcher/image_input.h"
#include "emloc/matcher/localize.h"
#include "emloc/mapping/colmap_driver.h"
#include "emloc/mapping/colmap_model.h"
#include "emloc/mapping/map_from_model.h"
#include "emloc/mapping/reference_poses.h"
#include "tools/common/cli.h"
#include "tools/common/json.h"

namespace emloc::eval {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using core::Median;
using core::Num;
using core::Quantile;
using tools::Json;
using tools::Real;

constexpr double kLooseRotationDeg = 5.0;      // correct_loose: rotation error bound
constexpr double kLooseTranslationFrac = 0.05;  // correct_loose: position error bound / walk extent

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
  long extract_page_faults = 0;  // the process's minor page faults during the extraction
  uint32_t nearest_node = 0;
  uint32_t negative_node = 0;
  double negative_distance = 0.0;  // reference units
  Attempt k1, nodes, global, negative;
};

struct Bounds {
  double rotation_deg = 2.0;
  double translation = 0.0;  // reference units
  double loose_rotation_deg = kLooseRotationDeg;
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

bool Accepted(const Attempt& a, int min_inliers, double min_ratio) {
  return a.found && a.inliers >= min_inliers && a.inlier_ratio >= min_ratio;
}

// Every attempt runs under a permissive rule (raw inliers and ratio for the rule sweep); success
// is decided here by the success rule.
void ApplyRule(const matcher::PoseEstimatorOptions& rule, Attempt* a) {
  a->success = Accepted(*a, rule.min_inliers, rule.min_inlier_ratio);
  a->correct = a->correct && a->success;
  a->correct_loose = a->correct_loose && a->success;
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

// --- load ----------------------------------------------------------------------------------------

// The map to localise against, and what the report says of it.
struct LoadedMap {
  core::Map map;
  fs::path path;       // the report's "map" (the model folder with --map-from-model)
  std::string source;  // "file", or the model, database and what was kept
  std::optional<mapping::ColmapModel> model;  // --map-from-model: the map images' model, for COLMAP
};

// Only the largest SfM sub-model: poses of different sub-models live in different frames.
void KeepLargestSubModel(core::Map* map, std::ostream& err) {
  std::map<uint32_t, size_t> per_model;
  for (const core::Node& n : map->nodes) ++per_model[n.model_id];
  if (per_model.size() <= 1) return;
  uint32_t best = 0;
  size_t count = 0;
  for (auto [m, c] : per_model) {
    if (c > count) best = m, count = c;
  }
  core::Map sub = *map;
  sub.nodes.clear();
  for (const core::Node& n : map->nodes) {
    if (n.model_id == best) sub.nodes.push_back(n);
  }
  std::unordered_set<uint32_t> keep;
  for (const core::Node& n : sub.nodes) keep.insert(n.visible_point_ids.begin(), n.visible_point_ids.end());
  sub.points.clear();
  for (const core::Point& p : map->points) {
    if (keep.count(p.point_id)) sub.points.push_back(p);
  }
  err << "visual: using the largest sub-model (" << sub.nodes.size() << " of " << map->nodes.size() << " nodes)\n";
  *map = std::move(sub);
}

LoadedMap LoadMap(const VisualEvalOptions& o, std::ostream& err) {
  LoadedMap loaded;
  std::string error;
  if (!o.map_from_model.empty()) {
    err << "visual: building the map from " << o.map_from_model << " and " << o.map_database << "\n";
    auto built = mapping::MapFromModel(o.map_from_model, o.map_database, o.map_every,
                                       "emloc_eval visual --map-from-model " + o.map_from_model.string(), &error);
    if (!built) throw std::runtime_error(error);
    err << "visual: map: " << built->summary << "\n";
    loaded.map = std::move(built->map);
    loaded.model = std::move(built->model);
    loaded.path = o.map_from_model;
    loaded.source = "model " + o.map_from_model.string() + " + database " + o.map_database.string() + ": " +
                    built->summary;
  } else {
    err << "visual: reading " << o.map << "\n";
    auto map = core::ReadMap(o.map, &error);
    if (!map) throw std::runtime_error(error);
    loaded.map = std::move(*map);
    loaded.path = o.map;
    loaded.source = "file";
  }
  KeepLargestSubModel(&loaded.map, err);
  if (loaded.map.nodes.empty()) throw std::runtime_error("the map has no nodes");
  return loaded;
}

using ReferencePoses = std::map<std::string, core::Rigid3d>;  // world_from_camera by image name

ReferencePoses LoadReference(const fs::path& path) {
  if (path.empty()) return {};
  std::string error;
  auto r = mapping::ReadReferencePoses(path, &error);
  if (!r) throw std::runtime_error(error);
  return std::move(*r);
}

// The largest distance between two reference camera centres; NaN without a reference.
double WalkExtent(const ReferencePoses& reference) {
  if (reference.empty()) return std::nan("");
  double extent = 0.0;
  for (const auto& [a, pa] : reference) {
    for (const auto& [b, pb] : reference) extent = std::max(extent, (pa.translation - pb.translation).norm());
  }
  return extent;
}

// The query images in name order (every N-th, at most max_queries): the folder's images that
// are not map nodes, or with --leave-one-out those that are.
std::vector<std::string> ListQueries(const VisualEvalOptions& o,
                                     const std::unordered_map<std::string, const core::Node*>& node_by_name) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(o.queries)) {
    if (!matcher::HasQueryImageExtension(e.path())) continue;
    const std::string name = e.path().filename().string();
    const bool is_node = node_by_name.count(name) > 0;
    if (o.leave_one_out ? !is_node : is_node) continue;
    names.push_back(name);
  }
  std::sort(names.begin(), names.end());
  std::vector<std::string> kept;
  for (size_t i = 0; i < names.size(); i += o.every) kept.push_back(names[i]);
  if (o.max_queries > 0 && kept.size() > o.max_queries) kept.resize(o.max_queries);
  if (kept.empty()) {
    throw std::runtime_error("no query images in \"" + o.queries.string() + "\"" +
                             (o.leave_one_out ? " that are map nodes" : " that are not map nodes"));
  }
  return kept;
}

// --- align ---------------------------------------------------------------------------------------

// ref_from_map fitted robustly (core::AlignCameraPosesRobust) on the map's nodes with a reference
// pose, except node image `skip`; *outliers: the names of the nodes the fit left out.
std::optional<core::RobustAlignment> AlignRobustWithout(const core::Map& map, const ReferencePoses& reference,
                                                        const std::string& skip, std::vector<std::string>* outliers) {
  std::vector<core::Rigid3d> src, dst;
  std::vector<std::string> names;
  for (const core::Node& n : map.nodes) {
    if (n.image_name == skip) continue;
    const auto it = reference.find(n.image_name);
    if (it == reference.end()) continue;
    src.push_back(n.world_from_camera);
    dst.push_back(it->second);
    names.push_back(n.image_name);
  }
  auto fit = core::AlignCameraPosesRobust(src, dst);
  if (fit && outliers) {
    for (size_t i = 0; i < names.size(); ++i) {
      if (!fit->inliers[i]) outliers->push_back(names[i]);
    }
  }
  return fit;
}

std::optional<core::Sim3d> AlignWithout(const core::Map& map, const ReferencePoses& reference,
                                        const std::string& skip) {
  const auto fit = AlignRobustWithout(map, reference, skip, nullptr);
  if (!fit) return std::nullopt;
  return fit->target_from_source;
}

struct MapAlignment {
  std::optional<core::Sim3d> ref_from_map;
  // The robust fit: cameras used, inliers, their bound and RMS, and the outliers' names.
  size_t cameras = 0, inliers = 0;
  double inlier_bound = std::nan(""), rms_inliers = std::nan("");
  std::vector<std::string> outliers;
  double rms = std::nan("");  // all camera centres after the alignment, reference units
  // Rotation error of the map's own nodes after the alignment: the floor under any query's error.
  std::vector<double> node_rotation_errors_deg;
};

MapAlignment AlignMap(const core::Map& map, const ReferencePoses& reference) {
  MapAlignment a;
  const auto fit = AlignRobustWithout(map, reference, "", &a.outliers);
  if (!fit) return a;
  a.ref_from_map = fit->target_from_source;
  a.cameras = fit->inliers.size();
  a.inliers = fit->num_inliers;
  a.inlier_bound = fit->inlier_bound;
  a.rms_inliers = fit->rms_inlier_error;
  double sum = 0.0;
  size_t count = 0;
  for (const core::Node& n : map.nodes) {
    const auto it = reference.find(n.image_name);
    if (it == reference.end()) continue;
    sum += ((*a.ref_from_map) * n.world_from_camera.translation - it->second.translation).squaredNorm();
    ++count;
    const core::Rigid3d aligned = a.ref_from_map->TransformPose(n.world_from_camera);
    a.node_rotation_errors_deg.push_back(aligned.rotation.angularDistance(it->second.rotation) * 180.0 / M_PI);
  }
  a.rms = std::sqrt(sum / std::max<size_t>(1, count));
  return a;
}

// --- localise ------------------------------------------------------------------------------------

// What every query's localisation shares.
struct QueryContext {
  const VisualEvalOptions& options;
  const core::Map& map;
  const std::unordered_map<std::string, const core::Node*>& node_by_name;
  const ReferencePoses& reference;
  const MapAlignment& alignment;
  std::vector<const core::Node*> walk;  // nodes with a reference pose, in name (walk) order
  matcher::NodeMatcher& node_matcher;   // over the whole map
  matcher::PoseEstimatorOptions rule;   // the success rule
  matcher::PoseEstimatorOptions raw;    // permissive: every attempt's raw inliers and ratio
  Bounds bounds;
};

// The nodes of `map` with a reference pose, nearest the query's reference centre first.
std::vector<std::pair<double, const core::Node*>> NodesByDistance(const core::Map& map,
                                                                  const ReferencePoses& reference,
                                                                  const core::Rigid3d& ref_pose) {
  std::vector<std::pair<double, const core::Node*>> by_distance;
  for (const core::Node& n : map.nodes) {
    const auto it = reference.find(n.image_name);
    if (it == reference.end()) continue;
    by_distance.emplace_back((it->second.translation - ref_pose.translation).norm(), &n);
  }
  std::sort(by_distance.begin(), by_distance.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  return by_distance;
}

// k = 1, the exhaustive baselines and the negative for one query whose features are extracted;
// *neighbours: the map images nearest the query (for COLMAP's pairs).
void LocaliseQuery(const QueryContext& c, size_t qi, const matcher::QueryFeatures& features, QueryRecord* q,
                   std::vector<std::string>* neighbours) {
  const auto ref_it = c.reference.find(q->name);
  // Leave-one-out: the map without this query's node (and the alignment without it).
  std::optional<core::Map> reduced;
  std::optional<matcher::NodeMatcher> reduced_matcher;
  std::optional<core::Sim3d> alignment = c.alignment.ref_from_map;
  const core::Map* m = &c.map;
  matcher::NodeMatcher* nm = &c.node_matcher;
  if (c.options.leave_one_out) {
    reduced = WithoutNode(c.map, c.node_by_name.at(q->name)->node_id);
    reduced_matcher.emplace(*reduced, matcher::NodeMatcherOptions{});
    m = &*reduced;
    nm = &*reduced_matcher;
    alignment = AlignWithout(c.map, c.reference, q->name);
  }
  // k = 1: the node whose reference centre is nearest the query's.
  const auto by_distance = ref_it == c.reference.end() ? std::vector<std::pair<double, const core::Node*>>{}
                                                       : NodesByDistance(*m, c.reference, ref_it->second);
  if (by_distance.empty()) {
    q->rejected = "no reference pose for the query (k = 1 needs one)";
    return;
  }
  const core::Rigid3d& ref_pose = ref_it->second;
  const core::Node* nearest = by_distance.front().second;
  for (size_t k = 0; k < by_distance.size() && k < c.options.colmap_neighbours; ++k) {
    neighbours->push_back(by_distance[k].second->image_name);
  }
  q->nearest_node = nearest->node_id;
  const core::Camera& camera = *std::find_if(m->cameras.begin(), m->cameras.end(), [&](const core::Camera& cam) {
    return cam.camera_id == nearest->camera_id;
  });
  auto attempt = [&](const matcher::LocalizationResult& r, Attempt* a) {
    Score(r, alignment, ref_pose, c.bounds, a);
    ApplyRule(c.rule, a);
  };
  attempt(matcher::LocalizeAgainstNodes(*nm, features, {nearest->node_id}, camera, c.raw), &q->k1);
  const bool run_exhaustive = qi % c.options.exhaustive_every == 0;
  const std::string& exhaustive = c.options.exhaustive;
  if (run_exhaustive && (exhaustive == "both" || exhaustive == "nodes")) {
    attempt(matcher::LocalizeAgainstNodes(*nm, features, matcher::AllNodeIds(*m), camera, c.raw), &q->nodes);
  }
  if (run_exhaustive && (exhaustive == "both" || exhaustive == "global")) {
    attempt(matcher::LocalizeGlobal(*nm, features, camera, c.raw), &q->global);
  }
  // Negative: the node half the walk away (in walk order), matched alone.
  if (c.walk.size() >= 4) {
    const auto pos = std::find_if(c.walk.begin(), c.walk.end(),
                                  [&](const core::Node* n) { return n->node_id == nearest->node_id; });
    size_t index = (pos - c.walk.begin() + c.walk.size() / 2) % c.walk.size();
    if (c.options.leave_one_out && c.walk[index]->image_name == q->name) index = (index + 1) % c.walk.size();
    const core::Node* far = c.walk[index];
    q->negative_node = far->node_id;
    q->negative_distance = (c.reference.at(far->image_name).translation - ref_pose.translation).norm();
    attempt(matcher::LocalizeAgainstNodes(*nm, features, {far->node_id}, camera, c.raw), &q->negative);
  }
}

void PrintQuery(const QueryRecord& q, size_t qi, size_t total, Clock::time_point run_start, std::ostream& err) {
  err << "visual: query " << qi + 1 << "/" << total << " " << q.name << ": " << q.features << " features, k=1 "
      << q.k1.inliers << "/" << q.k1.correspondences << " inliers"
      << (q.k1.correct ? " correct" : q.k1.success ? " wrong" : " failed");
  if (q.k1.success) err << " (" << Num(q.k1.translation_error) << ", " << Num(q.k1.rotation_error_deg) << " deg)";
  if (q.nodes.ran) err << ", all nodes " << q.nodes.inliers << (q.nodes.correct ? " correct" : "");
  if (q.global.ran) err << ", global " << q.global.inliers << (q.global.correct ? " correct" : "");
  if (q.negative.ran) err << ", negative " << q.negative.inliers << "/" << q.negative.correspondences;
  err << " (" << Num(core::MsSince(run_start) / 1000.0) << " s)\n";
}

// Every query through load, SIFT and LocaliseQuery; *colmap_neighbours per query name.
std::vector<QueryRecord> LocaliseQueries(const QueryContext& c, const std::vector<std::string>& names,
                                         std::map<std::string, std::vector<std::string>>* colmap_neighbours,
                                         std::ostream& err) {
  std::vector<QueryRecord> records;
  const matcher::ImageInputOptions image_options;
  const auto run_start = Clock::now();
  for (size_t qi = 0; qi < names.size(); ++qi) {
    QueryRecord q;
    q.name = names[qi];
    std::string error;
    auto t = Clock::now();
    const auto image = matcher::LoadQueryImage(c.options.queries / q.name, image_options, &error);
    q.load_ms = core::MsSince(t);
    if (!image) {
      q.rejected = error;
      records.push_back(q);
      err << "visual: query " << qi + 1 << "/" << names.size() << " " << q.name << ": rejected: " << error << "\n";
      continue;
    }
    t = Clock::now();
    const long faults_before = core::MinorPageFaults();
    const matcher::QueryFeatures features = matcher::ExtractFeatures(*image, c.options.features);
    q.extract_ms = core::MsSince(t);
    q.extract_page_faults = core::MinorPageFaults() - faults_before;
    q.features = static_cast<int>(features.keypoints.size());
    std::vector<std::string> neighbours;
    LocaliseQuery(c, qi, features, &q, &neighbours);
    if (!neighbours.empty()) (*colmap_neighbours)[q.name] = std::move(neighbours);
    if (q.rejected.empty()) PrintQuery(q, qi, names.size(), run_start, err);
    records.push_back(q);
  }
  return records;
}

// --- COLMAP --------------------------------------------------------------------------------------

struct ColmapComparison {
  bool ran = false;
  std::string error;
  size_t queries = 0, registered = 0, correct = 0, correct_loose = 0;
  double total_ms = 0.0;
  std::vector<double> translation, rotation;
};

// The comparison's work folder: a copy of the map workspace's database (database + WAL), the
// map images (a link to their folder) and the queries (links in their own folder so their names
// cannot collide with map images), the query list and the match pairs, and the input model.
// Returns the names of the queries handed to COLMAP; *error when the model cannot be written.
std::vector<std::string> PrepareColmapWork(const fs::path& map_ws, const fs::path& work,
                                           const std::vector<QueryRecord>& records,
                                           const std::map<std::string, std::vector<std::string>>& neighbours,
                                           const fs::path& query_dir, const mapping::ColmapModel& model,
                                           bool model_from_map, std::string* error) {
  std::error_code ec;
  fs::remove_all(work, ec);
  fs::create_directories(work / "logs", ec);
  fs::create_directories(work / "images", ec);
  for (const char* f : {"database.db", "database.db-wal", "database.db-shm"}) {
    if (fs::exists(map_ws / f)) fs::copy_file(map_ws / f, work / f, ec);
  }
  // The map images' folder, as the database names them.
  std::string folder;
  if (!model.images.empty()) folder = fs::path(model.images.begin()->second.name).parent_path().string();
  const fs::path image_root = work / "images";
  fs::create_symlink(fs::absolute(map_ws / "images" / folder), image_root / (folder.empty() ? "map" : folder), ec);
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
  if (model_from_map) {
    if (!mapping::WriteColmapModel(model, work / "sparse_in", error)) return {};
  } else {
    fs::copy(model.name, work / "sparse_in", fs::copy_options::recursive, ec);
  }
  fs::create_directories(work / "sparse_out", ec);
  return names;
}

// Errors of COLMAP's registered queries against the reference, after aligning the registrator's
// output model on its map images.
void ScoreColmapModel(const mapping::ColmapModel& out, const ReferencePoses& reference, const Bounds& bounds,
                      ColmapComparison* c) {
  std::vector<core::Rigid3d> src, dst;
  std::map<std::string, core::Rigid3d> registered;
  for (const auto& [id, image] : out.images) {
    const fs::path p(image.name);
    if (p.parent_path() == "queries") {
      registered[p.filename().string()] = image.world_from_camera;
    } else if (reference.count(p.filename().string())) {
      src.push_back(image.world_from_camera);
      dst.push_back(reference.at(p.filename().string()));
    }
  }
  const auto robust_fit = core::AlignCameraPosesRobust(src, dst);
  const std::optional<core::Sim3d> ref_from_model =
      robust_fit ? std::optional<core::Sim3d>(robust_fit->target_from_source) : std::nullopt;
  for (const auto& [name, pose] : registered) {
    ++c->registered;
    if (!ref_from_model || !reference.count(name)) continue;
    const core::Rigid3d estimate = ref_from_model->TransformPose(pose);
    const double t = (estimate.translation - reference.at(name).translation).norm();
    const double r = estimate.rotation.angularDistance(reference.at(name).rotation) * 180.0 / M_PI;
    c->translation.push_back(t);
    c->rotation.push_back(r);
    c->correct += (r <= bounds.rotation_deg && t <= bounds.translation);
    c->correct_loose += (r <= bounds.loose_rotation_deg && t <= bounds.loose_translation);
  }
}

// COLMAP's own registration of every colmap_every-th query: features of the queries into a copy
// of the map's database (same camera as the map), matches to the nearest map images, and
// image_registrator on a copy of the map's model. A failure is reported in the result.
ColmapComparison RunColmap(const VisualEvalOptions& o, const std::vector<QueryRecord>& records,
                           const ReferencePoses& reference,
                           const std::map<std::string, std::vector<std::string>>& neighbours, const Bounds& bounds,
                           const std::optional<mapping::ColmapModel>& model_from_map, std::ostream& err) {
  ColmapComparison c;
  const fs::path work = o.colmap_out.empty() ? fs::path(o.json.string() + ".colmap_ws") : o.colmap_out;
  std::vector<QueryRecord> subset;
  for (size_t i = 0; i < records.size(); i += o.colmap_every) subset.push_back(records[i]);
  std::optional<std::vector<mapping::ColmapModel>> models;
  const mapping::ColmapModel* largest = model_from_map ? &*model_from_map : nullptr;
  if (largest == nullptr) {
    models = mapping::ReadColmapModels(o.colmap_workspace / "sparse", &c.error);
    if (!models) return c;
    largest = &models->front();
    for (const auto& m : *models) {
      if (m.images.size() > largest->images.size()) largest = &m;
    }
  }
  const std::vector<std::string> names = PrepareColmapWork(o.colmap_workspace, work, subset, neighbours, o.queries,
                                                           *largest, model_from_map.has_value(), &c.error);
  if (!c.error.empty()) return c;
  const std::string db = (work / "database.db").string();
  const std::vector<std::vector<std::string>> stages = {
      {o.colmap, "feature_extractor", "--database_path", db, "--image_path", (work / "images").string(),
       "--image_list_path", (work / "query_list.txt").string(), "--ImageReader.existing_camera_id",
       std::to_string(largest->cameras.begin()->first), "--SiftExtraction.use_gpu", "0",
       "--SiftExtraction.num_threads", "2", "--SiftExtraction.max_num_features",
       std::to_string(o.features.max_num_features), "--SiftExtraction.peak_threshold",
       std::to_string(o.features.contrast_threshold / 6.0)},
      {o.colmap, "matches_importer", "--database_path", db, "--match_list_path", (work / "pairs.txt").string(),
       "--match_type", "pairs", "--SiftMatching.use_gpu", "0", "--SiftMatching.num_threads", "2"},
      {o.colmap, "image_registrator", "--database_path", db, "--input_path", (work / "sparse_in").string(),
       "--output_path", (work / "sparse_out").string()},
  };
  const auto start = Clock::now();
  for (const auto& args : stages) {
    err << "visual: colmap " << args[1] << " on " << names.size() << " queries\n";
    const fs::path log = work / "logs" / (args[1] + ".log");
    std::string error;
    const int rc = mapping::RunLoggedProcess(args, {"QT_QPA_PLATFORM=offscreen"}, log, [](const std::string&) {},
                                             &error);
    if (rc != 0) {
      c.error = "colmap " + args[1] + " failed (exit " + std::to_string(rc) + "): see " + log.string();
      return c;
    }
  }
  c.total_ms = core::MsSince(start);
  c.ran = true;
  c.queries = names.size();
  const auto out = mapping::ReadColmapModel(work / "sparse_out", &c.error);
  if (!out) return c;
  ScoreColmapModel(*out, reference, bounds, &c);
  return c;
}

// --- score and report ----------------------------------------------------------------------------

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

double Ratio(size_t n, size_t d) { return d ? static_cast<double>(n) / d : std::nan(""); }

Json Rate(size_t n, size_t d) { return Real(Ratio(n, d)); }

Json Stage(const std::vector<double>& v) {
  Json j;
  j["p50"] = Real(Quantile(v, 0.5));
  j["p95"] = Real(Quantile(v, 0.95));
  return j;
}

// success_rate ... ms of a summary (the keys after its query count).
void AddSummary(const Summary& s, const std::vector<double>& extract_ms, double extent, Json* j) {
  (*j)["success_rate"] = Rate(s.success, s.queries);
  (*j)["correct_rate"] = Rate(s.correct, s.queries);
  (*j)["correct_rate_loose"] = Rate(s.correct_loose, s.queries);
  (*j)["median_translation_error"] = Real(Median(s.translation));
  (*j)["median_translation_error_frac_extent"] = Real(Median(s.translation) / extent);
  (*j)["median_rotation_error_deg"] = Real(Median(s.rotation));
  (*j)["median_inliers"] = Real(Median(s.inliers));
  Json ms;
  ms["extract"] = Stage(extract_ms);
  ms["match"] = Stage(s.match);
  ms["ransac"] = Stage(s.ransac);
  (*j)["ms"] = ms;
}

// A baseline's summary, null when it never ran.
Json SummaryJson(const Summary& s, const std::vector<double>& extract_ms, double extent) {
  if (s.queries == 0) return nullptr;
  Json j;
  j["queries"] = s.queries;
  AddSummary(s, extract_ms, extent, &j);
  return j;
}

struct Rule {
  int min_inliers;
  double min_ratio;
};

// Acceptance rules for the negatives: the share of negatives each accepts vs the k = 1 correct
// rate under it; the chosen rule accepts at most 1 % of the negatives with the best correct rate.
Json NegativesJson(const std::vector<QueryRecord>& records, const Summary& negative, const Bounds& bounds) {
  const std::vector<Rule> rules = {{8, 0.0},   {10, 0.0},  {12, 0.0},  {15, 0.0},  {20, 0.0},
                                   {30, 0.0},  {8, 0.1},   {8, 0.2},   {12, 0.15}, {12, 0.25},
                                   {15, 0.2},  {15, 0.3},  {20, 0.25}, {20, 0.35}, {30, 0.3}};
  Json rows = Json::array();
  Json chosen = nullptr;
  double chosen_correct = -1.0;
  for (const Rule& rule : rules) {
    size_t neg = 0, cor = 0, n = 0;
    for (const QueryRecord& q : records) {
      if (!q.rejected.empty() || !q.negative.ran) continue;
      ++n;
      neg += Accepted(q.negative, rule.min_inliers, rule.min_ratio);
      cor += Accepted(q.k1, rule.min_inliers, rule.min_ratio) && q.k1.rotation_error_deg <= bounds.rotation_deg &&
             q.k1.translation_error <= bounds.translation;
    }
    const double negative_rate = Ratio(neg, n), correct_rate = Ratio(cor, n);
    Json row;
    row["min_inliers"] = rule.min_inliers;
    row["min_inlier_ratio"] = Real(rule.min_ratio);
    row["negatives_accepted_rate"] = Real(negative_rate);
    row["k1_correct_rate"] = Real(correct_rate);
    if (negative_rate <= 0.01 && correct_rate > chosen_correct) {
      chosen = row;
      chosen_correct = correct_rate;
    }
    rows.push_back(row);
  }
  Json j;
  j["queries"] = negative.queries;
  j["accepted_rate"] = Rate(negative.success, negative.queries);
  j["median_inliers"] = Real(Median(negative.inliers));
  j["rules"] = rows;
  j["chosen_rule"] = chosen;
  return j;
}

Json ColmapJson(const ColmapComparison& c, double k1_ms_per_query) {
  if (!c.ran || c.queries == 0) {
    if (c.error.empty()) return nullptr;
    return Json{{"error", c.error}};
  }
  Json j;
  j["queries"] = c.queries;
  j["registered_rate"] = Rate(c.registered, c.queries);
  j["correct_rate"] = Rate(c.correct, c.queries);
  j["correct_rate_loose"] = Rate(c.correct_loose, c.queries);
  j["ms_per_query"] = Real(c.total_ms / c.queries);
  j["median_translation_error"] = Real(Median(c.translation));
  j["median_rotation_error_deg"] = Real(Median(c.rotation));
  j["speedup_ours_k1"] = Real(c.total_ms / c.queries / k1_ms_per_query);
  return j;
}

Json PerQueryJson(const std::vector<QueryRecord>& records) {
  Json rows = Json::array();
  for (const QueryRecord& q : records) {
    Json row;
    row["name"] = q.name;
    row["rejected"] = q.rejected;
    row["features"] = q.features;
    row["extract_ms"] = Real(q.extract_ms);
    row["extract_page_faults"] = q.extract_page_faults;
    row["nearest_node"] = q.nearest_node;
    row["k1_inliers"] = q.k1.inliers;
    row["k1_ratio"] = Real(q.k1.inlier_ratio);
    row["k1_t_err"] = Real(q.k1.translation_error);
    row["k1_r_err_deg"] = Real(q.k1.rotation_error_deg);
    row["negative_node"] = q.negative_node;
    row["negative_inliers"] = q.negative.inliers;
    row["negative_ratio"] = Real(q.negative.inlier_ratio);
    rows.push_back(row);
  }
  return rows;
}

// Median of a / median of b over the queries where `ran` (the exhaustive baselines may run on a
// subset): how much longer match + RANSAC of a baseline take than k = 1's.
double Speedup(const std::vector<QueryRecord>& records, Attempt QueryRecord::*baseline) {
  std::vector<double> baseline_ms, k1_ms;
  for (const QueryRecord& q : records) {
    if (!q.rejected.empty() || !(q.*baseline).ran) continue;
    baseline_ms.push_back((q.*baseline).match_ms + (q.*baseline).ransac_ms);
    k1_ms.push_back(q.k1.match_ms + q.k1.ransac_ms);
  }
  return baseline_ms.empty() ? std::nan("") : Median(baseline_ms) / Median(k1_ms);
}

// What the report needs besides the records.
struct RunFacts {
  const VisualEvalOptions& options;
  const LoadedMap& map;
  const MapAlignment& alignment;
  double extent;
  Bounds bounds;
  matcher::PoseEstimatorOptions rule;
};

Json Report(const RunFacts& f, const std::vector<QueryRecord>& records, const ColmapComparison& colmap) {
  std::vector<double> extract_ms, extract_faults, total_k1_ms;
  for (const QueryRecord& q : records) {
    if (!q.rejected.empty()) continue;
    extract_ms.push_back(q.extract_ms);
    extract_faults.push_back(static_cast<double>(q.extract_page_faults));
    total_k1_ms.push_back(q.load_ms + q.extract_ms + q.k1.match_ms + q.k1.ransac_ms);
  }
  const Summary k1 = Summarise(records, &QueryRecord::k1);
  Json j;
  j["map"] = f.map.path.string();
  j["map_source"] = f.map.source;
  j["queries_dir"] = f.options.queries.string();
  j["reference"] = f.options.reference.string();
  j["leave_one_out"] = f.options.leave_one_out;
  j["map_nodes"] = f.map.map.nodes.size();
  j["map_points"] = f.map.map.points.size();
  j["solver"] = matcher::PnpSolverName(f.rule.solver);
  j["success_rule"] = {{"min_inliers", f.rule.min_inliers}, {"min_inlier_ratio", Real(f.rule.min_inlier_ratio)}};
  j["walk_extent"] = Real(f.extent);
  j["alignment_rms"] = Real(f.alignment.rms);
  // The robust fit the scores use (DESIGN.md: report its inliers before scoring against it).
  Json alignment;
  alignment["cameras"] = f.alignment.cameras;
  alignment["inliers"] = f.alignment.inliers;
  alignment["inlier_bound"] = Real(f.alignment.inlier_bound);
  alignment["rms_inliers"] = Real(f.alignment.rms_inliers);
  alignment["outliers"] = f.alignment.outliers;
  j["alignment"] = alignment;
  j["map_node_median_rotation_error_deg"] = Real(Median(f.alignment.node_rotation_errors_deg));
  Json bounds;
  bounds["rotation_deg"] = Real(f.bounds.rotation_deg);
  bounds["translation"] = Real(f.bounds.translation);
  bounds["translation_frac_extent"] = Real(f.options.correct_translation_frac);
  bounds["loose_rotation_deg"] = Real(f.bounds.loose_rotation_deg);
  bounds["loose_translation_frac_extent"] = Real(kLooseTranslationFrac);
  j["correct_bounds"] = bounds;
  j["queries"] = k1.queries;
  j["rejected_queries"] =
      std::count_if(records.begin(), records.end(), [](const QueryRecord& q) { return !q.rejected.empty(); });
  AddSummary(k1, extract_ms, f.extent, &j);
  j["ms_per_query"] = Real(Median(total_k1_ms));
  // Pages the kernel had to map in during each extraction (features.cc: SIFT's scale space).
  j["extract_minor_page_faults"] = Stage(extract_faults);
  j["exhaustive"] = SummaryJson(Summarise(records, &QueryRecord::nodes), extract_ms, f.extent);
  j["exhaustive_global"] = SummaryJson(Summarise(records, &QueryRecord::global), extract_ms, f.extent);
  j["speedup_match_ransac_k1_vs_exhaustive"] = Real(Speedup(records, &QueryRecord::nodes));
  j["speedup_match_ransac_k1_vs_exhaustive_global"] = Real(Speedup(records, &QueryRecord::global));
  j["negatives"] = NegativesJson(records, Summarise(records, &QueryRecord::negative), f.bounds);
  j["colmap"] = ColmapJson(colmap, Median(total_k1_ms));
  j["per_query"] = PerQueryJson(records);
  return j;
}

}  // namespace

matcher::PoseEstimatorOptions VisualEvalOptions::PoseOptions() const {
  matcher::PoseEstimatorOptions o = pose;
  o.solver = matcher::PnpSolverFromName(solver).value_or(o.solver);
  return o;
}

bool VisualEvalOptions::Check(std::string* error) const {
  if (map.empty() && map_from_model.empty()) {
    *error = "--map (or --map-from-model) is required";
    return false;
  }
  if (!matcher::PnpSolverFromName(solver)) {
    *error = "--solver must be epnp, ap3p, p3p or usac, got \"" + solver + "\"";
    return false;
  }
  if (!colmap_workspace.empty() && reference.empty()) {
    *error = "--colmap-workspace needs --reference (to pick pairs and score)";
    return false;
  }
  return PoseOptions().Check(error) && features.Check(error);
}

namespace {

// The map, the queries and the reference.
void BindInputFlags(CLI::App& app, VisualEvalOptions& o) {
  CLI::Option* map = app.add_option("--map", o.map, "map file (emloc_map build)")->type_name("MAP");
  app.add_option("--queries", o.queries, "query images (.jpg/.jpeg/.png); map node images are skipped")
      ->required()
      ->check(CLI::ExistingDirectory)
      ->type_name("DIR");
  app.add_option("--reference", o.reference, "COLMAP sparse model folder, or a Middlebury *_par.txt")
      ->type_name("R");
  app.add_option("--json", o.json, "results (JSON)")->required()->type_name("OUT");
  app.add_option("--every", o.every, "every N-th query image")
      ->capture_default_str()
      ->check(tools::kPositive)
      ->type_name("N");
  app.add_option("--max-queries", o.max_queries, "at most N queries (after --every; 0: all)")
      ->check(tools::kNonNegative)
      ->type_name("N");
  app.add_flag("--leave-one-out", o.leave_one_out,
               "queries are the map's own images; each query's node and the points only it sees are "
               "removed from the map for that query");
  CLI::Option* model = app.add_option("--map-from-model", o.map_from_model,
                                      "instead of --map: a map from every N-th image (--map-every) of a COLMAP "
                                      "model with the descriptors of --map-database")
                           ->excludes(map)
                           ->type_name("MODEL");
  app.add_option("--map-database", o.map_database,
                 "the COLMAP database of --map-from-model (extracted with the model's SIFT settings)")
      ->type_name("DB");
  model->needs(app.get_option("--map-database"));
  app.add_option("--map-every", o.map_every, "with --map-from-model: every N-th model image is a node")
      ->capture_default_str()
      ->check(tools::kPositive)
      ->type_name("N");
}

// The matcher, the success rule and what counts as correct.
void BindMatcherFlags(CLI::App& app, VisualEvalOptions& o) {
  app.add_option("--exhaustive", o.exhaustive, "exhaustive baselines: both, nodes, global or none")
      ->capture_default_str()
      ->check(CLI::IsMember({"both", "nodes", "global", "none"}))
      ->type_name("M");
  app.add_option("--exhaustive-every", o.exhaustive_every, "the exhaustive baselines on every N-th query only")
      ->capture_default_str()
      ->check(tools::kPositive)
      ->type_name("N");
  app.add_option("--solver", o.solver, "PnP RANSAC solver: epnp, ap3p, p3p or usac")
      ->capture_default_str()
      ->type_name("S");
  app.add_option("--min-inliers", o.pose.min_inliers, "success threshold (the paper: 8)")
      ->capture_default_str()
      ->check(tools::kPositive)
      ->type_name("N");
  app.add_option("--min-inlier-ratio", o.pose.min_inlier_ratio, "success also needs inliers/correspondences >= X")
      ->capture_default_str()
      ->check(tools::kNonNegative)
      ->type_name("X");
  app.add_option("--max-features", o.features.max_num_features, "SIFT features per query")
      ->capture_default_str()
      ->check(tools::kPositive)
      ->type_name("N");
  app.add_option("--max-image-size", o.features.max_image_size, "queries scaled down to at most N pixels per side")
      ->capture_default_str()
      ->check(CLI::Range(1, 1 << 20))
      ->type_name("N");
  app.add_option("--contrast-threshold", o.features.contrast_threshold,
                 "OpenCV SIFT contrast threshold (0.04 = COLMAP's peak_threshold 0.00667; 0.012 = COLMAP's 0.002)")
      ->capture_default_str()
      ->check(tools::kNonNegative)
      ->type_name("X");
  app.add_option("--correct-rotation-deg", o.correct_rotation_deg, "correct: rotation error <= D")
      ->capture_default_str()
      ->check(tools::kNonNegative)
      ->type_name("D");
  app.add_option("--correct-translation-frac", o.correct_translation_frac,
                 "... and position error <= F x walk extent")
      ->capture_default_str()
      ->check(tools::kNonNegative)
      ->type_name("F");
}

// COLMAP's registration of the same queries.
void BindColmapFlags(CLI::App& app, VisualEvalOptions& o) {
  app.add_option("--colmap-workspace", o.colmap_workspace,
                 "the map's COLMAP workspace (database.db, sparse/0): run COLMAP's registration of the same "
                 "queries for comparison")
      ->type_name("WS");
  app.add_option("--colmap-neighbours", o.colmap_neighbours,
                 "map images matched per query by COLMAP (nearest by reference pose)")
      ->capture_default_str()
      ->check(tools::kPositive)
      ->type_name("N");
  app.add_option("--colmap-every", o.colmap_every, "COLMAP registers every N-th query only")
      ->capture_default_str()
      ->check(tools::kPositive)
      ->type_name("N");
  app.add_option("--colmap-out", o.colmap_out, "COLMAP comparison work folder (default OUT.colmap_ws)")
      ->type_name("DIR");
  app.add_option("--colmap", o.colmap, "colmap executable")->capture_default_str()->type_name("PATH");
}

}  // namespace

void BindVisualEvalOptions(CLI::App& app, VisualEvalOptions& o) {
  BindInputFlags(app, o);
  BindMatcherFlags(app, o);
  BindColmapFlags(app, o);
  app.footer(
      "Localises query images against an EM-LOC map with the pose matcher: k = 1 (the true nearest node "
      "by reference pose), exhaustive (every node, and one global index) and negatives (one node far away "
      "on the walk), with a sweep of acceptance rules over the negatives; optionally the same queries "
      "through COLMAP's image_registrator. Errors are in reference units after a 7-DoF alignment of the "
      "map's own nodes to the reference, and relative to the walk extent.");
}

int RunVisualEval(const VisualEvalOptions& options, std::ostream& out, std::ostream& err) {
  const LoadedMap loaded = LoadMap(options, err);
  const core::Map& map = loaded.map;
  std::unordered_map<std::string, const core::Node*> node_by_name;
  for (const core::Node& n : map.nodes) node_by_name[n.image_name] = &n;
  const ReferencePoses reference = LoadReference(options.reference);
  const double extent = WalkExtent(reference);
  Bounds bounds;
  bounds.rotation_deg = options.correct_rotation_deg;
  bounds.translation = options.correct_translation_frac * extent;
  bounds.loose_translation = kLooseTranslationFrac * extent;
  const std::vector<std::string> query_names = ListQueries(options, node_by_name);
  const MapAlignment alignment = AlignMap(map, reference);
  std::vector<const core::Node*> walk;
  for (const core::Node& n : map.nodes) {
    if (reference.count(n.image_name)) walk.push_back(&n);
  }
  std::sort(walk.begin(), walk.end(),
            [](const core::Node* a, const core::Node* b) { return a->image_name < b->image_name; });
  err << "visual: " << map.nodes.size() << " nodes, " << map.points.size() << " points, " << query_names.size()
      << " queries" << (options.leave_one_out ? " (leave-one-out)" : "") << ", reference "
      << (reference.empty() ? "none" : options.reference.string()) << "\n";

  matcher::NodeMatcher shared_matcher(map, {});
  const matcher::PoseEstimatorOptions rule = options.PoseOptions();
  matcher::PoseEstimatorOptions raw = rule;
  raw.min_inliers = 4;
  raw.min_inlier_ratio = 0.0;
  const QueryContext context{options, map, node_by_name, reference, alignment, walk, shared_matcher, rule, raw,
                             bounds};
  std::map<std::string, std::vector<std::string>> colmap_neighbours;
  const std::vector<QueryRecord> records = LocaliseQueries(context, query_names, &colmap_neighbours, err);

  ColmapComparison colmap;
  if (!options.colmap_workspace.empty()) {
    colmap = RunColmap(options, records, reference, colmap_neighbours, bounds, loaded.model, err);
    if (!colmap.error.empty()) err << "visual: colmap comparison: " << colmap.error << "\n";
  }
  const Json report = Report({options, loaded, alignment, extent, bounds, rule}, records, colmap);
  std::string error;
  if (!tools::WriteJsonFile(options.json, report, &error)) throw std::runtime_error(error);
  const Summary k1 = Summarise(records, &QueryRecord::k1);
  out << "visual: " << k1.queries << " queries, k=1 success " << Num(Ratio(k1.success, k1.queries)) << ", correct "
      << Num(Ratio(k1.correct, k1.queries)) << ", median errors " << Num(Median(k1.translation)) << " / "
      << Num(Median(k1.rotation)) << " deg; wrote " << options.json.string() << "\n";
  return 0;
}

}  // namespace emloc::eval
