#pragma once

// One scenario of the policy experiment: a map; what a device runs on it, exactly as the live
// system gets it (the DeviceMap the localizer component makes of the map, and the raw input
// streams of a query walk: motion as PDR steps or wheel odometry, WiFi scans, magnetometer
// samples and one camera image per frame, by file or by precomputed features); the ground-truth
// camera pose of every frame; and what the baselines need (A2 / A3's side-channel graph, their
// per-frame observations, A3's training scans). `emloc_eval policy` replays the streams through
// the shipped loop for EM-LOC (components/replay) and matches every method through the shipped
// matcher (server::MatchService). Scenario (b) (SyntheticPolicyScenario, below) and scenario (a)
// (real images + COLMAP reference, real_images_scenario.h) are its two implementations.
//
// Contract: Streams().images[i] is frame i (same stamp as Frame(i)); LocalizerMap() node index i is
// map node id i (the graph is built over the map's nodes in id order); ground truth is in the map
// frame (already aligned for real data).

#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "components/core/map.h"
#include "components/localizer/device_localizer.h"
#include "components/localizer/localizer.h"
#include "components/localizer/svm_ranking.h"
#include "components/replay/replay.h"
#include "components/simulation/synthetic_building.h"

namespace emloc::eval {

struct ScenarioFrame {
  int64_t stamp_ns = 0;                            // the frame's image stamp (Streams().images[i])
  localizer::SideChannelObservation observation;   // A2 / A3's input at this frame (empty: no ranking)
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
  // EM-LOC's map as the localizer component makes it (localizer::MakeCameraMap of Map()).
  virtual const localizer::DeviceMap& DeviceMap() const = 0;
  // EM-LOC's input: the query walk's raw streams; images[i] is frame i.
  virtual const replay::DeviceStreams& Streams() const = 0;
  // A2 and A3 rank the nodes of this graph.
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

// EM-LOC's input for a walk of the synthetic building, as a device's sensors publish it: per frame
// the raw PDR step (its heading turned from the building's world x-y into `device_map`'s floor
// frame: the device's compass is aligned with the map), the WiFi scan (when it heard an AP), the
// magnetometer samples, and the frame's projected keypoints as its image's features, taken with
// `camera` (the building's). `emloc_eval policy` (scenario (b)) and `emloc_eval scale` replay it.
replay::DeviceStreams BuildingWalkStreams(const std::vector<simulation::QueryFrame>& frames,
                                          const localizer::DeviceMap& device_map, const core::Camera& camera);

// Scenario (b): the synthetic building (SIMULATED map, side channels and walk). EM-LOC's streams
// are the walk's raw inputs (simulation::QueryFrame: a PDR step, a WiFi scan and magnetometer
// samples per frame, the frame's projected keypoints as its image's features), its map the
// building's map through localizer::MakeCameraMap (1 m per unit; the floors share one plane, as
// for any camera map). Step headings are turned from the building's x-y into that map's floor
// frame (the device's compass is aligned with the map). A2 and A3 rank the building's own
// side-channel graph (floors side by side in the plane) with the walk's per-frame observations.
// Throws std::runtime_error when the map gives no DeviceMap.
class SyntheticPolicyScenario : public PolicyScenario {
 public:
  SyntheticPolicyScenario(const simulation::SyntheticBuildingOptions& building, const simulation::QueryWalkOptions& walk);
  std::string Name() const override { return "synthetic_building"; }
  std::string InputsNote() const override {
    return "all inputs SIMULATED: synthetic building map (points, descriptors, look-alike sections), WiFi / "
           "magnetic fields, a walker's raw PDR steps, WiFi scans and magnetometer samples, and projected "
           "keypoints; no images, so no feature extraction";
  }
  bool Simulated() const override { return true; }
  const core::Map& Map() const override { return map_; }
  const localizer::DeviceMap& DeviceMap() const override { return *device_map_; }
  const replay::DeviceStreams& Streams() const override { return streams_; }
  const localizer::LocalizerMap& LocalizerMap() const override { return localizer_map_; }
  std::vector<localizer::SvmTrainingSample> SvmSamples() const override {
    return building_.MakeSvmSamples(2, building_.options().seed + 1);
  }
  size_t NumFrames() const override { return frames_.size(); }
  ScenarioFrame Frame(size_t index) const override;
  const simulation::SyntheticBuilding& building() const { return building_; }

 private:
  simulation::SyntheticBuilding building_;
  core::Map map_;
  localizer::LocalizerMap localizer_map_;
  std::vector<simulation::QueryFrame> frames_;
  std::optional<localizer::DeviceMap> device_map_;
  replay::DeviceStreams streams_;
};

}  // namespace emloc::eval
