// DDS Security with Cyclone's builtin plugins and credentials from scripts/make_security.sh:
// an authorised participant receives the pose topic; a participant without credentials and one
// with credentials from another CA receive nothing. Real participants in separate processes on
// loopback (one DDS Security configuration per domain and process).
#include "emloc/runtime/security.h"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <string>
#include <thread>

#include "emloc/runtime/dds.h"
#include "emloc/runtime/qos.h"
#include "geometry_msgs.h"
#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc::runtime {
namespace {

using namespace std::chrono_literals;
namespace fs = std::filesystem;
using PoseStamped = geometry_msgs_msg_dds__PoseWithCovarianceStamped_;

constexpr int kDomain = 17;  // the governance documents name it

void MakeCredentials(const fs::path& dir, const std::string& devices) {
  const auto r = testing::RunCommand("bash " + (testing::SourceDir() / "scripts/make_security.sh").string() + " " +
                                     dir.string() + " " + devices + " --domain " + std::to_string(kDomain) + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
}

std::vector<std::string> Listener(const std::string& topic, const fs::path& dir, const std::string& identity) {
  std::vector<std::string> args = {"/usr/bin/env", "EMLOC_DDS_DOMAIN=" + std::to_string(kDomain)};
  if (!dir.empty()) {
    args.push_back("EMLOC_SECURITY_DIR=" + dir.string());
    args.push_back("EMLOC_SECURITY_IDENTITY=" + identity);
  }
  for (const std::string& a : {(testing::BinDir() / "emloc_dds_peer").string(), std::string("listen"), topic,
                               std::string("30000")}) {
    args.push_back(a);
  }
  return args;
}

TEST(SecurityTest, OnlyAuthorisedParticipantsReadThePoseTopic) {
  testing::TempDir tmp;
  const fs::path deploy = tmp.path() / "deploy", other = tmp.path() / "other";
  MakeCredentials(deploy, "robot1 phone1");
  MakeCredentials(other, "intruder");  // a valid-looking identity from another CA
  const std::string topic = RosTopicName("/emloc/secure" + std::to_string(::getpid()) + "/pose");

  testing::ChildProcess authorised(Listener(topic, deploy, "phone1"), true);
  testing::ChildProcess plain(Listener(topic, "", ""), true);
  testing::ChildProcess intruder(Listener(topic, other, "intruder"), true);
  ASSERT_TRUE(authorised.WaitForLine("ready", 20s)) << authorised.output();
  ASSERT_TRUE(plain.WaitForLine("ready", 20s)) << plain.output();
  ASSERT_TRUE(intruder.WaitForLine("ready", 20s)) << intruder.output();

  Participant participant(kDomain, SecurityConfig({deploy.string(), "robot1"}));
  Writer<PoseStamped> writer(participant, topic, QosProfile::State());
  ASSERT_TRUE(writer.WaitForReaders(1, 20s)) << "the authorised reader was not matched\n" << authorised.output();
  for (int i = 0; i < 10; ++i) {
    PoseStamped pose{};
    pose.header.frame_id = const_cast<char*>("map");
    pose.pose.pose.position.x = 40.0 + i;
    pose.pose.pose.orientation.w = 1.0;
    ASSERT_TRUE(writer.Write(pose));
    std::this_thread::sleep_for(100ms);
  }
  EXPECT_TRUE(authorised.WaitForLine("received x=49", 10s)) << authorised.output();
  // Give the others the same time, then check they saw nothing.
  std::this_thread::sleep_for(1s);
  plain.Stop(2s);
  intruder.Stop(2s);
  EXPECT_EQ(plain.output().find("received"), std::string::npos) << plain.output();
  EXPECT_EQ(intruder.output().find("received"), std::string::npos) << intruder.output();
  EXPECT_EQ(writer.MatchedReaders(), 1u);
}

TEST(SecurityTest, MissingCredentialsAreAClearError) {
  testing::TempDir tmp;
  std::string error;
  EXPECT_FALSE(SecurityOptions{}.Check(&error));
  EXPECT_NE(error.find("dir is not set"), std::string::npos) << error;
  EXPECT_FALSE((SecurityOptions{tmp.path().string(), "phone1"}.Check(&error)));
  EXPECT_NE(error.find("ca.pem"), std::string::npos) << error;
  EXPECT_NE(error.find("make_security.sh"), std::string::npos) << error;
  EXPECT_THROW(SecurityConfig({tmp.path().string(), "phone1"}), std::invalid_argument);
  MakeCredentials(tmp.path(), "phone1");
  EXPECT_TRUE((SecurityOptions{tmp.path().string(), "phone1"}.Check(&error))) << error;
  EXPECT_FALSE((SecurityOptions{tmp.path().string(), "phone2"}.Check(&error)));
  EXPECT_NE(error.find("phone2_cert.pem"), std::string::npos) << error;
  const std::string xml = SecurityConfig({tmp.path().string(), "phone1"});
  EXPECT_NE(xml.find("permissions_phone1.p7s"), std::string::npos);
}

}  // namespace
}  // namespace emloc::runtime
