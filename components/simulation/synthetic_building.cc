#include "emloc/simulation/synthetic_building.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>

#include "emloc/core/map_io.h"
#include "emloc/sidechannel/magnetic.h"

namespace emloc::simulation {
namespace {

constexpr uint32_t kCameraId = 1;
constexpr uint64_t kWidth = 640, kHeight = 480;
constexpr double kFocal = 500.0;
constexpr double kCameraHeightM = 1.6;
constexpr double kCeilingAboveCameraM = 1.0;
constexpr double kFloorHeightM = 3.5;
constexpr double kCorridorSpacingM = 12.0;
constexpr double kCorridorHalfWidthM = 1.0;
constexpr double kMaxDepthM = 8.0;
constexpr double kRoomHalfSizeM = 3.0;
constexpr double kRoomDepthM = 7.0;  // room far wall, from the corridor centre line
constexpr double kFloorGapM = 40.0;  // between floors in the filter plane
constexpr uint32_t kSectionCorridorNodes = 8, kSectionNodes = 12, kCrossNodes = 11;
constexpr double kMagneticLengthM = 10.0, kMagneticSpacingM = 0.5;
constexpr int64_t kStartNs = 1765584000LL * 1000000000LL;
constexpr int64_t kFramePeriodNs = 550000000LL;
constexpr double kPi = 3.14159265358979323846;
constexpr uint32_t kPointsPerBlock = 1024;

// SplitMix64 (Steele et al. 2014): the state comes from (seed, stream, index), so every point
// and node is generated on its own.
class SplitMix64 {
 public:
  SplitMix64(uint64_t seed, uint64_t stream, uint64_t index)
      : state_(Mix(seed ^ Mix(stream * 0xD1B54A32D192ED03ull)) ^ (index * 0x9E3779B97F4A7C15ull)) {}
  uint64_t Next() {
    state_ += 0x9E3779B97F4A7C15ull;
    return Mix(state_);
  }
  double Uniform() { return static_cast<double>(Next() >> 11) * (1.0 / 9007199254740992.0); }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }

 private:
  static uint64_t Mix(uint64_t z) {
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  uint64_t state_;
};

enum Stream : uint64_t { kPointStream = 11, kPrototypeStream = 12, kLookStream = 13, kScanStream = 14 };

std::invalid_argument Invalid(const std::string& what) {
  return std::invalid_argument(std::string(__FILE__) + ": " + what);
}

double Magnetic(uint32_t floor, double x, double y) {
  // A smooth indoor anomaly (steel, wiring) on top of a ~48 uT Earth field, different per floor.
  return 48.0 + 5.0 * std::sin(0.55 * x + 1.3 * floor) + 3.0 * std::cos(0.8 * y + 0.4 * x) +
         2.0 * std::sin(0.23 * (x - y) + floor);
}

std::vector<float> MagneticSegmentEndingAt(uint32_t floor, const Eigen::Vector2d& xy, double yaw) {
  const int n = static_cast<int>(kMagneticLengthM / kMagneticSpacingM);
  std::vector<float> out;
  double mean = 0.0;
  for (int i = n - 1; i >= 0; --i) {
    const double s = i * kMagneticSpacingM;
    const double b = Magnetic(floor, xy.x() - s * std::cos(yaw), xy.y() - s * std::sin(yaw));
    out.push_back(static_cast<float>(b));
    mean += b;
  }
  mean /= n;
  for (float& v : out) v = static_cast<float>(v - mean);
  return out;
}

}  // namespace

// Where a node sits: floor, corridor, kind, pose in floor coordinates and the walls around it
// (distances from the camera in its local frame: forward, left, right, below, above).
struct SyntheticBuilding::Slot {
  uint32_t floor = 0, corridor = 0, section = 0, index = 0;  // index: 0..11 in a section, 0..10 cross
  bool cross = false;
  Eigen::Vector2d xy = Eigen::Vector2d::Zero();
  double yaw = 0.0;
  double forward = kMaxDepthM, left = kCorridorHalfWidthM, right = kCorridorHalfWidthM;
};

bool SyntheticBuildingOptions::Check(std::string* error) const {
  auto fail = [&](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  if (num_nodes < 1 || num_nodes > 1000000) return fail("num_nodes must be in [1, 1000000]");
  if (corridors_per_floor < 1 || corridors_per_floor > 100) return fail("corridors_per_floor must be in [1, 100]");
  if (sections_per_corridor < 1 || sections_per_corridor > 1000) return fail("sections_per_corridor must be in [1, 1000]");
  if (points_per_node < 8 || points_per_node > 4096) return fail("points_per_node must be in [8, 4096]");
  if (!(shared_fraction >= 0.0 && shared_fraction <= 1.0)) return fail("shared_fraction must be in [0, 1]");
  if (descriptor_noise < 0 || descriptor_noise > 60) return fail("descriptor_noise must be in [0, 60]");
  if (!(ap_spacing_m >= 2.0 && std::isfinite(ap_spacing_m))) return fail("ap_spacing_m must be >= 2");
  if (!std::isfinite(tx_power_dbm) || !std::isfinite(detect_dbm)) return fail("tx_power_dbm / detect_dbm must be finite");
  if (!(path_loss_exponent > 0.0 && std::isfinite(path_loss_exponent))) return fail("path_loss_exponent must be > 0");
  if (!(floor_loss_db >= 0.0 && std::isfinite(floor_loss_db))) return fail("floor_loss_db must be >= 0");
  return true;
}

bool QueryWalkOptions::Check(std::string* error) const {
  auto fail = [&](const std::string& what) {
    if (error) *error = what;
    return false;
  };
  if (num_frames < 1) return fail("num_frames must be >= 1");
  if (!(step_m > 0.05 && step_m < 3.0)) return fail("step_m must be in (0.05, 3)");
  for (double v : {step_sigma_m, heading_sigma_rad, absolute_heading_sigma_rad, rssi_noise_db, magnetic_noise_ut,
                   pixel_noise_px, outlier_fraction}) {
    if (!(v >= 0.0 && std::isfinite(v))) return fail("noise levels and outlier_fraction must be finite and >= 0");
  }
  if (!(room_visit_probability >= 0.0 && room_visit_probability <= 1.0)) return fail("room_visit_probability must be in [0, 1]");
  if (!(detection_probability > 0.0 && detection_probability <= 1.0)) return fail("detection_probability must be in (0, 1]");
  if (query_descriptor_noise < 0 || query_descriptor_noise > 60) return fail("query_descriptor_noise must be in [0, 60]");
  if (magnetic_samples_per_step < 1 || magnetic_samples_per_step > 1000) {
    return fail("magnetic_samples_per_step must be in [1, 1000]");
  }
  return true;
}

SyntheticBuilding::SyntheticBuilding(const SyntheticBuildingOptions& options) : options_(options) {
  std::string error;
  if (!options.Check(&error)) throw Invalid("SyntheticBuildingOptions: " + error);
}

core::Camera SyntheticBuilding::Camera() {
  return core::Camera::Create(kCameraId, core::CameraModelId::kPinhole, kFocal, kWidth, kHeight);
}

uint32_t SyntheticBuilding::NodesPerFloor() const {
  const uint32_t c = options_.corridors_per_floor, s = options_.sections_per_corridor;
  return c * s * kSectionNodes + (c - 1) * kCrossNodes;
}

uint32_t SyntheticBuilding::NumFloors() const { return (options_.num_nodes + NodesPerFloor() - 1) / NodesPerFloor(); }

double SyntheticBuilding::CorridorLength() const { return options_.sections_per_corridor * double(kSectionCorridorNodes); }

SyntheticBuilding::Slot SyntheticBuilding::SlotOf(uint32_t node) const {
  if (node >= options_.num_nodes) throw Invalid("node " + std::to_string(node) + " >= num_nodes");
  const uint32_t per_floor = NodesPerFloor();
  const uint32_t block = options_.sections_per_corridor * kSectionNodes + kCrossNodes;
  Slot slot;
  slot.floor = node / per_floor;
  const uint32_t local = node % per_floor;
  slot.corridor = local / block;
  const uint32_t rem = local % block;
  const double length = CorridorLength();
  const double y_corridor = kCorridorSpacingM * slot.corridor;
  const bool forward_x = slot.corridor % 2 == 0;
  auto corridor_x = [&](uint32_t i) { return forward_x ? 0.5 + i : length - 0.5 - i; };
  if (rem < options_.sections_per_corridor * kSectionNodes) {
    slot.section = rem / kSectionNodes;
    slot.index = rem % kSectionNodes;
    if (slot.index < kSectionCorridorNodes) {
      slot.xy = {corridor_x(slot.section * kSectionCorridorNodes + slot.index), y_corridor};
      slot.yaw = forward_x ? 0.0 : kPi;
    } else {
      const uint32_t m = slot.index - kSectionCorridorNodes;
      const double door_x = corridor_x(slot.section * kSectionCorridorNodes + 4);
      const double dx = m % 2 == 0 ? -0.75 : 0.75, dy = m < 2 ? 3.0 : 4.5;
      slot.xy = {door_x + dx, y_corridor + dy};
      slot.yaw = kPi / 2;
      slot.forward = kRoomDepthM - dy;
      slot.left = kRoomHalfSizeM + dx;  // facing +y, left is -x
      slot.right = kRoomHalfSizeM - dx;
    }
  } else {
    slot.cross = true;
    slot.index = rem - options_.sections_per_corridor * kSectionNodes;
    slot.xy = {forward_x ? length + 1.0 : -1.0, y_corridor + 1.0 + slot.index};
    slot.yaw = kPi / 2;
  }
  return slot;
}

int SyntheticBuilding::LookOf(uint32_t node) const {
  const Slot slot = SlotOf(node);
  if (slot.cross || options_.num_looks == 0) return -1;
  const uint64_t section =
      (uint64_t{slot.floor} * options_.corridors_per_floor + slot.corridor) * options_.sections_per_corridor +
      slot.section;
  SplitMix64 rng(options_.seed, kLookStream, section);
  return static_cast<int>(rng.Next() % options_.num_looks);
}

uint32_t SyntheticBuilding::FloorOf(uint32_t node) const { return SlotOf(node).floor; }

Eigen::Vector2d SyntheticBuilding::PlanarPosition(uint32_t node) const {
  const Slot slot = SlotOf(node);
  return slot.xy + Eigen::Vector2d(slot.floor * (CorridorLength() + kFloorGapM), 0.0);
}

namespace {

core::Rigid3d CameraPose(const Eigen::Vector2d& xy, double yaw, uint32_t floor) {
  // Camera z (forward) along yaw, camera x to the right, camera y down.
  Eigen::Matrix3d base;
  base << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  const Eigen::Matrix3d rotation = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix() * base;
  return core::Rigid3d(Eigen::Quaterniond(rotation).normalized(),
                       Eigen::Vector3d(xy.x(), xy.y(), floor * kFloorHeightM + kCameraHeightM));
}

}  // namespace

core::Rigid3d SyntheticBuilding::WorldFromCamera(const Slot& slot) const {
  return CameraPose(slot.xy, slot.yaw, slot.floor);
}

core::Node SyntheticBuilding::MakeNode(uint32_t node) const {
  const Slot slot = SlotOf(node);
  core::Node n;
  n.node_id = node;
  n.trace_id = 0;
  n.frame_index = node;
  n.timestamp = core::Timestamp(kStartNs + int64_t{node} * kFramePeriodNs);
  n.camera_id = kCameraId;
  n.world_from_camera = WorldFromCamera(slot);
  n.model_id = 0;
  const uint32_t p = options_.points_per_node;
  n.visible_point_ids.resize(p);
  for (uint32_t i = 0; i < p; ++i) n.visible_point_ids[i] = node * p + i;
  return n;
}

core::Point SyntheticBuilding::MakePoint(uint64_t point_id) const {
  if (point_id >= NumPoints()) throw Invalid("point " + std::to_string(point_id) + " >= number of points");
  const uint32_t p = options_.points_per_node;
  const uint32_t node = static_cast<uint32_t>(point_id / p), i = static_cast<uint32_t>(point_id % p);
  const Slot slot = SlotOf(node);
  const int look = LookOf(node);
  const bool shared = look >= 0 && i < static_cast<uint32_t>(std::lround(options_.shared_fraction * p));
  SplitMix64 own(options_.seed, kPointStream, point_id);
  SplitMix64 proto = shared ? SplitMix64(options_.seed, kPrototypeStream, (uint64_t(look) * kSectionNodes + slot.index) * p + i)
                            : own;
  SplitMix64& base = shared ? proto : own;
  // A random pixel's ray, cut by the walls, floor or ceiling around the camera (local frame:
  // forward, left, up).
  const double u = base.Uniform(10.0, kWidth - 10.0), v = base.Uniform(10.0, kHeight - 10.0);
  const Eigen::Vector3d ray((u - kWidth / 2.0) / kFocal, (v - kHeight / 2.0) / kFocal, 1.0);
  const double left = -ray.x(), up = -ray.y();
  double t = slot.forward;
  if (left > 0) t = std::min(t, slot.left / left);
  if (left < 0) t = std::min(t, slot.right / -left);
  if (up > 0) t = std::min(t, kCeilingAboveCameraM / up);
  if (up < 0) t = std::min(t, kCameraHeightM / -up);
  core::Point point;
  point.point_id = static_cast<uint32_t>(point_id);
  point.point_in_world = WorldFromCamera(slot) * (t * ray);
  for (size_t d = 0; d < core::kSiftDescriptorSize; d += 8) {
    const uint64_t bits = base.Next();
    for (size_t j = 0; j < 8; ++j) point.descriptor[d + j] = static_cast<uint8_t>((bits >> (8 * j)) & 0x7F);
  }
  const int noise = options_.descriptor_noise;
  if (shared && noise > 0) {
    for (auto& entry : point.descriptor) {
      const int value = int(entry) + int(own.Next() % uint64_t(2 * noise + 1)) - noise;
      entry = static_cast<uint8_t>(std::clamp(value, 0, 255));
    }
  }
  point.track_length = 3;
  return point;
}

std::vector<sidechannel::ApDistribution> SyntheticBuilding::WifiAt(uint32_t floor, const Eigen::Vector2d& xy,
                                                                   double noise_db, uint64_t noise_key) const {
  std::mt19937_64 rng(options_.seed * 0x9E3779B97F4A7C15ull ^ noise_key);
  std::normal_distribution<double> noise(0.0, 1.0);
  const double spacing = options_.ap_spacing_m;
  const int nx = static_cast<int>(std::ceil((CorridorLength() + 2.0) / spacing));
  const int ny = static_cast<int>(std::ceil((kCorridorSpacingM * (options_.corridors_per_floor - 1) + kRoomDepthM) / spacing));
  std::vector<sidechannel::ApDistribution> out;
  const int floors = static_cast<int>(NumFloors());
  for (int f = std::max(0, int(floor) - 1); f <= std::min(floors - 1, int(floor) + 1); ++f) {
    for (int a = 0; a < nx; ++a) {
      for (int b = 0; b < ny; ++b) {
        const Eigen::Vector3d ap(spacing * (a + 0.5) - 1.0, spacing * (b + 0.5), f * kFloorHeightM + 2.5);
        const Eigen::Vector3d rx(xy.x(), xy.y(), floor * kFloorHeightM + kCameraHeightM);
        const double d = std::max(1.0, (ap - rx).norm());
        double rssi = options_.tx_power_dbm - 10.0 * options_.path_loss_exponent * std::log10(d) -
                      options_.floor_loss_db * std::abs(f - int(floor));
        if (noise_db > 0) rssi += noise_db * noise(rng);
        if (rssi < options_.detect_dbm) continue;
        sidechannel::ApDistribution ap_out;
        ap_out.bssid = 0x020000000000ull | (uint64_t(f) << 20) | (uint64_t(a) << 10) | uint64_t(b);
        ap_out.mean_dbm = static_cast<float>(rssi);
        ap_out.variance_db2 = 16.0f;
        ap_out.count = 1;
        out.push_back(ap_out);
      }
    }
  }
  return out;  // sorted by bssid (floor, a, b ascending)
}

core::Fingerprint SyntheticBuilding::MakeFingerprint(uint32_t node) const {
  const Slot slot = SlotOf(node);
  core::Fingerprint f;
  f.source = core::FingerprintSource::kSimulated;
  f.owner = core::FingerprintOwner::kNode;
  f.owner_id = node;
  for (const auto& ap : WifiAt(slot.floor, slot.xy, 0.0, 0)) {
    f.wifi.push_back(core::WifiMeasurement{ap.bssid, ap.mean_dbm, 4.0f, 5});
  }
  f.magnetic.magnitudes_ut = MagneticSegmentEndingAt(slot.floor, slot.xy, slot.yaw);
  f.magnetic.sample_spacing = kMagneticSpacingM;
  return f;
}

namespace {

void FillHeader(core::Map* map, const SyntheticBuildingOptions& o) {
  map->metadata.units = "m";
  map->metadata.frame_conventions = "world: z up, metres, floors 3.5 m apart; camera: COLMAP (x right, y down, z forward)";
  map->metadata.scale_source = core::ScaleSource::kGroundTruth;
  map->metadata.provenance.tool = "emloc::eval::SyntheticBuilding (SIMULATED data)";
  map->metadata.provenance.tool_version = "0.1.0";
  map->metadata.provenance.command = "synthetic building nodes=" + std::to_string(o.num_nodes) +
                                     " points_per_node=" + std::to_string(o.points_per_node) +
                                     " looks=" + std::to_string(o.num_looks) + " seed=" + std::to_string(o.seed);
  map->metadata.provenance.created = core::Timestamp(kStartNs);
  map->metadata.provenance.source_traces = {"synthetic_mapping_walk"};
  map->cameras.push_back(SyntheticBuilding::Camera());
  map->models.push_back(core::Model{0, "synthetic_building"});
  core::Trace trace;
  trace.trace_id = 0;
  trace.name = "synthetic_mapping_walk";
  trace.has_wifi = trace.has_magnetic = trace.has_imu = true;
  map->traces.push_back(trace);
}

// Serpentine edges: consecutive corridor / cross nodes, and each room's nodes to its door node.
std::vector<std::pair<uint32_t, uint32_t>> BuildingEdges(const SyntheticBuilding& b) {
  std::vector<std::pair<uint32_t, uint32_t>> edges;
  const uint32_t n = b.NumNodes();
  int64_t previous_path_node = -1;
  uint32_t previous_floor = 0;
  for (uint32_t i = 0; i < n; ++i) {
    const uint32_t floor = b.FloorOf(i);
    const uint32_t local = i % b.NodesPerFloor();
    const uint32_t block = b.options().sections_per_corridor * 12 + 11;
    const uint32_t rem = local % block;
    const bool is_room = rem < b.options().sections_per_corridor * 12 && rem % 12 >= 8;
    if (is_room) {
      const uint32_t door = i - (rem % 12) + 4;
      edges.emplace_back(door, i);
      continue;
    }
    if (previous_path_node >= 0 && floor == previous_floor) edges.emplace_back(uint32_t(previous_path_node), i);
    previous_path_node = i;
    previous_floor = floor;
  }
  return edges;
}

}  // namespace

core::Map SyntheticBuilding::MakeMap() const {
  core::Map map;
  FillHeader(&map, options_);
  map.nodes.reserve(NumNodes());
  for (uint32_t i = 0; i < NumNodes(); ++i) map.nodes.push_back(MakeNode(i));
  map.points.reserve(NumPoints());
  for (uint64_t i = 0; i < NumPoints(); ++i) map.points.push_back(MakePoint(i));
  uint32_t edge_id = 0;
  for (const auto& [from, to] : BuildingEdges(*this)) {
    core::Edge e;
    e.edge_id = edge_id++;
    e.from_node_id = from;
    e.to_node_id = to;
    e.from_from_to = map.nodes[from].world_from_camera.Inverse() * map.nodes[to].world_from_camera;
    map.edges.push_back(e);
  }
  for (uint32_t i = 0; i < NumNodes(); ++i) map.fingerprints.push_back(MakeFingerprint(i));
  return map;
}

bool WriteBuildingMap(const SyntheticBuilding& building, const std::filesystem::path& path, std::string* error) {
  core::Map skeleton;
  FillHeader(&skeleton, building.options());
  core::MapHeaderData header = core::HeaderDataOf(skeleton);
  const auto edges = BuildingEdges(building);
  header.num_nodes = building.NumNodes();
  header.num_points = building.NumPoints();
  header.num_edges = edges.size();
  header.num_fingerprints = building.NumNodes();
  core::MapWriteOptions write_options;
  write_options.sync = false;  // a cache file, regenerated when missing
  // Small point blocks: MapReader reads and parses a whole block to load one node's points, so a
  // lazily loaded node should not drag 65536 points (10 MB) along.
  write_options.points_per_block = kPointsPerBlock;
  core::MapWriter writer;
  if (!writer.Open(path, header, write_options, error)) return false;
  for (uint64_t i = 0; i < building.NumPoints(); ++i) {
    if (!writer.AddPoint(building.MakePoint(i), error)) return false;
  }
  for (uint32_t i = 0; i < building.NumNodes(); ++i) {
    if (!writer.AddNode(building.MakeNode(i), error)) return false;
  }
  uint32_t edge_id = 0;
  for (const auto& [from, to] : edges) {
    core::Edge e;
    e.edge_id = edge_id++;
    e.from_node_id = from;
    e.to_node_id = to;
    e.from_from_to = building.MakeNode(from).world_from_camera.Inverse() * building.MakeNode(to).world_from_camera;
    if (!writer.AddEdge(e, error)) return false;
  }
  for (uint32_t i = 0; i < building.NumNodes(); ++i) {
    if (!writer.AddFingerprint(building.MakeFingerprint(i), error)) return false;
  }
  return writer.Finish(error);
}

localizer::LocalizerMap SyntheticBuilding::MakeLocalizerMap() const {
  std::vector<Eigen::Vector2d> positions;
  std::vector<sidechannel::WifiFingerprint> wifi;
  std::vector<std::vector<float>> magnetic;
  positions.reserve(NumNodes());
  for (uint32_t i = 0; i < NumNodes(); ++i) {
    const Slot slot = SlotOf(i);
    positions.push_back(PlanarPosition(i));
    sidechannel::WifiFingerprint fp;
    fp.aps = WifiAt(slot.floor, slot.xy, 0.0, 0);
    wifi.push_back(std::move(fp));
    magnetic.push_back(MagneticSegmentEndingAt(slot.floor, slot.xy, slot.yaw));
  }
  localizer::LocalizerMapOptions map_options;
  map_options.neighbour_radius_m = 1.6;
  return localizer::LocalizerMap(std::move(positions), BuildingEdges(*this), std::move(wifi), std::move(magnetic),
                                 map_options);
}

std::vector<localizer::SvmTrainingSample> SyntheticBuilding::MakeSvmSamples(int per_node, uint64_t seed) const {
  std::vector<localizer::SvmTrainingSample> out;
  for (uint32_t i = 0; i < NumNodes(); ++i) {
    const Slot slot = SlotOf(i);
    for (int r = 0; r < per_node; ++r) {
      localizer::SvmTrainingSample s;
      s.wifi.aps = WifiAt(slot.floor, slot.xy, 3.0, (seed << 24) ^ (uint64_t{i} * 16 + r) ^ 0x5A5A);
      s.position_m = PlanarPosition(i);
      out.push_back(std::move(s));
    }
  }
  return out;
}

std::vector<QueryFrame> SyntheticBuilding::MakeWalk(const QueryWalkOptions& w) const {
  std::string error;
  if (!w.Check(&error)) throw Invalid("QueryWalkOptions: " + error);
  std::mt19937_64 rng(w.seed ^ (options_.seed * 0x9E3779B97F4A7C15ull));
  std::normal_distribution<double> gauss(0.0, 1.0);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const uint32_t per_floor = NodesPerFloor();
  const uint32_t full_floors = options_.num_nodes / per_floor;
  const uint32_t floor = full_floors > 0 ? static_cast<uint32_t>(rng() % full_floors) : 0;
  const uint32_t first = floor * per_floor;
  const uint32_t end = std::min(options_.num_nodes, first + per_floor);
  const uint32_t block = options_.sections_per_corridor * kSectionNodes + kCrossNodes;
  auto exists = [&](uint32_t local) { return first + local < end; };

  // The serpentine with room detours, over existing nodes only.
  std::vector<Eigen::Vector2d> waypoints;
  bool stop = false;
  for (uint32_t c = 0; c < options_.corridors_per_floor && !stop; ++c) {
    for (uint32_t s = 0; s < options_.sections_per_corridor; ++s) {
      const uint32_t base = c * block + s * kSectionNodes;
      if (!exists(base + kSectionCorridorNodes - 1)) {
        stop = true;
        break;
      }
      waypoints.push_back(SlotOf(first + base).xy);
      const Slot door = SlotOf(first + base + 4);
      if (exists(base + kSectionNodes - 1) && unit(rng) < w.room_visit_probability) {
        waypoints.push_back(door.xy);
        waypoints.push_back(door.xy + Eigen::Vector2d(0.0, 4.5));
        waypoints.push_back(door.xy);
      }
      waypoints.push_back(SlotOf(first + base + kSectionCorridorNodes - 1).xy);
    }
    if (stop || c + 1 == options_.corridors_per_floor) break;
    const uint32_t cross = c * block + options_.sections_per_corridor * kSectionNodes;
    if (!exists(cross + kCrossNodes - 1)) break;
    const Eigen::Vector2d a = SlotOf(first + cross).xy, b = SlotOf(first + cross + kCrossNodes - 1).xy;
    waypoints.push_back(Eigen::Vector2d(a.x(), a.y() - 1.0));
    waypoints.push_back(b);
  }
  if (waypoints.size() < 2) throw Invalid("the map is too small for a query walk (needs one corridor section)");
  std::vector<double> along = {0.0};
  for (size_t i = 1; i < waypoints.size(); ++i) along.push_back(along.back() + (waypoints[i] - waypoints[i - 1]).norm());
  const double need = w.num_frames * w.step_m;
  double s = std::max(0.0, along.back() - need) * unit(rng);
  auto at = [&](double d, double* yaw) {
    size_t i = std::upper_bound(along.begin(), along.end(), d) - along.begin();
    i = std::clamp<size_t>(i, 1, along.size() - 1);
    while (i + 1 < along.size() && along[i] - along[i - 1] < 1e-9) ++i;
    const Eigen::Vector2d dir = (waypoints[i] - waypoints[i - 1]).normalized();
    *yaw = std::atan2(dir.y(), dir.x());
    return Eigen::Vector2d(waypoints[i - 1] + std::min(d - along[i - 1], along[i] - along[i - 1]) * dir);
  };

  const core::Camera camera = Camera();
  const Eigen::Vector2d offset(floor * (CorridorLength() + kFloorGapM), 0.0);
  sidechannel::MagneticTrack track;
  sidechannel::MagneticSegmentOptions segment_options;
  segment_options.length = kMagneticLengthM;
  segment_options.spacing = kMagneticSpacingM;
  std::vector<QueryFrame> frames;
  double walked_pdr = 0.0, prev_yaw = 0.0;
  Eigen::Vector2d prev_xy = Eigen::Vector2d::Zero();
  // The raw steps' own draws (a second generator: the filter inputs' draws stay as they were).
  std::mt19937_64 raw_rng(w.seed ^ 0xA5A5A5A5DEADBEEFull ^ (options_.seed * 0xD1B54A32D192ED03ull));
  const double abs_sigma = w.absolute_heading_sigma_rad, turn_sigma = w.heading_sigma_rad;
  const double ar = abs_sigma > 0.0 ? std::max(0.0, 1.0 - 0.5 * (turn_sigma / abs_sigma) * (turn_sigma / abs_sigma)) : 0.0;
  double heading_error = abs_sigma * gauss(raw_rng);
  for (uint32_t f = 0; f < w.num_frames && s <= along.back() + 1e-9; ++f, s += w.step_m) {
    double yaw = 0.0;
    const Eigen::Vector2d xy = at(s, &yaw);
    QueryFrame frame;
    const int64_t stamp = kStartNs + int64_t{f} * kFramePeriodNs;
    frame.stamp_ns = stamp;
    frame.world_from_camera = CameraPose(xy, yaw, floor);
    frame.planar_position_m = xy + offset;
    // PDR-like increment in the previous body frame.
    odometry::MotionIncrement& inc = frame.increment;
    inc.stamp_ns = stamp;
    inc.prev_stamp_ns = f == 0 ? stamp : stamp - kFramePeriodNs;
    double step_pdr = 0.0;
    if (f > 0) {
      const Eigen::Vector2d d = xy - prev_xy;
      const double c = std::cos(prev_yaw), sn = std::sin(prev_yaw);
      inc.delta_position_m = Eigen::Vector2d(c * d.x() + sn * d.y(), -sn * d.x() + c * d.y()) +
                             w.step_sigma_m * Eigen::Vector2d(gauss(rng), gauss(rng));
      inc.delta_heading_rad = odometry::WrapAngleRad(yaw - prev_yaw + w.heading_sigma_rad * gauss(rng));
      step_pdr = inc.delta_position_m.norm();
    }
    const double sl = std::max(w.step_sigma_m, 0.01), sh = std::max(w.heading_sigma_rad, 0.005);
    inc.covariance = Eigen::Vector3d(sl * sl, sl * sl, sh * sh).asDiagonal();
    inc.heading_map_rad = odometry::WrapAngleRad(yaw + w.absolute_heading_sigma_rad * gauss(rng));
    inc.heading_variance_rad2 = std::max(1e-4, w.absolute_heading_sigma_rad * w.absolute_heading_sigma_rad);
    // The raw PDR step ending here: the PDR distance walked since the previous frame (frame 0:
    // the step before it), the map heading with its slowly varying error.
    if (f > 0) heading_error = ar * heading_error + std::sqrt(1.0 - ar * ar) * abs_sigma * gauss(raw_rng);
    frame.step.stamp_ns = stamp;
    if (f > 0) {
      frame.step.length_m = step_pdr;
    } else {
      double yaw_before = 0.0;
      const Eigen::Vector2d before = at(std::max(0.0, s - w.step_m), &yaw_before);
      frame.step.length_m = std::max(0.0, (xy - before).norm() + w.step_sigma_m * gauss(raw_rng));
    }
    frame.step.heading_rad = odometry::WrapAngleRad(yaw + heading_error);
    frame.step.length_variance = sl * sl;
    frame.step.heading_variance = inc.heading_variance_rad2;
    // Magnetometer samples every ~0.1 m of the step, over PDR distance; raw samples at the same
    // fractions of the frame interval (the online loop places them on the walked distance
    // interpolated in time between the steps: the same axis).
    const int samples = f == 0 ? 1 : static_cast<int>(w.magnetic_samples_per_step);
    for (int k = 1; k <= samples; ++k) {
      const double t = double(k) / samples;
      const Eigen::Vector2d p = f == 0 ? xy : Eigen::Vector2d(prev_xy + t * (xy - prev_xy));
      const double magnitude = Magnetic(floor, p.x(), p.y()) + w.magnetic_noise_ut * gauss(rng);
      track.axis.push_back(walked_pdr + t * step_pdr);
      track.magnitude_ut.push_back(static_cast<float>(magnitude));
      core::MagneticSample sample;
      sample.stamp_ns = f == 0 ? stamp : stamp - kFramePeriodNs + kFramePeriodNs * k / samples;
      sample.field_ut = Eigen::Vector3d(0.0, 0.0, double(static_cast<float>(magnitude)));
      frame.magnetic.push_back(sample);
    }
    walked_pdr += step_pdr;
    frame.observation.stamp_ns = stamp;
    sidechannel::WifiFingerprint scan;
    scan.aps = WifiAt(floor, xy, w.rssi_noise_db, (w.seed << 32) ^ (uint64_t{f} + 1));
    if (!scan.Empty()) frame.observation.wifi = scan;
    frame.observation.magnetic = sidechannel::ExtractMagneticSegment(track, walked_pdr, segment_options);
    frame.wifi_scan.stamp_ns = stamp;
    for (const sidechannel::ApDistribution& ap : scan.aps) {
      core::WifiObservation o;
      o.bssid = ap.bssid;
      o.rssi_dbm = ap.mean_dbm;
      o.frequency_mhz = 2437;
      o.last_seen_ns = stamp;
      frame.wifi_scan.observations.push_back(o);
    }

    // Visible points of same-facing nodes within 2 m, projected with noise, plus outliers.
    const core::Rigid3d camera_from_world = frame.world_from_camera.Inverse();
    matcher::QueryFeatures& q = frame.features;
    q.image_width = int(kWidth);
    q.image_height = int(kHeight);
    std::vector<std::array<uint8_t, 128>> descriptors;
    double best = 1e300;
    double best_any = 1e300;
    uint32_t best_any_node = first;
    frame.nearest_node = first;
    for (uint32_t node = first; node < end; ++node) {
      const Slot slot = SlotOf(node);
      const double distance = (slot.xy - xy).norm();
      if (distance < best_any) best_any = distance, best_any_node = node;
      if (distance > 2.0 || std::cos(odometry::WrapAngleRad(slot.yaw - yaw)) < 0.5) continue;
      if (distance < best) best = distance, frame.nearest_node = node;
      for (uint32_t i = 0; i < options_.points_per_node; ++i) {
        const core::Point point = MakePoint(uint64_t{node} * options_.points_per_node + i);
        const Eigen::Vector3d pc = camera_from_world * point.point_in_world;
        if (pc.z() < 0.3) continue;
        const auto pixel = camera.ImgFromCam(pc);
        if (!pixel || pixel->x() < 0 || pixel->y() < 0 || pixel->x() >= kWidth || pixel->y() >= kHeight) continue;
        if (unit(rng) >= w.detection_probability) continue;
        // A detector reports keypoints inside the image only: a noisy position is clamped to it.
        const Eigen::Vector2d noisy = *pixel + w.pixel_noise_px * Eigen::Vector2d(gauss(rng), gauss(rng));
        q.keypoints.emplace_back(std::clamp(noisy.x(), 0.0, double(kWidth)), std::clamp(noisy.y(), 0.0, double(kHeight)));
        std::array<uint8_t, 128> d;
        const int qn = w.query_descriptor_noise;
        for (size_t k = 0; k < 128; ++k) {
          const int v = int(point.descriptor[k]) + (qn > 0 ? int(rng() % uint64_t(2 * qn + 1)) - qn : 0);
          d[k] = static_cast<uint8_t>(std::clamp(v, 0, 255));
        }
        descriptors.push_back(d);
      }
    }
    if (best > 1e299) frame.nearest_node = best_any_node;
    frame.num_true_keypoints = q.keypoints.size();
    const size_t outliers = static_cast<size_t>(std::lround(w.outlier_fraction * q.keypoints.size())) + 5;
    for (size_t o = 0; o < outliers; ++o) {
      q.keypoints.emplace_back(unit(rng) * kWidth, unit(rng) * kHeight);
      std::array<uint8_t, 128> d;
      for (auto& v : d) v = static_cast<uint8_t>(rng() & 0x7F);
      descriptors.push_back(d);
    }
    q.descriptors = cv::Mat(int(descriptors.size()), 128, CV_8U);
    for (size_t r = 0; r < descriptors.size(); ++r) {
      std::copy(descriptors[r].begin(), descriptors[r].end(), q.descriptors.ptr<uint8_t>(int(r)));
    }
    frames.push_back(std::move(frame));
    prev_xy = xy;
    prev_yaw = yaw;
  }
  return frames;
}

}  // namespace emloc::simulation
