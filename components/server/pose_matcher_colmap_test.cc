// pose_matcher on a real map (label colmap): `emloc_map build` with the real colmap binary on 7 of
// the 8 bundled templeRing views (view 19 held out), then the pose_matcher component in-process
// over real DDS (domain 53). A request with the held-out view and every node id of the map must
// succeed with a pose close to the Middlebury ground truth (after a similarity alignment of the
// map's camera centres to the ground truth), and a map view must come back near its own node.
// Two devices sending at once both get successful answers. Prints the median request latency.

#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>

#include <opencv2/imgcodecs.hpp>

#include "emloc/core/map_io.h"
#include "emloc/core/statistics.h"
#include "emloc/runtime/qos.h"
#include "emloc/runtime/topic_names.h"
#include "emloc/server/server_test_util.h"
#include "tests/testing/child_process.h"
#include "tests/testing/test_env.h"

namespace emloc::server {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using testing::Clock;
using testing::Inbox;
using testing::RequestData;
using testing::ResultCopy;

constexpr dds_domainid_t kDomain = 53;

struct GroundTruth {
  double k[9];
  Eigen::Matrix3d camera_from_world;  // Middlebury R (x = K [R | t] X)
  Eigen::Vector3d translation;
  Eigen::Vector3d Centre() const { return -camera_from_world.transpose() * translation; }
};

std::map<std::string, GroundTruth> ReadGroundTruth(const fs::path& par) {
  std::map<std::string, GroundTruth> views;
  std::ifstream in(par);
  int count = 0;
  in >> count;
  std::string name;
  while (in >> name) {
    GroundTruth g;
    for (double& v : g.k) in >> v;
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) in >> g.camera_from_world(r, c);
    }
    in >> g.translation.x() >> g.translation.y() >> g.translation.z();
    views[name] = g;
  }
  return views;
}

std::vector<uint8_t> JpegOf(const fs::path& png) {
  std::vector<uint8_t> jpeg;
  cv::imencode(".jpg", cv::imread(png.string(), cv::IMREAD_COLOR), jpeg, {cv::IMWRITE_JPEG_QUALITY, 95});
  return jpeg;
}

class PoseMatcherColmapTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new ::emloc::testing::TempDir();
    const fs::path sample = ::emloc::testing::SourceDir() / "data/sample/templeRing";
    const fs::path images = dir_->path() / "temple";
    fs::create_directories(images);
    for (int view = 13; view <= 27; view += 2) {
      if (view == 19) continue;  // held out
      const std::string name = "templeR00" + std::to_string(view) + ".png";
      fs::copy_file(sample / name, images / name);
    }
    map_path_ = dir_->path() / "temple.emloc";
    const std::string command = (::emloc::testing::BinDir() / "emloc_map").string() + " build --images '" +
                                images.string() + "' --workspace '" + (dir_->path() / "ws").string() +
                                "' --out '" + map_path_.string() + "' --max-features 4000 2>&1";
    std::printf("building the map (real colmap, 7 templeRing views)...\n");
    const auto result = ::emloc::testing::RunCommand(command);
    build_output_ = result.output;
    build_ok_ = result.exit_code == 0;
  }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }

  void SetUp() override {
    ASSERT_TRUE(build_ok_) << build_output_;
    std::string error;
    auto map = core::ReadMap(map_path_, &error);
    ASSERT_TRUE(map) << error;
    map_ = std::move(*map);
    ASSERT_GE(map_.nodes.size(), 6u);
    truth_ = ReadGroundTruth(::emloc::testing::SourceDir() / "data/sample/templeRing/templeR_par.txt");
    participant_ = std::make_shared<runtime::Participant>(kDomain);
    prefix_ = "emloc_colmap_test_" + std::to_string(::getpid());
  }

  RequestData Request(const std::string& device, uint64_t id, const std::string& view) {
    RequestData r;
    r.device_id = device;
    r.request_id = id;
    r.map_id = "temple";
    for (const core::Node& node : map_.nodes) r.node_ids.push_back(node.node_id);
    r.image = JpegOf(::emloc::testing::SourceDir() / "data/sample/templeRing" / view);
    // The device's calibration: the map's own (self-calibrated) camera, in ROS conventions.
    const core::Camera& c = map_.cameras.front();
    if (c.model == core::CameraModelId::kSimpleRadial) {
      r.SetPinhole(c.params[0], c.params[0], c.params[1] - 0.5, c.params[2] - 0.5, 640, 480);
      r.d = {c.params[3], 0, 0, 0, 0};
    } else {
      ADD_FAILURE() << "map camera model " << core::CameraModelName(c.model);
    }
    return r;
  }

  static ::emloc::testing::TempDir* dir_;
  static fs::path map_path_;
  static std::string build_output_;
  static bool build_ok_;

  core::Map map_;
  std::map<std::string, GroundTruth> truth_;
  std::shared_ptr<runtime::Participant> participant_;
  std::string prefix_;
};

::emloc::testing::TempDir* PoseMatcherColmapTest::dir_ = nullptr;
fs::path PoseMatcherColmapTest::map_path_;
std::string PoseMatcherColmapTest::build_output_;
bool PoseMatcherColmapTest::build_ok_ = false;

TEST_F(PoseMatcherColmapTest, HeldOutAndMapViewsLocaliseAndTwoDevicesAreServed) {
  auto matcher = testing::MakeComponent("pose_matcher", "", participant_,
                                        "map: " + map_path_.string() + "\ntopic_prefix: " + prefix_ +
                                            "\nsummary_period_s: 0\nmax_queue_per_device: 4\n");
  ASSERT_TRUE(matcher);
  const runtime::Status configured = matcher->Configure();
  ASSERT_TRUE(configured.ok()) << configured.message();
  ASSERT_TRUE(matcher->Activate().ok());

  runtime::Participant device(kDomain);
  Inbox<ResultCopy> results;
  runtime::Reader<emloc_msg_dds__MatchResult_> reader(
      device, runtime::RosTopicName(runtime::MatchResultTopic(prefix_)), runtime::QosProfile::State(10),
      [&](const emloc_msg_dds__MatchResult_& r, const dds_sample_info_t&) { results.Push(testing::Copy(r)); });
  runtime::Writer<emloc_msg_dds__MatchRequest_> writer(
      device, runtime::RosTopicName(runtime::MatchRequestTopic(prefix_)), runtime::QosProfile::State(10));
  ASSERT_TRUE(writer.WaitForReaders(1, 10s));
  ASSERT_TRUE(reader.WaitForWriters(1, 10s));

  // The map frame against the ground truth: a similarity from the map's camera centres.
  Eigen::Matrix3Xd map_centres(3, map_.nodes.size()), true_centres(3, map_.nodes.size());
  for (size_t i = 0; i < map_.nodes.size(); ++i) {
    map_centres.col(i) = map_.nodes[i].world_from_camera.translation;
    true_centres.col(i) = truth_.at(map_.nodes[i].image_name).Centre();
  }
  const Eigen::Matrix4d truth_from_map = Eigen::umeyama(map_centres, true_centres, true);
  const double scale = truth_from_map.block<3, 3>(0, 0).col(0).norm();
  const Eigen::Matrix3d rotation = truth_from_map.block<3, 3>(0, 0) / scale;

  const core::Camera& camera = map_.cameras.front();
  std::printf("map camera %s:", core::CameraModelName(camera.model).c_str());
  for (double p : camera.params) std::printf(" %.4g", p);
  std::printf(" (ground truth f 1520.4 / 1525.9, c 302.32 246.87)\n");

  // Sequential requests of the held-out view: latency per request, request to answer.
  std::vector<double> latencies_ms, extract_ms, match_ms, ransac_ms;
  const int kRepeats = 5;
  for (int i = 1; i <= kRepeats; ++i) {
    RequestData request = Request("phone", i, "templeR0019.png");
    const auto sent = Clock::now();
    ASSERT_TRUE(writer.WriteChecked(request.Sample()));
    ASSERT_TRUE(results.WaitUntil(
        [&](const std::vector<ResultCopy>& v) { return testing::Find(v, "phone", i) != nullptr; }, 60s));
    const ResultCopy r = *testing::Find(results.items(), "phone", i);
    latencies_ms.push_back(std::chrono::duration<double, std::milli>(r.arrived - sent).count());
    extract_ms.push_back(r.extract_ms);
    match_ms.push_back(r.match_ms);
    ransac_ms.push_back(r.ransac_ms);
    ASSERT_TRUE(r.success) << r.failure;
    EXPECT_GE(r.num_inliers, 8u);
    const Eigen::Vector3d centre(r.position[0], r.position[1], r.position[2]);
    const Eigen::Vector3d centre_in_truth = truth_from_map.block<3, 4>(0, 0) * centre.homogeneous();
    const double error = (centre_in_truth - truth_.at("templeR0019.png").Centre()).norm();
    const Eigen::Quaterniond q(r.orientation[3], r.orientation[0], r.orientation[1], r.orientation[2]);
    const Eigen::Matrix3d world_from_camera_in_truth = rotation * q.toRotationMatrix();
    const Eigen::Matrix3d truth_world_from_camera = truth_.at("templeR0019.png").camera_from_world.transpose();
    const double angle_deg =
        Eigen::AngleAxisd(world_from_camera_in_truth.transpose() * truth_world_from_camera).angle() * 180.0 / M_PI;
    if (i == 1) {
      std::printf("held-out view 19: %u/%u inliers, centre error %.4f (ground-truth units, ring radius ~0.55), "
                  "rotation error %.2f deg\n", r.num_inliers, r.num_matches, error, angle_deg);
      // The covariance is there and positive on the diagonal (position block first, ROS order).
      for (int d = 0; d < 6; ++d) EXPECT_GT(r.covariance[d * 7], 0.0) << d;
    }
    EXPECT_LT(error, 0.03);
    EXPECT_LT(angle_deg, 3.0);
  }
  std::printf("real-image request latency (held-out view, 7 nodes, %d requests): median %.1f ms "
              "(extract %.1f, match %.1f, ransac %.1f ms)\n",
              kRepeats, core::Median(latencies_ms), core::Median(extract_ms), core::Median(match_ms),
              core::Median(ransac_ms));

  // A map view comes back at its own node's pose; two devices sending at once both succeed.
  const core::Node& node = map_.nodes[map_.nodes.size() / 2];
  RequestData a = Request("robot", 1, node.image_name);
  RequestData b = Request("glasses", 1, "templeR0019.png");
  ASSERT_TRUE(writer.WriteChecked(a.Sample()));
  ASSERT_TRUE(writer.WriteChecked(b.Sample()));
  ASSERT_TRUE(results.WaitUntil(
      [&](const std::vector<ResultCopy>& v) {
        return testing::Find(v, "robot", 1) != nullptr && testing::Find(v, "glasses", 1) != nullptr;
      },
      60s));
  const std::vector<ResultCopy> all = results.items();
  const ResultCopy* robot = testing::Find(all, "robot", 1);
  const ResultCopy* glasses = testing::Find(all, "glasses", 1);
  ASSERT_TRUE(robot->success) << robot->failure;
  ASSERT_TRUE(glasses->success) << glasses->failure;
  const Eigen::Vector3d robot_centre(robot->position[0], robot->position[1], robot->position[2]);
  const double spacing = (map_.nodes[0].world_from_camera.translation -
                          map_.nodes[1].world_from_camera.translation).norm();
  const double node_error = (robot_centre - node.world_from_camera.translation).norm();
  std::printf("map view %s: centre %.4f from its node (node spacing %.4f, map units)\n",
              node.image_name.c_str(), node_error, spacing);
  EXPECT_LT(node_error, 0.05 * spacing);
  EXPECT_TRUE(matcher->Shutdown().ok());
}

}  // namespace
}  // namespace emloc::server
