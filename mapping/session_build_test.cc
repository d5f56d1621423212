// A recorded session as build input (no COLMAP here): its folder loads with the stamps of its
// frames, the scale fits to its odometry over the registered frames of a model, and its scans
// become MEASURED fingerprints of its nodes (BoW kept, settings and provenance recorded). Bad
// sessions fail with one line.

#include "emloc/mapping/session_build.h"

#include <cmath>
#include <fstream>
#include <vector>

#include <gtest/gtest.h>

#include "emloc/sensing/session_writer.h"
#include "tests/testing/test_env.h"

namespace emloc::mapping {
namespace {

namespace fs = std::filesystem;

constexpr int64_t kT0 = 1'767'225'600'000'000'000;
constexpr double kMetresPerUnit = 5.0;

// A camera looking along +x, gravity along its y axis (COLMAP: x right, y down, z forward).
core::Rigid3d CameraAt(const Eigen::Vector3d& centre) {
  Eigen::Matrix3d r;
  r.col(0) = Eigen::Vector3d(0, -1, 0);
  r.col(1) = Eigen::Vector3d(0, 0, -1);
  r.col(2) = Eigen::Vector3d(1, 0, 0);
  return core::Rigid3d(Eigen::Quaterniond(r), centre);
}

// The walk: 1 m/s along x for 20 s, frames every 0.25 s.
Eigen::Vector2d At(double t_s) { return {t_s, 0.1 * std::sin(t_s)}; }
int64_t Stamp(double t_s) { return kT0 + static_cast<int64_t>(std::llround(t_s * 1e9)); }
std::string Name(double t_s) { return std::to_string(Stamp(t_s)) + ".jpg"; }

SessionInput MakeSession() {
  SessionInput s;
  s.dir = "/sessions/robot1";
  s.folder = "robot1";
  for (int i = 0; i <= 80; ++i) {
    const double t = 0.25 * i;
    s.stamp_of_image[Name(t)] = Stamp(t);
    s.trace.images.push_back({Stamp(t), "images/" + Name(t)});
  }
  for (int i = 0; i <= 200; ++i) {
    const double t = 0.1 * i;
    core::OdometrySample o;
    o.stamp_ns = Stamp(t);
    o.position_m = At(t);
    s.trace.odometry.push_back(o);
  }
  for (int i = 0; i < 9; ++i) {
    const double t = 1.0 + 2.0 * i;
    core::WifiScan scan;
    scan.stamp_ns = Stamp(t);
    scan.observations.push_back({0x020000000001ull, "ap", static_cast<float>(-40.0 - 2.0 * t), 2412, scan.stamp_ns});
    s.trace.wifi.push_back(scan);
  }
  for (int i = 0; i <= 1000; ++i) {
    const double t = 0.02 * i;
    s.trace.magnetic.push_back({Stamp(t), Eigen::Vector3d(20.0, 5.0 * std::sin(t), 40.0)});
  }
  return s;
}

TEST(SessionBuildTest, TheScaleFitsToTheOdometryOverTheRegisteredFrames) {
  const SessionInput session = MakeSession();
  ColmapModel model;
  model.name = "sparse/0";
  for (int i = 0; i <= 80; ++i) {
    if (i % 7 == 3) continue;  // not registered
    const double t = 0.25 * i;
    ColmapImage image;
    image.image_id = static_cast<uint32_t>(i + 1);
    image.name = "robot1/" + Name(t);
    const Eigen::Vector2d p = At(t);
    image.world_from_camera = CameraAt(Eigen::Vector3d(p.x(), p.y(), 1.2) / kMetresPerUnit);
    model.images[image.image_id] = image;
  }
  ColmapImage other;  // another trace's frame: not the session's
  other.image_id = 1000;
  other.name = "walk/frame00001.jpg";
  model.images[other.image_id] = other;
  std::string error;
  const auto fit = FitSessionScale({model}, {session}, SessionScaleOptions{}, odometry::PdrOptions{}, &error);
  ASSERT_TRUE(fit.has_value()) << error;
  EXPECT_EQ(fit->spec.source, core::ScaleSource::kOdometry);
  EXPECT_NEAR(fit->spec.fitted_metres_per_unit, kMetresPerUnit, 1e-3);
  EXPECT_GE(fit->spec.fitted_sigma, 0.0);
  EXPECT_NE(fit->detail.find("wheel_odometry"), std::string::npos) << fit->detail;

  SessionInput no_motion = session;
  no_motion.trace.odometry.clear();
  EXPECT_FALSE(FitSessionScale({model}, {no_motion}, SessionScaleOptions{}, odometry::PdrOptions{}, &error).has_value());
  EXPECT_NE(error.find("no odometry and no IMU"), std::string::npos) << error;
  SessionInput elsewhere = session;
  elsewhere.folder = "robot2";
  EXPECT_FALSE(FitSessionScale({model}, {elsewhere}, SessionScaleOptions{}, odometry::PdrOptions{}, &error).has_value());
  EXPECT_NE(error.find("no registered frame"), std::string::npos) << error;
}

TEST(SessionBuildTest, ScansBecomeMeasuredFingerprintsOfTheSessionsNodes) {
  const SessionInput session = MakeSession();
  core::Map map;
  map.metadata.units = "m";
  map.metadata.scale_source = core::ScaleSource::kOdometry;
  map.traces.push_back({0, "robot1", true, false, false, false});
  map.traces.push_back({1, "walk", true, false, false, false});
  for (int i = 0; i <= 80; ++i) {
    const double t = 0.25 * i;
    core::Node n;
    n.node_id = static_cast<uint32_t>(10 + i);
    n.trace_id = 0;
    n.frame_index = static_cast<uint32_t>(i);
    n.image_name = i == 40 ? "frame_without_record.jpg" : Name(t);
    const Eigen::Vector2d p = At(t);
    n.world_from_camera = CameraAt(Eigen::Vector3d(p.x(), p.y(), 1.2));
    map.nodes.push_back(n);
  }
  core::Node walk_node = map.nodes.front();
  walk_node.node_id = 500;
  walk_node.trace_id = 1;
  map.nodes.push_back(walk_node);
  core::Fingerprint simulated;  // an earlier, simulated fingerprint with a BoW
  simulated.owner_id = 12;
  simulated.source = core::FingerprintSource::kSimulated;
  simulated.wifi.push_back({0x02000000ffffull, -70.0f, 3.0f, 4});
  simulated.bow.push_back({7, 0.5f});
  map.fingerprints.push_back(simulated);

  SessionFingerprintSummary summary;
  std::string error;
  ASSERT_TRUE(AttachSessionFingerprints(&map, {session}, SessionFingerprintOptions{}, &summary, &error)) << error;
  EXPECT_EQ(summary.nodes, 81u);
  EXPECT_EQ(summary.nodes_without_stamp, 1u);
  EXPECT_EQ(summary.scans, 9u);
  EXPECT_EQ(summary.scans_attached, 9u);
  EXPECT_GT(summary.nodes_with_wifi, 40u);
  EXPECT_GT(summary.nodes_with_magnetic, 0u);
  size_t measured = 0;
  for (const core::Fingerprint& f : map.fingerprints) {
    EXPECT_NE(f.owner_id, 500u);  // another trace's node
    EXPECT_NE(f.owner_id, 50u);   // the frame without an IMAGE record
    if (f.owner_id == 12) {
      EXPECT_EQ(f.source, core::FingerprintSource::kMeasured);
      ASSERT_EQ(f.bow.size(), 1u);  // kept
      ASSERT_FALSE(f.wifi.empty());
      EXPECT_EQ(f.wifi[0].mac, 0x020000000001ull);  // the simulated AP is gone
    }
    measured += f.source == core::FingerprintSource::kMeasured;
  }
  EXPECT_EQ(measured, map.fingerprints.size());
  ASSERT_TRUE(map.metadata.fingerprint_settings.has_value());
  EXPECT_TRUE(map.traces[0].has_wifi);
  EXPECT_FALSE(map.traces[1].has_wifi);
  ASSERT_FALSE(map.metadata.provenance.source_traces.empty());
  EXPECT_EQ(map.metadata.provenance.source_traces.back().rfind("MEASURED side channels", 0), 0u);
  // The node 1 s into the walk holds the scan taken there: -42 dBm.
  for (const core::Fingerprint& f : map.fingerprints) {
    if (f.owner_id == 14) {
      ASSERT_EQ(f.wifi.size(), 1u);
      EXPECT_NEAR(f.wifi[0].mean_rssi_dbm, -42.0, 1e-4);
    }
  }

  // A magnetometer sample and a scan stamped twice (a coarse clock) are skipped, not fatal.
  SessionInput repeated = session;
  repeated.trace.magnetic.insert(repeated.trace.magnetic.begin() + 10, repeated.trace.magnetic[10]);
  repeated.trace.wifi.insert(repeated.trace.wifi.begin() + 2, repeated.trace.wifi[2]);
  core::Map again = map;
  SessionFingerprintSummary repeated_summary;
  ASSERT_TRUE(AttachSessionFingerprints(&again, {repeated}, SessionFingerprintOptions{}, &repeated_summary, &error))
      << error;
  EXPECT_EQ(repeated_summary.duplicate_stamps, 2u);
  EXPECT_EQ(repeated_summary.scans, 9u);

  core::Map unscaled = map;
  unscaled.metadata.units = "unknown";
  EXPECT_FALSE(AttachSessionFingerprints(&unscaled, {session}, SessionFingerprintOptions{}, nullptr, &error));
  EXPECT_NE(error.find("metric map"), std::string::npos) << error;
  SessionInput unstamped = session;
  unstamped.stamp_of_image.clear();
  EXPECT_FALSE(AttachSessionFingerprints(&map, {unstamped}, SessionFingerprintOptions{}, nullptr, &error));
  EXPECT_NE(error.find("has an IMAGE record"), std::string::npos) << error;
}

TEST(SessionBuildTest, ASessionFolderLoadsOrFailsWithOneLine) {
  testing::TempDir tmp;
  std::string error;
  SessionInput session;
  EXPECT_FALSE(LoadSession(tmp.path() / "nothing", &session, &error));
  EXPECT_NE(error.find("not a recorded session"), std::string::npos) << error;

  const fs::path dir = tmp.path() / "robot1";
  {
    auto writer = sensing::SessionWriter::Create(dir, "robot1", {}, &error);
    ASSERT_TRUE(writer) << error;
    const std::vector<uint8_t> jpeg = {0xff, 0xd8, 0xff, 0xe0, 1, 2, 3};
    ASSERT_TRUE(writer->AddImage(kT0, jpeg.data(), jpeg.size(), &error)) << error;
    ASSERT_TRUE(writer->AddImage(kT0 + 250'000'000, jpeg.data(), jpeg.size(), &error)) << error;
    ASSERT_TRUE(writer->Finish({}, &error)) << error;
  }
  fs::remove(dir / "images" / (std::to_string(kT0 + 250'000'000) + ".jpg"));  // a frame lost
  ASSERT_TRUE(LoadSession(dir, &session, &error)) << error;
  EXPECT_EQ(session.images_missing, 1u);
  ASSERT_EQ(session.stamp_of_image.size(), 1u);
  EXPECT_EQ(session.stamp_of_image.begin()->second, kT0);
  EXPECT_EQ(SessionImageDir(dir), dir / "images");

  fs::remove(dir / "images" / (std::to_string(kT0) + ".jpg"));
  EXPECT_FALSE(LoadSession(dir, &session, &error));
  EXPECT_NE(error.find("names no image"), std::string::npos) << error;
  std::ofstream(dir / "trace.emtrace", std::ios::trunc) << "not a trace\n";
  EXPECT_FALSE(LoadSession(dir, &session, &error));
  EXPECT_NE(error.find("not an emloc trace"), std::string::npos) << error;
}

// The sessions' CameraInfo in COLMAP's terms (pixel centres +0.5), or a reason why not.
TEST(SessionBuildTest, TheSessionsCameraInfoBecomesTheColmapCamera) {
  SessionInput session;
  session.dir = "robot1";
  core::CameraInfoSample c;
  c.stamp_ns = kT0;
  c.camera.width = 960;
  c.camera.height = 540;
  const double k[9] = {1306.5, 0, 479.5, 0, 1306.5, 269.5, 0, 0, 1};
  std::copy(k, k + 9, c.camera.k);
  c.camera.distortion_model = "plumb_bob";
  c.camera.d = {-0.33, 0, 0, 0, 0};
  session.trace.camera_info = {c, c};
  std::string why;
  auto camera = SessionColmapCamera({session}, &why);
  ASSERT_TRUE(camera) << why;
  EXPECT_EQ(camera->model, "SIMPLE_RADIAL");
  EXPECT_EQ(camera->params, "1306.5,480,270,-0.33");
  // Tangential terms: OPENCV, fx and fy apart.
  for (auto& r : session.trace.camera_info) r.camera.d = {-0.33, 0.1, 0.001, 0, 0};
  camera = SessionColmapCamera({session}, &why);
  ASSERT_TRUE(camera) << why;
  EXPECT_EQ(camera->model, "OPENCV");
  EXPECT_EQ(camera->params, "1306.5,1306.5,480,270,-0.33,0.1,0.001,0");
  // No distortion: a pinhole.
  for (auto& r : session.trace.camera_info) r.camera.d = {};
  camera = SessionColmapCamera({session}, &why);
  ASSERT_TRUE(camera) << why;
  EXPECT_EQ(camera->model, "SIMPLE_PINHOLE");
  // The records disagree, k3, another model, none at all, a bad K: no camera, one line each.
  SessionInput changed = session;
  changed.trace.camera_info[1].camera.k[0] = 1400.0;
  EXPECT_FALSE(SessionColmapCamera({changed}, &why));
  EXPECT_NE(why.find("CameraInfo changes at"), std::string::npos) << why;
  SessionInput k3 = session;
  for (auto& r : k3.trace.camera_info) r.camera.d = {-0.33, 0, 0, 0, 0.01};
  EXPECT_FALSE(SessionColmapCamera({k3}, &why));
  EXPECT_NE(why.find("k3"), std::string::npos) << why;
  SessionInput fisheye = session;
  for (auto& r : fisheye.trace.camera_info) {
    r.camera.distortion_model = "equidistant";
    r.camera.d = {0.1, 0, 0, 0};
  }
  EXPECT_FALSE(SessionColmapCamera({fisheye}, &why));
  EXPECT_NE(why.find("equidistant"), std::string::npos) << why;
  SessionInput none = session;
  none.trace.camera_info.clear();
  EXPECT_FALSE(SessionColmapCamera({none}, &why));
  EXPECT_NE(why.find("recorded no CameraInfo"), std::string::npos) << why;
  SessionInput bad = session;
  for (auto& r : bad.trace.camera_info) r.camera.k[0] = -1.0;
  EXPECT_FALSE(SessionColmapCamera({bad}, &why));
  EXPECT_NE(why.find("not a camera"), std::string::npos) << why;
}

}  // namespace
}  // namespace emloc::mapping
