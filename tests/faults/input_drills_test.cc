// Input fault drills over real DDS (Cyclone): the shipped `pdr` and `localizer` components of one
// phone in a child emloc_launch, on private topics, as launch_configs/wearable.yaml runs them (the
// radio graph of data/sample/ilc/site1_F3_map, PDR calibrated on three of its walks). This process
// plays the phone: it publishes the IMU, magnetometer and WiFi scans of the real ILC walk
// 5ddba028 (bundled sample, 35 s; the walk wearable.yaml localises), for the camera drill also
// images and camera_info at 2 Hz (a real corridor JPEG as payload; no matcher answers), with one
// fault injected, and reads the localizer's status and pose and the pdr's steps:
//   - a 10 s IMU gap: the pdr publishes no steps, the status names the silent motion stream before
//     the gap ends; afterwards steps, poses and a clean status come back;
//   - camera off, WiFi off: the status names the stream, poses keep coming;
//   - out-of-order stamps: stale WiFi scans are counted in the localizer's status, stale IMU
//     samples in the pdr's shutdown line; both are dropped and the streams go on;
//   - the device clock jumps back 60 s on every stream: the status says re-based, the pdr keeps
//     making steps and the poses keep coming on the new clock with advancing stamps.
// Every drill ends with SIGINT: emloc_launch must still run and exit 0.
// The walk is played 4x faster than real time: both components run on the samples' stamps (only
// the match timeout reads the wall clock), so the faults are the same in sensor time.

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <mutex>
#include <optional>
#include <regex>
#include <sstream>
#include <thread>

#include <gtest/gtest.h>

#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/stamp.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/sensing/ilc_reader.h"
#include "emloc/sensing/sensor_messages.h"
#include "emloc.h"
#include "geometry_msgs.h"
#include "sensor_msgs.h"
#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

constexpr int64_t kS = 1'000'000'000;
constexpr const char* kDevice = "phone";
constexpr double kSpeed = 4.0;

fs::path Sample() { return testing::SourceDir() / "data/sample/ilc"; }


enum class Kind { kImu, kMagnetic, kWifi, kImage };

// One record of the walk, by its stamp in the walk (the image stream is made up at 2 Hz).
struct Record {
  Kind kind;
  int64_t stamp_ns;
  size_t index;  // into the trace's vector of that kind (images: the n-th)
};

struct StatusSample {
  int64_t stamp_ns;
  uint8_t status;
  std::string message;
  int64_t played_ns;  // walk time of the newest record published when it arrived
};

class InputDrillTest : public ::testing::Test {
 protected:
  // How one record is published: the stamps it goes out with (none: dropped; several: the same
  // record again under each stamp, in that order).
  using Stamps = std::function<std::vector<int64_t>(const Record&)>;

  void SetUp() override {
    std::string error;
    ASSERT_TRUE(sensing::ReadIlcPathFile(Sample() / "site1_F3/5ddba028c5b77e0006b179f6.txt.gz", &walk_, &error))
        << error;
    t0_ = walk_.StartNs();
    played_ns_ = t0_;
    jpeg_ = testing::ReadFile(testing::SourceDir() / "data/sample/corridor_floor1/frame00001.jpg");
    ASSERT_FALSE(jpeg_.empty());
    prefix_ = "emloc_input_drill_" + std::to_string(::getpid()) + "_" +
              ::testing::UnitTest::GetInstance()->current_test_info()->name();
  }

  void TearDown() override {
    if (launch_ && launch_->Running()) launch_->Stop();
  }

  // Walk time (s since the walk's first record) as a stamp.
  int64_t At(double s) const { return t0_ + static_cast<int64_t>(s * 1e9); }
  double Since(int64_t stamp_ns) const { return static_cast<double>(stamp_ns - t0_) * 1e-9; }

  // The pdr and the localizer of kDevice in one emloc_launch; returns once both are matched with
  // this process's writers and readers.
  void Start(bool camera) {
    camera_ = camera;
    const fs::path map = Sample() / "site1_F3_map";
    const fs::path config = dir_.path() / "drill.yaml";
    std::ofstream(config) << "launch:\n  shutdown_timeout_s: 3\ncomponents:\n"
                          << "  pdr:\n    type: pdr\n    device_id: " << kDevice << "\n    parameters:\n"
                          << "      calibration_walks: [" << (map / "5ddba02ac5b77e0006b179f8.txt.gz").string() << ", "
                          << (map / "5dda74a19191710006b574de.txt.gz").string() << ", "
                          << (map / "5dda749d9191710006b574dc.txt.gz").string() << "]\n"
                          << "      topic_prefix: " << prefix_ << "\n"
                          << "  localizer:\n    type: localizer\n    device_id: " << kDevice << "\n    parameters:\n"
                          << "      floor: " << map.string() << "\n      num_particles: 1000\n"
                          << "      camera: " << (camera ? "true" : "false") << "\n"
                          << "      status_period_ms: 50\n      topic_prefix: " << prefix_ << "\n";
    const auto state = runtime::QosProfile::State(runtime::kStateDepth);
    const auto sensor = runtime::QosProfile::Sensor(runtime::kSensorDepth);
    imu_.emplace(participant_, runtime::RosTopicName(runtime::ImuTopic(prefix_, kDevice)), sensor);
    mag_.emplace(participant_, runtime::RosTopicName(runtime::MagneticTopic(prefix_, kDevice)), sensor);
    wifi_.emplace(participant_, runtime::RosTopicName(runtime::WifiTopic(prefix_)),
                  runtime::QosProfile::State(runtime::kWifiDepth));
    image_.emplace(participant_, runtime::RosTopicName(runtime::ImageTopic(prefix_, kDevice)),
                   runtime::QosProfile::State(runtime::kImageDepth));
    info_.emplace(participant_, runtime::RosTopicName(runtime::CameraInfoTopic(prefix_, kDevice)), state);
    status_reader_.emplace(participant_, runtime::RosTopicName(runtime::StatusTopic(prefix_)), state,
                           [this](const emloc_msg_dds__LocalizationStatus_& m, const dds_sample_info_t&) {
                             if (std::string(m.device_id) != kDevice) return;
                             std::lock_guard<std::mutex> lock(mutex_);
                             statuses_.push_back({runtime::FromRosTime(m.header.stamp), m.status, m.message,
                                                  played_ns_.load()});
                           });
    pose_reader_.emplace(participant_, runtime::RosTopicName(runtime::PoseTopic(prefix_, kDevice)), state,
                         [this](const geometry_msgs_msg_dds__PoseWithCovarianceStamped_& m, const dds_sample_info_t&) {
                           std::lock_guard<std::mutex> lock(mutex_);
                           poses_.push_back(runtime::FromRosTime(m.header.stamp));
                         });
    step_reader_.emplace(participant_, runtime::RosTopicName(runtime::StepTopic(prefix_)), state,
                         [this](const emloc_msg_dds__StepEvent_& m, const dds_sample_info_t&) {
                           if (std::string(m.device_id) != kDevice) return;
                           std::lock_guard<std::mutex> lock(mutex_);
                           steps_.push_back(runtime::FromRosTime(m.header.stamp));
                         });
    launch_.emplace(testing::BinDir() / "emloc_launch", config, dir_.path() / "launch.log");
    // The pdr and the localizer read the magnetometer; a status means the localizer is active.
    ASSERT_TRUE(imu_->WaitForReaders(1, 30s)) << launch_->Log();
    ASSERT_TRUE(mag_->WaitForReaders(2, 30s)) << launch_->Log();
    ASSERT_TRUE(wifi_->WaitForReaders(1, 30s)) << launch_->Log();
    if (camera) {
      ASSERT_TRUE(image_->WaitForReaders(1, 30s) && info_->WaitForReaders(1, 30s)) << launch_->Log();
    }
    ASSERT_TRUE(step_reader_->WaitForWriters(1, 30s)) << launch_->Log();
    const auto deadline = Clock::now() + 30s;
    while (Statuses().empty() && Clock::now() < deadline) std::this_thread::sleep_for(20ms);
    ASSERT_FALSE(Statuses().empty()) << launch_->Log();
    std::this_thread::sleep_for(300ms);  // asymmetric discovery: the readers may not see us yet
  }

  // Publishes the walk at kSpeed, each record under the stamps `stamps` gives it; then waits
  // for the statuses of its end.
  void Play(const Stamps& stamps) {
    std::vector<Record> records;
    for (size_t i = 0; i < walk_.imu.size(); ++i) records.push_back({Kind::kImu, walk_.imu[i].stamp_ns, i});
    for (size_t i = 0; i < walk_.magnetic.size(); ++i) {
      records.push_back({Kind::kMagnetic, walk_.magnetic[i].stamp_ns, i});
    }
    for (size_t i = 0; i < walk_.wifi.size(); ++i) records.push_back({Kind::kWifi, walk_.wifi[i].stamp_ns, i});
    for (size_t i = 0; camera_ && t0_ + kS + static_cast<int64_t>(i) * kS / 2 < walk_.EndNs(); ++i) {
      records.push_back({Kind::kImage, t0_ + kS + static_cast<int64_t>(i) * kS / 2, i});
    }
    std::stable_sort(records.begin(), records.end(),
                     [](const Record& a, const Record& b) { return a.stamp_ns < b.stamp_ns; });
    const std::string imu_frame = std::string(kDevice) + "/imu", camera_frame = std::string(kDevice) + "/camera";
    std::vector<emloc_msg_dds__WifiReading_> readings;
    std::vector<uint8_t> jpeg(jpeg_.begin(), jpeg_.end());
    const auto start = Clock::now();
    for (const Record& r : records) {
      std::this_thread::sleep_until(start + std::chrono::nanoseconds(
                                                static_cast<int64_t>(static_cast<double>(r.stamp_ns - t0_) / kSpeed)));
      for (const int64_t stamp : stamps(r)) {
        switch (r.kind) {
          case Kind::kImu: {
            sensor_msgs_msg_dds__Imu_ msg = sensing::ImuMessage(walk_.imu[r.index], imu_frame);
            msg.header.stamp = runtime::ToRosTime(stamp);
            imu_->Write(msg);
            break;
          }
          case Kind::kMagnetic: {
            sensor_msgs_msg_dds__MagneticField_ msg = sensing::MagneticMessage(walk_.magnetic[r.index], imu_frame);
            msg.header.stamp = runtime::ToRosTime(stamp);
            mag_->Write(msg);
            break;
          }
          case Kind::kWifi: {
            core::WifiScan scan = walk_.wifi[r.index];
            for (auto& o : scan.observations) o.last_seen_ns += stamp - scan.stamp_ns;
            scan.stamp_ns = stamp;
            bool truncated = false;
            wifi_->Write(sensing::WifiMessage(scan, kDevice, imu_frame, &readings, &truncated));
            break;
          }
          case Kind::kImage: {
            sensor_msgs_msg_dds__CameraInfo_ info{};
            info.header.stamp = runtime::ToRosTime(stamp);
            info.header.frame_id = const_cast<char*>(camera_frame.c_str());
            info.width = 960;
            info.height = 540;
            const double k[9] = {800, 0, 480, 0, 800, 270, 0, 0, 1};
            std::copy(k, k + 9, info.k);
            info.r[0] = info.r[4] = info.r[8] = 1.0;
            const double p[12] = {800, 0, 480, 0, 0, 800, 270, 0, 0, 0, 1, 0};
            std::copy(p, p + 12, info.p);
            info.distortion_model = const_cast<char*>("");
            info_->Write(info);
            sensor_msgs_msg_dds__CompressedImage_ image{};
            image.header = info.header;
            image.format = const_cast<char*>("jpeg");
            image.data._buffer = jpeg.data();
            image.data._length = image.data._maximum = static_cast<uint32_t>(jpeg.size());
            image_->Write(image);
            break;
          }
        }
      }
      played_ns_ = r.stamp_ns;
    }
    std::this_thread::sleep_for(1s);  // the last inputs reach the filter, a few statuses follow
    ASSERT_TRUE(launch_->Running()) << launch_->Log();
  }

  // SIGINT: the launch must still run and stop cleanly; returns its log.
  std::string StopCleanly() {
    EXPECT_TRUE(launch_->Running()) << launch_->Log();
    const std::optional<int> code = launch_->Stop();
    const std::string log = launch_->Log();
    EXPECT_EQ(code, std::optional<int>(0)) << log;
    EXPECT_NE(log.find("[pdr] published"), std::string::npos) << log;
    EXPECT_NE(log.find("[localizer] steps/odometry"), std::string::npos) << log;
    return log;
  }

  std::vector<StatusSample> Statuses() {
    std::lock_guard<std::mutex> lock(mutex_);
    return statuses_;
  }
  std::vector<int64_t> Poses() {
    std::lock_guard<std::mutex> lock(mutex_);
    return poses_;
  }
  std::vector<int64_t> Steps() {
    std::lock_guard<std::mutex> lock(mutex_);
    return steps_;
  }

  // The first status whose message contains `needle`.
  std::optional<StatusSample> First(const std::string& needle) {
    for (const auto& s : Statuses()) {
      if (s.message.find(needle) != std::string::npos) return s;
    }
    return std::nullopt;
  }
  std::string LastMessage() {
    const auto all = Statuses();
    return all.empty() ? "" : all.back().message;
  }

  // The statuses, one line each, with the walk time they arrived at (for failure messages).
  std::string Describe(const std::vector<StatusSample>& statuses) const {
    std::string text;
    for (const auto& s : statuses) {
      char line[48];
      std::snprintf(line, sizeof(line), "played %.2f s: ", Since(s.played_ns));
      text += line + s.message + "\n";
    }
    return text;
  }

  core::SensorTrace walk_;
  int64_t t0_ = 0;
  std::string jpeg_, prefix_;
  bool camera_ = false;
  testing::TempDir dir_;
  std::optional<testing::LaunchProcess> launch_;
  std::atomic<int64_t> played_ns_{0};
  std::mutex mutex_;
  std::vector<StatusSample> statuses_;
  std::vector<int64_t> poses_, steps_;
  runtime::Participant participant_{runtime::DomainFromEnvironment()};
  std::optional<runtime::Writer<sensor_msgs_msg_dds__Imu_>> imu_;
  std::optional<runtime::Writer<sensor_msgs_msg_dds__MagneticField_>> mag_;
  std::optional<runtime::Writer<emloc_msg_dds__WifiScan_>> wifi_;
  std::optional<runtime::Writer<sensor_msgs_msg_dds__CompressedImage_>> image_;
  std::optional<runtime::Writer<sensor_msgs_msg_dds__CameraInfo_>> info_;
  // Last members: destroyed first, so no callback runs on a half-destroyed fixture.
  std::optional<runtime::Reader<emloc_msg_dds__LocalizationStatus_>> status_reader_;
  std::optional<runtime::Reader<geometry_msgs_msg_dds__PoseWithCovarianceStamped_>> pose_reader_;
  std::optional<runtime::Reader<emloc_msg_dds__StepEvent_>> step_reader_;
};

TEST_F(InputDrillTest, ImuGapOfTenSeconds) {
  ASSERT_NO_FATAL_FAILURE(Start(false));
  const int64_t gap_start = At(12.0), gap_end = At(22.0);
  ASSERT_NO_FATAL_FAILURE(Play([&](const Record& r) {
    if (r.kind == Kind::kImu && r.stamp_ns >= gap_start && r.stamp_ns < gap_end) return std::vector<int64_t>{};
    return std::vector<int64_t>{r.stamp_ns};
  }));
  const auto statuses = Statuses();
  const std::string all = Describe(statuses);
  // The pdr's steps stop with the IMU, so the localizer's motion stream is silent; the status
  // names it once that lasts stream_silence_s (10 s since the last step, which may precede the
  // gap: the walker pauses before it), before the gap ends.
  const auto named = First("; no motion for ");
  ASSERT_TRUE(named) << all;
  const std::vector<int64_t> steps = Steps();
  ASSERT_FALSE(steps.empty()) << launch_->Log();
  const auto first_after = std::find_if(steps.begin(), steps.end(), [&](int64_t t) { return t >= gap_end; });
  ASSERT_NE(first_after, steps.end()) << "no step after the gap\n" << launch_->Log();
  ASSERT_NE(first_after, steps.begin()) << "no step before the gap\n" << launch_->Log();
  const int64_t last_before = *(first_after - 1);
  EXPECT_GE(named->played_ns, last_before + 10 * kS) << all;
  EXPECT_LT(named->played_ns, gap_end) << all;
  EXPECT_FALSE(std::any_of(steps.begin(), steps.end(), [&](int64_t t) { return t > gap_start && t < gap_end; }));
  // Recovered: the pdr steps on, poses follow the walk to its end, the status is clean again.
  EXPECT_GE(std::count_if(steps.begin(), steps.end(), [&](int64_t t) { return t >= gap_end; }), 10) << all;
  const std::vector<int64_t> poses = Poses();
  ASSERT_FALSE(poses.empty());
  EXPECT_GT(*std::max_element(poses.begin(), poses.end()), At(30.0));
  EXPECT_EQ(LastMessage().find("; no "), std::string::npos) << all;
  StopCleanly();
  std::printf("IMU gap 12-22 s of the walk: last step before it at %.2f s, named at %.2f s (\"%s\"), first step after "
              "it at %.2f s; %zu steps, %zu poses\n",
              Since(last_before), Since(named->played_ns), named->message.c_str(), Since(*first_after), steps.size(),
              poses.size());
}

// The pose timeline of `poses` from `from_ns` on: the number, the span and whether they advance.
struct PoseRun {
  size_t count = 0;
  double span_s = 0.0;
  bool advancing = true;
};
PoseRun PosesFrom(const std::vector<int64_t>& poses, int64_t from_ns) {
  PoseRun run;
  int64_t first = 0, prev = 0;
  for (const int64_t t : poses) {
    if (t < from_ns) continue;
    if (run.count == 0) first = t;
    if (run.count > 0 && t < prev) run.advancing = false;
    prev = t;
    ++run.count;
  }
  if (run.count > 0) run.span_s = static_cast<double>(prev - first) * 1e-9;
  return run;
}

TEST_F(InputDrillTest, CameraOff) {
  ASSERT_NO_FATAL_FAILURE(Start(true));
  const int64_t off = At(12.0);
  ASSERT_NO_FATAL_FAILURE(Play([&](const Record& r) {
    if (r.kind == Kind::kImage && r.stamp_ns >= off) return std::vector<int64_t>{};
    return std::vector<int64_t>{r.stamp_ns};
  }));
  const std::string all = Describe(Statuses());
  // The last image is stamped 11.5 s: named once the other streams are 10 s past it.
  const auto named = First("; no images for ");
  ASSERT_TRUE(named) << all;
  EXPECT_GE(named->played_ns, At(21.5)) << all;
  const std::string last = LastMessage();
  EXPECT_NE(last.find("; no images for "), std::string::npos) << all;
  EXPECT_EQ(last.find("; no wifi"), std::string::npos) << all;
  EXPECT_EQ(last.find("; no motion"), std::string::npos) << all;
  // The localizer goes on without the camera.
  const PoseRun after = PosesFrom(Poses(), off);
  EXPECT_GE(after.span_s, 15.0) << all;
  EXPECT_TRUE(after.advancing);
  const std::string log = StopCleanly();
  EXPECT_NE(log.find("camera on"), std::string::npos) << log;
  std::printf("camera off at 12 s of the walk: named at %.2f s (\"%s\"); %zu poses after, over %.1f s\n",
              Since(named->played_ns), named->message.c_str(), after.count, after.span_s);
}

TEST_F(InputDrillTest, WifiOff) {
  ASSERT_NO_FATAL_FAILURE(Start(false));
  const int64_t off = At(14.0);  // the last scan published is stamped 12.4 s
  ASSERT_NO_FATAL_FAILURE(Play([&](const Record& r) {
    if (r.kind == Kind::kWifi && r.stamp_ns >= off) return std::vector<int64_t>{};
    return std::vector<int64_t>{r.stamp_ns};
  }));
  const std::string all = Describe(Statuses());
  const auto named = First("; no wifi for ");
  ASSERT_TRUE(named) << all;
  EXPECT_GE(named->played_ns, At(22.3)) << all;
  const std::string last = LastMessage();
  EXPECT_NE(last.find("; no wifi for "), std::string::npos) << all;
  EXPECT_EQ(last.find("; no motion"), std::string::npos) << all;
  EXPECT_EQ(last.find("; no magnetometer"), std::string::npos) << all;
  // The steps keep moving the filter: poses go on to the end of the walk.
  const PoseRun after = PosesFrom(Poses(), off);
  EXPECT_GE(after.span_s, 15.0) << all;
  EXPECT_TRUE(after.advancing);
  StopCleanly();
  std::printf("WiFi off at 14 s of the walk: named at %.2f s (\"%s\"); %zu poses after, over %.1f s\n",
              Since(named->played_ns), named->message.c_str(), after.count, after.span_s);
}

TEST_F(InputDrillTest, OutOfOrderStampsAreCountedAndDropped) {
  ASSERT_NO_FATAL_FAILURE(Start(false));
  // WiFi scans 5-7 (10-15 s of the walk) each again 3 s older right after (older than the
  // previous scan, within the localizer's 10 s clock-jump window); five IMU samples around 20 s
  // each again 1 s older.
  const int64_t imu_from = At(20.0);
  int stale_imu = 0;
  ASSERT_NO_FATAL_FAILURE(Play([&](const Record& r) {
    std::vector<int64_t> stamps{r.stamp_ns};
    if (r.kind == Kind::kWifi && r.index >= 5 && r.index <= 7) stamps.push_back(r.stamp_ns - 3 * kS);
    if (r.kind == Kind::kImu && r.stamp_ns >= imu_from && r.index % 10 == 0 && stale_imu < 5) {
      stamps.push_back(r.stamp_ns - kS);
      ++stale_imu;
    }
    return stamps;
  }));
  const std::string all = Describe(Statuses());
  // The localizer's status counts the three stale scans, and only them.
  const auto named = First(" out-of-order inputs dropped");
  ASSERT_TRUE(named) << all;
  const std::string last = LastMessage();
  EXPECT_NE(last.find("; 3 out-of-order inputs dropped"), std::string::npos) << all;
  EXPECT_EQ(last.find("; no "), std::string::npos) << all;
  // The streams go on: steps after the stale IMU samples, poses to the end of the walk.
  const std::vector<int64_t> steps = Steps();
  EXPECT_GE(std::count_if(steps.begin(), steps.end(), [&](int64_t t) { return t > imu_from + kS; }), 10);
  EXPECT_GT(PosesFrom(Poses(), At(30.0)).count, 0u) << all;
  const std::string log = StopCleanly();
  // The pdr counts the five stale IMU samples (its shutdown line).
  EXPECT_NE(log.find(", 5 samples out of order,"), std::string::npos) << log;
  EXPECT_NE(log.find("(out of order)"), std::string::npos) << log;  // the localizer's refusal, logged
  // Every scan of the walk was used once.
  std::smatch m;
  ASSERT_TRUE(std::regex_search(log, m, std::regex("scans (\\d+),"))) << log;
  EXPECT_EQ(std::stoul(m[1]), walk_.wifi.size()) << log;
  std::printf("out-of-order: \"%s\" in the localizer's status; pdr: %s\n", last.c_str(),
              log.find(", 5 samples out of order,") != std::string::npos ? "5 IMU samples out of order" : "?");
}

TEST_F(InputDrillTest, BackwardsClockJumpIsRebased) {
  ASSERT_NO_FATAL_FAILURE(Start(false));
  // From 18 s of the walk on, every stream of the device is stamped 60 s earlier.
  const int64_t jump_at = At(18.0), jump = 60 * kS;
  ASSERT_NO_FATAL_FAILURE(Play([&](const Record& r) {
    return std::vector<int64_t>{r.stamp_ns >= jump_at ? r.stamp_ns - jump : r.stamp_ns};
  }));
  const std::string all = Describe(Statuses());
  const auto named = First("; device clock jumped back ");
  ASSERT_TRUE(named) << all;
  EXPECT_GE(named->played_ns, jump_at) << all;
  std::smatch m;
  ASSERT_TRUE(std::regex_search(named->message, m, std::regex("jumped back ([0-9.]+) s, re-based \\(1x\\)")))
      << all;
  EXPECT_NEAR(std::stod(m[1]), 60.0, 1.0) << named->message;
  // Later samples are used: the pdr steps on the new clock (which ends 24.8 s before the walk's
  // first stamp), the poses carry it and advance.
  const std::vector<int64_t> steps = Steps();
  const int64_t new_clock = jump_at - jump;
  EXPECT_GE(std::count_if(steps.begin(), steps.end(), [&](int64_t t) { return t >= new_clock && t < t0_; }), 10)
      << launch_->Log();
  const std::vector<int64_t> poses = Poses();
  std::vector<int64_t> rebased;
  std::copy_if(poses.begin(), poses.end(), std::back_inserter(rebased),
               [&](int64_t t) { return t >= new_clock && t < t0_; });
  const PoseRun after = PosesFrom(rebased, new_clock);
  EXPECT_GE(after.span_s, 10.0) << all;
  EXPECT_TRUE(after.advancing);
  const std::string last = LastMessage();
  EXPECT_EQ(last.find("; no "), std::string::npos) << all;
  EXPECT_NE(last.find("re-based (1x)"), std::string::npos) << all;
  EXPECT_LT(Statuses().back().stamp_ns, t0_) << all;  // the status carries the new clock too
  const std::string log = StopCleanly();
  // The pdr restarted on the new clock (once per stream at most: the IMU's and the
  // magnetometer's readers may see the jump one after the other).
  ASSERT_TRUE(std::regex_search(log, m, std::regex("(imu|magnetic) clock jumped back ([0-9.]+) s: PDR restarted"))) << log;
  EXPECT_NEAR(std::stod(m[2]), 60.0, 1.0) << log;
  ASSERT_TRUE(std::regex_search(log, m, std::regex("(\\d+) clock jumps back\\)"))) << log;
  EXPECT_GE(std::stoi(m[1]), 1) << log;
  EXPECT_LE(std::stoi(m[1]), 2) << log;
  std::printf("clock jump back 60 s at 18 s of the walk: \"%s\"; %zu poses on the new clock over %.1f s\n",
              named->message.c_str(), after.count, after.span_s);
}

}  // namespace
}  // namespace emloc
