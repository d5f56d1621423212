// The localization_monitor over real DDS (one process, its own topic prefix): it pairs poses with
// the device's ground truth at the pose's stamp, splits errors by the device's status, times image
// -> match result, and drops malformed samples; its live view serves the state of every device
// (none yet, valid, dropped as NaN) while a silent client holds a connection open.

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <sstream>
#include <thread>

#include <gtest/gtest.h>

#include "emloc/core/horizontal_frame.h"
#include "emloc/core/json.h"
#include "emloc/core/map_io.h"
#include "emloc/core/synthetic_map.h"
#include "emloc/runtime/component.h"
#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/registry.h"
#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/runtime/topic_types.h"
#include "emloc.h"
#include "geometry_msgs.h"
#include "nav_msgs.h"
#include "sensor_msgs.h"
#include "tests/testing/test_env.h"

namespace emloc::monitor {
namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;
using PoseStamped = geometry_msgs_msg_dds__PoseWithCovarianceStamped_;

PoseStamped Pose(int64_t stamp_ns, double x, double y) {
  PoseStamped m{};
  m.header.stamp = runtime::ToRosTime(stamp_ns);
  m.pose.pose.position.x = x;
  m.pose.pose.position.y = y;
  m.pose.pose.orientation.w = 1.0;
  return m;
}

// Waits until `done` holds or 5 s pass (delivery on loopback is asynchronous across threads).
template <typename F>
bool WaitFor(F done) {
  for (int i = 0; i < 500 && !done(); ++i) std::this_thread::sleep_for(10ms);
  return done();
}

// A localization_monitor on `participant` with the parameters of `yaml`, created but not yet
// configured; nullptr (and a test failure) when the parameters do not parse or the type is unknown.
std::unique_ptr<runtime::Component> MakeMonitor(const std::shared_ptr<runtime::Participant>& participant,
                                                const std::string& yaml) {
  runtime::ComponentContext context;
  context.name = "monitor";
  context.type = "localization_monitor";
  context.participant = participant;
  std::string error;
  if (!runtime::Parameters::FromYamlText(yaml, "test.yaml", "monitor", &context.parameters, &error)) {
    ADD_FAILURE() << error;
    return nullptr;
  }
  auto monitor = runtime::ComponentRegistry::Global().Create("localization_monitor", context, &error);
  if (monitor == nullptr) ADD_FAILURE() << error;
  return monitor;
}

TEST(LocalizationMonitorTest, ErrorsByStatusLatencyAndMalformedSamples) {
  testing::TempDir dir;
  const std::string prefix = "emloc_monitor_test_" + std::to_string(::getpid());
  auto participant = std::make_shared<runtime::Participant>(runtime::DomainFromEnvironment());

  auto monitor = MakeMonitor(participant, "devices: [d1]\ntopic_prefix: " + prefix +
                                              "\nreport_period_ms: 0\nmetres_per_unit: 2.0\nsummary_json: " +
                                              (dir.path() / "summary.json").string() + "\n");
  ASSERT_NE(monitor, nullptr);
  ASSERT_TRUE(monitor->Configure().ok());
  ASSERT_TRUE(monitor->Activate().ok());

  const auto state = runtime::QosProfile::State(runtime::kStateDepth);
  runtime::Writer<PoseStamped> gt(*participant, runtime::RosTopicName(runtime::GroundTruthTopic(prefix, "d1")), state);
  runtime::Writer<PoseStamped> pose(*participant, runtime::RosTopicName(runtime::PoseTopic(prefix, "d1")), state);
  runtime::Writer<emloc_msg_dds__LocalizationStatus_> status(
      *participant, runtime::RosTopicName(runtime::StatusTopic(prefix)), state);
  runtime::Writer<sensor_msgs_msg_dds__CompressedImage_> image(
      *participant, runtime::RosTopicName(runtime::ImageTopic(prefix, "d1")),
      runtime::QosProfile::State(runtime::kImageDepth));
  runtime::Writer<emloc_msg_dds__MatchResult_> result(
      *participant, runtime::RosTopicName(runtime::MatchResultTopic(prefix)), state);
  std::this_thread::sleep_for(200ms);  // discovery on loopback

  // Ground truth along x at 1 unit/s, every second from t = 0 to 10 s.
  for (int t = 0; t <= 10; ++t) gt.Write(Pose(t * 1000000000LL, t, 0.0));
  std::this_thread::sleep_for(100ms);

  auto set_status = [&](uint8_t s) {
    emloc_msg_dds__LocalizationStatus_ m{};
    runtime::CopyBounded("d1", m.device_id);
    m.status = s;
    status.Write(m);
    std::this_thread::sleep_for(50ms);
  };
  // Coarse: poses 3 units off in y at half-second stamps (ground truth interpolated).
  set_status(emloc_msg_dds__kStatusCoarse);
  for (int i = 0; i < 4; ++i) pose.Write(Pose(500000000LL + i * 1000000000LL, 0.5 + i, 3.0));
  std::this_thread::sleep_for(100ms);
  // Localized: 0.1 units off.
  set_status(emloc_msg_dds__kStatusLocalized);
  for (int i = 5; i < 8; ++i) pose.Write(Pose(i * 1000000000LL, i, 0.1));
  // Beyond the ground truth's end by more than gt_max_gap_s: counted, no error.
  pose.Write(Pose(15000000000LL, 15.0, 0.0));
  // A malformed pose (NaN position) is dropped by validation.
  PoseStamped bad = Pose(6000000000LL, NAN, 0.0);
  pose.Write(bad);

  // An image, then the matcher's answer for it.
  sensor_msgs_msg_dds__CompressedImage_ img{};
  img.header.stamp = runtime::ToRosTime(7000000000LL);
  char format[] = "jpeg";
  img.format = format;
  image.Write(img);
  std::this_thread::sleep_for(30ms);
  emloc_msg_dds__MatchResult_ r{};
  runtime::CopyBounded("d1", r.device_id);
  r.header.stamp = runtime::ToRosTime(7000000000LL);
  r.success = true;
  r.num_matches = 120;
  r.num_inliers = 40;
  r.world_from_camera.pose.orientation.w = 1.0;
  r.extract_ms = 300.0f;
  r.match_ms = 40.0f;
  r.ransac_ms = 2.0f;
  result.Write(r);
  std::this_thread::sleep_for(300ms);

  ASSERT_TRUE(monitor->Deactivate().ok());
  const std::string json = testing::ReadFile(dir.path() / "summary.json");
  ASSERT_FALSE(json.empty());
  EXPECT_EQ(testing::JsonNumber(json, "poses"), 8.0) << json;
  EXPECT_EQ(testing::JsonNumber(json, "poses_coarse"), 4.0) << json;
  EXPECT_EQ(testing::JsonNumber(json, "poses_localized"), 4.0) << json;
  EXPECT_EQ(testing::JsonNumber(json, "errors_localized"), 3.0) << json;
  // Errors in metres: units x 2.
  EXPECT_NEAR(testing::JsonNumber(json, "median_error_coarse_m"), 6.0, 1e-6) << json;
  EXPECT_NEAR(testing::JsonNumber(json, "median_error_localized_m"), 0.2, 1e-6) << json;
  EXPECT_EQ(testing::JsonNumber(json, "successes"), 1.0) << json;
  EXPECT_EQ(testing::JsonNumber(json, "latency_samples"), 1.0) << json;
  EXPECT_GT(testing::JsonNumber(json, "latency_ms_p50"), 0.0) << json;
  EXPECT_NEAR(testing::JsonNumber(json, "median_extract_ms"), 300.0, 1e-3) << json;
  EXPECT_GE(testing::JsonNumber(json, "invalid_samples"), 1.0) << json;
  EXPECT_TRUE(monitor->Shutdown().ok());
}

// A free loopback port (bound and released; the monitor binds it right after).
int FreePort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  ::inet_pton(AF_INET, "127.0.0.1", &addr.sin_addr);
  ::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr));
  socklen_t len = sizeof(addr);
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  ::close(fd);
  return ntohs(addr.sin_port);
}

// GET `path`: the status line and the body.
std::pair<std::string, std::string> Get(int port, const std::string& path) {
  const int fd = testing::ConnectLoopback(port);
  if (fd < 0) return {"connect failed", ""};
  const std::string request = "GET " + path + " HTTP/1.1\r\nHost: localhost\r\n\r\n";
  ::send(fd, request.data(), request.size(), MSG_NOSIGNAL);
  std::string out;
  for (;;) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 5000) <= 0) break;
    char buf[8192];
    const ssize_t got = ::recv(fd, buf, sizeof(buf), 0);
    if (got <= 0) break;
    out.append(buf, static_cast<size_t>(got));
  }
  ::close(fd);
  const size_t head = out.find("\r\n\r\n");
  return {out.substr(0, out.find("\r\n")), head == std::string::npos ? "" : out.substr(head + 4)};
}

TEST(LocalizationMonitorTest, LiveViewServesEveryDeviceWhileAClientIsSilent) {
  testing::TempDir dir;
  core::SyntheticMapOptions map_options;
  map_options.num_nodes = 12;
  map_options.num_points = 300;
  const core::Map map = core::MakeSyntheticMap(map_options);
  std::string error;
  ASSERT_TRUE(core::WriteMap(map, dir.path() / "map.emloc", &error)) << error;
  core::HorizontalFrame frame;
  ASSERT_TRUE(core::EstimateHorizontalFrame(map.nodes, 2.0, &frame, &error)) << error;

  const std::string prefix = "emloc_monitor_view_test_" + std::to_string(::getpid());
  auto participant = std::make_shared<runtime::Participant>(runtime::DomainFromEnvironment());
  const int port = FreePort();
  auto monitor = MakeMonitor(
      participant, "devices: [d1, d2, d3]\ntopic_prefix: " + prefix +
                       "\nreport_period_ms: 0\nmetres_per_unit: 2.0\ncamera: false\nhttp_port: " +
                       std::to_string(port) + "\nmap: " + (dir.path() / "map.emloc").string() + "\n");
  ASSERT_NE(monitor, nullptr);
  ASSERT_TRUE(monitor->Configure().ok());
  ASSERT_TRUE(monitor->Activate().ok());

  // A client that connects and sends nothing must not hold up the others.
  const int silent = testing::ConnectLoopback(port);
  ASSERT_GE(silent, 0);

  const auto [page_status, page] = Get(port, "/");
  EXPECT_EQ(page_status, "HTTP/1.1 200 OK");
  EXPECT_NE(page.find("<svg"), std::string::npos);
  const auto [map_status, map_body] = Get(port, "/map.json");
  ASSERT_EQ(map_status, "HTTP/1.1 200 OK");
  EXPECT_EQ(core::Json::parse(map_body)["nodes"].size(), map.nodes.size());
  EXPECT_EQ(Get(port, "/nothing").first, "HTTP/1.1 404 Not Found");
  const auto [none_status, none_body] = Get(port, "/state.json");
  ASSERT_EQ(none_status, "HTTP/1.1 200 OK");
  core::Json state = core::Json::parse(none_body);
  ASSERT_EQ(state["devices"].size(), 3u);
  EXPECT_EQ(state["devices"][0]["pose_problem"], "no pose yet");

  const auto qos = runtime::QosProfile::State(runtime::kStateDepth);
  runtime::Writer<PoseStamped> pose1(*participant, runtime::RosTopicName(runtime::PoseTopic(prefix, "d1")), qos);
  runtime::Writer<PoseStamped> pose2(*participant, runtime::RosTopicName(runtime::PoseTopic(prefix, "d2")), qos);
  std::this_thread::sleep_for(200ms);  // discovery on loopback
  const Eigen::Vector3d at = map.nodes[5].world_from_camera.translation;
  PoseStamped good = Pose(3000000000LL, at.x(), at.y());
  good.pose.pose.position.z = at.z();
  for (int i : {0, 7, 14}) good.pose.covariance[i] = 0.04;
  pose1.Write(good);
  PoseStamped bad = Pose(3000000000LL, NAN, 1.0);
  pose2.Write(bad);  // dropped by validation, counted
  ASSERT_TRUE(WaitFor([&] {
    state = core::Json::parse(Get(port, "/state.json").second);
    return !state["devices"][0]["pose"].is_null();
  })) << state.dump();
  const core::Json& d1 = state["devices"][0];
  const Eigen::Vector2d floor = frame.ToFloor(at);
  EXPECT_NEAR(d1["pose"]["floor_m"][0].get<double>(), floor.x(), 1e-3) << d1.dump();
  EXPECT_NEAR(d1["pose"]["floor_m"][1].get<double>(), floor.y(), 1e-3) << d1.dump();
  EXPECT_EQ(d1["pose"]["stamp_ns"], "3000000000");
  EXPECT_NEAR(d1["pose"]["ellipse_m"]["major"].get<double>(), 0.4, 1e-3) << d1.dump();  // 0.2 units x 2 m
  EXPECT_GE(state["updates"].get<double>(), 1.0);
  // d2's only pose was NaN: not drawn, counted; d3 never sent one.
  ASSERT_TRUE(WaitFor([&] {
    state = core::Json::parse(Get(port, "/state.json").second);
    return state["devices"][1]["invalid_poses"].get<double>() >= 1.0;
  })) << state.dump();
  EXPECT_TRUE(state["devices"][1]["pose"].is_null());
  EXPECT_EQ(state["devices"][2]["pose_problem"], "no pose yet");

  // The silent client is answered 408 and closed; the monitor stops cleanly.
  char buf[256];
  pollfd p{silent, POLLIN, 0};
  ASSERT_EQ(::poll(&p, 1, 5000), 1);
  const ssize_t got = ::recv(silent, buf, sizeof(buf) - 1, 0);
  ASSERT_GT(got, 0);
  EXPECT_EQ(std::string(buf, static_cast<size_t>(got)).rfind("HTTP/1.1 408 Request Timeout", 0), 0u);
  ::close(silent);
  ASSERT_TRUE(monitor->Deactivate().ok());
  EXPECT_EQ(Get(port, "/").first, "connect failed");
  EXPECT_TRUE(monitor->Shutdown().ok());
}

// map_source: server: the view draws the map a map_server serves, read over DDS once active. The
// monitor starts first (the page says it waits, revision 1); the map_server's radio map arrives
// (revision 2: the page fetches /map.json again), drawn in floor metres; a new version the server
// announces replaces it (revision 3).
TEST(LocalizationMonitorTest, LiveViewDrawsTheMapTheMapServerServes) {
  testing::TempDir dir;
  core::SyntheticMapOptions map_options;
  map_options.num_nodes = 12;
  map_options.num_points = 100;
  core::Map map = core::MakeSyntheticMap(map_options);
  map.metadata.kind = core::MapKind::kRadio;  // a synthetic map is in metres already
  const fs::path path = dir.path() / "radio_test.emloc";
  std::string error;
  ASSERT_TRUE(core::WriteMap(map, path, &error)) << error;

  const std::string prefix = "emloc_monitor_served_test_" + std::to_string(::getpid());
  auto participant = std::make_shared<runtime::Participant>(runtime::DomainFromEnvironment());
  const int port = FreePort();
  auto monitor = MakeMonitor(participant, "devices: [d1]\ntopic_prefix: " + prefix +
                                              "\nreport_period_ms: 0\ncamera: false\nhttp_port: " + std::to_string(port) +
                                              "\nmap_source: server\nmap_id: radio_test\nmap_wait_s: 20\n");
  ASSERT_NE(monitor, nullptr);
  ASSERT_TRUE(monitor->Configure().ok());
  ASSERT_TRUE(monitor->Activate().ok());
  core::Json state = core::Json::parse(Get(port, "/state.json").second);
  EXPECT_EQ(state["map_revision"], 1) << state.dump();
  core::Json drawn = core::Json::parse(Get(port, "/map.json").second);
  EXPECT_TRUE(drawn["nodes"].empty());
  EXPECT_NE(drawn["source"].get<std::string>().find("waiting for map 'radio_test' of the map_server"), std::string::npos)
      << drawn.dump();

  runtime::ComponentContext context;
  context.name = "map_server";
  context.type = "map_server";
  context.participant = participant;
  ASSERT_TRUE(runtime::Parameters::FromYamlText("map: " + path.string() + "\ntopic_prefix: " + prefix +
                                                    "\nwatch_period_s: 0.2\n",
                                                "test.yaml", "map_server", &context.parameters, &error))
      << error;
  auto server = runtime::ComponentRegistry::Global().Create("map_server", context, &error);
  ASSERT_NE(server, nullptr) << error;
  ASSERT_TRUE(server->Configure().ok());
  ASSERT_TRUE(server->Activate().ok());
  ASSERT_TRUE(WaitFor([&] {
    state = core::Json::parse(Get(port, "/state.json").second);
    return state["map_revision"] == 2;
  })) << state.dump();
  drawn = core::Json::parse(Get(port, "/map.json").second);
  EXPECT_EQ(drawn["revision"], 2);
  EXPECT_EQ(drawn["source"], "map 'radio_test' of the map_server (12 nodes, 100 points, radio map)");
  ASSERT_EQ(drawn["nodes"].size(), 12u);
  for (size_t i = 0; i < 12; ++i) {
    const Eigen::Vector3d& t = map.nodes[i].world_from_camera.translation;
    EXPECT_NEAR(drawn["nodes"][i]["xy_m"][0].get<double>(), t.x(), 1e-3) << i;
    EXPECT_NEAR(drawn["nodes"][i]["xy_m"][1].get<double>(), t.y(), 1e-3) << i;
  }

  map_options.num_nodes = 13;
  core::Map next = core::MakeSyntheticMap(map_options);
  next.metadata = map.metadata;
  ASSERT_TRUE(core::WriteMap(next, path, &error)) << error;  // an atomic replace
  ASSERT_TRUE(WaitFor([&] {
    state = core::Json::parse(Get(port, "/state.json").second);
    return state["map_revision"] == 3;
  })) << state.dump();
  EXPECT_EQ(core::Json::parse(Get(port, "/map.json").second)["nodes"].size(), 13u);
  ASSERT_TRUE(monitor->Deactivate().ok());
  EXPECT_TRUE(monitor->Shutdown().ok());
  ASSERT_TRUE(server->Deactivate().ok());
  EXPECT_TRUE(server->Shutdown().ok());
}

// The time series: one record per period with the period's and the cumulative counts per
// stream, the period's latency and localised share, complete on disk after every period; and
// the drain at deactivation that counts a result the server sends after the devices stopped.
TEST(LocalizationMonitorTest, WritesATimeSeriesPerPeriodAndDrainsResults) {
  testing::TempDir dir;
  const std::string prefix = "emloc_monitor_series_" + std::to_string(::getpid());
  const std::filesystem::path series_path = dir.path() / "series.json";
  auto participant = std::make_shared<runtime::Participant>(runtime::DomainFromEnvironment());
  auto monitor = MakeMonitor(participant, "devices: [d1, d2]\ntopic_prefix: " + prefix +
                                              "\nreport_period_ms: 0\nseries_period_s: 1.5\ndrain_s: 3.0\n"
                                              "series_json: " + series_path.string() +
                                              "\nsummary_json: " + (dir.path() / "summary.json").string() + "\n");
  ASSERT_NE(monitor, nullptr);
  ASSERT_TRUE(monitor->Configure().ok());

  const auto state = runtime::QosProfile::State(runtime::kStateDepth);
  runtime::Writer<PoseStamped> pose(*participant, runtime::RosTopicName(runtime::PoseTopic(prefix, "d1")), state);
  runtime::Writer<nav_msgs_msg_dds__Odometry_> odometry(
      *participant, runtime::RosTopicName(runtime::OdometryTopic(prefix, "d1")), state);
  runtime::Writer<emloc_msg_dds__LocalizationStatus_> status(
      *participant, runtime::RosTopicName(runtime::StatusTopic(prefix)), state);
  runtime::Writer<sensor_msgs_msg_dds__CompressedImage_> image(
      *participant, runtime::RosTopicName(runtime::ImageTopic(prefix, "d1")),
      runtime::QosProfile::State(runtime::kImageDepth));
  runtime::Writer<emloc_msg_dds__MatchRequest_> request(
      *participant, runtime::RosTopicName(runtime::MatchRequestTopic(prefix)), state);
  runtime::Writer<emloc_msg_dds__MatchResult_> result(
      *participant, runtime::RosTopicName(runtime::MatchResultTopic(prefix)), state);
  std::this_thread::sleep_for(200ms);  // discovery on loopback, before the first period starts
  ASSERT_TRUE(monitor->Activate().ok());

  char format[] = "jpeg";
  auto send_image = [&](int64_t stamp_ns) {
    sensor_msgs_msg_dds__CompressedImage_ m{};
    m.header.stamp = runtime::ToRosTime(stamp_ns);
    m.format = format;
    image.Write(m);
  };
  auto send_result = [&](const char* device, int64_t stamp_ns) {
    emloc_msg_dds__MatchResult_ m{};
    runtime::CopyBounded(device, m.device_id);
    m.header.stamp = runtime::ToRosTime(stamp_ns);
    m.world_from_camera.pose.orientation.w = 1.0;
    result.Write(m);
  };
  auto set_status = [&](uint8_t s) {
    emloc_msg_dds__LocalizationStatus_ m{};
    runtime::CopyBounded("d1", m.device_id);
    m.status = s;
    status.Write(m);
    std::this_thread::sleep_for(50ms);
  };
  nav_msgs_msg_dds__Odometry_ odom{};
  odom.pose.pose.orientation.w = 1.0;
  // JSON Lines: the header line, then the records written so far.
  auto records = [&]() -> core::Json {
    std::istringstream lines(testing::ReadFile(series_path));
    core::Json out = core::Json::array();
    std::string line;
    if (!std::getline(lines, line)) return out;
    EXPECT_EQ(core::Json::parse(line).at("series_period_s").get<double>(), 1.5) << line;
    while (std::getline(lines, line)) out.push_back(core::Json::parse(line));
    return out;
  };

  // Period 1: coarse, 2 poses, 1 odometry, 3 images of which 2 answered after >= 50 ms.
  set_status(emloc_msg_dds__kStatusCoarse);
  pose.Write(Pose(1000000000LL, 1.0, 0.0));
  pose.Write(Pose(2000000000LL, 2.0, 0.0));
  odometry.Write(odom);
  for (int i = 1; i <= 3; ++i) send_image(i * 1000000000LL);
  std::this_thread::sleep_for(50ms);
  send_result("d1", 1000000000LL);
  send_result("d1", 2000000000LL);
  ASSERT_TRUE(WaitFor([&] { return records().size() >= 1; }));

  // Period 2: localised, 3 poses, 4 odometry, 2 images, 1 answered after >= 100 ms.
  set_status(emloc_msg_dds__kStatusLocalized);
  for (int i = 0; i < 3; ++i) pose.Write(Pose(3000000000LL + i, 3.0, 0.0));
  for (int i = 0; i < 4; ++i) odometry.Write(odom);
  send_image(4000000000LL);
  send_image(5000000000LL);
  std::this_thread::sleep_for(100ms);
  send_result("d1", 5000000000LL);
  ASSERT_TRUE(WaitFor([&] { return records().size() >= 2; }));

  // After it: d2 asks, and the server's answer comes 300 ms into the monitor's deactivation.
  emloc_msg_dds__MatchRequest_ req{};
  runtime::CopyBounded("d2", req.device_id);
  req.header.stamp = runtime::ToRosTime(6000000000LL);
  uint32_t node = 1;
  uint8_t bytes[4] = {1, 2, 3, 4};
  req.node_ids._buffer = &node;
  req.node_ids._length = req.node_ids._maximum = 1;
  req.image.format = format;
  req.image.data._buffer = bytes;
  req.image.data._length = req.image.data._maximum = 4;
  request.Write(req);
  std::thread server([&] {
    std::this_thread::sleep_for(300ms);
    send_result("d2", 6000000000LL);
  });
  const runtime::Status deactivated = monitor->Deactivate();
  server.join();
  ASSERT_TRUE(deactivated.ok()) << deactivated.message();

  const core::Json series = records();
  ASSERT_EQ(series.size(), 3u) << series.dump();  // two periods and the last, shorter one
  const core::Json& first = series[0]["devices"]["d1"];
  EXPECT_NEAR(series[0]["t_s"].get<double>(), 1.5, 0.3) << series.dump();
  EXPECT_EQ(first["period"]["images"], 3) << first.dump();
  EXPECT_EQ(first["period"]["poses"], 2) << first.dump();
  EXPECT_EQ(first["period"]["odometry"], 1) << first.dump();
  EXPECT_EQ(first["period"]["results"], 2) << first.dump();
  EXPECT_EQ(first["latency_ms"]["count"], 2) << first.dump();
  EXPECT_GE(first["latency_ms"]["p50"].get<double>(), 45.0) << first.dump();
  EXPECT_GE(first["latency_ms"]["max"].get<double>(), first["latency_ms"]["p95"].get<double>()) << first.dump();
  EXPECT_EQ(first["localized_share"], 0.0) << first.dump();
  EXPECT_EQ(series[0]["all"]["latency_ms"]["samples"].size(), 2u) << series[0].dump();
  const core::Json& second = series[1]["devices"]["d1"];
  EXPECT_EQ(second["period"]["images"], 2) << second.dump();
  EXPECT_EQ(second["cumulative"]["images"], 5) << second.dump();
  EXPECT_EQ(second["period"]["odometry"], 4) << second.dump();
  EXPECT_EQ(second["cumulative"]["odometry"], 5) << second.dump();
  EXPECT_EQ(second["period"]["results"], 1) << second.dump();
  EXPECT_EQ(second["cumulative"]["results"], 3) << second.dump();
  EXPECT_EQ(second["latency_ms"]["count"], 1) << second.dump();
  EXPECT_GE(second["latency_ms"]["p95"].get<double>(), 95.0) << second.dump();
  EXPECT_EQ(second["localized_share"], 1.0) << second.dump();
  EXPECT_EQ(series[1]["all"]["period"]["images"], 2) << series[1].dump();
  EXPECT_EQ(series[1]["all"]["cumulative"]["poses"], 5) << series[1].dump();
  EXPECT_TRUE(series[1]["devices"]["d2"]["localized_share"].is_null()) << series[1].dump();
  // The drain waited for d2's answer: the last record and the summary count it.
  const core::Json& last = series[2]["devices"]["d2"];
  EXPECT_EQ(last["period"]["requests"], 1) << last.dump();
  EXPECT_EQ(last["period"]["results"], 1) << last.dump();
  const core::Json summary = core::Json::parse(testing::ReadFile(dir.path() / "summary.json"));
  EXPECT_EQ(summary["devices"]["d2"]["results"], 1) << summary.dump();
  EXPECT_EQ(summary["all"]["odometry"], 5) << summary.dump();
  EXPECT_TRUE(monitor->Shutdown().ok());
}

TEST(LocalizationMonitorTest, RejectsBadParameters) {
  auto participant = std::make_shared<runtime::Participant>(runtime::DomainFromEnvironment());
  for (const char* yaml : {"devices: []\n", "devices: [a]\nmetres_per_unit: -1\n", "devices: [a]\ngt_max_gap_s: 0\n", "devices: [a]\nsilent_after_s: 0\n",
                           "devices: [a]\nseries_period_s: 0\n", "devices: [a]\ndrain_s: -1\n",
                           "devices: [a]\nunknown_key: 1\n", "devices: [a]\nhttp_port: 70000\n",
                           "devices: [a]\nhttp_port: 0\nhttp_bind: localhost\n",
                           "devices: [a]\nhttp_port: 0\nmap: /nonexistent/map.emloc\n",
                           "devices: [a]\nmap: some.emloc\n", "devices: [a]\nmap_source: server\n",
                           "devices: [a]\nhttp_port: 0\nmap_source: server\nmap: some.emloc\n",
                           "devices: [a]\nhttp_port: 0\nmap_source: elsewhere\n",
                           "devices: [a]\nhttp_port: 0\nmap_source: server\nmap_wait_s: 0\n"}) {
    auto monitor = MakeMonitor(participant, yaml);
    ASSERT_NE(monitor, nullptr) << yaml;
    EXPECT_FALSE(monitor->Configure().ok()) << yaml;
  }
}

}  // namespace
}  // namespace emloc::monitor
