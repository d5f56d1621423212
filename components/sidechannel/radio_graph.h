#pragma once

// The radio-only graph (issue 4): for devices without a camera, a map made of the mapping
// walks' side channels alone. Nodes every ~1 m of walked distance along each mapping trace, at
// positions from the trace's ground-truth waypoints (as a surveyor's walk provides them), edges
// between consecutive nodes of a trace, and per node a WiFi fingerprint (the scans within a
// window around the node's time) and a magnetic segment (the |B| sequence of the last N metres
// walked up to the node). Positions in floor metres, times in ns.
//
// A trace without ground truth (fewer than two waypoints) can instead be given its own dead-
// reckoning track (PDR or odometry positions over time): its nodes are then placed along that
// track, in the track's own frame, and flagged unsurveyed; PlaceUnsurveyedTraces
// (colocation.h) moves them into the floor frame through co-location links to surveyed traces.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "emloc/core/map.h"
#include "emloc/core/sensor_trace.h"
#include "emloc/sidechannel/magnetic.h"
#include "emloc/sidechannel/wifi.h"

namespace emloc::sidechannel {

struct RadioGraphOptions {
  double node_spacing_m = 1.0;  // walked distance between consecutive nodes
  // Scans with stamp within +-wifi_half_window_ns of the node's time form its fingerprint.
  // ILC phones scan every ~2 s, so +-2 s holds one or two scans.
  int64_t wifi_half_window_ns = 2'000'000'000;
  WifiFingerprintOptions wifi;       // fingerprint construction
  MagneticSegmentOptions magnetic;   // over walked distance (metres)
  bool Check(std::string* error) const;
};

// A dead-reckoning track of one trace: positions (metres, the track's own frame, map-aligned
// heading) at increasing stamps.
struct PositionTrack {
  std::vector<int64_t> stamp_ns;
  std::vector<Eigen::Vector2d> position_m;
};

struct RadioNode {
  uint32_t node_id = 0;      // index in RadioGraph::nodes
  uint32_t trace_index = 0;  // index in RadioGraph::trace_names
  int64_t stamp_ns = 0;      // when the walker passed the node
  Eigen::Vector2d position_m = Eigen::Vector2d::Zero();
  // false: placed along the trace's dead-reckoning track (its own frame) for want of ground truth.
  bool surveyed = true;
  double walked_m = 0.0;     // distance walked along the trace to this node
  WifiFingerprint wifi;      // may be empty (no scan in the window)
  std::vector<float> magnetic;  // may be empty (too close to the walk's start, no samples)
  // The next N metres walked after the node, reversed: what a walker coming the other way sees
  // up to the node (the map is built offline, so the walk's future is known). May be empty.
  std::vector<float> magnetic_reverse;
};

struct RadioEdge {
  uint32_t from_node = 0;
  uint32_t to_node = 0;
  double length_m = 0.0;  // walked distance between the two nodes
};

struct RadioGraph {
  std::vector<std::string> trace_names;
  std::vector<RadioNode> nodes;
  std::vector<RadioEdge> edges;
};

// Traces without at least two waypoints spanning some distance add no node (they have no
// ground truth to place nodes by) unless `tracks` (one per trace, may be empty) holds a track
// for them with at least two samples: then their nodes follow that track, unsurveyed. They
// always get a trace name. Throws std::invalid_argument for unsorted waypoints or a track with
// unsorted stamps, mismatched sizes or non-finite positions, or `tracks` of the wrong size.
RadioGraph BuildRadioGraph(const std::vector<core::SensorTrace>& traces,
                           const RadioGraphOptions& options,
                           const std::vector<PositionTrack>* tracks = nullptr);

// The graph as a core::Map of kind kRadio (units "m", scale from ground truth, the options' WiFi
// and magnetic settings as its fingerprint settings): a node per RadioNode (identity
// rotation, position (x, y, 0), no image; one placeholder camera since core nodes name one), an
// odometry edge per RadioEdge with the relative translation, and a node fingerprint holding
// the WiFi distributions and the magnetic sequence.
core::Map ToCoreMap(const RadioGraph& graph, const RadioGraphOptions& options);

}  // namespace emloc::sidechannel
