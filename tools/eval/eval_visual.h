#pragma once

// emloc_eval visual: the pose matcher on real images.
//
// Queries are the images of the query folder that are not map nodes (--leave-one-out: every node
// image, its node and the points only it sees removed from the map in memory for that query).
// With a reference (a COLMAP model of the same images, or Middlebury's templeR_par.txt), each
// query is localised (1) with k = 1, the map node whose reference camera centre is nearest the
// query's reference centre, (2) exhaustively: every node through the per-node matcher, and one
// global kd-tree, (3) as a negative: against one node far away on the walk only. The map frame is
// aligned to the reference frame by a 7-DoF similarity fitted robustly on the map's own node
// poses (core::AlignCameraPosesRobust: RANSAC, inliers within 2 % of the extent, refit; never the
// query's; the report lists its inliers and outlier cameras); errors are in reference units and
// relative to the
// walk extent (largest distance between two reference camera centres). A sweep of acceptance
// rules (min inliers, min inlier ratio) reports the share of negatives each accepts against the
// k = 1 correct rate. With --colmap-workspace, the same queries are registered by COLMAP itself
// (feature_extractor, matches_importer against the nearest map images, image_registrator on a
// copy of the map's model) for the time and correct-rate comparison. With --map-from-model the
// map is every N-th image of an existing COLMAP model (mapping/map_from_model.h).

#include <cstdint>
#include <filesystem>
#include <ostream>
#include <string>

#include "components/matcher/features.h"
#include "components/matcher/pose_estimator.h"

namespace CLI {
class App;
}

namespace emloc::eval {

struct VisualEvalOptions {
  std::filesystem::path map;             // the map file (emloc_map build); or map_from_model
  std::filesystem::path map_from_model;  // instead of map: a COLMAP sparse folder (mapping/map_from_model.h)
  std::filesystem::path map_database;    // with map_from_model: the database with the map images' SIFT
  uint64_t map_every = 2;                // with map_from_model: every N-th model image is a node
  std::filesystem::path queries;         // query images (.jpg/.jpeg/.png); map node images are skipped
  std::filesystem::path reference;       // COLMAP sparse model folder or Middlebury *_par.txt (empty: none)
  std::filesystem::path json;            // where the results are written (JSON)
  uint64_t every = 1;                    // every N-th query image (in name order)
  uint64_t max_queries = 0;              // at most N queries after `every` (0: all)
  bool leave_one_out = false;            // queries are the map's own images, each without its node
  std::string exhaustive = "both";       // exhaustive baselines: both, nodes, global or none
  uint64_t exhaustive_every = 1;         // the exhaustive baselines on every N-th query only
  std::string solver = "epnp";           // PnP RANSAC solver: epnp, ap3p, p3p or usac
  matcher::PoseEstimatorOptions pose;    // success rule (min_inliers, min_inlier_ratio); solver above
  matcher::FeatureExtractorOptions features;  // query SIFT (max features, image size, contrast)
  double correct_rotation_deg = 2.0;     // correct: rotation error <= this (degrees)
  double correct_translation_frac = 0.01;  // ... and position error <= this x walk extent
  std::filesystem::path colmap_workspace;  // the map's COLMAP workspace (database.db, sparse/0); empty: no COLMAP
  uint64_t colmap_neighbours = 5;        // map images COLMAP matches per query (nearest by reference pose)
  uint64_t colmap_every = 1;             // COLMAP registers every N-th query only
  std::filesystem::path colmap_out;      // COLMAP comparison work folder (empty: <json>.colmap_ws)
  std::string colmap = "colmap";         // the colmap executable

  bool Check(std::string* error) const;
  // `pose` with `solver` applied (valid after Check()).
  matcher::PoseEstimatorOptions PoseOptions() const;
};

void BindVisualEvalOptions(CLI::App& app, VisualEvalOptions& options);

// Writes the JSON report (keys map, map_source, queries_dir, reference, ..., per_query) to
// options.json and one summary line to `out`; progress on `err`. Throws std::runtime_error for
// an unreadable map or reference, no queries, or a failed write. A failed COLMAP comparison is
// reported in the JSON ("colmap": {"error": ...}), not thrown.
int RunVisualEval(const VisualEvalOptions& options, std::ostream& out, std::ostream& err);

}  // namespace emloc::eval
