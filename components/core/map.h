#pragma once

// The localisation graph (DESIGN.md, stage 1 step 5): nodes (one per registered frame, with the
// ids of the 3D points visible from it), points (position + one SIFT descriptor), directed edges
// between nodes (relative pose + information), and side-channel fingerprints (WiFi, magnetic,
// bag-of-words) attached to nodes and edges.
//
// Frames and units: `world` is the map frame; positions and translations are in map units, which
// are metres when MapMetadata::units == "m" and arbitrary (monocular SfM) when "unknown". Camera
// frames follow COLMAP (x right, y down, z forward). RSSI in dBm, magnetic field magnitude in
// microtesla, timestamps in nanoseconds since the Unix epoch.
//
// Ids are uint32, unique per entity type, and never kInvalidId. The Map owns all its data; it is a
// plain value type (copyable, comparable).

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include "emloc/core/camera.h"
#include "emloc/core/geometry.h"
#include "emloc/core/time.h"

namespace emloc::core {

constexpr uint32_t kInvalidId = 0xFFFFFFFFu;
constexpr size_t kSiftDescriptorSize = 128;
// Format version written by this build (the major version of the file layout). Version 2 added
// Provenance::dropped_cameras; version-1 files read with that list empty. Version 3 added
// MapMetadata::kind and fingerprint_settings; older files read as camera maps without settings.
// Version 4 added Fingerprint::source (measured or simulated), MapMetadata::scale_sigma and the
// odometry scale source; older files read with sources unknown and no scale uncertainty.
constexpr uint32_t kMapFormatVersion = 4;
// The oldest format version this build reads.
constexpr uint32_t kMinMapFormatVersion = 1;

using SiftDescriptor = std::array<uint8_t, kSiftDescriptorSize>;

enum class ScaleSource : int {
  kNone = 0,           // no metric scale (units "unknown")
  kKnownDistance = 1,  // a measured distance between two map points/frames
  kPdr = 2,            // pedestrian dead-reckoning step lengths
  kGroundTruth = 3,    // an external metric reference
  kOdometry = 4,       // a robot's wheel odometry over a recorded session (format version >= 4)
};

// "none", "known_distance", "pdr", "ground_truth", "odometry".
std::string ScaleSourceName(ScaleSource source);
std::optional<ScaleSource> ScaleSourceFromName(const std::string& name);

// A registered camera the map builder left out (mapping/camera_checks.h): no node, no observations.
struct DroppedCamera {
  std::string image_name;  // as the SfM model named it, "trace/frame.jpg"
  std::string reason;      // one line, e.g. "chain jump: 1.71 and 1.69 from ... (median step ...)"
  bool operator==(const DroppedCamera& o) const {
    return image_name == o.image_name && reason == o.reason;
  }
};

struct Provenance {
  std::string tool;                        // e.g. "emloc_map"
  std::string tool_version;                // e.g. "0.1.0"
  std::string command;                     // the command line that produced the map
  Timestamp created;                       // wall-clock creation time
  std::vector<std::string> source_traces;  // paths or names of the input traces
  std::vector<DroppedCamera> dropped_cameras;  // format version >= 2; empty in version-1 files
  bool operator==(const Provenance& o) const {
    return tool == o.tool && tool_version == o.tool_version && command == o.command &&
           created == o.created && source_traces == o.source_traces &&
           dropped_cameras == o.dropped_cameras;
  }
};

// What a map's nodes are (format version >= 3; older files are camera maps).
enum class MapKind : int {
  kCamera = 0,  // registered camera frames (SfM): node poses are camera poses, points to match
  // Radio-only (sidechannel::ToCoreMap): nodes along surveyed walks at (x, y, 0) in floor metres,
  // identity rotation, no image and no point; one placeholder camera. For devices without camera.
  kRadio = 1,
};
// "camera", "radio".
std::string MapKindName(MapKind kind);

// The settings a map's fingerprints were made with (format version >= 3), which a device must use
// for its own scans and segments to compare with them (sidechannel::WifiFingerprintOptions and
// MagneticSegmentOptions; core holds the numbers only).
struct FingerprintSettings {
  int64_t wifi_max_staleness_ns = 0;  // older scan entries are dropped
  double wifi_min_variance_db2 = 0.0;  // variance floor, > 0
  double wifi_min_rssi_dbm = 0.0;      // weaker readings are ignored
  double magnetic_length = 0.0;        // segment length (m), > 0
  double magnetic_spacing = 0.0;       // resampling step (m), > 0
  uint32_t magnetic_min_samples = 0;   // shorter segments are empty
  bool magnetic_subtract_mean = false;
  bool operator==(const FingerprintSettings& o) const {
    return wifi_max_staleness_ns == o.wifi_max_staleness_ns && wifi_min_variance_db2 == o.wifi_min_variance_db2 &&
           wifi_min_rssi_dbm == o.wifi_min_rssi_dbm && magnetic_length == o.magnetic_length &&
           magnetic_spacing == o.magnetic_spacing && magnetic_min_samples == o.magnetic_min_samples &&
           magnetic_subtract_mean == o.magnetic_subtract_mean;
  }
};

struct MapMetadata {
  // The version of the file the map was read from (kMinMapFormatVersion..kMapFormatVersion), or
  // kMapFormatVersion for a map made in memory. Writers always write kMapFormatVersion.
  uint32_t format_version = kMapFormatVersion;
  std::string units = "unknown";  // "m" or "unknown"
  // Free text stating the world frame, e.g. "world: z up, gravity aligned; camera: COLMAP".
  std::string frame_conventions;
  ScaleSource scale_source = ScaleSource::kNone;
  // Map units per SfM unit applied when the scale was fixed (1 when none was applied).
  double scale_factor = 1.0;
  // One standard deviation of scale_factor, same units, when the scale was estimated (a session's
  // odometry or steps; format version >= 4); 0: not estimated (exact, known or absent).
  double scale_sigma = 0.0;
  Provenance provenance;
  MapKind kind = MapKind::kCamera;                         // format version >= 3
  std::optional<FingerprintSettings> fingerprint_settings;  // format version >= 3; unset: not recorded
  bool operator==(const MapMetadata& o) const {
    return format_version == o.format_version && units == o.units &&
           frame_conventions == o.frame_conventions && scale_source == o.scale_source &&
           scale_factor == o.scale_factor && scale_sigma == o.scale_sigma && provenance == o.provenance && kind == o.kind &&
           fingerprint_settings == o.fingerprint_settings;
  }
};

// One mapper's walk: an ordered sequence of frames and sensor streams.
struct Trace {
  uint32_t trace_id = 0;
  std::string name;
  bool has_images = false;
  bool has_imu = false;
  bool has_wifi = false;
  bool has_magnetic = false;
  bool operator==(const Trace& o) const {
    return trace_id == o.trace_id && name == o.name && has_images == o.has_images &&
           has_imu == o.has_imu && has_wifi == o.has_wifi && has_magnetic == o.has_magnetic;
  }
};

// A connected SfM sub-model (COLMAP may split a scene into several).
struct Model {
  uint32_t model_id = 0;
  std::string name;
  bool operator==(const Model& o) const { return model_id == o.model_id && name == o.name; }
};

// One registered frame.
struct Node {
  uint32_t node_id = 0;
  uint32_t trace_id = 0;
  uint32_t frame_index = 0;  // position of the frame within its trace
  std::string image_name;    // relative to the trace's image directory; empty without an image
  Timestamp timestamp;
  uint32_t camera_id = 0;
  Rigid3d world_from_camera;
  std::vector<uint32_t> visible_point_ids;  // unique, each an existing Point
  uint32_t model_id = 0;
  bool operator==(const Node& o) const {
    return node_id == o.node_id && trace_id == o.trace_id && frame_index == o.frame_index &&
           image_name == o.image_name && timestamp == o.timestamp && camera_id == o.camera_id &&
           world_from_camera == o.world_from_camera && visible_point_ids == o.visible_point_ids &&
           model_id == o.model_id;
  }
};

struct Rgb {
  uint8_t r = 0, g = 0, b = 0;
  bool operator==(const Rgb& o) const { return r == o.r && g == o.g && b == o.b; }
};

struct Point {
  uint32_t point_id = 0;
  Eigen::Vector3d point_in_world = Eigen::Vector3d::Zero();
  SiftDescriptor descriptor{};
  uint32_t track_length = 0;  // number of images observing the point in SfM
  std::optional<Rgb> rgb;
  bool operator==(const Point& o) const {
    return point_id == o.point_id && point_in_world == o.point_in_world &&
           descriptor == o.descriptor && track_length == o.track_length && rgb == o.rgb;
  }
};

enum class EdgeKind : int {
  kOdometry = 0,    // consecutive frames of one trace
  kCoLocation = 1,  // side-channel similarity across traces (paper eq. 1)
  kLoop = 2,        // visual loop closure
};
std::string EdgeKindName(EdgeKind kind);

// Directed edge from_node -> to_node. Its side-channel distributions are the Fingerprints with
// owner kEdge and owner_id == edge_id.
struct Edge {
  uint32_t edge_id = 0;
  uint32_t from_node_id = 0;
  uint32_t to_node_id = 0;
  // Pose of the `to` camera in the `from` camera frame.
  Rigid3d from_from_to;
  // Information (inverse covariance) of from_from_to, order (rotation xyz [rad], translation xyz),
  // symmetric with a non-negative diagonal.
  Matrix6d information = Matrix6d::Identity();
  EdgeKind kind = EdgeKind::kOdometry;
  bool operator==(const Edge& o) const {
    return edge_id == o.edge_id && from_node_id == o.from_node_id && to_node_id == o.to_node_id &&
           from_from_to == o.from_from_to && information == o.information && kind == o.kind;
  }
};

// One access point as seen at a node or along an edge.
struct WifiMeasurement {
  uint64_t mac = 0;            // 48-bit BSSID, see MacFromString
  float mean_rssi_dbm = 0.0f;  // dBm
  float std_rssi_dbm = 0.0f;   // dBm, >= 0
  uint32_t count = 0;          // scans aggregated
  bool operator==(const WifiMeasurement& o) const {
    return mac == o.mac && mean_rssi_dbm == o.mean_rssi_dbm && std_rssi_dbm == o.std_rssi_dbm &&
           count == o.count;
  }
};

// Parses "aa:bb:cc:dd:ee:ff" (or '-' separated); nullopt when malformed.
std::optional<uint64_t> MacFromString(const std::string& text);
// Lower-case "aa:bb:cc:dd:ee:ff".
std::string MacToString(uint64_t mac);

// Geomagnetic magnitude sequence, for DTW matching.
struct MagneticSequence {
  std::vector<float> magnitudes_ut;  // microtesla
  double sample_spacing = 0.0;       // map units between consecutive samples along the path
  bool operator==(const MagneticSequence& o) const {
    return magnitudes_ut == o.magnitudes_ut && sample_spacing == o.sample_spacing;
  }
};

struct BowEntry {
  uint32_t word_id = 0;
  float weight = 0.0f;
  bool operator==(const BowEntry& o) const { return word_id == o.word_id && weight == o.weight; }
};

enum class FingerprintOwner : int { kNode = 0, kEdge = 1 };

// Where a fingerprint's WiFi and magnetic parts come from (format version >= 4; older files:
// unknown).
enum class FingerprintSource : int {
  kUnknown = 0,
  kSimulated = 1,  // emloc::simulation's SIMULATED side channels
  kMeasured = 2,   // a recorded session's scans and magnetometer samples, placed on the cameras
};
// "unknown", "simulated", "measured".
std::string FingerprintSourceName(FingerprintSource source);

// The side channels observed at one node or along one edge.
struct Fingerprint {
  FingerprintOwner owner = FingerprintOwner::kNode;
  uint32_t owner_id = 0;
  std::vector<WifiMeasurement> wifi;  // unique MACs
  MagneticSequence magnetic;
  std::vector<BowEntry> bow;  // sparse histogram, strictly increasing word ids
  FingerprintSource source = FingerprintSource::kUnknown;  // of wifi and magnetic
  bool operator==(const Fingerprint& o) const {
    return owner == o.owner && owner_id == o.owner_id && wifi == o.wifi && magnetic == o.magnetic &&
           bow == o.bow && source == o.source;
  }
};

struct MapLookup;

struct Map {
  MapMetadata metadata;
  std::vector<Camera> cameras;
  std::vector<Trace> traces;
  std::vector<Model> models;
  std::vector<Node> nodes;
  std::vector<Point> points;
  std::vector<Edge> edges;
  std::vector<Fingerprint> fingerprints;

  // Checks everything a reader relies on: ids unique and != kInvalidId, every reference (trace,
  // camera, model, visible point, edge endpoint, fingerprint owner) exists, all values finite,
  // unit quaternions, valid cameras, sensible units and scale. First problem goes to *error.
  bool Validate(std::string* error) const;
  // The same with a lookup built from this map (saves rebuilding it for large maps).
  bool Validate(const MapLookup& lookup, std::string* error) const;

  // Linear-time lookups (build a MapLookup for repeated queries). nullptr when absent.
  const Node* FindNode(uint32_t node_id) const;
  const Point* FindPoint(uint32_t point_id) const;

  bool operator==(const Map& o) const {
    return metadata == o.metadata && cameras == o.cameras && traces == o.traces &&
           models == o.models && nodes == o.nodes && points == o.points && edges == o.edges &&
           fingerprints == o.fingerprints;
  }
  bool operator!=(const Map& o) const { return !(*this == o); }
};

// Id -> position maps of a Map (valid while the map's vectors are not resized).
struct MapLookup {
  explicit MapLookup(const Map& map);
  std::unordered_map<uint32_t, size_t> cameras, traces, models, nodes, points, edges;
};

// Checks of single entities, shared by Map::Validate and the map reader (which reports them
// with the chunk they came from). Each writes "node 12: ..." style messages.
bool ValidateMetadata(const MapMetadata& metadata, std::string* error);
bool ValidateNodeLocal(const Node& node, std::string* error);
bool ValidatePointLocal(const Point& point, std::string* error);
bool ValidateEdgeLocal(const Edge& edge, std::string* error);
bool ValidateFingerprintLocal(const Fingerprint& fingerprint, std::string* error);
// References of a node (trace, camera, model, visible points) against a lookup.
bool ValidateNodeReferences(const Node& node, const MapLookup& lookup, std::string* error);
bool ValidateEdgeReferences(const Edge& edge, const MapLookup& lookup, std::string* error);
bool ValidateFingerprintReferences(const Fingerprint& fingerprint, const MapLookup& lookup,
                                   std::string* error);

// Counts and statistics of a map (from memory, or from a file's header and index).
struct MapSummary {
  uint32_t format_version = kMapFormatVersion;
  MapKind kind = MapKind::kCamera;
  std::string units;
  ScaleSource scale_source = ScaleSource::kNone;
  double scale_factor = 1.0;
  double scale_sigma = 0.0;
  uint64_t num_cameras = 0;
  uint64_t num_nodes = 0;
  uint64_t num_points = 0;
  uint64_t num_edges = 0;
  uint64_t num_fingerprints = 0;
  // Fingerprints per FingerprintSource (unknown, simulated, measured); unset when only the header
  // was read (MapReader::Summary: the counts need the fingerprint chunks).
  std::optional<std::array<uint64_t, 3>> fingerprints_by_source;
  uint64_t num_traces = 0;
  uint64_t num_models = 0;
  uint64_t num_bytes = 0;  // file size; 0 for a map summarised in memory
  double mean_visible_points_per_node = 0.0;
};

MapSummary Summarize(const Map& map);
// Fingerprints per FingerprintSource, as MapSummary::fingerprints_by_source.
std::array<uint64_t, 3> CountFingerprintSources(const std::vector<Fingerprint>& fingerprints);

// Removes the nodes whose ids are in `node_ids`, with the edges that touch them and the
// fingerprints of those nodes and edges (points stay: other nodes may see them). A map that was
// valid stays valid. Returns how many nodes were removed.
size_t RemoveNodes(Map* map, const std::unordered_set<uint32_t>& node_ids);

}  // namespace emloc::core
