#pragma once

// The one localisation loop, offline (no DDS): a device's timestamped input streams (PDR steps or
// wheel odometry, WiFi scans, magnetometer samples, camera images) are fed through exactly the code
// the components run, localizer::DeviceLocalizer (what the `localizer` component calls) and
// server::MatchService (what the `pose_matcher` component calls), on a replay clock. Every figure
// the evaluation reports about the filter or the policy comes from this driver.
//
// The clock is sensor time: inputs are applied in stamp order (at equal stamps: magnetometer,
// motion, scans, images, matcher answers), and the component's after-input steps follow each one:
// publish the pose and belief when the filter moved (DeviceLocalizer::TakeNewEstimate), then offer
// the newest image to the policy (DeviceLocalizer::PlanMatch with now = the input's stamp). A
// planned request is answered by the MatchService at once, but its answer is applied only when
// the replay clock reaches its arrival: sent + the matcher latency, which is either fixed or the
// request's own measured stage times (extract + match + RANSAC) times `latency_scale` plus
// `latency_overhead_s` (transport; DDS on loopback is a few ms). So a late fix is carried over
// the motion since its image, as live.
//
// Images are read from their files when a request needs them (a few MB each are never held for a
// whole walk), or carry precomputed features (a simulated camera: projected keypoints), which the
// request passes as server::MatchQuery::features (no decoding, no extraction).

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "emloc/core/sensor_trace.h"
#include "emloc/localizer/device_localizer.h"
#include "emloc/matcher/features.h"
#include "emloc/odometry/pdr.h"
#include "emloc/server/match_service.h"

namespace emloc::replay {

// A camera frame: the file the camera published (JPEG / PNG), or its precomputed features
// (matcher/features.h conventions; then `path` is unused), and its CameraInfo.
struct ReplayImage {
  int64_t stamp_ns = 0;
  std::filesystem::path path;
  std::optional<matcher::QueryFeatures> features;
  server::RosCamera camera;
};

// One device's inputs; each stream in any order (the driver sorts by stamp, stably).
struct DeviceStreams {
  std::vector<localizer::StepInput> steps;
  std::vector<localizer::OdometryInput> odometry;
  std::vector<core::WifiScan> wifi;
  // Scan instants whose WiFi is withheld (a simulated outage): the magnetic segment still updates.
  std::vector<int64_t> withheld_scans;
  std::vector<core::MagneticSample> magnetic;
  std::vector<ReplayImage> images;
};

struct ReplayOptions {
  // Matcher latency on the replay clock: fixed when >= 0, otherwise the request's measured
  // stage times x latency_scale + latency_overhead_s.
  double fixed_latency_s = -1.0;
  double latency_scale = 1.0;
  double latency_overhead_s = 0.005;
  // Keep every published pose in the log (the component publishes one per filter update).
  bool record_poses = true;
  // Log the wall time of the device's calls per event (ReplayLog::device_times).
  bool record_device_times = false;
  bool Check(std::string* error) const;
};

// What the loop published and asked, in replay-clock order.
struct ReplayLog {
  std::vector<localizer::DevicePose> poses;  // estimates and (from_fix) matched poses
  struct Request {
    localizer::MatchRequestPlan plan;
    int64_t sent_ns = 0;  // replay clock
  };
  struct Answer {
    uint64_t request_id = 0;
    int64_t arrival_ns = 0;  // replay clock
    server::MatchAnswer answer;
    localizer::DeviceLocalizer::MatchOutcome outcome = localizer::DeviceLocalizer::MatchOutcome::kRefused;
    std::string why;  // why it was not applied
    // The MatchService::Process call that gave the answer (the image file read excluded): wall and
    // process CPU time, ms.
    double process_ms = 0.0, process_cpu_ms = 0.0;
  };
  std::vector<Request> requests;
  std::vector<Answer> answers;
  // With ReplayOptions::record_device_times: per event (input, image offer, answer) its replay
  // clock and the wall time of the device's calls for it (the Add* call, the pose when the filter
  // moved, PlanMatch, AddMatchResult; not the matcher, not the hook), wall and CPU.
  struct DeviceTime {
    int64_t stamp_ns = 0;
    double ms = 0.0;
    double cpu_ms = 0.0;  // process CPU time of the same calls
  };
  std::vector<DeviceTime> device_times;
  size_t refused_inputs = 0;     // inputs the device refused
  size_t unreadable_images = 0;  // image files that could not be read (the request then fails)
};

// The streams a localizer component receives for `trace` (a recorded or simulated walk): its
// wheel odometry with each sample's own covariance (OdometrySample::RosPoseCovariance, as
// sensor_replay publishes it), or `odometry_covariance` for a sample without one (ROS order;
// zero: the per-metre model), WiFi scans
// and magnetometer samples as they are; no steps (a person's steps come from PDR).
// Images are added by the caller (their files and cameras).
DeviceStreams StreamsFromTrace(const core::SensorTrace& trace, const core::Matrix6d& odometry_covariance);

// PDR steps (odometry::RunPdr with `pdr`) as the pdr component publishes them: stamp, length,
// map heading, and the options' step-length and heading sigmas as variances.
std::vector<localizer::StepInput> StepsFromPdr(const std::vector<odometry::PdrStep>& steps,
                                               const odometry::PdrOptions& pdr);

// The camera frames of a recorded trace (its IMAGE records, paths relative to `trace_dir` unless
// absolute), each with the camera of the newest CAMINFO record at or before its stamp, in stamp
// order: what sensor_replay publishes of a session. A frame with no CameraInfo before it is left
// out and counted in *without_camera (may be null).
std::vector<ReplayImage> ImagesFromTrace(const core::SensorTrace& trace, const std::filesystem::path& trace_dir,
                                         size_t* without_camera);

// Called after every input the device accepted (the evaluation reads the device's state here).
using AfterInputHook = std::function<void(const localizer::DeviceLocalizer&)>;

// Runs `streams` through `device` (which may have been fed before) and, for images, `matcher`
// (nullptr: images are ignored, no request is made). `map_id` names the map in the requests.
// Throws std::invalid_argument when options.Check() fails.
ReplayLog Replay(const DeviceStreams& streams, localizer::DeviceLocalizer* device, server::MatchService* matcher,
                 const std::string& map_id, const ReplayOptions& options, const AfterInputHook& after_input = {});

}  // namespace emloc::replay
