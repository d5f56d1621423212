// Writes the generated seed inputs of the fuzz targets into OUT/<target>/ (normally
// tests/fuzz/corpus): small, valid inputs of every kind the readers accept, so the fuzzers start
// deep inside each format. Deterministic: the same build writes the same bytes.
//
//   emloc_fuzz_seeds OUT [REFERENCE_MODEL_DIR]
//
// map/            synthetic maps (every chunk type, several point blocks) and a node shard
// dds_sample/     one valid and one all-zero sample of every type, CDR with encapsulation header
// emtrace/        a trace written by WriteTraceText, plain and gzip-compressed
// image/          small grey and colour JPEG / PNG files
// feature_cache/  a cache of two images' features (synthetic keypoints) and an empty one
// colmap_model/   a synthetic model with points (and REFERENCE_MODEL_DIR when given), per file and
//                 packed whole (colmap_model_fuzz.cc)
// colmap_database/ a COLMAP-layout SQLite file with images, keypoints, descriptors, matches
// The launch config and ILC seeds are copies of real files (README.md).

#include <algorithm>
#include <sqlite3.h>
#include <zlib.h>
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "emloc/core/map_io.h"
#include "emloc/core/synthetic_map.h"
#include "emloc/matcher/feature_cache.h"
#include "emloc/runtime/validate.h"
#include "emloc/sensing/trace_format.h"
#include "emloc/mapping/colmap_model.h"
#include "tests/fuzz/dds_sample_cdr.h"
#include "tests/fuzz/dds_sample_types.h"

namespace {

namespace fs = std::filesystem;

void Write(const fs::path& path, const std::string& bytes) {
  fs::create_directories(path.parent_path());
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!out) throw std::runtime_error(path.string() + ": cannot write");
  std::printf("%8zu  %s\n", bytes.size(), path.c_str());
}

std::string ReadBytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path.string() + ": cannot read");
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// ---------------------------------------------------------------------------------------------
// Maps.

void MapSeeds(const fs::path& out) {
  struct Variant {
    const char* name;
    uint32_t nodes, points, traces;
    bool fingerprints;
    bool dropped_cameras = false;  // a build report's dropped-camera list (format version 2)
  };
  for (const Variant& v : {Variant{"synthetic_3n_20p.emloc", 3, 20, 2, true},
                           Variant{"synthetic_3n_20p_no_fingerprints.emloc", 3, 20, 2, false},
                           Variant{"synthetic_2n_4p.emloc", 2, 4, 1, true},
                           Variant{"synthetic_3n_20p_dropped_cameras.emloc", 3, 20, 2, true, true}}) {
    emloc::core::SyntheticMapOptions options;
    options.num_nodes = v.nodes;
    options.num_points = v.points;
    options.num_traces = v.traces;
    options.with_fingerprints = v.fingerprints;
    options.num_access_points = 3;
    options.magnetic_samples_per_edge = 4;
    options.vocabulary_size = 20;
    options.bow_words_per_node = 3;
    emloc::core::Map map = emloc::core::MakeSyntheticMap(options);
    if (v.dropped_cameras) {
      map.metadata.provenance.dropped_cameras = {
          {"walk/frame00056.png", "chain jump: 1.72 and 1.69 from frame00055.png and frame00057.png"},
          {"walk/frame00058.png", "too few observations: 9 (at least 15)"}};
    }
    emloc::core::MapWriteOptions write;
    write.points_per_block = 8;  // several PointBlock chunks
    write.edges_per_block = 1;
    write.fingerprints_per_block = 2;
    std::ostringstream bytes;
    std::string error;
    if (!emloc::core::WriteMap(map, bytes, &error, write)) throw std::runtime_error(error);
    Write(out / v.name, bytes.str());
    if (v.nodes == 2) {
      std::istringstream in(bytes.str());
      const auto read = emloc::core::ReadMap(in, &error);
      emloc::core::MapReader reader;
      if (!read || !reader.Open(std::make_unique<std::istringstream>(bytes.str()), "seed", &error)) {
        throw std::runtime_error(error);
      }
      const auto shard = reader.LoadNodeShard(reader.NodeIds().front(), &error);
      if (!shard) throw std::runtime_error(error);
      Write(out / "node_shard.bin", emloc::core::SerializeNodeShard(*shard));
    }
  }
}

// ---------------------------------------------------------------------------------------------
// DDS samples: a valid sample per type (Fill) and an all-zero one.

void Stamp(builtin_interfaces_msg_dds__Time_* t) {
  t->sec = 1700000000;
  t->nanosec = 250000000;
}
void Header(std_msgs_msg_dds__Header_* h, const char* frame) {
  Stamp(&h->stamp);
  h->frame_id = const_cast<char*>(frame);
}
void Quaternion(geometry_msgs_msg_dds__Quaternion_* q) {
  q->x = 0.0;
  q->y = 0.0;
  q->z = std::sin(0.25);
  q->w = std::cos(0.25);
}
void Pose(geometry_msgs_msg_dds__Pose_* p) {
  p->position = {1.5, -2.0, 0.25};
  Quaternion(&p->orientation);
}
void Covariance(double* c, int n) {
  for (int i = 0; i < n; ++i) c[i * n + i] = 0.01 * (i + 1);
  c[1] = c[n] = 0.001;
}
void PoseWithCovariance(geometry_msgs_msg_dds__PoseWithCovariance_* p) {
  Pose(&p->pose);
  Covariance(p->covariance, 6);
}
void Twist(geometry_msgs_msg_dds__TwistWithCovariance_* t) {
  t->twist.linear = {0.5, 0.0, 0.0};
  t->twist.angular = {0.0, 0.0, 0.1};
  Covariance(t->covariance, 6);
}
template <typename Seq, typename T>
void Sequence(Seq* seq, std::vector<T>* storage) {
  seq->_maximum = seq->_length = static_cast<uint32_t>(storage->size());
  seq->_buffer = storage->data();
  seq->_release = false;
}

// Storage that the samples point into while they are serialised.
std::vector<uint8_t> g_pixels(16 * 2, 7), g_jpeg = {0xFF, 0xD8, 0xFF, 0xD9};
std::vector<double> g_plumb_bob = {0.1, -0.05, 0.001, 0.0, 0.0}, g_pinhole = {500, 500, 320, 240};
std::vector<uint32_t> g_node_ids = {3, 7};
std::vector<emloc_msg_dds__WifiReading_> g_readings(2);
std::vector<emloc_msg_dds__NodeProbability_> g_probabilities(2);
std::vector<emloc_msg_dds__NodeSummary_> g_summaries(2);
std::vector<emloc_msg_dds__MapPoint_> g_points(1);
std::vector<float> g_keypoints = {10.5f, 20.5f, 300.25f, 200.75f};
std::vector<uint8_t> g_descriptors(2 * 128, 9);

void CameraInfo(sensor_msgs_msg_dds__CameraInfo_* c) {
  Header(&c->header, "camera");
  c->height = 480;
  c->width = 640;
  c->distortion_model = const_cast<char*>("plumb_bob");
  Sequence(&c->d, &g_plumb_bob);
  c->k[0] = c->k[4] = 500;
  c->k[2] = 320;
  c->k[5] = 240;
  c->k[8] = 1;
  c->r[0] = c->r[4] = c->r[8] = 1;
  c->p[0] = c->p[5] = 500;
  c->p[2] = 320;
  c->p[6] = 240;
  c->p[10] = 1;
  c->roi = {10, 20, 100, 200, false};
}

template <typename T>
void Fill(T*) {}  // Time_ .. Vector3_, RegionOfInterest_: all zero is valid

void Fill(builtin_interfaces_msg_dds__Time_* s) { Stamp(s); }
void Fill(std_msgs_msg_dds__Header_* s) { Header(s, "map"); }
void Fill(geometry_msgs_msg_dds__Point_* s) { *s = {1.0, 2.0, 3.0}; }
void Fill(geometry_msgs_msg_dds__Quaternion_* s) { Quaternion(s); }
void Fill(geometry_msgs_msg_dds__Pose_* s) { Pose(s); }
void Fill(geometry_msgs_msg_dds__PoseWithCovariance_* s) { PoseWithCovariance(s); }
void Fill(geometry_msgs_msg_dds__PoseWithCovarianceStamped_* s) {
  Header(&s->header, "map");
  PoseWithCovariance(&s->pose);
}
void Fill(geometry_msgs_msg_dds__Twist_* s) { s->linear = {0.5, 0.0, 0.0}; }
void Fill(geometry_msgs_msg_dds__TwistWithCovariance_* s) { Twist(s); }
void Fill(sensor_msgs_msg_dds__Imu_* s) {
  Header(&s->header, "imu");
  Quaternion(&s->orientation);
  Covariance(s->orientation_covariance, 3);
  s->angular_velocity = {0.01, 0.02, -0.03};
  s->angular_velocity_covariance[0] = -1;  // "no estimate"
  s->linear_acceleration = {0.1, 0.2, 9.81};
  Covariance(s->linear_acceleration_covariance, 3);
}
void Fill(sensor_msgs_msg_dds__MagneticField_* s) {
  Header(&s->header, "imu");
  s->magnetic_field = {2.1e-5, -3.0e-6, 4.2e-5};
  Covariance(s->magnetic_field_covariance, 3);
}
void Fill(sensor_msgs_msg_dds__Image_* s) {
  Header(&s->header, "camera");
  s->height = 2;
  s->width = 16;
  s->encoding = const_cast<char*>("mono8");
  s->step = 16;
  Sequence(&s->data, &g_pixels);
}
void Fill(sensor_msgs_msg_dds__CompressedImage_* s) {
  Header(&s->header, "camera");
  s->format = const_cast<char*>("jpeg");
  Sequence(&s->data, &g_jpeg);
}
void Fill(sensor_msgs_msg_dds__RegionOfInterest_* s) { *s = {1, 2, 3, 4, true}; }
void Fill(sensor_msgs_msg_dds__CameraInfo_* s) { CameraInfo(s); }
void Fill(nav_msgs_msg_dds__Odometry_* s) {
  Header(&s->header, "odom");
  s->child_frame_id = const_cast<char*>("base_link");
  PoseWithCovariance(&s->pose);
  Twist(&s->twist);
}
void Fill(emloc_msg_dds__WifiReading_* s) {
  s->bssid = 0x0011223344ull;
  std::strcpy(s->ssid, "corridor AP");
  s->rssi_dbm = -61.5f;
  s->frequency_mhz = 2412;
  s->last_seen_ns = 1700000000000000000;
}
void Fill(emloc_msg_dds__WifiScan_* s) {
  std::strcpy(s->device_id, "phone1");
  Header(&s->header, "phone1");
  Fill(&g_readings[0]);
  Fill(&g_readings[1]);
  g_readings[1].bssid += 1;
  g_readings[1].frequency_mhz = 5180;
  Sequence(&s->readings, &g_readings);
}
void Fill(emloc_msg_dds__StepEvent_* s) {
  std::strcpy(s->device_id, "phone1");
  Header(&s->header, "phone1");
  s->step_index = 12;
  s->length_m = 0.7;
  s->frequency_hz = 1.8;
  s->heading_rad = 0.3;
  Covariance(s->covariance, 2);
}
void Fill(emloc_msg_dds__NodeBelief_* s) {
  std::strcpy(s->device_id, "phone1");
  Header(&s->header, "map");
  std::strcpy(s->map_id, "corridor");
  s->n_eff = 120.0f;
  s->particle_count = 500;
  g_probabilities[0] = {3, 0.6f};
  g_probabilities[1] = {7, 0.3f};
  Sequence(&s->nodes, &g_probabilities);
  s->policy_n_eff = 80.0f;
}
void Fill(emloc_msg_dds__MatchRequest_* s) {
  std::strcpy(s->device_id, "robot1");
  s->request_id = 42;
  Header(&s->header, "camera");
  std::strcpy(s->map_id, "corridor");
  Sequence(&s->node_ids, &g_node_ids);
  Fill(&s->image);
  CameraInfo(&s->camera_info);
  s->min_inliers = 8;
}
void Fill(emloc_msg_dds__MatchResult_* s) {
  std::strcpy(s->device_id, "robot1");
  s->request_id = 42;
  Header(&s->header, "map");
  s->success = true;
  s->num_matches = 120;
  s->num_inliers = 60;
  Sequence(&s->node_ids, &g_node_ids);
  PoseWithCovariance(&s->world_from_camera);
  s->extract_ms = 30.0f;
  s->match_ms = 12.0f;
  s->ransac_ms = 4.0f;
}
void Fill(emloc_msg_dds__LocalizationStatus_* s) {
  std::strcpy(s->device_id, "robot1");
  Header(&s->header, "map");
  s->status = emloc_msg_dds__kStatusLocalized;
  s->n_eff = 100.0f;
  s->match_attempts = 5;
  s->match_successes = 4;
  Stamp(&s->last_fix_stamp);
  std::strcpy(s->message, "localized");
  s->policy_n_eff = 90.0f;
}
void Fill(emloc_msg_dds__MapInfo_* s) {
  std::strcpy(s->map_id, "corridor");
  s->format_version = 1;
  std::strcpy(s->units, "m");
  std::strcpy(s->scale_source, "ground_truth");
  s->node_count = 2;
  s->point_count = 20;
  g_summaries[0] = {3, {1.0, 2.0, 0.0}, 10};
  g_summaries[1] = {7, {2.0, 2.5, 0.0}, 12};
  Sequence(&s->nodes, &g_summaries);
  s->version = 0x1234abcd5678ef00ull;
}
void Fill(emloc_msg_dds__MapNode_* s) {
  std::strcpy(s->map_id, "corridor");
  s->node_id = 3;
  Pose(&s->world_from_camera);
  s->camera_model_id = 1;  // PINHOLE
  s->width = 640;
  s->height = 480;
  Sequence(&s->camera_params, &g_pinhole);
  g_points[0].point_id = 11;
  g_points[0].position_in_world = {1.0, 0.5, 3.0};
  for (int i = 0; i < 128; ++i) g_points[0].descriptor[i] = static_cast<uint8_t>(i % 17);
  g_points[0].track_length = 3;
  Sequence(&s->points, &g_points);
  std::strcpy(s->requested_by, "robot1");
  s->request_id = 9;
}
void Fill(emloc_msg_dds__MapShardRequest_* s) {
  std::strcpy(s->device_id, "robot1");
  s->request_id = 9;
  std::strcpy(s->map_id, "corridor");
  Sequence(&s->node_ids, &g_node_ids);
}
void Fill(emloc_msg_dds__MatcherPresence_* s) {
  std::strcpy(s->matcher_id, "pose_matcher@server1:4242");
  std::strcpy(s->map_id, "corridor");
  s->workers = 2;
  std::strcpy(s->host, "server1");
  s->pid = 4242;
}
void Fill(emloc_msg_dds__MapBytesRequest_* s) {
  std::strcpy(s->device_id, "phone1");
  s->request_id = 3;
  std::strcpy(s->map_id, "corridor");
  s->version = 0x1234abcd5678ef00ull;
  s->offset = 4096;
  s->length = 262144;
}
std::vector<uint8_t> g_map_bytes = {'E', 'M', 'L', 'O', 'C', 0, 1, 2, 3, 250};
void Fill(emloc_msg_dds__MapBytes_* s) {
  std::strcpy(s->device_id, "phone1");
  s->request_id = 3;
  std::strcpy(s->map_id, "corridor");
  s->version = 0x1234abcd5678ef00ull;
  s->offset = 0;
  s->file_bytes = 3214470;
  Sequence(&s->data, &g_map_bytes);
}

template <typename T>
void DdsSeed(const fs::path& out, uint8_t selector, const dds_topic_descriptor_t& descriptor) {
  const emloc::fuzz::CdrType type(&descriptor);
  const std::string name = descriptor.m_typename;
  std::string label = name.substr(name.rfind(':') + 1);
  if (!label.empty() && label.back() == '_') label.pop_back();
  char prefix[8];
  std::snprintf(prefix, sizeof(prefix), "%02u_", selector);
  T zero{};
  Write(out / (prefix + label + "_zero.cdr"),
        std::string(1, static_cast<char>(selector)) + type.Serialize(&zero));
  T valid{};
  Fill(&valid);
  std::string why;
  if (!emloc::runtime::Validate(valid, &why)) throw std::runtime_error(label + " seed invalid: " + why);
  const std::string bytes = type.Serialize(&valid);
  bool read_back = false;
  type.Read(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(), [&](void* sample) {
    read_back = emloc::runtime::Validate(*static_cast<const T*>(sample), &why);
  });
  if (!read_back) throw std::runtime_error(label + " seed does not read back valid: " + why);
  Write(out / (prefix + label + ".cdr"), std::string(1, static_cast<char>(selector)) + bytes);
}

// A MatchRequest that carries features from the device instead of the image (issue 20).
void MatchRequestFeaturesSeed(const fs::path& out, uint8_t selector) {
  const emloc::fuzz::CdrType type(&emloc_msg_dds__MatchRequest__desc);
  emloc_msg_dds__MatchRequest_ s{};
  Fill(&s);
  s.image.data._length = s.image.data._maximum = 0;
  s.features.image_width = 640;
  s.features.image_height = 480;
  Sequence(&s.features.keypoints, &g_keypoints);
  Sequence(&s.features.descriptors, &g_descriptors);
  std::string why;
  if (!emloc::runtime::Validate(s, &why)) throw std::runtime_error("MatchRequest features seed invalid: " + why);
  char prefix[8];
  std::snprintf(prefix, sizeof(prefix), "%02u_", selector);
  Write(out / (std::string(prefix) + "MatchRequest_features.cdr"),
        std::string(1, static_cast<char>(selector)) + type.Serialize(&s));
}

void DdsSeeds(const fs::path& out) {
  uint8_t selector = 0;
#define EMLOC_FUZZ_DDS_SEED(CType, descriptor)                                               \
  if (&(descriptor) == &emloc_msg_dds__MatchRequest__desc) MatchRequestFeaturesSeed(out, selector); \
  DdsSeed<CType>(out, selector++, descriptor);
  EMLOC_FUZZ_DDS_TYPES(EMLOC_FUZZ_DDS_SEED)
#undef EMLOC_FUZZ_DDS_SEED
}

// ---------------------------------------------------------------------------------------------
// Traces, images.

void TraceSeeds(const fs::path& out) {
  emloc::core::SensorTrace trace;
  trace.name = "seed walk";
  const int64_t t0 = 1700000000000000000;
  for (int i = 0; i < 3; ++i) {
    emloc::core::ImuSample s;
    s.stamp_ns = t0 + i * 10000000;
    s.linear_acceleration_mps2 = {0.1 * i, 0.2, 9.81};
    s.angular_velocity_radps = {0.01, -0.02, 0.03 * i};
    s.has_angular_velocity = true;
    if (i != 1) s.world_from_device = Eigen::Quaterniond(std::cos(0.1 * i), 0, 0, std::sin(0.1 * i));
    trace.imu.push_back(s);
    trace.magnetic.push_back({s.stamp_ns, {20.5, -3.25, 42.0 + i}});
  }
  emloc::core::WifiScan scan;
  scan.stamp_ns = t0 + 5000000;
  scan.observations.push_back({0x001122334455ull, "corridor AP", -61.0f, 2412, t0});
  scan.observations.push_back({0x001122334456ull, "", -80.5f, 5180, t0 - 1000000000});
  trace.wifi.push_back(scan);
  trace.images.push_back({t0 + 15000000, "frames/frame 00001.jpg"});
  trace.waypoints.push_back({t0, {1.5, -2.25}});
  trace.waypoints.push_back({t0 + 20000000, {1.75, -2.0}});
  emloc::core::OdometrySample odom;  // version 2's ODOM, with and without a covariance
  odom.stamp_ns = t0;
  trace.odometry.push_back(odom);
  odom.stamp_ns = t0 + 20000000;
  odom.position_m = {0.25, 0.01};
  odom.yaw_rad = 0.05;
  odom.covariance = Eigen::Vector3d(1e-4, 1e-4, 1e-5).asDiagonal();
  trace.odometry.push_back(odom);
  std::ostringstream text;
  emloc::sensing::WriteTraceText(trace, text);
  Write(out / "seed_walk.emtrace", text.str());
  // The same trace gzip-compressed (ReadTraceFile tells the two apart by their bytes).
  const std::string gz = (out / "seed_walk.emtrace.gz").string();
  gzFile f = gzopen(gz.c_str(), "wb9");
  if (f == nullptr || gzwrite(f, text.str().data(), static_cast<unsigned>(text.str().size())) <= 0 ||
      gzclose(f) != Z_OK) {
    throw std::runtime_error("cannot write " + gz);
  }
  // A recorded session's trace (the sensor_recorder's): version 2's CAMINFO records, with and
  // without distortion, and a last line cut off by a crash (no newline).
  emloc::core::CameraInfoSample info;
  info.stamp_ns = t0 + 15000000;
  info.camera.width = 960;
  info.camera.height = 540;
  const double k[9] = {700, 0, 479.5, 0, 700, 269.5, 0, 0, 1};
  std::copy(k, k + 9, info.camera.k);
  info.camera.distortion_model = "plumb_bob";
  info.camera.d = {0.01, 0, 0, 0, 0};
  trace.camera_info.push_back(info);
  info.stamp_ns += 10000000;
  info.camera.distortion_model.clear();
  info.camera.d.clear();
  trace.camera_info.push_back(info);
  std::ostringstream session;
  emloc::sensing::WriteTraceText(trace, session);
  Write(out / "seed_session.emtrace", session.str() + "MAG 1700000000050000000 20 -5 4");
}

void ImageSeeds(const fs::path& out) {
  cv::Mat grey(48, 64, CV_8UC1), colour(40, 40, CV_8UC3);
  for (int y = 0; y < grey.rows; ++y) {
    for (int x = 0; x < grey.cols; ++x) {
      grey.at<uint8_t>(y, x) = static_cast<uint8_t>((x * 4 + y * 2 + ((x * 7 + y * 13) % 11) * 9) & 0xFF);
    }
  }
  for (int y = 0; y < colour.rows; ++y) {
    for (int x = 0; x < colour.cols; ++x) {
      colour.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uint8_t>(x * 6), static_cast<uint8_t>(y * 6),
                                             static_cast<uint8_t>((x ^ y) * 8));
    }
  }
  auto encode = [&](const char* name, const cv::Mat& image, const std::vector<int>& params) {
    std::vector<uint8_t> bytes;
    if (!cv::imencode(fs::path(name).extension().string(), image, bytes, params)) {
      throw std::runtime_error(std::string("cannot encode ") + name);
    }
    Write(out / name, std::string(bytes.begin(), bytes.end()));
  };
  encode("grey_64x48.jpg", grey, {cv::IMWRITE_JPEG_QUALITY, 60});
  encode("grey_64x48_progressive.jpg", grey, {cv::IMWRITE_JPEG_QUALITY, 60, cv::IMWRITE_JPEG_PROGRESSIVE, 1});
  encode("colour_40x40.jpg", colour, {cv::IMWRITE_JPEG_QUALITY, 50});
  encode("grey_64x48.png", grey, {cv::IMWRITE_PNG_COMPRESSION, 9});
  encode("colour_40x40.png", colour, {cv::IMWRITE_PNG_COMPRESSION, 9});
}

// ---------------------------------------------------------------------------------------------
// COLMAP model and database.

emloc::mapping::ColmapModel SyntheticModel() {
  using namespace emloc::mapping;
  ColmapModel model;
  model.cameras[1] = {1, 1, 640, 480, {500.0, 505.0, 320.0, 240.0}};      // PINHOLE
  model.cameras[2] = {2, 2, 320, 240, {250.0, 160.0, 120.0, -0.01}};      // SIMPLE_RADIAL
  for (uint32_t id = 1; id <= 2; ++id) {
    ColmapImage image;
    image.image_id = id;
    image.camera_id = id;
    image.name = "frame" + std::to_string(id) + ".jpg";
    image.cam_from_world = emloc::core::Rigid3d(
        Eigen::Quaterniond(std::cos(0.05 * id), 0, std::sin(0.05 * id), 0), Eigen::Vector3d(0.1 * id, 0, 0));
    image.world_from_camera = image.cam_from_world.Inverse();
    for (uint32_t j = 0; j < 3; ++j) {
      ColmapPoint2D p;
      p.xy = Eigen::Vector2d(100.0 + 10 * j, 80.0 + 5 * j);
      p.point3d_id = j < 2 ? 100 + j : kColmapInvalidPoint3dId;
      image.points2d.push_back(p);
    }
    model.images[id] = image;
  }
  for (uint64_t j = 0; j < 2; ++j) {
    ColmapPoint3D point;
    point.point3d_id = 100 + j;
    point.xyz = Eigen::Vector3d(0.5 * j, 0.25, 4.0);
    point.rgb[0] = 200;
    point.error = 0.75;
    point.track = {{1, static_cast<uint32_t>(j)}, {2, static_cast<uint32_t>(j)}};
    model.points3d[point.point3d_id] = point;
  }
  return model;
}

std::string U32(uint32_t v) { return std::string(reinterpret_cast<const char*>(&v), 4); }

void ColmapModelSeeds(const fs::path& out, const fs::path& scratch, const fs::path& reference) {
  std::string error;
  const fs::path synthetic = scratch / "model";
  if (!emloc::mapping::WriteColmapModel(SyntheticModel(), synthetic, &error)) throw std::runtime_error(error);
  std::vector<std::pair<std::string, fs::path>> models = {{"synthetic", synthetic}};
  if (!reference.empty()) models.emplace_back("reference", reference);
  for (const auto& [label, dir] : models) {
    if (!emloc::mapping::ReadColmapModel(dir, &error)) throw std::runtime_error(error);
    const std::string cameras = ReadBytes(dir / "cameras.bin");
    const std::string images = ReadBytes(dir / "images.bin");
    const std::string points = ReadBytes(dir / "points3D.bin");
    Write(out / (label + "_cameras.bin"), std::string(1, '\0') + cameras);
    Write(out / (label + "_images.bin"), std::string(1, '\1') + images);
    Write(out / (label + "_points3D.bin"), std::string(1, '\2') + points);
    Write(out / (label + "_model.bin"), std::string(1, '\3') + U32(static_cast<uint32_t>(cameras.size())) +
                                            U32(static_cast<uint32_t>(images.size())) + cameras + images + points);
  }
}

void Exec(sqlite3* db, const std::string& sql) {
  char* message = nullptr;
  if (sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &message) != SQLITE_OK) {
    const std::string what = message != nullptr ? message : "?";
    sqlite3_free(message);
    throw std::runtime_error("sqlite: " + what + " in " + sql);
  }
}

void ColmapDatabaseSeeds(const fs::path& out, const fs::path& scratch) {
  const fs::path path = scratch / "database.db";
  fs::remove(path);
  sqlite3* db = nullptr;
  if (sqlite3_open(path.c_str(), &db) != SQLITE_OK) throw std::runtime_error("cannot create " + path.string());
  // The smallest page size keeps the file a few KB, as fuzz inputs should be.
  Exec(db, "PRAGMA page_size = 512");
  Exec(db, "CREATE TABLE images (image_id INTEGER PRIMARY KEY, name TEXT, camera_id INTEGER)");
  Exec(db, "CREATE TABLE keypoints (image_id INTEGER, rows INTEGER, cols INTEGER, data BLOB)");
  Exec(db, "CREATE TABLE descriptors (image_id INTEGER, rows INTEGER, cols INTEGER, data BLOB)");
  Exec(db, "CREATE TABLE two_view_geometries (pair_id INTEGER PRIMARY KEY, rows INTEGER, cols INTEGER, "
           "data BLOB)");
  Exec(db, "INSERT INTO images VALUES (1, 'frame1.jpg', 1), (2, 'frame2.jpg', 2)");
  // Keypoints: 2 rows x 4 float32 (x, y, scale, orientation); descriptors 2 x 128 bytes.
  std::string keypoints_hex, descriptors_hex;
  const float keypoints[8] = {100.5f, 80.5f, 2.0f, 0.1f, 110.5f, 85.5f, 1.5f, -0.2f};
  char hex[3];
  for (size_t i = 0; i < sizeof(keypoints); ++i) {
    std::snprintf(hex, sizeof(hex), "%02x", reinterpret_cast<const uint8_t*>(keypoints)[i]);
    keypoints_hex += hex;
  }
  for (int i = 0; i < 256; ++i) {
    std::snprintf(hex, sizeof(hex), "%02x", (i * 37) & 0x7F);
    descriptors_hex += hex;
  }
  for (int id = 1; id <= 2; ++id) {
    Exec(db, "INSERT INTO keypoints VALUES (" + std::to_string(id) + ", 2, 4, x'" + keypoints_hex + "')");
    Exec(db, "INSERT INTO descriptors VALUES (" + std::to_string(id) + ", 2, 128, x'" + descriptors_hex + "')");
  }
  // Pair (1, 2): id 1 * 2147483647 + 2, two matches (0, 0) and (1, 1).
  Exec(db, "INSERT INTO two_view_geometries VALUES (2147483649, 2, 2, x'00000000000000000100000001000000')");
  sqlite3_close(db);
  Write(out / "two_images.db", ReadBytes(path));
}

}  // namespace

void FeatureCacheSeeds(const fs::path& out) {
  emloc::matcher::FeatureExtractorOptions options;
  options.max_num_features = 16;
  emloc::matcher::FeatureCache empty(options);
  Write(out / "empty.emfeat", empty.Serialize());
  emloc::matcher::FeatureCache cache(options);
  for (int image = 0; image < 2; ++image) {
    emloc::matcher::QueryFeatures f;
    f.image_width = 64;
    f.image_height = 48;
    f.descriptors = cv::Mat(3, 128, CV_8U, cv::Scalar(image + 1));
    for (int i = 0; i < 3; ++i) f.keypoints.emplace_back(10.0 + 5 * i + image, 20.5 + i);
    cache.Add({static_cast<uint8_t>(image), 0xD8}, std::move(f));
  }
  Write(out / "two_images.emfeat", cache.Serialize());
}

int main(int argc, char** argv) {
  if (argc < 2 || argc > 3) {
    std::fprintf(stderr, "usage: %s OUT [REFERENCE_MODEL_DIR]\n", argv[0]);
    return 2;
  }
  try {
    const fs::path out = argv[1];
    const fs::path reference = argc == 3 ? fs::path(argv[2]) : fs::path();
    const fs::path scratch = fs::temp_directory_path() / ("emloc_fuzz_seeds_" + std::to_string(::getpid()));
    fs::create_directories(scratch);
    MapSeeds(out / "map");
    DdsSeeds(out / "dds_sample");
    TraceSeeds(out / "emtrace");
    ImageSeeds(out / "image");
    FeatureCacheSeeds(out / "feature_cache");
    ColmapModelSeeds(out / "colmap_model", scratch, reference);
    ColmapDatabaseSeeds(out / "colmap_database", scratch);
    fs::remove_all(scratch);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "emloc_fuzz_seeds: %s\n", e.what());
    return 1;
  }
  return 0;
}
