#include "tools/eval/eval_reference.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <vector>

#include "emloc/core/format.h"
#include "emloc/core/geometry.h"
#include "emloc/core/map_io.h"
#include "emloc/core/statistics.h"
#include "emloc/mapping/reference_poses.h"
#include "tools/common/cli.h"
#include "tools/common/json.h"

namespace emloc::eval {

using tools::Json;
using tools::Real;

bool ReferenceEvalOptions::Check(std::string* error) const {
  if (map.empty() || reference.empty()) {
    *error = "--map and --reference are required";
    return false;
  }
  if (!(bound > 0.0) || !(bound < 1.0)) {
    *error = "--bound must be in (0, 1)";
    return false;
  }
  return true;
}

void BindReferenceEvalOptions(CLI::App& app, ReferenceEvalOptions& o) {
  app.add_option("--map", o.map, "the map")->required()->type_name("MAP");
  app.add_option("--reference", o.reference, "a COLMAP sparse model folder of the same images, or a Middlebury *_par.txt")
      ->required()
      ->type_name("PATH");
  app.add_option("--json", o.json, "write the report here too")->type_name("FILE");
  app.add_option("--bound", o.bound, "count the cameras farther off than this fraction of the extent")
      ->capture_default_str();
  app.footer(
      "Aligns the map's cameras to the reference's by image name with the robust alignment every evaluation "
      "uses (RANSAC over 3-camera samples, inliers within 2 % of the extent and 5 degrees, refit on the "
      "inliers), then reports each camera's centre error, outliers included, as a fraction of the extent (the "
      "largest side of the reference centres' bounding box).");
}

namespace {

// ", outliers: a, b, c" (at most 8 names, then how many more); empty without outliers.
std::string OutlierList(const Json& outliers) {
  if (outliers.empty()) return "";
  std::string text = ", outliers: ";
  for (size_t i = 0; i < outliers.size() && i < 8; ++i) text += (i ? ", " : "") + outliers[i].get<std::string>();
  if (outliers.size() > 8) text += ", ... (" + std::to_string(outliers.size()) + " in all)";
  return text;
}

}  // namespace

int RunReferenceEval(const ReferenceEvalOptions& options, std::ostream& out, std::ostream& err) {
  std::string error;
  const std::optional<core::Map> map = core::ReadMap(options.map, &error);
  if (!map) throw std::runtime_error(error);
  const auto reference = mapping::ReadReferencePoses(options.reference, &error);
  if (!reference) throw std::runtime_error(error);
  std::vector<core::Rigid3d> source, target;
  std::vector<std::string> names;
  for (const core::Node& n : map->nodes) {
    const auto it = reference->find(std::filesystem::path(n.image_name).filename().string());
    if (it == reference->end()) continue;
    source.push_back(n.world_from_camera);
    target.push_back(it->second);
    names.push_back(n.image_name);
  }
  if (source.size() < 3) {
    throw std::runtime_error(std::to_string(source.size()) + " of the map's " + std::to_string(map->nodes.size()) +
                             " cameras are in the reference (by image name): at least 3 needed");
  }
  const auto fit = core::AlignCameraPosesRobust(source, target);
  if (!fit) throw std::runtime_error("no robust alignment of the " + std::to_string(source.size()) + " shared cameras");
  Eigen::Vector3d lo = target.front().translation, hi = lo;
  for (const core::Rigid3d& t : target) {
    lo = lo.cwiseMin(t.translation);
    hi = hi.cwiseMax(t.translation);
  }
  const double extent = (hi - lo).maxCoeff();
  std::vector<double> errors;
  size_t worst = 0, over = 0;
  Json per_camera = Json::array();
  for (size_t i = 0; i < source.size(); ++i) {
    const double e = (fit->target_from_source * source[i].translation - target[i].translation).norm() / extent;
    errors.push_back(e);
    if (e > errors[worst]) worst = i;
    over += e > options.bound;
    per_camera.push_back({{"image", names[i]}, {"error_rel", Real(e)}, {"inlier", static_cast<bool>(fit->inliers[i])}});
  }
  Json outliers = Json::array();
  for (size_t i = 0; i < names.size(); ++i) {
    if (!fit->inliers[i]) outliers.push_back(names[i]);
  }
  Json report;
  report["map"] = options.map.string();
  report["reference"] = options.reference.string();
  report["map_nodes"] = map->nodes.size();
  report["reference_cameras"] = reference->size();
  report["shared_cameras"] = source.size();
  Json a;
  a["method"] = "core::AlignCameraPosesRobust (RANSAC, inliers within 2 % of the extent and 5 deg, refit)";
  a["inliers"] = fit->num_inliers;
  a["inlier_bound"] = Real(fit->inlier_bound);
  a["rms_inliers"] = Real(fit->rms_inlier_error);
  a["outliers"] = outliers;
  a["scale"] = Real(fit->target_from_source.scale);
  report["alignment"] = a;
  report["extent"] = Real(extent);
  report["median_error_rel"] = Real(core::Median(errors));
  report["max_error_rel"] = Real(errors[worst]);
  report["worst_camera"] = names[worst];
  report["bound_rel"] = Real(options.bound);
  report["cameras_over_bound"] = over;
  report["per_camera"] = per_camera;

  out << "map " << options.map.string() << " vs reference " << options.reference.string() << ": " << source.size()
      << " shared cameras of " << map->nodes.size() << " nodes\n"
      << "  robust alignment: " << fit->num_inliers << "/" << source.size() << " inliers within "
      << core::Num(fit->inlier_bound) << " (2 % of the extent " << core::Num(extent) << "), rms "
      << core::Num(fit->rms_inlier_error) << OutlierList(outliers) << "\n"
      << "  centre error / extent, every shared camera: median " << core::Num(100.0 * core::Median(errors))
      << " %, max " << core::Num(100.0 * errors[worst]) << " % (" << names[worst] << "); " << over << " over "
      << core::Num(100.0 * options.bound) << " %\n";
  if (!options.json.empty()) {
    if (!tools::WriteJsonFile(options.json, report, &error)) throw std::runtime_error(error);
    err << "reference: wrote " << options.json.string() << "\n";
  }
  return 0;
}

}  // namespace emloc::eval
