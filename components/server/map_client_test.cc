// RemoteMapFile over real Cyclone DDS (domain 54) against the map_server component in this
// process: a late-joining device reads the bundled REAL corridor map through the served bytes
// and gets the DeviceMap of the file itself, without fetching the point blocks; the stream seeks
// and reads every byte as the file holds it; another version is refused with the reason; a
// map_server restarted in the middle of a read is covered by resent requests; a synthetic map of
// 10^5 nodes (about 70 MB: many samples of at most kMaxMapBytes) is served and read whole.

#include "emloc/server/map_client.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <random>
#include <thread>

#include "emloc/core/hash.h"
#include "emloc/core/map_io.h"
#include "emloc/core/synthetic_map.h"
#include "emloc/localizer/device_localizer.h"
#include "emloc/localizer/device_map_testing.h"
#include "emloc/server/server_test_util.h"
#include "tests/testing/test_env.h"

namespace emloc::server {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using Clock = std::chrono::steady_clock;

constexpr dds_domainid_t kDomain = 54;

std::string UniquePrefix() {
  static int counter = 0;
  return "emloc_map_client_test_" + std::to_string(::getpid()) + "_" + std::to_string(counter++);
}

class MapClientTest : public ::testing::Test {
 protected:
  void SetUp() override {
    prefix_ = UniquePrefix();
    server_participant_ = std::make_shared<runtime::Participant>(kDomain);
  }

  std::unique_ptr<runtime::Component> StartServer(const fs::path& map) {
    auto server = testing::MakeComponent("map_server", "", server_participant_,
                                         "map: " + map.string() + "\ntopic_prefix: " + prefix_ + "\n");
    if (!server) return nullptr;
    const runtime::Status configured = server->Configure();
    EXPECT_TRUE(configured.ok()) << configured.message();
    EXPECT_TRUE(server->Activate().ok());
    return server;
  }

  RemoteMapOptions Options(const std::string& map_id = "") const {
    RemoteMapOptions o;
    o.topic_prefix = prefix_;
    o.device_id = "phone1";
    o.map_id = map_id;
    o.info_timeout = 10s;
    return o;
  }

  std::string prefix_;
  std::shared_ptr<runtime::Participant> server_participant_;
};

std::string FileBytes(const fs::path& path) { return ::emloc::testing::ReadFile(path); }

// A synthetic map of `nodes` nodes and `points` points written to dir/name.emloc.
fs::path WriteSynthetic(const ::emloc::testing::TempDir& dir, const std::string& name, uint32_t nodes,
                        uint32_t points) {
  core::SyntheticMapOptions options;
  options.num_nodes = nodes;
  options.num_points = points;
  const fs::path path = dir.path() / (name + ".emloc");
  std::string error;
  EXPECT_TRUE(core::WriteMap(core::MakeSyntheticMap(options), path, &error)) << error;
  return path;
}

// The served map gives exactly the DeviceMap of the file (same bytes, same computation).
void ExpectSameGraph(const localizer::DeviceMap& a, const localizer::DeviceMap& b) {
  localizer::ExpectSameDeviceMap(a, b, 1e-12);
  EXPECT_EQ(a.map_id, b.map_id);
}

TEST_F(MapClientTest, LateJoinerReadsTheServedBundledMapAsItsFile) {
  const fs::path path = ::emloc::testing::SourceDir() / "data/sample/corridor_floor1/corridor_map.emloc";
  auto server = StartServer(path);
  ASSERT_TRUE(server);
  std::this_thread::sleep_for(200ms);  // MapInfo published before the device exists

  runtime::Participant device(kDomain);
  RemoteMapFile remote(device, Options("corridor_map"));
  std::string error;
  const std::optional<RemoteMapInfo> info = remote.WaitForInfo(&error);
  ASSERT_TRUE(info) << error;
  const std::string bytes = FileBytes(path);
  EXPECT_EQ(info->map_id, "corridor_map");
  EXPECT_EQ(info->bytes, bytes.size());
  EXPECT_EQ(info->version, core::Fnv1a64(bytes));

  const auto from_file = localizer::LoadCameraMap(path, 5.0, {}, &error);
  ASSERT_TRUE(from_file) << error;
  const auto served = localizer::LoadCameraMap(remote.Open(*info), "served", info->map_id, 5.0, {}, &error);
  ASSERT_TRUE(served) << error << " / " << remote.last_error();
  ExpectSameGraph(*from_file, *served);
  const RemoteMapStats stats = remote.stats();
  EXPECT_EQ(stats.retries, 0u);
  // Nodes, edges, fingerprints, header, index: the point blocks (half the file) never cross.
  EXPECT_LT(stats.bytes_received, bytes.size());
  std::printf("served corridor map: %llu of %zu bytes fetched in %llu requests\n",
              static_cast<unsigned long long>(stats.bytes_received), bytes.size(),
              static_cast<unsigned long long>(stats.requests));
  EXPECT_TRUE(server->Shutdown().ok());
}

TEST_F(MapClientTest, TheStreamSeeksAndReadsEveryByteAsTheFileHoldsIt) {
  const fs::path path = ::emloc::testing::SourceDir() / "data/sample/corridor_floor1/corridor_map.emloc";
  auto server = StartServer(path);
  ASSERT_TRUE(server);
  runtime::Participant device(kDomain);
  RemoteMapOptions options = Options();  // any map: the only one announced
  options.block_bytes = 64 * 1024;
  options.cache_blocks = 2;
  RemoteMapFile remote(device, options);
  std::string error;
  const auto info = remote.WaitForInfo(&error);
  ASSERT_TRUE(info) << error;
  const std::string bytes = FileBytes(path);
  std::unique_ptr<std::istream> in = remote.Open(*info);
  // The size, as MapReader asks for it.
  in->seekg(0, std::ios::end);
  EXPECT_EQ(static_cast<uint64_t>(in->tellg()), bytes.size());
  // Random ranges, across block borders and the end of the file.
  std::mt19937 rng(7);
  std::uniform_int_distribution<size_t> offset(0, bytes.size() - 1);
  std::uniform_int_distribution<size_t> length(1, 200000);
  for (int i = 0; i < 40; ++i) {
    const size_t at = offset(rng);
    const size_t n = std::min(length(rng), bytes.size() - at);
    std::string got(n, '\0');
    in->clear();
    in->seekg(static_cast<std::streamoff>(at));
    ASSERT_TRUE(in->read(got.data(), static_cast<std::streamsize>(n))) << at << " + " << n << ": " << remote.last_error();
    ASSERT_EQ(got, bytes.substr(at, n)) << at << " + " << n;
  }
  // Reading past the end stops there, as a file does.
  in->clear();
  in->seekg(static_cast<std::streamoff>(bytes.size() - 10));
  std::string tail(20, '\0');
  in->read(tail.data(), 20);
  EXPECT_EQ(in->gcount(), 10);
  EXPECT_TRUE(in->eof());
  EXPECT_EQ(remote.last_error(), "");
  EXPECT_TRUE(server->Shutdown().ok());
}

TEST_F(MapClientTest, AnotherVersionIsRefusedWithTheReason) {
  ::emloc::testing::TempDir dir;
  const fs::path path = WriteSynthetic(dir, "small", 6, 300);
  std::string error;
  auto server = StartServer(path);
  ASSERT_TRUE(server);
  runtime::Participant device(kDomain);
  RemoteMapFile remote(device, Options("small"));
  auto info = remote.WaitForInfo(&error);
  ASSERT_TRUE(info) << error;
  info->version ^= 1;  // a version this server does not hold
  const auto map = localizer::LoadCameraMap(remote.Open(*info), "served", "small", 1.0, {}, &error);
  EXPECT_FALSE(map);
  EXPECT_NE(remote.last_error().find("is not served (serving "), std::string::npos) << remote.last_error();
  EXPECT_EQ(remote.stats().retries, 0u);  // a refusal is final, not resent
  // A map nobody serves: a one-line timeout.
  RemoteMapOptions absent = Options("absent_map");
  absent.info_timeout = 300ms;
  RemoteMapFile none(device, absent);
  EXPECT_FALSE(none.WaitForInfo(&error));
  EXPECT_NE(error.find("no map_server announced map 'absent_map' within 300 ms"), std::string::npos) << error;
  EXPECT_TRUE(server->Shutdown().ok());
}

TEST_F(MapClientTest, AMapServerRestartedDuringTheReadIsCoveredByResends) {
  ::emloc::testing::TempDir dir;
  const fs::path path = WriteSynthetic(dir, "restart", 40, 3000);
  std::string error;
  const std::string bytes = FileBytes(path);
  auto server = StartServer(path);
  ASSERT_TRUE(server);
  runtime::Participant device(kDomain);
  RemoteMapOptions options = Options("restart");
  options.block_bytes = 4096;
  options.cache_blocks = 1;
  options.request_timeout = 200ms;
  RemoteMapFile remote(device, options);
  const auto info = remote.WaitForInfo(&error);
  ASSERT_TRUE(info) << error;
  ASSERT_GT(bytes.size(), 40u * 4096u);  // at least 40 blocks

  // The device reads block by block, slowly; the server goes away after a few blocks and comes
  // back 800 ms later.
  std::atomic<int> blocks_read{0};
  std::string got;
  bool ok = true;
  std::thread reader([&] {
    std::unique_ptr<std::istream> in = remote.Open(*info);
    std::string block(4096, '\0');
    while (in->read(block.data(), 4096) || in->gcount() > 0) {
      got.append(block.data(), static_cast<size_t>(in->gcount()));
      ++blocks_read;
      std::this_thread::sleep_for(10ms);
    }
    ok = got.size() == bytes.size();
  });
  while (blocks_read < 5) std::this_thread::sleep_for(5ms);
  EXPECT_TRUE(server->Shutdown().ok());
  server.reset();
  std::this_thread::sleep_for(800ms);
  server = StartServer(path);
  ASSERT_TRUE(server);
  reader.join();
  EXPECT_TRUE(ok) << got.size() << " of " << bytes.size() << ": " << remote.last_error();
  EXPECT_TRUE(got == bytes);
  const RemoteMapStats stats = remote.stats();
  EXPECT_GE(stats.retries, 1u);  // the requests sent while it was down
  std::printf("map_server restarted mid-read: %llu requests, %llu resent, every byte as in the file\n",
              static_cast<unsigned long long>(stats.requests), static_cast<unsigned long long>(stats.retries));
  EXPECT_TRUE(server->Shutdown().ok());
}

TEST_F(MapClientTest, AMapOfAHundredThousandNodesIsServedInManySamples) {
  core::SyntheticMapOptions large;
  large.num_nodes = 100000;
  large.num_points = 20000;
  large.num_traces = 10;
  large.max_visible_points_per_node = 20;
  large.with_rgb = false;
  ::emloc::testing::TempDir dir;
  const fs::path path = dir.path() / "large.emloc";
  std::string error;
  const auto built = Clock::now();
  ASSERT_TRUE(core::WriteMap(core::MakeSyntheticMap(large), path, &error)) << error;
  const uint64_t file_bytes = fs::file_size(path);
  ASSERT_GT(file_bytes, 4ull * emloc_msg_dds__kMaxMapBytes);  // larger than a few samples
  const double build_s = std::chrono::duration<double>(Clock::now() - built).count();
  auto server = StartServer(path);
  ASSERT_TRUE(server);
  runtime::Participant device(kDomain);
  RemoteMapOptions options = Options("large");
  options.block_bytes = emloc_msg_dds__kMaxMapBytes;
  options.info_timeout = 60s;
  RemoteMapFile remote(device, options);
  const auto info = remote.WaitForInfo(&error);
  ASSERT_TRUE(info) << error;
  EXPECT_EQ(info->node_count, 100000u);
  const auto start = Clock::now();
  const auto served = localizer::LoadCameraMap(remote.Open(*info), "served", "large", 1.0, {}, &error);
  ASSERT_TRUE(served) << error << " / " << remote.last_error();
  const double read_s = std::chrono::duration<double>(Clock::now() - start).count();
  const auto from_file = localizer::LoadCameraMap(path, 1.0, {}, &error);
  ASSERT_TRUE(from_file) << error;
  ExpectSameGraph(*from_file, *served);
  const RemoteMapStats stats = remote.stats();
  std::printf("10^5-node map (%llu bytes, written in %.1f s): read over DDS in %.2f s, %llu bytes in %llu requests\n",
              static_cast<unsigned long long>(file_bytes), build_s, read_s,
              static_cast<unsigned long long>(stats.bytes_received), static_cast<unsigned long long>(stats.requests));
  EXPECT_TRUE(server->Shutdown().ok());
}

}  // namespace
}  // namespace emloc::server
