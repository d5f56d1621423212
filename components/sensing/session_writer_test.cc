// The session folder (no DDS): records and frames land in a trace that reads back, the summary
// counts gaps, samples out of order and drops, an existing session is never touched, and the
// buffer flushes early when it is full.

#include "emloc/sensing/session_writer.h"

#include <fstream>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "tests/testing/test_env.h"

namespace emloc::sensing {
namespace {

namespace fs = std::filesystem;

constexpr int64_t kT0 = 1'700'000'000'000'000'000;

std::vector<uint8_t> FakeJpeg(uint8_t fill) {
  std::vector<uint8_t> b = {0xff, 0xd8, 0xff, 0xe0};
  b.resize(64, fill);
  return b;
}

core::Json ReadJson(const fs::path& path) {
  std::ifstream in(path);
  return core::Json::parse(in);
}

TEST(IntervalHistogramTest, MedianAndGapsAreThoseOfTheIntervals) {
  IntervalHistogram h;
  EXPECT_EQ(h.MedianSeconds(), 0.0);
  EXPECT_EQ(h.CountAbove(4.0), 0u);
  for (int i = 0; i < 99; ++i) h.Add(10'000'000);  // 10 ms
  h.Add(200'000'000);                              // one 200 ms gap
  h.Add(35'000'000);                               // 3.5x: not a gap
  EXPECT_NEAR(h.MedianSeconds(), 0.01, 0.01 * 0.05);
  EXPECT_EQ(h.CountAbove(4.0), 1u);
  EXPECT_EQ(h.count(), 101u);
  h.Add(0);                // below the range: the first bin
  h.Add(int64_t{1} << 62);  // above it: the last
  EXPECT_EQ(h.CountAbove(4.0), 2u);
}

TEST(SessionWriterTest, RecordsFramesAndASummary) {
  testing::TempDir tmp;
  const fs::path dir = tmp.path() / "session";
  std::string error;
  auto writer = SessionWriter::Create(dir, "robot1", {}, &error);
  ASSERT_TRUE(writer) << error;
  ASSERT_TRUE(fs::is_directory(dir / kSessionImageDir));

  for (int i = 0; i < 100; ++i) {
    core::ImuSample s;
    s.stamp_ns = kT0 + i * 10'000'000 + (i >= 50 ? 500'000'000 : 0);  // one 510 ms gap
    s.linear_acceleration_mps2 = {0.0, 0.1 * i, 9.8};
    EXPECT_TRUE(writer->Add(s));
  }
  core::ImuSample late;
  late.stamp_ns = kT0 + 5;  // before the previous one: recorded, counted
  EXPECT_TRUE(writer->Add(late));
  core::ImuSample bad = late;
  bad.linear_acceleration_mps2.x() = std::nan("");
  EXPECT_FALSE(writer->Add(bad));

  const std::vector<uint8_t> frame = FakeJpeg(7);
  std::string why;
  ASSERT_TRUE(writer->AddImage(kT0 + 1000, frame.data(), frame.size(), &why)) << why;
  ASSERT_TRUE(writer->AddImage(kT0 + 1000, frame.data(), frame.size(), &why)) << why;  // same stamp
  const uint8_t junk[] = {1, 2, 3, 4};
  EXPECT_FALSE(writer->AddImage(kT0 + 2000, junk, sizeof(junk), &why));
  EXPECT_NE(why.find("not a JPEG or PNG"), std::string::npos) << why;
  core::CameraInfoSample info;
  info.stamp_ns = kT0 + 1000;
  info.camera.width = 960;
  info.camera.height = 540;
  info.camera.distortion_model = "plumb_bob";
  info.camera.d = {0.01, 0, 0, 0, 0};
  EXPECT_TRUE(writer->Add(info));
  core::OdometrySample odom;
  odom.stamp_ns = kT0 + 3000;
  odom.covariance = Eigen::Matrix3d::Identity() * 0.01;
  EXPECT_TRUE(writer->Add(odom));
  writer->SetInvalid(SessionStream::kMagnetic, 3);

  const StreamSummary imu = writer->Summary(SessionStream::kImu);
  EXPECT_EQ(imu.recorded, 101u);
  EXPECT_EQ(imu.dropped, 1u);
  EXPECT_EQ(imu.out_of_order, 1u);
  EXPECT_EQ(imu.gaps, 1u);
  EXPECT_EQ(imu.max_gap_ns, 510'000'000);
  EXPECT_EQ(imu.first_ns, kT0);
  EXPECT_NEAR(imu.median_interval_s, 0.01, 0.0005);
  EXPECT_EQ(writer->Summary(SessionStream::kImage).recorded, 2u);
  EXPECT_EQ(writer->Summary(SessionStream::kImage).dropped, 1u);

  core::Json extra;
  extra["device_id"] = "robot1";
  ASSERT_TRUE(writer->Finish(extra, &error)) << error;
  core::ImuSample after = late;
  after.stamp_ns = kT0 + 2'000'000'000;
  EXPECT_FALSE(writer->Add(after));
  EXPECT_FALSE(writer->Finish(extra, &error));

  core::SensorTrace trace;
  ASSERT_TRUE(ReadTraceFile(dir / kSessionTraceFile, &trace, &error)) << error;
  EXPECT_EQ(trace.stats.malformed, 0u);
  EXPECT_EQ(trace.imu.size(), 101u);
  EXPECT_EQ(trace.imu.front().stamp_ns, kT0);  // the reader sorts
  ASSERT_EQ(trace.images.size(), 2u);
  EXPECT_EQ(trace.images[0].path, "images/" + std::to_string(kT0 + 1000) + ".jpg");
  EXPECT_EQ(trace.images[1].path, "images/" + std::to_string(kT0 + 1000) + "_1.jpg");
  for (const auto& im : trace.images) {
    const std::string bytes = testing::ReadFile(dir / im.path);
    EXPECT_EQ(bytes, std::string(frame.begin(), frame.end()));
  }
  ASSERT_EQ(trace.camera_info.size(), 1u);
  EXPECT_EQ(trace.camera_info[0].camera.d, info.camera.d);
  ASSERT_EQ(trace.odometry.size(), 1u);
  EXPECT_EQ(trace.odometry[0].covariance, odom.covariance);

  const core::Json summary = ReadJson(dir / kSessionSummaryFile);
  EXPECT_EQ(summary["device_id"], "robot1");
  EXPECT_EQ(summary["records"], 101 + 2 + 1 + 1);
  EXPECT_EQ(summary["dropped"], 2);
  EXPECT_EQ(summary["invalid"], 3);
  EXPECT_EQ(summary["streams"]["imu"]["gaps"], 1);
  EXPECT_EQ(summary["streams"]["imu"]["out_of_order"], 1);
  EXPECT_EQ(summary["streams"]["magnetic"]["invalid"], 3);
  EXPECT_FALSE(summary["streams"].contains("wifi"));
}

TEST(SessionWriterTest, AnExistingSessionIsRefusedAndKept) {
  testing::TempDir tmp;
  const fs::path dir = tmp.path() / "session";
  std::string error;
  {
    auto writer = SessionWriter::Create(dir, "a", {}, &error);
    ASSERT_TRUE(writer) << error;
    core::MagneticSample m;
    m.stamp_ns = kT0;
    EXPECT_TRUE(writer->Add(m));
  }  // destroyed without Finish (as a crash): no summary, the trace closed
  EXPECT_FALSE(fs::exists(dir / kSessionSummaryFile));
  const std::string before = testing::ReadFile(dir / kSessionTraceFile);
  EXPECT_NE(before.find("MAG "), std::string::npos) << before;
  EXPECT_EQ(SessionWriter::Create(dir, "b", {}, &error), nullptr);
  EXPECT_NE(error.find("already holds a recorded session"), std::string::npos) << error;
  EXPECT_EQ(testing::ReadFile(dir / kSessionTraceFile), before);
  std::ofstream(tmp.path() / "file") << "x";
  EXPECT_EQ(SessionWriter::Create(tmp.path() / "file", "c", {}, &error), nullptr);
  EXPECT_NE(error.find("cannot create"), std::string::npos) << error;
}

// With a small buffer the records reach the file without a Flush call: memory stays bounded
// however long nobody flushes; concurrent writers lose nothing.
TEST(SessionWriterTest, AFullBufferFlushesEarlyAndConcurrentAddsAreAllRecorded) {
  testing::TempDir tmp;
  const fs::path dir = tmp.path() / "session";
  SessionWriterOptions options;
  options.max_buffer_bytes = 4096;
  std::string error;
  auto writer = SessionWriter::Create(dir, "", options, &error);
  ASSERT_TRUE(writer) << error;
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&, t] {
      for (int i = 0; i < 500; ++i) {
        core::MagneticSample m;
        m.stamp_ns = kT0 + (t * 500 + i) * 1'000'000;
        m.field_ut = {20.0, -5.0, 40.0 + i};
        writer->Add(m);
      }
    });
  }
  for (auto& th : threads) th.join();
  // Without any Flush: all but the last buffer's worth is in the file already.
  core::SensorTrace partial;
  ASSERT_TRUE(ReadTraceFile(dir / kSessionTraceFile, &partial, &error)) << error;
  EXPECT_GT(partial.magnetic.size(), 1500u);
  EXPECT_LT(partial.magnetic.size(), 2000u);
  ASSERT_TRUE(writer->Flush(&error)) << error;
  core::SensorTrace all;
  ASSERT_TRUE(ReadTraceFile(dir / kSessionTraceFile, &all, &error)) << error;
  EXPECT_EQ(all.magnetic.size(), 2000u);
  EXPECT_EQ(all.stats.malformed, 0u);
  EXPECT_EQ(writer->Summary(SessionStream::kMagnetic).recorded, 2000u);
}

}  // namespace
}  // namespace emloc::sensing
