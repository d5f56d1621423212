#include "emloc/replay/replay.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <iterator>
#include <queue>
#include <stdexcept>

#include "emloc/core/time.h"

namespace emloc::replay {

namespace {

using localizer::DeviceLocalizer;
using Clock = std::chrono::steady_clock;
using core::MsSince;

// Kinds in their order at equal stamps.
enum Kind : int { kMagnetic = 0, kMotion = 1, kScan = 2, kImage = 3, kAnswer = 4 };

struct Event {
  int64_t stamp_ns = 0;
  int kind = 0;
  uint64_t seq = 0;       // insertion order: stable among equal (stamp, kind)
  int source = 0;         // within kMotion: 0 step, 1 odometry; within kScan: 0 scan, 1 withheld
  size_t index = 0;       // into its stream, or into the pending answers
  bool operator>(const Event& o) const {
    if (stamp_ns != o.stamp_ns) return stamp_ns > o.stamp_ns;
    if (kind != o.kind) return kind > o.kind;
    return seq > o.seq;
  }
};

// Wall and process CPU time of a span of calls, ms.
struct Spent {
  double ms = 0.0, cpu_ms = 0.0;
  Spent& operator+=(const Spent& o) {
    ms += o.ms;
    cpu_ms += o.cpu_ms;
    return *this;
  }
};

class Stopwatch {
 public:
  Stopwatch() : wall_(Clock::now()), cpu_(core::ProcessCpuMs()) {}
  Spent Elapsed() const { return {MsSince(wall_), core::ProcessCpuMs() - cpu_}; }

 private:
  Clock::time_point wall_;
  double cpu_;
};

bool ReadFile(const std::filesystem::path& path, std::vector<uint8_t>* bytes) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  bytes->assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  return !in.bad();
}

class Driver {
 public:
  Driver(const DeviceStreams& streams, DeviceLocalizer* device, server::MatchService* matcher, std::string map_id,
         const ReplayOptions& options, const AfterInputHook& hook)
      : streams_(streams), device_(device), matcher_(matcher), map_id_(std::move(map_id)), options_(options),
        hook_(hook) {}

  ReplayLog Run() {
    for (size_t i = 0; i < streams_.magnetic.size(); ++i) Push(streams_.magnetic[i].stamp_ns, kMagnetic, 0, i);
    for (size_t i = 0; i < streams_.steps.size(); ++i) Push(streams_.steps[i].stamp_ns, kMotion, 0, i);
    for (size_t i = 0; i < streams_.odometry.size(); ++i) Push(streams_.odometry[i].pose.stamp_ns, kMotion, 1, i);
    for (size_t i = 0; i < streams_.wifi.size(); ++i) Push(streams_.wifi[i].stamp_ns, kScan, 0, i);
    for (size_t i = 0; i < streams_.withheld_scans.size(); ++i) Push(streams_.withheld_scans[i], kScan, 1, i);
    if (matcher_) {
      for (size_t i = 0; i < streams_.images.size(); ++i) Push(streams_.images[i].stamp_ns, kImage, 0, i);
    }
    while (!queue_.empty()) {
      const Event e = queue_.top();
      queue_.pop();
      Apply(e);
    }
    device_->Flush();
    if (hook_) hook_(*device_);
    return std::move(log_);
  }

 private:
  void Push(int64_t stamp_ns, int kind, int source, size_t index) {
    queue_.push(Event{stamp_ns, kind, seq_++, source, index});
  }

  void Apply(const Event& e) {
    const Stopwatch start;
    std::string why;
    bool accepted = false;
    switch (e.kind) {
      case kMagnetic:
        accepted = device_->AddMagnetic(streams_.magnetic[e.index], &why);
        break;
      case kMotion:
        accepted = e.source == 0 ? device_->AddStep(streams_.steps[e.index], &why)
                                 : device_->AddOdometry(streams_.odometry[e.index], &why);
        break;
      case kScan:
        accepted = e.source == 0 ? device_->AddWifiScan(streams_.wifi[e.index], &why)
                                 : device_->AddScanWithoutWifi(streams_.withheld_scans[e.index], &why);
        break;
      case kImage:
        // As the component's OnImage: the newest image is offered to the policy.
        newest_image_ = e.index;
        RecordDeviceTime(e.stamp_ns, MaybeRequest(e.stamp_ns));
        return;
      case kAnswer:
        RecordDeviceTime(e.stamp_ns, ApplyAnswer(e.index));
        return;
    }
    if (!accepted) {
      ++log_.refused_inputs;
      RecordDeviceTime(e.stamp_ns, start.Elapsed());
      return;
    }
    // As the component's AfterInput.
    if (device_->TakeNewEstimate() && options_.record_poses) log_.poses.push_back(device_->Pose());
    Spent device = start.Elapsed();
    if (hook_) hook_(*device_);
    device += MaybeRequest(e.stamp_ns);
    RecordDeviceTime(e.stamp_ns, device);
  }

  void RecordDeviceTime(int64_t stamp_ns, const Spent& spent) {
    if (options_.record_device_times) log_.device_times.push_back({stamp_ns, spent.ms, spent.cpu_ms});
  }

  // Offers the newest image to the policy; returns the device's time (PlanMatch), not the matcher's.
  Spent MaybeRequest(int64_t now_ns) {
    if (!matcher_ || newest_image_ == kNoImage) return {};
    const ReplayImage& image = streams_.images[newest_image_];
    const Stopwatch start;
    const std::optional<localizer::MatchRequestPlan> plan = device_->PlanMatch(image.stamp_ns, now_ns);
    const Spent device = start.Elapsed();
    if (!plan) return device;
    log_.requests.push_back({*plan, now_ns});
    server::MatchQuery query;
    query.request_id = plan->request_id;
    query.map_id = map_id_;
    query.node_ids = plan->map_node_ids;
    query.camera = image.camera;
    query.min_inliers = static_cast<uint32_t>(plan->min_inliers);
    ReplayLog::Answer answer;
    answer.request_id = plan->request_id;
    if (image.features) {
      query.features = image.features;
    } else if (!ReadFile(image.path, &query.image)) {
      ++log_.unreadable_images;
      query.image.clear();  // the service refuses it like any bad image
    }
    const Stopwatch process;
    answer.answer = matcher_->Process(query);
    const Spent spent = process.Elapsed();
    answer.process_ms = spent.ms;
    answer.process_cpu_ms = spent.cpu_ms;
    const server::MatchAnswer& a = answer.answer;
    const double latency_s = options_.fixed_latency_s >= 0.0
                                 ? options_.fixed_latency_s
                                 : (a.extract_ms + a.match_ms + a.ransac_ms) * 1e-3 * options_.latency_scale +
                                       options_.latency_overhead_s;
    answer.arrival_ns = now_ns + static_cast<int64_t>(std::llround(latency_s * 1e9));
    pending_.push_back(std::move(answer));
    Push(pending_.back().arrival_ns, kAnswer, 0, pending_.size() - 1);
    return device;
  }

  // Applies a matcher answer; returns the device's time (AddMatchResult).
  Spent ApplyAnswer(size_t index) {
    ReplayLog::Answer answer = std::move(pending_[index]);
    const server::MatchAnswer& a = answer.answer;
    const Stopwatch start;
    answer.outcome = device_->AddMatchResult(answer.request_id, a.success, a.world_from_camera, a.covariance, &answer.why);
    const Spent device = start.Elapsed();
    if (answer.outcome == DeviceLocalizer::MatchOutcome::kApplied) {
      answer.why.clear();
      if (options_.record_poses) log_.poses.push_back(*device_->last_fix_pose());
      if (hook_) hook_(*device_);
    }
    log_.answers.push_back(std::move(answer));
    return device;
  }

  static constexpr size_t kNoImage = static_cast<size_t>(-1);
  const DeviceStreams& streams_;
  DeviceLocalizer* device_;
  server::MatchService* matcher_;
  std::string map_id_;
  const ReplayOptions& options_;
  const AfterInputHook& hook_;
  std::priority_queue<Event, std::vector<Event>, std::greater<Event>> queue_;
  uint64_t seq_ = 0;
  size_t newest_image_ = kNoImage;
  std::vector<ReplayLog::Answer> pending_;  // by index; applied ones are moved out
  ReplayLog log_;
};

}  // namespace

bool ReplayOptions::Check(std::string* error) const {
  if (!std::isfinite(fixed_latency_s)) {
    *error = "fixed_latency_s must be finite (< 0: measured)";
    return false;
  }
  if (!(latency_scale >= 0.0 && std::isfinite(latency_scale)) ||
      !(latency_overhead_s >= 0.0 && std::isfinite(latency_overhead_s))) {
    *error = "latency_scale and latency_overhead_s must be >= 0";
    return false;
  }
  return true;
}

DeviceStreams StreamsFromTrace(const core::SensorTrace& trace, const core::Matrix6d& odometry_covariance) {
  DeviceStreams streams;
  for (const core::OdometrySample& o : trace.odometry) {
    localizer::OdometryInput input;
    input.pose.stamp_ns = o.stamp_ns;
    input.pose.position_m = Eigen::Vector3d(o.position_m.x(), o.position_m.y(), 0.0);
    input.pose.odom_from_base = Eigen::Quaterniond(Eigen::AngleAxisd(o.yaw_rad, Eigen::Vector3d::UnitZ()));
    input.covariance = o.covariance.isZero(0.0) ? odometry_covariance : o.RosPoseCovariance();
    streams.odometry.push_back(input);
  }
  streams.wifi = trace.wifi;
  streams.magnetic = trace.magnetic;
  return streams;
}

std::vector<localizer::StepInput> StepsFromPdr(const std::vector<odometry::PdrStep>& steps,
                                               const odometry::PdrOptions& pdr) {
  std::vector<localizer::StepInput> out;
  out.reserve(steps.size());
  for (const odometry::PdrStep& s : steps) {
    localizer::StepInput step;
    step.stamp_ns = s.increment.stamp_ns;
    step.length_m = s.length_m;
    step.heading_rad = s.heading_map_rad;
    step.length_variance = pdr.step_length_sigma_m * pdr.step_length_sigma_m;
    step.heading_variance = pdr.heading_sigma_rad * pdr.heading_sigma_rad;
    out.push_back(step);
  }
  return out;
}

std::vector<ReplayImage> ImagesFromTrace(const core::SensorTrace& trace, const std::filesystem::path& trace_dir,
                                         size_t* without_camera) {
  std::vector<const core::CameraInfoSample*> infos;
  for (const core::CameraInfoSample& c : trace.camera_info) infos.push_back(&c);
  std::stable_sort(infos.begin(), infos.end(),
                   [](const core::CameraInfoSample* a, const core::CameraInfoSample* b) { return a->stamp_ns < b->stamp_ns; });
  std::vector<ReplayImage> images;
  size_t missing = 0;
  for (const core::ImageRef& ref : trace.images) {
    const auto after = std::upper_bound(infos.begin(), infos.end(), ref.stamp_ns,
                                        [](int64_t stamp, const core::CameraInfoSample* c) { return stamp < c->stamp_ns; });
    if (after == infos.begin()) {
      ++missing;
      continue;
    }
    ReplayImage image;
    image.stamp_ns = ref.stamp_ns;
    const std::filesystem::path path(ref.path);
    image.path = path.is_absolute() ? path : trace_dir / path;
    image.camera = (*(after - 1))->camera;
    images.push_back(std::move(image));
  }
  std::stable_sort(images.begin(), images.end(),
                   [](const ReplayImage& a, const ReplayImage& b) { return a.stamp_ns < b.stamp_ns; });
  if (without_camera) *without_camera = missing;
  return images;
}

ReplayLog Replay(const DeviceStreams& streams, localizer::DeviceLocalizer* device, server::MatchService* matcher,
                 const std::string& map_id, const ReplayOptions& options, const AfterInputHook& after_input) {
  std::string error;
  if (!options.Check(&error)) throw std::invalid_argument("ReplayOptions: " + error);
  if (device == nullptr) throw std::invalid_argument("Replay: no device");
  return Driver(streams, device, matcher, map_id, options, after_input).Run();
}

}  // namespace emloc::replay
