// map_server: loads a map file lazily (header, index and the node records; points only when a
// shard is asked for), publishes MapInfo on map_info with the map QoS (reliable,
// transient-local, keep-last 1 per map_id), so devices that join later still get it, and answers
// MapShardRequests (map_shard_request) with one MapNode per requested node (map_node): pose,
// camera and the visible points with their descriptors. A thin adapter over core::MapReader.
// It also serves the file's bytes (map_bytes_request -> map_bytes, at most kMaxMapBytes per
// answer), so that a device without the file reads the map through server::RemoteMapFile as it
// would read a local file. MapInfo.version is the file's content id (64-bit FNV-1a of its bytes);
// a byte request naming another version is answered with a failure, never with other bytes.
//
// Parameters:
//   map           map file (.emloc; required; relative paths also tried beside the launch file)
//   map_id        the id MapInfo and MapNode carry and requests must name; default: the file stem
//   topic_prefix  default "emloc" (components/runtime/topic_names.h)
//   watch_period_s  how often the path is checked for a new file (default 1; 0 = never): a new
//                 file there (an atomic replace) is served as a new version (MapInfo again, with
//                 its version); the previous version's bytes stay readable for devices reading it
//
// Requests for another map_id are ignored (another server may serve it, debug log). Unknown node
// ids are logged and skipped; a request with more than kMaxRequestNodes ids or none is dropped
// by the DDS validator. Each MapNode names the request it answers (requested_by, request_id);
// MapNode is reliable but volatile: a device creates its map_node reader before it asks.

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <unordered_map>
#include <vector>

#include "emloc/core/file_util.h"
#include "emloc/core/hash.h"
#include "emloc/core/map_io.h"
#include "emloc/runtime/component.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/registry.h"
#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/runtime/topic_types.h"
#include "emloc.h"

namespace emloc::server {
namespace {

namespace fs = std::filesystem;
using runtime::Status;

struct MapServerOptions {
  std::string map;                                          // map file
  std::string map_id;                                       // default: the file stem
  std::string topic_prefix = runtime::kDefaultTopicPrefix;  // topic namespace
  double watch_period_s = 1.0;                              // 0: the file is read once

  bool Check(std::string* error) const {
    if (!(watch_period_s >= 0.0 && watch_period_s <= 3600.0)) {
      *error = "watch_period_s must be in [0, 3600] (0: off)";
      return false;
    }
    if (map.empty()) {
      *error = "map must name a map file";
      return false;
    }
    if (map_id.size() > 64) {
      *error = "map_id must have at most 64 characters";
      return false;
    }
    if (topic_prefix.empty()) {
      *error = "topic_prefix must not be empty";
      return false;
    }
    return true;
  }
};

// Fills a MapNode whose sequences point into `points` and `params` (kept alive by the caller).
void ToMapNode(const core::NodeShard& shard, const core::Camera& camera, const std::string& map_id,
               std::vector<emloc_msg_dds__MapPoint_>* points, std::vector<double>* params,
               emloc_msg_dds__MapNode_* msg) {
  runtime::CopyBounded(map_id, msg->map_id);
  msg->node_id = shard.node.node_id;
  const core::Rigid3d& t = shard.node.world_from_camera;
  msg->world_from_camera.position.x = t.translation.x();
  msg->world_from_camera.position.y = t.translation.y();
  msg->world_from_camera.position.z = t.translation.z();
  const Eigen::Quaterniond q = t.rotation.normalized();
  msg->world_from_camera.orientation.x = q.x();
  msg->world_from_camera.orientation.y = q.y();
  msg->world_from_camera.orientation.z = q.z();
  msg->world_from_camera.orientation.w = q.w();
  msg->camera_model_id = static_cast<uint32_t>(camera.model);
  msg->width = static_cast<uint32_t>(camera.width);
  msg->height = static_cast<uint32_t>(camera.height);
  *params = camera.params;
  msg->camera_params._buffer = params->data();
  msg->camera_params._length = static_cast<uint32_t>(params->size());
  msg->camera_params._maximum = msg->camera_params._length;
  points->assign(shard.points.size(), emloc_msg_dds__MapPoint_{});
  for (size_t i = 0; i < shard.points.size(); ++i) {
    const core::Point& p = shard.points[i];
    emloc_msg_dds__MapPoint_& out = (*points)[i];
    out.point_id = p.point_id;
    out.position_in_world.x = p.point_in_world.x();
    out.position_in_world.y = p.point_in_world.y();
    out.position_in_world.z = p.point_in_world.z();
    std::copy(p.descriptor.begin(), p.descriptor.end(), out.descriptor);
    out.track_length = p.track_length;
  }
  msg->points._buffer = points->data();
  msg->points._length = static_cast<uint32_t>(points->size());
  msg->points._maximum = msg->points._length;
}

// One version of the map file, opened once: the bytes served, the version and the shards all
// come from this one open file, even when the path is replaced later.
struct ServedMap {
  ~ServedMap() {
    if (fd >= 0) ::close(fd);
  }
  int fd = -1;
  core::FileIdentity identity;  // of the opened file: a replaced or rewritten path differs
  uint64_t file_bytes = 0;
  uint64_t version = 0;     // FNV-1a of the file's bytes
  core::MapReader reader;   // used by the shard reader's thread only
  std::unordered_map<uint32_t, core::Camera> cameras;
  std::set<uint32_t> node_ids;
  std::vector<emloc_msg_dds__NodeSummary_> node_summaries;
  std::string units, scale_source;
  emloc_msg_dds__MapInfo_ info{};  // points into node_summaries
};

// Opens `path`: fd (bytes, version) and reader (shards) read the same file; a path replaced
// or rewritten between the two opens is detected (FileIdentity) and refused. nullptr with *error.
std::shared_ptr<ServedMap> OpenServedMap(const fs::path& path, const std::string& map_id, std::string* error) {
  auto m = std::make_shared<ServedMap>();
  m->fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (m->fd < 0) {
    *error = path.string() + ": cannot open: " + std::strerror(errno);
    return nullptr;
  }
  struct stat opened {};
  const std::optional<core::FileIdentity> identity = core::FileIdentity::OfDescriptor(m->fd);
  if (::fstat(m->fd, &opened) != 0 || !S_ISREG(opened.st_mode) || !identity) {
    *error = path.string() + ": not a regular file";
    return nullptr;
  }
  m->identity = *identity;
  m->file_bytes = m->identity.size;
  std::vector<unsigned char> buffer(1 << 20);
  uint64_t h = core::kFnv1a64Basis;
  for (uint64_t offset = 0; offset < m->file_bytes;) {
    const ssize_t n = ::pread(m->fd, buffer.data(), buffer.size(), static_cast<off_t>(offset));
    if (n <= 0) {
      *error = path.string() + ": read failed at byte " + std::to_string(offset);
      return nullptr;
    }
    h = core::Fnv1a64(buffer.data(), static_cast<size_t>(n), h);
    offset += static_cast<uint64_t>(n);
  }
  m->version = h;
  if (!m->reader.Open(path, error)) return nullptr;
  if (core::FileIdentity::Of(path) != m->identity) {
    *error = path.string() + ": the file was replaced while it was opened; try again";
    return nullptr;
  }
  for (const core::Camera& camera : m->reader.header().cameras) m->cameras[camera.camera_id] = camera;
  // MapInfo: the header's counts and one summary per node (the node records, not the points).
  const core::MapSummary summary = m->reader.Summary();
  for (uint32_t id : m->reader.NodeIds()) {
    std::optional<core::Node> node = m->reader.LoadNode(id, error);
    if (!node) return nullptr;
    emloc_msg_dds__NodeSummary_ s{};
    s.node_id = id;
    s.position_in_world.x = node->world_from_camera.translation.x();
    s.position_in_world.y = node->world_from_camera.translation.y();
    s.position_in_world.z = node->world_from_camera.translation.z();
    s.visible_points = static_cast<uint32_t>(node->visible_point_ids.size());
    m->node_summaries.push_back(s);
    m->node_ids.insert(id);
  }
  m->units = summary.units;
  m->scale_source = core::ScaleSourceName(summary.scale_source);
  emloc_msg_dds__MapInfo_& info = m->info;
  runtime::CopyBounded(map_id, info.map_id);
  info.format_version = summary.format_version;
  runtime::CopyBounded(m->units, info.units);
  runtime::CopyBounded(m->scale_source, info.scale_source);
  info.node_count = summary.num_nodes;
  info.point_count = summary.num_points;
  info.edge_count = summary.num_edges;
  info.trace_count = summary.num_traces;
  info.bytes = summary.num_bytes;
  info.version = m->version;
  info.nodes._buffer = m->node_summaries.data();
  info.nodes._length = static_cast<uint32_t>(m->node_summaries.size());
  info.nodes._maximum = info.nodes._length;
  return m;
}

class MapServer : public runtime::Component {
 public:
  using Component::Component;

 protected:
  Status OnConfigure() override {
    auto& p = parameters();
    p.Require("map", &options_.map);
    p.Get("map_id", &options_.map_id);
    p.Get("topic_prefix", &options_.topic_prefix);
    p.Get("watch_period_s", &options_.watch_period_s);
    if (!p.status().ok()) return p.status();
    std::string error;
    if (!options_.Check(&error)) return Status::Error(p.file() + ": component '" + name() + "': " + error);
    path_ = ResolveFile(options_.map);
    if (options_.map_id.empty()) options_.map_id = path_.stem().string();
    if (options_.map_id.size() > 64) {
      return Status::Error("map_server '" + name() + "': map_id '" + options_.map_id + "' is longer than 64 characters");
    }
    const auto start = std::chrono::steady_clock::now();
    std::shared_ptr<ServedMap> map = OpenServedMap(path_, options_.map_id, &error);
    if (!map) return Status::Error("map_server '" + name() + "': " + error);
    const double open_ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    current_ = map;
    versions_.push_back(map);
    seen_ = map->identity;

    const std::string& prefix = options_.topic_prefix;
    info_writer_.emplace(participant(), runtime::RosTopicName(runtime::MapInfoTopic(prefix)),
                         runtime::QosProfile::Map(1));
    node_writer_.emplace(participant(), runtime::RosTopicName(runtime::MapNodeTopic(prefix)),
                         runtime::QosProfile::State(runtime::kStateDepth));
    bytes_writer_.emplace(participant(), runtime::RosTopicName(runtime::MapBytesTopic(prefix)),
                          runtime::QosProfile::State(runtime::kStateDepth));
    LogInfo("map '" + options_.map_id + "' (" + path_.filename().string() + "): " + Describe(*map) + " (read in " +
            std::to_string(static_cast<int>(open_ms)) + " ms); points load on request, bytes served to devices" +
            (options_.watch_period_s > 0.0 ? "; a new file at this path is served as a new version" : ""));
    return Status::Ok();
  }

  Status OnActivate() override {
    if (!info_writer_->WriteChecked(current_->info)) {
      return Status::Error("map_server '" + name() + "': MapInfo not published");
    }
    runtime::ReaderOptions reader_options;
    reader_options.dispatch = runtime::Dispatch::kOwnThread;  // loads from disk and publishes
    request_reader_.emplace(
        participant(), runtime::RosTopicName(runtime::MapShardRequestTopic(options_.topic_prefix)),
        runtime::QosProfile::State(runtime::kStateDepth),
        [this](const emloc_msg_dds__MapShardRequest_& r, const dds_sample_info_t&) { OnRequest(r); },
        reader_options);
    bytes_reader_.emplace(
        participant(), runtime::RosTopicName(runtime::MapBytesRequestTopic(options_.topic_prefix)),
        runtime::QosProfile::State(runtime::kStateDepth),
        [this](const emloc_msg_dds__MapBytesRequest_& r, const dds_sample_info_t&) { OnBytesRequest(r); },
        reader_options);
    if (options_.watch_period_s > 0.0) {
      StartTimer(std::chrono::duration_cast<std::chrono::nanoseconds>(
                     std::chrono::duration<double>(options_.watch_period_s)),
                 [this] { Watch(); });
    }
    return Status::Ok();
  }

  Status OnDeactivate() override {
    const runtime::ReaderStats stats = request_reader_->stats();
    const runtime::ReaderStats bytes_stats = bytes_reader_->stats();
    request_reader_.reset();
    bytes_reader_.reset();
    LogInfo("served " + std::to_string(shards_sent_) + " shards for " + std::to_string(requests_) +
            " requests (" + std::to_string(unknown_nodes_) + " unknown node ids, " +
            std::to_string(stats.invalid) + " invalid requests dropped); " + std::to_string(bytes_served_) +
            " map bytes for " + std::to_string(bytes_requests_) + " byte requests (" +
            std::to_string(bytes_refused_) + " refused, " + std::to_string(bytes_stats.invalid) +
            " invalid dropped); " + std::to_string(switches_) + " new version(s) served");
    return Status::Ok();
  }

  Status OnCleanup() override {
    bytes_writer_.reset();
    node_writer_.reset();
    info_writer_.reset();
    std::lock_guard<std::mutex> lock(mutex_);
    versions_.clear();
    current_.reset();
    return Status::Ok();
  }

 private:
  static std::string Describe(const ServedMap& m) {
    return std::to_string(m.info.node_count) + " nodes, " + std::to_string(m.info.point_count) + " points, " +
           std::to_string(m.file_bytes) + " bytes, version " + core::HexId(m.version);
  }

  std::shared_ptr<ServedMap> Current() {
    std::lock_guard<std::mutex> lock(mutex_);
    return current_;
  }

  // On the timer: when the file at the path changed (an atomic replace, a copy), serve it as the
  // new version: its MapInfo replaces the old one; the old version's bytes stay readable for the
  // devices still reading it (the last kKeptVersions versions). A file that does not open is
  // logged once and the old version kept.
  void Watch() {
    const std::optional<core::FileIdentity> now = core::FileIdentity::Of(path_);
    if (!now || *now == seen_) return;
    seen_ = *now;
    std::string error;
    std::shared_ptr<ServedMap> map = OpenServedMap(path_, options_.map_id, &error);
    if (!map) {
      LogWarn("the map file changed but does not open, still serving version " + core::HexId(Current()->version) + ": " +
              error);
      return;
    }
    seen_ = map->identity;
    std::shared_ptr<ServedMap> old = Current();
    if (map->version == old->version) return;  // the same bytes (touched, copied again)
    {
      std::lock_guard<std::mutex> lock(mutex_);
      current_ = map;
      versions_.push_back(map);
      while (versions_.size() > kKeptVersions) versions_.erase(versions_.begin());
      ++switches_;
    }
    info_writer_->WriteChecked(map->info);
    LogInfo("new version of map '" + options_.map_id + "': " + Describe(*map) + " (was " + core::HexId(old->version) + ")");
  }

  // On the byte reader's own thread; pread keeps no file position, so it needs no lock.
  void OnBytesRequest(const emloc_msg_dds__MapBytesRequest_& request) {
    if (options_.map_id != request.map_id) return;  // another server's map
    ++bytes_requests_;
    std::shared_ptr<ServedMap> map;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      for (const auto& v : versions_) {
        if (v->version == request.version) map = v;
      }
    }
    const std::shared_ptr<ServedMap> current = Current();
    emloc_msg_dds__MapBytes_ answer{};
    runtime::CopyBounded(std::string(request.device_id), answer.device_id);
    answer.request_id = request.request_id;
    runtime::CopyBounded(options_.map_id, answer.map_id);
    answer.version = map ? map->version : current->version;
    answer.offset = request.offset;
    answer.file_bytes = map ? map->file_bytes : current->file_bytes;
    std::vector<uint8_t> data;
    std::string failure;
    if (!map) {
      failure = "version " + core::HexId(request.version) + " is not served (serving " + core::HexId(current->version) + ")";
    } else if (request.offset > map->file_bytes) {
      failure = "offset " + std::to_string(request.offset) + " is past the end (" + std::to_string(map->file_bytes) +
                " bytes)";
    } else {
      data.resize(static_cast<size_t>(std::min<uint64_t>(request.length, map->file_bytes - request.offset)));
      size_t done = 0;
      while (done < data.size()) {
        const ssize_t n = ::pread(map->fd, data.data() + done, data.size() - done,
                                  static_cast<off_t>(request.offset + done));
        if (n <= 0) {
          failure = "read failed at byte " + std::to_string(request.offset + done);
          break;
        }
        done += static_cast<size_t>(n);
      }
      if (!failure.empty()) data.clear();
    }
    if (!failure.empty()) {
      ++bytes_refused_;
      LogWarn("byte request " + std::to_string(request.request_id) + " of " + request.device_id + ": " + failure);
    }
    runtime::CopyBounded(failure, answer.failure);
    runtime::BorrowSequence(data, &answer.data);
    if (bytes_writer_->WriteChecked(answer)) bytes_served_ += data.size();
  }

  // On the shard reader's own thread (one at a time): the current version's reader is used by
  // this thread only.
  void OnRequest(const emloc_msg_dds__MapShardRequest_& request) {
    const std::string device = request.device_id;
    if (options_.map_id != request.map_id) {
      LogDebug("ignoring shard request of " + device + " for map '" + request.map_id + "'");
      return;
    }
    ++requests_;
    const std::shared_ptr<ServedMap> map = Current();
    std::set<uint32_t> done;
    for (uint32_t i = 0; i < request.node_ids._length; ++i) {
      const uint32_t id = request.node_ids._buffer[i];
      if (!done.insert(id).second) continue;
      if (map->node_ids.count(id) == 0) {
        ++unknown_nodes_;
        LogWarn("shard request " + std::to_string(request.request_id) + " of " + device +
                ": node " + std::to_string(id) + " is not in map '" + options_.map_id + "', skipped");
        continue;
      }
      std::string error;
      std::optional<core::NodeShard> shard = map->reader.LoadNodeShard(id, &error);
      if (!shard) {
        LogError("node " + std::to_string(id) + ": " + error);
        continue;
      }
      auto camera = map->cameras.find(shard->node.camera_id);
      if (camera == map->cameras.end()) {
        LogError("node " + std::to_string(id) + ": camera " + std::to_string(shard->node.camera_id) + " missing");
        continue;
      }
      emloc_msg_dds__MapNode_ msg{};
      std::vector<emloc_msg_dds__MapPoint_> points;
      std::vector<double> params;
      ToMapNode(*shard, camera->second, options_.map_id, &points, &params, &msg);
      runtime::CopyBounded(device, msg.requested_by);
      msg.request_id = request.request_id;
      if (node_writer_->WriteChecked(msg)) ++shards_sent_;
    }
    LogDebug("shard request " + std::to_string(request.request_id) + " of " + device + ": " +
             std::to_string(done.size()) + " node(s)");
  }

  static constexpr size_t kKeptVersions = 2;  // the current and the one before

  MapServerOptions options_;
  fs::path path_;
  core::FileIdentity seen_;  // the path's file as the watch last saw it
  std::mutex mutex_;     // guards current_, versions_, switches_
  std::shared_ptr<ServedMap> current_;
  std::vector<std::shared_ptr<ServedMap>> versions_;  // oldest first, current last
  uint64_t switches_ = 0;
  std::optional<runtime::Writer<emloc_msg_dds__MapInfo_>> info_writer_;
  std::optional<runtime::Writer<emloc_msg_dds__MapNode_>> node_writer_;
  std::optional<runtime::Reader<emloc_msg_dds__MapShardRequest_>> request_reader_;
  std::optional<runtime::Writer<emloc_msg_dds__MapBytes_>> bytes_writer_;
  std::optional<runtime::Reader<emloc_msg_dds__MapBytesRequest_>> bytes_reader_;
  // Written on the readers' threads, read after they stopped.
  uint64_t requests_ = 0;
  uint64_t shards_sent_ = 0;
  uint64_t unknown_nodes_ = 0;
  std::atomic<uint64_t> bytes_requests_{0};
  std::atomic<uint64_t> bytes_served_{0};
  std::atomic<uint64_t> bytes_refused_{0};
};

}  // namespace
}  // namespace emloc::server

EMLOC_REGISTER_COMPONENT(emloc::server::MapServer, "map_server")
