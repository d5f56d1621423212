#include "emloc/core/synthetic_map.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <stdexcept>

namespace emloc::core {
namespace {

constexpr uint32_t kCameraId = 1;
constexpr uint32_t kModelId = 0;
constexpr uint64_t kImageWidth = 640;
constexpr uint64_t kImageHeight = 480;
constexpr double kFocalLength = 500.0;
constexpr double kCameraHeightM = 1.6;
constexpr int64_t kStartTimeNs = 1765584000LL * 1000000000LL;  // 2025-12-13T00:00:00Z
constexpr int64_t kFramePeriodNs = 500000000LL;

// SplitMix64 (Steele et al. 2014): a tiny, fast generator whose state can be derived from
// (seed, index), so any point is generated independently of the others.
class SplitMix64 {
 public:
  explicit SplitMix64(uint64_t state) : state_(state) {}
  uint64_t Next() {
    uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  // Uniform in [0, 1).
  double Uniform() { return static_cast<double>(Next() >> 11) * (1.0 / 9007199254740992.0); }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }

 private:
  uint64_t state_;
};

SplitMix64 Generator(uint64_t seed, uint64_t stream, uint64_t index) {
  SplitMix64 mix(seed ^ (stream * 0xD1B54A32D192ED03ull));
  return SplitMix64(mix.Next() ^ (index * 0x9E3779B97F4A7C15ull));
}

enum Stream : uint64_t { kPointStream = 1, kNodeStream = 2, kBowStream = 3, kWifiStream = 4 };

Eigen::Vector3d PathPosition(const SyntheticMapOptions& o, double k) {
  return Eigen::Vector3d(k * o.node_spacing_m, 0.5 * std::sin(0.15 * k), kCameraHeightM);
}

Rigid3d NodeWorldFromCamera(const SyntheticMapOptions& o, uint32_t k) {
  // Camera z (forward) along the walking direction, camera x to the walker's right (world -y
  // when facing +x), camera y down (world -z).
  Eigen::Matrix3d world_from_camera_base;
  world_from_camera_base << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  const Eigen::Vector3d direction = PathPosition(o, k + 0.5) - PathPosition(o, k - 0.5);
  const double yaw = std::atan2(direction.y(), direction.x());
  const Eigen::Matrix3d rotation =
      Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix() * world_from_camera_base;
  return Rigid3d(Eigen::Quaterniond(rotation).normalized(), PathPosition(o, k));
}

uint32_t HomeNode(const SyntheticMapOptions& o, uint32_t point_id) {
  return static_cast<uint32_t>(uint64_t{point_id} * o.num_nodes / o.num_points);
}

// First point id whose home node is >= node.
uint32_t FirstPointOf(const SyntheticMapOptions& o, uint32_t node) {
  return static_cast<uint32_t>(std::min<uint64_t>(
      o.num_points, (uint64_t{node} * o.num_points + o.num_nodes - 1) / o.num_nodes));
}

Camera SyntheticCamera() {
  return Camera::Create(kCameraId, CameraModelId::kPinhole, kFocalLength, kImageWidth,
                        kImageHeight);
}

Eigen::Vector3d PointPosition(const SyntheticMapOptions& o, uint32_t point_id, SplitMix64* rng) {
  // A pixel of the home camera and a depth in front of it, so the point is seen at least there.
  const double u = rng->Uniform(20.0, kImageWidth - 20.0);
  const double v = rng->Uniform(20.0, kImageHeight - 20.0);
  const double depth = rng->Uniform(2.0, 8.0);
  const Eigen::Vector3d point_in_camera((u - kImageWidth / 2.0) / kFocalLength * depth,
                                        (v - kImageHeight / 2.0) / kFocalLength * depth, depth);
  return NodeWorldFromCamera(o, HomeNode(o, point_id)) * point_in_camera;
}

uint32_t TraceOf(const SyntheticMapOptions& o, uint32_t node) {
  return static_cast<uint32_t>(uint64_t{node} * o.num_traces / o.num_nodes);
}

uint32_t FirstNodeOfTrace(const SyntheticMapOptions& o, uint32_t trace) {
  return static_cast<uint32_t>((uint64_t{trace} * o.num_nodes + o.num_traces - 1) / o.num_traces);
}

std::vector<uint32_t> VisiblePoints(const SyntheticMapOptions& o, uint32_t node) {
  const Camera camera = SyntheticCamera();
  const Rigid3d camera_from_world = NodeWorldFromCamera(o, node).Inverse();
  std::vector<uint32_t> visible;
  std::vector<uint32_t> homes = {node};
  if (node > 0) homes.push_back(node - 1);
  if (node + 1 < o.num_nodes) homes.push_back(node + 1);
  for (uint32_t home : homes) {
    for (uint32_t id = FirstPointOf(o, home), end = FirstPointOf(o, home + 1);
         id < end && visible.size() < o.max_visible_points_per_node; ++id) {
      SplitMix64 rng = Generator(o.seed, kPointStream, id);
      const Eigen::Vector3d point_in_camera = camera_from_world * PointPosition(o, id, &rng);
      const std::optional<Eigen::Vector2d> pixel = camera.ImgFromCam(point_in_camera);
      if (pixel && pixel->x() >= 0 && pixel->y() >= 0 && pixel->x() < kImageWidth &&
          pixel->y() < kImageHeight) {
        visible.push_back(id);
      }
    }
  }
  std::sort(visible.begin(), visible.end());
  return visible;
}

std::vector<WifiMeasurement> WifiAt(const SyntheticMapOptions& o, const Eigen::Vector3d& position,
                                    uint64_t salt) {
  std::vector<WifiMeasurement> wifi;
  const double length = std::max(1.0, o.num_nodes * o.node_spacing_m);
  SplitMix64 rng = Generator(o.seed, kWifiStream, salt);
  for (uint32_t a = 0; a < o.num_access_points; ++a) {
    const Eigen::Vector3d ap((a + 0.5) * length / o.num_access_points, a % 2 == 0 ? 3.0 : -3.0,
                             2.5);
    const double distance = std::max(1.0, (ap - position).norm());
    // Log-distance path loss, exponent 2.5, -40 dBm at 1 m, plus shadowing noise.
    const double rssi = -40.0 - 25.0 * std::log10(distance) + rng.Uniform(-2.0, 2.0);
    if (rssi < -95.0) continue;
    wifi.push_back(WifiMeasurement{0x020000000000ull | a, static_cast<float>(rssi),
                                   static_cast<float>(rng.Uniform(1.0, 4.0)), 5});
  }
  return wifi;
}

float MagneticAt(const Eigen::Vector3d& p) {
  // A smooth indoor anomaly on top of the ~48 uT Earth field.
  return static_cast<float>(48.0 + 6.0 * std::sin(0.7 * p.x()) + 3.0 * std::cos(1.3 * p.y()));
}

Map BuildMap(const SyntheticMapOptions& o, bool with_points) {
  std::string reason;
  if (!o.Check(&reason)) {
    throw std::invalid_argument(std::string(__FILE__) + ":" + std::to_string(__LINE__) +
                                ": SyntheticMapOptions: " + reason);
  }
  Map map;
  map.metadata.units = "m";
  map.metadata.frame_conventions =
      "world: z up, x along the corridor, metres; camera: COLMAP (x right, y down, z forward)";
  map.metadata.scale_source = ScaleSource::kGroundTruth;
  map.metadata.scale_factor = 1.0;
  map.metadata.provenance.tool = "emloc::core::MakeSyntheticMap (synthetic data)";
  map.metadata.provenance.tool_version = "0.1.0";
  map.metadata.provenance.command =
      "synthetic nodes=" + std::to_string(o.num_nodes) + " points=" + std::to_string(o.num_points) +
      " traces=" + std::to_string(o.num_traces) + " seed=" + std::to_string(o.seed);
  map.metadata.provenance.created = Timestamp(kStartTimeNs);
  map.cameras.push_back(SyntheticCamera());
  map.models.push_back(Model{kModelId, "synthetic"});
  for (uint32_t t = 0; t < o.num_traces; ++t) {
    Trace trace;
    trace.trace_id = t;
    trace.name = "synthetic_trace_" + std::to_string(t);
    trace.has_images = true;
    trace.has_imu = true;
    trace.has_wifi = o.with_fingerprints;
    trace.has_magnetic = o.with_fingerprints;
    map.traces.push_back(trace);
    map.metadata.provenance.source_traces.push_back(trace.name);
  }

  for (uint32_t k = 0; k < o.num_nodes; ++k) {
    Node node;
    node.node_id = k;
    node.trace_id = TraceOf(o, k);
    node.frame_index = k - FirstNodeOfTrace(o, node.trace_id);
    node.image_name = "trace_" + std::to_string(node.trace_id) + "/frame_" +
                      std::to_string(node.frame_index) + ".png";
    node.timestamp = Timestamp(kStartTimeNs + int64_t{k} * kFramePeriodNs);
    node.camera_id = kCameraId;
    node.world_from_camera = NodeWorldFromCamera(o, k);
    node.visible_point_ids = VisiblePoints(o, k);
    node.model_id = kModelId;
    map.nodes.push_back(std::move(node));
  }

  for (uint32_t k = 0; k + 1 < o.num_nodes; ++k) {
    Edge edge;
    edge.edge_id = k;
    edge.from_node_id = k;
    edge.to_node_id = k + 1;
    edge.from_from_to =
        map.nodes[k].world_from_camera.Inverse() * map.nodes[k + 1].world_from_camera;
    edge.information.setZero();
    edge.information.diagonal() << 1e4, 1e4, 1e4, 1e2, 1e2, 1e2;
    edge.kind = TraceOf(o, k) == TraceOf(o, k + 1) ? EdgeKind::kOdometry : EdgeKind::kCoLocation;
    map.edges.push_back(edge);
  }

  if (o.with_fingerprints) {
    for (uint32_t k = 0; k < o.num_nodes; ++k) {
      Fingerprint f;
      f.owner = FingerprintOwner::kNode;
      f.source = FingerprintSource::kSimulated;
      f.owner_id = k;
      const Eigen::Vector3d position = PathPosition(o, k);
      f.wifi = WifiAt(o, position, 2 * uint64_t{k});
      f.magnetic.magnitudes_ut = {MagneticAt(position)};
      SplitMix64 rng = Generator(o.seed, kBowStream, k);
      std::set<uint32_t> words;
      while (words.size() < std::min(o.bow_words_per_node, o.vocabulary_size)) {
        words.insert(static_cast<uint32_t>(rng.Next() % o.vocabulary_size));
      }
      for (uint32_t w : words) {
        f.bow.push_back(BowEntry{w, static_cast<float>(rng.Uniform(0.1, 1.0))});
      }
      map.fingerprints.push_back(std::move(f));
    }
    for (const Edge& edge : map.edges) {
      Fingerprint f;
      f.owner = FingerprintOwner::kEdge;
      f.source = FingerprintSource::kSimulated;
      f.owner_id = edge.edge_id;
      const Eigen::Vector3d from = PathPosition(o, edge.from_node_id);
      const Eigen::Vector3d to = PathPosition(o, edge.to_node_id);
      f.wifi = WifiAt(o, 0.5 * (from + to), 2 * uint64_t{edge.edge_id} + 1);
      const uint32_t n = o.magnetic_samples_per_edge;
      for (uint32_t i = 0; i < n; ++i) {
        const double s = n == 1 ? 0.0 : static_cast<double>(i) / (n - 1);
        f.magnetic.magnitudes_ut.push_back(MagneticAt(from + s * (to - from)));
      }
      f.magnetic.sample_spacing = n <= 1 ? 0.0 : (to - from).norm() / (n - 1);
      map.fingerprints.push_back(std::move(f));
    }
  }

  if (with_points) {
    map.points.reserve(o.num_points);
    for (uint32_t i = 0; i < o.num_points; ++i) map.points.push_back(MakeSyntheticPoint(o, i));
  }
  return map;
}

}  // namespace

bool SyntheticMapOptions::Check(std::string* error) const {
  auto fail = [&](const std::string& what) {
    if (error != nullptr) *error = what;
    return false;
  };
  if (num_nodes == 0) return fail("num_nodes must be >= 1");
  if (num_points == 0 || num_points == kInvalidId) return fail("num_points must be in [1, 2^32-2]");
  if (num_traces == 0 || num_traces > num_nodes)
    return fail("num_traces must be in [1, num_nodes]");
  if (!(node_spacing_m > 0.0) || !std::isfinite(node_spacing_m)) {
    return fail("node_spacing_m must be positive");
  }
  if (with_fingerprints && num_access_points == 0) return fail("num_access_points must be >= 1");
  if (with_fingerprints && magnetic_samples_per_edge == 0) {
    return fail("magnetic_samples_per_edge must be >= 1");
  }
  if (with_fingerprints && vocabulary_size == 0) return fail("vocabulary_size must be >= 1");
  return true;
}

Map MakeSyntheticMap(const SyntheticMapOptions& options) { return BuildMap(options, true); }

Point MakeSyntheticPoint(const SyntheticMapOptions& o, uint32_t point_id) {
  if (point_id >= o.num_points) {
    throw std::invalid_argument(std::string(__FILE__) + ":" + std::to_string(__LINE__) +
                                ": point id " + std::to_string(point_id) + " >= num_points");
  }
  SplitMix64 rng = Generator(o.seed, kPointStream, point_id);
  Point point;
  point.point_id = point_id;
  point.point_in_world = PointPosition(o, point_id, &rng);
  for (size_t i = 0; i < kSiftDescriptorSize; i += 8) {
    const uint64_t bits = rng.Next();
    for (size_t j = 0; j < 8; ++j) {
      // SIFT entries are clipped and rescaled to at most ~0.2 * 512: keep them below 128.
      point.descriptor[i + j] = static_cast<uint8_t>((bits >> (8 * j)) & 0x7F);
    }
  }
  const uint64_t extra = rng.Next();
  point.track_length = 2 + static_cast<uint32_t>(extra % 8);
  if (o.with_rgb) {
    point.rgb = Rgb{static_cast<uint8_t>(extra >> 8), static_cast<uint8_t>(extra >> 16),
                    static_cast<uint8_t>(extra >> 24)};
  }
  return point;
}

bool WriteSyntheticMap(const SyntheticMapOptions& options, const std::filesystem::path& path,
                       std::string* error, const MapWriteOptions& write_options) {
  std::string reason;
  if (!options.Check(&reason)) {
    if (error != nullptr) *error = "SyntheticMapOptions: " + reason;
    return false;
  }
  const Map skeleton = BuildMap(options, false);
  MapHeaderData header = HeaderDataOf(skeleton);
  header.num_points = options.num_points;
  MapWriter writer;
  if (!writer.Open(path, header, write_options, error)) return false;
  for (uint32_t i = 0; i < options.num_points; ++i) {
    if (!writer.AddPoint(MakeSyntheticPoint(options, i), error)) return false;
  }
  for (const Node& node : skeleton.nodes) {
    if (!writer.AddNode(node, error)) return false;
  }
  for (const Edge& edge : skeleton.edges) {
    if (!writer.AddEdge(edge, error)) return false;
  }
  for (const Fingerprint& f : skeleton.fingerprints) {
    if (!writer.AddFingerprint(f, error)) return false;
  }
  return writer.Finish(error);
}

}  // namespace emloc::core
