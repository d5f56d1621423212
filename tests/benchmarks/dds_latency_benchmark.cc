// Publish -> receive round-trip latency of our DDS wrappers (Writer<T> /
// Reader<T>, state QoS: reliable keep-last), 1 KiB payload (a
// sensor_msgs/CompressedImage with 1024 data bytes), over loopback.
//
// Ping-pong: this process writes a ping on one topic; an echo writes every
// ping back on a second topic; the time from write to the echo's arrival is
// one round trip (RTT); one-way latency is reported as RTT / 2.
//   /cross_process  echo = build/bin/emloc_dds_peer (another process, as
//                   ddsperf ping / pong): the number to compare with ddsperf.
//   /in_process     echo = a second Participant in this process: Cyclone
//                   delivers locally and synchronously, no network stack.
//   wait:blocking   the main thread writes, then waits on a condition
//                   variable the listener signals (how components would use
//                   the API; includes one thread wake-up per round trip).
//   wait:listener   the next ping is written from the pong callback itself,
//                   as ddsperf's ping does (cross-process only: in one
//                   process it would re-enter the same reader's listener).
//   own_thread:1    the pong Reader uses Dispatch::kOwnThread (its callback
//                   on the Reader's thread): the cost of that thread hop.
// Run with EMLOC_DDS_DOMAIN=<id> to keep off other users' default domain.
// Counters: p50_rtt_us, p90_rtt_us, p50_one_way_us over every round trip of
// the run (the numbers to read); manual time is the time per iteration: one
// round trip (wait:blocking) or one batch of 100 (wait:listener).
// Compare with ddsperf in the same run: tests/benchmarks/dds_latency_vs_ddsperf.sh

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstring>
#include <filesystem>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <benchmark/benchmark.h>

#include "emloc/runtime/dds.h"
#include "tests/testing/child_process.h"


namespace emloc::runtime {
namespace {

using Payload = sensor_msgs_msg_dds__CompressedImage_;
using namespace std::chrono_literals;

constexpr size_t kPayloadBytes = 1024;
constexpr int kWarmupRoundTrips = 200;
constexpr int kRoundTripsPerBatch = 100;  // wait:listener

int64_t NowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

std::string UniqueTopic(const std::string& name) {
  static int counter = 0;
  return "rt/emloc_bench/" + name + "_" + std::to_string(::getpid()) + "_" +
         std::to_string(counter++);
}

std::filesystem::path PeerPath() {
  if (const char* dir = std::getenv("EMLOC_BIN_DIR")) return std::filesystem::path(dir) / "emloc_dds_peer";
  return std::filesystem::read_symlink("/proc/self/exe").parent_path() / "emloc_dds_peer";
}

// The echo process: build/bin/emloc_dds_peer in echo mode, ready once it says so.
class EchoProcess {
 public:
  EchoProcess(const std::string& ping_topic, const std::string& pong_topic)
      : child_({PeerPath().string(), "echo", ping_topic, pong_topic, "600000"}) {
    if (!child_.WaitForLine("ready", 10s)) throw std::runtime_error("echo peer not ready");
  }

 private:
  emloc::testing::ChildProcess child_;
};

// The ping side, plus (in process) the echo side on its own participant.
class PingPong {
 public:
  PingPong(bool cross_process, bool from_listener, Dispatch pong_dispatch)
      : from_listener_(from_listener),
        ping_topic_(UniqueTopic("ping")),
        pong_topic_(UniqueTopic("pong")),
        bytes_(kPayloadBytes, 0x5A) {
    sample_.format = const_cast<char*>("jpeg");
    sample_.header.frame_id = const_cast<char*>("bench");
    sample_.data._buffer = bytes_.data();
    sample_.data._length = sample_.data._maximum = static_cast<uint32_t>(bytes_.size());
    if (cross_process) {
      echo_process_ = std::make_unique<EchoProcess>(ping_topic_, pong_topic_);
    } else {
      echo_participant_ = std::make_unique<Participant>(DomainFromEnvironment());
      echo_writer_ = std::make_unique<Writer<Payload>>(*echo_participant_, pong_topic_, QosProfile::State());
      echo_reader_ = std::make_unique<Reader<Payload>>(
          *echo_participant_, ping_topic_, QosProfile::State(),
          [this](const Payload& s, const dds_sample_info_t&) { echo_writer_->Write(s); });
    }
    ping_ = std::make_unique<Writer<Payload>>(participant_, ping_topic_, QosProfile::State());
    pong_ = std::make_unique<Reader<Payload>>(
        participant_, pong_topic_, QosProfile::State(),
        [this](const Payload& s, const dds_sample_info_t&) { OnPong(s); },
        ReaderOptions{pong_dispatch});
    if (!ping_->WaitForReaders(1, 10s) || !pong_->WaitForWriters(1, 10s)) {
      throw std::runtime_error("ping/pong did not match");
    }
  }

  ~PingPong() {
    // Readers before the writers their callbacks use.
    pong_.reset();
    echo_reader_.reset();
  }

  // One round trip, blocking; returns its RTT in ns, -1 on timeout.
  int64_t RoundTripBlocking() {
    const uint64_t seq = ++seq_;
    const int64_t t0 = Send(seq);
    std::unique_lock<std::mutex> lock(mutex_);
    if (!cv_.wait_for(lock, 2s, [&] { return last_pong_seq_ >= seq; })) return -1;
    return last_pong_ns_ - t0;
  }

  // kRoundTripsPerBatch round trips driven from the pong callback; returns
  // the batch's wall time in ns, -1 on timeout.
  int64_t BatchFromListener() {
    remaining_ = kRoundTripsPerBatch;
    const int64_t t0 = NowNs();
    Send(++seq_);
    std::unique_lock<std::mutex> lock(mutex_);
    if (!cv_.wait_for(lock, 10s, [&] { return remaining_.load() == 0; })) return -1;
    return NowNs() - t0;
  }

  std::vector<int64_t>& rtts() { return rtts_; }

 private:
  int64_t Send(uint64_t seq) {
    std::memcpy(bytes_.data(), &seq, sizeof(seq));
    const int64_t now = NowNs();
    sample_.header.stamp.sec = static_cast<int32_t>(now / 1000000000);
    sample_.header.stamp.nanosec = static_cast<uint32_t>(now % 1000000000);
    ping_->Write(sample_);
    return now;
  }

  void OnPong(const Payload& s) {
    const int64_t now = NowNs();
    uint64_t seq = 0;
    std::memcpy(&seq, s.data._buffer, sizeof(seq));
    const int64_t sent = int64_t{s.header.stamp.sec} * 1000000000 + s.header.stamp.nanosec;
    if (from_listener_) {
      if (remaining_.load() <= 0) return;  // a late echo after a timed-out batch
      rtts_.push_back(now - sent);  // only this thread touches rtts_ until the batch ends
      if (remaining_.fetch_sub(1) > 1) {
        Send(++seq_);
        return;
      }
      std::lock_guard<std::mutex> lock(mutex_);
      cv_.notify_all();
      return;
    }
    std::lock_guard<std::mutex> lock(mutex_);
    last_pong_seq_ = seq;
    last_pong_ns_ = now;
    cv_.notify_all();
  }

  const bool from_listener_;
  const std::string ping_topic_;
  const std::string pong_topic_;
  std::vector<uint8_t> bytes_;
  Payload sample_{};
  std::unique_ptr<EchoProcess> echo_process_;
  std::unique_ptr<Participant> echo_participant_;
  std::unique_ptr<Writer<Payload>> echo_writer_;
  std::unique_ptr<Reader<Payload>> echo_reader_;
  Participant participant_{DomainFromEnvironment()};
  std::unique_ptr<Writer<Payload>> ping_;
  std::unique_ptr<Reader<Payload>> pong_;
  std::mutex mutex_;
  std::condition_variable cv_;
  std::atomic<uint64_t> seq_{0};
  uint64_t last_pong_seq_ = 0;
  int64_t last_pong_ns_ = 0;
  std::atomic<int> remaining_{0};
  std::vector<int64_t> rtts_;
};

double PercentileUs(std::vector<int64_t> values, double q) {
  if (values.empty()) return 0.0;
  const size_t k = std::min(values.size() - 1, static_cast<size_t>(q * (values.size() - 1) + 0.5));
  std::nth_element(values.begin(), values.begin() + static_cast<long>(k), values.end());
  return static_cast<double>(values[k]) / 1000.0;
}

void BM_DdsRoundTrip(benchmark::State& state) {
  const bool cross_process = state.range(0) == 1;
  const bool from_listener = state.range(1) == 1;
  const Dispatch dispatch = state.range(2) == 1 ? Dispatch::kOwnThread : Dispatch::kListener;
  std::unique_ptr<PingPong> pingpong;
  try {
    pingpong = std::make_unique<PingPong>(cross_process, from_listener, dispatch);
  } catch (const std::exception& e) {
    state.SkipWithError(e.what());
    return;
  }
  std::vector<int64_t> rtts;
  // Warm-up in the measured mode (connections, buffers, caches), not counted.
  if (from_listener) {
    for (int i = 0; i < kWarmupRoundTrips / kRoundTripsPerBatch; ++i) pingpong->BatchFromListener();
    pingpong->rtts().clear();
  } else {
    for (int i = 0; i < kWarmupRoundTrips; ++i) pingpong->RoundTripBlocking();
  }
  for (auto _ : state) {
    if (from_listener) {
      const int64_t batch = pingpong->BatchFromListener();
      if (batch < 0) {
        state.SkipWithError("round trip timed out");
        break;
      }
      state.SetIterationTime(static_cast<double>(batch) * 1e-9);
    } else {
      const int64_t rtt = pingpong->RoundTripBlocking();
      if (rtt < 0) {
        state.SkipWithError("round trip timed out");
        break;
      }
      rtts.push_back(rtt);
      state.SetIterationTime(static_cast<double>(rtt) * 1e-9);
    }
  }
  if (from_listener) rtts = pingpong->rtts();
  state.counters["p50_rtt_us"] = PercentileUs(rtts, 0.5);
  state.counters["p90_rtt_us"] = PercentileUs(rtts, 0.9);
  state.counters["p50_one_way_us"] = PercentileUs(rtts, 0.5) / 2.0;
  state.counters["round_trips"] = static_cast<double>(rtts.size());
  state.SetBytesProcessed(static_cast<int64_t>(rtts.size() * kPayloadBytes * 2));
}

// The same number of round trips per variant (kRoundTrips); a listener-mode
// iteration is a batch of kRoundTripsPerBatch.
constexpr int kRoundTrips = 20000;

BENCHMARK(BM_DdsRoundTrip)
    ->ArgNames({"cross_process", "listener", "own_thread"})
    ->Args({1, 0, 0})
    ->Args({1, 0, 1})
    ->Args({0, 0, 0})
    ->Iterations(kRoundTrips)
    ->UseManualTime()
    ->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_DdsRoundTrip)
    ->ArgNames({"cross_process", "listener", "own_thread"})
    ->Args({1, 1, 0})
    ->Iterations(kRoundTrips / kRoundTripsPerBatch)
    ->UseManualTime()
    ->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace emloc::runtime

BENCHMARK_MAIN();
