// DDS Security with Cyclone's builtin plugins and credentials from scripts/make_security.sh, with
// real participants in separate processes on loopback. Cyclone takes one DDS Security
// configuration per domain and process, so every identity runs in its own emloc_dds_peer; this
// process is the deployment's robot1.
//   - Outsiders (no credentials, or credentials from another CA) receive nothing from the
//     deployment, and the deployment takes nothing from them.
//   - An expired identity certificate, or a governance or permissions document changed after
//     signing, is refused when the participant is created.
//   - A device whose permissions deny publishing on one topic cannot publish there, while its
//     other topics arrive.
// Each "nothing arrived" is checked against an authorised peer whose samples did arrive in the
// same window, so a setup that delivers nothing at all fails instead of passing.
#include "emloc/runtime/security.h"

#include <unistd.h>

#include <chrono>
#include <fstream>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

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

constexpr int kDomain = 17;       // the governance and permissions documents name it
constexpr auto kStartup = 20s;    // bound for a peer's "ready" and for matching
constexpr auto kWindow = 2s;      // samples flow this long before the checks
constexpr auto kPeriod = 100ms;   // one sample per writer and period
constexpr auto kExitBound = 10s;  // a refused peer must have exited by then

// Every source writes x = its base, base + 1, ... (one per period), so a receiver's x values
// tell who sent them. 1000 periods is far longer than any test.
constexpr double kFromRobot = 0;          // this process
constexpr double kFromDevice = 1000;      // an authorised peer
constexpr double kFromOutsider = 2000;    // a peer that must be locked out
constexpr double kFromRestricted = 3000;  // the peer whose permissions deny one topic

// Where a participant's credentials are; dir empty: plain DDS, no security at all.
struct Credentials {
  fs::path dir;
  std::string identity;
};

void MakeCredentials(const fs::path& dir, const std::string& arguments) {
  const auto r = testing::RunCommand("bash " + (testing::SourceDir() / "scripts/make_security.sh").string() + " " +
                                     dir.string() + " " + arguments + " --domain " + std::to_string(kDomain) + " 2>&1");
  ASSERT_EQ(r.exit_code, 0) << r.output;
}

// A topic of its own for every use, so that runs of this test at the same time (and earlier
// cases in this process) never share one.
std::string FreshTopic(const std::string& name) {
  static int count = 0;
  return RosTopicName("/emloc/secure" + std::to_string(::getpid()) + "_" + std::to_string(++count) + "/" + name);
}

std::vector<std::string> Peer(const Credentials& who, const std::vector<std::string>& command) {
  std::vector<std::string> args = {"/usr/bin/env", "EMLOC_DDS_DOMAIN=" + std::to_string(kDomain)};
  if (!who.dir.empty()) {
    args.push_back("EMLOC_SECURITY_DIR=" + who.dir.string());
    args.push_back("EMLOC_SECURITY_IDENTITY=" + who.identity);
  }
  args.push_back((testing::BinDir() / "emloc_dds_peer").string());
  args.insert(args.end(), command.begin(), command.end());
  return args;
}

std::vector<std::string> Listen(const Credentials& who, const std::string& topic) {
  return Peer(who, {"listen", topic, "60000"});
}

std::vector<std::string> Publish(const Credentials& who, double first_x, const std::vector<std::string>& topics) {
  std::vector<std::string> command = {"publish", std::to_string(first_x), std::to_string(kPeriod.count()), "60000"};
  command.insert(command.end(), topics.begin(), topics.end());
  return Peer(who, command);
}

// The x values of the "received x=<x>" lines a listener printed.
std::vector<double> ReceivedX(const std::string& output) {
  std::vector<double> xs;
  std::istringstream lines(output);
  const std::string prefix = "received x=";
  for (std::string line; std::getline(lines, line);) {
    if (line.rfind(prefix, 0) == 0) xs.push_back(std::stod(line.substr(prefix.size())));
  }
  return xs;
}

// How many of xs came from the source writing from `base` on.
size_t From(const std::vector<double>& xs, double base) {
  size_t n = 0;
  for (double x : xs) n += (x >= base && x < base + 1000) ? 1 : 0;
  return n;
}

// The x values a reader of this process took; the reader's listener adds from Cyclone's thread.
class Taken {
 public:
  void Add(double x) {
    std::lock_guard<std::mutex> lock(mutex_);
    xs_.push_back(x);
  }
  std::vector<double> xs() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return xs_;
  }

 private:
  mutable std::mutex mutex_;
  std::vector<double> xs_;
};

Reader<PoseStamped> ReaderInto(Participant& participant, const std::string& topic, Taken& taken) {
  return Reader<PoseStamped>(
      participant, topic, QosProfile::State(),
      [&taken](const PoseStamped& pose, const dds_sample_info_t&) { taken.Add(pose.pose.pose.position.x); });
}

// Writes kFromRobot + i every period for the window (the peers write meanwhile).
void WriteForWindow(Writer<PoseStamped>& writer) {
  PoseStamped pose{};
  pose.header.frame_id = const_cast<char*>("map");
  pose.pose.pose.orientation.w = 1.0;
  const auto start = std::chrono::steady_clock::now();
  for (int i = 0; std::chrono::steady_clock::now() - start < kWindow; ++i) {
    pose.pose.pose.position.x = kFromRobot + i;
    ASSERT_TRUE(writer.Write(pose));
    std::this_thread::sleep_until(start + kPeriod * (i + 1));
  }
}

// A peer refused at participant creation: it exits 1 without "ready", naming `reason`.
void ExpectRefusedAtCreation(testing::ChildProcess& peer, const std::string& reason) {
  EXPECT_EQ(peer.Wait(kExitBound), 1) << peer.output();
  peer.DrainOutput(2s);
  EXPECT_NE(peer.output().find("dds_create_participant"), std::string::npos) << peer.output();
  EXPECT_NE(peer.output().find(reason), std::string::npos) << peer.output();
  EXPECT_EQ(peer.output().find("ready"), std::string::npos) << peer.output();
}

struct Outsider {
  const char* name;
  bool other_ca;  // false: no credentials at all
};

void PrintTo(const Outsider& outsider, std::ostream* os) { *os << outsider.name; }

class SecurityOutsiderTest : public ::testing::TestWithParam<Outsider> {};

// Two directions: robot1 writes `down` (phone1 and the outsider listen) and reads `up` (phone2
// and the outsider write).
TEST_P(SecurityOutsiderTest, NeitherReadsNorIsRead) {
  testing::TempDir tmp;
  const fs::path deploy = tmp.path() / "deploy", other = tmp.path() / "other";
  ASSERT_NO_FATAL_FAILURE(MakeCredentials(deploy, "robot1 phone1 phone2"));
  Credentials outsider_reader, outsider_writer;  // plain DDS unless other_ca
  if (GetParam().other_ca) {
    ASSERT_NO_FATAL_FAILURE(MakeCredentials(other, "intruder1 intruder2"));  // valid-looking identities, another CA
    outsider_reader = {other, "intruder1"};
    outsider_writer = {other, "intruder2"};
  }
  const std::string down = FreshTopic("down"), up = FreshTopic("up");

  testing::ChildProcess phone1(Listen({deploy, "phone1"}, down), true);
  testing::ChildProcess phone2(Publish({deploy, "phone2"}, kFromDevice, {up}), true);
  testing::ChildProcess intruder_reader(Listen(outsider_reader, down), true);
  // Also on `down`, where the outsider's reader hears it (the two outsiders trust each other):
  // proof that the outsider's reader works, so its silence about robot1 means something.
  testing::ChildProcess intruder_writer(Publish(outsider_writer, kFromOutsider, {up, down}), true);
  for (testing::ChildProcess* peer : {&phone1, &phone2, &intruder_reader, &intruder_writer}) {
    ASSERT_TRUE(peer->WaitForLine("ready", kStartup)) << peer->output();
  }

  Participant robot(kDomain, SecurityConfig({deploy.string(), "robot1"}));
  Taken taken;
  Reader<PoseStamped> reader = ReaderInto(robot, up, taken);
  Writer<PoseStamped> writer(robot, down, QosProfile::State());
  ASSERT_TRUE(writer.WaitForReaders(1, kStartup)) << "phone1 was not matched\n" << phone1.output();
  ASSERT_TRUE(reader.WaitForWriters(1, kStartup)) << "phone2 was not matched\n" << phone2.output();
  WriteForWindow(writer);
  // Not even matched: discovery is authenticated, so the outsider's endpoints stay unknown.
  // (Counted before the peers stop, which unmatches phone1 and phone2.)
  EXPECT_EQ(writer.MatchedReaders(), 1u);
  EXPECT_EQ(reader.MatchedWriters(), 1u);
  for (testing::ChildProcess* peer : {&phone1, &phone2, &intruder_reader, &intruder_writer}) peer->Stop(2s);

  const std::vector<double> at_phone1 = ReceivedX(phone1.output());
  const std::vector<double> at_intruder = ReceivedX(intruder_reader.output());
  const std::vector<double> at_robot = taken.xs();
  EXPECT_GT(From(at_phone1, kFromRobot), 0u) << phone1.output();
  EXPECT_GT(From(at_intruder, kFromOutsider), 0u) << intruder_reader.output();
  EXPECT_EQ(From(at_intruder, kFromRobot), 0u) << intruder_reader.output();
  EXPECT_GT(From(at_robot, kFromDevice), 0u);
  EXPECT_EQ(From(at_robot, kFromOutsider), 0u);
}

INSTANTIATE_TEST_SUITE_P(Outsiders, SecurityOutsiderTest,
                         ::testing::Values(Outsider{"NoCredentials", false}, Outsider{"OtherCa", true}),
                         [](const ::testing::TestParamInfo<Outsider>& info) { return std::string(info.param.name); });

// The positive control of a refusal case: `listener` (a Listen process of an authorised
// identity of `deploy` on `topic`) receives what robot1 writes there within the window.
void ExpectRobotHeardBy(testing::ChildProcess& listener, const fs::path& deploy, const std::string& topic) {
  ASSERT_TRUE(listener.WaitForLine("ready", kStartup)) << listener.output();
  Participant robot(kDomain, SecurityConfig({deploy.string(), "robot1"}));
  Writer<PoseStamped> writer(robot, topic, QosProfile::State());
  ASSERT_TRUE(writer.WaitForReaders(1, kStartup)) << listener.output();
  WriteForWindow(writer);
  listener.Stop(2s);
  EXPECT_GT(From(ReceivedX(listener.output()), kFromRobot), 0u) << listener.output();
}

TEST(SecurityTest, ExpiredCertificateIsRefusedAtCreation) {
  testing::TempDir tmp;
  const fs::path deploy = tmp.path() / "deploy";
  // One CA and governance; stale has its own permissions as the others do, only its certificate
  // has expired.
  ASSERT_NO_FATAL_FAILURE(MakeCredentials(deploy, "robot1 phone1 stale --expired stale"));
  const std::string down = FreshTopic("down"), up = FreshTopic("up");

  // Cyclone 0.10.2 checks its own certificate's validity when the participant is created, so
  // an expired device never gets on the network: dds_create_participant fails, in either role.
  // (The check of a remote peer's expired certificate in the handshake is therefore not
  // reachable with Cyclone on both ends.)
  testing::ChildProcess stale_reader(Listen({deploy, "stale"}, down), true);
  testing::ChildProcess stale_writer(Publish({deploy, "stale"}, kFromOutsider, {up}), true);
  testing::ChildProcess phone1(Listen({deploy, "phone1"}, down), true);
  ExpectRefusedAtCreation(stale_reader, "certificate has expired");
  ExpectRefusedAtCreation(stale_writer, "certificate has expired");

  // The control: a valid certificate of the same deployment works in the same time.
  ExpectRobotHeardBy(phone1, deploy, down);
}

// Copies the credentials in `from` to `to` with one byte of `file` changed: the last letter of
// the first `value` becomes `replacement`. A letter of a value in the signed text keeps the file
// well-formed S/MIME and XML, so only the signature check can refuse it.
void CopyWithOneByteChanged(const fs::path& from, const fs::path& to, const std::string& file, const std::string& value,
                            char replacement) {
  fs::copy(from, to, fs::copy_options::recursive);
  const std::string signed_text = testing::ReadFile(from / file);
  std::string text = signed_text;
  const size_t at = text.find(value);
  ASSERT_NE(at, std::string::npos) << text;
  text[at + value.size() - 1] = replacement;
  {
    std::ofstream out(to / file, std::ios::binary | std::ios::trunc);
    out << text;
    ASSERT_TRUE(out.good());
  }
  const std::string written = testing::ReadFile(to / file);
  ASSERT_EQ(written.size(), signed_text.size());
  size_t changed = 0;
  for (size_t i = 0; i < written.size(); ++i) changed += written[i] != signed_text[i] ? 1 : 0;
  ASSERT_EQ(changed, 1u);
}

TEST(SecurityTest, TamperedGovernanceOrPermissionsAreRefusedAtCreation) {
  testing::TempDir tmp;
  const fs::path deploy = tmp.path() / "deploy";
  const fs::path bad_governance = tmp.path() / "bad_governance", bad_permissions = tmp.path() / "bad_permissions";
  ASSERT_NO_FATAL_FAILURE(MakeCredentials(deploy, "robot1 phone1"));
  ASSERT_NO_FATAL_FAILURE(
      CopyWithOneByteChanged(deploy, bad_governance, "governance.p7s", "<rtps_protection_kind>ENCRYPT", 't'));
  ASSERT_NO_FATAL_FAILURE(
      CopyWithOneByteChanged(deploy, bad_permissions, "permissions_phone1.p7s", "<default>DENY", 'X'));

  const std::string down = FreshTopic("down");
  testing::ChildProcess governance_reader(Listen({bad_governance, "phone1"}, down), true);
  testing::ChildProcess permissions_reader(Listen({bad_permissions, "phone1"}, down), true);
  testing::ChildProcess phone1(Listen({deploy, "phone1"}, down), true);
  // Cyclone verifies both documents' S/MIME signatures against the permissions CA when the
  // participant is created (OpenSSL's "PKCS7_verify:signature failure").
  ExpectRefusedAtCreation(governance_reader, "signature failure");
  ExpectRefusedAtCreation(permissions_reader, "signature failure");

  // The control: the same identity with the documents as signed works.
  ExpectRobotHeardBy(phone1, deploy, down);
}

TEST(SecurityTest, PermissionsDenyingOneTopicRefuseOnlyThatTopic) {
  testing::TempDir tmp;
  const fs::path deploy = tmp.path() / "deploy";
  const std::string denied = FreshTopic("denied"), allowed = FreshTopic("allowed");
  ASSERT_NO_FATAL_FAILURE(MakeCredentials(deploy, "robot1 phone1 restricted --deny-publish restricted:" + denied));

  testing::ChildProcess restricted(Publish({deploy, "restricted"}, kFromRestricted, {denied, allowed}), true);
  testing::ChildProcess phone1(Publish({deploy, "phone1"}, kFromDevice, {denied}), true);
  ASSERT_TRUE(restricted.WaitForLine("ready", kStartup)) << restricted.output();
  ASSERT_TRUE(phone1.WaitForLine("ready", kStartup)) << phone1.output();
  // Cyclone 0.10.2 applies the deny rule in the publishing process, already when the topic is
  // created there (dds_create_topic: Not Allowed By Security), so nothing of it is ever sent.
  EXPECT_NE(restricted.output().find("refused " + denied + ": dds_create_topic"), std::string::npos)
      << restricted.output();
  EXPECT_NE(restricted.output().find("Not Allowed By Security"), std::string::npos) << restricted.output();
  EXPECT_EQ(restricted.output().find("refused " + allowed), std::string::npos) << restricted.output();
  EXPECT_EQ(phone1.output().find("refused"), std::string::npos) << phone1.output();

  Participant robot(kDomain, SecurityConfig({deploy.string(), "robot1"}));
  Taken on_denied, on_allowed;
  Reader<PoseStamped> denied_reader = ReaderInto(robot, denied, on_denied);
  Reader<PoseStamped> allowed_reader = ReaderInto(robot, allowed, on_allowed);
  ASSERT_TRUE(denied_reader.WaitForWriters(1, kStartup)) << phone1.output();
  ASSERT_TRUE(allowed_reader.WaitForWriters(1, kStartup)) << restricted.output();
  std::this_thread::sleep_for(kWindow);
  EXPECT_EQ(denied_reader.MatchedWriters(), 1u);  // phone1 only: restricted has no writer there
  restricted.Stop(2s);
  phone1.Stop(2s);

  // The denied topic works for phone1, whose permissions allow it, in the same window.
  EXPECT_GT(From(on_denied.xs(), kFromDevice), 0u);
  EXPECT_EQ(From(on_denied.xs(), kFromRestricted), 0u);
  EXPECT_GT(From(on_allowed.xs(), kFromRestricted), 0u);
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
  ASSERT_NO_FATAL_FAILURE(MakeCredentials(tmp.path(), "phone1"));
  EXPECT_TRUE((SecurityOptions{tmp.path().string(), "phone1"}.Check(&error))) << error;
  EXPECT_FALSE((SecurityOptions{tmp.path().string(), "phone2"}.Check(&error)));
  EXPECT_NE(error.find("phone2_cert.pem"), std::string::npos) << error;
  const std::string xml = SecurityConfig({tmp.path().string(), "phone1"});
  EXPECT_NE(xml.find("permissions_phone1.p7s"), std::string::npos);
}

}  // namespace
}  // namespace emloc::runtime
