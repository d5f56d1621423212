#pragma once

// Synthetic maps for tests, demos and benchmarks (COLMAP's scene/synthetic.h in spirit): nodes
// along a gently curving corridor walk split into traces, points in front of the cameras with
// seeded random SIFT-like descriptors, odometry edges between consecutive nodes (co-location
// edges where a trace ends), and WiFi / magnetic / BoW fingerprints on every node and edge.
// Everything is a deterministic function of the options (including the seed), so a point can
// also be generated on its own (MakeSyntheticPoint) to stream maps larger than memory.
//
// Frames and units: world z up, metres (units "m", scale source kGroundTruth); cameras COLMAP
// (x right, y down, z forward) looking along the walking direction, pinhole 640x480.

#include <cstdint>
#include <filesystem>
#include <string>

#include "emloc/core/map.h"
#include "emloc/core/map_io.h"

namespace emloc::core {

struct SyntheticMapOptions {
  // Number of nodes (frames); >= 1.
  uint32_t num_nodes = 20;
  // Number of 3D points; >= 1.
  uint32_t num_points = 2000;
  // Traces the nodes are split into (contiguous runs); 1..num_nodes.
  uint32_t num_traces = 2;
  // Seed of every random quantity.
  uint64_t seed = 20261213;
  // Distance between consecutive nodes (m); > 0.
  double node_spacing_m = 0.5;
  // Cap on each node's visible point list (points near the node that project into its image).
  uint32_t max_visible_points_per_node = 1000;
  // Give each point a colour.
  bool with_rgb = true;
  // Attach WiFi / magnetic / BoW fingerprints to every node and edge.
  bool with_fingerprints = true;
  // Access points placed along the corridor; >= 1 when with_fingerprints.
  uint32_t num_access_points = 8;
  // Magnetic samples per edge fingerprint (a single sample for nodes).
  uint32_t magnetic_samples_per_edge = 16;
  // BoW vocabulary size and words per node histogram.
  uint32_t vocabulary_size = 1000;
  uint32_t bow_words_per_node = 12;

  bool Check(std::string* error) const;
};

// Throws std::invalid_argument (with file:line) when the options fail Check().
Map MakeSyntheticMap(const SyntheticMapOptions& options);

// Point `point_id` (0 <= id < num_points) of the map MakeSyntheticMap would build.
Point MakeSyntheticPoint(const SyntheticMapOptions& options, uint32_t point_id);

// Streams the synthetic map to `path` through MapWriter without holding its points in memory
// (used for maps larger than 2 GiB). Returns false with *error on I/O failure.
bool WriteSyntheticMap(const SyntheticMapOptions& options, const std::filesystem::path& path,
                       std::string* error, const MapWriteOptions& write_options = {});

}  // namespace emloc::core
