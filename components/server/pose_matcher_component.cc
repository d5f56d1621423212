// pose_matcher: serves MatchRequests (topic match_request, keyed by device_id, many devices on
// one topic) with MatchResults (match_result, same key), against one map file. A thin adapter:
// the work is MatchService (match_service.h) over components/matcher.
//
// Parameters:
//   map                   map file (.emloc; required; relative paths also tried beside the launch file)
//   map_id                id requests must name (empty in a request = any); default: the file stem
//   threads               worker threads, each with its own matcher and index cache (default 1)
//   max_features          SIFT features per query image (default 4096)
//   min_inliers           success threshold for requests that carry 0 (default 8, the paper's)
//   max_queue_per_device  pending requests kept per device (default 1: the newest wins)
//   cache_mb              per-node index cache of each worker, MiB (default 512)
//   shard_cache_nodes     0 (default): the whole map in memory; N > 0: node shards read from the
//                         file on demand (MatchService::OpenShards), at most N cached per worker
//   summary_period_s      period of the info-level summary line, 0 = off (default 10)
//   topic_prefix          default "emloc" (components/runtime/topic_names.h)
//   matcher_id            this matcher among several (default "<component name>@<host>:<pid>")
//   liveliness_ms         lease of its MatcherPresence: how soon the others notice it died
//                         (default 1000)
//   takeover_s            requests of other matchers' devices kept this long, to be answered
//                         here when their matcher dies before answering (default 3)
//   watch_period_s        how often the map path is checked for a new file (default 1; 0 = never):
//                         a new file (an atomic replace, as the map_server serves it as a new
//                         version) is loaded beside the old one, then requests use it
//
// Several matchers (components/server/README.md, "Several matchers"): every pose_matcher
// publishes a MatcherPresence (transient-local, automatic liveliness with a lease of
// liveliness_ms) and reads the others'. Every matcher receives every request and queues only
// those of the devices it owns (RequestSplit: weighted rendezvous hashing of device_id over the
// live matchers of the request's map, weight = threads); it keeps the newest request of each
// other device until it sees that request answered on match_result, or for takeover_s. When a
// matcher stops or dies, its presence loses its writer within the lease, the others recompute
// the split and queue the kept, unanswered requests that are now theirs. Alone, a matcher owns
// every device: the behaviour of a single matcher is unchanged.
//
// Queueing (see components/server/README.md): requests are taken from DDS at once and queued
// per device; workers serve devices round-robin. When a device has max_queue_per_device
// requests pending and sends another, its oldest pending request is answered at once with
// success = false and failure "superseded by request <id>", so every request gets exactly one
// MatchResult. Requests the DDS validator rejects (NaN in camera_info, no node ids, more than
// kMaxRequestNodes, empty image; features with inconsistent keypoint / descriptor counts, NaN or
// out-of-image keypoints, more than kMaxQueryFeatures, or sent together with an image) are dropped
// and counted without an answer (their contents cannot be trusted, including the key). A request
// with features (extracted on the device) skips decoding and extraction. Everything else that is
// wrong with a request (corrupt image, zero focal length, unknown nodes, another map, more
// features than max_features) gets success = false and a failure text.

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

#include "emloc/core/file_util.h"
#include "emloc/core/map_io.h"
#include "emloc/core/statistics.h"
#include "emloc/runtime/component.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/registry.h"
#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/runtime/topic_types.h"
#include "emloc/server/match_service.h"
#include "emloc/server/request_queue.h"
#include "emloc/server/request_split.h"
#include "emloc.h"

namespace emloc::server {
namespace {

namespace fs = std::filesystem;
using runtime::Status;
using Clock = std::chrono::steady_clock;

struct PoseMatcherOptions {
  std::string map;                                   // map file
  std::string map_id;                                // default: the file stem
  int threads = 1;                                   // worker threads
  int max_features = 4096;                           // SIFT features per query
  int min_inliers = 8;                               // default success threshold
  int max_queue_per_device = 1;                      // pending requests per device
  double cache_mb = 512.0;                           // index cache per worker (MiB)
  int shard_cache_nodes = 0;                         // > 0: shard mode, nodes cached per worker
  double summary_period_s = 10.0;                    // info summary period, 0 = off
  std::string topic_prefix = runtime::kDefaultTopicPrefix;  // topic namespace
  std::string matcher_id;                            // default: <name>@<host>:<pid>
  int liveliness_ms = 1000;                          // presence lease
  double takeover_s = 3.0;                           // others' requests kept this long
  double watch_period_s = 1.0;                       // map file checked for a new version; 0 = off

  bool Check(std::string* error) const {
    if (map.empty()) return Fail(error, "map must name a map file");
    if (threads < 1 || threads > 64) return Fail(error, "threads must be in [1, 64]");
    if (max_features < 16 || max_features > 100000) return Fail(error, "max_features must be in [16, 100000]");
    if (min_inliers < 4) return Fail(error, "min_inliers must be >= 4");
    if (max_queue_per_device < 1 || max_queue_per_device > 1000) {
      return Fail(error, "max_queue_per_device must be in [1, 1000]");
    }
    if (!(cache_mb >= 1.0)) return Fail(error, "cache_mb must be >= 1");
    if (shard_cache_nodes < 0) return Fail(error, "shard_cache_nodes must be >= 0 (0: the map in memory)");
    if (!(summary_period_s >= 0.0)) return Fail(error, "summary_period_s must be >= 0");
    if (topic_prefix.empty()) return Fail(error, "topic_prefix must not be empty");
    if (matcher_id.size() > 64) return Fail(error, "matcher_id must have at most 64 characters");
    if (liveliness_ms < 100 || liveliness_ms > 60000) return Fail(error, "liveliness_ms must be in [100, 60000]");
    if (!(takeover_s >= 0.0 && takeover_s <= 60.0)) return Fail(error, "takeover_s must be in [0, 60]");
    if (!(watch_period_s >= 0.0 && watch_period_s <= 3600.0)) return Fail(error, "watch_period_s must be in [0, 3600]");
    return true;
  }
  static bool Fail(std::string* error, const std::string& why) {
    *error = why;
    return false;
  }
};

struct Pending {
  MatchQuery query;
  builtin_interfaces_msg_dds__Time_ stamp{};
  Clock::time_point received;
};

// One version of the map file and its per-worker services (read-only once built).
struct LoadedMap {
  std::unique_ptr<core::Map> map;                       // in-memory mode
  std::vector<std::unique_ptr<MatchService>> services;  // one per worker
};

class PoseMatcher : public runtime::Component {
 public:
  using Component::Component;

 protected:
  Status OnConfigure() override {
    auto& p = parameters();
    p.Require("map", &options_.map);
    p.Get("map_id", &options_.map_id);
    p.Get("threads", &options_.threads);
    p.Get("max_features", &options_.max_features);
    p.Get("min_inliers", &options_.min_inliers);
    p.Get("max_queue_per_device", &options_.max_queue_per_device);
    p.Get("cache_mb", &options_.cache_mb);
    p.Get("shard_cache_nodes", &options_.shard_cache_nodes);
    p.Get("summary_period_s", &options_.summary_period_s);
    p.Get("topic_prefix", &options_.topic_prefix);
    p.Get("matcher_id", &options_.matcher_id);
    p.Get("liveliness_ms", &options_.liveliness_ms);
    p.Get("takeover_s", &options_.takeover_s);
    p.Get("watch_period_s", &options_.watch_period_s);
    if (!p.status().ok()) return p.status();
    std::string error;
    if (!options_.Check(&error)) return Status::Error(p.file() + ": component '" + name() + "': " + error);
    if (options_.matcher_id.empty()) options_.matcher_id = DefaultMatcherId();

    path_ = ResolveFile(options_.map);
    const fs::path& path = path_;
    if (options_.map_id.empty()) options_.map_id = path.stem().string();
    const auto start = Clock::now();
    service_options_.map_id = options_.map_id;
    service_options_.features.max_num_features = options_.max_features;
    service_options_.pose.min_inliers = options_.min_inliers;
    service_options_.matcher.cache_bytes = static_cast<uint64_t>(options_.cache_mb * 1024.0 * 1024.0);
    service_options_.matcher.cache_nodes = static_cast<uint32_t>(options_.shard_cache_nodes);
    if (!service_options_.Check(&error)) return Status::Error("pose_matcher '" + name() + "': " + error);
    std::string what;
    // Before the read: a file replaced while it is read is another identity, loaded by WatchMap.
    seen_ = core::FileIdentity::Of(path_).value_or(core::FileIdentity{});
    loaded_ = Load(&what, &error);
    if (!loaded_) return Status::Error("pose_matcher '" + name() + "': " + error);
    result_writer_.emplace(participant(),
                           runtime::RosTopicName(runtime::MatchResultTopic(options_.topic_prefix)),
                           runtime::QosProfile::State(runtime::kStateDepth));
    // The reader asks for no lease (infinite), so it sees matchers with any liveliness_ms; each
    // writer's own lease decides how soon its death is noticed.
    presence_reader_.emplace(participant(),
                             runtime::RosTopicName(runtime::MatcherPresenceTopic(options_.topic_prefix)),
                             runtime::QosProfile::Presence(std::chrono::milliseconds(0)));
    self_ = MatcherShare{options_.matcher_id, options_.map_id, static_cast<uint32_t>(options_.threads)};
    split_ = RequestSplit({self_});
    LogInfo("map '" + options_.map_id + "' (" + path.filename().string() + "): " + what + ", loaded in " +
            Ms(std::chrono::duration<double, std::milli>(Clock::now() - start).count()) + "; " + std::to_string(options_.threads) + " worker(s), max " +
            std::to_string(options_.max_queue_per_device) + " pending request(s) per device; matcher id '" +
            options_.matcher_id + "'");
    return Status::Ok();
  }

  Status OnActivate() override {
    queue_ = std::make_unique<FairRequestQueue<Pending>>(options_.max_queue_per_device);
    for (int i = 0; i < options_.threads; ++i) {
      workers_.emplace_back([this, i] { WorkerLoop(static_cast<size_t>(i)); });
    }
    if (options_.watch_period_s > 0.0) {
      StartTimer(std::chrono::duration_cast<std::chrono::nanoseconds>(
                     std::chrono::duration<double>(options_.watch_period_s)),
                 [this] { WatchMap(); });
    }
    runtime::ReaderOptions reader_options;
    // Requests are only queued here, but answering a superseded one publishes: keep that off
    // the requester's thread (in-process delivery is synchronous, see dds.h).
    reader_options.dispatch = runtime::Dispatch::kOwnThread;
    request_reader_.emplace(
        participant(), runtime::RosTopicName(runtime::MatchRequestTopic(options_.topic_prefix)),
        runtime::QosProfile::State(runtime::kStateDepth),
        [this](const emloc_msg_dds__MatchRequest_& sample, const dds_sample_info_t&) { OnRequest(sample); },
        reader_options);
    // Answers of the other matchers release the requests kept for a takeover. Own thread: this
    // matcher's own answers arrive synchronously inside Write(), which runs under split_mutex_.
    result_reader_.emplace(
        participant(), runtime::RosTopicName(runtime::MatchResultTopic(options_.topic_prefix)),
        runtime::QosProfile::State(runtime::kStateDepth),
        [this](const emloc_msg_dds__MatchResult_& r, const dds_sample_info_t&) { OnAnswer(r); }, reader_options);
    // Announced once serving: the others hand this matcher its share from now on.
    presence_writer_.emplace(participant(),
                             runtime::RosTopicName(runtime::MatcherPresenceTopic(options_.topic_prefix)),
                             runtime::QosProfile::Presence(std::chrono::milliseconds(options_.liveliness_ms)));
    emloc_msg_dds__MatcherPresence_ presence{};
    runtime::CopyBounded(options_.matcher_id, presence.matcher_id);
    runtime::CopyBounded(options_.map_id, presence.map_id);
    presence.workers = static_cast<uint32_t>(options_.threads);
    runtime::CopyBounded(HostName(), presence.host);
    presence.pid = static_cast<uint32_t>(::getpid());
    presence_writer_->WriteChecked(presence);
    RefreshSplit();
    // A tenth of the lease: a dead matcher's devices move within about 1.1 leases.
    StartTimer(std::chrono::milliseconds(std::max(10, options_.liveliness_ms / 10)), [this] { RefreshSplit(); });
    if (options_.summary_period_s > 0.0) {
      StartTimer(std::chrono::duration_cast<std::chrono::nanoseconds>(
                     std::chrono::duration<double>(options_.summary_period_s)),
                 [this] { LogSummary(); });
    }
    return Status::Ok();
  }

  Status OnDeactivate() override {
    invalid_at_stop_ = request_reader_->stats().invalid;
    request_reader_.reset();  // no new requests
    result_reader_.reset();
    // Unregistered: the other matchers take over this one's devices at once, not after the lease.
    presence_writer_.reset();
    {
      std::lock_guard<std::mutex> lock(split_mutex_);
      standby_.clear();
    }
    for (Pending& left : queue_->Close()) Answer(left, Failed("pose matcher shutting down"));
    for (std::thread& t : workers_) t.join();
    workers_.clear();
    LogSummary();
    return Status::Ok();
  }

  Status OnCleanup() override {
    presence_reader_.reset();
    result_writer_.reset();
    std::lock_guard<std::mutex> lock(loaded_mutex_);
    loaded_.reset();
    return Status::Ok();
  }

 private:

  static std::string HostName() {
    char host[256] = {};
    if (::gethostname(host, sizeof(host) - 1) != 0 || host[0] == '\0') return "unknown-host";
    return host;
  }

  // Unique per process and readable: "pose_matcher@server1:4242".
  std::string DefaultMatcherId() const {
    std::string id = name() + "@" + HostName() + ":" + std::to_string(::getpid());
    if (id.size() > 64) id = id.substr(id.size() - 64);  // the pid end is the unique part
    return id;
  }

  // Reads the live matchers; when the set changed, queues the kept requests that are now this
  // matcher's. Also drops kept requests older than takeover_s. Runs on the timer thread.
  void RefreshSplit() {
    std::vector<MatcherShare> live{self_};
    presence_reader_->ReadAlive([&live](const emloc_msg_dds__MatcherPresence_& p) {
      live.push_back(MatcherShare{p.matcher_id, p.map_id, p.workers});
    });
    RequestSplit split(std::move(live));
    size_t taken = 0;
    std::string change;
    {
      std::lock_guard<std::mutex> lock(split_mutex_);
      const auto now = Clock::now();
      const auto keep = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(options_.takeover_s));
      const bool changed = !split.SameAs(split_);
      if (changed) {
        change = std::to_string(split.matchers().size()) + " matcher(s) live:";
        for (const MatcherShare& m : split.matchers()) change += " " + m.id;
        split_ = std::move(split);
      }
      for (auto it = standby_.begin(); it != standby_.end();) {
        if (now - it->second.received > keep) {
          it = standby_.erase(it);
        } else if (changed && split_.OwnerOf(it->first, it->second.query.map_id) == self_.id) {
          Queue(std::move(it->second));
          ++taken;
          it = standby_.erase(it);
        } else {
          ++it;
        }
      }
    }
    taken_over_.fetch_add(taken);
    if (!change.empty()) {
      LogInfo(change + (taken == 0 ? "" : "; took over " + std::to_string(taken) + " pending request(s)"));
    }
  }

  // The map file at path_ with one MatchService per worker; nullptr with *error.
  std::shared_ptr<LoadedMap> Load(std::string* what, std::string* error) {
    auto loaded = std::make_shared<LoadedMap>();
    if (options_.shard_cache_nodes > 0) {
      // Each worker reads its own shards (a MapReader has one file position).
      for (int i = 0; i < options_.threads; ++i) {
        std::unique_ptr<MatchService> s = MatchService::OpenShards(path_, service_options_, error);
        if (!s) return nullptr;
        loaded->services.push_back(std::move(s));
      }
      *what = std::to_string(loaded->services.front()->num_nodes()) + " nodes, shards read on demand (at most " +
              std::to_string(options_.shard_cache_nodes) + " cached per worker)";
    } else {
      std::optional<core::Map> map = core::ReadMap(path_, error);
      if (!map) return nullptr;
      loaded->map = std::make_unique<core::Map>(std::move(*map));
      for (int i = 0; i < options_.threads; ++i) {
        loaded->services.push_back(std::make_unique<MatchService>(*loaded->map, service_options_));
      }
      *what = std::to_string(loaded->map->nodes.size()) + " nodes, " + std::to_string(loaded->map->points.size()) +
              " points";
    }
    return loaded;
  }

  std::shared_ptr<LoadedMap> Loaded() {
    std::lock_guard<std::mutex> lock(loaded_mutex_);
    return loaded_;
  }

  // On the timer: a new file at the map's path (an atomic replace) is loaded beside the current
  // one and then replaces it; requests in progress finish on the old one. A file that does not
  // load is logged and the old map kept.
  void WatchMap() {
    const std::optional<core::FileIdentity> now = core::FileIdentity::Of(path_);
    if (!now || *now == seen_) return;
    seen_ = *now;
    const auto start = Clock::now();
    std::string what, error;
    std::shared_ptr<LoadedMap> next = Load(&what, &error);
    if (!next) {
      LogWarn("the map file changed but does not load, still matching against the old one: " + error);
      return;
    }
    {
      std::lock_guard<std::mutex> lock(loaded_mutex_);
      loaded_ = next;
    }
    LogInfo("new map file for '" + options_.map_id + "': " + what + ", loaded in " +
            Ms(std::chrono::duration<double, std::milli>(Clock::now() - start).count()) + "; requests from now on use it");
  }

  // An answer on match_result (any matcher's): the kept copy of that request is not needed.
  void OnAnswer(const emloc_msg_dds__MatchResult_& r) {
    std::lock_guard<std::mutex> lock(split_mutex_);
    const auto it = standby_.find(r.device_id);
    if (it != standby_.end() && it->second.query.request_id <= r.request_id) standby_.erase(it);
  }

  static std::string Ms(double ms) {
    char buf[32];
    std::snprintf(buf, sizeof(buf), "%.1f ms", ms);
    return buf;
  }

  static matcher::QueryFeatures FeaturesFromMessage(const emloc_msg_dds__QueryFeatures_& f) {
    matcher::QueryFeatures features;
    features.image_width = static_cast<int>(f.image_width);
    features.image_height = static_cast<int>(f.image_height);
    const uint32_t n = std::min(f.keypoints._length / 2, f.descriptors._length / 128);
    features.keypoints.reserve(n);
    for (uint32_t i = 0; i < n; ++i) features.keypoints.emplace_back(f.keypoints._buffer[2 * i], f.keypoints._buffer[2 * i + 1]);
    features.descriptors = cv::Mat(static_cast<int>(n), 128, CV_8U, f.descriptors._buffer).clone();
    return features;
  }

  static MatchAnswer Failed(const std::string& why) {
    MatchAnswer answer;
    answer.failure = why;
    return answer;
  }

  void OnRequest(const emloc_msg_dds__MatchRequest_& sample) {
    Pending pending;
    pending.received = Clock::now();
    pending.stamp = sample.header.stamp;
    MatchQuery& q = pending.query;
    q.device_id = sample.device_id;
    q.request_id = sample.request_id;
    q.map_id = sample.map_id;
    q.node_ids.assign(sample.node_ids._buffer, sample.node_ids._buffer + sample.node_ids._length);
    q.image.assign(sample.image.data._buffer, sample.image.data._buffer + sample.image.data._length);
    const auto& info = sample.camera_info;
    q.camera.width = info.width;
    q.camera.height = info.height;
    std::copy(info.k, info.k + 9, q.camera.k);
    q.camera.distortion_model = info.distortion_model == nullptr ? "" : info.distortion_model;
    q.camera.d.assign(info.d._buffer, info.d._buffer + info.d._length);
    q.min_inliers = sample.min_inliers;
    // Features from the device (the validator checked their sizes): the service skips extraction.
    if (sample.features.keypoints._length > 0) q.features = FeaturesFromMessage(sample.features);
    requests_.fetch_add(1);
    // Under the split's lock, so that a request taken over by RefreshSplit and a newer one of
    // the same device are queued in their order.
    std::lock_guard<std::mutex> lock(split_mutex_);
    if (split_.OwnerOf(q.device_id, q.map_id) != self_.id) {
      // Another matcher's device: kept (the newest per device) in case that matcher dies.
      ++not_owned_;
      if (standby_.size() < kMaxStandbyDevices || standby_.count(q.device_id) > 0) {
        const std::string device = q.device_id;
        standby_[device] = std::move(pending);
      }
      return;
    }
    standby_.erase(q.device_id);  // ours now: an older kept request of it is superseded
    Queue(std::move(pending));
  }

  // Queues a request this matcher owns; answers the one it displaces. Call under split_mutex_
  // (Answer publishes; no reader callback in this process takes that lock).
  void Queue(Pending pending) {
    const std::string device = pending.query.device_id;
    const uint64_t id = pending.query.request_id;
    for (Pending& stale : queue_->Push(device, std::move(pending))) {
      superseded_.fetch_add(1);
      LogDebug("device " + device + ": request " + std::to_string(stale.query.request_id) +
               " superseded by request " + std::to_string(id));
      Answer(stale, Failed("superseded by request " + std::to_string(id)));
    }
  }

  void WorkerLoop(size_t worker) {
    while (std::optional<Pending> pending = queue_->Pop()) {
      MatchAnswer answer;
      // The map version of this request (a new one replaces it between requests, WatchMap).
      const std::shared_ptr<LoadedMap> loaded = Loaded();
      try {
        answer = loaded->services[worker]->Process(pending->query);
      } catch (const std::exception& e) {
        // A bug or a broken precondition in the library; the request still gets its answer.
        answer = Failed(std::string("internal error: ") + e.what());
        LogError("device " + pending->query.device_id + " request " +
                 std::to_string(pending->query.request_id) + ": " + e.what());
      }
      Answer(*pending, answer);
    }
  }

  void Answer(const Pending& pending, const MatchAnswer& answer) {
    emloc_msg_dds__MatchResult_ msg{};
    runtime::CopyBounded(pending.query.device_id, msg.device_id);
    msg.request_id = pending.query.request_id;
    msg.header.stamp = pending.stamp;
    std::string frame = options_.map_id;
    msg.header.frame_id = frame.data();
    msg.success = answer.success;
    msg.num_matches = answer.num_matches;
    msg.num_inliers = std::min(answer.num_inliers, answer.num_matches);
    std::vector<uint32_t> nodes = answer.node_ids;
    msg.node_ids._buffer = nodes.data();
    msg.node_ids._length = static_cast<uint32_t>(nodes.size());
    msg.node_ids._maximum = msg.node_ids._length;
    auto& pose = msg.world_from_camera.pose;
    pose.orientation.w = 1.0;
    if (answer.success) {
      const core::Rigid3d& t = answer.world_from_camera;
      pose.position.x = t.translation.x();
      pose.position.y = t.translation.y();
      pose.position.z = t.translation.z();
      const Eigen::Quaterniond q = t.rotation.normalized();
      pose.orientation.x = q.x();
      pose.orientation.y = q.y();
      pose.orientation.z = q.z();
      pose.orientation.w = q.w();
      CovarianceToRos(answer.covariance, msg.world_from_camera.covariance);
    }
    msg.extract_ms = static_cast<float>(answer.extract_ms);
    msg.match_ms = static_cast<float>(answer.match_ms);
    msg.ransac_ms = static_cast<float>(answer.ransac_ms);
    runtime::CopyBounded(answer.failure, msg.failure);
    result_writer_->WriteChecked(msg);

    const double latency_ms =
        std::chrono::duration<double, std::milli>(Clock::now() - pending.received).count();
    {
      std::lock_guard<std::mutex> lock(stats_mutex_);
      ++answered_;
      if (answer.success) ++successes_;
      latencies_ms_.push_back(latency_ms);
    }
    LogDebug("device " + pending.query.device_id + " request " +
             std::to_string(pending.query.request_id) + ": " +
             (answer.success ? "success" : "failed (" + answer.failure + ")") + ", " +
             std::to_string(answer.num_inliers) + "/" + std::to_string(answer.num_matches) +
             " inliers, extract " + Ms(answer.extract_ms) + ", match " + Ms(answer.match_ms) +
             ", ransac " + Ms(answer.ransac_ms) + ", latency " + Ms(latency_ms));
  }

  void LogSummary() {
    std::vector<double> latencies;
    uint64_t answered = 0, successes = 0;
    {
      std::lock_guard<std::mutex> lock(stats_mutex_);
      latencies.swap(latencies_ms_);
      answered = answered_;
      successes = successes_;
    }
    const uint64_t invalid = request_reader_ ? request_reader_->stats().invalid : invalid_at_stop_;
    std::string split;
    {
      std::lock_guard<std::mutex> lock(split_mutex_);
      if (split_.matchers().size() > 1 || not_owned_ > 0 || taken_over_.load() > 0) {
        split = "; " + std::to_string(split_.matchers().size()) + " matcher(s) live, " + std::to_string(not_owned_) +
                " left to others, " + std::to_string(taken_over_.load()) + " taken over";
      }
    }
    LogInfo("summary: " + std::to_string(requests_.load()) + " requests, " +
            std::to_string(answered) + " answered, " + std::to_string(successes) + " successes, " +
            std::to_string(superseded_.load()) + " superseded, " + std::to_string(invalid) +
            " invalid dropped; p50 latency " +
            (latencies.empty() ? std::string("n/a") : Ms(core::Median(latencies))) + " over the last " +
            std::to_string(latencies.size()) + split);
  }

  // Devices whose newest request is kept for a takeover (at most one request each).
  static constexpr size_t kMaxStandbyDevices = 4096;

  PoseMatcherOptions options_;
  fs::path path_;
  MatchServiceOptions service_options_;
  std::mutex loaded_mutex_;              // guards loaded_ (the pointer; a LoadedMap is read-only)
  std::shared_ptr<LoadedMap> loaded_;    // the map version requests are matched against
  core::FileIdentity seen_;              // the map path's file as WatchMap last saw it (timer thread)
  std::optional<runtime::Writer<emloc_msg_dds__MatchResult_>> result_writer_;
  std::optional<runtime::Reader<emloc_msg_dds__MatchRequest_>> request_reader_;
  std::optional<runtime::Reader<emloc_msg_dds__MatchResult_>> result_reader_;
  std::optional<runtime::Writer<emloc_msg_dds__MatcherPresence_>> presence_writer_;
  std::optional<runtime::StateReader<emloc_msg_dds__MatcherPresence_>> presence_reader_;
  MatcherShare self_;
  std::mutex split_mutex_;  // guards split_, standby_, not_owned_; held while queueing
  RequestSplit split_;
  // The newest unanswered request of each device another matcher owns.
  std::map<std::string, Pending> standby_;
  uint64_t not_owned_ = 0;
  std::atomic<uint64_t> taken_over_{0};
  std::unique_ptr<FairRequestQueue<Pending>> queue_;
  std::vector<std::thread> workers_;
  std::atomic<uint64_t> requests_{0};
  std::atomic<uint64_t> superseded_{0};
  uint64_t invalid_at_stop_ = 0;
  std::mutex stats_mutex_;
  uint64_t answered_ = 0;
  uint64_t successes_ = 0;
  std::vector<double> latencies_ms_;  // since the last summary
};

}  // namespace
}  // namespace emloc::server

EMLOC_REGISTER_COMPONENT(emloc::server::PoseMatcher, "pose_matcher")
