#pragma once

// One device's localiser, everything the `localizer` component does between its topics (no DDS):
// the map it runs on (a camera map's nodes in its horizontal floor frame, or the radio-only graph
// of an ILC floor's mapping walks), the conversion of raw inputs (PDR steps, wheel odometry, WiFi
// scans, magnetometer) into OnlineLocalizer inputs, the request bookkeeping of the pose matcher
// (which image to send, to which nodes, when a request times out), the attachment of a matched
// 6-DoF pose to a filter node, and the outputs: the 2D estimate lifted to a 6-DoF pose in the map's
// world frame with a ROS-ordered covariance, the node belief and the device status.
//
// The component (localizer_component.cc) converts messages and calls this class; the replay driver
// (components/replay) calls the same class with recorded streams, so live and offline runs share
// every line of the loop.
//
// Frames and units: filter positions are floor metres (core::HorizontalFrame of the map's
// cameras; the world frame itself for a radio floor); published poses are in the map's world
// frame (map units), covariances in ROS PoseWithCovariance order (x, y, z, rx, ry, rz). Stamps are
// ns since the Unix epoch (sensor time); `now_ns` arguments are the caller's clock for the request
// timeout (steady wall clock live, the replay clock offline).
//
// Not thread-safe: one caller at a time (the component holds a mutex).

#include <cstdint>
#include <filesystem>
#include <istream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "emloc/core/geometry.h"
#include "emloc/core/horizontal_frame.h"
#include "emloc/core/map.h"
#include "emloc/core/sensor_trace.h"
#include "emloc/localizer/localizer.h"
#include "emloc/localizer/online_localizer.h"
#include "emloc/odometry/motion.h"

namespace emloc::localizer {

// What a device's localiser runs on.
struct DeviceMap {
  LocalizerMap graph;                  // filter nodes (floor metres), neighbours, fingerprints
  core::HorizontalFrame frame;         // world (map units) <-> floor (metres); identity for a radio floor
  std::vector<double> node_height_m;   // per filter node, floor frame; empty: poses at z = 0
  // Fingerprint and segment settings the map's fingerprints were made with (radio floors set
  // them; camera maps keep the defaults), copied into the OnlineLocalizerOptions.
  std::optional<sidechannel::WifiFingerprintOptions> wifi;
  std::optional<sidechannel::MagneticSegmentOptions> magnetic;
  // Camera maps have nodes without fingerprints (images only): they take a neutral likelihood.
  bool neutral_missing_fingerprint = false;
  std::string map_id;                  // MapInfo / MatchRequest id
  std::string description;             // one line for the log: what was loaded
  core::MapKind kind = core::MapKind::kCamera;  // kRadio: no camera poses (nothing to match against)
};

// A camera map in memory: nodes = camera centres in the horizontal floor frame of the map's
// cameras (core::EstimateHorizontalFrame), scaled by `metres_per_unit`; fingerprints as the map
// holds them (WiFi variance floor of `wifi`); node heights in that frame. Every floor of a
// multi-floor map lies in the one plane (the map has no floor ids). nullopt with *error when the
// map has no nodes or no horizontal frame.
std::optional<DeviceMap> MakeCameraMap(const core::Map& map, double metres_per_unit,
                                       const sidechannel::WifiFingerprintOptions& wifi, const std::string& map_id,
                                       std::string* error);

// A radio map in memory (core::MapKind::kRadio, sidechannel::ToCoreMap): nodes at their (x, y)
// floor metres in the identity frame, no node heights, fingerprints as the map holds them, and the
// map's fingerprint settings (RadioGraphOptions' defaults when it records none): the DeviceMap
// LoadRadioFloor makes of the same walks. nullopt with *error for another kind or no nodes.
std::optional<DeviceMap> MakeRadioMap(const core::Map& map, const std::string& map_id, std::string* error);

// A camera map file (.emloc / .emap): MakeCameraMap of its nodes, edges and fingerprints, with
// map_id = the file's stem (a radio map is refused: see LoadDeviceMap). Read through core::MapReader, chunk by chunk, without the point blocks
// (the visual map is the pose matcher's): the same DeviceMap as MakeCameraMap(core::ReadMap(path)),
// in a fraction of the memory for a large map. nullopt with *error for an unreadable map (a bad
// header, index, node, edge or fingerprint chunk, an edge naming a missing node).
std::optional<DeviceMap> LoadCameraMap(const std::filesystem::path& path, double metres_per_unit,
                                       const sidechannel::WifiFingerprintOptions& wifi, std::string* error);
// The same from a seekable stream over a map file's bytes (e.g. a map served over DDS,
// server::RemoteMapFile); `name` labels errors and the description, `map_id` is the map's id.
std::optional<DeviceMap> LoadCameraMap(std::unique_ptr<std::istream> stream, const std::string& name,
                                       const std::string& map_id, double metres_per_unit,
                                       const sidechannel::WifiFingerprintOptions& wifi, std::string* error);
// A map file of either kind: a camera map as LoadCameraMap reads it, a radio map (emloc_map
// radio) as MakeRadioMap makes it (metres_per_unit must then be 1: it is in metres; `wifi` is
// replaced by the map's settings). What a localizer reads from a file or from the map_server.
std::optional<DeviceMap> LoadDeviceMap(const std::filesystem::path& path, double metres_per_unit,
                                       const sidechannel::WifiFingerprintOptions& wifi, std::string* error);
std::optional<DeviceMap> LoadDeviceMap(std::unique_ptr<std::istream> stream, const std::string& name,
                                       const std::string& map_id, double metres_per_unit,
                                       const sidechannel::WifiFingerprintOptions& wifi, std::string* error);

// Carries particles of a filter on map `from` to another version `to` of that map (a map_server's
// new file). A particle whose map node (LocalizerMap::MapNodeId) persists in `to` keeps that node
// and its offset and yaw relative to it; one whose node is gone moves to the node of `to` nearest
// its position in the world, keeping that position. Offsets, yaws and covariances are turned by
// the angle between the two maps' floor frames. Weights are kept. *moved (optional): how many
// particles changed node.
std::vector<Particle> CarryParticles(const DeviceMap& from, const std::vector<Particle>& particles,
                                     const DeviceMap& to, size_t* moved = nullptr);

// The radio-only graph of an ILC floor (sidechannel::BuildRadioGraph over its mapping walks; the
// fixed split of sidechannel::SplitFloor). A folder without path_data_files/ is a folder of walks:
// all of them are mapping walks. Walks whose file name is in `exclude_walks` are left out.
// map_id = the folder name. nullopt with *error when no walk is left or none gives a node.
std::optional<DeviceMap> LoadRadioFloor(const std::filesystem::path& dir, const std::vector<std::string>& exclude_walks,
                                        std::string* error);
// The radio graph LoadRadioFloor runs on (default RadioGraphOptions), e.g. to write it as a radio
// map file (sidechannel::ToCoreMap, emloc_map radio). *walks_used (optional): walks it was made of.
std::optional<sidechannel::RadioGraph> BuildFloorRadioGraph(const std::filesystem::path& dir,
                                                            const std::vector<std::string>& exclude_walks,
                                                            size_t* walks_used, std::string* error);

struct DeviceLocalizerOptions {
  OnlineLocalizerOptions online;        // the filter loop (its wifi / magnetic settings may be
                                        // replaced by the map's, see DeviceMap)
  int propose_k = 10;                   // nodes per match request (policy: Alg. 1)
  int min_inliers = 8;                  // success rule sent with every request (the paper's 8)
  double match_timeout_s = 2.0;         // a request without answer this long (caller's clock) is dropped
  double heading_change_sigma_rad = 0.1;  // step increments: heading change noise
  double odom_sigma_per_m = 0.05;       // odometry without covariance: position noise per metre
  double odom_yaw_sigma_per_m = 0.02;   // odometry without covariance: yaw noise per metre
  // When set, map heading = odometry yaw + this (an odom frame aligned with the map); otherwise the
  // odometry's heading is unknown to the filter.
  std::optional<double> odom_heading_offset_rad;
  // The device clock. An input older than the newest one by more than clock_jump_s is not late
  // but from a clock that jumped back: after clock_jump_confirm such inputs in a row (in order
  // among themselves) the stream is re-based onto the filter's timeline (every later stamp shifted
  // by the jump), so later samples are used again; the first ones of the new timeline are dropped.
  // Must exceed online.max_scan_wait_s (the window in which a late input is still merged in).
  double clock_jump_s = 10.0;
  int clock_jump_confirm = 3;
  // A stream (motion, WiFi, magnetometer, images) seen before and silent this long, while the
  // newest input of any stream advanced, is named in the status ("no wifi for 12 s").
  double stream_silence_s = 10.0;
  bool Check(std::string* error) const;
};

// A PDR step as the pdr component publishes it (emloc/StepEvent).
struct StepInput {
  int64_t stamp_ns = 0;
  double length_m = 0.0;
  double heading_rad = 0.0;          // map heading
  double length_variance = 0.0;      // m^2; 0: the PDR default
  double heading_variance = 0.0;     // rad^2; 0: the PDR default
};

// Wheel odometry (nav_msgs/Odometry's pose part); covariance in ROS order, all zero = none.
struct OdometryInput {
  odometry::OdometryPose pose;
  core::Matrix6d covariance = core::Matrix6d::Zero();
};

// A request for the pose matcher: match the image stamped image_stamp_ns against these nodes.
struct MatchRequestPlan {
  uint64_t request_id = 0;
  int64_t image_stamp_ns = 0;
  std::vector<uint32_t> map_node_ids;  // the proposal, most probable first (map ids)
  int min_inliers = 8;
};

// A pose for the `pose` topic.
struct DevicePose {
  int64_t stamp_ns = 0;
  Eigen::Vector3d position = Eigen::Vector3d::Zero();      // world frame, map units
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();  // world_from_body
  core::Matrix6d covariance_ros = core::Matrix6d::Zero();  // ROS order, map units and rad
  bool from_fix = false;                                    // the matched pose itself
};

// The node belief for the `node_belief` topic: (map node id, probability), summing to <= 1.
struct DeviceBelief {
  int64_t stamp_ns = 0;
  std::vector<std::pair<uint32_t, float>> nodes;
  double n_eff = 0.0;         // of the current weights
  double policy_n_eff = 0.0;  // of the last update, before its resampling (what the policy reads)
  uint32_t particle_count = 0;
};

struct DeviceStatusReport {
  int64_t stamp_ns = 0;
  DeviceStatus status = DeviceStatus::kLost;
  double n_eff = 0.0, policy_n_eff = 0.0;
  uint64_t match_attempts = 0, match_successes = 0;
  int64_t last_fix_ns = 0;
  // "<status>; filter <filter status>", then what is wrong with the inputs: "; no wifi for 12.0 s"
  // per silent stream, "; N out-of-order inputs dropped", "; device clock jumped back X s,
  // re-based (Nx)".
  std::string message;
};

struct DeviceStats {
  uint64_t refused = 0;       // inputs the loop refused (bad values, unknown answers, ...)
  uint64_t out_of_order = 0;  // of them: older than the previous input of the same stream
  uint64_t clock_jumps = 0;   // times the device clock jumped back and the stream was re-based
  int64_t last_jump_ns = 0;   // size of the last jump back (positive)
  uint64_t requests = 0;      // match requests planned
  uint64_t successes = 0;     // answers whose fix was applied
};

class DeviceLocalizer {
 public:
  // `map` must outlive this object. Throws std::invalid_argument when options.Check() fails.
  DeviceLocalizer(const DeviceMap& map, DeviceLocalizerOptions options);

  // Inputs, stamped by the device's clock. Each returns false with *why (one line) when refused;
  // a refusal changes nothing but the refused count. Refused too: an input older than the previous
  // one of its stream (motion, WiFi, magnetometer, images; counted in out_of_order), and one far
  // behind the newest input (clock_jump_s), until clock_jump_confirm of them in a row re-base the
  // device clock (DeviceLocalizerOptions). Outputs (pose, belief, status, fix pose) carry the
  // device's clock of the time.
  bool AddStep(const StepInput& step, std::string* why);
  // The first message only sets the reference (no increment, returns true).
  bool AddOdometry(const OdometryInput& odometry, std::string* why);
  bool AddWifiScan(const core::WifiScan& scan, std::string* why);
  bool AddMagnetic(const core::MagneticSample& sample, std::string* why);
  // A scan instant whose WiFi is withheld (evaluation of an outage): the magnetic segment still
  // updates the filter.
  bool AddScanWithoutWifi(int64_t stamp_ns, std::string* why);
  // Applies every pending input with what is known now (the end of a replay).
  void Flush() { online_.Flush(); }
  // Called after every applied side-channel observation (OnlineLocalizer::SetObservationHook).
  void SetObservationHook(OnlineLocalizer::ObservationHook hook) { online_.SetObservationHook(std::move(hook)); }

  // An image stamped image_stamp_ns is available at the caller's time now_ns: a request when the
  // policy proposes nodes, no request is outstanding (or it timed out) and the image is newer
  // than the last one sent. The plan is recorded as the outstanding request.
  std::optional<MatchRequestPlan> PlanMatch(int64_t image_stamp_ns, int64_t now_ns);
  // The request could not be sent (a failed write): forget it, so the next image is planned.
  void CancelMatch(uint64_t request_id);
  // The matcher's answer to request `request_id`: on success the pose (world_from_camera, map
  // units) and its covariance in the estimator's order (rotation, centre). The fix attaches to
  // the requested node nearest to it (or the map's nearest node) that holds particles.
  // kRefused with *why when the answer is not for the outstanding request or no node takes the
  // fix; kNoPose when the matcher found none.
  enum class MatchOutcome { kApplied, kNoPose, kRefused };
  MatchOutcome AddMatchResult(uint64_t request_id, bool success, const core::Rigid3d& world_from_camera,
                              const core::Matrix6d& covariance, std::string* why);

  // True once when the filter has applied new input since the last call (publish then).
  bool TakeNewEstimate();
  // The estimate at the newest applied input, lifted to 6-DoF: position at the height of its
  // nearest node, rotation = the floor's up axis turned by the yaw, covariance = the published
  // x / y (OnlineLocalizer::PositionCovariance) and yaw variances, z / roll / pitch unknown (1e6).
  DevicePose Pose() const;
  // The last applied fix's pose as the matcher gave it (covariance reordered to ROS).
  const std::optional<DevicePose>& last_fix_pose() const { return last_fix_pose_; }
  DeviceBelief Belief() const;
  DeviceStatusReport Status() const;

  // Takes over `old`'s estimate (a localiser on the previous version of this map): its particles
  // (CarryParticles), the stamp it had applied and its newest fix, so the status goes on as it
  // was; and its device clock, so stamps stay on one timeline. Nothing when `old` had not started.
  // An outstanding match request of `old` is not carried (its answer is refused as unknown).
  // Returns how many particles moved to another node (their node is not in this map).
  size_t CarryFrom(const DeviceLocalizer& old);

  bool started() const { return online_.started(); }
  const OnlineLocalizer& online() const { return online_; }
  const DeviceMap& map() const { return map_; }
  const DeviceLocalizerOptions& options() const { return options_; }
  const DeviceStats& stats() const { return stats_; }
  // Sensor time of the newest input (for the status), on the filter's timeline.
  int64_t Now() const;
  // Filter timeline = device stamp + this (0 until the device clock jumps back).
  int64_t clock_offset_ns() const { return clock_offset_ns_; }

 private:
  enum Stream { kMotion, kWifi, kMagnetic, kImages, kNumStreams };
  bool Refuse(std::string* why, const std::string& what);
  // The device stamp of an input of `stream` on the filter's timeline; false (refused, *why)
  // when it is out of order within its stream or part of a backwards clock jump (re-basing once
  // the jump is confirmed).
  bool Timeline(Stream stream, int64_t device_ns, int64_t* timeline_ns, std::string* why);
  // An accepted input of `stream` at `timeline_ns`.
  void Seen(Stream stream, int64_t timeline_ns);

  const DeviceMap& map_;
  DeviceLocalizerOptions options_;
  OnlineLocalizer online_;
  DeviceStats stats_;
  int64_t published_stamp_ns_ = -1;
  std::optional<int64_t> prev_step_ns_;
  std::optional<double> prev_heading_;
  std::optional<OdometryInput> prev_odom_;
  struct Outstanding {
    uint64_t id = 0;
    int64_t sent_ns = 0;  // caller's clock
    int64_t image_stamp_ns = 0;   // filter timeline
    int64_t image_device_ns = 0;  // the device's stamp (the request's, the fix pose's)
    std::vector<uint32_t> map_node_ids;
  };
  std::optional<Outstanding> outstanding_;
  uint64_t next_request_id_ = 0;
  int64_t requested_image_ns_ = 0;
  std::optional<DevicePose> last_fix_pose_;
  // The device clock (Timeline): offset, newest timeline stamp, per-stream newest stamps, and the
  // run of inputs behind a suspected backwards jump.
  int64_t clock_offset_ns_ = 0;
  int64_t newest_ns_ = 0;
  int64_t stream_newest_ns_[kNumStreams] = {0, 0, 0, 0};
  int jump_run_ = 0;
  int64_t image_device_ns_ = -1, image_timeline_ns_ = 0;  // the image PlanMatch was last offered
  bool image_on_timeline_ = false;
  int64_t jump_first_device_ns_ = 0, jump_last_device_ns_ = 0;
};

}  // namespace emloc::localizer
