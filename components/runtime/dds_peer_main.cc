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
// The domain is EMLOC_DDS_DOMAIN when set, else the default one, as in the
// parent (the environment is inherited). With EMLOC_SECURITY_DIR and
// EMLOC_SECURITY_IDENTITY set the participant uses DDS Security with those
// credentials (scripts/make_security.sh; EMLOC_DDS_DOMAIN is then required).

#include <csignal>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <memory>
#include <string>
#include <thread>

#include "components/runtime/dds.h"
#include "components/runtime/security.h"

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

int RunPose(int argc, char** argv) {
  if (argc != 8) throw std::invalid_argument("pose: expected <topic> <x> <y> <z> <yaw_rad> <timeout_ms>");
  const std::string topic = argv[2];
  const auto timeout = std::chrono::milliseconds(std::stol(argv[7]));
  const auto owned = MakeParticipant();
  Participant& participant = *owned;
  Writer<geometry_msgs_msg_dds__PoseWithCovarianceStamped_> writer(participant, topic,
                                                                   QosProfile::State());
  Status("ready");
  if (!writer.WaitForReaders(1, timeout)) {
    std::fprintf(stderr, "emloc_dds_peer: no reader matched on '%s'\n", topic.c_str());
    return 3;
  }
  geometry_msgs_msg_dds__PoseWithCovarianceStamped_ sample{};
  sample.header.stamp.sec = 1234;
  sample.header.stamp.nanosec = 5678;
  sample.header.frame_id = const_cast<char*>("map");
  sample.pose.pose.position.x = std::stod(argv[3]);
  sample.pose.pose.position.y = std::stod(argv[4]);
  sample.pose.pose.position.z = std::stod(argv[5]);
  const double yaw = std::stod(argv[6]);
  sample.pose.pose.orientation.z = std::sin(yaw / 2.0);
  sample.pose.pose.orientation.w = std::cos(yaw / 2.0);
  for (int i = 0; i < 6; ++i) sample.pose.covariance[i * 6 + i] = 0.01 * (i + 1);
  if (!writer.WriteChecked(sample)) return 4;
  if (!writer.WaitForAcks(timeout)) {
    std::fprintf(stderr, "emloc_dds_peer: sample on '%s' not acknowledged\n", topic.c_str());
    return 5;
  }
  Status("done");
  return 0;
}

int RunMap(int argc, char** argv) {
  if (argc != 6) throw std::invalid_argument("map: expected <topic> <map_id> <node_count> <lifetime_ms>");
  const std::string topic = argv[2];
  Participant participant(DomainFromEnvironment());
  Writer<emloc_msg_dds__MapInfo_> writer(participant, topic, QosProfile::Map());
  emloc_msg_dds__MapInfo_ info{};
  std::snprintf(info.map_id, sizeof(info.map_id), "%s", argv[3]);
  info.format_version = 1;
  std::snprintf(info.units, sizeof(info.units), "m");
  std::snprintf(info.scale_source, sizeof(info.scale_source), "pdr");
  info.node_count = std::stoull(argv[4]);
  info.point_count = 1000 * info.node_count;
  if (!writer.WriteChecked(info)) return 4;
  Status("published");
  SleepUntilStopped(std::stol(argv[5]));
  return 0;
}

int RunEcho(int argc, char** argv) {
  if (argc != 5) throw std::invalid_argument("echo: expected <ping_topic> <pong_topic> <lifetime_ms>");
  Participant participant(DomainFromEnvironment());
  Writer<sensor_msgs_msg_dds__CompressedImage_> pong(participant, argv[3], QosProfile::State());
  // Echoing from the listener, as ddsperf's pong does: no thread hop.
  Reader<sensor_msgs_msg_dds__CompressedImage_> ping(
      participant, argv[2], QosProfile::State(),
      [&pong](const sensor_msgs_msg_dds__CompressedImage_& sample, const dds_sample_info_t&) {
        pong.Write(sample);
      });
  Status("ready");
  SleepUntilStopped(std::stol(argv[4]));
  return 0;
}

}  // namespace

int RunListen(int argc, char** argv) {
  if (argc != 4) throw std::invalid_argument("listen: expected <topic> <lifetime_ms>");
  const auto owned = MakeParticipant();
  Reader<geometry_msgs_msg_dds__PoseWithCovarianceStamped_> reader(
      *owned, argv[2], QosProfile::State(),
      [](const geometry_msgs_msg_dds__PoseWithCovarianceStamped_& pose, const dds_sample_info_t&) {
        std::printf("received x=%.17g\n", pose.pose.pose.position.x);
        std::fflush(stdout);
      });
  Status("ready");
  SleepUntilStopped(std::stol(argv[3]));
  return 0;
}

int main(int argc, char** argv) {
  std::signal(SIGTERM, OnSignal);
  std::signal(SIGINT, OnSignal);
  try {
    const std::string mode = argc > 1 ? argv[1] : "";
    if (mode == "pose") return RunPose(argc, argv);
    if (mode == "map") return RunMap(argc, argv);
    if (mode == "echo") return RunEcho(argc, argv);
    if (mode == "listen") return RunListen(argc, argv);
    std::fprintf(stderr, "usage: emloc_dds_peer pose|map|echo|listen ... (see dds_peer_main.cc)\n");
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "emloc_dds_peer: %s\n", e.what());
    return 1;
  }
}
