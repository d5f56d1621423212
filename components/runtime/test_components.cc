// Two small real DDS components for the launcher's tests and demos
// (launch_configs/ping_pong*.yaml):
//   ping  publishes std_msgs/Header on rt/<topic> every period_ms, the sequence
//         number in stamp.sec (stamp.nanosec 0) and its instance name in
//         frame_id; counts the echoes arriving on rt/<topic>_echo and their
//         round-trip times; with count > 0 it ends the launch after that many echoes.
//   pong  echoes every sample of rt/<topic> on rt/<topic>_echo.
// Both use the reliable state QoS, so a sample sent after discovery is not lost.

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "emloc/runtime/dds.h"
#include "emloc/runtime/registry.h"
#include "std_msgs.h"

namespace emloc::runtime {
namespace {

using Header = std_msgs_msg_dds__Header_;
using Clock = std::chrono::steady_clock;

// Keeps the bookkeeping bounded in a long run.
constexpr size_t kMaxPending = 10000;
constexpr size_t kMaxRtts = 10000;

struct PingOptions {
  // Topic name without the "rt/" prefix; echoes come back on <topic>_echo.
  std::string topic = "emloc/ping";
  // Publishing period in milliseconds.
  int64_t period_ms = 100;
  // End the launch (RequestShutdown) after this many echoes; 0 never.
  int64_t count = 0;
  // Log a summary line every this many samples sent; 0 only at deactivation.
  int64_t report_every = 10;
  // History depth of the reliable state QoS.
  int64_t depth = 10;

  bool Check(std::string* error) const {
    if (topic.empty()) { *error = "topic: must not be empty"; return false; }
    if (period_ms < 1 || period_ms > 3600000) { *error = "period_ms: must be in [1, 3600000]"; return false; }
    if (count < 0) { *error = "count: must be >= 0"; return false; }
    if (report_every < 0) { *error = "report_every: must be >= 0"; return false; }
    if (depth < 1 || depth > 10000) { *error = "depth: must be in [1, 10000]"; return false; }
    return true;
  }
};

struct PongOptions {
  // Topic name without the "rt/" prefix; echoes go to <topic>_echo.
  std::string topic = "emloc/ping";
  // History depth of the reliable state QoS.
  int64_t depth = 10;
  // Test knob: OnDeactivate sleeps this long, a stuck teardown for the
  // launcher's shutdown_timeout_s handling to deal with.
  int64_t deactivate_delay_ms = 0;

  bool Check(std::string* error) const {
    if (topic.empty()) { *error = "topic: must not be empty"; return false; }
    if (depth < 1 || depth > 10000) { *error = "depth: must be in [1, 10000]"; return false; }
    if (deactivate_delay_ms < 0 || deactivate_delay_ms > 3600000) {
      *error = "deactivate_delay_ms: must be in [0, 3600000]";
      return false;
    }
    return true;
  }
};

// Fills options from parameters and checks them; the error names file,
// component and key through Parameters.
template <typename Options>
Status CheckedOptions(Parameters& params, const Options& options) {
  if (!params.status().ok()) return params.status();
  std::string error;
  if (!options.Check(&error)) {
    const std::string key = error.substr(0, error.find(':'));
    params.AddError(key, error.substr(std::min(error.size(), key.size() + 2)));
    return params.status();
  }
  return Status::Ok();
}

class PingComponent : public Component {
 public:
  using Component::Component;

 protected:
  Status OnConfigure() override {
    Parameters& p = parameters();
    p.Require("topic", &options_.topic);
    p.Get("period_ms", &options_.period_ms);
    p.Get("count", &options_.count);
    p.Get("report_every", &options_.report_every);
    p.Get("depth", &options_.depth);
    const Status checked = CheckedOptions(p, options_);
    if (!checked.ok()) return checked;

    const QosProfile qos = QosProfile::State(static_cast<int32_t>(options_.depth));
    writer_ = std::make_unique<Writer<Header>>(participant(), RosTopicName(options_.topic), qos);
    echo_reader_ = std::make_unique<Reader<Header>>(
        participant(), RosTopicName(options_.topic + "_echo"), qos,
        [this](const Header& sample, const dds_sample_info_t&) { OnEcho(sample); });
    LogInfo("publishing on " + writer_->topic_name() + " every " +
            std::to_string(options_.period_ms) + " ms, echoes on " + echo_reader_->topic_name());
    return Status::Ok();
  }

  Status OnActivate() override {
    StartTimer(std::chrono::milliseconds(options_.period_ms), [this] { Publish(); });
    return Status::Ok();
  }

  Status OnDeactivate() override {
    LogInfo(Summary());
    return Status::Ok();
  }

  Status OnCleanup() override {
    // Reader first: its callback uses this component's state.
    echo_reader_.reset();
    writer_.reset();
    return Status::Ok();
  }

 private:
  void Publish() {
    int64_t seq = 0;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      seq = next_seq_++;
      sent_times_[seq] = Clock::now();
      if (sent_times_.size() > kMaxPending) sent_times_.erase(sent_times_.begin());
    }
    Header sample{};
    // The sequence number wraps into int32 stamp.sec, which must stay >= 0.
    sample.stamp.sec = static_cast<int32_t>(seq % 2147483647);
    sample.stamp.nanosec = 0;
    sample.frame_id = const_cast<char*>(name().c_str());
    // No lock held: in one process the echo comes back synchronously on this
    // thread and OnEcho takes the mutex.
    const bool written = writer_->Write(sample);
    bool report = false;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (written) ++sent_;
      report = options_.report_every > 0 && sent_ > 0 && sent_ % options_.report_every == 0;
    }
    if (report) LogInfo(Summary());
  }

  void OnEcho(const Header& sample) {
    bool finished = false;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      auto it = sent_times_.find(sample.stamp.sec);
      if (it == sent_times_.end()) return;  // not ours (another ping), or a duplicate
      rtts_ms_.push_back(std::chrono::duration<double, std::milli>(Clock::now() - it->second).count());
      if (rtts_ms_.size() > kMaxRtts) rtts_ms_.erase(rtts_ms_.begin());
      sent_times_.erase(it);
      ++echoed_;
      if (options_.count > 0 && echoed_ >= options_.count && !finished_) {
        finished_ = true;
        finished = true;
      }
    }
    if (finished) {
      LogInfo(Summary());
      RequestShutdown(std::to_string(options_.count) + " echoes received");
    }
  }

  std::string Summary() {
    std::lock_guard<std::mutex> lock(mutex_);
    double median = 0.0;
    if (!rtts_ms_.empty()) {
      std::vector<double> sorted = rtts_ms_;
      std::nth_element(sorted.begin(), sorted.begin() + sorted.size() / 2, sorted.end());
      median = sorted[sorted.size() / 2];
    }
    char rtt[32];
    std::snprintf(rtt, sizeof(rtt), "%.3f", median);
    return "ping: sent " + std::to_string(sent_) + ", echoed " + std::to_string(echoed_) +
           ", rtt_ms median " + (rtts_ms_.empty() ? std::string("n/a") : std::string(rtt));
  }

  PingOptions options_;
  std::unique_ptr<Writer<Header>> writer_;
  std::unique_ptr<Reader<Header>> echo_reader_;

  std::mutex mutex_;  // guards what follows: timer thread vs DDS listener
  int64_t next_seq_ = 0;
  int64_t sent_ = 0;
  int64_t echoed_ = 0;
  bool finished_ = false;
  std::map<int64_t, Clock::time_point> sent_times_;
  std::vector<double> rtts_ms_;
};

class PongComponent : public Component {
 public:
  using Component::Component;

 protected:
  Status OnConfigure() override {
    Parameters& p = parameters();
    p.Require("topic", &options_.topic);
    p.Get("depth", &options_.depth);
    p.Get("deactivate_delay_ms", &options_.deactivate_delay_ms);
    const Status checked = CheckedOptions(p, options_);
    if (!checked.ok()) return checked;

    const QosProfile qos = QosProfile::State(static_cast<int32_t>(options_.depth));
    // The writer exists before the reader can call back into it.
    writer_ = std::make_unique<Writer<Header>>(participant(), RosTopicName(options_.topic + "_echo"), qos);
    reader_ = std::make_unique<Reader<Header>>(
        participant(), RosTopicName(options_.topic), qos,
        [this](const Header& sample, const dds_sample_info_t&) { OnSample(sample); });
    LogInfo("echoing " + reader_->topic_name() + " on " + writer_->topic_name());
    return Status::Ok();
  }

  Status OnDeactivate() override {
    if (options_.deactivate_delay_ms > 0) {
      LogWarn("deactivate_delay_ms: stalling teardown for " +
              std::to_string(options_.deactivate_delay_ms) + " ms");
      std::this_thread::sleep_for(std::chrono::milliseconds(options_.deactivate_delay_ms));
    }
    LogInfo("pong: received " + std::to_string(received_.load()) + ", echoed " +
            std::to_string(echoed_.load()));
    return Status::Ok();
  }

  Status OnCleanup() override {
    reader_.reset();
    writer_.reset();
    return Status::Ok();
  }

 private:
  void OnSample(const Header& sample) {
    ++received_;
    // Echo only while active, so an inactive pong is visibly silent.
    if (state() != LifecycleState::kActive) return;
    if (writer_->Write(sample)) ++echoed_;
  }

  PongOptions options_;
  std::unique_ptr<Writer<Header>> writer_;
  std::unique_ptr<Reader<Header>> reader_;
  std::atomic<uint64_t> received_{0};
  std::atomic<uint64_t> echoed_{0};
};

}  // namespace
}  // namespace emloc::runtime

EMLOC_REGISTER_COMPONENT(emloc::runtime::PingComponent, "ping")
EMLOC_REGISTER_COMPONENT(emloc::runtime::PongComponent, "pong")
