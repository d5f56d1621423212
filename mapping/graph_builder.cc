#include "emloc/mapping/graph_builder.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <set>
#include <unordered_map>

namespace emloc::mapping {
namespace {

bool SetError(std::string* error, const std::string& message) {
  if (error) *error = message;
  return false;
}

// "a/b/c.jpg" -> ("a/b", "c.jpg"); "c.jpg" -> ("", "c.jpg").
std::pair<std::string, std::string> SplitName(const std::string& name) {
  const size_t slash = name.rfind('/');
  if (slash == std::string::npos) return {"", name};
  return {name.substr(0, slash), name.substr(slash + 1)};
}

std::optional<core::Camera> ConvertCamera(const ColmapCamera& c, uint32_t camera_id,
                                          const std::string& where, std::string* error) {
  const std::optional<core::CameraModelId> model = core::CameraModelFromId(c.model_id);
  if (!model) {
    SetError(error, where + ": camera " + std::to_string(c.camera_id) + " uses COLMAP model " +
                        ColmapCameraModelName(c.model_id) +
                        ", which the map does not support (use SIMPLE_PINHOLE, PINHOLE, "
                        "SIMPLE_RADIAL, RADIAL or OPENCV)");
    return std::nullopt;
  }
  core::Camera camera;
  camera.camera_id = camera_id;
  camera.model = *model;
  camera.width = c.width;
  camera.height = c.height;
  camera.params = c.params;
  std::string reason;
  if (!camera.Check(&reason)) {
    SetError(error, where + ": camera " + std::to_string(c.camera_id) + ": " + reason);
    return std::nullopt;
  }
  return camera;
}

struct NodeRef {
  size_t model_index;
  uint32_t image_id;
  uint32_t trace_id;
  uint32_t frame_index;
  std::string leaf;
};

}  // namespace

std::optional<ScaleSpec> ParseScaleSpec(const std::string& text, std::string* error) {
  ScaleSpec spec;
  if (text == "none") return spec;
  if (text == "pdr") {
    SetError(error, "--scale pdr needs trace files with step lengths (not supported yet); use "
                    "none or known:IMG_A,IMG_B,METRES");
    return std::nullopt;
  }
  const std::string prefix = "known:";
  if (text.compare(0, prefix.size(), prefix) != 0) {
    SetError(error, "--scale must be none or known:IMG_A,IMG_B,METRES, got \"" + text + "\"");
    return std::nullopt;
  }
  const std::string rest = text.substr(prefix.size());
  const size_t c1 = rest.find(',');
  const size_t c2 = c1 == std::string::npos ? std::string::npos : rest.find(',', c1 + 1);
  if (c2 == std::string::npos || rest.find(',', c2 + 1) != std::string::npos) {
    SetError(error, "--scale known: needs IMG_A,IMG_B,METRES, got \"" + text + "\"");
    return std::nullopt;
  }
  spec.image_a = rest.substr(0, c1);
  spec.image_b = rest.substr(c1 + 1, c2 - c1 - 1);
  const std::string metres = rest.substr(c2 + 1);
  char* end = nullptr;
  spec.metres = std::strtod(metres.c_str(), &end);
  if (metres.empty() || end != metres.c_str() + metres.size() || !std::isfinite(spec.metres) ||
      !(spec.metres > 0.0)) {
    SetError(error, "--scale known: METRES must be a positive number, got \"" + metres + "\"");
    return std::nullopt;
  }
  if (spec.image_a.empty() || spec.image_b.empty() || spec.image_a == spec.image_b) {
    SetError(error, "--scale known: needs two different image names");
    return std::nullopt;
  }
  spec.source = core::ScaleSource::kKnownDistance;
  return spec;
}

bool GraphBuilderOptions::Check(std::string* error) const {
  if (!(rotation_sigma_rad > 0.0) || !std::isfinite(rotation_sigma_rad)) {
    return SetError(error, "rotation_sigma_rad must be positive");
  }
  if (!(translation_sigma_fraction > 0.0) || !std::isfinite(translation_sigma_fraction)) {
    return SetError(error, "translation_sigma_fraction must be positive");
  }
  const bool fitted = scale.source == core::ScaleSource::kOdometry || scale.source == core::ScaleSource::kPdr;
  if (scale.source != core::ScaleSource::kNone && scale.source != core::ScaleSource::kKnownDistance && !fitted) {
    return SetError(error, "scale source " + core::ScaleSourceName(scale.source) +
                               " is not supported by the graph builder");
  }
  if (fitted && (!(scale.fitted_metres_per_unit > 0.0) || !std::isfinite(scale.fitted_metres_per_unit) ||
                 !(scale.fitted_sigma >= 0.0) || !std::isfinite(scale.fitted_sigma))) {
    return SetError(error, "a fitted scale needs metres per unit > 0 and a sigma >= 0");
  }
  if (scale.source == core::ScaleSource::kKnownDistance && !(scale.metres > 0.0)) {
    return SetError(error, "known-distance scale needs metres > 0");
  }
  return true;
}

std::optional<core::Map> BuildGraph(const GraphBuildInput& input, const GraphBuilderOptions& options,
                                    std::string* error, GraphBuildStats* stats) {
  GraphBuildStats local;
  if (!options.Check(error)) return std::nullopt;
  if (input.models.empty()) {
    SetError(error, "no COLMAP model to build a graph from");
    return std::nullopt;
  }
  if (!input.descriptors.empty() && input.descriptors.size() != input.models.size()) {
    SetError(error, "descriptor sources (" + std::to_string(input.descriptors.size()) +
                        ") do not match the models (" + std::to_string(input.models.size()) + ")");
    return std::nullopt;
  }

  // Traces: given, or one per distinct folder of the registered images.
  std::vector<TraceInput> traces = input.traces;
  if (traces.empty()) {
    std::set<std::string> folders;
    for (const ColmapModel& m : input.models) {
      for (const auto& [id, image] : m.images) folders.insert(SplitName(image.name).first);
    }
    for (const std::string& f : folders) traces.push_back({f, "", {}});
  }
  std::unordered_map<std::string, uint32_t> trace_of_folder;
  for (size_t t = 0; t < traces.size(); ++t) {
    if (traces[t].name.empty()) {
      traces[t].name = traces[t].folder.empty() ? "trace" + std::to_string(t) : traces[t].folder;
    }
    if (!trace_of_folder.emplace(traces[t].folder, static_cast<uint32_t>(t)).second) {
      SetError(error, "two traces share the folder \"" + traces[t].folder + "\"");
      return std::nullopt;
    }
  }
  // Frame indices per trace: the sorted file listing, or the sorted registered names.
  std::vector<std::unordered_map<std::string, uint32_t>> frame_index(traces.size());
  for (size_t t = 0; t < traces.size(); ++t) {
    std::vector<std::string> names = traces[t].frame_names;
    if (names.empty()) {
      for (const ColmapModel& m : input.models) {
        for (const auto& [id, image] : m.images) {
          const auto [folder, leaf] = SplitName(image.name);
          if (folder == traces[t].folder) names.push_back(leaf);
        }
      }
    }
    std::sort(names.begin(), names.end());
    for (size_t i = 0; i < names.size(); ++i) {
      frame_index[t].emplace(names[i], static_cast<uint32_t>(i));
    }
  }

  // Scale from a known distance between two camera centres of one sub-model.
  double scale = 1.0;
  if (options.scale.source == core::ScaleSource::kKnownDistance) {
    auto find = [&](const std::string& wanted, size_t* model_index,
                    Eigen::Vector3d* centre) -> bool {
      int hits = 0;
      for (size_t k = 0; k < input.models.size(); ++k) {
        for (const auto& [id, image] : input.models[k].images) {
          if (image.name == wanted || SplitName(image.name).second == wanted) {
            ++hits;
            *model_index = k;
            *centre = image.world_from_camera.translation;
          }
        }
      }
      if (hits == 0) {
        return SetError(error, "--scale: image \"" + wanted + "\" is not registered in any model");
      }
      if (hits > 1) {
        return SetError(error, "--scale: image name \"" + wanted +
                                   "\" is ambiguous; give it with its folder (trace/name)");
      }
      return true;
    };
    size_t ka = 0, kb = 0;
    Eigen::Vector3d ca, cb;
    if (!find(options.scale.image_a, &ka, &ca) || !find(options.scale.image_b, &kb, &cb)) {
      return std::nullopt;
    }
    if (ka != kb) {
      SetError(error, "--scale: images \"" + options.scale.image_a + "\" and \"" +
                          options.scale.image_b + "\" are in different sub-models (" +
                          input.models[ka].name + ", " + input.models[kb].name +
                          "): their distance is undefined");
      return std::nullopt;
    }
    const double d = (ca - cb).norm();
    if (!(d > 1e-12)) {
      SetError(error, "--scale: the camera centres of the two images coincide");
      return std::nullopt;
    }
    scale = options.scale.metres / d;
    if (input.models.size() > 1) {
      local.warnings.push_back(
          "--scale applies to sub-model " + input.models[ka].name +
          " only in truth; the other sub-models are scaled by the same factor but their scale is "
          "unrelated until they are merged");
    }
  } else if (options.scale.source == core::ScaleSource::kOdometry || options.scale.source == core::ScaleSource::kPdr) {
    scale = options.scale.fitted_metres_per_unit;
    if (input.models.size() > 1) {
      local.warnings.push_back("the session's scale was fitted on one sub-model's frames; the other "
                               "sub-models are scaled by the same factor but their scale is unrelated");
    }
  } else {
    local.warnings.push_back(
        "no metric scale (--scale none): map units are \"unknown\" (arbitrary SfM units)");
  }

  core::Map map;
  map.metadata.units = options.scale.source == core::ScaleSource::kNone ? "unknown" : "m";
  map.metadata.scale_source = options.scale.source;
  map.metadata.scale_factor = scale;
  map.metadata.scale_sigma = options.scale.source == core::ScaleSource::kOdometry ||
                                     options.scale.source == core::ScaleSource::kPdr
                                 ? options.scale.fitted_sigma
                                 : 0.0;
  map.metadata.frame_conventions =
      "world: one COLMAP sub-model frame per model id (arbitrary orientation, not gravity "
      "aligned); camera: COLMAP (x right, y down, z forward)";
  map.metadata.provenance.tool = "emloc_map";
  // The visibility used is part of how the map was made: say it where a reader looks.
  map.metadata.provenance.tool_version =
      "0.1.0 (graph: COLMAP SfM; visibility: SfM observations, no dense ray-casting)";
  map.metadata.provenance.command = options.command;
  map.metadata.provenance.created = core::Timestamp::FromNanoseconds(
      std::chrono::duration_cast<std::chrono::nanoseconds>(
          std::chrono::system_clock::now().time_since_epoch())
          .count());
  map.metadata.provenance.source_traces = options.source_traces;
  for (size_t t = 0; t < traces.size(); ++t) {
    core::Trace trace;
    trace.trace_id = static_cast<uint32_t>(t);
    trace.name = traces[t].name;
    trace.has_images = true;
    map.traces.push_back(trace);
  }

  // Nodes, in (trace, frame) order, so node ids follow the walks.
  std::vector<NodeRef> refs;
  for (size_t k = 0; k < input.models.size(); ++k) {
    for (const auto& [id, image] : input.models[k].images) {
      const auto [folder, leaf] = SplitName(image.name);
      const auto t = trace_of_folder.find(folder);
      if (t == trace_of_folder.end()) {
        SetError(error, input.models[k].name + ": image " + image.name +
                            " is not in any input folder");
        return std::nullopt;
      }
      const auto f = frame_index[t->second].find(leaf);
      if (f == frame_index[t->second].end()) {
        SetError(error, input.models[k].name + ": image " + image.name +
                            " is not in the file listing of trace " + traces[t->second].name);
        return std::nullopt;
      }
      refs.push_back({k, id, t->second, f->second, leaf});
    }
  }
  std::sort(refs.begin(), refs.end(), [](const NodeRef& a, const NodeRef& b) {
    return std::tie(a.trace_id, a.frame_index) < std::tie(b.trace_id, b.frame_index);
  });

  // Cameras: sub-models refine intrinsics separately, so each (model, COLMAP camera) is its own.
  std::map<std::pair<size_t, uint32_t>, uint32_t> camera_ids;
  // Points: ids are per sub-model in COLMAP; renumber densely in (model, point3D id) order.
  std::vector<std::unordered_map<uint64_t, uint32_t>> point_ids(input.models.size());
  for (size_t k = 0; k < input.models.size(); ++k) {
    const ColmapModel& m = input.models[k];
    core::Model model;
    model.model_id = static_cast<uint32_t>(k);
    model.name = m.name;
    map.models.push_back(model);
    for (const auto& [id, c] : m.cameras) {
      const uint32_t new_id = static_cast<uint32_t>(map.cameras.size());
      auto camera = ConvertCamera(c, new_id, m.name, error);
      if (!camera) return std::nullopt;
      camera_ids[{k, id}] = new_id;
      map.cameras.push_back(std::move(*camera));
    }
    const auto* descriptors = input.descriptors.empty() || !input.descriptors[k]
                                  ? nullptr
                                  : &*input.descriptors[k];
    for (const auto& [id, p] : m.points3d) {
      if (map.points.size() >= core::kInvalidId) {
        SetError(error, "more than 2^32 - 1 points");
        return std::nullopt;
      }
      core::Point point;
      point.point_id = static_cast<uint32_t>(map.points.size());
      point.point_in_world = scale * p.xyz;
      point.track_length = static_cast<uint32_t>(std::min<size_t>(p.track.size(), UINT32_MAX));
      point.rgb = core::Rgb{p.rgb[0], p.rgb[1], p.rgb[2]};
      bool has_descriptor = false;
      if (descriptors) {
        const auto d = descriptors->find(id);
        if (d != descriptors->end()) {
          point.descriptor = d->second;
          has_descriptor = true;
        }
      }
      if (!has_descriptor) ++local.points_without_descriptor;
      point_ids[k].emplace(id, point.point_id);
      map.points.push_back(point);
    }
  }
  if (local.points_without_descriptor > 0) {
    local.warnings.push_back(std::to_string(local.points_without_descriptor) +
                             " points have no descriptor (all zeros): no database was given");
  }

  for (const NodeRef& r : refs) {
    const ColmapImage& image = input.models[r.model_index].images.at(r.image_id);
    core::Node node;
    node.node_id = static_cast<uint32_t>(map.nodes.size());
    node.trace_id = r.trace_id;
    node.frame_index = r.frame_index;
    node.image_name = r.leaf;
    node.camera_id = camera_ids.at({r.model_index, image.camera_id});
    node.world_from_camera = image.world_from_camera;
    node.world_from_camera.translation *= scale;
    node.model_id = static_cast<uint32_t>(r.model_index);
    // Visibility from SfM observations (RayCastVisibility adds the unoccluded points).
    for (const ColmapPoint2D& p : image.points2d) {
      if (p.point3d_id != kColmapInvalidPoint3dId) {
        node.visible_point_ids.push_back(point_ids[r.model_index].at(p.point3d_id));
      }
    }
    std::sort(node.visible_point_ids.begin(), node.visible_point_ids.end());
    node.visible_point_ids.erase(
        std::unique(node.visible_point_ids.begin(), node.visible_point_ids.end()),
        node.visible_point_ids.end());
    map.nodes.push_back(std::move(node));
  }

  // Median baseline of consecutive same-model frames per model: the floor of the translation
  // standard deviation, so near-duplicate frames do not get near-infinite information.
  std::vector<std::vector<double>> baselines(input.models.size());
  for (size_t i = 1; i < map.nodes.size(); ++i) {
    const core::Node& a = map.nodes[i - 1];
    const core::Node& b = map.nodes[i];
    if (a.trace_id == b.trace_id && a.model_id == b.model_id) {
      baselines[a.model_id].push_back(
          (a.world_from_camera.translation - b.world_from_camera.translation).norm());
    }
  }
  std::vector<double> median_baseline(input.models.size(), 1.0);
  for (size_t k = 0; k < baselines.size(); ++k) {
    auto& v = baselines[k];
    if (v.empty()) continue;
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    if (v[v.size() / 2] > 0.0) median_baseline[k] = v[v.size() / 2];
  }

  // Odometry edges. Information heuristic: the relative pose of two frames is constrained by the
  // points both observe; treating each shared point as an independent measurement with rotation
  // sigma rotation_sigma_rad and translation sigma translation_sigma_fraction * max(baseline,
  // median baseline), n shared points (at least 1) give information n / sigma^2 per axis. A
  // pose-graph optimiser may reweight; the ordering (more shared points = stiffer) is what
  // matters.
  for (size_t i = 1; i < map.nodes.size(); ++i) {
    const core::Node& a = map.nodes[i - 1];
    const core::Node& b = map.nodes[i];
    if (a.trace_id != b.trace_id || a.model_id != b.model_id) continue;
    core::Edge edge;
    edge.edge_id = static_cast<uint32_t>(map.edges.size());
    edge.from_node_id = a.node_id;
    edge.to_node_id = b.node_id;
    edge.kind = core::EdgeKind::kOdometry;
    edge.from_from_to = a.world_from_camera.Inverse() * b.world_from_camera;
    edge.from_from_to.rotation.normalize();
    std::vector<uint32_t> shared;
    std::set_intersection(a.visible_point_ids.begin(), a.visible_point_ids.end(),
                          b.visible_point_ids.begin(), b.visible_point_ids.end(),
                          std::back_inserter(shared));
    const double n = static_cast<double>(std::max<size_t>(shared.size(), 1));
    const double sigma_r = options.rotation_sigma_rad;
    const double sigma_t = options.translation_sigma_fraction *
                           std::max(edge.from_from_to.translation.norm(), median_baseline[a.model_id]);
    edge.information = core::Matrix6d::Zero();
    for (int d = 0; d < 3; ++d) {
      edge.information(d, d) = n / (sigma_r * sigma_r);
      edge.information(3 + d, 3 + d) = n / (sigma_t * sigma_t);
    }
    map.edges.push_back(edge);
  }

  std::string reason;
  if (!map.Validate(&reason)) {
    SetError(error, "the built map is invalid: " + reason);
    return std::nullopt;
  }
  const core::MapSummary summary = core::Summarize(map);
  local.models = map.models.size();
  local.nodes = map.nodes.size();
  local.points = map.points.size();
  local.edges = map.edges.size();
  local.mean_visible_points_per_node = summary.mean_visible_points_per_node;
  local.scale_factor = scale;
  if (stats) *stats = std::move(local);
  return map;
}

}  // namespace emloc::mapping
