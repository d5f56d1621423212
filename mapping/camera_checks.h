#pragma once

// Self-checks of the registered cameras of imported COLMAP sub-models, run by the build pipeline
// after the merge and before the graph (mapping_pipeline.h, stage `check`). COLMAP can register an
// image at a wrong place with a plausible number of inliers (a repeated corridor texture, a
// near-degenerate absolute pose); the model stays self-consistent, so nothing downstream notices.
// Each camera failing one of these checks is dropped (DropCameras): it becomes no map node and its
// observations leave the points' tracks.
//
// Checks (thresholds are fixed defaults of CameraCheckOptions, chosen from what the quantities
// mean, never fitted to an evaluation):
//   chain jump   per chain = the registered images of one trace folder (the part of the image
//                name before the last '/') in one sub-model, ordered by name as the graph builder
//                orders frames. m = the median distance between consecutive camera centres of the
//                chain. A run of 1..max_run consecutive cameras is displaced when every camera of
//                the run lies more than jump_factor * m from both anchors and the two anchors lie
//                within jump_factor * m of each other. The anchors are the cameras just before and
//                just after the run; at an end of the chain, where one side is missing, the two
//                nearest cameras on the other side (the run must then be far from both, and they
//                close to each other). So a single displaced camera is caught, and so are two
//                displaced cameras with one good frame between them (each is a run of one with
//                good anchors), and up to max_run consecutive displaced cameras (a run whose
//                anchors are good). A real fast stretch is not: its cameras move away from the
//                previous anchor and do not come back, so the anchors are far apart. A gap of
//                unregistered frames is one long step, never a jump on both sides, except right
//                before the last (or after the first) camera, which then looks like a displaced
//                end camera and is dropped: one frame, separated from its walk by more than
//                jump_factor median steps either way. Chains shorter than 3 cameras, or with a
//                median step of 0, are not checked. A displaced segment longer than max_run
//                cameras is not caught here (it is a mis-registered part of the walk, not a
//                camera).
//   too few observations   fewer than min_observations registered 3D points observed.
//   points behind   more than max_behind_fraction of the camera's observed 3D points have depth
//                (z in the camera frame) <= 0.
// A camera failing several checks is reported once, with the first of the order above and the
// others named in its detail.
//
// Units: distances are the sub-model's (arbitrary for monocular SfM); the chain test is relative
// to the chain's own median step, so it does not depend on them.

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "mapping/colmap_model.h"

namespace emloc::mapping {

struct CameraCheckOptions {
  // K: a step longer than K median steps of the chain is a jump. Ten steps in one frame is far
  // beyond a walk's speed changes between frames (the same walk would have to go ten times faster
  // for one frame and come back), yet well below a displacement that corrupts the map.
  double jump_factor = 10.0;
  // Longest run of consecutive displaced cameras the chain check catches (>= 1). Its anchors are
  // max_run + 1 frames apart, so max_run + 1 must stay well below jump_factor.
  int max_run = 3;
  // N: fewer observed 3D points than this drops the camera. Half of COLMAP's
  // Mapper.abs_pose_min_num_inliers (30), the count COLMAP needs to register an image at all: a
  // camera left with fewer after triangulation, bundle adjustment and filtering has a pose that
  // rests on too few points to be trusted.
  int min_observations = 15;
  // Share of observed points with depth <= 0 above which the camera is dropped. COLMAP's
  // triangulation and bundle adjustment enforce positive depth, so a correctly registered camera
  // has none; 10 % leaves room for a few stray points (e.g. after the merger moved a sub-model)
  // and still catches a camera whose pose is turned or displaced, where the share is large.
  double max_behind_fraction = 0.1;
  // Checks that can be switched off (a model without points has no observations to check).
  bool check_chain = true;
  bool check_observations = true;
  bool check_points_behind = true;

  bool Check(std::string* error) const;
};

enum class CameraDropReason : int {
  kChainJump = 0,
  kTooFewObservations = 1,
  kPointsBehind = 2,
};
// "chain jump", "too few observations", "points behind the camera".
std::string CameraDropReasonName(CameraDropReason reason);

struct DroppedCamera {
  size_t model_index = 0;  // position in the models vector
  uint32_t image_id = 0;
  std::string image_name;  // COLMAP's, "trace/frame.jpg"
  CameraDropReason reason = CameraDropReason::kChainJump;
  // One line: the reason's name and its numbers, e.g. "chain jump: 1.71 and 1.69 from
  // frame00055.jpg and frame00057.jpg (median step 0.064, limit 10 x = 0.64)".
  std::string detail;
};

struct CameraCheckResult {
  size_t checked = 0;  // registered cameras over all models
  std::vector<DroppedCamera> dropped;  // in (model, image name) order
  size_t chain_jumps = 0;               // by primary reason
  size_t too_few_observations = 0;
  size_t points_behind = 0;
  size_t chains = 0;  // chains the jump check ran on
};

// Checks every registered camera of `models` (none is changed).
CameraCheckResult CheckCameras(const std::vector<ColmapModel>& models,
                               const CameraCheckOptions& options);

// "98/100 kept, 2 dropped: 2 chain jump" (the reasons with a count, in the order above).
std::string CameraCheckSummary(const CameraCheckResult& result);

// Removes the dropped cameras from their models: the images, their observations from every
// point's track, and the points left with fewer than 2 observations (one view does not
// triangulate a point; the remaining images' references to such points are cleared). Models left
// without images are removed from the vector (the models after it move up); the returned indices
// (into the vector as it was, increasing) name them, for callers with parallel vectors. Ids of the
// kept images and points are unchanged; each model still passes ValidateColmapModel.
std::vector<size_t> DropCameras(const std::vector<DroppedCamera>& dropped,
                                std::vector<ColmapModel>* models);

}  // namespace emloc::mapping
