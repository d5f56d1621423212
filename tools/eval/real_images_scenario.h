#pragma once

// Scenario (a) of the policy experiment (issue 8): REAL images and a REAL map, SIMULATED side
// channels. The map is an EM-LOC map built from part of an image folder (e.g. every 2nd frame);
// the query walk is the folder's other frames in name order; ground truth is a COLMAP model of
// all frames, aligned to the map on the images both hold (simulation::TrajectoryFromColmapModelInMap).
// The data has no WiFi / magnetic / odometry, so they are simulated from one SimulatedWorld:
// the map's node fingerprints (simulation::AttachSimulatedFingerprints), a robot's trace along the
// query walk (simulation::SimulateTrace: wheel odometry, WiFi scans, magnetometer), and A3's
// training scans at the map's nodes. EM-LOC's streams are that trace as the localizer component
// receives it (replay::StreamsFromTrace with simulation::SimulatedOdometryCovariance) plus the
// query frames' image files; its map is localizer::MakeCameraMap of the map with the fingerprints
// (the floor frame the fingerprints were placed in, checked). A2 / A3 rank that map's graph with
// the observations the device assembles from the same streams (a replay without a matcher).
// Map node ids are renumbered 0..n-1 in id order (the PolicyScenario contract).

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include "tools/eval/policy_scenario.h"

namespace emloc::eval {

struct RealImagesScenarioOptions {
  std::filesystem::path images_dir;     // the frames (.jpg / .jpeg / .png)
  std::filesystem::path map_path;       // EM-LOC map built from some of them
  std::filesystem::path reference_dir;  // COLMAP model of all frames (ground truth)
  double metres_per_unit = 5.0;         // ASSUMED scale of the (monocular) map
  double walk_speed_mps = 0.1;          // ASSUMED robot speed along the frames (about one WiFi scan per query frame)
  uint64_t seed = 1;                    // simulated side channels
  size_t every = 1;                     // keep every N-th query frame
  size_t max_frames = 0;                // at most this many query frames (0 = all)
  bool Check(std::string* error) const;
};

class RealImagesPolicyScenario : public PolicyScenario {
 public:
  // nullptr with *error (one line) when an input cannot be read or aligned, or no query frame is left.
  static std::unique_ptr<RealImagesPolicyScenario> Create(const RealImagesScenarioOptions& options, std::ostream& log,
                                                          std::string* error);

  std::string Name() const override { return "real_images"; }
  std::string InputsNote() const override;
  bool Simulated() const override { return false; }
  const core::Map& Map() const override { return map_; }
  const localizer::DeviceMap& DeviceMap() const override { return *device_map_; }
  const replay::DeviceStreams& Streams() const override { return streams_; }
  const localizer::LocalizerMap& LocalizerMap() const override { return device_map_->graph; }
  std::vector<localizer::SvmTrainingSample> SvmSamples() const override { return svm_samples_; }
  size_t NumFrames() const override { return frames_.size(); }
  ScenarioFrame Frame(size_t index) const override { return frames_.at(index); }
  double MaxTranslationError() const override { return max_translation_error_; }
  std::string DistanceUnit() const override { return "map units"; }

  // One paragraph for the report (sizes, scale, alignment).
  const std::string& Description() const { return description_; }
  size_t NumReferenceImages() const { return reference_images_; }
  size_t NumCommonImages() const { return common_images_; }
  // The robust map-from-reference fit (core::AlignCameraPosesRobust) over the shared images.
  size_t NumAlignmentInliers() const { return alignment_inliers_; }
  size_t NumAlignmentOutliers() const { return alignment_outliers_; }

 private:
  RealImagesPolicyScenario() = default;
  core::Map map_;
  std::optional<localizer::DeviceMap> device_map_;  // over map_ (after renumbering and fingerprints)
  replay::DeviceStreams streams_;
  std::vector<localizer::SvmTrainingSample> svm_samples_;
  std::vector<ScenarioFrame> frames_;
  double max_translation_error_ = 0.0;
  double metres_per_unit_ = 0.0;
  size_t reference_images_ = 0, common_images_ = 0, alignment_inliers_ = 0, alignment_outliers_ = 0;
  std::string description_;
};

}  // namespace emloc::eval
