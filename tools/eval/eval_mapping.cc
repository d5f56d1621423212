// emloc_eval mapping: see eval_mapping.h.

#include "tools/eval/eval_mapping.h"

#include <CLI/CLI.hpp>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "components/core/map_io.h"
#include "components/core/statistics.h"
#include "mapping/mapping_pipeline.h"
#include "mapping/model_merger.h"
#include "mapping/reference_poses.h"
#include "tools/common/json.h"

namespace emloc::eval {
namespace {

namespace fs = std::filesystem;
using tools::Json;
using tools::Real;

struct GtView {
  Eigen::Matrix3d camera_from_world = Eigen::Matrix3d::Identity();
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
};

// name -> view (mapping/reference_poses.h reads and validates the file).
std::map<std::string, GtView> ReadGroundTruth(const fs::path& path) {
  std::string error;
  const auto poses = mapping::ReadMiddleburyPar(path, &error);
  if (!poses) throw std::runtime_error(error);
  std::map<std::string, GtView> views;
  for (const auto& [name, world_from_camera] : *poses) {
    GtView view;
    view.camera_from_world = world_from_camera.rotation.toRotationMatrix().transpose();
    view.centre = world_from_camera.translation;
    views[name] = view;
  }
  return views;
}

double Quantity(std::vector<double> v, bool max) {
  if (v.empty()) return std::nan("");
  if (max) return *std::max_element(v.begin(), v.end());
  return core::Median(v);
}

// The map to evaluate: options.map, or one built from the images (its path, and the
// visibility summary of the build when dense stereo ran).
fs::path BuildOrFindMap(const MappingEvalOptions& options, std::string* built_summary, std::ostream& out) {
  if (!options.map.empty()) return options.map;
  const fs::path workspace =
      options.workspace.empty() ? fs::absolute(options.json).parent_path() / "mapping_ws" : options.workspace;
  const fs::path map_path = workspace / "map.emloc";
  mapping::MappingPipelineOptions pipeline;
  pipeline.image_dirs = {options.images};
  pipeline.workspace = workspace;
  pipeline.output = map_path;
  pipeline.colmap.max_num_features = options.max_features;
  pipeline.dense = options.dense;
  pipeline.graph.command = "emloc_eval mapping --images " + options.images.string();
  out << "building " << map_path.string() << " from " << options.images.string() << "\n" << std::flush;
  const mapping::MappingPipelineResult result = mapping::RunMappingPipeline(pipeline, out);
  if (!result.ok) throw std::runtime_error("build: " + result.error);
  if (result.dense_done) *built_summary = mapping::VisibilitySummary(result.visibility);
  return map_path;
}

// Registered views (nodes whose image is a view; the first node of a name wins) and their errors
// after the similarity alignment.
struct Registration {
  std::vector<std::string> names;
  std::vector<double> centre_errors, rotation_errors_deg;
  double extent = 0.0;  // ground-truth units
  double scale = 0.0;   // of gt_from_map
  size_t inliers = 0;   // views the robust alignment kept
  std::vector<std::string> outliers;
};

// A view is an inlier of the alignment within this share of the ground truth's extent (twice the
// 1 % correctness bound).
constexpr double kInlierFraction = 0.02;

Registration Register(const core::Map& map, const fs::path& map_path, const std::set<std::string>& views,
                      const std::map<std::string, GtView>& gt) {
  Registration r;
  std::vector<Eigen::Vector3d> map_centres, gt_centres;
  std::vector<Eigen::Matrix3d> map_rotations;
  std::set<std::string> seen;
  for (const core::Node& node : map.nodes) {
    if (!views.count(node.image_name) || !seen.insert(node.image_name).second) continue;
    r.names.push_back(node.image_name);
    map_centres.push_back(node.world_from_camera.translation);
    map_rotations.push_back(node.world_from_camera.rotation.toRotationMatrix().transpose());
    gt_centres.push_back(gt.at(node.image_name).centre);
  }
  if (r.names.size() < 3) {
    throw std::runtime_error(map_path.string() + ": only " + std::to_string(r.names.size()) +
                             " node(s) match a view; a similarity needs 3");
  }
  for (const std::string& a : views) {
    for (const std::string& b : views) r.extent = std::max(r.extent, (gt.at(a).centre - gt.at(b).centre).norm());
  }
  // Robust (DESIGN.md: one misregistered camera must not move the frame): RANSAC over 3-view
  // samples, inliers within kInlierFraction of the ground truth's extent, then Umeyama on the
  // inliers (the plain least-squares fit when every view is one). Every view is scored.
  const std::vector<double> radius(r.names.size(), kInlierFraction * r.extent);
  const std::optional<mapping::SimilarityFit> fit =
      mapping::FitSimilarityRansac(map_centres, gt_centres, radius, /*iterations=*/500, /*seed=*/1);
  if (!fit) throw std::runtime_error(map_path.string() + ": no similarity aligns 3 or more views to the ground truth");
  r.inliers = fit->num_inliers;
  for (size_t i = 0; i < r.names.size(); ++i) {
    if (!fit->inliers[i]) r.outliers.push_back(r.names[i]);
  }
  const core::Sim3d& gt_from_map = fit->target_from_source;
  r.scale = gt_from_map.scale;
  const Eigen::Matrix3d rotation = gt_from_map.rotation.toRotationMatrix();
  for (size_t i = 0; i < r.names.size(); ++i) {
    const Eigen::Vector3d aligned = gt_from_map * map_centres[i];
    const Eigen::Matrix3d estimate = map_rotations[i] * rotation.transpose();
    const Eigen::Matrix3d difference = gt.at(r.names[i]).camera_from_world * estimate.transpose();
    r.centre_errors.push_back((aligned - gt_centres[i]).norm() / r.extent);
    r.rotation_errors_deg.push_back(std::acos(std::clamp((difference.trace() - 1.0) / 2.0, -1.0, 1.0)) * 180.0 /
                                    M_PI);
  }
  return r;
}

Json Report(const Registration& r, size_t views, const core::Map& map, const fs::path& map_path) {
  Json per_view = Json::array();
  for (size_t i = 0; i < r.names.size(); ++i) {
    Json v;
    v["name"] = r.names[i];
    v["center_error_rel"] = Real(r.centre_errors[i]);
    v["rotation_error_deg"] = Real(r.rotation_errors_deg[i]);
    per_view.push_back(v);
  }
  Json j;
  j["views"] = views;
  j["registered"] = r.names.size();
  j["median_center_error_rel"] = Real(Quantity(r.centre_errors, false));
  j["max_center_error_rel"] = Real(Quantity(r.centre_errors, true));
  j["median_rotation_error_deg"] = Real(Quantity(r.rotation_errors_deg, false));
  j["max_rotation_error_deg"] = Real(Quantity(r.rotation_errors_deg, true));
  j["gt_extent"] = Real(r.extent);
  j["similarity_scale"] = Real(r.scale);
  Json alignment;
  alignment["method"] = "RANSAC on camera centres, Umeyama refit on the inliers";
  alignment["inlier_bound_rel"] = Real(kInlierFraction);
  alignment["inliers"] = r.inliers;
  alignment["outliers"] = r.outliers;
  j["alignment"] = alignment;
  j["map"] = map_path.string();
  j["models"] = map.models.size();
  j["points"] = map.points.size();
  j["mean_visible_points_per_node"] = Real(core::Summarize(map).mean_visible_points_per_node);
  j["made_by"] = map.metadata.provenance.tool_version;
  j["per_view"] = per_view;
  return j;
}

}  // namespace

bool MappingEvalOptions::Check(std::string* error) const {
  if (max_features < 1) {
    *error = "--max-features must be >= 1, got " + std::to_string(max_features);
    return false;
  }
  return true;
}

void BindMappingEvalOptions(CLI::App& app, MappingEvalOptions& o) {
  app.add_option("--images", o.images, "the views (images listed in PAR_FILE; others are ignored)")
      ->required()
      ->type_name("DIR");
  app.add_option("--gt-middlebury", o.gt_middlebury, "Middlebury *_par.txt: name k11..k33 r11..r33 t1 t2 t3 (K [R|t])")
      ->required()
      ->type_name("PAR_FILE");
  app.add_option("--json", o.json,
                 "results: views, registered, median_center_error_rel, median_rotation_error_deg, max errors, "
                 "extent, map statistics")
      ->required()
      ->type_name("OUT");
  app.add_option("--map", o.map, "evaluate this map instead of building one")->type_name("MAP");
  app.add_option("--workspace", o.workspace, "build workspace (default: OUT's folder/mapping_ws); map WS/map.emloc")
      ->type_name("WS");
  app.add_option("--max-features", o.max_features, "SIFT features per image when building")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000000))
      ->type_name("N");
  app.add_flag("--no-dense{false}", o.dense, "build without dense stereo and ray-casting");
  app.footer(
      "Compares the camera centres and rotations of an image-only map with Middlebury ground truth after a "
      "7-DoF similarity alignment of the centres (RANSAC, inliers within 2 % of the extent, Umeyama refit; the report lists the inliers and outliers). Without --map the map is built first "
      "(emloc_map build's pipeline).");
}

int RunMappingEval(const MappingEvalOptions& options, std::ostream& out, std::ostream& /*err*/) {
  const std::map<std::string, GtView> gt = ReadGroundTruth(options.gt_middlebury);
  std::string error;
  const std::vector<std::string> files = mapping::ListImageFiles(options.images, &error);
  if (!error.empty()) throw std::runtime_error(error);
  std::set<std::string> views;
  for (const std::string& f : files) {
    if (gt.count(f)) views.insert(f);
  }
  if (views.size() < 3) {
    throw std::runtime_error(options.images.string() + ": " + std::to_string(views.size()) + " image(s) listed in " +
                             options.gt_middlebury.string() + "; need at least 3");
  }
  std::string built_summary;
  const fs::path map_path = BuildOrFindMap(options, &built_summary, out);
  const std::optional<core::Map> map = core::ReadMap(map_path, &error);
  if (!map) throw std::runtime_error(error);
  const Registration r = Register(*map, map_path, views, gt);
  if (!tools::WriteJsonFile(options.json, Report(r, views.size(), *map, map_path), &error)) {
    throw std::runtime_error(error);
  }
  out << "mapping: " << r.names.size() << "/" << views.size() << " views registered, median centre "
      << "error " << Quantity(r.centre_errors, false) << " of the extent (" << r.extent << "), median rotation error "
      << Quantity(r.rotation_errors_deg, false) << " deg\n";
  if (!built_summary.empty()) out << "mapping: " << built_summary << "\n";
  out << "wrote " << options.json.string() << "\n";
  return 0;
}

}  // namespace emloc::eval
