#pragma once

// One scenario of the policy experiment (issue 8): a map, the side-channel graph the filter runs
// on, A3's training scans, and a query walk whose frames carry motion, side channels, either
// query features (projected keypoints, simulated) or an image to extract them from, and the
// ground-truth camera pose. `emloc_eval policy` runs every method over any scenario; scenario (b)
// (SyntheticPolicyScenario, below) is one implementation, scenario (a) (real images + COLMAP
// reference) plugs in the same way.
//
// Contract: localizer node index i is map node id i (the LocalizerMap is built over the map's
// nodes in id order), and ground truth is in the map frame (already aligned for real data).

#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "components/core/map.h"
#include "components/simulation/synthetic_building.h"
#include "components/localizer/localizer.h"
#include "components/localizer/svm_ranking.h"
#include "components/matcher/features.h"
#include "components/odometry/motion.h"

namespace emloc::eval {

struct ScenarioFrame {
  odometry::MotionIncrement increment;  // from the previous frame (ignored for frame 0)
  localizer::SideChannelObservation observation;
  std::optional<matcher::QueryFeatures> features;  // given features (no extraction)...
  std::filesystem::path image;                     // ...or an image to run SIFT on
  core::Rigid3d world_from_camera;                 // ground truth, map frame
};

class PolicyScenario {
 public:
  virtual ~PolicyScenario() = default;
  virtual std::string Name() const = 0;
  // One line for the report: which inputs are real and which simulated.
  virtual std::string InputsNote() const = 0;
  virtual bool Simulated() const = 0;
  virtual const core::Map& Map() const = 0;
  virtual const localizer::LocalizerMap& LocalizerMap() const = 0;
  virtual std::vector<localizer::SvmTrainingSample> SvmSamples() const = 0;
  virtual size_t NumFrames() const = 0;
  virtual ScenarioFrame Frame(size_t index) const = 0;
  // Pose-error bounds of a "correct" localisation (DESIGN.md: 2 deg, 0.25 m in a metric map).
  virtual double MaxTranslationError() const { return 0.25; }
  virtual double MaxRotationErrorDeg() const { return 2.0; }
  // Unit of positions and translation errors ("m" in a metric map).
  virtual std::string DistanceUnit() const { return "m"; }
};

// Scenario (b): the synthetic building (SIMULATED map, side channels and walk).
class SyntheticPolicyScenario : public PolicyScenario {
 public:
  SyntheticPolicyScenario(const simulation::SyntheticBuildingOptions& building, const simulation::QueryWalkOptions& walk)
      : building_(building),
        map_(building_.MakeMap()),
        localizer_map_(building_.MakeLocalizerMap()),
        frames_(building_.MakeWalk(walk)) {}
  std::string Name() const override { return "synthetic_building"; }
  std::string InputsNote() const override {
    return "all inputs SIMULATED: synthetic building map (points, descriptors, look-alike sections), WiFi / "
           "magnetic fields, PDR walk and projected keypoints; no images, so no feature extraction";
  }
  bool Simulated() const override { return true; }
  const core::Map& Map() const override { return map_; }
  const localizer::LocalizerMap& LocalizerMap() const override { return localizer_map_; }
  std::vector<localizer::SvmTrainingSample> SvmSamples() const override {
    return building_.MakeSvmSamples(2, building_.options().seed + 1);
  }
  size_t NumFrames() const override { return frames_.size(); }
  ScenarioFrame Frame(size_t index) const override {
    const simulation::QueryFrame& q = frames_.at(index);
    ScenarioFrame f;
    f.increment = q.increment;
    f.observation = q.observation;
    f.features = q.features;
    f.world_from_camera = q.world_from_camera;
    return f;
  }
  const simulation::SyntheticBuilding& building() const { return building_; }

 private:
  simulation::SyntheticBuilding building_;
  core::Map map_;
  localizer::LocalizerMap localizer_map_;
  std::vector<simulation::QueryFrame> frames_;
};

}  // namespace emloc::eval
