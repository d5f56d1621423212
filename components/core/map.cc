#include "emloc/core/map.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <unordered_set>

namespace emloc::core {
namespace {

bool Fail(std::string* error, const std::string& message) {
  if (error != nullptr) *error = message;
  return false;
}

std::string NodeName(const Node& node) { return "node " + std::to_string(node.node_id); }
std::string EdgeName(const Edge& edge) { return "edge " + std::to_string(edge.edge_id); }
std::string FingerprintName(const Fingerprint& f) {
  return std::string("fingerprint of ") + (f.owner == FingerprintOwner::kNode ? "node " : "edge ") +
         std::to_string(f.owner_id);
}

template <typename T, typename IdFn>
void BuildIndex(const std::vector<T>& items, IdFn id, std::unordered_map<uint32_t, size_t>* out) {
  out->reserve(items.size());
  for (size_t i = 0; i < items.size(); ++i) out->emplace(id(items[i]), i);
}

template <typename T, typename IdFn>
bool CheckUniqueIds(const std::vector<T>& items, IdFn id, const char* what, std::string* error) {
  std::unordered_set<uint32_t> seen;
  seen.reserve(items.size());
  for (const T& item : items) {
    const uint32_t value = id(item);
    if (value == kInvalidId) {
      return Fail(error, std::string(what) + " id " + std::to_string(value) + " is reserved");
    }
    if (!seen.insert(value).second) {
      return Fail(error, std::string("duplicate ") + what + " id " + std::to_string(value));
    }
  }
  return true;
}

}  // namespace

std::string ScaleSourceName(ScaleSource source) {
  switch (source) {
    case ScaleSource::kNone:
      return "none";
    case ScaleSource::kKnownDistance:
      return "known_distance";
    case ScaleSource::kPdr:
      return "pdr";
    case ScaleSource::kGroundTruth:
      return "ground_truth";
    case ScaleSource::kOdometry:
      return "odometry";
  }
  return "invalid(" + std::to_string(static_cast<int>(source)) + ")";
}

std::optional<ScaleSource> ScaleSourceFromName(const std::string& name) {
  for (ScaleSource s : {ScaleSource::kNone, ScaleSource::kKnownDistance, ScaleSource::kPdr,
                        ScaleSource::kGroundTruth, ScaleSource::kOdometry}) {
    if (ScaleSourceName(s) == name) return s;
  }
  return std::nullopt;
}

std::string FingerprintSourceName(FingerprintSource source) {
  switch (source) {
    case FingerprintSource::kUnknown:
      return "unknown";
    case FingerprintSource::kSimulated:
      return "simulated";
    case FingerprintSource::kMeasured:
      return "measured";
  }
  return "invalid(" + std::to_string(static_cast<int>(source)) + ")";
}

std::string EdgeKindName(EdgeKind kind) {
  switch (kind) {
    case EdgeKind::kOdometry:
      return "odometry";
    case EdgeKind::kCoLocation:
      return "co_location";
    case EdgeKind::kLoop:
      return "loop";
  }
  return "invalid(" + std::to_string(static_cast<int>(kind)) + ")";
}

std::optional<uint64_t> MacFromString(const std::string& text) {
  if (text.size() != 17) return std::nullopt;
  uint64_t mac = 0;
  for (size_t i = 0; i < 17; ++i) {
    const char c = text[i];
    if (i % 3 == 2) {
      if (c != ':' && c != '-') return std::nullopt;
      continue;
    }
    int digit;
    if (c >= '0' && c <= '9') {
      digit = c - '0';
    } else if (c >= 'a' && c <= 'f') {
      digit = c - 'a' + 10;
    } else if (c >= 'A' && c <= 'F') {
      digit = c - 'A' + 10;
    } else {
      return std::nullopt;
    }
    mac = (mac << 4) | static_cast<uint64_t>(digit);
  }
  return mac;
}

std::string MacToString(uint64_t mac) {
  char buffer[18];
  std::snprintf(
      buffer, sizeof(buffer), "%02x:%02x:%02x:%02x:%02x:%02x",
      static_cast<unsigned>((mac >> 40) & 0xFF), static_cast<unsigned>((mac >> 32) & 0xFF),
      static_cast<unsigned>((mac >> 24) & 0xFF), static_cast<unsigned>((mac >> 16) & 0xFF),
      static_cast<unsigned>((mac >> 8) & 0xFF), static_cast<unsigned>(mac & 0xFF));
  return buffer;
}

MapLookup::MapLookup(const Map& map) {
  BuildIndex(
      map.cameras, [](const Camera& c) { return c.camera_id; }, &cameras);
  BuildIndex(
      map.traces, [](const Trace& t) { return t.trace_id; }, &traces);
  BuildIndex(
      map.models, [](const Model& m) { return m.model_id; }, &models);
  BuildIndex(
      map.nodes, [](const Node& n) { return n.node_id; }, &nodes);
  BuildIndex(
      map.points, [](const Point& p) { return p.point_id; }, &points);
  BuildIndex(
      map.edges, [](const Edge& e) { return e.edge_id; }, &edges);
}

bool ValidateMetadata(const MapMetadata& metadata, std::string* error) {
  if (metadata.format_version < kMinMapFormatVersion ||
      metadata.format_version > kMapFormatVersion) {
    return Fail(error, "metadata: format version " + std::to_string(metadata.format_version) +
                           " (expected " + std::to_string(kMinMapFormatVersion) + " to " +
                           std::to_string(kMapFormatVersion) + ")");
  }
  for (size_t i = 0; i < metadata.provenance.dropped_cameras.size(); ++i) {
    if (metadata.provenance.dropped_cameras[i].image_name.empty()) {
      return Fail(error, "metadata: dropped camera " + std::to_string(i) + " has no image name");
    }
  }
  if (metadata.units != "m" && metadata.units != "unknown") {
    return Fail(error,
                "metadata: units must be \"m\" or \"unknown\", got \"" + metadata.units + "\"");
  }
  const int source = static_cast<int>(metadata.scale_source);
  if (source < 0 || source > static_cast<int>(ScaleSource::kOdometry)) {
    return Fail(error, "metadata: invalid scale source " + std::to_string(source));
  }
  if (!std::isfinite(metadata.scale_factor) || !(metadata.scale_factor > 0.0)) {
    return Fail(error, "metadata: scale factor must be finite and positive");
  }
  if (!std::isfinite(metadata.scale_sigma) || metadata.scale_sigma < 0.0) {
    return Fail(error, "metadata: scale sigma must be finite and >= 0");
  }
  if (metadata.units == "m" && metadata.scale_source == ScaleSource::kNone) {
    return Fail(error, "metadata: units \"m\" need a scale source other than none");
  }
  if (metadata.kind != MapKind::kCamera && metadata.kind != MapKind::kRadio) {
    return Fail(error, "metadata: invalid map kind " + std::to_string(static_cast<int>(metadata.kind)));
  }
  if (metadata.kind == MapKind::kRadio && metadata.units != "m") {
    return Fail(error, "metadata: a radio map is in metres (units \"m\")");
  }
  if (const auto& f = metadata.fingerprint_settings) {
    if (!(f->wifi_max_staleness_ns >= 0) || !(f->wifi_min_variance_db2 > 0.0) || !std::isfinite(f->wifi_min_variance_db2) ||
        !std::isfinite(f->wifi_min_rssi_dbm) || !(f->magnetic_length > 0.0) || !std::isfinite(f->magnetic_length) ||
        !(f->magnetic_spacing > 0.0) || !std::isfinite(f->magnetic_spacing)) {
      return Fail(error, "metadata: fingerprint settings must be finite, with positive variance floor, length and spacing");
    }
  }
  return true;
}

std::string MapKindName(MapKind kind) {
  switch (kind) {
    case MapKind::kCamera:
      return "camera";
    case MapKind::kRadio:
      return "radio";
  }
  return "unknown";
}

bool ValidateNodeLocal(const Node& node, std::string* error) {
  if (node.node_id == kInvalidId) return Fail(error, "node id is reserved (0xFFFFFFFF)");
  if (!node.world_from_camera.AllFinite()) {
    return Fail(error, NodeName(node) + ": world_from_camera is not finite");
  }
  if (!IsUnitQuaternion(node.world_from_camera.rotation)) {
    return Fail(error, NodeName(node) +
                           ": world_from_camera rotation is not a unit quaternion "
                           "(norm " +
                           std::to_string(node.world_from_camera.rotation.norm()) + ")");
  }
  std::vector<uint32_t> sorted = node.visible_point_ids;
  std::sort(sorted.begin(), sorted.end());
  if (std::adjacent_find(sorted.begin(), sorted.end()) != sorted.end()) {
    return Fail(error, NodeName(node) + ": duplicate visible point id");
  }
  return true;
}

bool ValidatePointLocal(const Point& point, std::string* error) {
  if (point.point_id == kInvalidId) return Fail(error, "point id is reserved (0xFFFFFFFF)");
  if (!point.point_in_world.allFinite()) {
    return Fail(error, "point " + std::to_string(point.point_id) + ": position is not finite");
  }
  return true;
}

bool ValidateEdgeLocal(const Edge& edge, std::string* error) {
  if (edge.edge_id == kInvalidId) return Fail(error, "edge id is reserved (0xFFFFFFFF)");
  if (!edge.from_from_to.IsValid()) {
    return Fail(error, EdgeName(edge) + ": from_from_to is not a finite rigid transform");
  }
  if (!edge.information.allFinite()) {
    return Fail(error, EdgeName(edge) + ": information matrix is not finite");
  }
  const double asymmetry = (edge.information - edge.information.transpose()).cwiseAbs().maxCoeff();
  if (asymmetry > 1e-9 * std::max(1.0, edge.information.cwiseAbs().maxCoeff())) {
    return Fail(error, EdgeName(edge) + ": information matrix is not symmetric");
  }
  if ((edge.information.diagonal().array() < 0.0).any()) {
    return Fail(error, EdgeName(edge) + ": information matrix has a negative diagonal entry");
  }
  const int kind = static_cast<int>(edge.kind);
  if (kind < 0 || kind > static_cast<int>(EdgeKind::kLoop)) {
    return Fail(error, EdgeName(edge) + ": invalid kind " + std::to_string(kind));
  }
  return true;
}

bool ValidateFingerprintLocal(const Fingerprint& f, std::string* error) {
  const int owner = static_cast<int>(f.owner);
  if (owner < 0 || owner > static_cast<int>(FingerprintOwner::kEdge)) {
    return Fail(error, "fingerprint: invalid owner kind " + std::to_string(owner));
  }
  const int source = static_cast<int>(f.source);
  if (source < 0 || source > static_cast<int>(FingerprintSource::kMeasured)) {
    return Fail(error, FingerprintName(f) + ": invalid source " + std::to_string(source));
  }
  std::unordered_set<uint64_t> macs;
  for (const WifiMeasurement& w : f.wifi) {
    if (!std::isfinite(w.mean_rssi_dbm) || !std::isfinite(w.std_rssi_dbm) || w.std_rssi_dbm < 0) {
      return Fail(error, FingerprintName(f) + ": WiFi " + MacToString(w.mac) +
                             " has a non-finite RSSI or negative std");
    }
    if (w.mac > 0xFFFFFFFFFFFFull) {
      return Fail(error, FingerprintName(f) + ": WiFi MAC exceeds 48 bits");
    }
    if (!macs.insert(w.mac).second) {
      return Fail(error, FingerprintName(f) + ": duplicate WiFi MAC " + MacToString(w.mac));
    }
  }
  for (float m : f.magnetic.magnitudes_ut) {
    if (!std::isfinite(m)) return Fail(error, FingerprintName(f) + ": magnetic value not finite");
  }
  if (!std::isfinite(f.magnetic.sample_spacing) || f.magnetic.sample_spacing < 0.0) {
    return Fail(error, FingerprintName(f) + ": magnetic sample spacing not finite or negative");
  }
  for (size_t i = 0; i < f.bow.size(); ++i) {
    if (!std::isfinite(f.bow[i].weight)) {
      return Fail(error, FingerprintName(f) + ": BoW weight not finite");
    }
    if (i > 0 && f.bow[i].word_id <= f.bow[i - 1].word_id) {
      return Fail(error, FingerprintName(f) + ": BoW word ids not strictly increasing");
    }
  }
  return true;
}

bool ValidateNodeReferences(const Node& node, const MapLookup& lookup, std::string* error) {
  if (lookup.traces.count(node.trace_id) == 0) {
    return Fail(error,
                NodeName(node) + ": trace " + std::to_string(node.trace_id) + " does not exist");
  }
  if (lookup.cameras.count(node.camera_id) == 0) {
    return Fail(error,
                NodeName(node) + ": camera " + std::to_string(node.camera_id) + " does not exist");
  }
  if (lookup.models.count(node.model_id) == 0) {
    return Fail(error,
                NodeName(node) + ": model " + std::to_string(node.model_id) + " does not exist");
  }
  for (uint32_t id : node.visible_point_ids) {
    if (lookup.points.count(id) == 0) {
      return Fail(error,
                  NodeName(node) + ": visible point " + std::to_string(id) + " does not exist");
    }
  }
  return true;
}

bool ValidateEdgeReferences(const Edge& edge, const MapLookup& lookup, std::string* error) {
  for (uint32_t id : {edge.from_node_id, edge.to_node_id}) {
    if (lookup.nodes.count(id) == 0) {
      return Fail(error, EdgeName(edge) + ": node " + std::to_string(id) + " does not exist");
    }
  }
  if (edge.from_node_id == edge.to_node_id) {
    return Fail(error, EdgeName(edge) + ": connects node " + std::to_string(edge.from_node_id) +
                           " to itself");
  }
  return true;
}

bool ValidateFingerprintReferences(const Fingerprint& f, const MapLookup& lookup,
                                   std::string* error) {
  const auto& ids = f.owner == FingerprintOwner::kNode ? lookup.nodes : lookup.edges;
  if (ids.count(f.owner_id) == 0) {
    return Fail(error, FingerprintName(f) + ": owner does not exist");
  }
  return true;
}

bool Map::Validate(std::string* error) const { return Validate(MapLookup(*this), error); }

bool Map::Validate(const MapLookup& lookup, std::string* error) const {
  if (!ValidateMetadata(metadata, error)) return false;
  // A table smaller than its vector means a repeated id; only then search for it, for the message.
  auto unique = [&](const auto& items, const std::unordered_map<uint32_t, size_t>& table, auto id,
                    const char* what) {
    if (table.size() == items.size() && table.count(kInvalidId) == 0) return true;
    if (!CheckUniqueIds(items, id, what, error)) return false;
    return Fail(error, std::string("map lookup is stale (") + what + " ids changed)");
  };
  if (!unique(
          cameras, lookup.cameras, [](const Camera& c) { return c.camera_id; }, "camera") ||
      !unique(
          traces, lookup.traces, [](const Trace& t) { return t.trace_id; }, "trace") ||
      !unique(
          models, lookup.models, [](const Model& m) { return m.model_id; }, "model") ||
      !unique(
          nodes, lookup.nodes, [](const Node& n) { return n.node_id; }, "node") ||
      !unique(
          points, lookup.points, [](const Point& p) { return p.point_id; }, "point") ||
      !unique(
          edges, lookup.edges, [](const Edge& e) { return e.edge_id; }, "edge")) {
    return false;
  }
  for (const Camera& camera : cameras) {
    if (!camera.Check(error)) return false;
  }
  for (const Point& point : points) {
    if (!ValidatePointLocal(point, error)) return false;
  }
  for (const Node& node : nodes) {
    if (!ValidateNodeLocal(node, error) || !ValidateNodeReferences(node, lookup, error)) {
      return false;
    }
  }
  for (const Edge& edge : edges) {
    if (!ValidateEdgeLocal(edge, error) || !ValidateEdgeReferences(edge, lookup, error)) {
      return false;
    }
  }
  std::unordered_set<uint64_t> owners;
  for (const Fingerprint& f : fingerprints) {
    if (!ValidateFingerprintLocal(f, error) || !ValidateFingerprintReferences(f, lookup, error)) {
      return false;
    }
    const uint64_t key = (static_cast<uint64_t>(f.owner) << 32) | f.owner_id;
    if (!owners.insert(key).second) {
      return Fail(error, FingerprintName(f) + ": more than one fingerprint for the same owner");
    }
  }
  return true;
}

const Node* Map::FindNode(uint32_t node_id) const {
  for (const Node& node : nodes) {
    if (node.node_id == node_id) return &node;
  }
  return nullptr;
}

const Point* Map::FindPoint(uint32_t point_id) const {
  for (const Point& point : points) {
    if (point.point_id == point_id) return &point;
  }
  return nullptr;
}

size_t RemoveNodes(Map* map, const std::unordered_set<uint32_t>& node_ids) {
  const size_t before = map->nodes.size();
  map->nodes.erase(std::remove_if(map->nodes.begin(), map->nodes.end(),
                                  [&](const Node& n) { return node_ids.count(n.node_id) > 0; }),
                   map->nodes.end());
  std::unordered_set<uint32_t> edges;
  for (const Edge& e : map->edges) {
    if (node_ids.count(e.from_node_id) > 0 || node_ids.count(e.to_node_id) > 0) edges.insert(e.edge_id);
  }
  map->edges.erase(std::remove_if(map->edges.begin(), map->edges.end(),
                                  [&](const Edge& e) { return edges.count(e.edge_id) > 0; }),
                   map->edges.end());
  map->fingerprints.erase(
      std::remove_if(map->fingerprints.begin(), map->fingerprints.end(),
                     [&](const Fingerprint& f) {
                       return f.owner == FingerprintOwner::kNode ? node_ids.count(f.owner_id) > 0
                                                                 : edges.count(f.owner_id) > 0;
                     }),
      map->fingerprints.end());
  return before - map->nodes.size();
}

std::array<uint64_t, 3> CountFingerprintSources(const std::vector<Fingerprint>& fingerprints) {
  std::array<uint64_t, 3> counts{};
  for (const Fingerprint& f : fingerprints) {
    const int source = static_cast<int>(f.source);
    if (source >= 0 && source < 3) ++counts[static_cast<size_t>(source)];
  }
  return counts;
}

MapSummary Summarize(const Map& map) {
  MapSummary summary;
  summary.format_version = map.metadata.format_version;
  summary.kind = map.metadata.kind;
  summary.units = map.metadata.units;
  summary.scale_source = map.metadata.scale_source;
  summary.scale_factor = map.metadata.scale_factor;
  summary.scale_sigma = map.metadata.scale_sigma;
  summary.num_cameras = map.cameras.size();
  summary.num_nodes = map.nodes.size();
  summary.num_points = map.points.size();
  summary.num_edges = map.edges.size();
  summary.num_fingerprints = map.fingerprints.size();
  summary.fingerprints_by_source = CountFingerprintSources(map.fingerprints);
  summary.num_traces = map.traces.size();
  summary.num_models = map.models.size();
  uint64_t visible = 0;
  for (const Node& node : map.nodes) visible += node.visible_point_ids.size();
  summary.mean_visible_points_per_node =
      map.nodes.empty() ? 0.0 : static_cast<double>(visible) / map.nodes.size();
  return summary;
}

}  // namespace emloc::core
