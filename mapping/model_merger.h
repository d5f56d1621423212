#pragma once

// Merges COLMAP sub-models into one frame (DESIGN.md stage 1, step 6, for image traces): the
// mapper splits a scene where it cannot register the next image, and each sub-model gets its own
// arbitrary 7-DoF frame (rotation, translation and, monocular, scale). Images of different
// sub-models still share geometrically verified feature matches in the database; where both
// matched keypoints are triangulated, the two 3D points are one co-location link between the
// models. A 7-DoF similarity target_from_source is fitted to those point pairs by RANSAC over
// minimal 3-point samples (Umeyama 1991), refined on its inliers, and accepted when enough
// links agree (the wrong ones, from repeated texture, scatter). Accepted sources are moved into
// the target frame and joined to it, largest model first, until no remaining model aligns; the
// inlier links' two points become one. `emloc_map build` then bundle-adjusts the joined model
// once (BundleAdjustModel), which the fused points tie together.
//
// Units: a link's inlier radius is relative to its target point's depth (distance from the
// nearest camera observing it), since sub-model units are arbitrary and a triangulated point's
// error grows with its depth; the refit weighs each link by 1 / radius^2.

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "emloc/core/geometry.h"
#include "emloc/mapping/colmap_database.h"
#include "emloc/mapping/colmap_driver.h"
#include "emloc/mapping/colmap_model.h"

namespace emloc::mapping {

struct ModelMergeOptions {
  // Inlier radius as a fraction of the target point's depth: 3D points from two sub-models'
  // triangulations of one feature agree to about this (templeRing: model_merger_colmap_test).
  double inlier_radius_fraction = 0.02;
  size_t min_inliers = 20;            // links agreeing with the similarity to accept a merge
  double min_inlier_ratio = 0.25;     // and at least this share of the models' links
  int ransac_iterations = 2000;
  uint32_t seed = 1;                  // RANSAC sampling (deterministic)
  // Fuse each inlier link's two points into one (the target's, with both tracks), so the merged
  // model observes a feature once and a bundle adjustment ties the two parts together.
  bool fuse_points = true;
  bool Check(std::string* error) const;
};

// One co-location link between two sub-models: a 3D point of each, from one verified match.
struct PointLink {
  uint64_t source_point3d_id = 0;
  uint64_t target_point3d_id = 0;
};

// Links between `source` and `target`: every verified match of an image of one with an image of
// the other whose two keypoints are triangulated, each (source point, target point) pair once,
// sorted. Images in both models (possible only with overlapping image lists) link through their
// own observations as well. nullopt with *error when the database fails.
std::optional<std::vector<PointLink>> FindPointLinks(const ColmapModel& source, const ColmapModel& target,
                                                     const ColmapDatabase& database, std::string* error);

struct SimilarityFit {
  core::Sim3d target_from_source;
  std::vector<bool> inliers;  // per input pair
  size_t num_inliers = 0;
  double rms_inlier_error = 0.0;  // target units
};

// RANSAC over 3-point samples (pair i an inlier when |T source_i - target_i| < inlier_radius_i),
// refit on all inliers weighted by 1 / inlier_radius_i^2 (Umeyama's closed form). nullopt with
// fewer than 3 pairs, when every sample is degenerate, or with fewer than 3 inliers. Throws
// std::invalid_argument for a size mismatch, non-finite points or a non-positive radius.
std::optional<SimilarityFit> FitSimilarityRansac(const std::vector<Eigen::Vector3d>& source,
                                                 const std::vector<Eigen::Vector3d>& target,
                                                 const std::vector<double>& inlier_radius, int iterations,
                                                 uint32_t seed);

// Moves `source` into the target frame by `target_from_source` and appends it to `target`:
// images (an image already in target keeps the target's pose and observations), cameras (by id;
// the target's kept), points (new ids above target's largest; track elements of dropped images
// removed, points left with fewer than 2 observations dropped). A source point named in `fuse`
// is not copied: its observations join the linked target point's track (except in images that
// point already has; those keypoints lose their point). Names are joined with '+'.
void AppendModel(const ColmapModel& source, const core::Sim3d& target_from_source, ColmapModel* target,
                 const std::vector<PointLink>& fuse = {});

struct ModelMergeStep {
  std::string source, target;  // model names before the merge
  size_t source_images = 0;
  size_t links = 0, inliers = 0;
  double scale = 1.0;          // of target_from_source
  double rms_inlier_error = 0.0;
  double inlier_radius = 0.0;  // median over the links, target units
  size_t fused_points = 0;     // source points merged into target points (or dropped)
};

struct ModelMergeResult {
  std::vector<ColmapModel> models;     // merged first, then the models that did not align
  std::vector<ModelMergeStep> merges;  // in order
  // Per model that stayed separate: "<name>: <links> links, <inliers> inliers" (the best target).
  std::vector<std::string> unmerged;
};

// Greedy merge, largest model (by images) first; `progress` (may be empty) gets one line per
// attempt. nullopt with *error for bad options or a database failure.
std::optional<ModelMergeResult> MergeColmapModels(std::vector<ColmapModel> models, const ColmapDatabase& database,
                                                  const ModelMergeOptions& options, std::string* error,
                                                  const std::function<void(const std::string&)>& progress = {});

// Runs `colmap bundle_adjuster` (ColmapDriver::BundleAdjusterArgs) on `model`, written to `dir`
// (created; COLMAP's output replaces it there), with its output in `log`; returns the adjusted
// model under the same name. After a merge with fused points this refines the parts' alignment
// through the shared observations. nullopt with *error when writing, colmap or reading fails.
std::optional<ColmapModel> BundleAdjustModel(const ColmapModel& model, const ColmapDriver& driver,
                                             const std::filesystem::path& dir, const std::filesystem::path& log,
                                             std::string* error);

}  // namespace emloc::mapping
