#include "emloc/sidechannel/radio_graph.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace emloc::sidechannel {

bool RadioGraphOptions::Check(std::string* error) const {
  if (!(node_spacing_m > 0.0) || !std::isfinite(node_spacing_m)) {
    *error = "node_spacing_m must be positive and finite";
    return false;
  }
  if (wifi_half_window_ns < 0) {
    *error = "wifi_half_window_ns must be >= 0";
    return false;
  }
  std::string sub;
  if (!wifi.Check(&sub)) {
    *error = "wifi: " + sub;
    return false;
  }
  if (!magnetic.Check(&sub)) {
    *error = "magnetic: " + sub;
    return false;
  }
  return true;
}

namespace {

// The track as waypoints (the node placement below walks a waypoint polyline; it also checks
// that the stamps are sorted).
std::vector<core::Waypoint> TrackWaypoints(const PositionTrack& track, const std::string& name) {
  if (track.stamp_ns.size() != track.position_m.size()) {
    throw std::invalid_argument("BuildRadioGraph: track of " + name + " has " + std::to_string(track.stamp_ns.size()) +
                                " stamps for " + std::to_string(track.position_m.size()) + " positions");
  }
  std::vector<core::Waypoint> wp;
  for (size_t i = 0; i < track.stamp_ns.size(); ++i) {
    if (!track.position_m[i].allFinite()) {
      throw std::invalid_argument("BuildRadioGraph: track of " + name + ": non-finite position " + std::to_string(i));
    }
    wp.emplace_back(track.stamp_ns[i], track.position_m[i]);
  }
  return wp;
}

}  // namespace

RadioGraph BuildRadioGraph(const std::vector<core::SensorTrace>& traces,
                           const RadioGraphOptions& options,
                           const std::vector<PositionTrack>* tracks) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("RadioGraphOptions: " + error);
  if (tracks != nullptr && tracks->size() != traces.size()) {
    throw std::invalid_argument("BuildRadioGraph: " + std::to_string(tracks->size()) + " tracks for " +
                                std::to_string(traces.size()) + " traces");
  }
  RadioGraph graph;
  for (size_t t = 0; t < traces.size(); ++t) {
    const core::SensorTrace& trace = traces[t];
    graph.trace_names.push_back(trace.name);
    const bool surveyed = trace.waypoints.size() >= 2;
    std::vector<core::Waypoint> track_wp;
    if (!surveyed && tracks != nullptr) track_wp = TrackWaypoints((*tracks)[t], trace.name);
    const auto& wp = surveyed ? trace.waypoints : track_wp;
    if (wp.size() < 2) continue;
    for (size_t i = 1; i < wp.size(); ++i) {
      if (wp[i].stamp_ns < wp[i - 1].stamp_ns) {
        throw std::invalid_argument("BuildRadioGraph: " + std::string(surveyed ? "waypoints" : "track") + " of " +
                                    trace.name + " not sorted");
      }
    }
    const MagneticTrack track = MagneticTrackOverDistance(trace.magnetic, wp);
    double walked_at_wp = 0.0;  // cumulative distance at wp[k]
    double next_node_m = 0.0;
    bool first = true;
    for (size_t k = 0; k + 1 < wp.size(); ++k) {
      const Eigen::Vector2d delta = wp[k + 1].position_m - wp[k].position_m;
      const double len = delta.norm();
      // Nodes along this segment, by walked distance, timed by linear interpolation.
      while (len > 0.0 && next_node_m <= walked_at_wp + len + 1e-9) {
        const double f = std::clamp((next_node_m - walked_at_wp) / len, 0.0, 1.0);
        RadioNode node;
        node.node_id = static_cast<uint32_t>(graph.nodes.size());
        node.trace_index = static_cast<uint32_t>(t);
        node.stamp_ns = wp[k].stamp_ns +
                        static_cast<int64_t>(f * static_cast<double>(wp[k + 1].stamp_ns - wp[k].stamp_ns));
        node.position_m = wp[k].position_m + f * delta;
        node.surveyed = surveyed;
        node.walked_m = next_node_m;
        node.wifi = BuildWifiFingerprint(trace.wifi, node.stamp_ns - options.wifi_half_window_ns,
                                         node.stamp_ns + options.wifi_half_window_ns, options.wifi);
        node.magnetic = ExtractMagneticSegment(track, node.walked_m, options.magnetic);
        node.magnetic_reverse =
            ExtractMagneticSegment(track, node.walked_m + options.magnetic.length, options.magnetic);
        // Only a full-length look-ahead is the mirror image of a look-back segment.
        if (!node.magnetic_reverse.empty() && !track.axis.empty() &&
            track.axis.back() < node.walked_m + options.magnetic.length - options.magnetic.spacing) {
          node.magnetic_reverse.clear();
        }
        std::reverse(node.magnetic_reverse.begin(), node.magnetic_reverse.end());
        if (!first) {
          graph.edges.push_back({node.node_id - 1, node.node_id, options.node_spacing_m});
        }
        first = false;
        graph.nodes.push_back(std::move(node));
        next_node_m += options.node_spacing_m;
      }
      walked_at_wp += len;
    }
  }
  return graph;
}

core::Map ToCoreMap(const RadioGraph& graph, const RadioGraphOptions& options) {
  core::Map map;
  map.metadata.units = "m";
  map.metadata.scale_source = core::ScaleSource::kGroundTruth;
  map.metadata.frame_conventions =
      "world: ILC floor metres, x right, y up on the floor plan, z up; radio-only nodes";
  map.metadata.provenance.tool = "emloc_sidechannel";
  map.metadata.kind = core::MapKind::kRadio;
  map.metadata.fingerprint_settings = core::FingerprintSettings{
      options.wifi.max_staleness_ns,    options.wifi.min_variance_db2,          options.wifi.min_rssi_dbm,
      options.magnetic.length,          options.magnetic.spacing,               static_cast<uint32_t>(options.magnetic.min_samples),
      options.magnetic.subtract_mean};
  for (const std::string& name : graph.trace_names) {
    map.metadata.provenance.source_traces.push_back(name);
  }
  // Core nodes reference a camera; a radio-only map has none, so one nominal pinhole.
  map.cameras.push_back(core::Camera::Create(0, core::CameraModelId::kPinhole, 500.0, 640, 480));
  map.models.push_back({0, "radio"});
  for (size_t t = 0; t < graph.trace_names.size(); ++t) {
    core::Trace trace;
    trace.trace_id = static_cast<uint32_t>(t);
    trace.name = graph.trace_names[t];
    trace.has_wifi = true;
    trace.has_magnetic = true;
    trace.has_imu = true;
    map.traces.push_back(trace);
  }
  uint32_t frame = 0;
  for (size_t i = 0; i < graph.nodes.size(); ++i) {
    const RadioNode& n = graph.nodes[i];
    if (i > 0 && graph.nodes[i - 1].trace_index != n.trace_index) frame = 0;
    core::Node node;
    node.node_id = n.node_id;
    node.trace_id = n.trace_index;
    node.frame_index = frame++;
    node.timestamp = core::Timestamp(n.stamp_ns);
    node.camera_id = 0;
    node.world_from_camera = core::Rigid3d(Eigen::Quaterniond::Identity(),
                                           Eigen::Vector3d(n.position_m.x(), n.position_m.y(), 0.0));
    node.model_id = 0;
    map.nodes.push_back(node);
    core::Fingerprint fp;
    fp.owner = core::FingerprintOwner::kNode;
    fp.owner_id = n.node_id;
    for (const ApDistribution& ap : n.wifi.aps) {
      fp.wifi.push_back({ap.bssid, ap.mean_dbm, std::sqrt(ap.variance_db2), ap.count});
    }
    fp.magnetic.magnitudes_ut = n.magnetic;
    fp.magnetic.sample_spacing = n.magnetic.empty() ? 0.0 : options.magnetic.spacing;
    map.fingerprints.push_back(std::move(fp));
  }
  for (size_t e = 0; e < graph.edges.size(); ++e) {
    const RadioEdge& re = graph.edges[e];
    core::Edge edge;
    edge.edge_id = static_cast<uint32_t>(e);
    edge.from_node_id = re.from_node;
    edge.to_node_id = re.to_node;
    const Eigen::Vector2d d = graph.nodes[re.to_node].position_m - graph.nodes[re.from_node].position_m;
    edge.from_from_to = core::Rigid3d(Eigen::Quaterniond::Identity(), Eigen::Vector3d(d.x(), d.y(), 0.0));
    edge.kind = core::EdgeKind::kOdometry;
    map.edges.push_back(edge);
  }
  return map;
}

}  // namespace emloc::sidechannel
