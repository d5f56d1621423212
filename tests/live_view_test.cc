// The monitor's live view in a browser, over real DDS: a small live launch (map_server +
// pose_matcher, robot1 with real corridor images and simulated odometry / WiFi as in the demo,
// robot2 without camera on the map's own camera path, both localised; one localization_monitor
// with http_port 0 drawing the map the map_server serves), its page opened in headless Chromium (Debian's `chromium`,
// --dump-dom) twice, 2 s apart. The test subscribes the devices' pose topics itself and checks
// that every device's marker is drawn within 1 m of its last published pose (both projected to
// the map's floor frame, in metres), that the marker carries the stamp of a pose that was
// published, and that the page polled by itself and showed a newer state in the second dump.
// Skipped, saying so, when chromium is not installed (scripts/setup.sh installs it).
//
// EMLOC_LIVE_VIEW_SCREENSHOT=<file.png>: also saves a 900x600 screenshot of the page there (the
// README's picture).

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <map>
#include <mutex>
#include <sstream>
#include <thread>

#include "emloc/core/horizontal_frame.h"
#include "emloc/core/map_io.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/runtime/topic_types.h"
#include "geometry_msgs.h"
#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;
using PoseStamped = geometry_msgs_msg_dds__PoseWithCovarianceStamped_;

// The chromium executable on PATH; empty when there is none.
std::string FindChromium() {
  const char* path = std::getenv("PATH");
  std::stringstream dirs(path ? path : "");
  std::string dir;
  while (std::getline(dirs, dir, ':')) {
    for (const char* name : {"chromium", "chromium-browser"}) {
      const fs::path exe = fs::path(dir) / name;
      if (::access(exe.c_str(), X_OK) == 0) return exe.string();
    }
  }
  return "";
}

// (Plain string search: std::regex recurses per character and overflows the stack on a DOM
// dump of a few hundred kB.)
std::string Attribute(const std::string& tag, const std::string& name) {
  const std::string key = " " + name + "=\"";
  const size_t at = tag.find(key);
  if (at == std::string::npos) return "";
  const size_t begin = at + key.size();
  return tag.substr(begin, tag.find('"', begin) - begin);
}

// The opening tag that holds `needle` (e.g. id="dev-robot1" or "<body"); empty when absent.
std::string TagWith(const std::string& dom, const std::string& needle) {
  const size_t at = dom.find(needle);
  if (at == std::string::npos) return "";
  const size_t begin = dom.rfind('<', at);
  const size_t end = dom.find('>', at);
  if (begin == std::string::npos || end == std::string::npos) return "";
  return dom.substr(begin, end - begin + 1);
}

double WallSeconds() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

struct ReceivedPose {
  double received_s;  // wall clock, as the monitor's state.json now_s
  Eigen::Vector3d position;  // world, map units
};

struct PoseLog {
  std::mutex mutex;
  std::map<std::string, std::map<int64_t, Eigen::Vector3d>> by_stamp;  // stamp -> position (world)
  std::map<std::string, std::vector<ReceivedPose>> received;           // in arrival order
};

// One request over a fresh connection; what the server answered (its first line).
std::string FirstLine(int port, const std::string& bytes) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  ::inet_pton(AF_INET, "127.0.0.1", &addr.sin_addr);
  std::string out;
  if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0) {
    ::send(fd, bytes.data(), bytes.size(), MSG_NOSIGNAL);
    pollfd p{fd, POLLIN, 0};
    char buf[512];
    if (::poll(&p, 1, 5000) == 1) {
      const ssize_t got = ::recv(fd, buf, sizeof(buf), 0);
      if (got > 0) out.assign(buf, static_cast<size_t>(got));
    }
  }
  ::close(fd);
  return out.substr(0, out.find("\r\n"));
}

TEST(LiveViewTest, MarkersFollowPublishedPosesInChromium) {
  const std::string chromium = FindChromium();
  if (chromium.empty()) GTEST_SKIP() << "chromium not installed (apt-get install chromium; scripts/setup.sh does)";

  const fs::path source = testing::SourceDir();
  testing::TempDir dir;
  const fs::path map = dir.path() / "corridor_sim.emloc";
  const testing::CommandResult sim = testing::WriteDemoRobotMap(map);
  ASSERT_EQ(sim.exit_code, 0) << sim.output;
  const double metres_per_unit = 5.0;  // ASSUMED scale of the monocular map, as in the demo
  std::string error;
  const std::optional<core::Map> loaded = core::ReadMap(map, &error);
  ASSERT_TRUE(loaded) << error;
  core::HorizontalFrame frame;
  ASSERT_TRUE(core::EstimateHorizontalFrame(loaded->nodes, metres_per_unit, &frame, &error)) << error;

  const std::string prefix = "emloc_live_view_test_" + std::to_string(::getpid());
  const std::string sample = (source / "data/sample").string();
  std::ostringstream config;
  config << "launch:\n  shutdown_timeout_s: 3\ncomponents:\n"
         << "  map_server:\n    type: map_server\n    parameters:\n      topic_prefix: " << prefix
         << "\n      map: " << map.string() << "\n"
         << "  pose_matcher:\n    type: pose_matcher\n    parameters:\n      topic_prefix: " << prefix
         << "\n      map: " << map.string() << "\n      threads: 1\n      max_features: 2048\n"
         // robot1: the demo's robot, walked slower so the run lasts while the browser looks.
         << "  robot1_sim:\n    type: sensor_sim\n    device_id: robot1\n    parameters:\n      topic_prefix: " << prefix
         << "\n      colmap_model: " << sample << "/corridor_floor1/reference\n      align_to_map: " << map.string()
         << "\n      metres_per_unit: 5.0\n      kind: robot\n      walk_speed_mps: 0.3\n      seed: 7\n"
         << "      image_dir: " << sample << "/corridor_floor1\n      images_every: 2\n      image_offset: 1\n"
         << "      ground_truth_frame: world\n      start_delay_ms: 1000\n"
         << "  robot1_localizer:\n    type: localizer\n    device_id: robot1\n    parameters:\n      topic_prefix: "
         << prefix << "\n      map: " << map.string()
         << "\n      metres_per_unit: 5.0\n      camera: true\n      propose_k: 5\n      min_inliers: 8\n"
         // robot2: no camera, along the map's own cameras; coarse poses from odometry and WiFi.
         << "  robot2_sim:\n    type: sensor_sim\n    device_id: robot2\n    parameters:\n      topic_prefix: " << prefix
         << "\n      map: " << map.string() << "\n      metres_per_unit: 5.0\n      kind: robot\n"
         << "      walk_speed_mps: 0.8\n      seed: 7\n      ground_truth_frame: world\n      start_delay_ms: 1000\n"
         << "  robot2_localizer:\n    type: localizer\n    device_id: robot2\n    parameters:\n      topic_prefix: "
         << prefix << "\n      map: " << map.string() << "\n      metres_per_unit: 5.0\n      camera: false\n"
         << "  monitor:\n    type: localization_monitor\n    parameters:\n      topic_prefix: " << prefix
         << "\n      devices: [robot1, robot2]\n      metres_per_unit: 5.0\n      report_period_ms: 2000\n"
         << "      http_port: 0\n      map_source: server\n      map_id: corridor_sim\n";
  const fs::path config_path = dir.path() / "live_view.yaml";
  std::ofstream(config_path) << config.str();

  // The test's own view of what the localizers publish.
  PoseLog poses;
  auto participant = std::make_shared<runtime::Participant>(runtime::DomainFromEnvironment());
  std::vector<std::unique_ptr<runtime::Reader<PoseStamped>>> readers;
  const std::vector<std::string> devices = {"robot1", "robot2"};
  for (const std::string& dev : devices) {
    readers.push_back(std::make_unique<runtime::Reader<PoseStamped>>(
        *participant, runtime::RosTopicName(runtime::PoseTopic(prefix, dev)),
        runtime::QosProfile::State(runtime::kStateDepth), [&poses, dev](const PoseStamped& m, const dds_sample_info_t&) {
          const auto& p = m.pose.pose.position;
          std::lock_guard<std::mutex> lock(poses.mutex);
          poses.by_stamp[dev][runtime::FromRosTime(m.header.stamp)] = Eigen::Vector3d(p.x, p.y, p.z);
          poses.received[dev].push_back({WallSeconds(), Eigen::Vector3d(p.x, p.y, p.z)});
        }));
  }

  testing::LaunchProcess launch(testing::BinDir() / "emloc_launch", config_path, dir.path() / "launch.log");
  // The monitor logs the URL of its ephemeral port.
  std::string url;
  for (auto end = Clock::now() + 60s; url.empty() && Clock::now() < end && launch.Running();) {
    const std::string log = launch.Log();
    const size_t at = log.find("live view at http://127.0.0.1:");
    if (at != std::string::npos) {
      const size_t begin = at + std::string("live view at ").size();
      const size_t end = log.find('/', begin + std::string("http://").size());
      if (end != std::string::npos) url = log.substr(begin, end - begin + 1);
    }
    std::this_thread::sleep_for(100ms);
  }
  ASSERT_FALSE(url.empty()) << launch.Log();
  // Both devices localised (poses published) before the browser looks.
  auto have_poses = [&] {
    std::lock_guard<std::mutex> lock(poses.mutex);
    return poses.received.size() == devices.size();
  };
  for (auto end = Clock::now() + 60s; !have_poses() && Clock::now() < end;) std::this_thread::sleep_for(100ms);
  ASSERT_TRUE(have_poses()) << launch.Log();

  // One page load: the page fetches /map.json, then polls /state.json every 400 ms; virtual
  // time pauses while a fetch is pending, so 1.5 s of it covers several polls.
  const fs::path profile = dir.path() / "chromium-profile";
  auto dump = [&] {
    return testing::RunCommand(chromium + " --headless --disable-gpu --no-sandbox --disable-dev-shm-usage" +
                               " --no-first-run --user-data-dir=" + profile.string() +
                               " --virtual-time-budget=1500 --dump-dom " + url + " 2>/dev/null");
  };
  struct Seen {
    double updates = NAN, now_s = NAN, polls = NAN;
  };
  auto check = [&](const std::string& dom, Seen* seen) {
    const std::string tag = TagWith(dom, "<body");
    ASSERT_FALSE(tag.empty()) << dom.substr(0, 2000);
    seen->polls = std::atof(Attribute(tag, "data-polls").c_str());
    seen->updates = std::atof(Attribute(tag, "data-updates").c_str());
    seen->now_s = std::atof(Attribute(tag, "data-now-s").c_str());
    // The page polled by itself more than once within the 1.5 s budget.
    EXPECT_GE(seen->polls, 2.0) << tag;
    // It drew the map the map_server serves (the monitor has no map file).
    EXPECT_EQ(Attribute(tag, "data-map-nodes"), std::to_string(loaded->nodes.size())) << tag;
    EXPECT_NE(dom.find("map: map 'corridor_sim' of the map_server ("), std::string::npos) << dom.substr(0, 2000);
    for (const std::string& dev : devices) {
      const std::string marker = TagWith(dom, "id=\"dev-" + dev + "\"");
      ASSERT_FALSE(marker.empty()) << dev << " has no marker:\n" << dom.substr(0, 4000);
      const Eigen::Vector2d drawn(std::atof(Attribute(marker, "data-x-m").c_str()),
                                  std::atof(Attribute(marker, "data-y-m").c_str()));
      const int64_t stamp = std::atoll(Attribute(marker, "data-stamp-ns").c_str());
      std::lock_guard<std::mutex> lock(poses.mutex);
      // The device's last published pose when the page last polled (the monitor's clock then,
      // data-now-s; same machine). DDS delivers to the monitor and to this test separately, so
      // a pose the test received within 0.1 s of that poll may have been the monitor's last.
      const std::vector<ReceivedPose>& received = poses.received[dev];
      double best = INFINITY;
      Eigen::Vector2d last(NAN, NAN);
      for (size_t i = 0; i < received.size(); ++i) {
        const bool last_before = received[i].received_s <= seen->now_s - 0.1 &&
                                 (i + 1 == received.size() || received[i + 1].received_s > seen->now_s - 0.1);
        if (!last_before && std::abs(received[i].received_s - seen->now_s) > 0.1) continue;
        const Eigen::Vector2d p = frame.ToFloor(received[i].position);
        if ((drawn - p).norm() < best) {
          best = (drawn - p).norm();
          last = p;
        }
      }
      EXPECT_LT(best, 1.0) << dev << ": drawn at (" << drawn.transpose() << ") m, last pose at (" << last.transpose()
                           << ") m; " << marker;
      const auto& by_stamp = poses.by_stamp[dev];
      const auto it = by_stamp.find(stamp);
      ASSERT_NE(it, by_stamp.end()) << dev << ": the marker's stamp " << stamp << " was never published";
      EXPECT_LT((drawn - frame.ToFloor(it->second)).norm(), 0.01) << dev;
      std::printf("%s: drawn at (%.2f, %.2f) m, last published (%.2f, %.2f) m, %zu poses seen\n", dev.c_str(),
                  drawn.x(), drawn.y(), last.x(), last.y(), by_stamp.size());
    }
  };

  const auto t0 = Clock::now();
  const testing::CommandResult first = dump();
  const double first_s = std::chrono::duration<double>(Clock::now() - t0).count();
  ASSERT_EQ(first.exit_code, 0) << first.output.substr(0, 2000);
  Seen a, b;
  check(first.output, &a);
  std::this_thread::sleep_for(2s);
  const testing::CommandResult second = dump();
  ASSERT_EQ(second.exit_code, 0) << second.output.substr(0, 2000);
  check(second.output, &b);
  // 2 s later the page shows a newer state: more samples taken in, a later monitor clock.
  EXPECT_GT(b.updates, a.updates);
  EXPECT_GE(b.now_s - a.now_s, 2.0);
  std::printf("page loads took %.1f s; updates %.0f -> %.0f, polls %.0f and %.0f per load\n", first_s, a.updates,
              b.updates, a.polls, b.polls);

  // Bad input at the monitor while it runs: a request it cannot parse, and a client that
  // connects and sends nothing; the page is still served right after.
  const int port = std::atoi(url.substr(url.rfind(':') + 1).c_str());
  EXPECT_EQ(FirstLine(port, "BREW /pot HTCPCP/1.0\r\n\r\n"), "HTTP/1.1 400 Bad Request");
  EXPECT_EQ(FirstLine(port, ""), "HTTP/1.1 408 Request Timeout");  // connects, sends nothing
  EXPECT_EQ(FirstLine(port, "GET /state.json HTTP/1.1\r\n\r\n"), "HTTP/1.1 200 OK");

  if (const char* shot = std::getenv("EMLOC_LIVE_VIEW_SCREENSHOT")) {
    const testing::CommandResult s = testing::RunCommand(
        chromium + " --headless --disable-gpu --no-sandbox --disable-dev-shm-usage --no-first-run --hide-scrollbars" +
        " --user-data-dir=" + profile.string() + " --window-size=900,600 --virtual-time-budget=1500 --screenshot=" +
        shot + " " + url + " 2>&1");
    EXPECT_EQ(s.exit_code, 0) << s.output;
  }
  EXPECT_EQ(launch.Stop(), 0) << launch.Log();
}

}  // namespace
}  // namespace emloc
