#include "emloc/sensing/ilc_reader.h"

#include <zlib.h>

#include <fstream>
#include <set>
#include <sstream>

#include "tests/testing/test_env.h"

namespace emloc::sensing {
namespace {

namespace fs = std::filesystem;

const char* kSmallTrace =
    "#\tstartTime:1574569091126\n"
    "1574569091136\tTYPE_WAYPOINT\t84.55\t152.09\n"
    "1574569091251\tTYPE_ACCELEROMETER\t-0.19\t0.95\t9.82\t2\n"
    "1574569091251\tTYPE_GYROSCOPE\t-0.02\t-0.39\t-0.12\t3\n"
    "1574569091251\tTYPE_ROTATION_VECTOR\t0.0\t0.0\t0.7071068\t3\n"
    "1574569091251\tTYPE_MAGNETIC_FIELD\t-3.75\t32.30\t-11.91\t3\n"
    "1574569091271\tTYPE_ACCELEROMETER\t-0.53\t1.32\t9.03\t2\n"
    "1574569093048\tTYPE_WIFI\tHUAWEI-B315-402B\tac:92:32:13:40:2b\t-47\t2432\t1574569091462\n"
    "1574569093048\tTYPE_WIFI\tBONA shop\t20:6b:e7:82:58:a1\t-54\t2412\t1574569091203\n"
    "1574569095048\tTYPE_WIFI\tBONA\t20:6b:e7:82:5a:23\t-60\t2412\t1574569095000\n"
    "1574569095100\tTYPE_BEACON\tx\ty\tz\n"
    "1574569095200\tTYPE_WAYPOINT\t90.0\t150.0\n";

TEST(IlcReaderTest, ParsesEveryUsedRecordKind) {
  std::istringstream in(kSmallTrace);
  core::SensorTrace trace;
  ParseIlcPathText(in, "small.txt", &trace);
  ASSERT_EQ(trace.imu.size(), 2u);
  EXPECT_EQ(trace.imu[0].stamp_ns, 1574569091251LL * 1000000);
  EXPECT_NEAR(trace.imu[0].linear_acceleration_mps2.z(), 9.82, 1e-12);
  EXPECT_TRUE(trace.imu[0].has_angular_velocity);
  EXPECT_NEAR(trace.imu[0].angular_velocity_radps.y(), -0.39, 1e-12);
  ASSERT_TRUE(trace.imu[0].world_from_device.has_value());
  // Rotation vector (0, 0, sin 45deg): 90 degrees about z.
  EXPECT_NEAR(trace.imu[0].world_from_device->w(), 0.7071068, 1e-6);
  // The second accelerometer sample reuses the latest earlier gyroscope reading.
  EXPECT_TRUE(trace.imu[1].has_angular_velocity);
  ASSERT_EQ(trace.magnetic.size(), 1u);
  EXPECT_NEAR(trace.magnetic[0].field_ut.y(), 32.30, 1e-12);
  ASSERT_EQ(trace.wifi.size(), 2u);  // two distinct scan timestamps
  ASSERT_EQ(trace.wifi[0].observations.size(), 2u);
  EXPECT_EQ(trace.wifi[0].observations[0].bssid, 0xac92321340'2bULL);
  EXPECT_EQ(trace.wifi[0].observations[1].ssid, "BONA shop");
  EXPECT_FLOAT_EQ(trace.wifi[0].observations[1].rssi_dbm, -54.0f);
  EXPECT_EQ(trace.wifi[0].observations[0].last_seen_ns, 1574569091462LL * 1000000);
  ASSERT_EQ(trace.waypoints.size(), 2u);
  EXPECT_NEAR(trace.waypoints[1].position_m.x(), 90.0, 1e-12);
  EXPECT_EQ(trace.stats.skipped_unknown, 1u);
  EXPECT_EQ(trace.stats.malformed, 0u);
  EXPECT_EQ(trace.StartNs(), 1574569091136LL * 1000000);
  EXPECT_EQ(trace.EndNs(), 1574569095200LL * 1000000);
}

TEST(IlcReaderTest, MalformedLinesAreReportedWithLineNumbersAndSkipped) {
  std::istringstream in(
      "1574569091251\tTYPE_ACCELEROMETER\t1\t2\n"          // line 1: missing z
      "not_a_number\tTYPE_GYROSCOPE\t1\t2\t3\n"             // line 2: bad stamp
      "1574569091251\tTYPE_WIFI\tssid\tzz:92:32:13:40:2b\t-47\t2432\t1\n"  // line 3: bad MAC
      "1574569091251\tTYPE_WIFI\tssid\tac:92:32:13:40:2b\t+47\t2432\t1\n"  // line 4: RSSI > 0
      "1574569091251\tTYPE_MAGNETIC_FIELD\tnan\t1\t1\t3\n"  // line 5: NaN
      "1574569091300\tTYPE_ACCELEROMETER\t0\t0\t9.8\t2\n");  // line 6: good
  core::SensorTrace trace;
  ParseIlcPathText(in, "bad.txt", &trace);
  EXPECT_EQ(trace.stats.malformed, 5u);
  ASSERT_EQ(trace.stats.problems.size(), 5u);
  EXPECT_NE(trace.stats.problems[0].find("bad.txt:1:"), std::string::npos);
  EXPECT_NE(trace.stats.problems[2].find("bad.txt:3:"), std::string::npos);
  EXPECT_NE(trace.stats.problems[2].find("BSSID"), std::string::npos);
  EXPECT_NE(trace.stats.problems[4].find("bad.txt:5:"), std::string::npos);
  ASSERT_EQ(trace.imu.size(), 1u);
  EXPECT_TRUE(trace.magnetic.empty());
  EXPECT_TRUE(trace.wifi.empty());
}

TEST(IlcReaderTest, StampsAndFrequenciesOutOfRangeAreMalformed) {
  // Found by tests/fuzz (ilc): ms -> ns overflowed int64, a huge frequency overflowed uint32.
  std::istringstream in(
      "9223372036855\tTYPE_ACCELEROMETER\t0\t0\t9.8\t2\n"  // line 1: ns > int64 max
      "1574569091251\tTYPE_WIFI\tssid\tac:92:32:13:40:2b\t-47\t1e12\t1\n"  // line 2: frequency
      "1574569091251\tTYPE_WIFI\tssid\tac:92:32:13:40:2b\t-47\t2432\t-9223372036854775807\n"
      "9223372036854\tTYPE_ACCELEROMETER\t0\t0\t9.8\t2\n");  // line 4: largest valid stamp
  core::SensorTrace trace;
  ParseIlcPathText(in, "range.txt", &trace);
  EXPECT_EQ(trace.stats.malformed, 3u);
  ASSERT_EQ(trace.stats.problems.size(), 3u);
  EXPECT_NE(trace.stats.problems[0].find("range.txt:1: timestamp"), std::string::npos)
      << trace.stats.problems[0];
  EXPECT_NE(trace.stats.problems[1].find("bad frequency"), std::string::npos);
  EXPECT_NE(trace.stats.problems[2].find("bad last_seen_timestamp"), std::string::npos);
  ASSERT_EQ(trace.imu.size(), 1u);
  EXPECT_EQ(trace.imu[0].stamp_ns, 9223372036854LL * 1000000);
  EXPECT_TRUE(trace.wifi.empty());
}

TEST(IlcReaderTest, MacAddressParsing) {
  EXPECT_EQ(core::ParseMacAddress("00:00:00:00:00:01"), 1u);
  EXPECT_EQ(core::ParseMacAddress("FF:ff:ff:ff:ff:ff"), 0xffffffffffffULL);
  EXPECT_FALSE(core::ParseMacAddress("00:00:00:00:00").has_value());
  EXPECT_FALSE(core::ParseMacAddress("00-00-00-00-00-01").has_value());
  EXPECT_FALSE(core::ParseMacAddress("00:00:00:00:00:0g").has_value());
}

void WriteGzip(const fs::path& path, const std::string& text) {
  gzFile f = gzopen(path.c_str(), "wb");
  ASSERT_NE(f, nullptr);
  ASSERT_EQ(gzwrite(f, text.data(), static_cast<unsigned>(text.size())), static_cast<int>(text.size()));
  gzclose(f);
}

TEST(IlcReaderTest, PlainAndGzipFilesGiveTheSameTrace) {
  emloc::testing::TempDir dir;
  const fs::path plain = dir.path() / "walk.txt";
  const fs::path gz = dir.path() / "walk.txt.gz";
  std::ofstream(plain) << kSmallTrace;
  WriteGzip(gz, kSmallTrace);
  core::SensorTrace a, b;
  std::string error;
  ASSERT_TRUE(ReadIlcPathFile(plain, &a, &error)) << error;
  ASSERT_TRUE(ReadIlcPathFile(gz, &b, &error)) << error;
  EXPECT_EQ(a.name, "walk");
  EXPECT_EQ(b.name, "walk");
  EXPECT_EQ(a.imu.size(), b.imu.size());
  EXPECT_EQ(a.wifi.size(), b.wifi.size());
  EXPECT_EQ(a.waypoints.size(), b.waypoints.size());
  EXPECT_EQ(a.EndNs(), b.EndNs());
}

TEST(IlcReaderTest, MissingAndCorruptFilesFailWithOneLineErrors) {
  emloc::testing::TempDir dir;
  core::SensorTrace trace;
  std::string error;
  EXPECT_FALSE(ReadIlcPathFile(dir.path() / "absent.txt.gz", &trace, &error));
  EXPECT_NE(error.find("absent.txt.gz"), std::string::npos);
  EXPECT_EQ(error.find('\n'), std::string::npos);

  // A gzip stream cut in half.
  const fs::path gz = dir.path() / "cut.txt.gz";
  std::string big;
  for (int i = 0; i < 2000; ++i) big += kSmallTrace;
  WriteGzip(gz, big);
  const auto size = fs::file_size(gz);
  fs::resize_file(gz, size / 2);
  error.clear();
  EXPECT_FALSE(ReadIlcPathFile(gz, &trace, &error));
  EXPECT_NE(error.find("cut.txt.gz"), std::string::npos) << error;
}

// Counts lines of one record type straight from the decompressed bytes, as an
// independent check of the parser.
size_t CountRecords(const fs::path& path, const std::string& type) {
  gzFile f = gzopen(path.c_str(), "rb");
  std::string text;
  char buf[1 << 15];
  int n;
  while ((n = gzread(f, buf, sizeof(buf))) > 0) text.append(buf, n);
  gzclose(f);
  size_t count = 0;
  const std::string needle = "\t" + type + "\t";
  for (size_t pos = text.find(needle); pos != std::string::npos; pos = text.find(needle, pos + 1)) {
    ++count;
  }
  return count;
}

void CheckRealTrace(const fs::path& path) {
  core::SensorTrace trace;
  std::string error;
  ASSERT_TRUE(ReadIlcPathFile(path, &trace, &error)) << error;
  EXPECT_EQ(trace.stats.malformed, 0u) << (trace.stats.problems.empty() ? "" : trace.stats.problems[0]);
  EXPECT_EQ(trace.imu.size(), CountRecords(path, "TYPE_ACCELEROMETER"));
  EXPECT_EQ(trace.magnetic.size(), CountRecords(path, "TYPE_MAGNETIC_FIELD"));
  EXPECT_EQ(trace.waypoints.size(), CountRecords(path, "TYPE_WAYPOINT"));
  size_t aps = 0;
  std::set<int64_t> stamps;
  for (const auto& scan : trace.wifi) {
    aps += scan.observations.size();
    stamps.insert(scan.stamp_ns);
  }
  EXPECT_EQ(aps, CountRecords(path, "TYPE_WIFI"));
  EXPECT_EQ(stamps.size(), trace.wifi.size());
  ASSERT_GE(trace.imu.size(), 100u);
  // Phones log the IMU at ~50 Hz; gravity dominates the mean acceleration.
  const double duration_s = (trace.imu.back().stamp_ns - trace.imu.front().stamp_ns) * 1e-9;
  const double rate_hz = (trace.imu.size() - 1) / duration_s;
  EXPECT_GT(rate_hz, 20.0);
  EXPECT_LT(rate_hz, 500.0);
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& s : trace.imu) mean += s.linear_acceleration_mps2;
  mean /= static_cast<double>(trace.imu.size());
  EXPECT_NEAR(mean.norm(), 9.81, 1.5);
}

TEST(IlcReaderTest, BundledSampleWalks) {
  const fs::path dir = emloc::testing::SourceDir() / "data" / "sample" / "ilc" / "site1_F3";
  ASSERT_TRUE(fs::is_directory(dir)) << dir;
  size_t files = 0;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (entry.path().extension() != ".gz") continue;
    SCOPED_TRACE(entry.path().string());
    CheckRealTrace(entry.path());
    ++files;
  }
  EXPECT_EQ(files, 3u);
}

TEST(IlcReaderTest, EverySharedSite2Walk) {
  EMLOC_REQUIRE_SHARED_DATA("ilc/site2/F1/path_data_files");
  const fs::path dir = emloc::testing::SharedDataDir() / "ilc/site2/F1/path_data_files";
  size_t files = 0;
  for (const auto& entry : fs::directory_iterator(dir)) {
    core::SensorTrace trace;
    std::string error;
    ASSERT_TRUE(ReadIlcPathFile(entry.path(), &trace, &error)) << error;
    EXPECT_EQ(trace.stats.malformed, 0u) << entry.path();
    EXPECT_GE(trace.waypoints.size(), 2u) << entry.path();
    ++files;
  }
  EXPECT_GT(files, 50u);
}

}  // namespace
}  // namespace emloc::sensing
