#include "emloc/sensing/trace_player.h"

#include "tests/testing/test_env.h"

namespace emloc::sensing {
namespace {

core::SensorTrace MakeTrace() {
  core::SensorTrace t;
  for (int64_t s : {1, 3}) {
    core::ImuSample imu;
    imu.stamp_ns = s * 1'000'000'000;
    t.imu.push_back(imu);
  }
  core::MagneticSample mag;
  mag.stamp_ns = 2'000'000'000;
  t.magnetic.push_back(mag);
  for (int64_t s : {1, 5}) {
    core::WifiScan scan;
    scan.stamp_ns = s * 1'000'000'000;
    t.wifi.push_back(scan);
  }
  core::Waypoint wp;
  wp.stamp_ns = 4'000'000'000;
  t.waypoints.push_back(wp);
  return t;
}

TEST(TracePlayerTest, MergesStreamsInTimeOrder) {
  const core::SensorTrace trace = MakeTrace();
  TracePlayer player(trace, TracePlayerOptions{});
  ASSERT_EQ(player.events().size(), 6u);
  int64_t last = 0;
  std::vector<TraceEventKind> kinds;
  while (!player.Done()) {
    const TraceEvent& e = player.Pop();
    EXPECT_GE(e.stamp_ns, last);
    last = e.stamp_ns;
    kinds.push_back(e.kind);
  }
  // Same stamp (1 s): IMU before WiFi.
  EXPECT_EQ(kinds[0], TraceEventKind::kImu);
  EXPECT_EQ(kinds[1], TraceEventKind::kWifi);
  EXPECT_EQ(kinds.back(), TraceEventKind::kWifi);
  EXPECT_EQ(player.Played(), 6u);
}

TEST(TracePlayerTest, SpeedScalesDueTimes) {
  const core::SensorTrace trace = MakeTrace();
  TracePlayerOptions options;
  options.speed = 4.0;
  TracePlayer player(trace, options);
  EXPECT_DOUBLE_EQ(player.DurationSeconds(), 1.0);  // 4 s of trace at 4x
  EXPECT_DOUBLE_EQ(player.DueSeconds(player.events()[2]), 0.25);
}

TEST(TracePlayerTest, StreamSelectionAndOptionChecks) {
  const core::SensorTrace trace = MakeTrace();
  TracePlayerOptions options;
  options.imu = false;
  options.waypoints = false;
  TracePlayer player(trace, options);
  EXPECT_EQ(player.events().size(), 3u);
  std::string error;
  EXPECT_TRUE(options.Check(&error));
  options.speed = 0.0;
  EXPECT_FALSE(options.Check(&error));
  EXPECT_NE(error.find("speed"), std::string::npos);
  options.speed = 1.0;
  options.magnetic = options.wifi = false;
  EXPECT_TRUE(options.Check(&error));  // odometry and images are still on
  options.odometry = options.images = false;
  EXPECT_FALSE(options.Check(&error));
}

// Odometry, frames and their camera info play too; a frame's camera info comes before it.
TEST(TracePlayerTest, OdometryFramesAndCameraInfoPlayInOrder) {
  core::SensorTrace trace;
  trace.images.push_back({200, "a.jpg"});
  trace.camera_info.push_back({200, {}});
  trace.odometry.push_back({});
  trace.odometry.back().stamp_ns = 100;
  TracePlayer player(trace, TracePlayerOptions{});
  ASSERT_EQ(player.events().size(), 3u);
  EXPECT_EQ(player.events()[0].kind, TraceEventKind::kOdometry);
  EXPECT_EQ(player.events()[1].kind, TraceEventKind::kCameraInfo);
  EXPECT_EQ(player.events()[2].kind, TraceEventKind::kImage);
  TracePlayerOptions no_images;
  no_images.images = false;
  EXPECT_EQ(TracePlayer(trace, no_images).events().size(), 1u);
}

TEST(TracePlayerTest, EmptyTrace) {
  core::SensorTrace trace;
  TracePlayer player(trace, TracePlayerOptions{});
  EXPECT_TRUE(player.Done());
  EXPECT_DOUBLE_EQ(player.DurationSeconds(), 0.0);
}

}  // namespace
}  // namespace emloc::sensing
