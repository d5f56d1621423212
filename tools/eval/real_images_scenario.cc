#include "tools/eval/real_images_scenario.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <sstream>
#include <stdexcept>
#include <unordered_map>

#include "emloc/core/map_io.h"
#include "emloc/core/camera.h"
#include "emloc/localizer/device_localizer.h"
#include "emloc/matcher/image_input.h"
#include "emloc/replay/replay.h"
#include "emloc/sidechannel/wifi.h"
#include "emloc/simulation/sensor_model.h"
#include "emloc/simulation/simulate.h"
#include "emloc/simulation/trajectory.h"
#include "emloc/mapping/colmap_model.h"

namespace emloc::eval {

namespace fs = std::filesystem;
namespace lc = emloc::localizer;

namespace {

bool Fail(std::string* error, const std::string& what) {
  if (error) *error = what;
  return false;
}

std::string FileName(const std::string& path) { return fs::path(path).filename().string(); }

// The folder's image files, by name.
std::vector<std::string> ListImages(const fs::path& dir, std::string* error) {
  std::vector<std::string> names;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    Fail(error, dir.string() + ": not a directory");
    return names;
  }
  for (const auto& entry : fs::directory_iterator(dir, ec)) {
    if (!entry.is_regular_file(ec)) continue;
    if (matcher::HasQueryImageExtension(entry.path())) names.push_back(entry.path().filename().string());
  }
  std::sort(names.begin(), names.end());
  if (names.empty()) Fail(error, dir.string() + ": no images (.jpg / .jpeg / .png)");
  return names;
}

// Node ids 0..n-1 in id order (edges and node fingerprints follow).
void RenumberNodes(core::Map* map) {
  std::sort(map->nodes.begin(), map->nodes.end(),
            [](const core::Node& a, const core::Node& b) { return a.node_id < b.node_id; });
  std::unordered_map<uint32_t, uint32_t> new_id;
  bool identity = true;
  for (size_t i = 0; i < map->nodes.size(); ++i) {
    new_id[map->nodes[i].node_id] = static_cast<uint32_t>(i);
    identity = identity && map->nodes[i].node_id == i;
  }
  if (identity) return;
  for (core::Node& n : map->nodes) n.node_id = new_id.at(n.node_id);
  for (core::Edge& e : map->edges) e.from_node_id = new_id.at(e.from_node_id), e.to_node_id = new_id.at(e.to_node_id);
  for (core::Fingerprint& f : map->fingerprints) {
    if (f.owner == core::FingerprintOwner::kNode) f.owner_id = new_id.at(f.owner_id);
  }
}

// The COLMAP model folder itself, or its 0 / sparse/0 sub-model.
fs::path ModelFolder(const fs::path& dir) {
  std::error_code ec;
  for (const fs::path& d : {dir, dir / "0", dir / "sparse" / "0"}) {
    if (fs::exists(d / "images.bin", ec)) return d;
  }
  return dir;
}

core::WifiScan ScanAt(const simulation::SimulatedWorld& world, const Eigen::Vector2d& position_m, uint64_t stream,
                         int64_t stamp_ns) {
  core::WifiScan scan;
  scan.stamp_ns = stamp_ns;
  for (const auto& [ap, rssi] : world.Scan(position_m, stream)) {
    core::WifiObservation o;
    o.bssid = ap->bssid;
    o.rssi_dbm = static_cast<float>(rssi);
    o.frequency_mhz = ap->frequency_mhz;
    o.last_seen_ns = stamp_ns;
    scan.observations.push_back(o);
  }
  return scan;
}

// The side-channel observations the device assembles from `streams` (a replay without a matcher:
// the shipped loop's WiFi fingerprints and magnetic segments over the odometry's walked distance),
// in stamp order.
std::vector<lc::SideChannelObservation> Observations(const lc::DeviceMap& map, const replay::DeviceStreams& streams) {
  lc::DeviceLocalizer device(map, lc::DeviceLocalizerOptions{});
  std::vector<lc::SideChannelObservation> out;
  device.SetObservationHook([&](const lc::SideChannelObservation& o, const lc::Localizer&) { out.push_back(o); });
  replay::ReplayOptions options;
  options.record_poses = false;
  replay::Replay(streams, &device, nullptr, map.map_id, options);
  // In stamp order, through an index: sorting the observations themselves swaps their
  // optional<WifiFingerprint>, which GCC 12 wrongly reports as maybe-uninitialized.
  std::vector<size_t> order(out.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return out[a].stamp_ns < out[b].stamp_ns; });
  std::vector<lc::SideChannelObservation> sorted;
  sorted.reserve(out.size());
  for (size_t i : order) sorted.push_back(std::move(out[i]));
  return sorted;
}

// True when two floor frames agree (the fingerprints were placed in one, the device runs in the other).
bool SameFrame(const core::HorizontalFrame& a, const core::HorizontalFrame& b) {
  return (a.floor_from_world_rotation - b.floor_from_world_rotation).norm() < 1e-9 &&
         (a.origin_in_world - b.origin_in_world).norm() < 1e-9 * (1.0 + a.origin_in_world.norm()) &&
         std::abs(a.metres_per_unit - b.metres_per_unit) < 1e-12;
}

}  // namespace

bool RealImagesScenarioOptions::Check(std::string* error) const {
  if (images_dir.empty()) return Fail(error, "images_dir is empty");
  if (map_path.empty()) return Fail(error, "map_path is empty");
  if (reference_dir.empty()) return Fail(error, "reference_dir is empty");
  if (!(metres_per_unit > 0.0) || !std::isfinite(metres_per_unit)) return Fail(error, "metres_per_unit must be > 0");
  if (every < 1) return Fail(error, "every must be >= 1");
  if (!(walk_speed_mps > 0.0) || !std::isfinite(walk_speed_mps)) return Fail(error, "walk_speed_mps must be > 0");
  return true;
}

std::string RealImagesPolicyScenario::InputsNote() const {
  return "REAL images (SIFT extracted from the query JPEGs), REAL EM-LOC map and REAL COLMAP reference (ground "
         "truth, aligned to the map); side channels SIMULATED (the data has none): node WiFi / magnetic "
         "fingerprints, a robot's wheel odometry, WiFi scans and magnetometer along the reference walk, A3's "
         "training scans; scale ASSUMED " +
         std::to_string(metres_per_unit_).substr(0, 4) + " m per map unit";
}

std::unique_ptr<RealImagesPolicyScenario> RealImagesPolicyScenario::Create(const RealImagesScenarioOptions& options,
                                                                           std::ostream& log, std::string* error) {
  if (!options.Check(error)) return nullptr;
  const std::vector<std::string> images = ListImages(options.images_dir, error);
  if (images.empty()) return nullptr;
  const std::set<std::string> image_set(images.begin(), images.end());

  std::unique_ptr<RealImagesPolicyScenario> s(new RealImagesPolicyScenario());
  s->metres_per_unit_ = options.metres_per_unit;
  std::optional<core::Map> map = core::ReadMap(options.map_path, error);
  if (!map) return nullptr;
  if (map->nodes.empty() || map->cameras.empty()) {
    Fail(error, options.map_path.string() + ": the map has no nodes or no camera");
    return nullptr;
  }
  s->map_ = std::move(*map);
  RenumberNodes(&s->map_);

  simulation::TrajectoryOptions topt;
  topt.metres_per_unit = options.metres_per_unit;
  topt.walk_speed_mps = options.walk_speed_mps;
  const std::optional<simulation::Trajectory> along_map = simulation::TrajectoryFromMap(s->map_, topt, error);
  if (!along_map) return nullptr;
  const core::HorizontalFrame& frame = along_map->frame();
  const simulation::SensorModel model;  // calibrated on ILC site1/F3 (simcal)
  simulation::FingerprintStats fp;
  if (!simulation::AttachSimulatedFingerprints(&s->map_, frame, model, options.seed, &fp, error)) return nullptr;
  // The map as the localizer component makes it (what EM-LOC runs on; A2 / A3 rank its graph).
  s->device_map_ = lc::MakeCameraMap(s->map_, options.metres_per_unit, sidechannel::WifiFingerprintOptions{},
                                     options.map_path.stem().string(), error);
  if (!s->device_map_) return nullptr;
  if (!SameFrame(s->device_map_->frame, frame)) {
    Fail(error, "the device map's floor frame differs from the one the simulated fingerprints were placed in");
    return nullptr;
  }
  log << "policy: map " << s->map_.nodes.size() << " nodes, " << s->map_.points.size() << " points; SIMULATED fingerprints on "
      << fp.nodes << " nodes (" << fp.mean_aps_per_node << " APs per node)\n";

  // Ground truth: the reference aligned to the map, walked in the map's floor frame.
  core::Sim3d map_from_model;
  core::RobustAlignment alignment;
  const std::optional<simulation::Trajectory> reference = simulation::TrajectoryFromColmapModelInMap(
      options.reference_dir, s->map_, topt, error, &map_from_model, &alignment);
  if (!reference) return nullptr;
  s->alignment_inliers_ = alignment.num_inliers;
  s->alignment_outliers_ = alignment.inliers.size() - alignment.num_inliers;
  const std::optional<mapping::ColmapModel> colmap = mapping::ReadColmapModel(ModelFolder(options.reference_dir), error);
  if (!colmap) return nullptr;
  std::unordered_map<std::string, core::Rigid3d> model_pose;
  std::vector<Eigen::Vector3d> centres;
  for (const auto& [id, image] : colmap->images) {
    model_pose[FileName(image.name)] = image.world_from_camera;
    centres.push_back(image.world_from_camera.translation);
  }
  double extent = 0.0;
  for (size_t i = 0; i < centres.size(); ++i) {
    for (size_t j = i + 1; j < centres.size(); ++j) extent = std::max(extent, (centres[i] - centres[j]).norm());
  }
  s->max_translation_error_ = 0.01 * extent * map_from_model.scale;
  s->reference_images_ = colmap->images.size();

  std::set<std::string> map_images;
  for (const core::Node& n : s->map_.nodes) map_images.insert(FileName(n.image_name));
  std::vector<simulation::TrajectoryPose> query;
  size_t candidates = 0;
  for (const simulation::TrajectoryPose& p : reference->poses()) {
    const std::string name = FileName(p.image_name);
    if (map_images.count(name)) ++s->common_images_;
    if (map_images.count(name) || !image_set.count(name)) continue;
    if (candidates++ % options.every != 0) continue;
    if (options.max_frames > 0 && query.size() >= options.max_frames) break;
    query.push_back(p);
  }
  if (query.size() < 2) {
    Fail(error, options.images_dir.string() + ": " + std::to_string(query.size()) +
                    " query frame(s) (images of the folder in the reference but not in the map); at least 2 are needed");
    return nullptr;
  }
  const simulation::Trajectory walk(query, reference->frame(), reference->source(), reference->scale_note(),
                                    reference->cameras());

  // SIMULATED robot trace along the query walk, in the world the fingerprints came from; the
  // device's streams are its wheel odometry, WiFi scans and magnetometer as the localizer
  // component receives them, plus the query frames' image files.
  const simulation::SimulatedWorld world(model, options.seed);
  const core::SensorTrace trace =
      simulation::SimulateTrace(walk, world, options.seed + 17, simulation::DeviceKind::kRobot);
  if (trace.odometry.empty()) {
    Fail(error, "the simulated trace has no odometry");
    return nullptr;
  }
  s->streams_ = replay::StreamsFromTrace(trace, simulation::SimulatedOdometryCovariance());
  // A2 / A3's observations: what the device assembles from those streams.
  const std::vector<lc::SideChannelObservation> observations = Observations(*s->device_map_, s->streams_);
  if (observations.empty()) {
    Fail(error, "the simulated walk gives no side-channel observation (too short for a WiFi scan)");
    return nullptr;
  }

  // Frames: the walk from the first frame at or after the first observation; each frame takes the
  // newest observation since the previous one (none: no side-channel update for A2 / A3).
  const core::RosCamera camera = core::ToRosCamera(s->map_.cameras.front());
  size_t next_obs = 0;
  bool started = false;
  for (const simulation::TrajectoryPose& p : walk.poses()) {
    const int64_t stamp = simulation::kSimulationEpochNs + static_cast<int64_t>(std::llround(p.time_s * 1e9));
    std::optional<size_t> obs;  // index of the newest observation since the previous frame
    while (next_obs < observations.size() && observations[next_obs].stamp_ns <= stamp) obs = next_obs++;
    if (!started && !obs) continue;
    ScenarioFrame f;
    f.stamp_ns = stamp;
    f.observation.stamp_ns = stamp;
    if (obs) f.observation = observations[*obs];
    f.world_from_camera = map_from_model.TransformPose(model_pose.at(FileName(p.image_name)));
    s->frames_.push_back(std::move(f));
    replay::ReplayImage image;
    image.stamp_ns = stamp;
    image.path = options.images_dir / FileName(p.image_name);
    image.camera = camera;
    s->streams_.images.push_back(std::move(image));
    started = true;
  }
  if (s->frames_.size() < 2) {
    Fail(error, "fewer than 2 query frames after the first simulated WiFi scan; use more frames");
    return nullptr;
  }

  // A3's training: SIMULATED scans at every map node (2 per node).
  sidechannel::WifiFingerprintOptions wifi_options;
  for (uint32_t i = 0; i < s->device_map_->graph.NumNodes(); ++i) {
    for (uint64_t r = 0; r < 2; ++r) {
      const core::WifiScan scan =
          ScanAt(world, s->device_map_->graph.Position(i), (options.seed << 20) ^ (uint64_t{i} * 4 + r + 1), 0);
      lc::SvmTrainingSample sample;
      sample.wifi = sidechannel::BuildWifiFingerprint({scan}, 0, 0, wifi_options);
      sample.position_m = s->device_map_->graph.Position(i);
      s->svm_samples_.push_back(std::move(sample));
    }
  }

  std::ostringstream d;
  d << "Real images: " << options.images_dir.string() << " (" << images.size() << " images); map "
    << options.map_path.string() << " (" << s->map_.nodes.size() << " nodes, " << s->map_.points.size()
    << " points); reference " << options.reference_dir.string() << " (" << s->reference_images_ << " images, "
    << s->common_images_ << " shared with the map, aligned by a robust 7-DoF similarity on "
    << s->alignment_inliers_ << " inliers and " << s->alignment_outliers_ << " outliers, scale " << map_from_model.scale
    << "); " << s->frames_.size() << " query frames (every " << options.every << " of the non-map frames"
    << (options.max_frames ? ", at most " + std::to_string(options.max_frames) : std::string()) << "), "
    << observations.size() << " simulated WiFi observations; walk extent " << extent * map_from_model.scale
    << " map units, so correct = within " << s->max_translation_error_ << " map units (1 %) and 2 deg; "
    << options.metres_per_unit << " m per map unit ASSUMED; side-channel seed " << options.seed << ".";
  s->description_ = d.str();
  return s;
}

}  // namespace emloc::eval
