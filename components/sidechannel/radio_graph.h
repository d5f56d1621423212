#pragma once

// The radio-only graph (issue 4): for devices without a camera, a map made of the mapping
// walks' side channels alone. Nodes every ~1 m of walked distance along each mapping trace, at
// positions from the trace's ground-truth waypoints (as a surveyor's walk provides them), edges
// between consecutive nodes of a trace, and per node a WiFi fingerprint (the scans within a
// window around the node's time) and a magnetic segment (the |B| sequence of the last N metres
// walked up to the node). Positions in floor metres, times in ns.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "components/core/map.h"
#include "components/sensing/sensor_trace.h"
#include "components/sidechannel/magnetic.h"
#include "components/sidechannel/wifi.h"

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

struct RadioNode {
  uint32_t node_id = 0;      // index in RadioGraph::nodes
  uint32_t trace_index = 0;  // index in RadioGraph::trace_names
  int64_t stamp_ns = 0;      // when the walker passed the node
  Eigen::Vector2d position_m = Eigen::Vector2d::Zero();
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
// ground truth to place nodes by); they still get a trace name.
RadioGraph BuildRadioGraph(const std::vector<sensing::SensorTrace>& traces,
                           const RadioGraphOptions& options);

// The graph as a core::Map (units "m", scale from ground truth): a node per RadioNode (identity
// rotation, position (x, y, 0), no image; one placeholder camera since core nodes name one), an
// odometry edge per RadioEdge with the relative translation, and a node fingerprint holding
// the WiFi distributions and the magnetic sequence.
core::Map ToCoreMap(const RadioGraph& graph, const RadioGraphOptions& options);

}  // namespace emloc::sidechannel
