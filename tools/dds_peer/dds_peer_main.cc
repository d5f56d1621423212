// emloc_dds_peer: the "other process" of the cross-process DDS tests and of
// the latency benchmark. Prints one status line per milestone on stdout
// ("ready", "published", "done") so the parent can wait on a pipe.
//
//   emloc_dds_peer pose <topic> <x> <y> <z> <yaw_rad> <timeout_ms>
//       waits for a reader, writes one PoseWithCovarianceStamped (state QoS),
//       waits until it is acknowledged, exits 0 (3 when no reader matched).
//   emloc_dds_peer map <topic> <map_id> <node_count> <lifetime_ms>
//       writes one MapInfo with the map QoS (transient-local) at once and
//       stays alive until SIGTERM/SIGINT or the lifetime ends.
//   emloc_dds_peer echo <ping_topic> <pong_topic> <lifetime_ms>
//       writes back every CompressedImage received on ping_topic to
//       pong_topic (state QoS), until SIGTERM/SIGINT or the lifetime ends.
//   emloc_dds_peer listen <topic> <lifetime_ms>
//       prints "received x=<x>" for every PoseWithCovarianceStamped on topic
//       (state QoS) until SIGTERM/SIGINT or the lifetime ends.
//   emloc_dds_peer publish <first_x> <period_ms> <lifetime_ms> <topic>...
//       one writer (state QoS) per topic; a writer that cannot be created
//       (e.g. DDS Security permissions deny the topic) prints "refused <topic>"
//       and the others go on. Then "ready", and every period_ms one
//       PoseWithCovarianceStamped with x = first_x, first_x + 1, ... on every
//       writer, matched or not, until SIGTERM/SIGINT or the lifetime ends.
//       Writing without waiting for a match is the point: a peer that is not
//       authorised never matches, and its samples must still not arrive.
// The domain is EMLOC_DDS_DOMAIN when set, else the default one, as in the
// parent (the environment is inherited). With EMLOC_SECURITY_DIR and
// EMLOC_SECURITY_IDENTITY set the participant uses DDS Security with those
// credentials (scripts/make_security.sh; EMLOC_DDS_DOMAIN is then required).

#include <csignal>
#include <chrono>
#include <iostream>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>

#include "emloc/runtime/dds.h"
#include "emloc/runtime/security.h"
#include "tools/common/cli.h"

namespace {

using emloc::runtime::DomainFromEnvironment;
using emloc::runtime::Participant;
using emloc::runtime::QosProfile;
using emloc::runtime::Reader;
using emloc::runtime::Writer;

volatile std::sig_atomic_t g_stop = 0;

void OnSignal(int) { g_stop = 1; }

void Status(const char* line) {
  std::printf("%s\n", line);
  std::fflush(stdout);
}

// The participant, with DDS Security when the environment names credentials.
std::unique_ptr<Participant> MakeParticipant() {
  const char* dir = std::getenv("EMLOC_SECURITY_DIR");
  const char* identity = std::getenv("EMLOC_SECURITY_IDENTITY");
  if (dir && *dir) {
    if (!std::getenv("EMLOC_DDS_DOMAIN")) throw std::invalid_argument("EMLOC_SECURITY_DIR needs EMLOC_DDS_DOMAIN");
    return std::make_unique<Participant>(DomainFromEnvironment(),
                                         emloc::runtime::SecurityConfig({dir, identity ? identity : ""}));
  }
  return std::make_unique<Participant>(DomainFromEnvironment());
}

void SleepUntilStopped(long lifetime_ms) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(lifetime_ms);
  while (!g_stop && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

struct PoseOptions {
  std::string topic;
  double x = 0.0, y = 0.0, z = 0.0, yaw_rad = 0.0;  // the pose written
  long timeout_ms = 0;                               // for a reader and for the acknowledgement
  bool Check(std::string*) const { return true; }
};

struct MapOptions {
  std::string topic;
  std::string map_id;
  uint64_t node_count = 0;
  long lifetime_ms = 0;
  bool Check(std::string*) const { return true; }
};

struct EchoOptions {
  std::string ping_topic, pong_topic;
  long lifetime_ms = 0;
  bool Check(std::string*) const { return true; }
};

struct PublishOptions {
  double first_x = 0.0;  // the x of the first sample; each period adds 1
  long period_ms = 0;
  long lifetime_ms = 0;
  std::vector<std::string> topics;
  bool Check(std::string*) const { return true; }
};

struct ListenOptions {
  std::string topic;
  long lifetime_ms = 0;
  bool Check(std::string*) const { return true; }
};

void BindPose(CLI::App& app, PoseOptions& o) {
  app.add_option("topic", o.topic)->required();
  app.add_option("x", o.x)->required();
  app.add_option("y", o.y)->required();
  app.add_option("z", o.z)->required();
  app.add_option("yaw_rad", o.yaw_rad)->required();
  app.add_option("timeout_ms", o.timeout_ms)->required()->check(emloc::tools::kNonNegative);
}

void BindMap(CLI::App& app, MapOptions& o) {
  app.add_option("topic", o.topic)->required();
  app.add_option("map_id", o.map_id)->required();
  app.add_option("node_count", o.node_count)->required()->check(emloc::tools::kNonNegative);
  app.add_option("lifetime_ms", o.lifetime_ms)->required()->check(emloc::tools::kNonNegative);
}

void BindEcho(CLI::App& app, EchoOptions& o) {
  app.add_option("ping_topic", o.ping_topic)->required();
  app.add_option("pong_topic", o.pong_topic)->required();
  app.add_option("lifetime_ms", o.lifetime_ms)->required()->check(emloc::tools::kNonNegative);
}

void BindPublish(CLI::App& app, PublishOptions& o) {
  app.add_option("first_x", o.first_x)->required();
  app.add_option("period_ms", o.period_ms)->required()->check(CLI::PositiveNumber);
  app.add_option("lifetime_ms", o.lifetime_ms)->required()->check(emloc::tools::kNonNegative);
  app.add_option("topic", o.topics)->required();
}

void BindListen(CLI::App& app, ListenOptions& o) {
  app.add_option("topic", o.topic)->required();
  app.add_option("lifetime_ms", o.lifetime_ms)->required()->check(emloc::tools::kNonNegative);
}

int RunPose(const PoseOptions& o, std::ostream&, std::ostream&) {
  const auto timeout = std::chrono::milliseconds(o.timeout_ms);
  const auto owned = MakeParticipant();
  Participant& participant = *owned;
  Writer<geometry_msgs_msg_dds__PoseWithCovarianceStamped_> writer(participant, o.topic, QosProfile::State());
  Status("ready");
  if (!writer.WaitForReaders(1, timeout)) {
    std::fprintf(stderr, "emloc_dds_peer: no reader matched on '%s'\n", o.topic.c_str());
    return 3;
  }
  geometry_msgs_msg_dds__PoseWithCovarianceStamped_ sample{};
  sample.header.stamp.sec = 1234;
  sample.header.stamp.nanosec = 5678;
  sample.header.frame_id = const_cast<char*>("map");
  sample.pose.pose.position.x = o.x;
  sample.pose.pose.position.y = o.y;
  sample.pose.pose.position.z = o.z;
  sample.pose.pose.orientation.z = std::sin(o.yaw_rad / 2.0);
  sample.pose.pose.orientation.w = std::cos(o.yaw_rad / 2.0);
  for (int i = 0; i < 6; ++i) sample.pose.covariance[i * 6 + i] = 0.01 * (i + 1);
  if (!writer.WriteChecked(sample)) return 4;
  if (!writer.WaitForAcks(timeout)) {
    std::fprintf(stderr, "emloc_dds_peer: sample on '%s' not acknowledged\n", o.topic.c_str());
    return 5;
  }
  Status("done");
  return 0;
}

int RunMap(const MapOptions& o, std::ostream&, std::ostream&) {
  Participant participant(DomainFromEnvironment());
  Writer<emloc_msg_dds__MapInfo_> writer(participant, o.topic, QosProfile::Map());
  emloc_msg_dds__MapInfo_ info{};
  std::snprintf(info.map_id, sizeof(info.map_id), "%s", o.map_id.c_str());
  info.format_version = 1;
  std::snprintf(info.units, sizeof(info.units), "m");
  std::snprintf(info.scale_source, sizeof(info.scale_source), "pdr");
  info.node_count = o.node_count;
  info.point_count = 1000 * info.node_count;
  if (!writer.WriteChecked(info)) return 4;
  Status("published");
  SleepUntilStopped(o.lifetime_ms);
  return 0;
}

int RunEcho(const EchoOptions& o, std::ostream&, std::ostream&) {
  Participant participant(DomainFromEnvironment());
  Writer<sensor_msgs_msg_dds__CompressedImage_> pong(participant, o.pong_topic, QosProfile::State());
  // Echoing from the listener, as ddsperf's pong does: no thread hop.
  Reader<sensor_msgs_msg_dds__CompressedImage_> ping(
      participant, o.ping_topic, QosProfile::State(),
      [&pong](const sensor_msgs_msg_dds__CompressedImage_& sample, const dds_sample_info_t&) { pong.Write(sample); });
  Status("ready");
  SleepUntilStopped(o.lifetime_ms);
  return 0;
}

int RunPublish(const PublishOptions& o, std::ostream&, std::ostream&) {
  using Pose = geometry_msgs_msg_dds__PoseWithCovarianceStamped_;
  const auto owned = MakeParticipant();
  std::vector<std::unique_ptr<Writer<Pose>>> writers;
  for (const std::string& topic : o.topics) {
    try {
      writers.push_back(std::make_unique<Writer<Pose>>(*owned, topic, QosProfile::State()));
    } catch (const emloc::runtime::DdsError& e) {
      std::printf("refused %s: %s\n", topic.c_str(), e.what());
      std::fflush(stdout);
    }
  }
  if (writers.empty()) return 6;
  Status("ready");
  const auto start = std::chrono::steady_clock::now();
  const auto deadline = start + std::chrono::milliseconds(o.lifetime_ms);
  Pose sample{};
  sample.header.frame_id = const_cast<char*>("map");
  sample.pose.pose.orientation.w = 1.0;
  for (long i = 0; !g_stop && std::chrono::steady_clock::now() < deadline; ++i) {
    sample.pose.pose.position.x = o.first_x + static_cast<double>(i);
    for (const auto& writer : writers) writer->Write(sample);
    std::this_thread::sleep_until(start + std::chrono::milliseconds(o.period_ms * (i + 1)));
  }
  return 0;
}

int RunListen(const ListenOptions& o, std::ostream&, std::ostream&) {
  const auto owned = MakeParticipant();
  Reader<geometry_msgs_msg_dds__PoseWithCovarianceStamped_> reader(
      *owned, o.topic, QosProfile::State(),
      [](const geometry_msgs_msg_dds__PoseWithCovarianceStamped_& pose, const dds_sample_info_t&) {
        std::printf("received x=%.17g\n", pose.pose.pose.position.x);
        std::fflush(stdout);
      });
  Status("ready");
  SleepUntilStopped(o.lifetime_ms);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  std::signal(SIGTERM, OnSignal);
  std::signal(SIGINT, OnSignal);
  namespace tools = emloc::tools;
  CLI::App app("The other process of the cross-process DDS tests and of the latency benchmark.", "emloc_dds_peer");
  tools::UseConventions(app);
  app.require_subcommand(1);
  tools::CommandRun selected;
  tools::AddCommand(app, "pose", "write one PoseWithCovarianceStamped once a reader matched; wait for its ack",
                    BindPose, RunPose, &selected);
  tools::AddCommand(app, "map", "write one MapInfo (map QoS, transient-local) and stay alive", BindMap, RunMap,
                    &selected);
  tools::AddCommand(app, "echo", "write back every CompressedImage of ping_topic to pong_topic", BindEcho, RunEcho,
                    &selected);
  tools::AddCommand(app, "publish", "write a PoseWithCovarianceStamped per period on every topic, matched or not",
                    BindPublish, RunPublish, &selected);
  tools::AddCommand(app, "listen", "print \"received x=<x>\" for every PoseWithCovarianceStamped", BindListen,
                    RunListen, &selected);
  return tools::ParseAndRun(app, tools::Args(argc, argv), selected, std::cout, std::cerr);
}
