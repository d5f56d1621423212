// Fault drill of the scale-out (issue: one map served over DDS, point 3): two pose_matcher
// processes serve one deployment of 8 devices, each device sending a MatchRequest at 2 Hz
// (features of a REAL bundled corridor frame, extracted here once, against the bundled REAL
// corridor map). The two matchers split the devices between them (MatcherPresence + weighted
// rendezvous hashing, components/server/README.md "Several matchers"). One is SIGKILLed: the
// other must answer every device again, and no request of the devices it already served may go
// unanswered. The time from the kill to each device's next answer is printed (the issue's
// target is 5 s; a test never asserts a time).

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <thread>

#include "emloc/core/map_io.h"
#include "emloc/matcher/features.h"
#include "emloc/matcher/image_input.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/server/request_split.h"
#include "emloc/server/server_test_util.h"
#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;
using server::testing::RequestData;

struct Answer {
  std::string device;
  uint64_t request_id = 0;
  dds_instance_handle_t writer = 0;
  Clock::time_point arrived;
  std::string failure;
  bool success = false;
};

double Seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

TEST(MatcherFailoverTest, TwoMatchersShareEightDevicesAndTheSurvivorTakesOverAfterAKill) {
  const fs::path source = testing::SourceDir();
  const fs::path map_path = source / "data/sample/corridor_floor1/corridor_map.emloc";
  std::string error;
  const auto map = core::ReadMap(map_path, &error);
  ASSERT_TRUE(map) << error;

  // One real request: frame 1's features against the nodes of the walk's start.
  RequestData base;
  base.node_ids = {map->nodes[0].node_id, map->nodes[1].node_id, map->nodes[2].node_id};
  base.SetCamera(core::ToRosCamera(map->cameras.front()));
  const std::vector<uint8_t> jpeg =
      server::testing::ReadBytes(source / "data/sample/corridor_floor1/frame00001.jpg");
  const auto gray = matcher::DecodeQueryImage(jpeg, {}, &error);
  ASSERT_TRUE(gray) << error;
  matcher::FeatureExtractorOptions extractor;
  extractor.max_num_features = 1000;
  base.SetFeatures(matcher::ExtractFeatures(*gray, extractor));

  testing::TempDir dir;
  const std::string prefix = "emloc_failover_test_" + std::to_string(::getpid());
  const fs::path config = dir.path() / "matchers.yaml";
  {
    std::ofstream out(config);
    out << "launch:\n  shutdown_timeout_s: 3\ncomponents:\n";
    for (const char* m : {"matcher1", "matcher2"}) {
      out << "  " << m << ": {type: pose_matcher, process: " << m << ", parameters: {map: " << map_path.string()
          << ", threads: 1, max_features: 1000, matcher_id: " << m
          << ", liveliness_ms: 1000, summary_period_s: 2, topic_prefix: " << prefix << "}}\n";
    }
  }
  const std::string launch = (testing::BinDir() / "emloc_launch").string();
  std::map<std::string, std::unique_ptr<testing::ChildProcess>> matchers;
  for (const char* m : {"matcher1", "matcher2"}) {
    matchers[m] = std::make_unique<testing::ChildProcess>(
        std::vector<std::string>{launch, config.string(), "--process", m}, true);
  }
  auto outputs = [&] {
    std::string all;
    for (auto& [name, p] : matchers) {
      p->DrainOutput(0ms);
      all += "\n--- " + name + "\n" + p->output();
    }
    return all;
  };

  runtime::Participant participant(runtime::DomainFromEnvironment());
  runtime::StateReader<emloc_msg_dds__MatcherPresence_> presence(
      participant, runtime::RosTopicName(runtime::MatcherPresenceTopic(prefix)),
      runtime::QosProfile::Presence(0ms));
  std::mutex mutex;
  std::vector<Answer> answers;
  runtime::Reader<emloc_msg_dds__MatchResult_> reader(
      participant, runtime::RosTopicName(runtime::MatchResultTopic(prefix)),
      runtime::QosProfile::State(runtime::kStateDepth),
      [&](const emloc_msg_dds__MatchResult_& r, const dds_sample_info_t& info) {
        Answer a{r.device_id, r.request_id, info.publication_handle, Clock::now(), r.failure, r.success};
        std::lock_guard<std::mutex> lock(mutex);
        answers.push_back(std::move(a));
      });
  runtime::Writer<emloc_msg_dds__MatchRequest_> writer(
      participant, runtime::RosTopicName(runtime::MatchRequestTopic(prefix)),
      runtime::QosProfile::State(runtime::kStateDepth));

  // Both matchers serving (their map loaded, presence published).
  const auto wait_end = Clock::now() + 90s;
  size_t live = 0;
  while (Clock::now() < wait_end &&
         (live = presence.ReadAlive([](const emloc_msg_dds__MatcherPresence_&) {})) < 2) {
    outputs();
    std::this_thread::sleep_for(50ms);
  }
  ASSERT_EQ(live, 2u) << outputs();
  ASSERT_TRUE(writer.WaitForReaders(2, 10s)) << outputs();
  std::this_thread::sleep_for(500ms);  // both re-read the presence topic (every 100 ms)

  // 8 devices at 2 Hz, staggered; every request's send time is kept.
  std::vector<std::string> devices;
  for (int i = 0; i < 8; ++i) devices.push_back("device" + std::to_string(i));
  std::map<std::pair<std::string, uint64_t>, Clock::time_point> sent;
  std::map<std::string, uint64_t> next_id;
  const auto start = Clock::now();
  auto send_until = [&](Clock::time_point end) {
    while (Clock::now() < end) {
      const double t = Seconds(Clock::now() - start);
      for (size_t i = 0; i < devices.size(); ++i) {
        // Device i's k-th request is due at 0.5 k + i / 16 s.
        const uint64_t due = static_cast<uint64_t>(std::max(0.0, (t - static_cast<double>(i) / 16.0) / 0.5)) + 1;
        while (next_id[devices[i]] < due) {
          RequestData r = base;
          r.device_id = devices[i];
          r.request_id = ++next_id[devices[i]];
          ASSERT_TRUE(writer.WriteChecked(r.Sample()));
          sent[{r.device_id, r.request_id}] = Clock::now();
        }
      }
      outputs();
      std::this_thread::sleep_for(10ms);
    }
  };
  send_until(start + 6s);
  const auto killed = Clock::now();
  matchers.at("matcher2")->Signal(SIGKILL);
  ASSERT_TRUE(matchers.at("matcher2")->Wait(5s).has_value());
  send_until(killed + 10s);
  std::this_thread::sleep_for(3s);  // the last answers
  EXPECT_FALSE(matchers.at("matcher1")->Wait(0ms).has_value()) << "matcher1 exited" << outputs();

  std::vector<Answer> got;
  {
    std::lock_guard<std::mutex> lock(mutex);
    got = answers;
  }
  // Which writer is whose: before the kill, the devices the split gives matcher1 were answered by
  // one writer and matcher2's by another.
  const server::RequestSplit split({{"matcher1", "corridor_map", 1}, {"matcher2", "corridor_map", 1}});
  std::map<std::string, std::set<dds_instance_handle_t>> writers_before;
  std::map<std::pair<std::string, uint64_t>, int> answer_count;
  for (const Answer& a : got) {
    ++answer_count[{a.device, a.request_id}];
    if (a.arrived < killed) writers_before[split.OwnerOf(a.device, "corridor_map")].insert(a.writer);
  }
  ASSERT_EQ(writers_before["matcher1"].size(), 1u) << outputs();
  ASSERT_EQ(writers_before["matcher2"].size(), 1u) << outputs();
  const dds_instance_handle_t survivor = *writers_before["matcher1"].begin();
  ASSERT_NE(survivor, *writers_before["matcher2"].begin());

  int successes = 0;
  for (const Answer& a : got) successes += a.success ? 1 : 0;
  EXPECT_GT(successes, static_cast<int>(got.size()) / 2) << "the real frame against its own nodes";
  // No request answered twice: a kept request is released by its owner's answer.
  for (const auto& [key, n] : answer_count) EXPECT_EQ(n, 1) << key.first << " request " << key.second;

  double worst_s = 0.0;
  int lost_in_gap = 0;
  for (const std::string& d : devices) {
    const bool moved = split.OwnerOf(d, "corridor_map") == "matcher2";
    // The first answer of this device after the kill.
    std::optional<Clock::time_point> first_after;
    for (const Answer& a : got) {
      if (a.device == d && a.arrived > killed && (!first_after || a.arrived < *first_after)) first_after = a.arrived;
      if (a.device == d && a.arrived > killed) {
        EXPECT_EQ(a.writer, survivor) << d << " answered by the dead matcher";
      }
    }
    ASSERT_TRUE(first_after) << d << " never answered after the kill" << outputs();
    const double after_s = Seconds(*first_after - killed);
    worst_s = std::max(worst_s, after_s);
    for (uint64_t id = 1; id <= next_id[d]; ++id) {
      const Clock::time_point t = sent.at({d, id});
      const bool answered = answer_count.count({d, id}) > 0;
      if (!moved || t < killed - 2s || t > *first_after) {
        // The survivor's devices, and the moved devices away from the takeover: nothing lost.
        // (Requests sent in the last 2 s before the kill may be lost with matcher2's queue.)
        EXPECT_TRUE(answered) << d << " request " << id << " (" << (moved ? "moved" : "stayed") << ") at "
                              << Seconds(t - start) << " s, killed at " << Seconds(killed - start) << " s";
      } else if (!answered) {
        ++lost_in_gap;
      }
    }
    std::printf("%s: %s, next answer %.2f s after the kill\n", d.c_str(),
                moved ? "moved from the killed matcher2" : "stayed on matcher1", after_s);
  }
  std::printf("matcher2 SIGKILLed with 8 devices at 2 Hz: matcher1 kept running and answered every device; the last "
              "device was answered %.2f s after the kill; %zu answers, %d successes; %d request(s) of the moved "
              "devices unanswered around the kill (superseded in the takeover or lost with matcher2's queue)\n",
              worst_s, got.size(), successes, lost_in_gap);
}

}  // namespace
}  // namespace emloc
