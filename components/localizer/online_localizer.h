#pragma once

// The online loop around the particle filter: timestamped inputs in (motion increments, WiFi
// scans, magnetometer samples, 6-DoF fixes), estimates, proposals and a device status out. The
// live `localizer` component and `emloc_eval sidechannel` (offline replay of ILC test walks) both
// drive the filter through this class, so the two cannot drift apart.
//
// Observation assembly (as the offline evaluation defined it, tools/eval/eval_sidechannel.h):
//  - one WiFi scan = one fingerprint of that scan alone (sidechannel::BuildWifiFingerprint:
//    stale cached entries older than max_staleness_ns and readings below min_rssi_dbm dropped);
//  - its magnetic part is the |B| segment walked before the scan, resampled over the distance
//    walked by the motion increments (no ground truth): a magnetometer sample gets the walked
//    distance interpolated between the increments around its stamp.
// Because the segment ends at the walked distance at the scan and the resampling averages half a
// spacing past it, a scan is applied once the motion has gone half a spacing past it, or once an
// input is `max_scan_wait_s` newer than the scan (standing still), or at Flush(). Motion
// increments later than a pending scan wait behind it, so the filter sees every input in stamp
// order (its state lags the newest step by at most that wait).
// The filter starts at the first scan whose observation holds data (InitFromObservation, yaw
// around the newest PDR heading); earlier increments only record the heading.
//
// Status (LocalizationStatus): localized while the newest accepted fix is at most fix_valid_s old;
// otherwise lost before the start or while the filter reports lost; otherwise coarse.
//
// Not thread-safe: one caller (the component serialises its callbacks).

#include <cstdint>
#include <deque>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "emloc/core/geometry.h"
#include "emloc/core/horizontal_frame.h"
#include "emloc/localizer/localizer.h"
#include "emloc/odometry/motion.h"
#include "emloc/core/sensor_trace.h"
#include "emloc/sidechannel/magnetic.h"
#include "emloc/sidechannel/wifi.h"

namespace emloc::localizer {

// A 6-DoF fix in the planar filter's terms.
struct PlanarFix {
  odometry::Pose2 node_from_device;  // offset from the node (floor axes, metres), camera heading
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Identity();  // (x, y, yaw)
};

// Converts a matcher pose (world_from_camera in map units, covariance in the matcher's order:
// rotation xyz [rad] in world, camera centre xyz [map units]; all zero = unknown) into the filter's
// ApplyFix arguments for a node at `node_position_m` (floor metres), through `frame`. Position:
// the camera centre; yaw: the viewing direction projected on the floor; covariance: the position
// block rotated into the floor and scaled to metres, the yaw variance about the up axis, floored
// at 5 cm / 1 deg. False with *error on a non-finite or non-unit pose or a bad covariance.
bool FixInNodeFrame(const core::HorizontalFrame& frame, const Eigen::Vector2d& node_position_m,
                    const core::Rigid3d& world_from_camera, const core::Matrix6d& covariance, PlanarFix* fix,
                    std::string* error);

struct OnlineLocalizerOptions {
  LocalizerOptions filter;                          // the particle filter
  sidechannel::WifiFingerprintOptions wifi;         // per-scan fingerprint (stale entries, floor)
  sidechannel::MagneticSegmentOptions magnetic;     // query segment (length, spacing)
  bool use_magnetic = true;                         // false: WiFi only
  double max_scan_wait_s = 3.0;                     // longest wait of a scan for the motion to pass it
  size_t max_scan_readings = 1024;                  // larger scans are rejected (emloc.idl bound)
  double fix_valid_s = 5.0;                         // status stays localized this long after a fix
  // Added in quadrature to x and y of PositionCovariance() while no fix is valid: the error of the
  // fingerprints that the particle mixture does not see (it treats successive scans as independent
  // and shrinks below the error). 2.5 m by emloc_eval sidechannel's covariance_consistency on ILC
  // site1/F3 and site2/F1 (components/localizer/README.md, "Published covariance"); 0: the mixture.
  double coarse_sigma_floor_m = 2.5;
  double max_fix_delay_s = 10.0;                    // older fixes are refused (the motion history kept)
  size_t max_pending = 4096;                        // queued inputs beyond this are applied at once
  // Forget the walked distance and magnetic samples no input can still reach (older than
  // max_scan_wait_s before the newest input and than everything queued, and the magnetic track
  // a segment length behind that), so a device that runs for days holds minutes of history.
  // The results are the same either way; false keeps everything (tests compare the two).
  bool trim_history = true;
  bool Check(std::string* error) const;
};

enum class DeviceStatus { kLost = 0, kCoarse = 1, kLocalized = 2 };  // = emloc.idl kStatus*
const char* DeviceStatusName(DeviceStatus status);  // "lost", "coarse", "localized"

struct OnlineStats {
  size_t motions = 0, scans = 0, magnetic = 0;  // accepted inputs
  size_t rejected = 0;                          // inputs refused (see the Add* comments)
  size_t observations = 0;                      // side-channel updates applied (incl. the init)
  size_t fixes_applied = 0, fixes_without_particles = 0;
  size_t fix_motions_carried = 0;  // increments the last applied fix was carried over
  uint32_t last_fix_node = 0;      // the node the last applied fix updated
};

class OnlineLocalizer {
 public:
  // Called after every applied observation with it and the filter (evaluation records here).
  using ObservationHook = std::function<void(const SideChannelObservation&, const Localizer&)>;

  // `map` must outlive this object. Throws std::invalid_argument when options.Check() fails.
  OnlineLocalizer(const LocalizerMap& map, const OnlineLocalizerOptions& options);

  // Each Add returns false with *why (one line) and changes nothing when the input is refused:
  // non-finite values, a stamp more than max_scan_wait_s older than the newest input, a WiFi scan
  // without readings or with more than max_scan_readings.
  bool AddMotion(const odometry::MotionIncrement& increment, std::string* why);
  bool AddWifiScan(const core::WifiScan& scan, std::string* why);
  // A scan instant whose WiFi is withheld (evaluation of a WiFi outage): the magnetic segment
  // still updates the filter.
  bool AddScanWithoutWifi(int64_t stamp_ns, std::string* why);
  bool AddMagnetic(const core::MagneticSample& sample, std::string* why);
  // A matched 6-DoF pose (FixInNodeFrame) at filter node `node`, stamped when the image was taken.
  // The filter has moved on while the matcher worked: the fix is first carried over the motion
  // applied since stamp_ns (the part of an increment after it, pro rata; MoveState, the filter's
  // motion model, so the covariance grows as the particles' does), then applied to the particles
  // of the node nearest the carried pose that has particles, among the map's nearest node to
  // that pose, `node`, and their neighbours.
  // False when refused (bad node, before the start, more than max_fix_delay_s older than the
  // newest applied input) or when no particle sits at those nodes (counted in stats).
  bool AddFix(int64_t stamp_ns, uint32_t node, const PlanarFix& fix, std::string* why);
  // Applies every pending input with what is known now (end of a replay).
  void Flush();
  // Starts (or restarts) the filter from `particles` as of `applied_stamp_ns`, with the newest fix
  // at `last_fix_ns` (its status then holds as it did): how a device carries its estimate to a new
  // version of its map (DeviceLocalizer::CarryFrom, on a fresh OnlineLocalizer over the new map).
  // Throws std::invalid_argument as Localizer::SetParticles.
  void Seed(std::vector<Particle> particles, int64_t applied_stamp_ns, std::optional<int64_t> last_fix_ns);

  void SetObservationHook(ObservationHook hook) { hook_ = std::move(hook); }

  bool started() const { return started_; }
  const Localizer& filter() const { return filter_; }
  // filter().Estimate(top_k), computed once per filter revision (for at least kCachedTopK top
  // nodes; the greedy picks of a smaller k are a prefix of those) and copied after: a component
  // reads it for the pose, the belief, the proposal and the status of each input. The cache makes
  // Estimate, Propose and Status unsafe to call from two threads at once (the component holds
  // its mutex around every call).
  LocalizerEstimate Estimate(size_t top_k) const;
  static constexpr size_t kCachedTopK = 16;
  // Policy (Alg. 1): empty before the start or when N_eff is too low.
  std::vector<NodeBelief> Propose(size_t k) const;
  DeviceStatus Status(int64_t now_ns) const;
  // The covariance to publish with `estimate` at now_ns: the mixture's, plus
  // coarse_sigma_floor_m^2 on x and y unless a fix is valid then (status localized).
  Eigen::Matrix3d PositionCovariance(const LocalizerEstimate& estimate, int64_t now_ns) const;
  std::optional<int64_t> last_fix_ns() const { return last_fix_ns_; }
  // Stamp of the newest input applied to the filter (0 before any).
  int64_t applied_stamp_ns() const { return applied_stamp_ns_; }
  const OnlineStats& stats() const { return stats_; }
  const OnlineLocalizerOptions& options() const { return options_; }
  // Entries of the walked-distance and magnetic histories held now (bounded with trim_history).
  size_t history_size() const { return walk_t_.size() + track_.axis.size() + unplaced_.size(); }

 private:
  struct Pending {
    int64_t stamp_ns = 0;
    bool is_scan = false;
    odometry::MotionIncrement increment;  // motion
    std::optional<sidechannel::WifiFingerprint> wifi;  // scans (none when withheld)
  };
  bool Accept(int64_t stamp_ns, std::string* why);
  void Enqueue(Pending p);
  bool FixValid(int64_t now_ns) const;  // a fix at most fix_valid_s old
  void Release(bool flush);
  void Apply(const Pending& p);
  double WalkedAt(int64_t stamp_ns) const;  // walked distance, interpolated between increments
  void PlaceMagnetic();                     // gives buffered samples their walked distance
  void TrimHistory();                       // drops what no later input can reach (trim_history)

  const LocalizerMap& map_;
  OnlineLocalizerOptions options_;
  Localizer filter_;
  bool started_ = false;
  std::optional<double> heading_rad_;      // newest PDR map heading
  std::deque<Pending> pending_;            // stamp order
  int64_t newest_ns_ = 0;                  // newest input stamp
  int64_t applied_stamp_ns_ = 0;
  // Walked distance at the end of every accepted increment (known once it arrives).
  std::vector<int64_t> walk_t_;
  std::vector<double> walk_d_;
  sidechannel::MagneticTrack track_;                 // placed samples (axis = walked distance)
  std::vector<std::pair<int64_t, float>> unplaced_;  // |B| samples newer than the newest increment
  std::optional<int64_t> last_fix_ns_;
  std::deque<odometry::MotionIncrement> applied_motion_;  // the last max_fix_delay_s applied (AddFix)
  // Estimate cache (Estimate()): valid for cache_revision_ and up to cache_.top_nodes' size or
  // cache_top_k_ picks, whichever the computation asked for.
  mutable std::optional<uint64_t> cache_revision_;
  mutable size_t cache_top_k_ = 0;
  mutable LocalizerEstimate cache_;
  OnlineStats stats_;
  ObservationHook hook_;
};

}  // namespace emloc::localizer
