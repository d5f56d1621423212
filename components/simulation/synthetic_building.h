#pragma once

// A synthetic multi-floor building for the policy and scale experiments (SIMULATED data, never
// real): the map graph with wall points and SIFT-like descriptors, the side-channel fields (WiFi
// access points with log-distance path loss, a magnetic anomaly field) with node fingerprints,
// and query walks (PDR-like increments, WiFi scans, magnetic segments and, per frame, the
// projected visible points as 2D keypoints with descriptors, pixel noise and outliers; no images,
// so there is no feature extraction).
//
// Layout of one floor (floor coordinates x, y in metres, z up): `corridors_per_floor` parallel
// corridors along x, 12 m apart in y, walked as a serpentine (even corridors towards +x, odd
// towards -x) and joined at alternate ends by cross corridors along +y (11 nodes). A corridor is
// `sections_per_corridor` sections; a section is 8 corridor nodes 1 m apart, facing along the
// serpentine, plus a 6 m x 6 m room on its +y side with 4 nodes facing into the room (+y). Floors
// are 3.5 m apart. Nodes are numbered floor by floor in serpentine order (corridor c: its sections,
// each 8 corridor + 4 room nodes, then the cross corridor), and the map keeps the first
// `num_nodes` of them, so any count 1..10^6 works (the last floor is partial).
//
// Look-alike places: each section has one of `num_looks` appearances (a hash of its index). Node
// slot j of two sections with the same appearance shares `shared_fraction` of its points: same
// place relative to the camera (walls at the same distances) and the same descriptor prototype,
// each copy with its own descriptor noise. A query at one such node matches the other with many
// inliers and a pose at the wrong place, so the matcher is genuinely ambiguous. Cross-corridor
// nodes are unique.
//
// Points: node n owns points n * P .. n * P + P - 1 (P = points_per_node), each the intersection
// of a random pixel ray of the node's camera with the node's walls, floor or ceiling (depth capped
// at 8 m along a corridor); node n's visible points are exactly its own. Every quantity is a
// deterministic function of (options, index), so a point or a node is generated on its own and
// maps larger than memory stream to a file (WriteBuildingMap).
//
// The particle filter is planar: the filter's plane puts floor f at x offset f * (corridor length
// + 40 m), so nodes of different floors are never neighbours (walks stay on one floor).
//
// Frames: world z up, metres; cameras COLMAP (x right, y down, z forward), pinhole f = 500 px,
// 640 x 480, 1.6 m above the floor.
//
// Query walks come in two forms from the same draws: per frame the filter's inputs as the
// evaluation used to assemble them (increment, observation: `emloc_eval scale`, A2 / A3), and the
// raw inputs a device's sensors publish (a PDR step, a WiFi scan, magnetometer samples: what a
// replay feeds the shipped loop, components/replay).

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "components/core/camera.h"
#include "components/core/geometry.h"
#include "components/core/map.h"
#include "components/core/sensor_trace.h"
#include "components/localizer/device_localizer.h"
#include "components/localizer/localizer.h"
#include "components/localizer/svm_ranking.h"
#include "components/matcher/features.h"
#include "components/odometry/motion.h"

namespace emloc::simulation {

struct SyntheticBuildingOptions {
  uint32_t num_nodes = 1000;           // map nodes, 1..10^6
  uint64_t seed = 1;                   // every random quantity
  uint32_t corridors_per_floor = 4;    // >= 1
  uint32_t sections_per_corridor = 10; // >= 1
  uint32_t points_per_node = 64;       // P, 8..4096
  uint32_t num_looks = 6;              // section appearances (0: every section unique)
  double shared_fraction = 0.75;       // share of a look-alike node's points from the prototype
  int descriptor_noise = 10;           // map descriptor noise per entry (uniform +-, uint8 units)
  double ap_spacing_m = 15.0;          // access points on a grid with this spacing, per floor
  double tx_power_dbm = -35.0;         // RSSI at 1 m
  double path_loss_exponent = 2.5;     // log-distance path loss
  double floor_loss_db = 15.0;         // attenuation per floor between AP and receiver
  double detect_dbm = -85.0;           // weaker APs are not heard
  bool Check(std::string* error) const;
};

struct QueryWalkOptions {
  uint32_t num_frames = 100;           // frames (one per step); the walk may end earlier
  uint64_t seed = 2;                   // walk, noise and outliers
  double step_m = 0.7;                 // true step length
  double step_sigma_m = 0.05;          // PDR step length noise
  double heading_sigma_rad = 0.03;     // PDR heading change noise per step
  double absolute_heading_sigma_rad = 0.15;  // noise of the step's absolute map heading
  // Raw steps (QueryFrame::step) carry heading = truth + e, e an AR(1) error of stationary sigma
  // absolute_heading_sigma_rad whose step-to-step change has sigma heading_sigma_rad (a PDR
  // heading: gyro-smooth, compass-bounded); white when heading_sigma_rad >= sqrt 2 x the absolute.
  double room_visit_probability = 0.3; // chance of a detour into each passed room
  double rssi_noise_db = 3.0;          // per scan and AP
  double magnetic_noise_ut = 0.3;      // per magnetometer sample
  uint32_t magnetic_samples_per_step = 7;  // magnetometer samples per frame interval (>= 1; 10 per m at 0.7 m)
  double detection_probability = 0.85; // a visible point becomes a keypoint
  double pixel_noise_px = 1.0;         // keypoint position noise (sigma)
  int query_descriptor_noise = 10;     // descriptor noise of the query (uniform +-)
  double outlier_fraction = 0.3;       // extra random keypoints, relative to the inliers
  bool Check(std::string* error) const;
};

// One frame of a query walk.
struct QueryFrame {
  int64_t stamp_ns = 0;                      // the frame's (and its step's and scan's) stamp
  odometry::MotionIncrement increment;       // from the previous frame (zero for frame 0)
  localizer::SideChannelObservation observation;
  // Raw inputs (the same draws as increment / observation): the PDR step that ended at this frame
  // (length = the PDR distance of `increment`; frame 0: the step before the walk's first frame,
  // the walker was already walking; heading: map heading in world x-y, see QueryWalkOptions),
  // the WiFi scan whose RSSIs are observation.wifi's, and the magnetometer samples since the
  // previous frame (frame 0: one) whose magnitudes make observation.magnetic's track (field
  // along world z; only |B| is used).
  localizer::StepInput step;
  core::WifiScan wifi_scan;
  std::vector<core::MagneticSample> magnetic;
  matcher::QueryFeatures features;           // projected keypoints (no extraction)
  core::Rigid3d world_from_camera;           // ground truth
  Eigen::Vector2d planar_position_m = Eigen::Vector2d::Zero();  // ground truth, filter plane
  uint32_t nearest_node = 0;                 // same-facing node nearest to the truth (within 2 m)
  size_t num_true_keypoints = 0;             // keypoints that are projections of map points
};

class SyntheticBuilding {
 public:
  // Throws std::invalid_argument when options.Check() fails.
  explicit SyntheticBuilding(const SyntheticBuildingOptions& options);

  const SyntheticBuildingOptions& options() const { return options_; }
  uint32_t NumNodes() const { return options_.num_nodes; }
  uint64_t NumPoints() const { return uint64_t{options_.num_nodes} * options_.points_per_node; }
  uint32_t NodesPerFloor() const;
  uint32_t NumFloors() const;
  static core::Camera Camera();

  // Node `node` (0 <= node < NumNodes()) with its visible points, pose and frame data.
  core::Node MakeNode(uint32_t node) const;
  core::Point MakePoint(uint64_t point_id) const;
  // The node's side-channel fingerprint (noise-free WiFi mean, variance floor; magnetic segment
  // of the last 10 m walked towards the node along its facing direction, mean removed).
  core::Fingerprint MakeFingerprint(uint32_t node) const;
  // Appearance class of the node (-1: unique), and its floor.
  int LookOf(uint32_t node) const;
  uint32_t FloorOf(uint32_t node) const;
  // The node's camera centre in the filter plane.
  Eigen::Vector2d PlanarPosition(uint32_t node) const;

  // The whole map in memory (small maps; tests and `policy`).
  core::Map MakeMap() const;
  // The side-channel graph of the particle filter (positions, serpentine edges, fingerprints).
  localizer::LocalizerMap MakeLocalizerMap() const;
  // Training scans of A3: `per_node` noisy scans at every node.
  std::vector<localizer::SvmTrainingSample> MakeSvmSamples(int per_node, uint64_t seed) const;
  // A query walk along one floor's serpentine with detours into rooms.
  std::vector<QueryFrame> MakeWalk(const QueryWalkOptions& options) const;

 private:
  struct Slot;
  Slot SlotOf(uint32_t node) const;
  core::Rigid3d WorldFromCamera(const Slot& slot) const;
  std::vector<sidechannel::ApDistribution> WifiAt(uint32_t floor, const Eigen::Vector2d& xy,
                                                  double noise_db, uint64_t noise_key) const;
  double CorridorLength() const;

  SyntheticBuildingOptions options_;
};

// Streams the map of `building` to `path` (MapWriter; points are generated one at a time, never
// all held), in point blocks of 1024 points so a lazy reader loads one node cheaply. Returns
// false with *error on I/O failure.
bool WriteBuildingMap(const SyntheticBuilding& building, const std::filesystem::path& path,
                      std::string* error);

}  // namespace emloc::simulation
