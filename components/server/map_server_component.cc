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
//
// Requests for another map_id are ignored (another server may serve it, debug log). Unknown node
// ids are logged and skipped; a request with more than kMaxRequestNodes ids or none is dropped
// by the DDS validator. Each MapNode names the request it answers (requested_by, request_id);
// MapNode is reliable but volatile: a device creates its map_node reader before it asks.
// The file is opened once: the bytes served, the version and the shards all come from that one
// open file, even if the path is replaced while the server runs.

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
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

  bool Check(std::string* error) const {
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

class MapServer : public runtime::Component {
 public:
  using Component::Component;

 protected:
  Status OnConfigure() override {
    auto& p = parameters();
    p.Require("map", &options_.map);
    p.Get("map_id", &options_.map_id);
    p.Get("topic_prefix", &options_.topic_prefix);
    if (!p.status().ok()) return p.status();
    std::string error;
    if (!options_.Check(&error)) return Status::Error(p.file() + ": component '" + name() + "': " + error);
    const fs::path path = ResolveFile(options_.map);
    if (options_.map_id.empty()) options_.map_id = path.stem().string();
    if (options_.map_id.size() > 64) {
      return Status::Error("map_server '" + name() + "': map_id '" + options_.map_id + "' is longer than 64 characters");
    }
    const auto start = std::chrono::steady_clock::now();
    if (!OpenFile(path, &error)) return Status::Error("map_server '" + name() + "': " + error);
    const double open_ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
    for (const core::Camera& camera : reader_.header().cameras) cameras_[camera.camera_id] = camera;

    // MapInfo: the header's counts and one summary per node (the node records, not the points).
    const core::MapSummary summary = reader_.Summary();
    for (uint32_t id : reader_.NodeIds()) {
      std::optional<core::Node> node = reader_.LoadNode(id, &error);
      if (!node) return Status::Error("map_server '" + name() + "': " + error);
      emloc_msg_dds__NodeSummary_ s{};
      s.node_id = id;
      s.position_in_world.x = node->world_from_camera.translation.x();
      s.position_in_world.y = node->world_from_camera.translation.y();
      s.position_in_world.z = node->world_from_camera.translation.z();
      s.visible_points = static_cast<uint32_t>(node->visible_point_ids.size());
      node_summaries_.push_back(s);
      node_ids_.insert(id);
    }
    units_ = summary.units;
    scale_source_ = core::ScaleSourceName(summary.scale_source);
    info_ = emloc_msg_dds__MapInfo_{};
    runtime::CopyBounded(options_.map_id, info_.map_id);
    info_.format_version = summary.format_version;
    runtime::CopyBounded(units_, info_.units);
    runtime::CopyBounded(scale_source_, info_.scale_source);
    info_.node_count = summary.num_nodes;
    info_.point_count = summary.num_points;
    info_.edge_count = summary.num_edges;
    info_.trace_count = summary.num_traces;
    info_.bytes = summary.num_bytes;
    info_.version = version_;
    info_.nodes._buffer = node_summaries_.data();
    info_.nodes._length = static_cast<uint32_t>(node_summaries_.size());
    info_.nodes._maximum = info_.nodes._length;

    const std::string& prefix = options_.topic_prefix;
    info_writer_.emplace(participant(), runtime::RosTopicName(runtime::MapInfoTopic(prefix)),
                         runtime::QosProfile::Map(1));
    node_writer_.emplace(participant(), runtime::RosTopicName(runtime::MapNodeTopic(prefix)),
                         runtime::QosProfile::State(runtime::kStateDepth));
    bytes_writer_.emplace(participant(), runtime::RosTopicName(runtime::MapBytesTopic(prefix)),
                          runtime::QosProfile::State(runtime::kStateDepth));
    char version[32];
    std::snprintf(version, sizeof(version), "%016llx", static_cast<unsigned long long>(version_));
    LogInfo("map '" + options_.map_id + "' (" + path.filename().string() + "): " +
            std::to_string(summary.num_nodes) + " nodes, " + std::to_string(summary.num_points) +
            " points, " + std::to_string(summary.num_bytes) + " bytes, version " + version + " (read in " +
            std::to_string(static_cast<int>(open_ms)) + " ms); points load on request, bytes served to devices");
    return Status::Ok();
  }

  Status OnActivate() override {
    if (!info_writer_->WriteChecked(info_)) return Status::Error("map_server '" + name() + "': MapInfo not published");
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
            std::to_string(bytes_refused_) + " refused, " + std::to_string(bytes_stats.invalid) + " invalid dropped)");
    return Status::Ok();
  }

  Status OnCleanup() override {
    bytes_writer_.reset();
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
    node_writer_.reset();
    info_writer_.reset();
    node_summaries_.clear();
    node_ids_.clear();
    cameras_.clear();
    reader_ = core::MapReader();
    return Status::Ok();
  }

 private:

  // Opens `path` once: fd_ (the bytes served, the version) and reader_ (the shards) read the same
  // file; a path replaced between the two opens is detected (inode) and refused.
  bool OpenFile(const fs::path& path, std::string* error) {
    fd_ = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd_ < 0) {
      *error = path.string() + ": cannot open: " + std::strerror(errno);
      return false;
    }
    struct stat opened {};
    if (::fstat(fd_, &opened) != 0 || !S_ISREG(opened.st_mode)) {
      *error = path.string() + ": not a regular file";
      return false;
    }
    file_bytes_ = static_cast<uint64_t>(opened.st_size);
    std::vector<unsigned char> buffer(1 << 20);
    uint64_t h = core::kFnv1a64Basis;
    for (uint64_t offset = 0; offset < file_bytes_;) {
      const ssize_t n = ::pread(fd_, buffer.data(), buffer.size(), static_cast<off_t>(offset));
      if (n <= 0) {
        *error = path.string() + ": read failed at byte " + std::to_string(offset);
        return false;
      }
      h = core::Fnv1a64(buffer.data(), static_cast<size_t>(n), h);
      offset += static_cast<uint64_t>(n);
    }
    version_ = h;
    if (!reader_.Open(path, error)) return false;
    struct stat now {};
    if (::stat(path.c_str(), &now) != 0 || now.st_ino != opened.st_ino || now.st_dev != opened.st_dev) {
      *error = path.string() + ": the file was replaced while it was opened; start again";
      return false;
    }
    return true;
  }

  // On the byte reader's own thread; pread keeps no file position, so it needs no lock.
  void OnBytesRequest(const emloc_msg_dds__MapBytesRequest_& request) {
    if (options_.map_id != request.map_id) return;  // another server's map
    ++bytes_requests_;
    emloc_msg_dds__MapBytes_ answer{};
    runtime::CopyBounded(std::string(request.device_id), answer.device_id);
    answer.request_id = request.request_id;
    runtime::CopyBounded(options_.map_id, answer.map_id);
    answer.version = version_;
    answer.offset = request.offset;
    answer.file_bytes = file_bytes_;
    std::vector<uint8_t> data;
    std::string failure;
    if (request.version != version_) {
      char text[128];
      std::snprintf(text, sizeof(text), "version %016llx is not served (serving %016llx)",
                    static_cast<unsigned long long>(request.version), static_cast<unsigned long long>(version_));
      failure = text;
    } else if (request.offset > file_bytes_) {
      failure = "offset " + std::to_string(request.offset) + " is past the end (" + std::to_string(file_bytes_) +
                " bytes)";
    } else {
      data.resize(static_cast<size_t>(std::min<uint64_t>(request.length, file_bytes_ - request.offset)));
      size_t done = 0;
      while (done < data.size()) {
        const ssize_t n = ::pread(fd_, data.data() + done, data.size() - done,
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

  // On the reader's own thread (one at a time), so reader_ needs no lock.
  void OnRequest(const emloc_msg_dds__MapShardRequest_& request) {
    const std::string device = request.device_id;
    if (options_.map_id != request.map_id) {
      LogDebug("ignoring shard request of " + device + " for map '" + request.map_id + "'");
      return;
    }
    ++requests_;
    std::set<uint32_t> done;
    for (uint32_t i = 0; i < request.node_ids._length; ++i) {
      const uint32_t id = request.node_ids._buffer[i];
      if (!done.insert(id).second) continue;
      if (node_ids_.count(id) == 0) {
        ++unknown_nodes_;
        LogWarn("shard request " + std::to_string(request.request_id) + " of " + device +
                ": node " + std::to_string(id) + " is not in map '" + options_.map_id + "', skipped");
        continue;
      }
      std::string error;
      std::optional<core::NodeShard> shard = reader_.LoadNodeShard(id, &error);
      if (!shard) {
        LogError("node " + std::to_string(id) + ": " + error);
        continue;
      }
      auto camera = cameras_.find(shard->node.camera_id);
      if (camera == cameras_.end()) {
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

  MapServerOptions options_;
  core::MapReader reader_;
  std::unordered_map<uint32_t, core::Camera> cameras_;
  std::set<uint32_t> node_ids_;
  std::vector<emloc_msg_dds__NodeSummary_> node_summaries_;
  std::string units_;
  std::string scale_source_;
  emloc_msg_dds__MapInfo_ info_{};
  std::optional<runtime::Writer<emloc_msg_dds__MapInfo_>> info_writer_;
  std::optional<runtime::Writer<emloc_msg_dds__MapNode_>> node_writer_;
  std::optional<runtime::Reader<emloc_msg_dds__MapShardRequest_>> request_reader_;
  std::optional<runtime::Writer<emloc_msg_dds__MapBytes_>> bytes_writer_;
  std::optional<runtime::Reader<emloc_msg_dds__MapBytesRequest_>> bytes_reader_;
  int fd_ = -1;              // the map file, opened once (OpenFile)
  uint64_t file_bytes_ = 0;
  uint64_t version_ = 0;     // FNV-1a of the file's bytes
  uint64_t bytes_requests_ = 0;  // written on the byte reader's thread, read after it stopped
  uint64_t bytes_served_ = 0;
  uint64_t bytes_refused_ = 0;
  uint64_t requests_ = 0;  // written on the reader thread, read after it stopped
  uint64_t shards_sent_ = 0;
  uint64_t unknown_nodes_ = 0;
};

}  // namespace
}  // namespace emloc::server

EMLOC_REGISTER_COMPONENT(emloc::server::MapServer, "map_server")
