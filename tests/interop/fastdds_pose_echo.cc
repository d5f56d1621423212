// emloc_fastdds_pose_echo: a subscriber built on a different DDS implementation (eProsima
// Fast DDS 2.9, Debian's libfastrtps) that receives EM-LOC's pose output and prints each sample
// decoded, one line per sample. It proves that other systems can subscribe to EM-LOC over DDS
// without Cyclone DDS or EM-LOC code: the type support below is written from the ROS 2 message
// definition (geometry_msgs/msg/PoseWithCovarianceStamped, XCDR1 as ROS 2 sends it), not
// generated from the project's IDL.
//
//   emloc_fastdds_pose_echo --topic rt/emloc/phone1/pose [--count N] [--timeout-s S] [--domain D]
//
// Discovery is unicast on loopback (127.0.0.1, participant ports of the first 32 indices), the
// counterpart of launch_configs/cyclonedds_loopback.xml. Exit 0 after N samples, 1 on timeout.
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <iostream>
#include <memory>
#include <string>
#include <thread>

#include <CLI/CLI.hpp>

#include <fastcdr/Cdr.h>
#include <fastcdr/FastBuffer.h>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/DataReaderListener.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/TopicDataType.hpp>
#include <fastdds/dds/topic/TypeSupport.hpp>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <fastrtps/utils/IPLocator.h>

#include "tools/common/cli.h"

namespace {

namespace fdds = eprosima::fastdds::dds;

// geometry_msgs/msg/PoseWithCovarianceStamped, field by field.
struct Pose {
  int32_t sec = 0;
  uint32_t nanosec = 0;
  std::string frame_id;
  double position[3] = {0, 0, 0};
  double orientation[4] = {0, 0, 0, 1};  // x, y, z, w
  double covariance[36] = {};
};

class PoseType : public fdds::TopicDataType {
 public:
  PoseType() {
    setName("geometry_msgs::msg::dds_::PoseWithCovarianceStamped_");
    // Encapsulation + header (8 + 4 + 256-byte frame id bound) + 7 + 36 doubles, with padding.
    m_typeSize = 4 + 8 + 4 + 256 + 8 + 8 * (7 + 36);
    m_isGetKeyDefined = false;
  }

  bool serialize(void* data, eprosima::fastrtps::rtps::SerializedPayload_t* payload) override {
    const Pose* p = static_cast<const Pose*>(data);
    eprosima::fastcdr::FastBuffer buffer(reinterpret_cast<char*>(payload->data), payload->max_size);
    eprosima::fastcdr::Cdr ser(buffer, eprosima::fastcdr::Cdr::DEFAULT_ENDIAN, eprosima::fastcdr::Cdr::DDS_CDR);
    payload->encapsulation = ser.endianness() == eprosima::fastcdr::Cdr::BIG_ENDIANNESS ? CDR_BE : CDR_LE;
    try {
      ser.serialize_encapsulation();
      ser << p->sec << p->nanosec << p->frame_id;
      for (double v : p->position) ser << v;
      for (double v : p->orientation) ser << v;
      for (double v : p->covariance) ser << v;
    } catch (const eprosima::fastcdr::exception::Exception&) {
      return false;
    }
    payload->length = static_cast<uint32_t>(ser.getSerializedDataLength());
    return true;
  }

  bool deserialize(eprosima::fastrtps::rtps::SerializedPayload_t* payload, void* data) override {
    Pose* p = static_cast<Pose*>(data);
    eprosima::fastcdr::FastBuffer buffer(reinterpret_cast<char*>(payload->data), payload->length);
    eprosima::fastcdr::Cdr deser(buffer, eprosima::fastcdr::Cdr::DEFAULT_ENDIAN, eprosima::fastcdr::Cdr::DDS_CDR);
    try {
      deser.read_encapsulation();
      payload->encapsulation = deser.endianness() == eprosima::fastcdr::Cdr::BIG_ENDIANNESS ? CDR_BE : CDR_LE;
      deser >> p->sec >> p->nanosec >> p->frame_id;
      for (double& v : p->position) deser >> v;
      for (double& v : p->orientation) deser >> v;
      for (double& v : p->covariance) deser >> v;
    } catch (const eprosima::fastcdr::exception::Exception&) {
      return false;  // truncated or malformed sample: dropped
    }
    return true;
  }

  std::function<uint32_t()> getSerializedSizeProvider(void*) override {
    return [this] { return m_typeSize; };
  }
  void* createData() override { return new Pose(); }
  void deleteData(void* data) override { delete static_cast<Pose*>(data); }
  bool getKey(void*, eprosima::fastrtps::rtps::InstanceHandle_t*, bool) override { return false; }
};

class Listener : public fdds::DataReaderListener {
 public:
  std::atomic<int> received{0};
  void on_data_available(fdds::DataReader* reader) override {
    Pose pose;
    fdds::SampleInfo info;
    while (reader->take_next_sample(&pose, &info) == ReturnCode_t::RETCODE_OK) {
      if (!info.valid_data) continue;
      char line[512];
      std::snprintf(line, sizeof(line),
                    "pose sec=%d nanosec=%u frame=%s position=%.17g,%.17g,%.17g orientation=%.17g,%.17g,%.17g,%.17g "
                    "cov0=%.17g cov35=%.17g",
                    pose.sec, pose.nanosec, pose.frame_id.c_str(), pose.position[0], pose.position[1],
                    pose.position[2], pose.orientation[0], pose.orientation[1], pose.orientation[2],
                    pose.orientation[3], pose.covariance[0], pose.covariance[35]);
      std::cout << line << std::endl;
      ++received;
    }
  }
  void on_subscription_matched(fdds::DataReader*, const fdds::SubscriptionMatchedStatus& status) override {
    if (status.current_count_change > 0) std::cout << "matched" << std::endl;
  }
};

}  // namespace

struct EchoOptions {
  std::string topic;       // the DDS topic name
  int count = 1;           // samples to receive before exiting
  double timeout_s = 20.0;  // give up after this many seconds
  int domain = 0;          // DDS domain id
  bool Check(std::string*) const { return true; }
};

void BindEcho(CLI::App& app, EchoOptions& o) {
  app.add_option("--topic", o.topic, "the DDS topic name")->required();
  app.add_option("--count", o.count, "samples to receive before exiting")->check(emloc::tools::kPositive);
  app.add_option("--timeout-s", o.timeout_s, "give up after this many seconds")->check(emloc::tools::kPositive);
  app.add_option("--domain", o.domain, "DDS domain id")->check(CLI::Range(0, 232));
}

int RunEcho(const EchoOptions& options, std::ostream&, std::ostream&) {
  const std::string& topic = options.topic;
  const int count = options.count, domain = options.domain;
  const double timeout_s = options.timeout_s;
  fdds::DomainParticipantQos pqos;
  pqos.name("emloc_fastdds_pose_echo");
  auto udp = std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>();
  udp->interfaceWhiteList.push_back("127.0.0.1");
  // Reach Cyclone participants with indices 0..31 (launch_configs/cyclonedds_loopback.xml: auto).
  udp->maxInitialPeersRange = 32;
  pqos.transport().use_builtin_transports = false;
  pqos.transport().user_transports.push_back(udp);
  eprosima::fastrtps::rtps::Locator_t peer;
  eprosima::fastrtps::rtps::IPLocator::setIPv4(peer, "127.0.0.1");
  pqos.wire_protocol().builtin.initialPeersList.push_back(peer);
  pqos.wire_protocol().builtin.avoid_builtin_multicast = true;
  pqos.wire_protocol().builtin.metatrafficMulticastLocatorList.clear();

  fdds::DomainParticipant* participant =
      fdds::DomainParticipantFactory::get_instance()->create_participant(domain, pqos);
  if (!participant) {
    std::cerr << "emloc_fastdds_pose_echo: error: cannot create the Fast DDS participant\n";
    return 1;
  }
  fdds::TypeSupport type(new PoseType());
  type.register_type(participant);
  fdds::Topic* t = participant->create_topic(topic, type.get_type_name(), fdds::TOPIC_QOS_DEFAULT);
  fdds::Subscriber* sub = participant->create_subscriber(fdds::SUBSCRIBER_QOS_DEFAULT);
  fdds::DataReaderQos rqos = fdds::DATAREADER_QOS_DEFAULT;
  rqos.reliability().kind = fdds::RELIABLE_RELIABILITY_QOS;
  rqos.durability().kind = fdds::VOLATILE_DURABILITY_QOS;
  rqos.history().kind = fdds::KEEP_LAST_HISTORY_QOS;
  rqos.history().depth = 100;
  Listener listener;
  fdds::DataReader* reader = t && sub ? sub->create_datareader(t, rqos, &listener) : nullptr;
  if (!reader) {
    std::cerr << "emloc_fastdds_pose_echo: error: cannot create the reader for '" << topic << "'\n";
    return 1;
  }
  std::cout << "ready" << std::endl;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (listener.received < count && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  const int got = listener.received;
  sub->delete_datareader(reader);
  participant->delete_subscriber(sub);
  participant->delete_topic(t);
  fdds::DomainParticipantFactory::get_instance()->delete_participant(participant);
  if (got < count) {
    std::cerr << "emloc_fastdds_pose_echo: error: received " << got << " of " << count << " samples in " << timeout_s
              << " s\n";
    return 1;
  }
  return 0;
}

int main(int argc, char** argv) {
  CLI::App app(
      "Subscribes with Fast DDS (not Cyclone) to a geometry_msgs/PoseWithCovarianceStamped topic (DDS name, "
      "e.g. rt/emloc/phone1/pose) over loopback and prints each sample.",
      "emloc_fastdds_pose_echo");
  emloc::tools::UseConventions(app);
  emloc::tools::CommandRun selected;
  emloc::tools::SetCommand<EchoOptions>(app, BindEcho, RunEcho, &selected);
  return emloc::tools::ParseAndRun(app, emloc::tools::Args(argc, argv), selected, std::cout, std::cerr);
}
