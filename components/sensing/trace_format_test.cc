#include "emloc/sensing/trace_format.h"

#include <zlib.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "tests/testing/test_env.h"

namespace emloc::sensing {
namespace {

namespace fs = std::filesystem;

core::SensorTrace MakeTrace() {
  core::SensorTrace t;
  t.name = "walk one";
  core::ImuSample imu;
  imu.stamp_ns = 1'600'000'000'123'456'789;
  imu.linear_acceleration_mps2 = {0.1, -0.2, 9.80665};
  imu.angular_velocity_radps = {1e-3, 2.5e-7, -0.3};
  imu.has_angular_velocity = true;
  imu.world_from_device = Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()));
  t.imu.push_back(imu);
  imu.stamp_ns += 20'000'000;
  imu.world_from_device.reset();
  t.imu.push_back(imu);
  t.magnetic.push_back({imu.stamp_ns, {12.5, -30.25, 40.125}});
  core::WifiScan scan;
  scan.stamp_ns = imu.stamp_ns + 5;
  scan.observations.push_back({0x1a2b3c4d5e6fULL, "Cafe Wifi 2", -61.0f, 2412, scan.stamp_ns - 1000});
  scan.observations.push_back({0x000000000001ULL, "", -90.5f, 5180, scan.stamp_ns});
  t.wifi.push_back(scan);
  t.images.push_back({imu.stamp_ns + 7, "images/frame 0001.jpg"});
  t.waypoints.push_back({imu.stamp_ns, {1.0 / 3.0, -2e10}});
  return t;
}

TEST(TraceFormatTest, RoundTripIsLossless) {
  const core::SensorTrace t = MakeTrace();
  std::stringstream text;
  WriteTraceText(t, text);
  core::SensorTrace r;
  std::string error;
  ASSERT_TRUE(ParseTraceText(text, "mem", &r, &error)) << error;
  EXPECT_EQ(r.stats.malformed, 0u) << (r.stats.problems.empty() ? "" : r.stats.problems[0]);
  EXPECT_EQ(r.stats.records, 7u);  // 2 IMU, 1 MAG, 2 WIFI lines, 1 IMAGE, 1 GT
  ASSERT_EQ(r.imu.size(), 2u);
  EXPECT_EQ(r.imu[0].stamp_ns, t.imu[0].stamp_ns);
  EXPECT_EQ(r.imu[0].linear_acceleration_mps2, t.imu[0].linear_acceleration_mps2);
  EXPECT_EQ(r.imu[0].angular_velocity_radps, t.imu[0].angular_velocity_radps);
  ASSERT_TRUE(r.imu[0].world_from_device.has_value());
  EXPECT_NEAR(r.imu[0].world_from_device->angularDistance(*t.imu[0].world_from_device), 0.0, 1e-12);
  EXPECT_FALSE(r.imu[1].world_from_device.has_value());
  ASSERT_EQ(r.magnetic.size(), 1u);
  EXPECT_EQ(r.magnetic[0].field_ut, t.magnetic[0].field_ut);
  ASSERT_EQ(r.wifi.size(), 1u);
  ASSERT_EQ(r.wifi[0].observations.size(), 2u);
  EXPECT_EQ(r.wifi[0].observations[0].bssid, 0x1a2b3c4d5e6fULL);
  EXPECT_EQ(r.wifi[0].observations[0].ssid, "Cafe Wifi 2");
  EXPECT_EQ(r.wifi[0].observations[0].rssi_dbm, -61.0f);
  EXPECT_EQ(r.wifi[0].observations[0].frequency_mhz, 2412u);
  EXPECT_EQ(r.wifi[0].observations[0].last_seen_ns, t.wifi[0].observations[0].last_seen_ns);
  EXPECT_EQ(r.wifi[0].observations[1].ssid, "");
  EXPECT_EQ(r.wifi[0].observations[1].rssi_dbm, -90.5f);
  ASSERT_EQ(r.images.size(), 1u);
  EXPECT_EQ(r.images[0].path, "images/frame 0001.jpg");
  ASSERT_EQ(r.waypoints.size(), 1u);
  EXPECT_EQ(r.waypoints[0].position_m, t.waypoints[0].position_m);
}

TEST(TraceFormatTest, MalformedLinesAreReportedWithLineNumbersAndSkipped) {
  std::stringstream text(
      "# a comment\n"
      "emloc-trace 1\n"
      "IMU 100 0 0 9.8 0 0 0\n"
      "IMU 200 0 nan 9.8 0 0 0\n"           // line 4: NaN
      "IMU 300 0 0 9.8 0 0\n"               // line 5: too few
      "MAG x 1 2 3\n"                        // line 6: bad stamp
      "WIFI 400 zz:00:00:00:00:01 -50 2412 400\n"  // line 7: bad MAC
      "FUTURE_SENSOR 500 1 2 3\n"           // unknown: skipped
      "IMU 600 0 0 9.8 0 0 0 2 0 0 0\n"     // line 9: not a unit quaternion
      "GT 700 1 inf\n"                       // line 10: non-finite
      "IMAGE 800\n"                          // line 11: no path
      "GT 50 1 2\n");                        // out of order: sorted
  core::SensorTrace r;
  std::string error;
  ASSERT_TRUE(ParseTraceText(text, "bad.emtrace", &r, &error)) << error;
  EXPECT_EQ(r.imu.size(), 1u);
  EXPECT_EQ(r.stats.malformed, 7u);
  EXPECT_EQ(r.stats.skipped_unknown, 1u);
  ASSERT_EQ(r.stats.problems.size(), 7u);
  EXPECT_EQ(r.stats.problems[0].rfind("bad.emtrace:4: ", 0), 0u) << r.stats.problems[0];
  EXPECT_EQ(r.stats.problems[6].rfind("bad.emtrace:11: ", 0), 0u) << r.stats.problems[6];
  ASSERT_EQ(r.waypoints.size(), 1u);
  EXPECT_EQ(r.waypoints[0].stamp_ns, 50);
}

// Version 2's ODOM record: a robot's planar odometry, with or without its covariance, round trips
// exactly; a version-1 file (no ODOM records) still reads; bad ODOM lines are counted, never fatal.
TEST(TraceFormatTest, OdometryRecordsRoundTripAndVersion1StillReads) {
  core::SensorTrace t = MakeTrace();
  core::OdometrySample o;
  o.stamp_ns = 1'600'000'000'200'000'000;
  o.position_m = {1.0 / 3.0, -2.5};
  o.yaw_rad = 0.7;
  t.odometry.push_back(o);  // no covariance
  o.stamp_ns -= 100'000'000;  // written out of order: read back sorted
  o.covariance << 0.01, 1e-4, 0.0, 1e-4, 0.02, -3e-5, 0.0, -3e-5, 1e-3;
  t.odometry.push_back(o);
  std::stringstream text;
  WriteTraceText(t, text);
  EXPECT_EQ(text.str().rfind("emloc-trace 2\n", 0), 0u) << text.str();
  core::SensorTrace r;
  std::string error;
  ASSERT_TRUE(ParseTraceText(text, "mem", &r, &error)) << error;
  EXPECT_EQ(r.stats.malformed, 0u) << (r.stats.problems.empty() ? "" : r.stats.problems[0]);
  ASSERT_EQ(r.odometry.size(), 2u);
  EXPECT_EQ(r.odometry[0].stamp_ns, o.stamp_ns);
  EXPECT_EQ(r.odometry[0].position_m, o.position_m);
  EXPECT_EQ(r.odometry[0].yaw_rad, o.yaw_rad);
  EXPECT_EQ(r.odometry[0].covariance, o.covariance);
  EXPECT_TRUE(r.odometry[1].covariance.isZero(0.0));

  std::stringstream v1("emloc-trace 1\nIMU 5 0 0 9.8 0 0 0\nGT 5 1 2\n");
  ASSERT_TRUE(ParseTraceText(v1, "v1", &r, &error)) << error;
  EXPECT_EQ(r.imu.size(), 1u);
  EXPECT_TRUE(r.odometry.empty());

  std::stringstream bad("emloc-trace 2\nODOM 1 0 0\nODOM 2 0 0 nan\nODOM 3 0 0 0 1 0 0 0 1 0 0 0\n"
                        "ODOM 4 0 0 0 1 0.5 0 0 1 0 0 0 1\nODOM 5 0 0 0 -1 0 0 0 1 0 0 0 1\nODOM 6 1 2 3\n");
  ASSERT_TRUE(ParseTraceText(bad, "bad", &r, &error)) << error;
  EXPECT_EQ(r.stats.malformed, 5u);
  ASSERT_EQ(r.odometry.size(), 1u);
  EXPECT_EQ(r.odometry[0].stamp_ns, 6);
  ASSERT_EQ(r.stats.problems.size(), 5u);
  EXPECT_EQ(r.stats.problems[3], "bad:5: ODOM covariance must be symmetric with a diagonal >= 0");

  t.odometry[0].yaw_rad = std::nan("");
  std::stringstream out;
  EXPECT_THROW(WriteTraceText(t, out), std::invalid_argument);
}

// CAMINFO (version 2): a camera's intrinsics round trip exactly, with and without distortion
// coefficients and with an empty distortion model; bad CAMINFO lines are counted, never fatal.
TEST(TraceFormatTest, CameraInfoRecordsRoundTrip) {
  core::SensorTrace t = MakeTrace();
  core::CameraInfoSample c;
  c.stamp_ns = 1'600'000'000'300'000'000;
  c.camera.width = 960;
  c.camera.height = 540;
  const double k[9] = {700.25, 0, 479.5, 0, 701.0 / 3.0, 269.5, 0, 0, 1};
  std::copy(k, k + 9, c.camera.k);
  c.camera.distortion_model = "plumb_bob";
  c.camera.d = {0.01, -1e-3, 0, 0, 0};
  t.camera_info.push_back(c);
  c.stamp_ns -= 1;
  c.camera.distortion_model = "";
  c.camera.d.clear();
  t.camera_info.push_back(c);
  std::stringstream text;
  WriteTraceText(t, text);
  core::SensorTrace r;
  std::string error;
  ASSERT_TRUE(ParseTraceText(text, "mem", &r, &error)) << error;
  EXPECT_EQ(r.stats.malformed, 0u) << (r.stats.problems.empty() ? "" : r.stats.problems[0]);
  ASSERT_EQ(r.camera_info.size(), 2u);
  EXPECT_EQ(r.camera_info[0].stamp_ns, c.stamp_ns);  // sorted
  EXPECT_EQ(r.camera_info[0].camera.distortion_model, "");
  EXPECT_TRUE(r.camera_info[0].camera.d.empty());
  const core::RosCamera& b = r.camera_info[1].camera;
  EXPECT_EQ(b.width, 960u);
  EXPECT_EQ(b.height, 540u);
  for (int i = 0; i < 9; ++i) EXPECT_EQ(b.k[i], k[i]) << i;
  EXPECT_EQ(b.distortion_model, "plumb_bob");
  EXPECT_EQ(b.d, t.camera_info[0].camera.d);
  EXPECT_EQ(r.EndNs(), std::max(t.EndNs(), t.camera_info[0].stamp_ns));

  std::stringstream bad("emloc-trace 2\nCAMINFO 1 960 540 1 0 0 0 1 0 0 0\n"
                        "CAMINFO 2 -5 540 1 0 0 0 1 0 0 0 1 plumb_bob\n"
                        "CAMINFO 3 960 540 1 0 0 0 1 0 0 0 1 plumb_bob 0.1 nan\n"
                        "CAMINFO 4 960 540 1 0 0 0 1 0 0 0 1 plumb_bob 0.1\n");
  ASSERT_TRUE(ParseTraceText(bad, "bad", &r, &error)) << error;
  EXPECT_EQ(r.stats.malformed, 3u);
  ASSERT_EQ(r.camera_info.size(), 1u);
  EXPECT_EQ(r.camera_info[0].stamp_ns, 4);
  EXPECT_EQ(r.camera_info[0].camera.d, std::vector<double>{0.1});

  t.camera_info[0].camera.distortion_model = "plumb bob";
  std::stringstream out;
  EXPECT_THROW(WriteTraceText(t, out), std::invalid_argument);
}

// A last line without its newline may be a record cut off by a crash (a shorter number still
// parses), so it is skipped and counted; the same line with its newline reads.
TEST(TraceFormatTest, ALastLineWithoutNewlineIsSkipped) {
  core::SensorTrace r;
  std::string error;
  std::stringstream cut("emloc-trace 2\nMAG 1 1 2 3\nMAG 2 1 2 3");
  ASSERT_TRUE(ParseTraceText(cut, "cut", &r, &error)) << error;
  ASSERT_EQ(r.magnetic.size(), 1u);
  EXPECT_EQ(r.stats.malformed, 1u);
  ASSERT_EQ(r.stats.problems.size(), 1u);
  EXPECT_EQ(r.stats.problems[0], "cut:3: the last line has no newline (cut off?); skipped");
  std::stringstream whole("emloc-trace 2\nMAG 1 1 2 3\nMAG 2 1 2 3\n");
  ASSERT_TRUE(ParseTraceText(whole, "whole", &r, &error)) << error;
  EXPECT_EQ(r.magnetic.size(), 2u);
  EXPECT_EQ(r.stats.malformed, 0u);
  std::stringstream header_only("emloc-trace 2");
  EXPECT_TRUE(ParseTraceText(header_only, "h", &r, &error)) << error;
  EXPECT_TRUE(r.Empty());
}

// The appender (the recorder's writer): a file that is read while records are still being
// added holds exactly the flushed ones, in a valid trace; a closed file holds them all and reads
// like WriteTraceText's; an existing file is never touched; unrepresentable values are refused
// one record at a time.
TEST(TraceFormatTest, AppenderFilesReadUpToTheLastFlush) {
  testing::TempDir tmp;
  const fs::path path = tmp.path() / "session.emtrace";
  std::string error;
  auto appender = TraceAppender::Create(path, "session one", &error);
  ASSERT_TRUE(appender) << error;
  const core::SensorTrace t = MakeTrace();
  for (const auto& s : t.imu) EXPECT_TRUE(appender->Add(s));
  EXPECT_TRUE(appender->Add(t.wifi[0]));
  ASSERT_TRUE(appender->Flush(&error)) << error;
  EXPECT_EQ(appender->flushed_records(), 3u);
  EXPECT_TRUE(appender->Add(t.magnetic[0]));
  EXPECT_TRUE(appender->Add(t.images[0]));
  EXPECT_EQ(appender->buffered_records(), 2u);
  EXPECT_GT(appender->buffered_bytes(), 0u);

  // As a crash would leave it: the flushed records only.
  core::SensorTrace mid;
  ASSERT_TRUE(ReadTraceFile(path, &mid, &error)) << error;
  EXPECT_EQ(mid.imu.size(), 2u);
  ASSERT_EQ(mid.wifi.size(), 1u);
  EXPECT_EQ(mid.wifi[0].observations.size(), 2u);
  EXPECT_TRUE(mid.magnetic.empty());
  EXPECT_EQ(mid.stats.malformed, 0u);

  core::ImuSample bad = t.imu[0];
  bad.linear_acceleration_mps2.y() = std::nan("");
  EXPECT_FALSE(appender->Add(bad));
  core::ImageRef bad_path{5, "a\nb"};
  EXPECT_FALSE(appender->Add(bad_path));
  EXPECT_EQ(appender->rejected(), 2u);
  EXPECT_EQ(appender->buffered_records(), 2u);
  for (const auto& s : t.waypoints) EXPECT_TRUE(appender->Add(s));
  ASSERT_TRUE(appender->Close(&error)) << error;
  EXPECT_TRUE(appender->Close(&error));
  EXPECT_FALSE(appender->Flush(&error));

  core::SensorTrace all, expected;
  ASSERT_TRUE(ReadTraceFile(path, &all, &error)) << error;
  std::stringstream text;
  WriteTraceText(t, text);
  ASSERT_TRUE(ParseTraceText(text, "mem", &expected, &error)) << error;
  EXPECT_EQ(all.stats.malformed, 0u);
  EXPECT_EQ(all.stats.records, expected.stats.records);
  EXPECT_EQ(all.imu.size(), 2u);
  EXPECT_EQ(all.magnetic[0].field_ut, expected.magnetic[0].field_ut);
  EXPECT_EQ(all.images[0].path, expected.images[0].path);
  EXPECT_EQ(all.waypoints[0].position_m, expected.waypoints[0].position_m);
  std::ifstream in(path);
  std::string first, second;
  std::getline(in, first);
  std::getline(in, second);
  EXPECT_EQ(first, "emloc-trace 2");
  EXPECT_EQ(second, "# name session one");

  // An existing session is refused, and left as it was.
  const auto size = fs::file_size(path);
  EXPECT_EQ(TraceAppender::Create(path, "again", &error), nullptr);
  EXPECT_NE(error.find("cannot create"), std::string::npos) << error;
  EXPECT_EQ(fs::file_size(path), size);
  EXPECT_EQ(TraceAppender::Create(tmp.path() / "no/such/dir/x.emtrace", "", &error), nullptr);
  EXPECT_EQ(TraceAppender::Create(tmp.path() / "y.emtrace", "two\nlines", &error), nullptr);
  EXPECT_FALSE(fs::exists(tmp.path() / "y.emtrace"));
}

TEST(TraceFormatTest, HeaderVersionAndMissingFilesFailWithOneLine) {
  std::string error;
  core::SensorTrace r;
  std::stringstream empty("");
  EXPECT_FALSE(ParseTraceText(empty, "empty.emtrace", &r, &error));
  EXPECT_NE(error.find("empty.emtrace"), std::string::npos) << error;
  std::stringstream wrong("timestamp\tTYPE_ACCELEROMETER 1 2 3\n");
  EXPECT_FALSE(ParseTraceText(wrong, "ilc.txt", &r, &error));
  EXPECT_NE(error.find("not an emloc trace"), std::string::npos) << error;
  std::stringstream future("emloc-trace 3\nIMU 1 0 0 0 0 0 0\n");
  EXPECT_FALSE(ParseTraceText(future, "v3", &r, &error));
  EXPECT_EQ(error, "v3: trace format version 3 (this build reads 1 to 2)");
  std::stringstream zero("emloc-trace 0\n");
  EXPECT_FALSE(ParseTraceText(zero, "v0", &r, &error));
  EXPECT_FALSE(ReadTraceFile("/nonexistent/x.emtrace", &r, &error));
  EXPECT_NE(error.find("cannot open"), std::string::npos);
}

TEST(TraceFormatTest, WriteIsAtomicAndRejectsUnrepresentableValues) {
  testing::TempDir tmp;
  const fs::path path = tmp.path() / "walk.emtrace";
  std::string error;
  ASSERT_TRUE(WriteTraceFile(MakeTrace(), path, &error)) << error;
  core::SensorTrace r;
  ASSERT_TRUE(ReadTraceFile(path, &r, &error)) << error;
  EXPECT_EQ(r.imu.size(), 2u);
  const auto size = fs::file_size(path);

  core::SensorTrace bad = MakeTrace();
  bad.magnetic[0].field_ut.x() = std::nan("");
  EXPECT_FALSE(WriteTraceFile(bad, path, &error));
  EXPECT_NE(error.find("non-finite"), std::string::npos) << error;
  EXPECT_EQ(fs::file_size(path), size);  // the old file is intact
  EXPECT_FALSE(fs::exists(path.string() + ".tmp"));
  bad = MakeTrace();
  bad.images[0].path = "a\nb";
  EXPECT_FALSE(WriteTraceFile(bad, path, &error));
  EXPECT_FALSE(WriteTraceFile(MakeTrace(), tmp.path() / "no/such/dir/x.emtrace", &error));
}

// `text` gzip-compressed into `path` (zlib's own writer).
void WriteGzip(const fs::path& path, const std::string& text) {
  gzFile f = gzopen(path.c_str(), "wb");
  ASSERT_NE(f, nullptr);
  ASSERT_EQ(gzwrite(f, text.data(), static_cast<unsigned>(text.size())), static_cast<int>(text.size()));
  ASSERT_EQ(gzclose(f), Z_OK);
}

TEST(TraceFormatTest, GzipTracesReadAsPlainOnesAndDamagedOnesFailWithOneLine) {
  testing::TempDir tmp;
  // Enough records that the compressed stream spans several 64 KiB read blocks.
  core::SensorTrace t = MakeTrace();
  for (int i = 0; i < 20000; ++i) {
    core::ImuSample imu = t.imu.back();
    imu.stamp_ns += 20'000'000;
    imu.linear_acceleration_mps2.x() = 0.001 * i;
    t.imu.push_back(imu);
  }
  std::stringstream text;
  WriteTraceText(t, text);
  const fs::path plain = tmp.path() / "walk.emtrace";
  const fs::path packed = tmp.path() / "walk.emtrace.gz";
  std::ofstream(plain, std::ios::binary) << text.str();
  WriteGzip(packed, text.str());
  ASSERT_LT(fs::file_size(packed), fs::file_size(plain));
  std::string error;
  core::SensorTrace a, b;
  ASSERT_TRUE(ReadTraceFile(plain, &a, &error)) << error;
  ASSERT_TRUE(ReadTraceFile(packed, &b, &error)) << error;
  EXPECT_EQ(b.stats.records, a.stats.records);
  EXPECT_EQ(b.stats.malformed, 0u);
  ASSERT_EQ(b.imu.size(), t.imu.size());
  EXPECT_EQ(b.imu.back().stamp_ns, t.imu.back().stamp_ns);
  EXPECT_EQ(b.imu.back().linear_acceleration_mps2, a.imu.back().linear_acceleration_mps2);
  EXPECT_EQ(b.wifi.size(), 1u);

  // Cut off half way, and with damaged bytes in the middle: false, one line, trace untouched.
  std::ifstream in(packed, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const fs::path cut = tmp.path() / "cut.emtrace.gz";
  std::ofstream(cut, std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  core::SensorTrace untouched = MakeTrace();
  EXPECT_FALSE(ReadTraceFile(cut, &untouched, &error));
  EXPECT_NE(error.find("truncated compressed data"), std::string::npos) << error;
  EXPECT_NE(error.find("cut.emtrace.gz"), std::string::npos) << error;
  EXPECT_EQ(error.find('\n'), std::string::npos) << error;
  EXPECT_EQ(untouched.imu.size(), 2u);
  std::string damaged = bytes;
  for (size_t i = damaged.size() / 3; i < damaged.size() / 3 + 64; ++i) damaged[i] = static_cast<char>(damaged[i] ^ 0x5a);
  const fs::path bad = tmp.path() / "bad.emtrace.gz";
  std::ofstream(bad, std::ios::binary) << damaged;
  EXPECT_FALSE(ReadTraceFile(bad, &untouched, &error));
  EXPECT_NE(error.find("compressed data"), std::string::npos) << error;
  EXPECT_EQ(untouched.imu.size(), 2u);
}

}  // namespace
}  // namespace emloc::sensing
