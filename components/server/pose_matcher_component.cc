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

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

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
    if (!p.status().ok()) return p.status();
    std::string error;
    if (!options_.Check(&error)) return Status::Error(p.file() + ": component '" + name() + "': " + error);

    const fs::path path = ResolveFile(options_.map);
    if (options_.map_id.empty()) options_.map_id = path.stem().string();
    const auto start = Clock::now();
    MatchServiceOptions service;
    service.map_id = options_.map_id;
    service.features.max_num_features = options_.max_features;
    service.pose.min_inliers = options_.min_inliers;
    service.matcher.cache_bytes = static_cast<uint64_t>(options_.cache_mb * 1024.0 * 1024.0);
    service.matcher.cache_nodes = static_cast<uint32_t>(options_.shard_cache_nodes);
    if (!service.Check(&error)) return Status::Error("pose_matcher '" + name() + "': " + error);
    std::string what;
    if (options_.shard_cache_nodes > 0) {
      // Each worker reads its own shards (a MapReader has one file position).
      for (int i = 0; i < options_.threads; ++i) {
        std::unique_ptr<MatchService> s = MatchService::OpenShards(path, service, &error);
        if (!s) return Status::Error("pose_matcher '" + name() + "': " + error);
        services_.push_back(std::move(s));
      }
      what = std::to_string(services_.front()->num_nodes()) + " nodes, shards read on demand (at most " +
             std::to_string(options_.shard_cache_nodes) + " cached per worker)";
    } else {
      std::optional<core::Map> map = core::ReadMap(path, &error);
      if (!map) return Status::Error("pose_matcher '" + name() + "': " + error);
      map_ = std::make_unique<core::Map>(std::move(*map));
      for (int i = 0; i < options_.threads; ++i) {
        services_.push_back(std::make_unique<MatchService>(*map_, service));
      }
      what = std::to_string(map_->nodes.size()) + " nodes, " + std::to_string(map_->points.size()) + " points";
    }
    result_writer_.emplace(participant(),
                           runtime::RosTopicName(runtime::MatchResultTopic(options_.topic_prefix)),
                           runtime::QosProfile::State(runtime::kStateDepth));
    LogInfo("map '" + options_.map_id + "' (" + path.filename().string() + "): " + what + ", loaded in " +
            Ms(std::chrono::duration<double, std::milli>(Clock::now() - start).count()) + "; " + std::to_string(options_.threads) + " worker(s), max " +
            std::to_string(options_.max_queue_per_device) + " pending request(s) per device");
    return Status::Ok();
  }

  Status OnActivate() override {
    queue_ = std::make_unique<FairRequestQueue<Pending>>(options_.max_queue_per_device);
    for (size_t i = 0; i < services_.size(); ++i) {
      workers_.emplace_back([this, i] { WorkerLoop(*services_[i]); });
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
    for (Pending& left : queue_->Close()) Answer(left, Failed("pose matcher shutting down"));
    for (std::thread& t : workers_) t.join();
    workers_.clear();
    LogSummary();
    return Status::Ok();
  }

  Status OnCleanup() override {
    result_writer_.reset();
    services_.clear();
    map_.reset();
    return Status::Ok();
  }

 private:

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
    const std::string device = q.device_id;
    const uint64_t id = q.request_id;
    for (Pending& stale : queue_->Push(device, std::move(pending))) {
      superseded_.fetch_add(1);
      LogDebug("device " + device + ": request " + std::to_string(stale.query.request_id) +
               " superseded by request " + std::to_string(id));
      Answer(stale, Failed("superseded by request " + std::to_string(id)));
    }
  }

  void WorkerLoop(MatchService& service) {
    while (std::optional<Pending> pending = queue_->Pop()) {
      MatchAnswer answer;
      try {
        answer = service.Process(pending->query);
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
    LogInfo("summary: " + std::to_string(requests_.load()) + " requests, " +
            std::to_string(answered) + " answered, " + std::to_string(successes) + " successes, " +
            std::to_string(superseded_.load()) + " superseded, " + std::to_string(invalid) +
            " invalid dropped; p50 latency " +
            (latencies.empty() ? std::string("n/a") : Ms(core::Median(latencies))) + " over the last " +
            std::to_string(latencies.size()));
  }

  PoseMatcherOptions options_;
  std::unique_ptr<core::Map> map_;
  std::vector<std::unique_ptr<MatchService>> services_;  // one per worker
  std::optional<runtime::Writer<emloc_msg_dds__MatchResult_>> result_writer_;
  std::optional<runtime::Reader<emloc_msg_dds__MatchRequest_>> request_reader_;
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
