// Real Cyclone DDS participants in one process (no mocks). Every test uses its
// own topic names (pid + counter), so concurrently running ctest processes on
// the same domain never see each other's samples.

#include "emloc/runtime/dds.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "tests/testing/inbox.h"

namespace emloc::runtime {
namespace {

using namespace std::chrono_literals;
using PoseStamped = geometry_msgs_msg_dds__PoseWithCovarianceStamped_;

constexpr auto kTimeout = 5s;

std::string UniqueTopic(const std::string& name) {
  static std::atomic<int> counter{0};
  return RosTopicName("/emloc_test/" + name + "_" + std::to_string(::getpid()) + "_" +
                      std::to_string(counter++));
}

// Copies of received samples (callbacks get loans), filled on the listener
// thread, read by the test thread.
// Waits with the test's default timeout.
template <typename Item>
class Inbox : public emloc::testing::Inbox<Item> {
 public:
  bool WaitFor(size_t n, std::chrono::milliseconds timeout = kTimeout) {
    return emloc::testing::Inbox<Item>::WaitFor(n, timeout);
  }
};


template <typename Stats>
bool WaitUntil(const Stats& condition, std::chrono::milliseconds timeout = kTimeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (!condition()) {
    if (std::chrono::steady_clock::now() > deadline) return false;
    std::this_thread::sleep_for(2ms);
  }
  return true;
}

PoseStamped MakePose(double x, double yaw) {
  PoseStamped pose{};
  pose.header.stamp.sec = 1700000000;
  pose.header.stamp.nanosec = 123456789;
  pose.header.frame_id = const_cast<char*>("map");
  pose.pose.pose.position.x = x;
  pose.pose.pose.position.y = -2.5;
  pose.pose.pose.position.z = 0.75;
  pose.pose.pose.orientation.z = std::sin(yaw / 2.0);
  pose.pose.pose.orientation.w = std::cos(yaw / 2.0);
  for (int i = 0; i < 36; ++i) pose.pose.covariance[i] = 0.0;
  for (int i = 0; i < 6; ++i) pose.pose.covariance[i * 6 + i] = 0.01 * (i + 1);
  pose.pose.covariance[1] = pose.pose.covariance[6] = 0.004;
  return pose;
}

struct PoseCopy {
  PoseStamped pose;
  std::string frame_id;
};

PoseCopy Copy(const PoseStamped& sample) {
  PoseCopy copy{sample, sample.header.frame_id == nullptr ? "" : sample.header.frame_id};
  copy.pose.header.frame_id = nullptr;
  return copy;
}

TEST(RosTopicNameTest, MapsRosNamesToDdsNames) {
  EXPECT_EQ(RosTopicName("/emloc/phone1/pose"), "rt/emloc/phone1/pose");
  EXPECT_EQ(RosTopicName("emloc/phone1/pose"), "rt/emloc/phone1/pose");
  EXPECT_EQ(RosTopicName("//map_info"), "rt/map_info");
  EXPECT_THROW(RosTopicName("/"), std::invalid_argument);
  EXPECT_THROW(RosTopicName(""), std::invalid_argument);
}

TEST(QosProfileTest, FactoriesSetThePolicies) {
  struct Expected {
    QosProfile profile;
    dds_reliability_kind_t reliability;
    dds_durability_kind_t durability;
    int32_t depth;
  };
  const Expected cases[] = {
      {QosProfile::Sensor(), DDS_RELIABILITY_BEST_EFFORT, DDS_DURABILITY_VOLATILE, 5},
      {QosProfile::State(), DDS_RELIABILITY_RELIABLE, DDS_DURABILITY_VOLATILE, 10},
      {QosProfile::Map(), DDS_RELIABILITY_RELIABLE, DDS_DURABILITY_TRANSIENT_LOCAL, 1},
      {QosProfile::State(3), DDS_RELIABILITY_RELIABLE, DDS_DURABILITY_VOLATILE, 3},
  };
  for (const Expected& c : cases) {
    const QosPtr qos = c.profile.CreateOwned();
    dds_reliability_kind_t reliability;
    dds_duration_t blocking;
    ASSERT_TRUE(dds_qget_reliability(qos.get(), &reliability, &blocking));
    EXPECT_EQ(reliability, c.reliability) << c.profile.ToString();
    dds_durability_kind_t durability;
    ASSERT_TRUE(dds_qget_durability(qos.get(), &durability));
    EXPECT_EQ(durability, c.durability) << c.profile.ToString();
    dds_history_kind_t history;
    int32_t depth = 0;
    ASSERT_TRUE(dds_qget_history(qos.get(), &history, &depth));
    EXPECT_EQ(history, DDS_HISTORY_KEEP_LAST);
    EXPECT_EQ(depth, c.depth) << c.profile.ToString();
  }
  // The map profile carries an explicit durability service history.
  const QosPtr map_qos = QosProfile::Map(4).CreateOwned();
  dds_duration_t cleanup;
  dds_history_kind_t kind;
  int32_t depth = 0, max_samples = 0, max_instances = 0, max_per_instance = 0;
  ASSERT_TRUE(dds_qget_durability_service(map_qos.get(), &cleanup, &kind, &depth, &max_samples,
                                          &max_instances, &max_per_instance));
  EXPECT_EQ(kind, DDS_HISTORY_KEEP_LAST);
  EXPECT_EQ(depth, 4);
  EXPECT_EQ(max_instances, DDS_LENGTH_UNLIMITED);
}

TEST(QosProfileTest, FromName) {
  std::string error;
  auto sensor = QosProfile::FromName("sensor", 7, &error);
  ASSERT_TRUE(sensor.has_value());
  EXPECT_FALSE(sensor->reliable);
  EXPECT_EQ(sensor->depth, 7);
  auto map = QosProfile::FromName("map", 0, &error);
  ASSERT_TRUE(map.has_value());
  EXPECT_TRUE(map->transient_local);
  EXPECT_EQ(map->depth, 1);
  EXPECT_EQ(QosProfile::FromName("state")->depth, 10);
  EXPECT_FALSE(QosProfile::FromName("reliable", 5, &error).has_value());
  EXPECT_EQ(error, "unknown QoS profile 'reliable' (expected sensor, state or map)");
  QosProfile broken = QosProfile::State();
  broken.depth = 0;
  EXPECT_FALSE(broken.Check(&error));
  EXPECT_EQ(error, "depth 0 must be > 0");
}

TEST(DdsTest, PoseFieldsArriveUnchanged) {
  Participant participant(DomainFromEnvironment());
  const std::string topic = UniqueTopic("pose");
  Inbox<PoseCopy> inbox;
  Reader<PoseStamped> reader(participant, topic, QosProfile::State(),
                             [&](const PoseStamped& s, const dds_sample_info_t&) { inbox.Push(Copy(s)); });
  Writer<PoseStamped> writer(participant, topic, QosProfile::State());
  ASSERT_TRUE(writer.WaitForReaders(1, kTimeout));
  EXPECT_EQ(writer.MatchedReaders(), 1u);
  EXPECT_TRUE(reader.WaitForWriters(1, kTimeout));
  const PoseStamped sent = MakePose(1.25, 0.8);
  ASSERT_TRUE(writer.Write(sent));
  ASSERT_TRUE(inbox.WaitFor(1));
  const PoseCopy got = inbox.items().at(0);
  EXPECT_EQ(got.frame_id, "map");
  EXPECT_EQ(got.pose.header.stamp.sec, sent.header.stamp.sec);
  EXPECT_EQ(got.pose.header.stamp.nanosec, sent.header.stamp.nanosec);
  EXPECT_EQ(got.pose.pose.pose.position.x, 1.25);
  EXPECT_EQ(got.pose.pose.pose.position.y, -2.5);
  EXPECT_EQ(got.pose.pose.pose.position.z, 0.75);
  EXPECT_EQ(got.pose.pose.pose.orientation.z, sent.pose.pose.orientation.z);
  EXPECT_EQ(got.pose.pose.pose.orientation.w, sent.pose.pose.orientation.w);
  for (int i = 0; i < 36; ++i) EXPECT_EQ(got.pose.pose.covariance[i], sent.pose.covariance[i]) << i;
  const ReaderStats stats = reader.stats();
  EXPECT_EQ(stats.received, 1u);
  EXPECT_EQ(stats.invalid, 0u);
  EXPECT_EQ(stats.callback_errors, 0u);
}

TEST(DdsTest, KeyedWifiScansOfTwoDevices) {
  Participant publisher_side(DomainFromEnvironment());
  Participant subscriber_side(DomainFromEnvironment());
  const std::string topic = UniqueTopic("wifi");
  struct ScanCopy {
    std::string device_id;
    std::vector<std::pair<uint64_t, float>> readings;
    dds_instance_handle_t instance;
  };
  Inbox<ScanCopy> inbox;
  Reader<emloc_msg_dds__WifiScan_> reader(
      subscriber_side, topic, QosProfile::State(),
      [&](const emloc_msg_dds__WifiScan_& scan, const dds_sample_info_t& info) {
        ScanCopy copy{scan.device_id, {}, info.instance_handle};
        for (uint32_t i = 0; i < scan.readings._length; ++i) {
          copy.readings.emplace_back(scan.readings._buffer[i].bssid, scan.readings._buffer[i].rssi_dbm);
        }
        inbox.Push(copy);
      });
  Writer<emloc_msg_dds__WifiScan_> writer(publisher_side, topic, QosProfile::State());
  ASSERT_TRUE(writer.WaitForReaders(1, kTimeout));

  emloc_msg_dds__WifiReading_ readings[2]{};
  readings[0].bssid = 0xA0B1C2D3E4F5ull;
  readings[0].rssi_dbm = -48.5f;
  readings[1].bssid = 0x001122334455ull;
  readings[1].rssi_dbm = -91.0f;
  emloc_msg_dds__WifiScan_ scan{};
  scan.readings._buffer = readings;
  std::strcpy(scan.device_id, "phone1");
  scan.readings._length = scan.readings._maximum = 2;
  ASSERT_TRUE(writer.WriteChecked(scan));
  std::strcpy(scan.device_id, "glasses");
  scan.readings._length = 1;
  ASSERT_TRUE(writer.WriteChecked(scan));

  ASSERT_TRUE(inbox.WaitFor(2));
  const auto items = inbox.items();
  ASSERT_EQ(items.size(), 2u);
  EXPECT_EQ(items[0].device_id, "phone1");
  ASSERT_EQ(items[0].readings.size(), 2u);
  EXPECT_EQ(items[0].readings[0].first, 0xA0B1C2D3E4F5ull);
  EXPECT_EQ(items[0].readings[0].second, -48.5f);
  EXPECT_EQ(items[0].readings[1].first, 0x001122334455ull);
  EXPECT_EQ(items[0].readings[1].second, -91.0f);
  EXPECT_EQ(items[1].device_id, "glasses");
  ASSERT_EQ(items[1].readings.size(), 1u);
  // device_id is the key: two devices are two instances.
  EXPECT_NE(items[0].instance, items[1].instance);
}

TEST(DdsTest, InvalidSamplesAreDroppedCountedAndDeliveryContinues) {
  Participant participant(DomainFromEnvironment());
  const std::string topic = UniqueTopic("invalid_pose");
  Inbox<double> inbox;
  Reader<PoseStamped> reader(participant, topic, QosProfile::State(),
                             [&](const PoseStamped& s, const dds_sample_info_t&) {
                               inbox.Push(s.pose.pose.position.x);
                             });
  Writer<PoseStamped> writer(participant, topic, QosProfile::State());
  ASSERT_TRUE(writer.WaitForReaders(1, kTimeout));

  ASSERT_TRUE(writer.Write(MakePose(1.0, 0.1)));
  PoseStamped nan_pose = MakePose(2.0, 0.1);
  nan_pose.pose.pose.position.y = std::numeric_limits<double>::quiet_NaN();
  ASSERT_TRUE(writer.Write(nan_pose));  // Write does not validate
  PoseStamped bad_quaternion = MakePose(3.0, 0.1);
  bad_quaternion.pose.pose.orientation.w *= 0.5;
  ASSERT_TRUE(writer.Write(bad_quaternion));
  // WriteChecked refuses it before it reaches the wire.
  EXPECT_FALSE(writer.WriteChecked(bad_quaternion));
  ASSERT_TRUE(writer.Write(MakePose(4.0, 0.1)));

  ASSERT_TRUE(inbox.WaitFor(2));
  ASSERT_TRUE(WaitUntil([&] { return reader.stats().received == 4; }));
  EXPECT_EQ(inbox.items(), (std::vector<double>{1.0, 4.0}));
  const ReaderStats stats = reader.stats();
  EXPECT_EQ(stats.received, 4u);
  EXPECT_EQ(stats.invalid, 2u);
  EXPECT_EQ(stats.delivered(), 2u);
  EXPECT_EQ(stats.callback_errors, 0u);
}

TEST(DdsTest, WrongSizeImageIsDropped) {
  Participant participant(DomainFromEnvironment());
  const std::string topic = UniqueTopic("image");
  Inbox<uint32_t> inbox;
  Reader<sensor_msgs_msg_dds__Image_> reader(
      participant, topic, QosProfile::Sensor(),
      [&](const sensor_msgs_msg_dds__Image_& image, const dds_sample_info_t&) {
        inbox.Push(image.data._length);
      });
  Writer<sensor_msgs_msg_dds__Image_> writer(participant, topic, QosProfile::Sensor());
  ASSERT_TRUE(writer.WaitForReaders(1, kTimeout));
  std::vector<uint8_t> bytes(8 * 6 * 3, 7);
  sensor_msgs_msg_dds__Image_ image{};
  image.width = 8;
  image.height = 6;
  image.encoding = const_cast<char*>("rgb8");
  image.step = 24;
  image.data._buffer = bytes.data();
  image.data._length = image.data._maximum = static_cast<uint32_t>(bytes.size()) - 1;
  ASSERT_TRUE(writer.Write(image));  // one byte short
  image.data._length = image.data._maximum = static_cast<uint32_t>(bytes.size());
  ASSERT_TRUE(writer.Write(image));
  ASSERT_TRUE(inbox.WaitFor(1));
  ASSERT_TRUE(WaitUntil([&] { return reader.stats().received == 2; }));
  EXPECT_EQ(inbox.items(), (std::vector<uint32_t>{144}));
  EXPECT_EQ(reader.stats().invalid, 1u);
}

TEST(DdsTest, CallbackExceptionIsCaughtAndCounted) {
  Participant participant(DomainFromEnvironment());
  const std::string topic = UniqueTopic("throwing");
  Inbox<double> inbox;
  Reader<PoseStamped> reader(participant, topic, QosProfile::State(),
                             [&](const PoseStamped& s, const dds_sample_info_t&) {
                               if (s.pose.pose.position.x < 0.0) throw std::runtime_error("negative x");
                               inbox.Push(s.pose.pose.position.x);
                             });
  Writer<PoseStamped> writer(participant, topic, QosProfile::State());
  ASSERT_TRUE(writer.WaitForReaders(1, kTimeout));
  ASSERT_TRUE(writer.Write(MakePose(-1.0, 0.0)));
  ASSERT_TRUE(writer.Write(MakePose(5.0, 0.0)));
  ASSERT_TRUE(inbox.WaitFor(1));
  ASSERT_TRUE(WaitUntil([&] { return reader.stats().received == 2; }));
  EXPECT_EQ(inbox.items(), (std::vector<double>{5.0}));
  EXPECT_EQ(reader.stats().callback_errors, 1u);
  EXPECT_EQ(reader.stats().invalid, 0u);
}

emloc_msg_dds__MapInfo_ MakeMapInfo(const char* map_id, uint64_t nodes) {
  emloc_msg_dds__MapInfo_ info{};
  std::strcpy(info.map_id, map_id);
  std::strcpy(info.units, "m");
  std::strcpy(info.scale_source, "pdr");
  info.format_version = 1;
  info.node_count = nodes;
  return info;
}

TEST(DdsTest, MapProfileLateJoinerGetsTheLastSamplePerInstance) {
  Participant server(DomainFromEnvironment());
  const std::string topic = UniqueTopic("map_info");
  Writer<emloc_msg_dds__MapInfo_> writer(server, topic, QosProfile::Map());
  ASSERT_TRUE(writer.WriteChecked(MakeMapInfo("ilc", 10)));
  ASSERT_TRUE(writer.WriteChecked(MakeMapInfo("ilc", 11)));  // replaces 10 (depth 1)
  ASSERT_TRUE(writer.WriteChecked(MakeMapInfo("corridor", 20)));

  // Joins after all writes, from another participant.
  Participant device(DomainFromEnvironment());
  Inbox<std::pair<std::string, uint64_t>> inbox;
  Reader<emloc_msg_dds__MapInfo_> reader(device, topic, QosProfile::Map(),
                                         [&](const emloc_msg_dds__MapInfo_& info, const dds_sample_info_t&) {
                                           inbox.Push({info.map_id, info.node_count});
                                         });
  ASSERT_TRUE(inbox.WaitFor(2));
  std::this_thread::sleep_for(100ms);  // nothing else may follow
  auto items = inbox.items();
  std::sort(items.begin(), items.end());
  ASSERT_EQ(items.size(), 2u);
  EXPECT_EQ(items[0], (std::pair<std::string, uint64_t>{"corridor", 20}));
  EXPECT_EQ(items[1], (std::pair<std::string, uint64_t>{"ilc", 11}));
}

emloc_msg_dds__MatcherPresence_ MakePresence(const char* id, uint32_t workers) {
  emloc_msg_dds__MatcherPresence_ p{};
  std::strcpy(p.matcher_id, id);
  std::strcpy(p.map_id, "corridor");
  p.workers = workers;
  return p;
}

// The ids of the alive instances, sorted; polled until there are `n` (or 5 s).
std::vector<std::string> AliveIds(StateReader<emloc_msg_dds__MatcherPresence_>& reader, size_t n) {
  std::vector<std::string> ids;
  const auto end = std::chrono::steady_clock::now() + 5s;
  do {
    ids.clear();
    reader.ReadAlive([&](const emloc_msg_dds__MatcherPresence_& p) { ids.push_back(p.matcher_id); });
    if (ids.size() == n) break;
    std::this_thread::sleep_for(10ms);
  } while (std::chrono::steady_clock::now() < end);
  std::sort(ids.begin(), ids.end());
  return ids;
}

TEST(DdsTest, StateReaderReadsTheAliveInstancesOnly) {
  Participant a(DomainFromEnvironment());
  Participant b(DomainFromEnvironment());
  const std::string topic = UniqueTopic("presence");
  auto writer_a = std::make_unique<Writer<emloc_msg_dds__MatcherPresence_>>(a, topic, QosProfile::Presence(500ms));
  Writer<emloc_msg_dds__MatcherPresence_> writer_b(b, topic, QosProfile::Presence(500ms));
  ASSERT_TRUE(writer_a->WriteChecked(MakePresence("a", 1)));
  ASSERT_TRUE(writer_b.WriteChecked(MakePresence("b", 2)));
  // A late joiner with no lease of its own (infinite) sees both (transient-local), and reading
  // does not consume: the same two on every call.
  Participant watcher(DomainFromEnvironment());
  StateReader<emloc_msg_dds__MatcherPresence_> reader(watcher, topic, QosProfile::Presence(0ms));
  EXPECT_EQ(AliveIds(reader, 2), (std::vector<std::string>{"a", "b"}));
  EXPECT_EQ(AliveIds(reader, 2), (std::vector<std::string>{"a", "b"}));
  // An invalid sample (workers 0, written unchecked) is skipped and counted; its instance has
  // no valid sample to report.
  ASSERT_TRUE(writer_b.Write(MakePresence("broken", 0)));
  std::this_thread::sleep_for(200ms);
  EXPECT_EQ(AliveIds(reader, 2), (std::vector<std::string>{"a", "b"}));
  EXPECT_GE(reader.stats().invalid, 1u);
  // a's writer goes away: its instance is no longer alive, b's still is.
  writer_a.reset();
  EXPECT_EQ(AliveIds(reader, 1), (std::vector<std::string>{"b"}));
}

TEST(QosProfileTest, PresenceProfileSetsAutomaticLiveliness) {
  const QosProfile presence = QosProfile::Presence(750ms);
  EXPECT_TRUE(presence.reliable);
  EXPECT_TRUE(presence.transient_local);
  EXPECT_EQ(presence.ToString(),
            "presence(reliable, transient-local, keep-last 1, durability-service keep-last 1, liveliness lease 750 ms)");
  const QosPtr qos = presence.CreateOwned();
  dds_liveliness_kind_t kind;
  dds_duration_t lease = 0;
  ASSERT_TRUE(dds_qget_liveliness(qos.get(), &kind, &lease));
  EXPECT_EQ(kind, DDS_LIVELINESS_AUTOMATIC);
  EXPECT_EQ(lease, DDS_MSECS(750));
  // Lease 0: the DDS default (infinite), as every other profile.
  const QosPtr plain = QosProfile::Presence(0ms).CreateOwned();
  EXPECT_FALSE(dds_qget_liveliness(plain.get(), &kind, &lease));
  QosProfile broken = presence;
  broken.liveliness_lease = -1ms;
  std::string error;
  EXPECT_FALSE(broken.Check(&error));
  EXPECT_EQ(error, "liveliness_lease must be >= 0 (0: infinite)");
}

TEST(DdsTest, SensorProfileLateJoinerGetsNothingOld) {
  Participant sensor(DomainFromEnvironment());
  const std::string topic = UniqueTopic("imu");
  Writer<sensor_msgs_msg_dds__Imu_> writer(sensor, topic, QosProfile::Sensor());
  sensor_msgs_msg_dds__Imu_ imu{};
  imu.orientation.w = 1.0;
  imu.linear_acceleration.z = 9.81;
  ASSERT_TRUE(writer.WriteChecked(imu));

  Participant consumer(DomainFromEnvironment());
  Inbox<double> inbox;
  Reader<sensor_msgs_msg_dds__Imu_> reader(consumer, topic, QosProfile::Sensor(),
                                           [&](const sensor_msgs_msg_dds__Imu_& s, const dds_sample_info_t&) {
                                             inbox.Push(s.linear_acceleration.z);
                                           });
  ASSERT_TRUE(reader.WaitForWriters(1, kTimeout));
  ASSERT_TRUE(writer.WaitForReaders(1, kTimeout));
  std::this_thread::sleep_for(200ms);
  EXPECT_EQ(reader.stats().received, 0u);
  // The path works: a sample written now arrives, so the zero above is meaningful.
  imu.linear_acceleration.z = 9.80;
  ASSERT_TRUE(writer.WriteChecked(imu));
  ASSERT_TRUE(inbox.WaitFor(1));
  EXPECT_EQ(inbox.items(), (std::vector<double>{9.80}));
}

TEST(DdsTest, MatchingAndTimeouts) {
  Participant participant(DomainFromEnvironment());
  const std::string topic = UniqueTopic("matching");
  Writer<PoseStamped> writer(participant, topic, QosProfile::State());
  EXPECT_EQ(writer.MatchedReaders(), 0u);
  EXPECT_FALSE(writer.WaitForReaders(1, 50ms));
  {
    Reader<PoseStamped> reader(participant, topic, QosProfile::State(),
                               [](const PoseStamped&, const dds_sample_info_t&) {});
    EXPECT_TRUE(writer.WaitForReaders(1, kTimeout));
    EXPECT_TRUE(reader.WaitForWriters(1, kTimeout));
    EXPECT_EQ(reader.MatchedWriters(), 1u);
  }
  EXPECT_TRUE(WaitUntil([&] { return writer.MatchedReaders() == 0; }));
  // A best-effort writer does not match a reliable reader.
  Reader<PoseStamped> reliable(participant, topic, QosProfile::State(),
                               [](const PoseStamped&, const dds_sample_info_t&) {});
  Writer<PoseStamped> best_effort(participant, topic, QosProfile::Sensor());
  EXPECT_TRUE(writer.WaitForReaders(1, kTimeout));
  EXPECT_FALSE(best_effort.WaitForReaders(1, 200ms));
}

TEST(DdsTest, TopicNameWithAnotherTypeThrows) {
  Participant participant(DomainFromEnvironment());
  const std::string topic = UniqueTopic("clash");
  Writer<PoseStamped> writer(participant, topic, QosProfile::State());
  try {
    Writer<emloc_msg_dds__WifiScan_> other(participant, topic, QosProfile::State());
    FAIL() << "expected DdsError";
  } catch (const DdsError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(topic), std::string::npos) << what;
    EXPECT_NE(what.find("emloc::msg::dds_::WifiScan_"), std::string::npos) << what;
  }
}

TEST(DdsTest, ConstructorErrorsNameCallTopicAndRetcode) {
  Participant participant(DomainFromEnvironment());
  QosProfile bad = QosProfile::State();
  bad.depth = -2;
  try {
    Writer<PoseStamped> writer(participant, "rt/x", bad);
    FAIL() << "expected DdsError";
  } catch (const DdsError& e) {
    EXPECT_STREQ(e.what(), "dds_create_writer (topic 'rt/x'): QoS state: depth -2 must be > 0");
  }
  // Not a valid topic name for DDS.
  try {
    Reader<PoseStamped> reader(participant, "bad name*", QosProfile::State(),
                               [](const PoseStamped&, const dds_sample_info_t&) {});
    FAIL() << "expected DdsError";
  } catch (const DdsError& e) {
    EXPECT_EQ(e.code(), DDS_RETCODE_BAD_PARAMETER) << e.what();
    EXPECT_EQ(std::string(e.what()), "dds_create_topic (topic 'bad name*'): " +
                                         RetcodeString(DDS_RETCODE_BAD_PARAMETER));
  }
  EXPECT_THROW(Participant(DDS_DOMAIN_DEFAULT, "<Tracing/>"), DdsError);
}

TEST(DdsTest, ExplicitDomainFromConfigXml) {
  // A domain of its own, created from XML (as DDS Security will be).
  const dds_domainid_t domain = 100 + static_cast<dds_domainid_t>(::getpid() % 100);
  const std::string xml =
      "<CycloneDDS><Domain><Tracing><Verbosity>warning</Verbosity></Tracing></Domain></CycloneDDS>";
  Participant first(domain, xml);
  EXPECT_EQ(first.domain_id(), domain);
  // The domain exists now: creating it again must fail loudly.
  try {
    Participant second(domain, xml);
    FAIL() << "expected DdsError";
  } catch (const DdsError& e) {
    EXPECT_EQ(std::string(e.what()).rfind("dds_create_domain(", 0), 0u) << e.what();
  }
  // A plain participant joins the existing domain and talks to the first.
  Participant joiner(domain);
  const std::string topic = UniqueTopic("explicit_domain");
  Inbox<double> inbox;
  Reader<PoseStamped> reader(joiner, topic, QosProfile::State(),
                             [&](const PoseStamped& s, const dds_sample_info_t&) {
                               inbox.Push(s.pose.pose.position.x);
                             });
  Writer<PoseStamped> writer(first, topic, QosProfile::State());
  ASSERT_TRUE(writer.WaitForReaders(1, kTimeout));
  ASSERT_TRUE(writer.Write(MakePose(9.0, 0.0)));
  ASSERT_TRUE(inbox.WaitFor(1));
  EXPECT_EQ(inbox.items(), (std::vector<double>{9.0}));
}

TEST(DdsTest, ReaderDestructionWhileSamplesArrive) {
  Participant participant(DomainFromEnvironment());
  const std::string topic = UniqueTopic("teardown");
  Writer<PoseStamped> writer(participant, topic, QosProfile::Sensor());
  std::atomic<bool> stop{false};
  std::atomic<uint64_t> written{0};
  std::thread publisher([&] {
    PoseStamped pose = MakePose(1.0, 0.0);
    while (!stop) {
      if (writer.Write(pose)) ++written;
    }
  });
  for (int round = 0; round < 20; ++round) {
    auto counted = std::make_shared<std::atomic<uint64_t>>(0);
    auto reader = std::make_unique<Reader<PoseStamped>>(
        participant, topic, QosProfile::Sensor(),
        [counted](const PoseStamped&, const dds_sample_info_t&) {
          ++*counted;
          std::this_thread::sleep_for(50us);  // widen the window for a racing delete
        });
    ASSERT_TRUE(WaitUntil([&] { return counted->load() > 0; })) << "round " << round;
    reader.reset();  // while the publisher keeps writing
    const uint64_t after = counted->load();
    std::this_thread::sleep_for(2ms);
    EXPECT_EQ(counted->load(), after) << "callback ran after the Reader was destroyed";
  }
  stop = true;
  publisher.join();
  EXPECT_GT(written.load(), 0u);
}

TEST(DdsTest, ListenerDispatchRunsInsideAnInProcessWrite) {
  // The documented Cyclone 0.10 behaviour components must design for.
  Participant participant(DomainFromEnvironment());
  const std::string topic = UniqueTopic("sync_delivery");
  Inbox<std::thread::id> inbox;
  Reader<PoseStamped> reader(participant, topic, QosProfile::State(),
                             [&](const PoseStamped&, const dds_sample_info_t&) {
                               inbox.Push(std::this_thread::get_id());
                             });
  Writer<PoseStamped> writer(participant, topic, QosProfile::State());
  ASSERT_TRUE(writer.WaitForReaders(1, kTimeout));
  ASSERT_TRUE(writer.Write(MakePose(1.0, 0.0)));
  ASSERT_TRUE(inbox.WaitFor(1));
  EXPECT_EQ(inbox.items().at(0), std::this_thread::get_id());
}

TEST(DdsTest, OwnThreadDispatchRunsOffTheWriterThread) {
  Participant participant(DomainFromEnvironment());
  const std::string topic = UniqueTopic("own_thread");
  Inbox<std::pair<std::thread::id, double>> inbox;
  // Depth 64 >= the 51 samples written: the reader history never overwrites
  // one the worker has not taken yet.
  Reader<PoseStamped> reader(
      participant, topic, QosProfile::State(64),
      [&](const PoseStamped& s, const dds_sample_info_t&) {
        inbox.Push({std::this_thread::get_id(), s.pose.pose.position.x});
      },
      ReaderOptions{Dispatch::kOwnThread});
  Writer<PoseStamped> writer(participant, topic, QosProfile::State());
  ASSERT_TRUE(writer.WaitForReaders(1, kTimeout));
  PoseStamped bad = MakePose(0.0, 0.0);
  bad.pose.pose.orientation.w = 3.0;
  ASSERT_TRUE(writer.Write(bad));
  for (int i = 1; i <= 50; ++i) ASSERT_TRUE(writer.Write(MakePose(i, 0.0)));
  ASSERT_TRUE(inbox.WaitFor(50));
  const auto items = inbox.items();
  ASSERT_EQ(items.size(), 50u);
  for (int i = 0; i < 50; ++i) {
    EXPECT_NE(items[i].first, std::this_thread::get_id());
    EXPECT_EQ(items[i].second, i + 1.0);  // in order, none lost
  }
  // Validation applies on this path too.
  EXPECT_EQ(reader.stats().invalid, 1u);
  EXPECT_EQ(reader.stats().received, 51u);
}

TEST(DdsTest, OwnThreadDispatchBreaksASynchronousCycle) {
  // x -> (reader_x writes y) -> (reader_y writes x) -> reader_x ...: with both
  // readers on the listener this deadlocks in Cyclone 0.10 (reader_x's
  // listener re-entered on the same thread); one kOwnThread reader breaks it.
  Participant participant(DomainFromEnvironment());
  const std::string topic_x = UniqueTopic("cycle_x");
  const std::string topic_y = UniqueTopic("cycle_y");
  Writer<PoseStamped> writer_x(participant, topic_x, QosProfile::State());
  Writer<PoseStamped> writer_y(participant, topic_y, QosProfile::State());
  std::atomic<int> hops{0};
  Inbox<int> done;
  Reader<PoseStamped> reader_y(participant, topic_y, QosProfile::State(),
                               [&](const PoseStamped& s, const dds_sample_info_t&) {
                                 if (++hops < 20) writer_x.Write(s); else done.Push(hops);
                               });
  Reader<PoseStamped> reader_x(
      participant, topic_x, QosProfile::State(),
      [&](const PoseStamped& s, const dds_sample_info_t&) {
        if (++hops < 20) writer_y.Write(s); else done.Push(hops);
      },
      ReaderOptions{Dispatch::kOwnThread});
  ASSERT_TRUE(writer_x.WaitForReaders(1, kTimeout));
  ASSERT_TRUE(writer_y.WaitForReaders(1, kTimeout));
  ASSERT_TRUE(writer_x.Write(MakePose(1.0, 0.0)));
  ASSERT_TRUE(done.WaitFor(1)) << "cycle stalled after " << hops << " hops";
  EXPECT_EQ(hops.load(), 20);
}

TEST(DdsTest, OwnThreadReaderDestructionWhileSamplesArrive) {
  Participant participant(DomainFromEnvironment());
  const std::string topic = UniqueTopic("own_thread_teardown");
  Writer<PoseStamped> writer(participant, topic, QosProfile::Sensor());
  std::atomic<bool> stop{false};
  std::thread publisher([&] {
    const PoseStamped pose = MakePose(1.0, 0.0);
    while (!stop) writer.Write(pose);
  });
  for (int round = 0; round < 10; ++round) {
    auto counted = std::make_shared<std::atomic<uint64_t>>(0);
    auto reader = std::make_unique<Reader<PoseStamped>>(
        participant, topic, QosProfile::Sensor(),
        [counted](const PoseStamped&, const dds_sample_info_t&) { ++*counted; },
        ReaderOptions{Dispatch::kOwnThread});
    ASSERT_TRUE(WaitUntil([&] { return counted->load() > 0; })) << "round " << round;
    reader.reset();
    const uint64_t after = counted->load();
    std::this_thread::sleep_for(2ms);
    EXPECT_EQ(counted->load(), after);
  }
  stop = true;
  publisher.join();
}

TEST(LogTest, RateLimitedLogSuppressesPerKeyAndCounts) {
  const LogLevel saved_level = MinLogLevel();
  SetMinLogLevel(LogLevel::kError);  // keep the test output quiet, still counted
  RateLimitedLog log(std::chrono::hours(1));
  EXPECT_FALSE(log.Log(LogLevel::kWarn, "a", "test", "filtered by level, but starts the interval"));
  EXPECT_FALSE(log.Log(LogLevel::kError, "a", "test", "suppressed"));
  EXPECT_FALSE(log.Log(LogLevel::kError, "a", "test", "suppressed"));
  EXPECT_EQ(log.Suppressed("a"), 2u);
  // Another key has its own interval.
  EXPECT_TRUE(log.Log(LogLevel::kError, "b", "test", "first line of key b"));
  EXPECT_EQ(log.Suppressed("b"), 0u);
  RateLimitedLog fast(std::chrono::milliseconds(0));
  EXPECT_TRUE(fast.Log(LogLevel::kError, "k", "test", "one"));
  EXPECT_TRUE(fast.Log(LogLevel::kError, "k", "test", "two"));
  SetMinLogLevel(saved_level);
  LogLevel level;
  EXPECT_TRUE(ParseLogLevel("WARN", &level));
  EXPECT_EQ(level, LogLevel::kWarn);
  EXPECT_TRUE(ParseLogLevel("debug", &level));
  EXPECT_EQ(level, LogLevel::kDebug);
  EXPECT_FALSE(ParseLogLevel("verbose", &level));
}

TEST(DomainFromEnvironmentTest, ParsesAndRejects) {
  const char* saved = std::getenv("EMLOC_DDS_DOMAIN");
  const std::string saved_value = saved ? saved : "";
  unsetenv("EMLOC_DDS_DOMAIN");
  EXPECT_EQ(DomainFromEnvironment(), DDS_DOMAIN_DEFAULT);
  setenv("EMLOC_DDS_DOMAIN", "17", 1);
  EXPECT_EQ(DomainFromEnvironment(), 17u);
  setenv("EMLOC_DDS_DOMAIN", "233", 1);
  EXPECT_THROW(DomainFromEnvironment(), std::invalid_argument);
  setenv("EMLOC_DDS_DOMAIN", "4x", 1);
  EXPECT_THROW(DomainFromEnvironment(), std::invalid_argument);
  if (saved) {
    setenv("EMLOC_DDS_DOMAIN", saved_value.c_str(), 1);
  } else {
    unsetenv("EMLOC_DDS_DOMAIN");
  }
}

}  // namespace
}  // namespace emloc::runtime
