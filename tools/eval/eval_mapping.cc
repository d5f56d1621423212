// emloc_eval mapping: SfM accuracy of image-only map building against Middlebury ground truth
// (issue 3).
//
//   emloc_eval mapping --images DIR --gt-middlebury PAR_FILE --json OUT [--map MAP]
//                      [--workspace WS] [--max-features N] [--no-dense]
//
// Without --map it builds the map from DIR with `emloc_map build`'s pipeline (COLMAP, graph,
// dense stereo, ray-casting) in WS (default OUT's folder / mapping_ws). The views are DIR's images
// that the PAR file lists; a node is matched to its view by image name. The map's camera centres
// are aligned to the ground-truth centres with a 7-DoF similarity (Umeyama 1991, least squares on
// all registered views), then per view:
//   centre error   |s R c_map + t - c_gt| / extent, extent = the largest distance between two
//                  ground-truth centres of the views;
//   rotation error the angle of R_gt_cam_from_world * (R_map_cam_from_world * R^T)^T, degrees.
// Middlebury's projection is K [R | t] (world -> camera): c_gt = -R^T t.

#include <Eigen/Geometry>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "components/core/map_io.h"
#include "tools/eval/eval_cli.h"
#include "mapping/reference_poses.h"
#include "tools/eval/eval_util.h"
#include "mapping/mapping_pipeline.h"

namespace emloc::eval {
namespace {

namespace fs = std::filesystem;

constexpr const char* kUsage =
    "usage: emloc_eval mapping --images DIR --gt-middlebury PAR_FILE --json OUT [--map MAP]\n"
    "                          [--workspace WS] [--max-features N] [--no-dense]\n"
    "  Compares the camera centres and rotations of an image-only map with Middlebury ground\n"
    "  truth after a 7-DoF similarity alignment (Umeyama) of the centres.\n"
    "  --images DIR          the views (images listed in PAR_FILE; others are ignored)\n"
    "  --gt-middlebury FILE  Middlebury *_par.txt: name k11..k33 r11..r33 t1 t2 t3 (K [R|t])\n"
    "  --json OUT            results: views, registered, median_center_error_rel,\n"
    "                        median_rotation_error_deg, max errors, extent, map statistics\n"
    "  --map MAP             evaluate this map instead of building one\n"
    "  --workspace WS        build workspace (default: OUT's folder/mapping_ws); map WS/map.emloc\n"
    "  --max-features N      SIFT features per image when building (default 8192)\n"
    "  --no-dense            build without dense stereo and ray-casting\n";

int Usage(std::ostream& err, const std::string& what) { return UsageError(err, "mapping", what); }

int Fail(std::ostream& err, const std::string& what) {
  err << "emloc_eval: error: mapping: " << what << "\n";
  return 1;
}

struct GtView {
  Eigen::Matrix3d camera_from_world = Eigen::Matrix3d::Identity();
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
};

// name -> view (mapping/reference_poses.h reads and validates the file).
bool ReadGroundTruth(const fs::path& path, std::map<std::string, GtView>* views, std::string* error) {
  const auto poses = mapping::ReadMiddleburyPar(path, error);
  if (!poses) return false;
  for (const auto& [name, world_from_camera] : *poses) {
    GtView view;
    view.camera_from_world = world_from_camera.rotation.toRotationMatrix().transpose();
    view.centre = world_from_camera.translation;
    (*views)[name] = view;
  }
  return true;
}

double Quantity(std::vector<double> v, bool max) {
  if (v.empty()) return std::nan("");
  if (max) return *std::max_element(v.begin(), v.end());
  return Median(v);
}

}  // namespace

int RunMappingEval(const EvalArgs& args, std::ostream& out, std::ostream& err) {
  fs::path images, par, json_path, map_path, workspace;
  bool dense = true;
  int max_features = 8192;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    std::string v;
    auto value = [&](const char* what) {
      if (!NextValue(args, &i, &v)) throw std::invalid_argument(a + " needs " + what);
      return v;
    };
    try {
      if (a == "-h" || a == "--help") {
        out << kUsage;
        return 0;
      } else if (a == "--images") {
        images = value("a folder");
      } else if (a == "--gt-middlebury") {
        par = value("a file");
      } else if (a == "--json") {
        json_path = value("a file");
      } else if (a == "--map") {
        map_path = value("a file");
      } else if (a == "--workspace") {
        workspace = value("a folder");
      } else if (a == "--max-features") {
        const std::string n = value("a number");
        char* end = nullptr;
        const long parsed = std::strtol(n.c_str(), &end, 10);
        if (end == n.c_str() || *end != '\0' || parsed < 1 || parsed > 1000000) {
          return Usage(err, "--max-features needs a positive integer, got '" + n + "'");
        }
        max_features = static_cast<int>(parsed);
      } else if (a == "--no-dense") {
        dense = false;
      } else {
        return Usage(err, "unknown option '" + a + "'");
      }
    } catch (const std::invalid_argument& e) {
      return Usage(err, e.what());
    }
  }
  if (images.empty()) return Usage(err, "--images is required");
  if (par.empty()) return Usage(err, "--gt-middlebury is required");
  if (json_path.empty()) return Usage(err, "--json is required");

  std::string error;
  std::map<std::string, GtView> gt;
  if (!ReadGroundTruth(par, &gt, &error)) return Fail(err, error);
  const std::vector<std::string> files = mapping::ListImageFiles(images, &error);
  if (!error.empty()) return Fail(err, error);
  std::set<std::string> views;
  for (const std::string& f : files) {
    if (gt.count(f)) views.insert(f);
  }
  if (views.size() < 3) {
    return Fail(err, images.string() + ": " + std::to_string(views.size()) +
                         " image(s) listed in " + par.string() + "; need at least 3");
  }

  // The map: given, or built.
  std::string built_summary;
  if (map_path.empty()) {
    if (workspace.empty()) workspace = fs::absolute(json_path).parent_path() / "mapping_ws";
    map_path = workspace / "map.emloc";
    mapping::MappingPipelineOptions options;
    options.image_dirs = {images};
    options.workspace = workspace;
    options.output = map_path;
    options.colmap.max_num_features = max_features;
    options.dense = dense;
    options.graph.command = "emloc_eval mapping --images " + images.string();
    out << "building " << map_path.string() << " from " << images.string() << "\n" << std::flush;
    const mapping::MappingPipelineResult result = mapping::RunMappingPipeline(options, out);
    if (!result.ok) return Fail(err, "build: " + result.error);
    if (result.dense_done) built_summary = mapping::VisibilitySummary(result.visibility);
  }
  const std::optional<core::Map> map = core::ReadMap(map_path, &error);
  if (!map) return Fail(err, error);

  // Registered views: nodes whose image is a view (first node of a name wins).
  std::vector<std::string> names;
  std::vector<Eigen::Vector3d> map_centres, gt_centres;
  std::vector<Eigen::Matrix3d> map_rotations;
  std::set<std::string> seen;
  for (const core::Node& node : map->nodes) {
    if (!views.count(node.image_name) || !seen.insert(node.image_name).second) continue;
    names.push_back(node.image_name);
    map_centres.push_back(node.world_from_camera.translation);
    map_rotations.push_back(node.world_from_camera.rotation.toRotationMatrix().transpose());
    gt_centres.push_back(gt.at(node.image_name).centre);
  }
  if (names.size() < 3) {
    return Fail(err, map_path.string() + ": only " + std::to_string(names.size()) +
                         " node(s) match a view; a similarity needs 3");
  }
  double extent = 0.0;
  for (const std::string& a : views) {
    for (const std::string& b : views) extent = std::max(extent, (gt.at(a).centre - gt.at(b).centre).norm());
  }
  Eigen::Matrix3Xd src(3, names.size()), dst(3, names.size());
  for (size_t i = 0; i < names.size(); ++i) {
    src.col(static_cast<Eigen::Index>(i)) = map_centres[i];
    dst.col(static_cast<Eigen::Index>(i)) = gt_centres[i];
  }
  const Eigen::Matrix4d gt_from_map = Eigen::umeyama(src, dst, true);
  const Eigen::Matrix3d sr = gt_from_map.topLeftCorner<3, 3>();
  const double scale = std::cbrt(sr.determinant());
  const Eigen::Matrix3d rotation = sr / scale;
  std::vector<double> centre_errors, rotation_errors;
  std::ostringstream per_view;
  for (size_t i = 0; i < names.size(); ++i) {
    const Eigen::Vector3d aligned = sr * map_centres[i] + gt_from_map.topRightCorner<3, 1>();
    const double centre_error = (aligned - gt_centres[i]).norm() / extent;
    const Eigen::Matrix3d estimate = map_rotations[i] * rotation.transpose();
    const Eigen::Matrix3d difference = gt.at(names[i]).camera_from_world * estimate.transpose();
    const double angle =
        std::acos(std::clamp((difference.trace() - 1.0) / 2.0, -1.0, 1.0)) * 180.0 / M_PI;
    centre_errors.push_back(centre_error);
    rotation_errors.push_back(angle);
    per_view << (i ? "," : "") << "{\"name\":" << JsonString(names[i])
             << ",\"center_error_rel\":" << JsonNumber(centre_error)
             << ",\"rotation_error_deg\":" << JsonNumber(angle) << "}";
  }
  const core::MapSummary summary = core::Summarize(*map);
  std::ostringstream json;
  json << "{\"views\":" << views.size() << ",\"registered\":" << names.size()
       << ",\"median_center_error_rel\":" << JsonNumber(Quantity(centre_errors, false))
       << ",\"max_center_error_rel\":" << JsonNumber(Quantity(centre_errors, true))
       << ",\"median_rotation_error_deg\":" << JsonNumber(Quantity(rotation_errors, false))
       << ",\"max_rotation_error_deg\":" << JsonNumber(Quantity(rotation_errors, true))
       << ",\"gt_extent\":" << JsonNumber(extent) << ",\"similarity_scale\":" << JsonNumber(scale)
       << ",\"map\":" << JsonString(map_path.string()) << ",\"models\":" << map->models.size()
       << ",\"points\":" << map->points.size()
       << ",\"mean_visible_points_per_node\":" << JsonNumber(summary.mean_visible_points_per_node)
       << ",\"made_by\":" << JsonString(map->metadata.provenance.tool_version)
       << ",\"per_view\":[" << per_view.str() << "]}\n";
  if (!WriteFileAtomically(json_path, json.str(), &error)) return Fail(err, error);
  out << "mapping: " << names.size() << "/" << views.size() << " views registered, median centre "
      << "error " << Quantity(centre_errors, false) << " of the extent (" << extent
      << "), median rotation error " << Quantity(rotation_errors, false) << " deg\n";
  if (!built_summary.empty()) out << "mapping: " << built_summary << "\n";
  out << "wrote " << json_path.string() << "\n";
  return 0;
}

}  // namespace emloc::eval
