#pragma once

// Measured side-channel fingerprints of a recorded mapping session: the session's WiFi scans and
// magnetometer samples placed on its SfM camera trajectory by time stamp and attached to the map
// nodes (core::Fingerprint: per-AP mean / std / count of RSSI, |B| sequence along the path), as
// simulation::AttachSimulatedFingerprints makes SIMULATED ones, but from the sensors. No DDS.
//
// Inputs: the session's registered frames (map node id + capture stamp, e.g. from an image file
// named <stamp_ns>.jpg, NodeStampsFromImageNames), the map (their camera poses, world units), the
// floor frame (core::HorizontalFrame: floor metres through metres_per_unit, e.g. from
// FitScaleToOdometry / FitScaleToSteps on the same frames, session_scale.h) and the session's
// trace (core::SensorTrace, same clock as the frames).
//
// Method:
//  1. The frames are sorted by stamp; their camera centres in floor metres form the trajectory
//     (2D: x, y on the floor). The distance along the walk is the cumulative floor length of the
//     polyline through them (a hole, below, counts its chord).
//  2. A scan or magnetometer sample at stamp t is placed between the frames i, i+1 with
//     t_i <= t < t_{i+1} by linear interpolation of the floor position and of the distance,
//     u = (t - t_i) / (t_{i+1} - t_i); exactly at a frame's stamp it is at that frame. It is not
//     placed (counted by reason) before the first or after the last frame, or when t_{i+1} - t_i
//     exceeds max_interpolation_gap_s: SfM did not register the stretch between (a hole), and
//     the chord across it may cut a corner the device walked round. A hole of at most
//     max_bridged_gap_s is bridged when the trace has wheel odometry covering it: the odometry
//     positions between t_i and t_{i+1}, by the 2D similarity that takes the odometry's positions
//     at t_i and t_{i+1} onto the two frames, place the stamp, and the distance grows by the
//     odometry's path length times that similarity's scale (counted: holes_bridged). A trace
//     without odometry is bridged the same way along its PDR track when bridge_pdr is set.
//  3. WiFi: a reading is kept when it is finite, >= wifi.min_rssi_dbm and fresh (last_seen_ns no
//     more than wifi.max_staleness_ns before its scan: older ones are the phone's cached entries),
//     the same rules sidechannel::BuildWifiFingerprint applies to a query. A placed scan with
//     kept readings goes to every node within attach_radius_m of its place (floor metres), or,
//     when none is that close, to the nearest node if it lies within max_attach_distance_m.
//     Per node and AP: mean and (population) std of the attached readings in dBm, count = scans.
//     Candidate nodes are the session's frames (the nodes given), whichever pass they belong
//     to: a corridor walked twice gives its nodes the scans of both passes.
//  4. Magnetic: |B| (microtesla) of each placed sample against the distance along the walk, one
//     sidechannel::MagneticTrack per registered stretch between holes (a segment never spans a
//     hole, whose chord is not the walked distance), and sidechannel::ExtractMagneticSegment at
//     each node's distance with the query's segment options; sample_spacing in map units
//     (spacing / frame.metres_per_unit), as the simulated fingerprints have it.
//
// What this does not model: a clock offset between camera and sensors (a constant offset moves
// every placement along the path by speed * offset), and SfM pose errors (taken as the truth).
//
// Failure model: bad options throw std::invalid_argument (a caller's bug). Bad data returns
// nullopt with a one-line *error: no frames, a frame without a stamp (<= 0), a node id twice or
// not in the map, two frames at one stamp, a non-finite node pose or floor frame, scans or
// magnetometer samples whose stamps do not strictly increase. Non-finite readings (RSSI, field
// vector) are dropped and counted, as a sensor's glitch, not the caller's.

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "emloc/core/horizontal_frame.h"
#include "emloc/core/map.h"
#include "emloc/core/sensor_trace.h"
#include "emloc/mapping/session_scale.h"
#include "emloc/odometry/pdr.h"
#include "emloc/sidechannel/magnetic.h"
#include "emloc/sidechannel/wifi.h"

namespace emloc::mapping {

// A registered frame of the session: its map node and its capture stamp (the trace's clock).
struct NodeStamp {
  uint32_t node_id = core::kInvalidId;
  int64_t stamp_ns = 0;  // > 0; 0: no stamp
};

// The stamp of an image named "<stamp_ns>.<ext>" (any folders before it): the file name's stem
// as a positive decimal int64; nullopt when the stem is anything else ("frame00001").
std::optional<int64_t> StampFromImageName(const std::string& image_name);

// The nodes' stamps from their image names, in the nodes' order. False with *error naming the
// first node whose image name carries no stamp.
bool NodeStampsFromImageNames(const std::vector<core::Node>& nodes, std::vector<NodeStamp>* stamps,
                              std::string* error);

// The frames as stamped camera centres in map units (world_from_camera.translation), sorted by
// stamp: the input of FitScaleToOdometry / FitScaleToSteps, to get the floor frame's scale from
// the same frames. nullopt with *error for the bad data listed in the file comment.
std::optional<std::vector<StampedCameraCentre>> SessionCameraCentres(const core::Map& map,
                                                                     const std::vector<NodeStamp>& frames,
                                                                     std::string* error);

struct SessionFingerprintOptions {
  // Consecutive frames further apart in time are a registration hole: nothing between them is
  // placed. 1 s: a session's frames are a few per second, so 1 s is several frames missing, not
  // a frame interval; at 1.4 m/s (a brisk walk) the chord spans at most 1.4 m, and a right-angle
  // corner in its middle puts it at most 0.35 * 1.4 = 0.5 m from the walked path and 0.4 m
  // shorter than it: within one magnetic resampling step (0.5 m) and a third of the attach
  // radius.
  double max_interpolation_gap_s = 1.0;
  // A longer hole is bridged along the session's own wheel odometry when the trace has it
  // (a robot): the odometry path between the hole's two frames, moved, rotated and scaled so that
  // its ends land on them, places what lies between (the walked shape, corners included, instead
  // of the chord). Up to this long: over 10 s the odometry's heading drifts by a few degrees
  // (the simulator's robot: 0.02 rad per metre at 0.8 m/s), and the end fit removes the offset,
  // the rotation and the scale, so the bridge stays within a few centimetres of the walked path.
  // A robot's frames in a stretch SfM did not register are the common case (18 of 38 scans of
  // a corridor session fell in holes of 1-4 s before bridging). 0: no bridging.
  double max_bridged_gap_s = 10.0;
  // A bridge needs the odometry's and the frames' chords across the hole to agree within this
  // fraction (the map is scaled to the odometry, so they should): otherwise one of the two frames
  // or the odometry is off, and the stretch stays a hole.
  double bridge_length_tolerance = 0.25;
  // A walker (a trace without wheel odometry) is bridged along its PDR track instead: the
  // cumulative step displacements of odometry::RunPdr with these options on the trace's IMU, at
  // the steps' stamps. Unset: a walker's holes are not bridged. The build sets the session's PDR
  // (MappingPipelineOptions::session_pdr, the step-length model calibrated on ILC by default).
  std::optional<odometry::PdrOptions> bridge_pdr;
  // A scan goes to every node within this distance of its place (floor metres). Scans come every
  // ~2.1 s (ILC's median), 2.1-3 m apart at 1-1.4 m/s: half of the longer spacing reaches every
  // node of a walked pass from its nearest scan, and within 1.5 m of an AP 10 m away the mean
  // RSSI moves by about 1 dB (path-loss exponent ~1.5), less than one scan's noise (~2 dB).
  double attach_radius_m = 1.5;
  // A scan with no node within attach_radius_m goes to the nearest node if it is this close. A
  // placed scan lies between two frames, so this only happens where the nodes are sparse in space
  // (a fast stretch, or only some frames given). 3 m, one scan spacing: farther away a scan
  // describes another place (indoor RSSI decorrelates over a few metres), and it is dropped.
  double max_attach_distance_m = 3.0;
  // Fresh-reading rules: the query's (max_staleness_ns 3 s, min_rssi_dbm -100 dBm), so the map's
  // fingerprints and a device's scans drop the same entries. min_variance_db2 is not applied here
  // (the stored std is the measured one; the query side floors the variance) but is recorded by
  // Settings().
  sidechannel::WifiFingerprintOptions wifi;
  // The query's segment options (10 m, 0.5 m spacing, mean subtracted), so map and query
  // sequences compare sample for sample.
  sidechannel::MagneticSegmentOptions magnetic;

  bool Check(std::string* error) const;
  // The settings to record in the map's metadata (core::MapMetadata::fingerprint_settings).
  core::FingerprintSettings Settings() const;
};

// A placed WiFi scan, for evaluation against ground truth.
struct PlacedScan {
  int64_t stamp_ns = 0;
  Eigen::Vector2d position_m = Eigen::Vector2d::Zero();  // floor metres
  double distance_m = 0.0;                               // along the walk (method step 1)
  size_t readings = 0;                 // readings kept (fresh, finite, strong enough, one per AP)
  std::vector<uint32_t> node_ids;      // the nodes it was attached to (empty: it was not)
};

struct SessionFingerprintStats {
  size_t frames = 0;  // registered frames given
  size_t holes = 0;   // consecutive frame pairs more than max_interpolation_gap_s apart, not bridged
  size_t holes_bridged = 0;  // such pairs bridged along the odometry
  size_t scans_bridged = 0;  // scans placed on a bridge (counted in scans_placed too)
  // WiFi scans: scans = placed + outside_span + in_hole; placed = attached + too_far + no_reading.
  size_t scans = 0;
  size_t scans_placed = 0;
  size_t scans_attached = 0;      // placed and given to at least one node
  size_t scans_outside_span = 0;  // before the first or after the last frame
  size_t scans_in_hole = 0;       // inside a registration hole
  size_t scans_too_far = 0;       // placed, kept readings, no node within max_attach_distance_m
  size_t scans_no_reading = 0;    // placed, but no reading was kept
  // Readings of the placed scans: kept + stale + weak + duplicate.
  size_t readings_kept = 0;
  size_t readings_stale = 0;      // last_seen more than wifi.max_staleness_ns before the scan
  size_t readings_weak = 0;       // below wifi.min_rssi_dbm or not finite
  size_t readings_duplicate = 0;  // an AP twice in one scan: the freshest (then first) is kept
  // Magnetometer: samples = placed + outside_span + in_hole + not_finite.
  size_t magnetic_samples = 0;
  size_t magnetic_placed = 0;
  size_t magnetic_outside_span = 0;
  size_t magnetic_in_hole = 0;
  size_t magnetic_not_finite = 0;
  size_t nodes_with_wifi = 0;
  size_t nodes_with_magnetic = 0;
};

struct SessionFingerprints {
  // One per node that got WiFi or magnetic data, sorted by node id; owner kNode, no bag of words.
  std::vector<core::Fingerprint> fingerprints;
  std::vector<PlacedScan> placed_scans;  // every placed scan, in time order
  SessionFingerprintStats stats;
};

// The session's fingerprints (file comment). Throws std::invalid_argument when options.Check()
// fails; nullopt with *error for bad data.
std::optional<SessionFingerprints> FingerprintsFromSession(const core::Map& map, const core::HorizontalFrame& frame,
                                                           const std::vector<NodeStamp>& frames,
                                                           const core::SensorTrace& trace,
                                                           const SessionFingerprintOptions& options,
                                                           std::string* error);

}  // namespace emloc::mapping
